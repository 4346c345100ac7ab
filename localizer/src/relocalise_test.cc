#include "localizer/relocalise.h"

#include <chrono>
#include <cstdio>

#include "localizer/synth/world.h"
#include "matchers.h"

namespace spheremap::localizer {
namespace {

TEST(Relocalise, FindsTheSphereAndThePoseWithoutAPrior) {
  const auto world = synth::World::Generate({});
  const CameraModel sphere = CameraModel::Equirectangular(1024, 512);
  ReferenceOptions ro;
  ro.levels = 5;
  ro.salient_points = 0;
  // Ten spheres 8 m apart along the route.
  std::vector<RegistrationReference> refs;
  std::vector<RelocaliseCandidate> candidates;
  std::vector<Pose> poses;
  for (int k = 0; k < 10; ++k) {
    poses.push_back(world->VehiclePose(20 + 8.0 * k, 3, 2.2));
    const auto r = world->Render(poses.back(), sphere, {});
    refs.push_back(*RegistrationReference::FromPrepared(*PrepareReference(r.rgb, r.depth, sphere, ro)));
  }
  for (int k = 0; k < 10; ++k) candidates.push_back({&refs[k], SE3d::FromPose(poses[k])});
  // A pinhole near sphere 6, looking 100 degrees to the left of the route's direction.
  const Pose cam_pose = world->VehiclePose(20 + 8.0 * 6 + 0.4, 2.6, 2.0, 100 * M_PI / 180);
  const CameraModel pin = CameraModel::Pinhole(320, 240, 200, 200, 159.5, 119.5);
  const CurrentFrame cur = *CurrentFrame::Build(world->Render(cam_pose, pin, {}).rgb, pin, 5);
  RelocaliseOptions o;
  o.coarse.iterations = {0, 0, 0, 10, 15};
  o.fine.iterations = {20, 10, 15, 0, 0};
  const auto t0 = std::chrono::steady_clock::now();
  const RelocaliseResult r = Relocalise(candidates, cur, o);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  std::printf("relocalise: %.1f ms for %zu candidates x %d headings (%.2f ms per sphere)\n", ms, candidates.size(),
              o.headings, ms / candidates.size());
  ASSERT_TRUE(r.ok()) << r.best << " " << RegistrationStatusName(r.registration.status) << " " << r.registration.message;
  EXPECT_EQ(r.best, 6);
  const SE3d err = SE3d::FromPose(cam_pose).inverse() * r.T_world_cur;
  EXPECT_LT(err.translation().norm(), 0.02);
  EXPECT_LT(SE3d::LogSO3(err.unit_quaternion()).norm() * 180 / M_PI, 0.2);
}

TEST(Relocalise, SaysSoWhenNothingMatches) {
  const auto world = synth::World::Generate({});
  const CameraModel sphere = CameraModel::Equirectangular(256, 128);
  ReferenceOptions ro;
  ro.levels = 4;
  ro.salient_points = 0;
  const Pose p = world->VehiclePose(20, 3, 2.2);
  const auto rendered = world->Render(p, sphere, {});
  const RegistrationReference ref = *RegistrationReference::FromPrepared(*PrepareReference(rendered.rgb, rendered.depth, sphere, ro));
  // A camera looking straight up into the sky: nothing of the sphere is in view.
  Pose sky = synth::World::CameraPose(p.translation + Eigen::Vector3d(0, 0, 300), 0);
  const CameraModel pin = CameraModel::Pinhole(160, 120, 100, 100, 79.5, 59.5);
  const CurrentFrame cur = *CurrentFrame::Build(world->Render(sky, pin, {}).rgb, pin, 4);
  const RelocaliseResult r = Relocalise({{&ref, SE3d::FromPose(p)}}, cur);
  EXPECT_FALSE(r.ok());
}

}  // namespace
}  // namespace spheremap::localizer
