// Sphere-to-sphere registration on spheres rendered by someone else: the centre sphere of
// ../shared/data/courtyard_equirect_rgbd9 against its four grid neighbours, 4 units away, from the
// identity. Measured: 5.5-11 mm (0.14-0.27% of the step) and 0.01-0.03 deg against the dataset's
// poses, with 5 pyramid levels; the colours of the views differ by 6-8/255 (the dataset's README).

#include "core/image_io.h"
#include "localizer/registration.h"
#include "localizer/run_io.h"
#include "matchers.h"

namespace spheremap {
namespace {

TEST(CourtyardRegistration, CentreSphereAgainstItsNeighbours) {
  SKIP_WITHOUT_SHARED_DATA(dir, "courtyard_equirect_rgbd9");
  ASSERT_OK_AND_ASSIGN(localizer::Run run, localizer::OpenRun(dir));
  const CameraModel& cam = run.intrinsics.camera;
  constexpr int kLevels = 5;
  localizer::ReferenceOptions ro;
  ro.levels = kLevels;
  ro.salient_points = 100;
  localizer::RegistrationOptions o;
  o.iterations = {10, 10, 15, 20, 30};
  const int centre = 4;  // (0, 0) in the serpentine order of rgb.txt
  ASSERT_OK_AND_ASSIGN(ImageU8 rgb_c, LoadRgb(run.frames[centre].rgb));
  ASSERT_OK_AND_ASSIGN(ImageF depth_c, LoadDepth(run.frames[centre].depth, run.intrinsics.depth_scale));
  ASSERT_OK_AND_ASSIGN(auto prepared, localizer::PrepareReference(rgb_c, depth_c, cam, ro));
  ASSERT_OK_AND_ASSIGN(auto ref, localizer::RegistrationReference::FromPrepared(prepared));
  int pairs = 0;
  for (size_t b = 0; b < run.frames.size(); ++b) {
    const Pose& Ta = *run.frames[centre].ground_truth;
    const Pose& Tb = *run.frames[b].ground_truth;
    if (std::abs((Ta.translation - Tb.translation).norm() - 4.0) > 0.01) continue;
    ASSERT_OK_AND_ASSIGN(ImageU8 rgb_b, LoadRgb(run.frames[b].rgb));
    ASSERT_OK_AND_ASSIGN(auto cur, localizer::CurrentFrame::Build(rgb_b, cam, kLevels));
    const SE3d truth = SE3d::FromPose(Tb).inverse() * SE3d::FromPose(Ta);
    const auto r = localizer::Register(ref, cur, SE3d(), o);
    const SE3d err = r.T_cur_ref.inverse() * truth;
    EXPECT_TRUE(r.converged()) << b << ": " << r.message;
    EXPECT_LT(err.translation().norm(), 0.02) << "neighbour " << b;
    EXPECT_LT(SE3d::LogSO3(err.unit_quaternion()).norm() * 180 / M_PI, 0.05) << "neighbour " << b;
    ++pairs;
  }
  EXPECT_EQ(pairs, 4);
}

}  // namespace
}  // namespace spheremap
