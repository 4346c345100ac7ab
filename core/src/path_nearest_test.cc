#include "core/path_nearest.h"

#include <gtest/gtest.h>

namespace spheremap {
namespace {

TEST(NearestAlongPath, TakesTheNearestOfEachPathPointFromWhenTheyAre) {
  // Points every 2 m on y = 0 from x = 0 to 40, and one at (10, 5) beside the road. Driving from
  // the origin along +x at 5 m/s for 2 s (to x = 10), the two nearest of each path point are
  // x = 0 .. 12 on the road; x = 10 first is at the path point x = 9 (t = 1.8 s).
  std::vector<Eigen::Vector3d> pts;
  for (int x = 0; x <= 40; x += 2) pts.emplace_back(x, 0, 0);
  pts.emplace_back(10, 5, 0);
  PathNearestOptions o;
  o.k = 2;
  o.radius = 15;
  o.horizon_s = 2;
  const std::vector<double> due = NearestAlongPath(pts, Eigen::Vector3d::Zero(), Eigen::Vector3d(5, 0, 0), o);
  ASSERT_EQ(due.size(), pts.size());
  for (size_t i = 0; i + 1 < pts.size(); ++i) {
    const double x = pts[i].x();
    if (x <= 10) {
      EXPECT_GE(due[i], 0) << x;
    } else if (x > 12) {
      EXPECT_LT(due[i], 0) << x;
    }
  }
  EXPECT_LT(due.back(), 0) << "the point beside the road is never among the two nearest";
  EXPECT_DOUBLE_EQ(due[0], 0);
  EXPECT_NEAR(due[5], 1.8, 1e-9);  // x = 10
  // Standing still: the k nearest of the position; nothing beyond the radius.
  const std::vector<double> still = NearestAlongPath(pts, Eigen::Vector3d(20.5, 0, 0), Eigen::Vector3d::Zero(), o);
  int taken = 0;
  for (double d : still) taken += d >= 0;
  EXPECT_EQ(taken, 2);
  EXPECT_GE(still[10], 0);  // x = 20
  EXPECT_GE(still[11], 0);  // x = 22
  o.radius = 0.2;
  for (double d : NearestAlongPath(pts, Eigen::Vector3d(20.5, 0, 0), Eigen::Vector3d::Zero(), o)) EXPECT_LT(d, 0);
  // Degenerate inputs take nothing, never crash.
  o.k = 0;
  for (double d : NearestAlongPath(pts, Eigen::Vector3d::Zero(), Eigen::Vector3d(5, 0, 0), o)) EXPECT_LT(d, 0);
  EXPECT_TRUE(NearestAlongPath({}, Eigen::Vector3d::Zero(), Eigen::Vector3d(5, 0, 0), {}).empty());
}

}  // namespace
}  // namespace spheremap
