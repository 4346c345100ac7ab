#include "core/camera.h"

#include <cmath>

namespace spheremap {

Eigen::Matrix<double, 2, 3> ProjectionJacobian(const CameraModel& c, const Eigen::Vector3d& p) {
  Eigen::Matrix<double, 2, 3> J;
  if (c.kind == CameraKind::kEquirectangular) {
    const double x = p.x(), y = p.y(), z = p.z();
    const double rho2 = x * x + z * z, rho = std::sqrt(rho2), r2 = rho2 + y * y;
    const double su = c.width / (2 * M_PI), sv = c.height / M_PI;
    J(0, 0) = su * z / rho2;
    J(0, 1) = 0;
    J(0, 2) = -su * x / rho2;
    J(1, 0) = -sv * y * x / (r2 * rho);
    J(1, 1) = sv * rho / r2;
    J(1, 2) = -sv * y * z / (r2 * rho);
    return J;
  }
  const double iz = 1.0 / p.z();
  J << c.fx * iz, 0, -c.fx * p.x() * iz * iz, 0, c.fy * iz, -c.fy * p.y() * iz * iz;
  return J;
}

template <typename T>
void EquirectAngles<T>::Build(int width, int height) {
  sin_lon.resize(size_t(width));
  cos_lon.resize(size_t(width));
  sin_lat.resize(size_t(height));
  cos_lat.resize(size_t(height));
  for (int u = 0; u < width; ++u) {
    const double lon = 2.0 * M_PI * (u + 0.5) / width - M_PI;
    sin_lon[size_t(u)] = T(std::sin(lon));
    cos_lon[size_t(u)] = T(std::cos(lon));
  }
  for (int v = 0; v < height; ++v) {
    const double lat = M_PI / 2.0 - M_PI * (v + 0.5) / height;
    sin_lat[size_t(v)] = T(std::sin(lat));
    cos_lat[size_t(v)] = T(std::cos(lat));
  }
}
template struct EquirectAngles<float>;
template struct EquirectAngles<double>;

}  // namespace spheremap
