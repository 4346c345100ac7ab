#include "localizer/eval.h"

#include <random>

#include <Eigen/SVD>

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

// The alignment EvaluateTrajectory used before it shared HornAbsoluteOrientation: Umeyama's SVD
// without scale, T minimising sum |a_i - T b_i|^2. Kept here as the reference.
SE3d SvdAlignment(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b) {
  Eigen::Vector3d ca = Eigen::Vector3d::Zero(), cb = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < a.size(); ++i) {
    ca += a[i];
    cb += b[i];
  }
  ca /= double(a.size());
  cb /= double(b.size());
  Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < a.size(); ++i) C += (a[i] - ca) * (b[i] - cb).transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(C, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) S(2, 2) = -1;
  const Eigen::Matrix3d R = svd.matrixU() * S * svd.matrixV().transpose();
  return SE3d(R, ca - R * cb);
}

TEST(Eval, TheAlignmentIsTheOldOneOnNoisyTrajectories) {
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0, 0.05);
  for (int trial = 0; trial < 20; ++trial) {
    const auto gt = Circle(30 + trial);
    const SE3d T = SE3d::exp((SE3d::Tangent() << noise(rng) * 20, noise(rng) * 20, 1, 0.3 * noise(rng) * 20, 0.2, -0.1 * trial)
                                 .finished());
    std::vector<TimedPose> est = gt;
    for (auto& p : est) {
      p.pose = (T * SE3d::FromPose(p.pose)).ToPose();
      p.pose.translation += Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    }
    std::vector<Eigen::Vector3d> a, b;
    for (size_t i = 0; i < gt.size(); ++i) {
      a.push_back(gt[i].pose.translation);
      b.push_back(est[i].pose.translation);
    }
    const SE3d old = SvdAlignment(a, b);
    ASSERT_OK_AND_ASSIGN(TrajectoryErrors e, EvaluateTrajectory(gt, est));
    EXPECT_LT((e.alignment.translation() - old.translation()).norm(), 1e-9) << "trial " << trial;
    EXPECT_LT(e.alignment.unit_quaternion().angularDistance(old.unit_quaternion()), 1e-9) << "trial " << trial;
    // The ATE as the old alignment gave it.
    double sq = 0;
    for (size_t i = 0; i < a.size(); ++i) sq += (a[i] - old * b[i]).squaredNorm();
    EXPECT_NEAR(e.ate_m.rmse, std::sqrt(sq / a.size()), 1e-12) << "trial " << trial;
  }
}

TEST(Eval, AStraightDriveIsAlignedAlongItsLine) {
  // Collinear positions: the rotation about the line is not determined, the positions are.
  std::vector<TimedPose> gt, est;
  for (int i = 0; i < 20; ++i) {
    TimedPose p;
    p.stamp = i * 0.1;
    p.pose.translation = {0.5 * i, 0, 0};
    gt.push_back(p);
    p.pose.translation = {0, 2 + 0.5 * i, 1};  // the same drive along y, elsewhere
    est.push_back(p);
  }
  ASSERT_OK_AND_ASSIGN(TrajectoryErrors e, EvaluateTrajectory(gt, est));
  EXPECT_LT(e.ate_m.rmse, 1e-9);
  // Two poses (the fewest eval takes) align too.
  gt.resize(2);
  est.resize(2);
  ASSERT_OK_AND_ASSIGN(e, EvaluateTrajectory(gt, est));
  EXPECT_LT(e.ate_m.rmse, 1e-9);
  // A pose that is not a number is an error, not a NaN ATE.
  est[1].pose.translation.x() = std::nan("");
  EXPECT_THAT(EvaluateTrajectory(gt, est), ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "non-finite"));
}

TEST(Eval, PoseErrorIsTheOldInlineOne) {
  // What the CLI computed inline before PoseErrorOf: |t(est^-1 truth)| and the angle of its
  // rotation (bench-peers, register), the truth-frame position error (localize).
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  for (int trial = 0; trial < 50; ++trial) {
    const SE3d truth = SE3d::exp((SE3d::Tangent() << 10 * n(rng), 10 * n(rng), n(rng), n(rng), n(rng), n(rng)).finished());
    const SE3d est = truth * SE3d::exp((SE3d::Tangent() << 0.1 * n(rng), 0.1 * n(rng), 0.1 * n(rng), 0.05 * n(rng),
                                        0.05 * n(rng), 0.05 * n(rng))
                                           .finished());
    const PoseError e = PoseErrorOf(truth, est);
    const SE3d old = est.inverse() * truth;
    EXPECT_NEAR(e.translation_m, old.translation().norm(), 1e-12);
    EXPECT_NEAR(e.rotation_deg, SE3d::LogSO3(old.unit_quaternion()).norm() * 180 / M_PI, 1e-9);
    const Eigen::Vector3d in_cam = truth.unit_quaternion().conjugate() * (est.translation() - truth.translation());
    EXPECT_LT((e.translation_in_truth - in_cam).norm(), 1e-12);
  }
  EXPECT_EQ(PoseErrorOf(SE3d(), SE3d()).translation_m, 0);
  EXPECT_EQ(PoseErrorOf(SE3d(), SE3d()).rotation_deg, 0);
}

TEST(Eval, TooFewMatchesIsAnError) {
  auto est = Circle(5);
  for (auto& p : est) p.stamp += 100;
  EXPECT_THAT(EvaluateTrajectory(Circle(5), est),
              ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "associated"));
}

}  // namespace
}  // namespace spheremap::localizer
