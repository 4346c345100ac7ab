#include "localizer/vo/stereo_vo.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <optional>
#include <opencv2/features2d.hpp>
#include <opencv2/video/tracking.hpp>

#include "localizer/geometry/absolute_orientation.h"

namespace spheremap::localizer {
namespace {

cv::Mat Wrap(const ImageU8& img) { return cv::Mat(img.height, img.width, CV_8UC1, const_cast<uint8_t*>(img.data.data())); }

int WindowOf(const Eigen::Vector2f& p, int width, int height, const BucketingOptions& o) {
  const int cx = std::clamp(static_cast<int>(p.x() * o.cols / width), 0, o.cols - 1);
  const int cy = std::clamp(static_cast<int>(p.y() * o.rows / height), 0, o.rows - 1);
  return cy * o.cols + cx;
}

// Stereo depth error grows with depth: threshold at the point's range.
double Threshold(const StereoVoOptions& o, const Eigen::Vector3d& p) { return o.ransac_threshold * (1.0 + 0.02 * p.squaredNorm()); }

}  // namespace

std::vector<Eigen::Vector2f> DetectBucketed(const ImageU8& grey, const BucketingOptions& o, std::vector<int>* thresholds,
                                            const std::vector<Eigen::Vector2f>& existing) {
  const int windows = o.cols * o.rows;
  if (static_cast<int>(thresholds->size()) != windows) thresholds->assign(windows, o.initial_threshold);
  std::vector<int> have(windows, 0);
  for (const auto& p : existing) ++have[WindowOf(p, grey.width, grey.height, o)];
  const cv::Mat img = Wrap(grey);
  std::vector<Eigen::Vector2f> out;
  const int border = 8;  // room for the SAD patch and the LK window's centre
  for (int wy = 0; wy < o.rows; ++wy) {
    for (int wx = 0; wx < o.cols; ++wx) {
      const int w = wy * o.cols + wx;
      const int want = o.per_window - have[w];
      if (want <= 0) continue;
      const int x0 = std::max(border, wx * grey.width / o.cols), x1 = std::min(grey.width - border, (wx + 1) * grey.width / o.cols);
      const int y0 = std::max(border, wy * grey.height / o.rows), y1 = std::min(grey.height - border, (wy + 1) * grey.height / o.rows);
      if (x1 - x0 < 8 || y1 - y0 < 8) continue;
      std::vector<cv::KeyPoint> kps;
      cv::FAST(img(cv::Rect(x0, y0, x1 - x0, y1 - y0)), kps, (*thresholds)[w], true);
      // Adapt the window's threshold towards the wanted count (steady features per window).
      int& th = (*thresholds)[w];
      if (static_cast<int>(kps.size()) < o.per_window) {
        th = std::max(o.min_threshold, th - 1 - th / 5);
      } else if (static_cast<int>(kps.size()) > 3 * o.per_window) {
        th = std::min(o.max_threshold, th + 1 + th / 5);
      }
      std::sort(kps.begin(), kps.end(), [](const cv::KeyPoint& a, const cv::KeyPoint& b) { return a.response > b.response; });
      int taken = 0;
      for (const auto& k : kps) {
        if (taken >= want) break;
        const Eigen::Vector2f p(k.pt.x + x0, k.pt.y + y0);
        bool near = false;
        for (const auto& e : existing) near = near || (e - p).squaredNorm() < 25.f;
        for (size_t i = out.size() - std::min<size_t>(out.size(), taken); i < out.size() && !near; ++i) {
          near = (out[i] - p).squaredNorm() < 25.f;
        }
        if (near) continue;
        out.push_back(p);
        ++taken;
      }
    }
  }
  return out;
}

StereoMatch MatchAndTriangulate(const ImageU8& left, const ImageU8& right, const StereoCamera& cam, float u, float v,
                                const StereoVoOptions& o) {
  StereoMatch m;
  const int r = o.patch_radius;
  const int xu = static_cast<int>(std::lround(u)), yv = static_cast<int>(std::lround(v));
  if (yv - r < 0 || yv + r >= left.height || xu - r < 0 || xu + r >= left.width) return m;
  const int dmin = std::max(0, static_cast<int>(std::floor(o.min_disparity)) - 1);
  const int dmax = std::min(static_cast<int>(o.max_disparity), xu - r);
  if (dmax <= dmin + 2) return m;
  // Texture check: a flat patch matches anywhere.
  double mean = 0, var = 0;
  for (int dy = -r; dy <= r; ++dy) {
    for (int dx = -r; dx <= r; ++dx) mean += left.at(xu + dx, yv + dy);
  }
  const int np = (2 * r + 1) * (2 * r + 1);
  mean /= np;
  for (int dy = -r; dy <= r; ++dy) {
    for (int dx = -r; dx <= r; ++dx) var += (left.at(xu + dx, yv + dy) - mean) * (left.at(xu + dx, yv + dy) - mean);
  }
  if (var / np < 9.0) return m;
  thread_local std::vector<int> sad;
  sad.assign(dmax + 1, std::numeric_limits<int>::max());
  int best = -1;
  for (int d = dmin; d <= dmax; ++d) {
    int s = 0;
    for (int dy = -r; dy <= r; ++dy) {
      const uint8_t* lrow = &left.data[static_cast<size_t>(yv + dy) * left.width + xu - r];
      const uint8_t* rrow = &right.data[static_cast<size_t>(yv + dy) * right.width + xu - d - r];
      for (int dx = 0; dx <= 2 * r; ++dx) s += std::abs(int(lrow[dx]) - int(rrow[dx]));
    }
    sad[d] = s;
    if (best < 0 || s < sad[best]) best = d;
  }
  if (best <= dmin || best >= dmax) return m;  // at the edge of the search: no sub-pixel, likely wrong
  // Uniqueness: the best away from its neighbours must be clearly worse.
  int second = std::numeric_limits<int>::max();
  for (int d = dmin; d <= dmax; ++d) {
    if (std::abs(d - best) > 1) second = std::min(second, sad[d]);
  }
  if (sad[best] > 0.85 * second) return m;
  const double s0 = sad[best - 1], s1 = sad[best], s2 = sad[best + 1];
  const double denom = s0 - 2 * s1 + s2;
  const double sub = denom > 0 ? 0.5 * (s0 - s2) / denom : 0.0;
  double disparity = best + std::clamp(sub, -0.5, 0.5);
  // Sub-pixel refinement beyond the parabola (which locks towards integers): 1-D Lucas-Kanade on
  // the patch, R sampled bilinearly at x - d, Gauss-Newton on d.
  for (int it = 0; it < 5; ++it) {
    double num = 0, den = 0;
    for (int dy = -r; dy <= r; ++dy) {
      const uint8_t* lrow = &left.data[static_cast<size_t>(yv + dy) * left.width];
      const uint8_t* rrow = &right.data[static_cast<size_t>(yv + dy) * right.width];
      for (int dx = -r; dx <= r; ++dx) {
        const double xr = xu + dx - disparity;
        const int x0 = static_cast<int>(std::floor(xr));
        if (x0 < 1 || x0 + 2 >= right.width) return m;
        const double a = xr - x0;
        const double rv = (1 - a) * rrow[x0] + a * rrow[x0 + 1];
        const double g = 0.5 * ((1 - a) * (rrow[x0 + 1] - rrow[x0 - 1]) + a * (rrow[x0 + 2] - rrow[x0]));  // dR/dx
        const double e = lrow[xu + dx] - rv;
        // e(d) = L - R(x - d): de/dd = +g.
        num += g * e;
        den += g * g;
      }
    }
    if (den < 1e-6) break;
    const double step = -num / den;
    disparity += std::clamp(step, -0.5, 0.5);
    if (std::abs(step) < 1e-3) break;
  }
  if (std::abs(disparity - best) > 1.5) return m;  // the refinement ran away: not this match
  if (disparity < o.min_disparity) return m;
  m.disparity = disparity;
  const double Z = cam.fx * cam.baseline / disparity;
  m.point = Eigen::Vector3d((u - cam.cx) * Z / cam.fx, (v - cam.cy) * Z / cam.fy, Z);
  m.ok = true;
  return m;
}

Eigen::Matrix<double, 6, 6> StereoVo::RefineReprojection(const std::vector<Eigen::Vector3d>& cur_points,
                                                         const std::vector<Eigen::Vector3d>& prev_points,
                                                         const std::vector<Observation>& cur_obs,
                                                         const std::vector<Observation>& prev_obs, SE3d* T_prev_cur,
                                                         double* mean_square) const {
  using Mat6 = Eigen::Matrix<double, 6, 6>;
  using Vec6 = Eigen::Matrix<double, 6, 1>;
  const double fx = cam_.fx, fy = cam_.fy, cx = cam_.cx, cy = cam_.cy, B = cam_.baseline;
  Mat6 H = Mat6::Zero();
  double ss = 0;
  size_t used = 0;
  // Residuals of a point X (camera frame) against an observation, and d(residual)/dX.
  auto project = [&](const Eigen::Vector3d& X, const Observation& ob, Eigen::Vector3d* r, Eigen::Matrix3d* J) {
    if (X.z() < 0.1) return false;
    const double iz = 1.0 / X.z();
    const double u = fx * X.x() * iz + cx, v = fy * X.y() * iz + cy, ur = fx * (X.x() - B) * iz + cx;
    *r = Eigen::Vector3d(u - ob.uv.x(), v - ob.uv.y(), ur - (ob.uv.x() - ob.disparity));
    *J << fx * iz, 0, -fx * X.x() * iz * iz,  //
        0, fy * iz, -fy * X.y() * iz * iz,    //
        fx * iz, 0, -fx * (X.x() - B) * iz * iz;
    return true;
  };
  for (int it = 0; it < o_.refine_iterations; ++it) {
    H.setZero();
    Vec6 g = Vec6::Zero();
    ss = 0;
    used = 0;
    const SE3d T = *T_prev_cur, Ti = T.inverse();
    const Eigen::Matrix3d R = T.unit_quaternion().toRotationMatrix();
    auto accumulate = [&](const Eigen::Vector3d& r, const Eigen::Matrix<double, 3, 6>& J) {
      const double n = r.norm();
      const double w = n <= o_.refine_huber_px ? 1.0 : o_.refine_huber_px / n;
      H += w * J.transpose() * J;
      g += w * J.transpose() * r;
      ss += w * r.squaredNorm();
      ++used;
    };
    for (size_t k = 0; k < cur_points.size(); ++k) {
      Eigen::Vector3d r;
      Eigen::Matrix3d Jp;
      // The point at t-1 in the pair at t: X = exp(-x) T^-1 P_prev, dX/dx = [-I | hat(X)].
      const Eigen::Vector3d Xc = Ti * prev_points[k];
      if (project(Xc, cur_obs[k], &r, &Jp)) {
        Eigen::Matrix<double, 3, 6> dX;
        dX.leftCols<3>() = -Eigen::Matrix3d::Identity();
        dX.rightCols<3>() = SE3d::hat(Xc);
        accumulate(r, Jp * dX);
      }
      // The point at t in the pair at t-1: X = T exp(x) P_cur, dX/dx = R [I | -hat(P_cur)].
      const Eigen::Vector3d Xp = T * cur_points[k];
      if (project(Xp, prev_obs[k], &r, &Jp)) {
        Eigen::Matrix<double, 3, 6> dX;
        dX.leftCols<3>() = R;
        dX.rightCols<3>() = -R * SE3d::hat(cur_points[k]);
        accumulate(r, Jp * dX);
      }
    }
    if (used < 6) break;
    const Vec6 x = H.ldlt().solve(-g);
    if (!x.allFinite()) break;
    *T_prev_cur = T * SE3d::exp(x);
    if (x.head<3>().norm() < 1e-6 && x.tail<3>().norm() < 1e-7) break;
  }
  *mean_square = ss / std::max<size_t>(1, 3 * used - 6);
  return H;
}

double StereoVo::MotionChange(const SE3d& a, const SE3d& b) const {
  const double dt = (a.translation() - b.translation()).norm() / o_.max_motion_change_m;
  const double dr = SE3d::LogSO3(a.unit_quaternion().conjugate() * b.unit_quaternion()).norm() / o_.max_rotation_change;
  return std::max(dt, dr);
}

std::optional<StereoVo::Estimate> StereoVo::EstimateMotion(const std::vector<Eigen::Vector3d>& src,
                                                           const std::vector<Eigen::Vector3d>& dst,
                                                           const std::vector<Observation>& src_obs,
                                                           const std::vector<Observation>& dst_obs,
                                                           const std::vector<double>& thresholds,
                                                           const std::vector<double>& weights,
                                                           const std::vector<uint8_t>& subset) const {
  // The correspondences used (all, or `subset`).
  std::vector<Eigen::Vector3d> s, d;
  std::vector<Observation> so, dobs;
  std::vector<double> th, w;
  for (size_t k = 0; k < src.size(); ++k) {
    if (!subset.empty() && !subset[k]) continue;
    s.push_back(src[k]);
    d.push_back(dst[k]);
    so.push_back(src_obs[k]);
    dobs.push_back(dst_obs[k]);
    th.push_back(thresholds[k]);
    w.push_back(weights[k]);
  }
  RansacOptions ro;
  ro.iterations = o_.ransac_iterations;
  ro.min_inliers = o_.min_inliers;
  ro.band = o_.ransac_band;
  ro.point_thresholds = &th;
  ro.weights = &w;
  auto ransac = RansacAbsoluteOrientation(s, d, ro);
  if (!ransac.ok()) return std::nullopt;
  Estimate e;
  e.motion = ransac->T_dst_src;  // Horn on the inliers with the weights
  e.inliers = ransac->inliers;
  // Only the inliers from here on.
  size_t m = 0;
  for (size_t k = 0; k < s.size(); ++k) {
    if (!ransac->inlier[k]) continue;
    s[m] = s[k];
    d[m] = d[k];
    so[m] = so[k];
    dobs[m] = dobs[k];
    w[m] = w[k];
    ++m;
  }
  s.resize(m);
  d.resize(m);
  so.resize(m);
  dobs.resize(m);
  w.resize(m);
  Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
  double sigma2 = 0;
  bool refined = false;
  if (o_.refine_iterations > 0) {
    SE3d T = e.motion;
    double ms = 0;
    const Eigen::Matrix<double, 6, 6> Hr = RefineReprojection(s, d, so, dobs, &T, &ms);
    // A refinement that ran away from Horn's motion (a bad linearisation) is not taken.
    if ((T.translation() - e.motion.translation()).norm() < 0.5 + 0.2 * e.motion.translation().norm()) {
      e.motion = T;
      H = Hr;
      sigma2 = ms;
      refined = true;
    }
  }
  if (!refined) {
    // Covariance from the inliers' 3-D residuals: e = P_prev - T exp(x) P_cur, de/dx = -R [I | -hat(P_cur)].
    double ss = 0;
    const Eigen::Matrix3d R = e.motion.unit_quaternion().toRotationMatrix();
    for (size_t k = 0; k < m; ++k) {
      ss += (d[k] - e.motion * s[k]).squaredNorm();
      Eigen::Matrix<double, 3, 6> J;
      J.leftCols<3>() = -R;
      J.rightCols<3>() = R * SE3d::hat(s[k]);
      H += w[k] * J.transpose() * J;
    }
    sigma2 = ss / std::max<size_t>(1, 3 * m - 6);
  }
  e.covariance = sigma2 * H.ldlt().solve(Eigen::Matrix<double, 6, 6>::Identity());
  return e;
}

StereoVo::StereoVo(const StereoCamera& camera, const StereoVoOptions& options, const SE3d& T_world_first)
    : cam_(camera), o_(options), T_world_(T_world_first) {}

void StereoVo::Redetect(const ImageU8& left, const ImageU8& right) {
  std::vector<Eigen::Vector2f> existing;
  for (const auto& f : features_) existing.push_back(f.uv);
  for (const auto& p : DetectBucketed(left, o_.bucketing, &thresholds_, existing)) {
    const StereoMatch m = MatchAndTriangulate(left, right, cam_, p.x(), p.y(), o_);
    if (!m.ok) continue;
    Feature f;
    f.uv = p;
    f.point = m.point;
    f.disparity = m.disparity;
    f.has_point = true;
    features_.push_back(std::move(f));
  }
}

Result<StereoVoStep> StereoVo::Track(const ImageU8& left, const ImageU8& right) {
  if (left.channels != 1 || right.channels != 1 || left.width != cam_.width || left.height != cam_.height ||
      right.width != cam_.width || right.height != cam_.height) {
    return absl::InvalidArgumentError("stereo VO: the pair must be grey images of the camera's size");
  }
  StereoVoStep step;
  if (!started_) {
    Redetect(left, right);
    prev_left_ = left;
    started_ = true;
    step.first = true;
    step.ok = true;
    step.T_world_cur = T_world_;
    step.features = static_cast<int>(features_.size());
    return step;
  }
  // Track the features t-1 -> t (and back, for the forward-backward check).
  std::vector<cv::Point2f> p0, p1, pb;
  for (const auto& f : features_) p0.emplace_back(f.uv.x(), f.uv.y());
  std::vector<uint8_t> st1, stb;
  std::vector<float> err;
  const cv::Size win(o_.lk_window, o_.lk_window);
  if (!p0.empty()) {
    cv::calcOpticalFlowPyrLK(Wrap(prev_left_), Wrap(left), p0, p1, st1, err, win, o_.lk_levels);
    cv::calcOpticalFlowPyrLK(Wrap(left), Wrap(prev_left_), p1, pb, stb, err, win, o_.lk_levels);
  }
  std::vector<Feature> kept;
  std::vector<Eigen::Vector3d> src, dst;  // src: at t, dst: at t-1
  std::vector<Observation> src_obs, dst_obs;
  std::vector<size_t> which;
  for (size_t i = 0; i < features_.size(); ++i) {
    if (!st1[i] || !stb[i]) continue;
    if (std::hypot(pb[i].x - p0[i].x, pb[i].y - p0[i].y) > o_.lk_max_fb_error) continue;
    if (p1[i].x < 8 || p1[i].y < 8 || p1[i].x >= cam_.width - 8 || p1[i].y >= cam_.height - 8) continue;
    Feature f = features_[i];
    f.uv = Eigen::Vector2f(p1[i].x, p1[i].y);
    const StereoMatch m = MatchAndTriangulate(left, right, cam_, f.uv.x(), f.uv.y(), o_);
    if (m.ok && f.has_point) {
      src.push_back(m.point);
      dst.push_back(f.point);
      src_obs.push_back({f.uv.cast<double>(), m.disparity});
      dst_obs.push_back({Eigen::Vector2d(p0[i].x, p0[i].y), f.disparity});
      which.push_back(kept.size());
    }
    f.has_point = m.ok;
    if (m.ok) {
      f.point = m.point;
      f.disparity = m.disparity;
    }
    kept.push_back(std::move(f));
  }
  step.tracked = static_cast<int>(kept.size());
  SE3d motion = last_motion_;
  // Stereo points are uncertain along depth as Z^2 / (f B): inlier thresholds grow with Z^2, and
  // the refinement weighs each point by the inverse of its depth variance (relative to 5 m) times
  // its motion-consistency weight.
  std::vector<double> thresholds(src.size()), weights(src.size());
  for (size_t k = 0; k < src.size(); ++k) {
    thresholds[k] = Threshold(o_, dst[k]);
    const double z = std::max(1.0, dst[k].z()) / 5.0;
    weights[k] = std::max(1e-3, kept[which[k]].weight) / (1.0 + z * z * z * z);
  }
  std::optional<Estimate> est = EstimateMotion(src, dst, src_obs, dst_obs, thresholds, weights, {});
  // The paper's step 10, "the result is further corrected by using pose results of previous
  // frames": a vehicle's motion changes little in a frame time. A motion far from the previous
  // one is most often a moving object that outvoted the scene (a car ahead at our speed reads as
  // no motion): it is estimated again from the correspondences that agree with the previous
  // motion, and if they are too few the frame is not tracked (ok = false, constant velocity).
  if (est && has_last_motion_ && MotionChange(est->motion, last_motion_) > 1.0) {
    std::vector<uint8_t> agree(src.size(), 0);
    for (size_t k = 0; k < src.size(); ++k) {
      agree[k] = (dst[k] - last_motion_ * src[k]).norm() < 3 * thresholds[k] + o_.max_motion_change_m;
    }
    std::optional<Estimate> again = EstimateMotion(src, dst, src_obs, dst_obs, thresholds, weights, agree);
    est.reset();
    if (again && MotionChange(again->motion, last_motion_) <= 1.0) est = std::move(again);
    step.prior_check = true;
  }
  if (est) {
    motion = est->motion;
    step.inliers = est->inliers;
    step.ok = true;
    step.covariance = est->covariance;
  }
  // Motion consistency: each feature's residual under the motion, over the last frames.
  for (size_t k = 0; k < src.size(); ++k) {
    Feature& f = kept[which[k]];
    const double r = (dst[k] - motion * src[k]).norm() / thresholds[k];
    f.residuals.push_back(r);
    if (static_cast<int>(f.residuals.size()) > o_.history) f.residuals.pop_front();
    const double mean = std::accumulate(f.residuals.begin(), f.residuals.end(), 0.0) / f.residuals.size();
    f.weight = mean > 3 * o_.weight_scale && f.residuals.size() >= 2 ? 0.0 : 1.0 / (1.0 + (mean / o_.weight_scale) * (mean / o_.weight_scale));
  }
  kept.erase(std::remove_if(kept.begin(), kept.end(), [](const Feature& f) { return f.weight <= 0; }), kept.end());
  features_ = std::move(kept);
  const int target = o_.bucketing.cols * o_.bucketing.rows * o_.bucketing.per_window;
  if (static_cast<int>(features_.size()) < o_.redetect_fraction * target) Redetect(left, right);
  step.features = static_cast<int>(features_.size());
  last_motion_ = motion;
  has_last_motion_ = step.ok;
  T_world_ = T_world_ * motion;
  step.T_prev_cur = motion;
  step.T_world_cur = T_world_;
  prev_left_ = left;
  return step;
}

}  // namespace spheremap::localizer
