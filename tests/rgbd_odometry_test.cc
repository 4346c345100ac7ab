// Pinhole-to-pinhole dense RGB-D odometry on real sequences (rendered by others):
//   livingroom1_micro (clean depth): frames 0-4 against the ground truth, and frames 0-60 against
//   the reference trajectory (itself ~1 mm per pair; one fragment, see the data's README);
//   open3d_rgbd (the same views with noisy depth and holes) at gaps 1, 2 and 4.
// Measured on this machine (2026-12-12): RPE median 0.26 mm (livingroom GT, gap 1), 0.81 mm against
// the reference over all 211 frames, 1.3 mm at gap 5, no failures; open3d 0.14 / 0.33 / 0.73 mm
// at gaps 1 / 2 / 4. The bounds below leave a margin of about 2-3x.

#include "core/image_io.h"
#include "localizer/eval.h"
#include "localizer/odometry.h"
#include "matchers.h"

namespace spheremap {
namespace {

using localizer::TimedPose;

std::vector<TimedPose> RunOdometry(const localizer::Run& run, size_t first, size_t last, size_t gap, int* failures) {
  SE3d start;
  if (run.frames[first].ground_truth) start = SE3d::FromPose(*run.frames[first].ground_truth);
  localizer::RgbdOdometry vo(run.intrinsics.camera, {}, start);
  std::vector<TimedPose> traj;
  *failures = 0;
  for (size_t i = first; i <= last && i < run.frames.size(); i += gap) {
    auto rgb = LoadRgb(run.frames[i].rgb);
    auto depth = LoadDepth(run.frames[i].depth, run.intrinsics.depth_scale);
    EXPECT_OK(rgb);
    EXPECT_OK(depth);
    auto step = vo.Track(*rgb, *depth);
    EXPECT_OK(step);
    *failures += !step->registration.converged();
    traj.push_back({run.frames[i].stamp, step->T_world_cur.ToPose()});
  }
  return traj;
}

std::vector<TimedPose> GroundTruthOf(const localizer::Run& run) {
  std::vector<TimedPose> gt;
  for (const auto& f : run.frames)
    if (f.ground_truth) gt.push_back({f.stamp, *f.ground_truth});
  return gt;
}

TEST(RgbdOdometry, LivingRoomAgainstGroundTruthAndReference) {
  SKIP_WITHOUT_SHARED_DATA(dir, "livingroom1_micro");
  ASSERT_OK_AND_ASSIGN(localizer::Run run, localizer::OpenRun(dir));
  int failures = 0;
  auto traj = RunOdometry(run, 0, 4, 1, &failures);
  EXPECT_EQ(failures, 0);
  ASSERT_OK_AND_ASSIGN(auto e, localizer::EvaluateTrajectory(GroundTruthOf(run), traj));
  EXPECT_EQ(e.matched, 5u);
  EXPECT_LT(e.rpe_trans_m.max, 1e-3);
  EXPECT_LT(e.rpe_rot_deg.max, 0.05);
  ASSERT_OK_AND_ASSIGN(auto reference, localizer::ReadTumTrajectory(dir / "reference_trajectory_open3d_reconstruction.txt"));
  traj = RunOdometry(run, 0, 60, 1, &failures);
  EXPECT_EQ(failures, 0);
  ASSERT_OK_AND_ASSIGN(auto r, localizer::EvaluateTrajectory(reference, traj));
  EXPECT_LT(r.rpe_trans_m.median, 2e-3);
  EXPECT_LT(r.rpe_trans_m.max, 6e-3);
  EXPECT_LT(r.rpe_rot_deg.median, 0.08);
}

TEST(RgbdOdometry, NoisyDepthWithHoles) {
  SKIP_WITHOUT_SHARED_DATA(dir, "open3d_rgbd");
  ASSERT_OK_AND_ASSIGN(localizer::Run run, localizer::OpenRun(dir));
  for (size_t gap : {1, 2, 4}) {
    int failures = 0;
    const auto traj = RunOdometry(run, 0, 4, gap, &failures);
    EXPECT_EQ(failures, 0) << "gap " << gap;
    ASSERT_OK_AND_ASSIGN(auto e, localizer::EvaluateTrajectory(GroundTruthOf(run), traj));
    EXPECT_LT(e.rpe_trans_m.max, 2e-3) << "gap " << gap;
    EXPECT_LT(e.rpe_rot_deg.max, 0.08) << "gap " << gap;
  }
}

}  // namespace
}  // namespace spheremap
