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
  // One coarse registration of candidate k from T_ref_cur (the camera's pose in the sphere); kept
  // when its residual MAD is the candidate's lowest so far (the score: lowest for the sphere, and
  // start, that explains the image; a wrong sphere leaves large residuals everywhere).
  auto try_start = [&](size_t k, const SE3d& T_ref_cur) {
    const RegistrationResult r = Register(*candidates[k].reference, current, T_ref_cur.inverse(), o.coarse);
    if (r.status == RegistrationStatus::kFailed || r.num_valid < o.min_points || r.residual_mad >= out.scores[k]) {
      return false;
    }
    out.scores[k] = r.residual_mad;
    coarse_pose[k] = r.T_cur_ref;
    return true;
  };
  // The camera at `position` in the sphere, turned by `yaw` about the sphere's y.
  auto start = [](double yaw, const Eigen::Vector3d& position) {
    return SE3d(Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY())), position);
  };
  std::vector<double> best_yaw(candidates.size(), 0.0);
  const int headings = std::max(1, o.headings);
  // Candidates are independent (each writes only its own score, pose and yaw; Register keeps its
  // scratch per thread): registered in parallel, the result is the one of a single thread.
  const int threads = std::max(1, o.threads);
  const int n = static_cast<int>(candidates.size());
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1) if (threads > 1)
  for (int k = 0; k < n; ++k) {
    const auto& yaws = candidates[k].yaws;
    const int tries = yaws.empty() ? headings : static_cast<int>(yaws.size());
    for (int h = 0; h < tries; ++h) {
      const double yaw = yaws.empty() ? 2 * M_PI * h / headings : yaws[h];
      if (try_start(k, start(yaw, candidates[k].position))) best_yaw[k] = yaw;
    }
  }
  // The candidates that registered, best coarse score first.
  auto by_score = [&] {
    std::vector<size_t> order;
    for (size_t k = 0; k < candidates.size(); ++k) {
      if (std::isfinite(out.scores[k])) order.push_back(k);
    }
    std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return out.scores[a] < out.scores[b]; });
    return order;
  };
  // The best candidates again from the offsets, at their best heading.
  if (!o.offsets.empty() && o.offset_candidates > 0) {
    std::vector<size_t> order = by_score();
    order.resize(std::min<size_t>(order.size(), o.offset_candidates));
    const int m = static_cast<int>(order.size());
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1) if (threads > 1)
    for (int i = 0; i < m; ++i) {
      const size_t k = order[i];
      for (const Eigen::Vector3d& offset : o.offsets) try_start(k, start(best_yaw[k], candidates[k].position + offset));
    }
  }
  const std::vector<size_t> order = by_score();
  if (order.empty()) {
    out.registration.message = "no candidate sphere registered at the coarsest level";
    return out;
  }
  out.refined_scores.assign(candidates.size(), std::numeric_limits<double>::infinity());
  const int refine = static_cast<int>(std::min(order.size(), static_cast<size_t>(std::max(1, o.refine_candidates))));
  std::vector<RegistrationResult> refined(refine);
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1) if (threads > 1)
  for (int i = 0; i < refine; ++i) {
    const size_t k = order[i];
    // The candidate from the 26 neighbours of its coarse position.
    if (o.local_step > 0) {
      const SE3d centre = coarse_pose[k].inverse();  // T_ref_cur
      for (int c = 0; c < 27; ++c) {
        const Eigen::Vector3d step(c / 9 - 1, c / 3 % 3 - 1, c % 3 - 1);  // x slowest, as first measured
        if (c != 13) try_start(k, SE3d(centre.unit_quaternion(), centre.translation() + o.local_step * step));
      }
    }
    refined[i] = Register(*candidates[k].reference, current, coarse_pose[k], o.fine);
  }
  // The best in the order of the coarse scores.
  for (int i = 0; i < refine; ++i) {
    const size_t k = order[i];
    RegistrationResult& r = refined[i];
    const bool better = r.converged() && (out.best < 0 || !out.registration.converged() ||
                                          r.residual_mad < out.registration.residual_mad);
    if (r.converged()) out.refined_scores[k] = r.residual_mad;
    if (out.best < 0 || better) {
      out.best = static_cast<int>(k);
      out.registration = std::move(r);
    }
  }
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
