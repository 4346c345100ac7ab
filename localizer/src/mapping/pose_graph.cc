#include "localizer/mapping/pose_graph.h"

#include <ceres/ceres.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

namespace spheremap::localizer {
namespace {

using Mat6 = Eigen::Matrix<double, 6, 6>;

// Residual sqrt_info * [t_err; 2 vec(q_err)] of E = T_meas^-1 * T_a^-1 * T_b; for small errors
// this is sqrt_info * log(E) in the (v, w) ordering.
struct RelativePoseCost {
  RelativePoseCost(const SE3d& meas, const Mat6& sqrt_info) : q_meas(meas.unit_quaternion()), t_meas(meas.translation()), L(sqrt_info) {}

  template <typename T>
  bool operator()(const T* qa_p, const T* ta_p, const T* qb_p, const T* tb_p, T* r_p) const {
    Eigen::Map<const Eigen::Quaternion<T>> qa(qa_p), qb(qb_p);
    Eigen::Map<const Eigen::Matrix<T, 3, 1>> ta(ta_p), tb(tb_p);
    const Eigen::Quaternion<T> qa_inv = qa.conjugate();
    const Eigen::Quaternion<T> q_ab = qa_inv * qb;
    const Eigen::Matrix<T, 3, 1> t_ab = qa_inv * (tb - ta);
    const Eigen::Quaternion<T> qm_inv = q_meas.conjugate().template cast<T>();
    Eigen::Quaternion<T> q_err = qm_inv * q_ab;
    if (q_err.w() < T(0)) q_err.coeffs() = -q_err.coeffs();
    Eigen::Matrix<T, 6, 1> e;
    e.template head<3>() = qm_inv * (t_ab - t_meas.template cast<T>());
    e.template tail<3>() = T(2.0) * q_err.vec();
    Eigen::Map<Eigen::Matrix<T, 6, 1>> r(r_p);
    r = L.template cast<T>() * e;
    return true;
  }

  Eigen::Quaterniond q_meas;
  Eigen::Vector3d t_meas;
  Mat6 L;
};

// Residual sqrt_info * [t_err; 2 vec(q_err)] of E = T_prior^-1 * T.
struct PriorCost {
  PriorCost(const SE3d& prior, const Mat6& sqrt_info) : q_prior(prior.unit_quaternion()), t_prior(prior.translation()), L(sqrt_info) {}

  template <typename T>
  bool operator()(const T* q_p, const T* t_p, T* r_p) const {
    Eigen::Map<const Eigen::Quaternion<T>> q(q_p);
    Eigen::Map<const Eigen::Matrix<T, 3, 1>> t(t_p);
    const Eigen::Quaternion<T> qp_inv = q_prior.conjugate().template cast<T>();
    Eigen::Quaternion<T> q_err = qp_inv * q;
    if (q_err.w() < T(0)) q_err.coeffs() = -q_err.coeffs();
    Eigen::Matrix<T, 6, 1> e;
    e.template head<3>() = qp_inv * (t - t_prior.template cast<T>());
    e.template tail<3>() = T(2.0) * q_err.vec();
    Eigen::Map<Eigen::Matrix<T, 6, 1>> r(r_p);
    r = L.template cast<T>() * e;
    return true;
  }

  Eigen::Quaterniond q_prior;
  Eigen::Vector3d t_prior;
  Mat6 L;
};

Result<Mat6> SqrtInformation(const Mat6& info, bool semidefinite = false) {
  if (!info.allFinite()) return absl::InvalidArgumentError("pose graph: non-finite information matrix");
  const Mat6 sym = 0.5 * (info + info.transpose());
  if (semidefinite) {
    // Priors may leave directions free: the symmetric square root of a PSD matrix.
    Eigen::SelfAdjointEigenSolver<Mat6> eig(sym);
    if (eig.eigenvalues().minCoeff() < -1e-9 * std::max(1.0, eig.eigenvalues().maxCoeff())) {
      return absl::InvalidArgumentError("pose graph: prior information matrix is not positive semidefinite");
    }
    return Mat6(eig.eigenvectors() * eig.eigenvalues().cwiseMax(0).cwiseSqrt().asDiagonal() * eig.eigenvectors().transpose());
  }
  Eigen::LLT<Mat6> llt(sym);
  if (llt.info() != Eigen::Success) return absl::InvalidArgumentError("pose graph: information matrix is not positive definite");
  return Mat6(llt.matrixU());  // U^T U = info, so |U e|^2 = e^T info e
}

}  // namespace

Mat6 TiltPriorInformation(const Eigen::Vector3d& up_in_node, double sigma_rad) {
  const Eigen::Vector3d d = up_in_node.normalized();
  Mat6 info = Mat6::Zero();
  info.bottomRightCorner<3, 3>() = (Eigen::Matrix3d::Identity() - d * d.transpose()) / (sigma_rad * sigma_rad);
  return info;
}

double EdgeChi2(const SE3d& a, const SE3d& b, const PoseGraphEdge& edge) {
  const SE3d E = edge.T_from_to.inverse() * a.inverse() * b;
  Eigen::Quaterniond q = E.unit_quaternion();
  if (q.w() < 0) q.coeffs() = -q.coeffs();
  Eigen::Matrix<double, 6, 1> e;
  e << E.translation(), 2.0 * q.vec();
  return e.dot(0.5 * (edge.information + edge.information.transpose()) * e);
}

Result<PoseGraphResult> OptimizePoseGraph(const std::vector<SE3d>& initial, const std::vector<PoseGraphEdge>& edges,
                                          int fixed, const PoseGraphOptions& o, const std::vector<PoseGraphPrior>& priors) {
  const int n = static_cast<int>(initial.size());
  if (n == 0) return absl::InvalidArgumentError("pose graph: no nodes");
  if (fixed >= n || fixed < -1 || (fixed == -1 && priors.empty())) {
    return absl::InvalidArgumentError("pose graph: fixed node out of range (-1 needs priors)");
  }
  std::vector<Mat6> prior_sqrt(priors.size());
  for (size_t i = 0; i < priors.size(); ++i) {
    if (priors[i].node < 0 || priors[i].node >= n) return absl::InvalidArgumentError("pose graph: prior names a missing node");
    SM_ASSIGN_OR_RETURN(prior_sqrt[i], SqrtInformation(priors[i].information, true));
  }
  std::vector<Mat6> sqrt_info(edges.size());
  for (size_t i = 0; i < edges.size(); ++i) {
    const auto& e = edges[i];
    if (e.from < 0 || e.from >= n || e.to < 0 || e.to >= n) {
      return absl::InvalidArgumentError("pose graph: edge " + std::to_string(i) + " names a missing node");
    }
    if (e.from == e.to) return absl::InvalidArgumentError("pose graph: edge " + std::to_string(i) + " is a self edge");
    if (!e.T_from_to.translation().allFinite() || !e.T_from_to.unit_quaternion().coeffs().allFinite()) {
      return absl::InvalidArgumentError("pose graph: edge " + std::to_string(i) + " has a non-finite pose");
    }
    SM_ASSIGN_OR_RETURN(sqrt_info[i], SqrtInformation(e.information));
  }
  for (const SE3d& T : initial) {
    if (!T.translation().allFinite() || !T.unit_quaternion().coeffs().allFinite()) {
      return absl::InvalidArgumentError("pose graph: non-finite initial pose");
    }
  }
  PoseGraphResult result;
  result.rejected.assign(edges.size(), false);
  // Parameter blocks: quaternion (x y z w, Eigen's storage) and translation per node.
  std::vector<Eigen::Quaterniond> q(n);
  std::vector<Eigen::Vector3d> t(n);
  auto reset = [&](const std::vector<SE3d>& from) {
    for (int i = 0; i < n; ++i) {
      q[i] = from[i].unit_quaternion();
      t[i] = from[i].translation();
    }
  };
  auto solve = [&](bool robust_pass, double* initial_cost, double* final_cost, int* iterations) {
    ceres::Problem::Options po;
    po.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    ceres::Problem problem(po);
    ceres::EigenQuaternionManifold quaternion_manifold;
    ceres::CauchyLoss cauchy(o.cauchy_scale);
    for (size_t i = 0; i < edges.size(); ++i) {
      const auto& e = edges[i];
      if (result.rejected[i]) continue;
      auto* cost = new ceres::AutoDiffCostFunction<RelativePoseCost, 6, 4, 3, 4, 3>(new RelativePoseCost(e.T_from_to, sqrt_info[i]));
      ceres::LossFunction* loss = (e.robust && robust_pass) ? &cauchy : nullptr;
      problem.AddResidualBlock(cost, loss, q[e.from].coeffs().data(), t[e.from].data(), q[e.to].coeffs().data(), t[e.to].data());
    }
    for (size_t i = 0; i < priors.size(); ++i) {
      const int k = priors[i].node;
      auto* cost = new ceres::AutoDiffCostFunction<PriorCost, 6, 4, 3>(new PriorCost(priors[i].T_world_node, prior_sqrt[i]));
      problem.AddResidualBlock(cost, nullptr, q[k].coeffs().data(), t[k].data());
    }
    for (int i = 0; i < n; ++i) {
      if (!problem.HasParameterBlock(q[i].coeffs().data())) continue;  // an isolated node keeps its pose
      problem.SetManifold(q[i].coeffs().data(), &quaternion_manifold);
    }
    if (fixed >= 0 && problem.HasParameterBlock(q[fixed].coeffs().data())) {
      problem.SetParameterBlockConstant(q[fixed].coeffs().data());
      problem.SetParameterBlockConstant(t[fixed].data());
    }
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
    so.max_num_iterations = o.max_iterations;
    so.num_threads = std::max(1, o.threads);
    so.logging_type = ceres::SILENT;  // libraries never print
    so.minimizer_progress_to_stdout = false;
    ceres::Solver::Summary summary;
    ceres::Solve(so, &problem, &summary);
    if (initial_cost) *initial_cost = summary.initial_cost;
    *final_cost = summary.final_cost;
    *iterations += static_cast<int>(summary.iterations.size());
    return summary.IsSolutionUsable();
  };
  auto current = [&] {
    std::vector<SE3d> poses(n);
    for (int i = 0; i < n; ++i) poses[i] = SE3d(q[i], t[i]);
    return poses;
  };
  reset(initial);
  bool any_robust = false;
  for (const auto& e : edges) any_robust = any_robust || e.robust;
  if (!solve(true, &result.initial_cost, &result.final_cost, &result.iterations)) {
    return absl::InternalError("pose graph: the solver found no usable solution");
  }
  if (any_robust) {
    // Reject the robust edges the solution does not agree with, then solve without the loss
    // (from the robust solution) so the accepted loops take their full weight.
    std::vector<SE3d> robust_solution = current();
    for (size_t i = 0; i < edges.size(); ++i) {
      if (edges[i].robust && EdgeChi2(robust_solution[edges[i].from], robust_solution[edges[i].to], edges[i]) > o.reject_chi2) {
        result.rejected[i] = true;
      }
    }
    if (!solve(false, nullptr, &result.final_cost, &result.iterations)) {
      return absl::InternalError("pose graph: the solver found no usable solution after rejecting loops");
    }
  }
  result.poses = current();
  result.chi2.resize(edges.size());
  for (size_t i = 0; i < edges.size(); ++i) {
    result.chi2[i] = EdgeChi2(result.poses[edges[i].from], result.poses[edges[i].to], edges[i]);
  }
  return result;
}

}  // namespace spheremap::localizer
