#include "localizer/geometry/absolute_orientation.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <random>

namespace spheremap::localizer {

Result<SE3d> HornAbsoluteOrientation(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                                     const std::vector<double>& weights, DegeneratePoints degenerate) {
  const bool any_minimiser = degenerate == DegeneratePoints::kAnyMinimiser;
  if (src.size() != dst.size()) return absl::InvalidArgumentError("absolute orientation: point counts differ");
  if (!weights.empty() && weights.size() != src.size()) {
    return absl::InvalidArgumentError("absolute orientation: one weight per point");
  }
  if (src.empty() || (src.size() < 3 && !any_minimiser)) {
    return absl::InvalidArgumentError("absolute orientation: needs at least 3 points");
  }
  // Weighted centroids.
  double wsum = 0;
  Eigen::Vector3d cs = Eigen::Vector3d::Zero(), cd = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < src.size(); ++i) {
    const double w = weights.empty() ? 1.0 : weights[i];
    if (!(w >= 0) || !src[i].allFinite() || !dst[i].allFinite()) {
      return absl::InvalidArgumentError("absolute orientation: non-finite point or negative weight");
    }
    wsum += w;
    cs += w * src[i];
    cd += w * dst[i];
  }
  if (wsum <= 0) return absl::InvalidArgumentError("absolute orientation: all weights are zero");
  cs /= wsum;
  cd /= wsum;
  // Cross-covariance M = sum w (src - cs)(dst - cd)^T (Horn's S_xy = sum x'_a x'_b).
  Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < src.size(); ++i) {
    const double w = weights.empty() ? 1.0 : weights[i];
    M += w * (src[i] - cs) * (dst[i] - cd).transpose();
  }
  // Horn's symmetric 4x4 matrix N; its eigenvector of the largest eigenvalue is the rotation
  // quaternion (w, x, y, z).
  const double Sxx = M(0, 0), Sxy = M(0, 1), Sxz = M(0, 2);
  const double Syx = M(1, 0), Syy = M(1, 1), Syz = M(1, 2);
  const double Szx = M(2, 0), Szy = M(2, 1), Szz = M(2, 2);
  Eigen::Matrix4d N;
  N << Sxx + Syy + Szz, Syz - Szy, Szx - Sxz, Sxy - Syx,  //
      Syz - Szy, Sxx - Syy - Szz, Sxy + Syx, Szx + Sxz,    //
      Szx - Sxz, Sxy + Syx, -Sxx + Syy - Szz, Syz + Szy,   //
      Sxy - Syx, Szx + Sxz, Syz + Szy, -Sxx - Syy + Szz;
  // Coincident points (or one): every rotation minimises; the identity is the answer asked for.
  if (any_minimiser && M.cwiseAbs().maxCoeff() == 0) return SE3d(Eigen::Quaterniond::Identity(), cd - cs);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> eig(N);
  if (eig.info() != Eigen::Success) return absl::InvalidArgumentError("absolute orientation: eigen decomposition failed");
  const Eigen::Vector4d ev = eig.eigenvalues();
  // Degenerate (collinear or coincident points): the largest eigenvalue is not unique.
  const double scale = std::max(1e-12, std::abs(ev(3)) + std::abs(ev(0)));
  if (!any_minimiser && (ev(3) - ev(2)) / scale < 1e-9) {
    return absl::InvalidArgumentError("absolute orientation: degenerate point configuration (collinear points)");
  }
  const Eigen::Vector4d q = eig.eigenvectors().col(3);
  Eigen::Quaterniond R(q(0), q(1), q(2), q(3));
  R.normalize();
  const Eigen::Vector3d t = cd - R * cs;
  return SE3d(R, t);
}

Result<RansacResult> RansacAbsoluteOrientation(const std::vector<Eigen::Vector3d>& src,
                                               const std::vector<Eigen::Vector3d>& dst, const RansacOptions& o) {
  if (src.size() != dst.size()) return absl::InvalidArgumentError("RANSAC: point counts differ");
  if (o.sample_size < 3 || o.iterations < 1) return absl::InvalidArgumentError("RANSAC: sample_size >= 3, iterations >= 1");
  const size_t n = src.size();
  if (n < static_cast<size_t>(std::max(o.sample_size, o.min_inliers))) {
    return absl::NotFoundError("RANSAC: " + std::to_string(n) + " correspondences, fewer than needed");
  }
  std::mt19937 rng(o.seed);
  std::uniform_int_distribution<size_t> pick(0, n - 1);
  std::vector<Eigen::Vector3d> s(o.sample_size), d(o.sample_size);
  std::vector<size_t> idx(o.sample_size);
  if ((o.point_thresholds && o.point_thresholds->size() != n) || (o.weights && o.weights->size() != n)) {
    return absl::InvalidArgumentError("RANSAC: one threshold and one weight per correspondence");
  }
  auto threshold = [&](size_t i) {
    return o.point_thresholds ? (*o.point_thresholds)[i] : o.inlier_threshold + o.relative_threshold * dst[i].norm();
  };
  auto count = [&](const SE3d& T, std::vector<uint8_t>* mask) {
    int c = 0;
    for (size_t i = 0; i < n; ++i) {
      const bool in = (dst[i] - T * src[i]).norm() < threshold(i);
      if (mask) (*mask)[i] = in;
      c += in;
    }
    return c;
  };
  int best_count = -1;
  SE3d best;
  std::vector<std::pair<int, SE3d>> draws;
  draws.reserve(o.iterations);
  for (int it = 0; it < o.iterations; ++it) {
    for (int k = 0; k < o.sample_size; ++k) {
      bool fresh;
      do {  // distinct indices
        idx[k] = pick(rng);
        fresh = true;
        for (int m = 0; m < k; ++m) fresh = fresh && idx[m] != idx[k];
      } while (!fresh);
      s[k] = src[idx[k]];
      d[k] = dst[idx[k]];
    }
    auto T = HornAbsoluteOrientation(s, d);
    if (!T.ok()) continue;  // degenerate draw
    const int c = count(*T, nullptr);
    draws.emplace_back(c, *T);
    if (c > best_count) {
      best_count = c;
      best = *T;
    }
  }
  if (best_count < o.min_inliers) {
    return absl::NotFoundError("RANSAC: best motion has " + std::to_string(std::max(0, best_count)) + " inliers, fewer than " +
                               std::to_string(o.min_inliers));
  }
  // The median pose of the band, about the best draw.
  SE3d T = best;
  if (o.band < 1) {
    std::vector<double> axes[6];
    for (const auto& [c, Ti] : draws) {
      if (c < o.band * best_count) continue;
      const Eigen::Vector3d w = SE3d::LogSO3(best.unit_quaternion().conjugate() * Ti.unit_quaternion());
      for (int a = 0; a < 3; ++a) {
        axes[a].push_back(Ti.translation()(a));
        axes[3 + a].push_back(w(a));
      }
    }
    if (axes[0].size() > 2) {
      double m[6];
      for (int a = 0; a < 6; ++a) {
        auto mid = axes[a].begin() + axes[a].size() / 2;
        std::nth_element(axes[a].begin(), mid, axes[a].end());
        m[a] = *mid;
      }
      const SE3d median((best.unit_quaternion() * SE3d::ExpSO3(Eigen::Vector3d(m[3], m[4], m[5]))).normalized(),
                        Eigen::Vector3d(m[0], m[1], m[2]));
      // The median of a band that mixes two motions may fit neither: keep it only when it holds.
      if (count(median, nullptr) >= o.band * best_count) T = median;
    }
  }
  RansacResult r;
  r.inlier.assign(n, 0);
  // Refine on the inliers, re-score, refine once more on the new set.
  for (int pass = 0; pass < 2; ++pass) {
    count(T, &r.inlier);
    std::vector<Eigen::Vector3d> si, di;
    std::vector<double> wi;
    for (size_t i = 0; i < n; ++i) {
      if (r.inlier[i]) {
        si.push_back(src[i]);
        di.push_back(dst[i]);
        if (o.weights) wi.push_back((*o.weights)[i]);
      }
    }
    auto refined = HornAbsoluteOrientation(si, di, wi);
    if (!refined.ok()) break;
    T = *refined;
  }
  r.inliers = count(T, &r.inlier);
  if (r.inliers < o.min_inliers) return absl::NotFoundError("RANSAC: refinement lost the inliers");
  double ss = 0;
  for (size_t i = 0; i < n; ++i) {
    if (r.inlier[i]) ss += (dst[i] - T * src[i]).squaredNorm();
  }
  r.rmse = std::sqrt(ss / r.inliers);
  r.T_dst_src = T;
  return r;
}

}  // namespace spheremap::localizer
