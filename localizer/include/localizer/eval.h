#pragma once
// Trajectory accuracy as the TUM RGB-D benchmark defines it (Sturm et al. 2012, evaluate_ate.py
// and evaluate_rpe.py): estimated poses are associated with ground-truth poses by nearest time
// stamp; ATE is the RMSE of positions after the rigid alignment (Horn 1987, no scale) of the
// estimate onto the ground truth; RPE compares relative motions over a fixed frame delta,
// E_i = (Q_i^-1 Q_{i+d})^-1 (P_i^-1 P_{i+d}), Q ground truth, P estimate.

#include <vector>

#include "localizer/run_io.h"
#include "core/se3.h"
#include "core/status.h"

namespace spheremap::localizer {

struct EvalOptions {
  double max_time_difference = 0.02;  // seconds, association (TUM default)
  int delta = 1;                      // RPE frame delta (in associated pairs). Default 1.
  bool align = true;                  // ATE after rigid alignment (TUM). Default true.
};

struct ErrorStats {
  double rmse = 0, mean = 0, median = 0, max = 0;
  size_t count = 0;
};

struct TrajectoryErrors {
  size_t matched = 0;         // associated pose pairs
  ErrorStats ate_m;           // position error after alignment
  ErrorStats ate_rot_deg;     // orientation error after alignment
  ErrorStats rpe_trans_m;
  ErrorStats rpe_rot_deg;
  SE3d alignment;             // T_gt_est applied to the estimate
};

// Errors of `estimate` against `ground_truth`; InvalidArgument with fewer than 2 matches.
Result<TrajectoryErrors> EvaluateTrajectory(const std::vector<TimedPose>& ground_truth,
                                            const std::vector<TimedPose>& estimate, const EvalOptions& options = {});

ErrorStats Stats(std::vector<double> values);

// The error of one estimated pose against the truth (both T_world_frame): E = truth^-1 estimate.
struct PoseError {
  double translation_m = 0;  // |t(E)|: how far the estimate is from the truth
  // t(E): the estimate's position in the true frame (a camera: x right, y down, z forward).
  Eigen::Vector3d translation_in_truth = Eigen::Vector3d::Zero();
  double rotation_deg = 0;   // the angle of R(E)
};
PoseError PoseErrorOf(const SE3d& truth, const SE3d& estimate);

}  // namespace spheremap::localizer
