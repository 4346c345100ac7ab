#pragma once
// Pinhole inputs with radial-tangential (Brown-Conrady, OpenCV's k1 k2 p1 p2 k3) distortion are
// undistorted once per frame into an ideal pinhole with the same intrinsics; the registration then
// only ever sees ideal pinholes. The remap tables are built once (OpenCV).
// Thread-safety: Apply* are const and reentrant.

#include <memory>

#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::localizer {

struct Distortion {
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0;
  bool IsZero() const { return k1 == 0 && k2 == 0 && p1 == 0 && p2 == 0 && k3 == 0; }
};

// Applies the distortion model to a normalised image point (x, y) = ((u - cx)/fx, (v - cy)/fy).
Eigen::Vector2d Distort(const Distortion& d, const Eigen::Vector2d& xy);

class Undistorter {
 public:
  // `camera` is the distorted camera's intrinsics; the output camera is the same K without distortion.
  static Result<Undistorter> Create(const CameraModel& camera, const Distortion& distortion);
  Undistorter(Undistorter&&) noexcept;
  Undistorter& operator=(Undistorter&&) noexcept;
  ~Undistorter();

  const CameraModel& camera() const { return camera_; }
  // Bilinear for images; nearest-neighbour for depth (never blends two surfaces).
  Result<ImageU8> Apply(const ImageU8& distorted) const;
  Result<ImageF> ApplyDepth(const ImageF& distorted) const;

 private:
  Undistorter() = default;
  struct Maps;
  CameraModel camera_;
  std::unique_ptr<Maps> maps_;
};

}  // namespace spheremap::localizer
