#include "core/se3.h"

#include <gtest/gtest.h>

#include <random>

namespace spheremap {
namespace {

template <typename S>
typename SE3<S>::Tangent RandomTangent(std::mt19937& rng, S scale) {
  std::normal_distribution<double> N(0, 1);
  typename SE3<S>::Tangent x;
  for (int i = 0; i < 6; ++i) x[i] = S(N(rng) * scale);
  return x;
}

template <typename S>
class Se3Test : public ::testing::Test {};
using Scalars = ::testing::Types<float, double>;
TYPED_TEST_SUITE(Se3Test, Scalars);

TYPED_TEST(Se3Test, ExpLogRoundTrip) {
  using S = TypeParam;
  const S tol = std::is_same_v<S, float> ? S(2e-4) : S(1e-9);
  std::mt19937 rng(1);
  for (int i = 0; i < 200; ++i) {
    const auto x = RandomTangent<S>(rng, i < 20 ? S(1e-6) : S(0.8));
    const auto y = SE3<S>::exp(x).log();
    EXPECT_LT((x - y).norm(), tol * (1 + x.norm()));
  }
}

TYPED_TEST(Se3Test, ActionMatchesMatrixAndInverse) {
  using S = TypeParam;
  const S tol = std::is_same_v<S, float> ? S(1e-4) : S(1e-10);
  std::mt19937 rng(2);
  for (int i = 0; i < 100; ++i) {
    const SE3<S> T = SE3<S>::exp(RandomTangent<S>(rng, S(1)));
    const typename SE3<S>::Vector3 p(S(1.5), S(-2), S(0.25));
    const Eigen::Matrix<S, 4, 1> ph(p.x(), p.y(), p.z(), S(1));
    EXPECT_LT(((T * p) - (T.matrix() * ph).template head<3>()).norm(), tol);
    EXPECT_LT(((T.inverse() * (T * p)) - p).norm(), tol);
  }
}

TEST(Se3, AdjointAndPerturbationJacobianMatchNumericDerivatives) {
  std::mt19937 rng(3);
  for (int i = 0; i < 50; ++i) {
    const SE3d T = SE3d::exp(RandomTangent<double>(rng, 1.0));
    const SE3d::Tangent x = RandomTangent<double>(rng, 0.3);
    // T exp(x) = exp(Adj x) T
    EXPECT_LT(((T * SE3d::exp(x)).matrix() - (SE3d::exp(T.Adj() * x) * T).matrix()).norm(), 1e-9);
    // d(T exp(d) p)/dd at 0, by central differences: a mismatch fails the test.
    const Eigen::Vector3d p(0.3, -1.2, 4.0);
    const auto J = T.Dx_this_mul_exp_x_at_0_times_point(p);
    const double h = 1e-6;
    for (int k = 0; k < 6; ++k) {
      SE3d::Tangent d = SE3d::Tangent::Zero();
      d[k] = h;
      const Eigen::Vector3d num = ((T * SE3d::exp(d)) * p - (T * SE3d::exp(-d)) * p) / (2 * h);
      EXPECT_LT((num - J.col(k)).norm(), 1e-6) << "column " << k;
    }
  }
}

TEST(Se3, VeeHatAndPoseConversion) {
  const Eigen::Vector3d w(0.1, -0.2, 0.3);
  EXPECT_EQ(SE3d::vee(SE3d::hat(w)), w);
  Pose p;
  p.translation = {1, 2, 3};
  p.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(1.0, Eigen::Vector3d::UnitZ()));
  const Pose back = SE3d::FromPose(p).ToPose();
  EXPECT_LT((back.translation - p.translation).norm(), 1e-12);
  EXPECT_LT(back.rotation.angularDistance(p.rotation), 1e-12);
}

TEST(CanonicalRotation, NormalisesOnceAndThenKeepsTheBits) {
  const Eigen::Quaterniond q(Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.3, -0.5, 0.8).normalized()));
  const Eigen::Quaterniond scaled(q.coeffs() * 1.01);
  const Eigen::Quaterniond once = CanonicalRotation(scaled);
  EXPECT_NEAR(once.norm(), 1.0, 1e-15);
  EXPECT_TRUE(CanonicalRotation(once).coeffs() == once.coeffs()) << "idempotent to the bit";
  EXPECT_TRUE(CanonicalRotation(q).coeffs() == q.coeffs());
  // Level-rig poses (docs/CONVENTIONS.md): camera down is world -z, forward the heading.
  const Pose p = LevelCameraPose(Eigen::Vector3d(1, 2, 3), M_PI / 2);
  EXPECT_LT((p.rotation * Eigen::Vector3d(0, 1, 0) - Eigen::Vector3d(0, 0, -1)).norm(), 1e-12);
  EXPECT_LT((p.rotation * Eigen::Vector3d(0, 0, 1) - Eigen::Vector3d(0, 1, 0)).norm(), 1e-12);
  EXPECT_EQ(p.translation, Eigen::Vector3d(1, 2, 3));
}

}  // namespace
}  // namespace spheremap
