#include "localizer/relocalise.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace spheremap::localizer {

RelocaliseResult Relocalise(const std::vector<RelocaliseCandidate>& candidates, const CurrentFrame& current,
                            const RelocaliseOptions& o) {
  RelocaliseResult out;
  out.scores.assign(candidates.size(), std::numeric_limits<double>::infinity());
  std::vector<SE3d> coarse_pose(candidates.size());
  std::vector<double> best_yaw(candidates.size(), 0.0);
  const int headings = std::max(1, o.headings);
  for (size_t k = 0; k < candidates.size(); ++k) {
    const auto& yaws = candidates[k].yaws;
    const int tries = yaws.empty() ? headings : static_cast<int>(yaws.size());
    for (int h = 0; h < tries; ++h) {
      // T_cur_ref: the camera at the sphere's centre, turned by the heading about the sphere's y
      // (R_cur_ref = R_ref_cur^T, so a yaw of the camera in the reference is -yaw here).
      SE3d::Tangent x = SE3d::Tangent::Zero();
      const double yaw = yaws.empty() ? 2 * M_PI * h / headings : yaws[h];
      x[4] = -yaw;
      const RegistrationResult r = Register(*candidates[k].reference, current, SE3d::exp(x), o.coarse);
      if (r.status == RegistrationStatus::kFailed || r.num_valid < o.min_points) continue;
      // Residual MAD at the coarse level: lowest for the sphere (and heading) that explains the
      // image; a wrong sphere leaves large residuals everywhere.
      const double score = r.residual_mad;
      if (score < out.scores[k]) {
        out.scores[k] = score;
        coarse_pose[k] = r.T_cur_ref;
        best_yaw[k] = yaw;
      }
    }
  }
  // The best candidates again from the offsets, at their best heading.
  if (!o.offsets.empty() && o.offset_candidates > 0) {
    std::vector<size_t> order;
    for (size_t k = 0; k < candidates.size(); ++k) {
      if (std::isfinite(out.scores[k])) order.push_back(k);
    }
    std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return out.scores[a] < out.scores[b]; });
    order.resize(std::min<size_t>(order.size(), o.offset_candidates));
    for (size_t k : order) {
      for (const Eigen::Vector3d& offset : o.offsets) {
        const SE3d T_ref_cur(Eigen::Quaterniond(Eigen::AngleAxisd(best_yaw[k], Eigen::Vector3d::UnitY())), offset);
        const RegistrationResult r = Register(*candidates[k].reference, current, T_ref_cur.inverse(), o.coarse);
        if (r.status == RegistrationStatus::kFailed || r.num_valid < o.min_points) continue;
        if (r.residual_mad < out.scores[k]) {
          out.scores[k] = r.residual_mad;
          coarse_pose[k] = r.T_cur_ref;
        }
      }
    }
  }
  double best = std::numeric_limits<double>::infinity();
  for (size_t k = 0; k < candidates.size(); ++k) {
    if (out.scores[k] < best) {
      best = out.scores[k];
      out.best = static_cast<int>(k);
    }
  }
  if (out.best < 0) {
    out.registration.message = "no candidate sphere registered at the coarsest level";
    return out;
  }
  if (o.local_step > 0) {
    const SE3d start = coarse_pose[out.best].inverse();  // T_ref_cur
    for (int a = -1; a <= 1; ++a) {
      for (int b = -1; b <= 1; ++b) {
        for (int c = -1; c <= 1; ++c) {
          if (a == 0 && b == 0 && c == 0) continue;
          const SE3d T_ref_cur(start.unit_quaternion(), start.translation() + o.local_step * Eigen::Vector3d(a, b, c));
          const RegistrationResult r = Register(*candidates[out.best].reference, current, T_ref_cur.inverse(), o.coarse);
          if (r.status == RegistrationStatus::kFailed || r.num_valid < o.min_points) continue;
          if (r.residual_mad < out.scores[out.best]) {
            out.scores[out.best] = r.residual_mad;
            coarse_pose[out.best] = r.T_cur_ref;
          }
        }
      }
    }
  }
  out.registration = Register(*candidates[out.best].reference, current, coarse_pose[out.best], o.fine);
  out.T_world_cur = candidates[out.best].T_world_ref * out.registration.T_cur_ref.inverse();
  return out;
}

RelocaliseOptions RelocaliseOptionsForLevels(int levels) {
  RelocaliseOptions o;
  levels = std::max(2, levels);
  o.coarse.iterations.assign(levels, 0);
  o.coarse.iterations[levels - 1] = 15;
  o.coarse.iterations[levels - 2] = 10;
  o.fine.iterations.assign(levels, 0);
  const int fine[] = {30, 20, 20};
  for (int l = 0; l < levels - 1; ++l) o.fine.iterations[l] = fine[std::min(l, 2)];
  return o;
}

}  // namespace spheremap::localizer
