#include "core/types.h"

#include <cmath>
#include <limits>

namespace spheremap {

bool Pose::IsValid() const {
  if (!translation.allFinite() || !rotation.coeffs().allFinite()) return false;
  return std::abs(rotation.norm() - 1.0) < 1e-6;
}

Eigen::Quaterniond CanonicalRotation(const Eigen::Quaterniond& q) {
  return std::abs(q.squaredNorm() - 1.0) <= 4 * std::numeric_limits<double>::epsilon() ? q : q.normalized();
}

Pose LevelCameraPose(const Eigen::Vector3d& position, double heading) {
  // Columns of R_world_camera: camera x (right), y (down), z (forward) in the world.
  Eigen::Matrix3d R;
  R.col(0) = Eigen::Vector3d(std::sin(heading), -std::cos(heading), 0);
  R.col(1) = Eigen::Vector3d(0, 0, -1);
  R.col(2) = Eigen::Vector3d(std::cos(heading), std::sin(heading), 0);
  Pose p;
  p.rotation = Eigen::Quaterniond(R).normalized();
  p.translation = position;
  return p;
}

Pose Pose::Inverse() const {
  Pose out;
  out.rotation = rotation.conjugate();
  out.translation = -(out.rotation * translation);
  return out;
}

Pose Pose::operator*(const Pose& other) const {
  Pose out;
  out.rotation = (rotation * other.rotation).normalized();
  out.translation = rotation * other.translation + translation;
  return out;
}

Eigen::Matrix4d Pose::Matrix() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = rotation.toRotationMatrix();
  m.topRightCorner<3, 1>() = translation;
  return m;
}

CameraModel CameraModel::Equirectangular(int width, int height) {
  CameraModel c;
  c.kind = CameraKind::kEquirectangular;
  c.width = width;
  c.height = height;
  return c;
}

CameraModel CameraModel::Pinhole(int width, int height, double fx, double fy, double cx, double cy) {
  CameraModel c;
  c.kind = CameraKind::kPinhole;
  c.width = width;
  c.height = height;
  c.fx = fx;
  c.fy = fy;
  c.cx = cx;
  c.cy = cy;
  return c;
}

// Equirectangular mapping (docs/CONVENTIONS.md): the pixel whose index is (u, v) has its centre at
// image coordinates (u, v), longitude = 2*pi*(u + 0.5)/W - pi, latitude = pi/2 - pi*(v + 0.5)/H,
// ray = (cos(lat) sin(lon), -sin(lat), cos(lat) cos(lon)).
Eigen::Vector3d CameraModel::Ray(double u, double v) const {
  if (kind == CameraKind::kEquirectangular) {
    const double lon = 2.0 * M_PI * (u + 0.5) / width - M_PI;
    const double lat = M_PI / 2.0 - M_PI * (v + 0.5) / height;
    const double cl = std::cos(lat);
    return Eigen::Vector3d(cl * std::sin(lon), -std::sin(lat), cl * std::cos(lon));
  }
  return Eigen::Vector3d((u - cx) / fx, (v - cy) / fy, 1.0).normalized();
}

bool CameraModel::Project(const Eigen::Vector3d& p, double* u, double* v) const {
  if (kind == CameraKind::kEquirectangular) {
    const double rxz = std::hypot(p.x(), p.z());
    if (rxz == 0.0 && p.y() == 0.0) return false;
    const double lon = std::atan2(p.x(), p.z());
    const double lat = std::atan2(-p.y(), rxz);
    *u = (lon + M_PI) * width / (2.0 * M_PI) - 0.5;
    *v = (M_PI / 2.0 - lat) * height / M_PI - 0.5;
    return true;
  }
  if (!(p.z() > 0.0)) return false;
  *u = fx * p.x() / p.z() + cx;
  *v = fy * p.y() / p.z() + cy;
  return true;
}

Eigen::Vector3d CameraModel::Unproject(double u, double v, double depth) const {
  if (kind == CameraKind::kEquirectangular) return depth * Ray(u, v);
  return Eigen::Vector3d((u - cx) / fx * depth, (v - cy) / fy * depth, depth);
}

double CameraModel::DepthOf(const Eigen::Vector3d& p) const {
  return kind == CameraKind::kEquirectangular ? p.norm() : p.z();
}

CameraModel CameraModel::AtLevel(int level) const {
  CameraModel c = *this;
  for (int i = 0; i < level; ++i) {
    c.width /= 2;
    c.height /= 2;
    if (c.kind == CameraKind::kPinhole) {
      // Pixel centres at integers: a level-(l+1) pixel covers two level-l pixels.
      c.fx *= 0.5;
      c.fy *= 0.5;
      c.cx = (c.cx + 0.5) * 0.5 - 0.5;
      c.cy = (c.cy + 0.5) * 0.5 - 0.5;
    }
  }
  return c;
}

bool CameraModel::IsValid() const {
  if (width <= 0 || height <= 0 || width > 65536 || height > 65536) return false;
  if (kind == CameraKind::kEquirectangular) return true;
  if (kind == CameraKind::kPinhole) {
    return std::isfinite(fx) && std::isfinite(fy) && std::isfinite(cx) && std::isfinite(cy) &&
           fx > 0 && fy > 0;
  }
  return false;
}

bool CameraModel::operator==(const CameraModel& o) const {
  return kind == o.kind && width == o.width && height == o.height && fx == o.fx && fy == o.fy &&
         cx == o.cx && cy == o.cy;
}

bool Box3::IsValid() const {
  return min.allFinite() && max.allFinite() && (min.array() <= max.array()).all();
}

}  // namespace spheremap
