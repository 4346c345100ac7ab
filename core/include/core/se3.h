#pragma once
// SE(3) in the vocabulary of Sophus (exp, log, inverse, Adj, hat, vee, Tangent, DoF), stored as a
// unit quaternion plus a translation (as COLMAP's Rigid3d).
//
// Conventions (docs/CONVENTIONS.md):
//  * `T_a_b` (written a_from_b in code comments) maps coordinates in frame b into frame a:
//    p_a = R p_b + t. A sphere's pose is T_world_sphere.
//  * The tangent vector is (v, w): translational part first, rotational part second (Sophus).
//  * Updates use the RIGHT perturbation: T <- T * exp(delta). (Sophus' ceres manifold does the same;
//    COLMAP uses the left one.) Registration Jacobians are derivatives with respect to this delta.

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/types.h"

namespace spheremap {

template <typename Scalar>
class SE3 {
 public:
  static constexpr int DoF = 6;
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  using Tangent = Eigen::Matrix<Scalar, 6, 1>;
  using Adjoint = Eigen::Matrix<Scalar, 6, 6>;
  using Quaternion = Eigen::Quaternion<Scalar>;

  SE3() : q_(Quaternion::Identity()), t_(Vector3::Zero()) {}
  SE3(const Quaternion& q, const Vector3& t) : q_(q.normalized()), t_(t) {}
  SE3(const Matrix3& R, const Vector3& t) : q_(Quaternion(R).normalized()), t_(t) {}

  static SE3 FromPose(const Pose& p) { return SE3(p.rotation.cast<Scalar>(), p.translation.cast<Scalar>()); }
  Pose ToPose() const {
    Pose p;
    p.rotation = q_.template cast<double>();
    p.translation = t_.template cast<double>();
    return p;
  }

  const Quaternion& unit_quaternion() const { return q_; }
  const Vector3& translation() const { return t_; }
  Vector3& translation() { return t_; }
  Matrix3 rotationMatrix() const { return q_.toRotationMatrix(); }
  Eigen::Matrix<Scalar, 4, 4> matrix() const {
    Eigen::Matrix<Scalar, 4, 4> m = Eigen::Matrix<Scalar, 4, 4>::Identity();
    m.template topLeftCorner<3, 3>() = rotationMatrix();
    m.template topRightCorner<3, 1>() = t_;
    return m;
  }

  SE3 inverse() const {
    const Quaternion qi = q_.conjugate();
    return SE3(qi, -(qi * t_));
  }
  SE3 operator*(const SE3& o) const { return SE3(q_ * o.q_, q_ * o.t_ + t_); }
  Vector3 operator*(const Vector3& p) const { return q_ * p + t_; }

  template <typename T>
  SE3<T> cast() const {
    return SE3<T>(q_.template cast<T>(), t_.template cast<T>());
  }

  static Matrix3 hat(const Vector3& w) {
    Matrix3 m;
    m << Scalar(0), -w.z(), w.y(), w.z(), Scalar(0), -w.x(), -w.y(), w.x(), Scalar(0);
    return m;
  }
  static Vector3 vee(const Matrix3& m) { return Vector3(m(2, 1), m(0, 2), m(1, 0)); }

  // SO(3) exponential (Rodrigues) with a Taylor expansion near zero.
  static Quaternion ExpSO3(const Vector3& w) {
    const Scalar theta2 = w.squaredNorm();
    const Scalar theta = std::sqrt(theta2);
    Scalar imag, real;
    if (theta < Scalar(1e-8)) {
      imag = Scalar(0.5) - theta2 / Scalar(48);
      real = Scalar(1) - theta2 / Scalar(8);
    } else {
      imag = std::sin(theta / Scalar(2)) / theta;
      real = std::cos(theta / Scalar(2));
    }
    return Quaternion(real, imag * w.x(), imag * w.y(), imag * w.z()).normalized();
  }
  static Vector3 LogSO3(const Quaternion& q_in) {
    Quaternion q = q_in.normalized();
    if (q.w() < Scalar(0)) q.coeffs() = -q.coeffs();  // shortest rotation
    const Vector3 v = q.vec();
    const Scalar n = v.norm();
    if (n < Scalar(1e-10)) return Scalar(2) * v / q.w();
    const Scalar theta = Scalar(2) * std::atan2(n, q.w());
    return theta / n * v;
  }
  // Left Jacobian of SO(3), V in exp([v, w]) = (exp(w), V v).
  static Matrix3 LeftJacobianSO3(const Vector3& w) {
    const Scalar theta2 = w.squaredNorm();
    const Matrix3 W = hat(w);
    if (theta2 < Scalar(1e-12)) return Matrix3::Identity() + Scalar(0.5) * W + W * W / Scalar(6);
    const Scalar theta = std::sqrt(theta2);
    return Matrix3::Identity() + (Scalar(1) - std::cos(theta)) / theta2 * W +
           (theta - std::sin(theta)) / (theta2 * theta) * W * W;
  }

  static SE3 exp(const Tangent& xi) {
    const Vector3 v = xi.template head<3>(), w = xi.template tail<3>();
    return SE3(ExpSO3(w), LeftJacobianSO3(w) * v);
  }
  Tangent log() const {
    const Vector3 w = LogSO3(q_);
    Tangent xi;
    xi.template head<3>() = LeftJacobianSO3(w).inverse() * t_;
    xi.template tail<3>() = w;
    return xi;
  }
  // Adjoint: T * exp(xi) = exp(Adj() * xi) * T.
  Adjoint Adj() const {
    Adjoint a = Adjoint::Zero();
    const Matrix3 R = rotationMatrix();
    a.template topLeftCorner<3, 3>() = R;
    a.template topRightCorner<3, 3>() = hat(t_) * R;
    a.template bottomRightCorner<3, 3>() = R;
    return a;
  }
  // d(T * exp(x) * p)/dx at x = 0, for a point p in the frame T maps from: R * [I | -hat(p)].
  Eigen::Matrix<Scalar, 3, 6> Dx_this_mul_exp_x_at_0_times_point(const Vector3& p) const {
    Eigen::Matrix<Scalar, 3, 6> J;
    const Matrix3 R = rotationMatrix();
    J.template leftCols<3>() = R;
    J.template rightCols<3>() = -R * hat(p);
    return J;
  }

 private:
  Quaternion q_;
  Vector3 t_;
};

using SE3d = SE3<double>;
using SE3f = SE3<float>;

}  // namespace spheremap
