#include "localizer/eval.h"

#include <algorithm>
#include <cmath>

#include "localizer/geometry/absolute_orientation.h"

namespace spheremap::localizer {

ErrorStats Stats(std::vector<double> v) {
  ErrorStats s;
  s.count = v.size();
  if (v.empty()) return s;
  double sum = 0, sq = 0;
  for (double x : v) {
    sum += x;
    sq += x * x;
    s.max = std::max(s.max, x);
  }
  s.mean = sum / v.size();
  s.rmse = std::sqrt(sq / v.size());
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  s.median = v[v.size() / 2];
  return s;
}

PoseError PoseErrorOf(const SE3d& truth, const SE3d& estimate) {
  const SE3d e = truth.inverse() * estimate;
  PoseError out;
  out.translation_in_truth = e.translation();
  out.translation_m = out.translation_in_truth.norm();
  out.rotation_deg = SE3d::LogSO3(e.unit_quaternion()).norm() * 180 / M_PI;
  return out;
}

Result<TrajectoryErrors> EvaluateTrajectory(const std::vector<TimedPose>& gt, const std::vector<TimedPose>& est,
                                            const EvalOptions& o) {
  if (o.delta < 1) return absl::InvalidArgumentError("eval: delta must be >= 1");
  // Association: each estimate to the nearest ground truth within max_time_difference.
  std::vector<TimedPose> g = gt;
  std::sort(g.begin(), g.end(), [](const TimedPose& a, const TimedPose& b) { return a.stamp < b.stamp; });
  std::vector<std::pair<SE3d, SE3d>> pairs;  // (gt, est)
  for (const TimedPose& e : est) {
    auto it = std::lower_bound(g.begin(), g.end(), e.stamp, [](const TimedPose& a, double t) { return a.stamp < t; });
    const TimedPose* best = nullptr;
    double best_dt = o.max_time_difference;
    for (auto c : {it, it == g.begin() ? it : it - 1}) {
      if (c == g.end()) continue;
      const double dt = std::abs(c->stamp - e.stamp);
      if (dt <= best_dt) {
        best_dt = dt;
        best = &*c;
      }
    }
    if (best) pairs.emplace_back(SE3d::FromPose(best->pose), SE3d::FromPose(e.pose));
  }
  if (pairs.size() < 2) {
    return absl::InvalidArgumentError("eval: " + std::to_string(pairs.size()) +
                                      " poses associated (need 2; check the time stamps)");
  }
  TrajectoryErrors r;
  r.matched = pairs.size();
  std::vector<Eigen::Vector3d> a, b;
  for (const auto& [q, p] : pairs) {
    a.push_back(q.translation());
    b.push_back(p.translation());
  }
  if (o.align) {
    // T_gt_est: the estimate's positions onto the ground truth's (a straight drive is aligned
    // along its line).
    SM_ASSIGN_OR_RETURN(r.alignment, HornAbsoluteOrientation(b, a, {}, DegeneratePoints::kAnyMinimiser));
  }
  std::vector<double> te, re;
  for (const auto& [q, p] : pairs) {
    const PoseError err = PoseErrorOf(q, r.alignment * p);
    te.push_back(err.translation_m);
    re.push_back(err.rotation_deg);
  }
  r.ate_m = Stats(te);
  r.ate_rot_deg = Stats(re);
  std::vector<double> rt, rr;
  for (size_t i = 0; i + o.delta < pairs.size(); ++i) {
    const SE3d dq = pairs[i].first.inverse() * pairs[i + o.delta].first;
    const SE3d dp = pairs[i].second.inverse() * pairs[i + o.delta].second;
    const PoseError e = PoseErrorOf(dq, dp);
    rt.push_back(e.translation_m);
    rr.push_back(e.rotation_deg);
  }
  r.rpe_trans_m = Stats(rt);
  r.rpe_rot_deg = Stats(rr);
  return r;
}

}  // namespace spheremap::localizer
