#pragma once
// Analytic projection Jacobians of the camera models of mapstore/types.h (the pixel mapping itself
// is defined once there, see docs/CONVENTIONS.md).

#include <vector>

#include <Eigen/Core>

#include "core/types.h"

namespace spheremap {

// d(u, v)/d(p) at a point p in the camera/sphere frame. REQUIRES: camera.Project(p) succeeds.
//   equirectangular: u = (atan2(x, z) + pi) W / 2pi - 0.5,  v = (pi/2 - atan2(-y, rho)) H / pi - 0.5,
//                    rho = sqrt(x^2 + z^2)
//   pinhole:         u = fx x / z + cx,  v = fy y / z + cy
Eigen::Matrix<double, 2, 3> ProjectionJacobian(const CameraModel& camera, const Eigen::Vector3d& p);

// The sines and cosines of each column's longitude and each row's latitude of a width x height
// equirectangular image, as CameraModel::Ray defines them: the ray of pixel (u, v) is
// (cos_lat[v] sin_lon[u], -sin_lat[v], cos_lat[v] cos_lon[u]). Per row and column instead of a
// sincos per pixel (that was a tenth of a sphere's decode). T = float or double.
template <typename T>
struct EquirectAngles {
  std::vector<T> sin_lon, cos_lon, sin_lat, cos_lat;
  void Build(int width, int height);
};

}  // namespace spheremap
