#include "localizer/eval.h"

#include <random>

#include "matchers.h"

namespace spheremap::localizer {
namespace {

std::vector<TimedPose> Circle(int n) {
  std::vector<TimedPose> out;
  for (int i = 0; i < n; ++i) {
    const double a = 0.1 * i;
    TimedPose p;
    p.stamp = i * 0.1;
    p.pose.translation = {5 * std::cos(a), 5 * std::sin(a), 0.1 * i};
    p.pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(a, Eigen::Vector3d::UnitZ()));
    out.push_back(p);
  }
  return out;
}

TEST(Eval, ARigidlyMovedTrajectoryHasZeroErrorAfterAlignment) {
  const auto gt = Circle(50);
  const SE3d T = SE3d::exp((SE3d::Tangent() << 1, -2, 3, 0.1, 0.2, -0.3).finished());
  std::vector<TimedPose> est = gt;
  for (auto& p : est) {
    p.pose = (T * SE3d::FromPose(p.pose)).ToPose();
    p.stamp += 0.005;  // within the association window
  }
  ASSERT_OK_AND_ASSIGN(TrajectoryErrors e, EvaluateTrajectory(gt, est));
  EXPECT_EQ(e.matched, 50u);
  EXPECT_LT(e.ate_m.rmse, 1e-9);
  EXPECT_LT(e.ate_rot_deg.rmse, 1e-6);
  EXPECT_LT(e.rpe_trans_m.rmse, 1e-9);
  EvalOptions no_align;
  no_align.align = false;
  ASSERT_OK_AND_ASSIGN(TrajectoryErrors raw, EvaluateTrajectory(gt, est, no_align));
  EXPECT_GT(raw.ate_m.rmse, 1.0);
}

TEST(Eval, KnownErrorsAreMeasured) {
  const auto gt = Circle(40);
  std::vector<TimedPose> est = gt;
  // A constant 1 cm offset along the camera's x in every pose: RPE of consecutive poses stays
  // small but nonzero (the offset rotates), ATE is 1 cm minus what alignment can absorb.
  for (auto& p : est) p.pose.translation += p.pose.rotation * Eigen::Vector3d(0.01, 0, 0);
  ASSERT_OK_AND_ASSIGN(TrajectoryErrors e, EvaluateTrajectory(gt, est));
  EXPECT_GT(e.ate_m.rmse, 0.001);
  EXPECT_LE(e.ate_m.rmse, 0.0100001);
  // One bad relative step of 5 cm shows in the RPE max.
  std::vector<TimedPose> jump = gt;
  for (size_t i = 20; i < jump.size(); ++i) jump[i].pose.translation.z() += 0.05;
  ASSERT_OK_AND_ASSIGN(TrajectoryErrors j, EvaluateTrajectory(gt, jump));
  EXPECT_NEAR(j.rpe_trans_m.max, 0.05, 1e-9);
  EXPECT_EQ(j.rpe_trans_m.count, 39u);
}

TEST(Eval, TooFewMatchesIsAnError) {
  auto est = Circle(5);
  for (auto& p : est) p.stamp += 100;
  EXPECT_THAT(EvaluateTrajectory(Circle(5), est),
              ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "associated"));
}

}  // namespace
}  // namespace spheremap::localizer
