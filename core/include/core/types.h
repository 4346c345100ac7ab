#pragma once
// The base layer's plain data types, shared by every layer: rigid transforms (Pose), camera models
// (equirectangular spheres, pinhole key-frames and cameras: the pixel mapping is defined here, once)
// and owning images, and axis-aligned boxes.
// Conventions (frames, pose direction, pixel mapping, depth meaning) are in docs/CONVENTIONS.md.
// Thread-safety: plain values; no internal synchronisation.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace spheremap {

// A rigid transform `T_a_b`: maps coordinates in frame b into frame a (p_a = R p_b + t).
// A sphere's pose is T_world_sphere. Lie-group operations live in core/se3.h.
struct Pose {
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();  // unit, (x y z w)

  static Pose Identity() { return Pose(); }
  // True when every component is finite and the quaternion has unit norm (within 1e-6).
  bool IsValid() const;
  Pose Inverse() const;
  Pose operator*(const Pose& other) const;
  Eigen::Vector3d operator*(const Eigen::Vector3d& p) const { return rotation * p + translation; }
  Eigen::Matrix4d Matrix() const;
};

// q normalised, unless it already is to rounding: idempotent (normalising a normalised quaternion
// again can move its last bits, so a pose read back, sent and stored again would differ from the
// one it came from). Stores and conversions of poses use it.
Eigen::Quaterniond CanonicalRotation(const Eigen::Quaterniond& q);

// The pose of a camera on a level rig (docs/CONVENTIONS.md: camera x right, y down, z forward;
// world z up) at `position`, looking along `heading` (radians in the world x-y plane, 0 = +x).
Pose LevelCameraPose(const Eigen::Vector3d& position, double heading);

// Camera model of a sphere or key-frame.
// Values are part of the persistent format: never renumber.
enum class CameraKind : uint8_t {
  kEquirectangular = 1,  // full sphere, W x H, see docs/CONVENTIONS.md
  kPinhole = 2,          // partial sphere: an undistorted pinhole key-frame
};

struct CameraModel {
  CameraKind kind = CameraKind::kEquirectangular;
  int width = 0;
  int height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;  // pinhole only

  static CameraModel Equirectangular(int width, int height);
  static CameraModel Pinhole(int width, int height, double fx, double fy, double cx, double cy);

  // Unit ray (in the camera/sphere frame) through pixel coordinates (u, v); pixel centres are at
  // integer + 0.5. For a pinhole the ray is normalised (unit length).
  Eigen::Vector3d Ray(double u, double v) const;
  // Projects a point in the camera/sphere frame to pixel coordinates; false when the point is
  // behind a pinhole camera or at the centre of a sphere. Bounds are not checked.
  bool Project(const Eigen::Vector3d& p, double* u, double* v) const;
  // The 3-D point of pixel (u, v) with the stored depth value: range along the ray for a sphere,
  // z-depth for a pinhole (docs/CONVENTIONS.md).
  Eigen::Vector3d Unproject(double u, double v, double depth) const;
  // Depth value a point would have in this camera (range for a sphere, z for a pinhole).
  double DepthOf(const Eigen::Vector3d& p) const;
  // The model of pyramid level `level` (each level halves the size).
  CameraModel AtLevel(int level) const;
  bool IsValid() const;
  bool operator==(const CameraModel& o) const;
};

// An owning, row-major, interleaved image.
template <typename T>
struct Image {
  int width = 0;
  int height = 0;
  int channels = 1;
  std::vector<T> data;

  Image() = default;
  Image(int w, int h, int c = 1, T fill = T()) : width(w), height(h), channels(c), data(size_t(w) * h * c, fill) {}
  bool empty() const { return data.empty(); }
  size_t pixels() const { return size_t(width) * height; }
  T& at(int x, int y, int c = 0) { return data[(size_t(y) * width + x) * channels + c]; }
  const T& at(int x, int y, int c = 0) const { return data[(size_t(y) * width + x) * channels + c]; }
  bool operator==(const Image& o) const {
    return width == o.width && height == o.height && channels == o.channels && data == o.data;
  }
};
using ImageU8 = Image<uint8_t>;   // intensity (1 channel) or RGB (3 channels, R G B order)
using ImageU16 = Image<uint16_t>;
using ImageF = Image<float>;      // depth in metres (0 = unknown)

struct Box3 {
  Eigen::Vector3d min = Eigen::Vector3d::Constant(-1e300);
  Eigen::Vector3d max = Eigen::Vector3d::Constant(1e300);
  bool Contains(const Eigen::Vector3d& p) const {
    return (p.array() >= min.array()).all() && (p.array() <= max.array()).all();
  }
  bool IsValid() const;
};

}  // namespace spheremap
