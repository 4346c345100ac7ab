#include "localizer/mapping/loop_detector.h"

#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>

namespace spheremap::localizer {

Result<SphereFeatures> ExtractFeatures(const ImageU8& grey, const ImageF& depth, const CameraModel& camera,
                                       const FeatureOptions& o) {
  if (grey.channels != 1) return absl::InvalidArgumentError("features: the image must be grey");
  if (grey.width != camera.width || grey.height != camera.height || depth.width != grey.width ||
      depth.height != grey.height) {
    return absl::InvalidArgumentError("features: image, depth and camera sizes differ");
  }
  const cv::Mat img(grey.height, grey.width, CV_8UC1, const_cast<uint8_t*>(grey.data.data()));
  cv::Ptr<cv::SIFT> sift = cv::SIFT::create(o.max_features);
  std::vector<cv::KeyPoint> kps;
  cv::Mat desc;
  sift->detectAndCompute(img, cv::noArray(), kps, desc);
  SphereFeatures f;
  f.points.reserve(kps.size());
  f.descriptors.reserve(kps.size() * 128);
  for (size_t i = 0; i < kps.size(); ++i) {
    const int x = std::clamp(static_cast<int>(std::lround(kps[i].pt.x)), 0, grey.width - 1);
    const int y = std::clamp(static_cast<int>(std::lround(kps[i].pt.y)), 0, grey.height - 1);
    const float d = depth.at(x, y);
    if (!(d >= o.min_depth && d <= o.max_depth)) continue;
    f.points.push_back(camera.Unproject(kps[i].pt.x, kps[i].pt.y, d));
    const float* row = desc.ptr<float>(static_cast<int>(i));
    f.descriptors.insert(f.descriptors.end(), row, row + 128);
  }
  return f;
}

Result<LoopMatch> MatchFeatures(const SphereFeatures& query, const SphereFeatures& candidate, const LoopMatchOptions& o) {
  if (query.size() < 2 || candidate.size() < 2) return absl::NotFoundError("loop match: too few features");
  const cv::Mat q(static_cast<int>(query.size()), 128, CV_32F, const_cast<float*>(query.descriptors.data()));
  const cv::Mat c(static_cast<int>(candidate.size()), 128, CV_32F, const_cast<float*>(candidate.descriptors.data()));
  cv::BFMatcher matcher(cv::NORM_L2);
  std::vector<std::vector<cv::DMatch>> knn;
  matcher.knnMatch(q, c, knn, 2);
  std::vector<Eigen::Vector3d> src, dst;
  for (const auto& m : knn) {
    if (m.size() < 2 || m[0].distance >= o.ratio * m[1].distance) continue;
    src.push_back(query.points[m[0].queryIdx]);
    dst.push_back(candidate.points[m[0].trainIdx]);
  }
  LoopMatch r;
  r.matches = static_cast<int>(src.size());
  if (r.matches < o.min_matches) {
    return absl::NotFoundError("loop match: " + std::to_string(r.matches) + " ratio-test matches, fewer than " +
                               std::to_string(o.min_matches));
  }
  SM_ASSIGN_OR_RETURN(r.ransac, RansacAbsoluteOrientation(src, dst, o.ransac));
  return r;
}

}  // namespace spheremap::localizer
