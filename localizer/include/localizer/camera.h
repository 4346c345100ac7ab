#pragma once
// Analytic projection Jacobians of the camera models of mapstore/types.h (the pixel mapping itself
// is defined once there, see docs/CONVENTIONS.md).

#include <Eigen/Core>

#include "mapstore/types.h"

namespace spheremap::localizer {

// d(u, v)/d(p) at a point p in the camera/sphere frame. REQUIRES: camera.Project(p) succeeds.
//   equirectangular: u = (atan2(x, z) + pi) W / 2pi - 0.5,  v = (pi/2 - atan2(-y, rho)) H / pi - 0.5,
//                    rho = sqrt(x^2 + z^2)
//   pinhole:         u = fx x / z + cx,  v = fy y / z + cy
Eigen::Matrix<double, 2, 3> ProjectionJacobian(const CameraModel& camera, const Eigen::Vector3d& p);

}  // namespace spheremap::localizer
