#pragma once
// Appearance-based loop-closure candidates between key spheres (Meilland et al. 2015, 3.5.2, after
// Chapoulie et al. 2011): SIFT features of a key sphere with their 3-D points (from its depth), matched
// against an older key sphere with Lowe's ratio test; the matches' 3-D points give the relative pose
// by RANSAC over Horn's absolute orientation. Dense registration verifies it (builder.cc).
// Chapoulie's descriptor also histograms the features' distribution over the sphere to rank candidates
// before matching; here a spatial gate on the odometry poses (drift-bounded) plays that role.
// Thread-safety: free functions, reentrant.

#include <vector>

#include "localizer/geometry/absolute_orientation.h"
#include "mapstore/types.h"

namespace spheremap::localizer {

struct FeatureOptions {
  int max_features = 1000;    // strongest SIFT features kept. Default 1000.
  double min_depth = 0.3;     // metres; features without depth in [min, max] are dropped
  double max_depth = 60.0;
};

struct SphereFeatures {
  std::vector<Eigen::Vector3d> points;  // in the sphere/camera frame
  std::vector<float> descriptors;       // 128 per point, row-major
  size_t size() const { return points.size(); }
};

// SIFT on the grey image, keeping the features whose pixel has a depth in [min_depth, max_depth].
Result<SphereFeatures> ExtractFeatures(const ImageU8& grey, const ImageF& depth, const CameraModel& camera,
                                       const FeatureOptions& options = {});

struct LoopMatchOptions {
  double ratio = 0.8;          // Lowe's ratio test. Default 0.8.
  int min_matches = 25;        // ratio-test matches needed to try RANSAC. Default 25.
  RansacOptions ransac = [] {
    RansacOptions r;
    r.iterations = 300;
    r.inlier_threshold = 0.15;
    r.relative_threshold = 0.02;
    r.min_inliers = 20;
    return r;
  }();
};

struct LoopMatch {
  int matches = 0;               // ratio-test matches
  RansacResult ransac;           // T_dst_src = T_candidate_query
};

// Matches `query` against `candidate`: NotFound when there are too few matches or inliers.
Result<LoopMatch> MatchFeatures(const SphereFeatures& query, const SphereFeatures& candidate,
                                const LoopMatchOptions& options = {});

}  // namespace spheremap::localizer
