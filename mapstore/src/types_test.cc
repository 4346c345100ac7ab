#include "mapstore/types.h"

#include <gtest/gtest.h>

#include <random>

namespace spheremap {
namespace {

TEST(CameraModel, EquirectangularCentreLooksForwardTopLooksUp) {
  const CameraModel c = CameraModel::Equirectangular(1024, 512);
  // The centre of the panorama (between columns 511 and 512, rows 255 and 256) is +z.
  const Eigen::Vector3d centre = c.Ray(511.5, 255.5);
  EXPECT_NEAR(centre.z(), 1.0, 1e-12);
  // The top row looks up: -y in the sphere frame.
  EXPECT_LT(c.Ray(100, 0).y(), -0.99);
  // Right of centre is +x.
  EXPECT_GT(c.Ray(768 - 0.5, 255.5).x(), 0.99);
}

TEST(CameraModel, EquirectangularFormulaOfTheConventions) {
  const CameraModel c = CameraModel::Equirectangular(2048, 1024);
  const int u = 300, v = 700;
  const double lon = 2 * M_PI * (u + 0.5) / 2048 - M_PI, lat = M_PI / 2 - M_PI * (v + 0.5) / 1024;
  const Eigen::Vector3d expected(std::cos(lat) * std::sin(lon), -std::sin(lat), std::cos(lat) * std::cos(lon));
  EXPECT_LT((c.Ray(u, v) - expected).norm(), 1e-12);
}

TEST(CameraModel, ProjectInvertsUnproject) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> U(0, 1);
  for (const CameraModel& c : {CameraModel::Equirectangular(1024, 512),
                               CameraModel::Pinhole(640, 480, 525, 525, 319.5, 239.5)}) {
    for (int i = 0; i < 1000; ++i) {
      const double u = U(rng) * (c.width - 1), v = U(rng) * (c.height - 1), d = 0.5 + 50 * U(rng);
      const Eigen::Vector3d p = c.Unproject(u, v, d);
      EXPECT_NEAR(c.DepthOf(p), d, 1e-9);
      double u2, v2;
      ASSERT_TRUE(c.Project(p, &u2, &v2));
      EXPECT_NEAR(u2, u, 1e-7);
      EXPECT_NEAR(v2, v, 1e-7);
    }
  }
}

TEST(CameraModel, PyramidLevelsKeepPixelCentres) {
  const CameraModel c = CameraModel::Pinhole(640, 480, 525, 525, 319.5, 239.5);
  const CameraModel c1 = c.AtLevel(1);
  EXPECT_EQ(c1.width, 320);
  // Level-1 pixel (x, y) covers level-0 pixels 2x, 2x+1: the same ray passes through its centre.
  const Eigen::Vector3d r0 = c.Ray(10.5, 20.5), r1 = c1.Ray(5, 10);
  EXPECT_LT((r0 - r1).norm(), 1e-12);
  const CameraModel e = CameraModel::Equirectangular(1024, 512), e1 = e.AtLevel(1);
  EXPECT_LT((e.Ray(10.5, 20.5) - e1.Ray(5, 10)).norm(), 1e-12);
}

TEST(Pose, ComposeAndInverse) {
  Pose a;
  a.translation = {1, 2, 3};
  a.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()));
  const Pose id = a * a.Inverse();
  EXPECT_LT(id.translation.norm(), 1e-12);
  EXPECT_NEAR(std::abs(id.rotation.w()), 1.0, 1e-12);
  // T_world_frame maps frame coordinates into the world.
  const Eigen::Vector3d p_frame(0, 0, 1);
  EXPECT_LT(((a * p_frame) - (a.rotation * p_frame + a.translation)).norm(), 1e-12);
  Pose bad = a;
  bad.translation.x() = std::nan("");
  EXPECT_FALSE(bad.IsValid());
  EXPECT_TRUE(a.IsValid());
}

}  // namespace
}  // namespace spheremap
