#include "localizer/relocalise.h"

#include <chrono>
#include <cmath>
#include <cstdio>

#include "localizer/synth/world.h"
#include "matchers.h"

namespace spheremap::localizer {
namespace {

// A synthetic sphere (width x width/2, with depth) at `pose`, prepared for registration.
RegistrationReference SphereAt(const synth::World& world, const Pose& pose, int width, int levels) {
  const CameraModel sphere = CameraModel::Equirectangular(width, width / 2);
  ReferenceOptions ro;
  ro.levels = levels;
  ro.salient_points = 0;
  const auto rendered = world.Render(pose, sphere, {});
  return *RegistrationReference::FromPrepared(*PrepareReference(rendered.rgb, rendered.depth, sphere, ro));
}

TEST(Relocalise, FindsTheSphereAndThePoseWithoutAPrior) {
  const auto world = synth::World::Generate({});
  // Ten spheres 8 m apart along the route.
  std::vector<RegistrationReference> refs;
  std::vector<RelocaliseCandidate> candidates;
  std::vector<Pose> poses;
  for (int k = 0; k < 10; ++k) {
    poses.push_back(world->VehiclePose(20 + 8.0 * k, 3, 2.2));
    refs.push_back(SphereAt(*world, poses.back(), 1024, 5));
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

TEST(Relocalise, OffsetsReachACameraMetresFromTheSphere) {
  // A camera 1.4 m across, 0.7 m lower and 0.6 m ahead of the sphere (1.7 m away): dense
  // registration started at the sphere's centre does not get there; started from the offsets it does.
  const auto world = synth::World::Generate({});
  const Pose sphere_pose = world->VehiclePose(40, 3, 2.2);
  const RegistrationReference ref = SphereAt(*world, sphere_pose, 1024, 3);
  const Pose cam_pose = world->VehiclePose(40.6, 1.6, 1.5, 10 * M_PI / 180);
  const CameraModel pin = CameraModel::Pinhole(640, 480, 400, 400, 319.5, 239.5);
  const CurrentFrame cur = *CurrentFrame::Build(world->Render(cam_pose, pin, {}).rgb, pin, 3);
  RelocaliseOptions o = RelocaliseOptionsForLevels(3);
  // The heading place recognition would give: the camera's, in the sphere's frame.
  const SE3d T_sphere_cam = SE3d::FromPose(sphere_pose).inverse() * SE3d::FromPose(cam_pose);
  const Eigen::Vector3d axis = T_sphere_cam.unit_quaternion() * Eigen::Vector3d::UnitZ();
  const RelocaliseCandidate c{&ref, SE3d::FromPose(sphere_pose), {std::atan2(axis.x(), axis.z())}};
  auto error_m = [&](const RelocaliseResult& r) {
    return (SE3d::FromPose(cam_pose).inverse() * r.T_world_cur).translation().norm();
  };
  const RelocaliseResult centre = Relocalise({c}, cur, o);
  for (double x : {-1.0, 0.0, 1.0}) {
    for (double y : {0.0, 0.7}) {
      for (double z : {-1.0, 0.0, 1.0}) o.offsets.emplace_back(x, y, z);
    }
  }
  const RelocaliseResult offsets = Relocalise({c}, cur, o);
  std::printf("camera at (%.2f %.2f %.2f) in the sphere's frame: %.3f m off from its centre, %.3f m from the offsets\n",
              T_sphere_cam.translation().x(), T_sphere_cam.translation().y(), T_sphere_cam.translation().z(),
              error_m(centre), error_m(offsets));
  EXPECT_GT(error_m(centre), 0.3);
  ASSERT_TRUE(offsets.ok()) << offsets.registration.message;
  EXPECT_LT(error_m(offsets), 0.1);
  EXPECT_LT(offsets.scores[0], centre.scores[0]);
}

TEST(Relocalise, ACandidateStartsAtItsPositionAndTheOffsetsAreAboutIt) {
  // A camera 3 m across and 0.7 m lower than the sphere (a car on the next lane; place
  // recognition's viewpoint gives where): out of reach from the centre and its 1 m grid, reached
  // from the candidate's position.
  const auto world = synth::World::Generate({});
  const Pose sphere_pose = world->VehiclePose(40, 3, 2.2);
  const RegistrationReference ref = SphereAt(*world, sphere_pose, 1024, 3);
  const Pose cam_pose = world->VehiclePose(40.4, 0.0, 1.5, 5 * M_PI / 180);
  const CameraModel pin = CameraModel::Pinhole(640, 480, 400, 400, 319.5, 239.5);
  const CurrentFrame cur = *CurrentFrame::Build(world->Render(cam_pose, pin, {}).rgb, pin, 3);
  const SE3d T_sphere_cam = SE3d::FromPose(sphere_pose).inverse() * SE3d::FromPose(cam_pose);
  const Eigen::Vector3d axis = T_sphere_cam.unit_quaternion() * Eigen::Vector3d::UnitZ();
  RelocaliseCandidate c{&ref, SE3d::FromPose(sphere_pose), {std::atan2(axis.x(), axis.z())}};
  auto error_m = [&](const RelocaliseResult& r) {
    return (SE3d::FromPose(cam_pose).inverse() * r.T_world_cur).translation().norm();
  };
  RelocaliseOptions o = RelocaliseOptionsForLevels(3);
  for (double x : {-1.0, 0.0, 1.0}) {
    for (double z : {-1.0, 0.0, 1.0}) o.offsets.emplace_back(x, 0.0, z);
  }
  const RelocaliseResult centre = Relocalise({c}, cur, o);
  // The viewpoint place recognition would report (its -3 m / 0.7 m synthesised panorama).
  c.position = Eigen::Vector3d(T_sphere_cam.translation().x() > 0 ? 3.0 : -3.0, 0.7, 0.0);
  const RelocaliseResult viewpoint = Relocalise({c}, cur, o);
  std::printf("camera at (%.2f %.2f %.2f) in the sphere's frame: %.3f m off from the centre's grid, %.3f m from the "
              "viewpoint's\n",
              T_sphere_cam.translation().x(), T_sphere_cam.translation().y(), T_sphere_cam.translation().z(),
              error_m(centre), error_m(viewpoint));
  EXPECT_NEAR(std::abs(T_sphere_cam.translation().x()), 3.0, 0.01);
  EXPECT_GT(error_m(centre), 0.3);
  ASSERT_TRUE(viewpoint.ok()) << viewpoint.registration.message;
  EXPECT_LT(error_m(viewpoint), 0.1);
}

TEST(Relocalise, SeveralCandidatesAreRefinedAndTheConvergedOneOfLowestResidualWins) {
  // The right sphere and two others 30 and 60 m along: with refine_candidates = 3 every candidate
  // that registered coarsely is refined; the result is the right one's refinement, and the
  // per-candidate refined residuals say which converged.
  const auto world = synth::World::Generate({});
  std::vector<Pose> poses = {world->VehiclePose(100, 3, 2.2), world->VehiclePose(40, 3, 2.2),
                             world->VehiclePose(70, 3, 2.2)};
  std::vector<RegistrationReference> refs;
  for (const Pose& p : poses) refs.push_back(SphereAt(*world, p, 1024, 4));
  const Pose cam_pose = world->VehiclePose(40.4, 2.6, 2.0);
  const CameraModel pin = CameraModel::Pinhole(320, 240, 200, 200, 159.5, 119.5);
  const CurrentFrame cur = *CurrentFrame::Build(world->Render(cam_pose, pin, {}).rgb, pin, 4);
  std::vector<RelocaliseCandidate> candidates;
  for (size_t k = 0; k < poses.size(); ++k) candidates.push_back({&refs[k], SE3d::FromPose(poses[k]), {0.0}});
  RelocaliseOptions o = RelocaliseOptionsForLevels(4);
  o.refine_candidates = 3;
  const RelocaliseResult r = Relocalise(candidates, cur, o);
  ASSERT_TRUE(r.ok()) << r.registration.message;
  EXPECT_EQ(r.best, 1);
  ASSERT_EQ(r.refined_scores.size(), 3u);
  EXPECT_DOUBLE_EQ(r.refined_scores[1], r.registration.residual_mad);
  for (size_t k : {0, 2}) EXPECT_GT(r.refined_scores[k], r.refined_scores[1]);  // infinity: not converged
  EXPECT_LT((SE3d::FromPose(cam_pose).inverse() * r.T_world_cur).translation().norm(), 0.05);
  // One refined (the default): only the coarse best has a refined residual.
  o.refine_candidates = 1;
  const RelocaliseResult one = Relocalise(candidates, cur, o);
  int refined = 0;
  for (double v : one.refined_scores) refined += std::isfinite(v);
  EXPECT_LE(refined, 1);
  EXPECT_TRUE(std::isfinite(one.refined_scores[one.best]) || !one.ok());
}

TEST(Relocalise, SaysSoWhenNothingMatches) {
  const auto world = synth::World::Generate({});
  const Pose p = world->VehiclePose(20, 3, 2.2);
  const RegistrationReference ref = SphereAt(*world, p, 256, 4);
  // A camera looking straight up into the sky: nothing of the sphere is in view.
  Pose sky = synth::World::CameraPose(p.translation + Eigen::Vector3d(0, 0, 300), 0);
  const CameraModel pin = CameraModel::Pinhole(160, 120, 100, 100, 79.5, 59.5);
  const CurrentFrame cur = *CurrentFrame::Build(world->Render(sky, pin, {}).rgb, pin, 4);
  const RelocaliseResult r = Relocalise({{&ref, SE3d::FromPose(p)}}, cur);
  EXPECT_FALSE(r.ok());
}

}  // namespace
}  // namespace spheremap::localizer
