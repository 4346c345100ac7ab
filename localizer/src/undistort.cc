#include "localizer/undistort.h"

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace spheremap::localizer {

struct Undistorter::Maps {
  cv::Mat map1, map2;
};

Undistorter::Undistorter(Undistorter&&) noexcept = default;
Undistorter& Undistorter::operator=(Undistorter&&) noexcept = default;
Undistorter::~Undistorter() = default;

Eigen::Vector2d Distort(const Distortion& d, const Eigen::Vector2d& p) {
  const double x = p.x(), y = p.y(), r2 = x * x + y * y;
  const double radial = 1 + d.k1 * r2 + d.k2 * r2 * r2 + d.k3 * r2 * r2 * r2;
  return {x * radial + 2 * d.p1 * x * y + d.p2 * (r2 + 2 * x * x), y * radial + d.p1 * (r2 + 2 * y * y) + 2 * d.p2 * x * y};
}

Result<Undistorter> Undistorter::Create(const CameraModel& camera, const Distortion& d) {
  if (camera.kind != CameraKind::kPinhole || !camera.IsValid()) {
    return absl::InvalidArgumentError("undistort: needs a valid pinhole camera");
  }
  Undistorter u;
  u.camera_ = camera;
  u.maps_ = std::make_unique<Maps>();
  try {
    const cv::Mat K = (cv::Mat_<double>(3, 3) << camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
    const cv::Mat D = (cv::Mat_<double>(1, 5) << d.k1, d.k2, d.p1, d.p2, d.k3);
    cv::initUndistortRectifyMap(K, D, cv::Mat(), K, cv::Size(camera.width, camera.height), CV_32FC1, u.maps_->map1,
                                u.maps_->map2);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(std::string("undistort: ") + e.what());
  }
  return u;
}

Result<ImageU8> Undistorter::Apply(const ImageU8& in) const {
  if (in.width != camera_.width || in.height != camera_.height) return absl::InvalidArgumentError("undistort: image size");
  ImageU8 out(in.width, in.height, in.channels);
  const int type = in.channels == 3 ? CV_8UC3 : CV_8UC1;
  const cv::Mat src(in.height, in.width, type, const_cast<uint8_t*>(in.data.data()));
  cv::Mat dst(out.height, out.width, type, out.data.data());
  cv::remap(src, dst, maps_->map1, maps_->map2, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  return out;
}

Result<ImageF> Undistorter::ApplyDepth(const ImageF& in) const {
  if (in.width != camera_.width || in.height != camera_.height) return absl::InvalidArgumentError("undistort: depth size");
  ImageF out(in.width, in.height, 1);
  const cv::Mat src(in.height, in.width, CV_32FC1, const_cast<float*>(in.data.data()));
  cv::Mat dst(out.height, out.width, CV_32FC1, out.data.data());
  cv::remap(src, dst, maps_->map1, maps_->map2, cv::INTER_NEAREST, cv::BORDER_CONSTANT);
  return out;
}

}  // namespace spheremap::localizer
