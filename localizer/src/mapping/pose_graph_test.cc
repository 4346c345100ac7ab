#include "localizer/mapping/pose_graph.h"

#include <gtest/gtest.h>

#include <random>

namespace spheremap::localizer {
namespace {

using Mat6 = Eigen::Matrix<double, 6, 6>;

// Ground truth: N poses around a circle of radius 30 m (z up, heading along the tangent).
std::vector<SE3d> Circle(int n) {
  std::vector<SE3d> poses;
  for (int i = 0; i < n; ++i) {
    const double a = 2 * M_PI * i / n;
    poses.emplace_back(Eigen::Quaterniond(Eigen::AngleAxisd(a, Eigen::Vector3d::UnitZ())),
                       Eigen::Vector3d(30 * std::cos(a), 30 * std::sin(a), 0));
  }
  return poses;
}

Mat6 Info(double sigma_t, double sigma_r) {
  Mat6 info = Mat6::Zero();
  info.diagonal() << Eigen::Vector3d::Constant(1 / (sigma_t * sigma_t)), Eigen::Vector3d::Constant(1 / (sigma_r * sigma_r));
  return info;
}

struct Graph {
  std::vector<SE3d> gt, odometry;
  std::vector<PoseGraphEdge> edges;
};

// Odometry with a systematic yaw bias (drift) plus noise, closing the circle with `loops` true loop
// edges between the last and first nodes.
Graph MakeGraph(int n, int loops) {
  Graph g;
  g.gt = Circle(n);
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, 0.002);
  const SE3d bias(Eigen::Quaterniond(Eigen::AngleAxisd(0.002, Eigen::Vector3d::UnitZ())), Eigen::Vector3d(0.01, 0, 0));
  g.odometry.push_back(g.gt[0]);
  for (int i = 1; i < n; ++i) {
    SE3d rel = g.gt[i - 1].inverse() * g.gt[i];
    rel = rel * bias * SE3d::exp((Eigen::Matrix<double, 6, 1>() << noise(rng), noise(rng), noise(rng), 0, 0, noise(rng) * 0.1).finished());
    g.odometry.push_back(g.odometry.back() * rel);
    g.edges.push_back({i - 1, i, rel, Info(0.05, 0.005), false});
  }
  for (int k = 0; k < loops; ++k) {
    const int from = k, to = n - loops + k;
    g.edges.push_back({from, to, g.gt[from].inverse() * g.gt[to], Info(0.01, 0.001), true});
  }
  return g;
}

double MaxError(const std::vector<SE3d>& a, const std::vector<SE3d>& b) {
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, (a[i].translation() - b[i].translation()).norm());
  return m;
}

TEST(PoseGraphTest, TrueLoopClosesAndDriftFalls) {
  Graph g = MakeGraph(60, 3);
  const double before = MaxError(g.odometry, g.gt);
  auto r = OptimizePoseGraph(g.odometry, g.edges);
  ASSERT_TRUE(r.ok()) << r.status();
  const double after = MaxError(r->poses, g.gt);
  EXPECT_GT(before, 1.0);
  EXPECT_LT(after, 0.25 * before);
  for (size_t i = 0; i < g.edges.size(); ++i) EXPECT_FALSE(r->rejected[i]) << i;
  EXPECT_LT(r->final_cost, r->initial_cost);
  // The fixed node does not move.
  EXPECT_LT((r->poses[0].translation() - g.odometry[0].translation()).norm(), 1e-12);
}

TEST(PoseGraphTest, PlantedFalseLoopIsRejected) {
  Graph g = MakeGraph(60, 3);
  // A loop that says node 30 (across the circle, 60 m away) is 2 m from node 5.
  const SE3d wrong(Eigen::Quaterniond::Identity(), Eigen::Vector3d(2, 0, 0));
  g.edges.push_back({5, 30, wrong, Info(0.01, 0.001), true});
  auto r = OptimizePoseGraph(g.odometry, g.edges);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->rejected.back());
  for (size_t i = 0; i + 1 < g.edges.size(); ++i) EXPECT_FALSE(r->rejected[i]) << i;
  Graph clean = MakeGraph(60, 3);
  auto rc = OptimizePoseGraph(clean.odometry, clean.edges);
  ASSERT_TRUE(rc.ok());
  EXPECT_LT(MaxError(r->poses, rc->poses), 1e-3);  // as if the false loop were never there
}

TEST(PoseGraphTest, TiltPriorsRemoveAPitchDriftButLeaveYawFree) {
  // 50 nodes 4 m apart along x; the odometry pitches 0.002 rad per step (the height drifts) and
  // yaws 0.001 rad per step (the priors must not touch that).
  const int n = 50;
  std::vector<SE3d> gt, odo;
  std::vector<PoseGraphEdge> edges;
  const SE3d step_true(Eigen::Quaterniond::Identity(), Eigen::Vector3d(4, 0, 0));
  const SE3d step_meas(Eigen::Quaterniond(Eigen::AngleAxisd(0.002, Eigen::Vector3d::UnitY()) *
                                          Eigen::AngleAxisd(0.001, Eigen::Vector3d::UnitZ())),
                       Eigen::Vector3d(4, 0, 0));
  for (int i = 0; i < n; ++i) {
    gt.push_back(i == 0 ? SE3d() : gt.back() * step_true);
    odo.push_back(i == 0 ? SE3d() : odo.back() * step_meas);
    if (i > 0) edges.push_back({i - 1, i, step_meas, Info(0.01, 0.01), false});
  }
  std::vector<PoseGraphPrior> priors;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d up = gt[i].unit_quaternion().conjugate() * Eigen::Vector3d::UnitZ();
    priors.push_back({i, gt[i], TiltPriorInformation(up, 0.0005)});
  }
  auto r = OptimizePoseGraph(odo, edges, 0, PoseGraphOptions(), priors);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_GT(std::abs(odo.back().translation().z()), 3.0);
  EXPECT_LT(std::abs(r->poses.back().translation().z()), 0.3);
  // Yaw is not the priors' business: the end still turns by the odometry's yaw.
  const double yaw_end = std::atan2(r->poses.back().unit_quaternion().toRotationMatrix()(1, 0),
                                    r->poses.back().unit_quaternion().toRotationMatrix()(0, 0));
  EXPECT_NEAR(yaw_end, 0.001 * (n - 1), 0.01);
  // A prior naming a missing node, and no fixed node without priors.
  priors[0].node = n;
  EXPECT_EQ(OptimizePoseGraph(odo, edges, 0, PoseGraphOptions(), priors).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(OptimizePoseGraph(odo, edges, -1).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(PoseGraphTest, RejectsBadGraphs) {
  Graph g = MakeGraph(10, 0);
  auto bad = g.edges;
  bad[0].to = 99;
  EXPECT_EQ(OptimizePoseGraph(g.odometry, bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = g.edges;
  bad[0].to = bad[0].from;
  EXPECT_EQ(OptimizePoseGraph(g.odometry, bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = g.edges;
  bad[1].information(0, 0) = std::nan("");
  EXPECT_EQ(OptimizePoseGraph(g.odometry, bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = g.edges;
  bad[1].information = -Mat6::Identity();
  EXPECT_EQ(OptimizePoseGraph(g.odometry, bad).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(OptimizePoseGraph({}, {}).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace spheremap::localizer
