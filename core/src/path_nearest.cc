#include "core/path_nearest.h"

#include <algorithm>
#include <cmath>
#include <utility>

namespace spheremap {

std::vector<double> NearestAlongPath(const std::vector<Eigen::Vector3d>& points, const Eigen::Vector3d& position,
                                     const Eigen::Vector3d& velocity, const PathNearestOptions& o) {
  std::vector<double> due(points.size(), -1.0);
  if (points.empty() || o.k < 1 || !(o.radius > 0)) return due;
  const double speed = velocity.allFinite() ? velocity.norm() : 0.0;
  const double horizon = std::isfinite(o.horizon_s) ? std::max(0.0, o.horizon_s) : 0.0;
  const double length = speed * horizon;
  const double step = o.step_m > 0 ? o.step_m : 1.0;
  const int max_samples = std::max(1, o.max_samples);
  const int samples = length > 0 ? 1 + static_cast<int>(std::min<double>(max_samples - 1, std::ceil(length / step))) : 1;
  const size_t k = std::min(static_cast<size_t>(o.k), points.size());
  const double r2 = o.radius * o.radius;
  std::vector<std::pair<double, size_t>> by_distance(points.size());
  for (int i = 0; i < samples; ++i) {
    const double t = samples == 1 ? 0.0 : horizon * i / (samples - 1);
    const Eigen::Vector3d p = position + (samples == 1 ? Eigen::Vector3d::Zero() : Eigen::Vector3d(velocity * t));
    for (size_t j = 0; j < points.size(); ++j) by_distance[j] = {(points[j] - p).squaredNorm(), j};
    std::partial_sort(by_distance.begin(), by_distance.begin() + static_cast<long>(k), by_distance.end());
    for (size_t j = 0; j < k && by_distance[j].first <= r2; ++j) {
      double& d = due[by_distance[j].second];
      if (d < 0) d = t;
    }
  }
  return due;
}

}  // namespace spheremap
