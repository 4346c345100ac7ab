#pragma once
// SE(3) pose-graph optimisation (Meilland et al. 2015, 3.5.2: drift compensation after loop
// closure) with Ceres. Nodes are poses T_world_node; an edge measures T_from_to with a 6x6
// information matrix in the tangent ordering of se3.h (translation first, then rotation) of the
// right perturbation T_from_to_measured^-1 * T_from^-1 * T_to.
//
// Robustness: edges marked `robust` (loop closures) get a Cauchy loss on their whitened residual,
// so that one false loop cannot pull the map apart; after the robust solve, robust edges whose
// chi-square is still above `reject_chi2` are rejected and the graph is solved again without them.
// Thread-safety: a free function, reentrant.

#include <vector>

#include "core/se3.h"
#include "core/status.h"

namespace spheremap::localizer {

struct PoseGraphEdge {
  int from = 0, to = 0;  // node indices
  SE3d T_from_to;
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Identity();
  bool robust = false;   // loop closures: Cauchy loss, may be rejected
};

// A unary prior on one node (GNSS position, INS roll and pitch, a surveyed pose): the residual is
// the right perturbation T_prior^-1 * T_world_node, (v, w) ordered, weighted by `information`
// (zero rows leave those directions free: an INS tilt prior constrains only the rotation about
// the node's horizontal axes).
struct PoseGraphPrior {
  int node = 0;
  SE3d T_world_node;
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Identity();
};

struct PoseGraphOptions {
  // Cauchy scale on the whitened residual (sigmas). Default 3.
  double cauchy_scale = 3.0;
  // A robust edge whose chi-square after the robust solve exceeds this is rejected. Default 50
  // (a 6-DoF residual of about 3 sigma per component).
  double reject_chi2 = 50.0;
  int max_iterations = 200;
  int threads = 2;
};

struct PoseGraphResult {
  std::vector<SE3d> poses;         // T_world_node, optimised
  std::vector<bool> rejected;      // per edge: a robust edge left out of the final solve
  std::vector<double> chi2;        // per edge, at the solution
  double initial_cost = 0, final_cost = 0;
  int iterations = 0;
};

// Optimises `initial` (T_world_node) under `edges`, holding node `fixed` (the map's origin) constant.
// InvalidArgument for an edge naming a missing node, a self edge, or a non-finite input.
// `priors` (may be empty) are never robust. With priors, `fixed` may be -1 (no node held).
Result<PoseGraphResult> OptimizePoseGraph(const std::vector<SE3d>& initial, const std::vector<PoseGraphEdge>& edges,
                                          int fixed = 0, const PoseGraphOptions& options = {},
                                          const std::vector<PoseGraphPrior>& priors = {});

// The information of an INS tilt prior (roll and pitch, sigma in radians) on a node whose
// world-frame up axis is `up_in_node` (the node frame's coordinates of world +z).
Eigen::Matrix<double, 6, 6> TiltPriorInformation(const Eigen::Vector3d& up_in_node, double sigma_rad);

// Whitened-residual chi-square of one edge at the given poses (the quantity the solver minimises).
double EdgeChi2(const SE3d& T_world_from, const SE3d& T_world_to, const PoseGraphEdge& edge);

}  // namespace spheremap::localizer
