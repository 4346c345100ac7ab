#include "localizer/geometry/absolute_orientation.h"

#include <gtest/gtest.h>

#include <random>

namespace spheremap::localizer {
namespace {

SE3d Motion() {
  return SE3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.3, -1, 0.4).normalized())),
              Eigen::Vector3d(2.0, -1.5, 7.0));
}

std::vector<Eigen::Vector3d> Cloud(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-10, 10);
  std::vector<Eigen::Vector3d> p(n);
  for (auto& x : p) x = Eigen::Vector3d(u(rng), u(rng), u(rng) + 15);
  return p;
}

TEST(HornTest, ExactOnNoiselessCorrespondences) {
  const SE3d T = Motion();
  const auto src = Cloud(50, 3);
  std::vector<Eigen::Vector3d> dst;
  for (const auto& p : src) dst.push_back(T * p);
  auto est = HornAbsoluteOrientation(src, dst);
  ASSERT_TRUE(est.ok()) << est.status();
  EXPECT_LT((est->translation() - T.translation()).norm(), 1e-9);
  EXPECT_LT(est->unit_quaternion().angularDistance(T.unit_quaternion()), 1e-9);
}

TEST(HornTest, ThreePointsAreEnoughAndWeightsCount) {
  const SE3d T = Motion();
  auto src = Cloud(3, 5);
  std::vector<Eigen::Vector3d> dst;
  for (const auto& p : src) dst.push_back(T * p);
  auto est = HornAbsoluteOrientation(src, dst);
  ASSERT_TRUE(est.ok());
  EXPECT_LT((est->translation() - T.translation()).norm(), 1e-9);
  // A wrong fourth point with weight 0 changes nothing.
  src.push_back({1, 2, 3});
  dst.push_back({40, 0, 0});
  est = HornAbsoluteOrientation(src, dst, {1, 1, 1, 0});
  ASSERT_TRUE(est.ok());
  EXPECT_LT((est->translation() - T.translation()).norm(), 1e-9);
}

TEST(HornTest, RejectsBadInput) {
  const std::vector<Eigen::Vector3d> line = {{0, 0, 0}, {1, 1, 1}, {2, 2, 2}, {3, 3, 3}};
  EXPECT_EQ(HornAbsoluteOrientation(line, line).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(HornAbsoluteOrientation(Cloud(4, 1), Cloud(5, 1)).status().code(), absl::StatusCode::kInvalidArgument);
  auto nan = Cloud(4, 1);
  nan[2].x() = std::nan("");
  EXPECT_EQ(HornAbsoluteOrientation(nan, Cloud(4, 1)).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(RansacTest, RobustWithFortyPercentOutliers) {
  const SE3d T = Motion();
  const int n = 200;
  const auto src = Cloud(n, 7);
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0, 0.01);
  std::uniform_real_distribution<double> u(-30, 30);
  std::vector<Eigen::Vector3d> dst;
  std::vector<bool> outlier(n);
  for (int i = 0; i < n; ++i) {
    outlier[i] = i % 5 < 2;  // 40%
    dst.push_back(outlier[i] ? Eigen::Vector3d(u(rng), u(rng), u(rng))
                             : Eigen::Vector3d(T * src[i] + Eigen::Vector3d(noise(rng), noise(rng), noise(rng))));
  }
  // Horn alone is ruined by the outliers.
  auto plain = HornAbsoluteOrientation(src, dst);
  ASSERT_TRUE(plain.ok());
  EXPECT_GT((plain->translation() - T.translation()).norm(), 0.5);
  RansacOptions o;
  o.inlier_threshold = 0.05;
  auto r = RansacAbsoluteOrientation(src, dst, o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_LT((r->T_dst_src.translation() - T.translation()).norm(), 0.01);
  EXPECT_LT(r->T_dst_src.unit_quaternion().angularDistance(T.unit_quaternion()), 1e-3);
  int correct = 0;
  for (int i = 0; i < n; ++i) correct += (r->inlier[i] != 0) == !outlier[i];
  EXPECT_GE(correct, n - 2);
  EXPECT_LT(r->rmse, 0.03);
}

TEST(RansacTest, NotFoundOnPureNoise) {
  RansacOptions o;
  o.inlier_threshold = 0.01;
  o.min_inliers = 10;
  auto r = RansacAbsoluteOrientation(Cloud(50, 1), Cloud(50, 2), o);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace spheremap::localizer
