#include "localizer/view_synthesis.h"

#include <gtest/gtest.h>

#include "localizer/synth/world.h"

namespace spheremap::localizer {
namespace {

struct Scene {
  std::shared_ptr<const synth::World> world = synth::World::Generate({});
  CameraModel sphere_cam = CameraModel::Equirectangular(1024, 512);
  CameraModel cam = CameraModel::Pinhole(320, 240, 250, 250, 159.5, 119.5);
  synth::RenderOptions ro;

  PreparedSphere Sphere(const Pose& pose) const {
    const synth::Rendered r = world->Render(pose, sphere_cam, ro);
    ReferenceOptions o;
    o.levels = 1;
    auto p = PrepareReference(r.rgb, r.depth, sphere_cam, o);
    EXPECT_TRUE(p.ok()) << p.status();
    return *p;
  }
};

// Mean absolute RGB error over the pixels both images have (rendered: filled; truth: not sky).
double MeanAbsError(const RenderedView& v, const synth::Rendered& truth, int* compared) {
  double sum = 0;
  int n = 0;
  for (size_t i = 0; i < v.depth.data.size(); ++i) {
    if (!(v.depth.data[i] > 0) || !(truth.depth.data[i] > 0)) continue;
    for (int c = 0; c < 3; ++c) sum += std::abs(int(v.rgb.data[i * 3 + c]) - int(truth.rgb.data[i * 3 + c]));
    ++n;
  }
  *compared = n;
  return n ? sum / (3.0 * n) : 1e9;
}

TEST(ViewSynthesis, MatchesTheWorldsRenderWithinTwoAndAHalfMetres) {
  Scene s;
  const Pose sphere_pose = s.world->VehiclePose(40, 3.0, 2.2);
  const PreparedSphere sphere = s.Sphere(sphere_pose);
  for (double ahead : {0.0, 1.5, 2.5}) {
    for (double yaw : {0.0, 0.8}) {
      const Pose cam_pose = s.world->VehiclePose(40 + ahead, 2.0, 1.5, yaw);
      const synth::Rendered truth = s.world->Render(cam_pose, s.cam, s.ro);
      auto v = RenderView({{&sphere, SE3d::FromPose(sphere_pose)}}, s.cam, SE3d::FromPose(cam_pose));
      ASSERT_TRUE(v.ok()) << v.status();
      int n = 0;
      const double err = MeanAbsError(*v, truth, &n);
      EXPECT_GT(v->coverage, 0.6) << "ahead " << ahead << " yaw " << yaw;
      EXPECT_GT(n, 0.5 * s.cam.width * s.cam.height);
      EXPECT_LT(err, 14.0) << "ahead " << ahead << " yaw " << yaw;
      // Depth agrees with the world's z-depth where both exist.
      double dz = 0;
      int m = 0;
      for (size_t i = 0; i < truth.depth.data.size(); ++i) {
        if (v->depth.data[i] > 0 && truth.depth.data[i] > 0 && truth.depth.data[i] < 30) {
          dz += std::abs(v->depth.data[i] - truth.depth.data[i]) / truth.depth.data[i];
          ++m;
        }
      }
      EXPECT_LT(dz / m, 0.03) << "ahead " << ahead;
    }
  }
}

TEST(ViewSynthesis, HolesOfTheNearestSphereAreFilledFromTheSecond) {
  Scene s;
  const Pose a = s.world->VehiclePose(40, 3.0, 2.2), b = s.world->VehiclePose(46, 3.0, 2.2);
  const PreparedSphere sa = s.Sphere(a), sb = s.Sphere(b);
  const Pose cam_pose = s.world->VehiclePose(43, 1.0, 1.5, 0.3);
  auto one = RenderView({{&sa, SE3d::FromPose(a)}}, s.cam, SE3d::FromPose(cam_pose));
  auto two = RenderView({{&sa, SE3d::FromPose(a)}, {&sb, SE3d::FromPose(b)}}, s.cam, SE3d::FromPose(cam_pose));
  ASSERT_TRUE(one.ok() && two.ok());
  ASSERT_EQ(two->filled.size(), 2u);
  EXPECT_EQ(two->filled[0], one->filled[0]);  // the nearest sphere draws first, as alone
  EXPECT_GT(two->filled[1], 0);
  EXPECT_GT(two->coverage, one->coverage);
}

TEST(ViewSynthesis, BadSourcesAreErrors) {
  Scene s;
  const Pose a = s.world->VehiclePose(40, 3.0, 2.2);
  PreparedSphere no_rgb = s.Sphere(a);
  no_rgb.rgb = ImageU8();
  EXPECT_EQ(RenderView({{&no_rgb, SE3d::FromPose(a)}}, s.cam, SE3d()).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(RenderView({}, s.cam, SE3d()).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(RenderView({{&no_rgb, SE3d()}}, CameraModel(), SE3d()).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace spheremap::localizer
