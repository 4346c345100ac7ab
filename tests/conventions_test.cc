// The conventions of docs/CONVENTIONS.md checked against data rendered by someone else: the
// courtyard spheres (Blender, third party) load as an equirectangular run, and warping each sphere
// into its grid neighbours with the ground-truth poses agrees in range for >= 95% of the pixels
// both see.

#include "core/image_io.h"
#include "range_check.h"
#include "localizer/run_io.h"
#include "matchers.h"

namespace spheremap {
namespace {

using localizer::CheckRangeAgreement;

TEST(Conventions, CourtyardLoadsAsAnEquirectangularRun) {
  SKIP_WITHOUT_SHARED_DATA(dir, "courtyard_equirect_rgbd9");
  ASSERT_OK_AND_ASSIGN(localizer::Run run, localizer::OpenRun(dir));
  EXPECT_EQ(run.intrinsics.camera.kind, CameraKind::kEquirectangular);
  EXPECT_EQ(run.intrinsics.camera.width, 1024);
  ASSERT_EQ(run.frames.size(), 9u);
  for (const auto& f : run.frames) {
    ASSERT_TRUE(f.ground_truth.has_value());
    ASSERT_FALSE(f.depth.empty());
  }
  ASSERT_OK_AND_ASSIGN(ImageF d, LoadDepth(run.frames[0].depth, run.intrinsics.depth_scale));
  ASSERT_OK_AND_ASSIGN(ImageU8 rgb, LoadRgb(run.frames[0].rgb));
  EXPECT_EQ(d.width, 1024);
  EXPECT_EQ(rgb.height, 512);
  int valid = 0;
  for (float v : d.data) valid += v > 0;
  EXPECT_NEAR(double(valid) / d.data.size(), 0.69, 0.05);  // sky (1e10) is unknown
  // The bottom row looks down at the ground ~4.9 units below.
  EXPECT_NEAR(d.at(512, 511), 4.92, 0.1);
}

TEST(Conventions, CourtyardNeighboursAgreeInRangeWithGroundTruthPoses) {
  SKIP_WITHOUT_SHARED_DATA(dir, "courtyard_equirect_rgbd9");
  ASSERT_OK_AND_ASSIGN(localizer::Run run, localizer::OpenRun(dir));
  const CameraModel& cam = run.intrinsics.camera;
  std::vector<ImageF> depth;
  for (const auto& f : run.frames) {
    ASSERT_OK_AND_ASSIGN(ImageF d, LoadDepth(f.depth, run.intrinsics.depth_scale));
    depth.push_back(std::move(d));
  }
  int pairs = 0;
  for (size_t a = 0; a < run.frames.size(); ++a) {
    for (size_t b = 0; b < run.frames.size(); ++b) {
      const Pose& Ta = *run.frames[a].ground_truth;
      const Pose& Tb = *run.frames[b].ground_truth;
      const double dist = (Ta.translation - Tb.translation).norm();
      if (a == b || dist > 4.01) continue;  // grid neighbours, 4 units apart
      const auto r = CheckRangeAgreement(depth[a], Ta, cam, depth[b], Tb, cam, 0.05, 2);
      EXPECT_GT(r.both, 50000) << a << " -> " << b;
      EXPECT_GE(r.fraction(), 0.95) << a << " -> " << b;
      ++pairs;
      // The mirrored pixel mapping (x = -sin(lon) ...) must fail the same check where it can be
      // seen: for neighbours displaced along the sphere's x axis (world x here).
      if (std::abs(Ta.translation.x() - Tb.translation.x()) > 3.99 && pairs < 4) {
        ImageF fa = depth[a], fb = depth[b];
        for (int v = 0; v < cam.height; ++v)
          for (int u = 0; u < cam.width; ++u) {
            fa.at(u, v) = depth[a].at(cam.width - 1 - u, v);
            fb.at(u, v) = depth[b].at(cam.width - 1 - u, v);
          }
        const auto m = CheckRangeAgreement(fa, Ta, cam, fb, Tb, cam, 0.05, 2);
        EXPECT_LT(m.fraction(), 0.9) << "a mirrored panorama should not pass";
      }
    }
  }
  EXPECT_EQ(pairs, 24);  // 12 grid adjacencies, both directions
}

}  // namespace
}  // namespace spheremap
