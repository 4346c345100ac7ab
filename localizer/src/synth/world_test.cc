#include "localizer/synth/world.h"

#include <gtest/gtest.h>

#include "range_check.h"
#include "localizer/synth/runs.h"

namespace spheremap::localizer::synth {
namespace {

using localizer::CheckRangeAgreement;
using localizer::RangeAgreement;

std::shared_ptr<const World> TestWorld() {
  WorldOptions o;
  o.seed = 3;
  return World::Generate(o);
}

TEST(SynthWorld, IsDeterministic) {
  const auto a = TestWorld(), b = TestWorld();
  EXPECT_EQ(a->primitive_count(), b->primitive_count());
  const Pose pose = a->VehiclePose(30, 3, 2.2);
  RenderOptions ro;
  ro.intensity_noise_sigma = 1.0;
  ro.noise_seed = 5;
  const Rendered ra = a->Render(pose, CameraModel::Equirectangular(128, 64), ro);
  const Rendered rb = b->Render(pose, CameraModel::Equirectangular(128, 64), ro);
  EXPECT_TRUE(ra.rgb == rb.rgb);
  EXPECT_TRUE(ra.depth == rb.depth);
  WorldOptions other;
  other.seed = 4;
  const Rendered rc = World::Generate(other)->Render(pose, CameraModel::Equirectangular(128, 64), ro);
  EXPECT_FALSE(ra.rgb == rc.rgb);
}

TEST(SynthWorld, RouteIsALoopOfTheBlocks) {
  const auto w = TestWorld();
  const double L = w->route().loop_length();
  // 2 x 1 blocks of 80 m, corners rounded: a bit under 480 m.
  EXPECT_GT(L, 450);
  EXPECT_LT(L, 480);
  EXPECT_LT((w->route().At(0).position - w->route().At(L).position).norm(), 1e-9);
  // Continuous: consecutive samples are 1 m apart.
  for (double s = 0; s < L; s += 1.0) {
    EXPECT_NEAR((w->route().At(s + 1).position - w->route().At(s).position).norm(), 1.0, 0.01) << s;
  }
}

TEST(SynthWorld, DepthIsRangeForSpheresAndZForPinholes) {
  const auto w = TestWorld();
  const Pose pose = w->VehiclePose(40, 3, 2.2);
  RenderOptions ro;
  const CameraModel sphere = CameraModel::Equirectangular(256, 128);
  const Rendered r = w->Render(pose, sphere, ro);
  // The bottom row looks straight down at the ground from 2.2 m: range 2.2 / cos(small angle).
  const double lat = M_PI / 2 - M_PI * (127 + 0.5) / 128;
  EXPECT_NEAR(r.depth.at(10, 127), 2.2 / std::sin(-lat), 1e-3);
  int valid = 0;
  for (int v = 0; v < 128; v += 7) {
    for (int u = 0; u < 256; u += 5) {
      const float d = r.depth.at(u, v);
      if (d <= 0) continue;
      ++valid;
      const Eigen::Vector3d dir = pose.rotation * sphere.Ray(u, v);
      EXPECT_NEAR(w->Cast(pose.translation, dir, ro), d, 1e-3 * d);
    }
  }
  EXPECT_GT(valid, 300);
  const CameraModel pin = CameraModel::Pinhole(64, 48, 50, 50, 31.5, 23.5);
  const Rendered rp = w->Render(pose, pin, ro);
  for (int v = 0; v < 48; v += 5) {
    for (int u = 0; u < 64; u += 5) {
      const float z = rp.depth.at(u, v);
      if (z <= 0) continue;
      const Eigen::Vector3d ray = pin.Ray(u, v);
      const double range = w->Cast(pose.translation, pose.rotation * ray, ro);
      EXPECT_NEAR(range * ray.z(), z, 1e-3 * z);
    }
  }
}

TEST(SynthWorld, APointSeenByOneSphereProjectsIntoAnotherAtItsRenderedRange) {
  // The conventions check on our own world: unproject with T_world_sphere, project into a
  // neighbour, compare ranges.
  const auto w = TestWorld();
  const CameraModel cam = CameraModel::Equirectangular(512, 256);
  RenderOptions ro;
  const Pose a = w->VehiclePose(50, 3, 2.2), b = w->VehiclePose(53, 3, 2.2);
  const Rendered ra = w->Render(a, cam, ro), rb = w->Render(b, cam, ro);
  const RangeAgreement r = CheckRangeAgreement(ra.depth, a, cam, rb.depth, b, cam, 0.05, 2);
  EXPECT_GT(r.both, 5000);
  EXPECT_GT(r.fraction(), 0.95);
  // A wrong pose direction (T_sphere_world instead of T_world_sphere) breaks it.
  const RangeAgreement wrong = CheckRangeAgreement(ra.depth, a.Inverse(), cam, rb.depth, b.Inverse(), cam, 0.05, 2);
  EXPECT_LT(wrong.fraction(), 0.8);
}

TEST(SynthWorld, LightingAndTrafficChangeTheImage) {
  const auto w = TestWorld();
  const Pose pose = w->VehiclePose(20, 2, 1.5);
  const CameraModel cam = CameraModel::Pinhole(160, 120, 120, 120, 79.5, 59.5);
  RenderOptions base;
  const Rendered r0 = w->Render(pose, cam, base);
  RenderOptions dark = base;
  dark.lighting.gain = 0.5;
  const Rendered r1 = w->Render(pose, cam, dark);
  double m0 = 0, m1 = 0;
  for (size_t i = 0; i < r0.rgb.data.size(); ++i) {
    m0 += r0.rgb.data[i];
    m1 += r1.rgb.data[i];
  }
  EXPECT_NEAR(m1 / m0, 0.5, 0.05);
  EXPECT_TRUE(r0.depth == r1.depth);
  // A car parked in front of the camera changes the depth.
  Traffic traffic;
  traffic.cars.push_back({28.0, 0.0, 2.0, {0.8f, 0.1f, 0.1f}});
  RenderOptions with_car = base;
  with_car.traffic = &traffic;
  const Rendered r2 = w->Render(pose, cam, with_car);
  EXPECT_FALSE(r0.depth == r2.depth);
  const float centre = r2.depth.at(80, 70);
  EXPECT_GT(centre, 5.0f);
  EXPECT_LT(centre, 7.5f);  // the car's rear is 8 m - 2.2 m away
}

TEST(SynthWorld, TexturesCarryPhotometricDetail) {
  // Registration needs gradients: the mean absolute horizontal gradient of a street view must
  // be well above the sensor noise.
  const auto w = TestWorld();
  const Rendered r = w->Render(w->VehiclePose(60, 3, 2.2), CameraModel::Equirectangular(1024, 512), RenderOptions());
  double g = 0;
  int n = 0;
  for (int v = 0; v < 512; ++v) {
    for (int u = 1; u < 1024; ++u) {
      if (r.depth.at(u, v) <= 0) continue;
      g += std::abs(int(r.rgb.at(u, v, 1)) - int(r.rgb.at(u - 1, v, 1)));
      ++n;
    }
  }
  EXPECT_GT(n, 300000);
  EXPECT_GT(g / n, 3.0);
}

}  // namespace
}  // namespace spheremap::localizer::synth
