#pragma once
// Absolute orientation: the rigid motion that best maps one set of 3-D points onto another,
// by Horn's closed form with unit quaternions (Horn 1987, "Closed-form solution of absolute
// orientation using unit quaternions", JOSA A 4(4)), and a RANSAC wrapper for correspondences
// with outliers. Used by loop-closure verification (3-D points of matched SIFT features) and by
// stereo visual odometry (triangulated features at t-1 and t).
// Thread-safety: free functions, reentrant; RANSAC draws from the caller's seed.

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "core/se3.h"
#include "core/status.h"

namespace spheremap::localizer {

// What HornAbsoluteOrientation does with a degenerate configuration (fewer than 3 points,
// collinear or coincident points), whose minimising motion is not unique.
enum class DegeneratePoints {
  kError,         // InvalidArgument (a pose estimate needs a unique answer). The default.
  kAnyMinimiser,  // one of the minimising motions (a trajectory alignment: a straight drive
                  // aligns its line; the rotation about it is the eigen solver's choice, and
                  // identity when the points coincide)
};

// T minimising sum_i w_i |dst_i - T src_i|^2 (w empty = all 1): the one rigid alignment of point
// sets here (loop verification, stereo VO, trajectory evaluation). Needs 3 non-collinear points
// with positive weight unless `degenerate` says otherwise; InvalidArgument for sizes that differ,
// no points, NaN, negative weights.
Result<SE3d> HornAbsoluteOrientation(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                                     const std::vector<double>& weights = {},
                                     DegeneratePoints degenerate = DegeneratePoints::kError);

struct RansacOptions {
  int iterations = 200;          // minimal-subset draws. Default 200.
  int sample_size = 3;           // points per draw (3 is minimal). Default 3.
  double inlier_threshold = 0.1; // |dst - T src| below this is an inlier (metres). Default 0.1.
  // Threshold relative to the point's range (|dst|): inlier when the error is below
  // inlier_threshold + relative_threshold * |dst| (triangulated depth error grows with range).
  double relative_threshold = 0;
  int min_inliers = 6;
  uint32_t seed = 1;
  // Optional, one per correspondence (not owned): an inlier threshold replacing the two above
  // (stereo points: the error grows with depth squared), and weights of the refinement on the
  // inliers (Horn weighted).
  const std::vector<double>* point_thresholds = nullptr;
  const std::vector<double>* weights = nullptr;
  // The pose band (Bag et al.: "the band of results are considered to find the median pose"): the
  // draws whose inlier count is at least `band` x the best count; the refinement starts from
  // their median pose (per-axis median of translation and of rotation vector about the best
  // draw's rotation) instead of the single best draw. 1 = the best draw alone. Default 0.95.
  double band = 0.95;
};

struct RansacResult {
  SE3d T_dst_src;                // refined on all inliers
  std::vector<uint8_t> inlier;   // per correspondence
  int inliers = 0;
  double rmse = 0;               // over the inliers, metres
};

// RANSAC over minimal subsets, the median of the pose band, then Horn on all its inliers
// (re-scored once).
// NotFound when no subset reaches min_inliers.
Result<RansacResult> RansacAbsoluteOrientation(const std::vector<Eigen::Vector3d>& src,
                                               const std::vector<Eigen::Vector3d>& dst, const RansacOptions& options = {});

}  // namespace spheremap::localizer
