#pragma once
// The points a localiser moving along a predicted path will take as its nearest: which of a set
// of positions (map spheres) are among the k nearest, within `radius`, of some point of the path
// p(t) = position + velocity t, t in [0, horizon_s], and from when. The server's stream planner
// sends those spheres (server/stream_planner.h, nearest_spheres); the client preloads the same
// ones from its disk cache (client/sphere_streamer.h).
// Thread-safety: a pure function.

#include <vector>

#include <Eigen/Core>

namespace spheremap {

struct PathNearestOptions {
  int k = 3;               // nearest points per path point (>= 1)
  double radius = 15;      // metres: farther points are never taken
  double horizon_s = 3;    // seconds of the path
  double step_m = 1.0;     // path points every step_m metres...
  int max_samples = 128;   // ...at most this many (a longer path is sampled more coarsely)
};

// For each of `points`, the first time (s) at which it is among the k nearest of the path point
// then (points sampled from t = 0 on), or -1 when it never is. A zero velocity samples the
// position alone. Ties between equally near points go to the lower index.
std::vector<double> NearestAlongPath(const std::vector<Eigen::Vector3d>& points, const Eigen::Vector3d& position,
                                     const Eigen::Vector3d& velocity, const PathNearestOptions& options = {});

}  // namespace spheremap
