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
  for (int k = 0; k < 10; ++k) candidates.push_back({&refs[k], SE3d::FromPose(poses[k]), {}, Eigen::Vector3d::Zero()});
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
  // One thread gives the same result to the bit (the candidates are independent), with the
  // offsets and several refined candidates too.
  o.offsets = {Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(-1, 0, 0)};
  o.refine_candidates = 3;
  o.local_step = 0.3;
  RelocaliseOptions one = o;
  one.threads = 1;
  const auto t1 = std::chrono::steady_clock::now();
  const RelocaliseResult a = Relocalise(candidates, cur, o);
  const auto t2 = std::chrono::steady_clock::now();
  const RelocaliseResult b = Relocalise(candidates, cur, one);
  const auto t3 = std::chrono::steady_clock::now();
  std::printf("relocalise with offsets: %.1f ms with %d threads, %.1f ms with 1\n",
              std::chrono::duration<double, std::milli>(t2 - t1).count(), o.threads,
              std::chrono::duration<double, std::milli>(t3 - t2).count());
  EXPECT_EQ(a.best, b.best);
  EXPECT_EQ(a.scores, b.scores);
  EXPECT_EQ(a.refined_scores, b.refined_scores);
  EXPECT_TRUE(a.T_world_cur.matrix() == b.T_world_cur.matrix());
}

// A 1024x512 sphere 40 m along the route (3 m across, 2.2 m up) and a 640x480 pinhole camera
// near it, with the candidate place recognition would give: the sphere at the camera's heading.
struct NearbyCamera {
  Pose sphere_pose, cam_pose;
  RegistrationReference ref;
  CurrentFrame cur;
  SE3d T_sphere_cam;
  RelocaliseCandidate Candidate() const {
    const Eigen::Vector3d axis = T_sphere_cam.unit_quaternion() * Eigen::Vector3d::UnitZ();
    return {&ref, SE3d::FromPose(sphere_pose), {std::atan2(axis.x(), axis.z())}};
  }
  double ErrorM(const RelocaliseResult& r) const {
    return (SE3d::FromPose(cam_pose).inverse() * r.T_world_cur).translation().norm();
  }
};

NearbyCamera MakeNearbyCamera(const synth::World& world, double along, double across, double height, double yaw) {
  NearbyCamera n;
  n.sphere_pose = world.VehiclePose(40, 3, 2.2);
  n.ref = SphereAt(world, n.sphere_pose, 1024, 3);
  n.cam_pose = world.VehiclePose(40 + along, across, height, yaw);
  const CameraModel pin = CameraModel::Pinhole(640, 480, 400, 400, 319.5, 239.5);
  n.cur = *CurrentFrame::Build(world.Render(n.cam_pose, pin, {}).rgb, pin, 3);
  n.T_sphere_cam = SE3d::FromPose(n.sphere_pose).inverse() * SE3d::FromPose(n.cam_pose);
  return n;
}

TEST(Relocalise, OffsetsReachACameraMetresFromTheSphere) {
  // A camera 1.4 m across, 0.7 m lower and 0.6 m ahead of the sphere (1.7 m away): dense
  // registration started at the sphere's centre does not get there; started from the offsets it does.
  const auto world = synth::World::Generate({});
  const NearbyCamera n = MakeNearbyCamera(*world, 0.6, 1.6, 1.5, 10 * M_PI / 180);
  RelocaliseOptions o = RelocaliseOptionsForLevels(3);
  const RelocaliseResult centre = Relocalise({n.Candidate()}, n.cur, o);
  for (double x : {-1.0, 0.0, 1.0}) {
    for (double y : {0.0, 0.7}) {
      for (double z : {-1.0, 0.0, 1.0}) o.offsets.emplace_back(x, y, z);
    }
  }
  const RelocaliseResult offsets = Relocalise({n.Candidate()}, n.cur, o);
  const Eigen::Vector3d t = n.T_sphere_cam.translation();
  std::printf("camera at (%.2f %.2f %.2f) in the sphere's frame: %.3f m off from its centre, %.3f m from the offsets\n",
              t.x(), t.y(), t.z(), n.ErrorM(centre), n.ErrorM(offsets));
  EXPECT_GT(n.ErrorM(centre), 0.3);
  ASSERT_TRUE(offsets.ok()) << offsets.registration.message;
  EXPECT_LT(n.ErrorM(offsets), 0.1);
  EXPECT_LT(offsets.scores[0], centre.scores[0]);
}

TEST(Relocalise, ACandidateStartsAtItsPositionAndTheOffsetsAreAboutIt) {
  // A camera 3 m across and 0.7 m lower than the sphere (a car on the next lane; place
  // recognition's viewpoint gives where): out of reach from the centre and its 1 m grid, reached
  // from the candidate's position.
  const auto world = synth::World::Generate({});
  const NearbyCamera n = MakeNearbyCamera(*world, 0.4, 0.0, 1.5, 5 * M_PI / 180);
  RelocaliseOptions o = RelocaliseOptionsForLevels(3);
  for (double x : {-1.0, 0.0, 1.0}) {
    for (double z : {-1.0, 0.0, 1.0}) o.offsets.emplace_back(x, 0.0, z);
  }
  RelocaliseCandidate c = n.Candidate();
  const RelocaliseResult centre = Relocalise({c}, n.cur, o);
  // The viewpoint place recognition would report (its -3 m / 0.7 m synthesised panorama).
  const Eigen::Vector3d t = n.T_sphere_cam.translation();
  c.position = Eigen::Vector3d(t.x() > 0 ? 3.0 : -3.0, 0.7, 0.0);
  const RelocaliseResult viewpoint = Relocalise({c}, n.cur, o);
  std::printf("camera at (%.2f %.2f %.2f) in the sphere's frame: %.3f m off from the centre's grid, %.3f m from the "
              "viewpoint's\n",
              t.x(), t.y(), t.z(), n.ErrorM(centre), n.ErrorM(viewpoint));
  EXPECT_NEAR(std::abs(t.x()), 3.0, 0.01);
  EXPECT_GT(n.ErrorM(centre), 0.3);
  ASSERT_TRUE(viewpoint.ok()) << viewpoint.registration.message;
  EXPECT_LT(n.ErrorM(viewpoint), 0.1);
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
  const RelocaliseResult r = Relocalise({{&ref, SE3d::FromPose(p), {}, Eigen::Vector3d::Zero()}}, cur);
  EXPECT_FALSE(r.ok());
}

}  // namespace
}  // namespace spheremap::localizer
