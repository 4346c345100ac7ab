#include "core/camera.h"

#include <gtest/gtest.h>

#include <random>

namespace spheremap {
namespace {

TEST(ProjectionJacobian, MatchesNumericDerivatives) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(-5, 5);
  for (const CameraModel& c : {CameraModel::Equirectangular(2048, 1024),
                               CameraModel::Pinhole(640, 480, 525, 520, 319.5, 239.5)}) {
    for (int i = 0; i < 300; ++i) {
      Eigen::Vector3d p(U(rng), U(rng), U(rng));
      if (c.kind == CameraKind::kPinhole) p.z() = std::abs(p.z()) + 0.5;
      if (std::hypot(p.x(), p.z()) < 0.3) continue;  // keep away from the poles
      double u, v;
      ASSERT_TRUE(c.Project(p, &u, &v));
      if (c.kind == CameraKind::kEquirectangular && (u < 5 || u > c.width - 6)) continue;  // seam
      const auto J = ProjectionJacobian(c, p);
      const double h = 1e-6;
      for (int k = 0; k < 3; ++k) {
        Eigen::Vector3d dp = Eigen::Vector3d::Zero();
        dp[k] = h;
        double u1, v1, u0, v0;
        ASSERT_TRUE(c.Project(p + dp, &u1, &v1));
        ASSERT_TRUE(c.Project(p - dp, &u0, &v0));
        EXPECT_NEAR((u1 - u0) / (2 * h), J(0, k), 1e-4 * (1 + std::abs(J(0, k))));
        EXPECT_NEAR((v1 - v0) / (2 * h), J(1, k), 1e-4 * (1 + std::abs(J(1, k))));
      }
    }
  }
}

}  // namespace
}  // namespace spheremap
