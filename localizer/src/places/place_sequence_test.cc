#include "localizer/places/place_sequence.h"

#include <algorithm>
#include <map>

#include "matchers.h"

namespace spheremap::localizer::places {
namespace {

using ::spheremap::testing::StatusIs;

// Spheres along the world's x axis, looking along it (sphere z forward -> world +x, x right ->
// world -y, y down -> world -z), at x = `x0` + 10 m * i.
std::map<SphereId, SE3d> Street(SphereId first, double x0, int n) {
  Eigen::Matrix3d R;
  R.col(0) = Eigen::Vector3d(0, -1, 0);
  R.col(1) = Eigen::Vector3d(0, 0, -1);
  R.col(2) = Eigen::Vector3d(1, 0, 0);
  std::map<SphereId, SE3d> out;
  for (int i = 0; i < n; ++i) out[first + i] = SE3d(Eigen::Quaterniond(R), Eigen::Vector3d(x0 + 10.0 * i, 0, 2));
  return out;
}

// The street (spheres 1-5 at x = 0..40) and a repeat of it far away (spheres 11-15 at x =
// 1000..1040).
std::map<SphereId, SE3d> StreetAndItsRepeat() {
  auto poses = Street(1, 0, 5);
  for (const auto& [id, T] : Street(11, 1000, 5)) poses[id] = T;
  return poses;
}

// The poses of `poses` by id (NotFound for another).
std::function<Result<SE3d>(SphereId)> PoseOf(const std::map<SphereId, SE3d>& poses) {
  return [&poses](SphereId id) -> Result<SE3d> {
    auto it = poses.find(id);
    if (it == poses.end()) return absl::NotFoundError("no sphere " + std::to_string(id));
    return it->second;
  };
}

PlaceCandidate Candidate(SphereId id, float score, float yaw = 0) {
  PlaceCandidate c;
  c.sphere = id;
  c.score = score;
  c.yaw = yaw;
  return c;
}

// The k spheres of `poses` nearest to `p`.
std::vector<NearestSphere> NearestOf(const std::map<SphereId, SE3d>& poses, const Eigen::Vector3d& p, int k) {
  std::vector<NearestSphere> all;
  for (const auto& [id, T] : poses) all.push_back({id, T});
  std::sort(all.begin(), all.end(), [&](const NearestSphere& a, const NearestSphere& b) {
    return (a.T_world_sphere.translation() - p).norm() < (b.T_world_sphere.translation() - p).norm();
  });
  all.resize(std::min(all.size(), size_t(k)));
  return all;
}

TEST(PlaceSequence, TheCandidatesAheadAreTheSpheresInFrontOfTheCameraStartedAtIt) {
  // Spheres every 10 m along +x; a candidate of sphere 2 (x = 10) whose camera is 3 m to its left
  // and 4 m back (x = 6), looking along the street: 2.5 m ahead of the camera (x = 8.5) the
  // nearest spheres are 2 (x = 10) then 1 (x = 0).
  const auto street = Street(1, 0, 4);
  PlaceCandidate c = Candidate(2, 0.9f, 0.1f);
  c.viewpoint = Eigen::Vector3f(-3, 0.7f, -4);
  const SE3d camera = CandidateCameraPose(c, street.at(2));
  ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> ahead,
                       CandidatesAhead(c, CandidateCameraPose(c, street.at(2)), 2.5, 2, [&](const Eigen::Vector3d& p, int k) -> Result<std::vector<NearestSphere>> {
                         return NearestOf(street, p, k);
                       }));
  ASSERT_EQ(ahead.size(), 2u);
  EXPECT_EQ(ahead[0].sphere, 2);
  EXPECT_EQ(ahead[1].sphere, 1);
  for (const PlaceCandidate& a : ahead) {
    // The same camera, expressed at the other sphere: its pose, its score, its place.
    const SE3d T = CandidateCameraPose(a, street.at(a.sphere));
    EXPECT_LT((T.translation() - camera.translation()).norm(), 1e-5);
    EXPECT_LT((T.rotationMatrix() - camera.rotationMatrix()).norm(), 1e-5);
    EXPECT_FLOAT_EQ(a.score, 0.9f);
    EXPECT_NEAR((a.position.cast<double>() - street.at(a.sphere).translation()).norm(), 0, 1e-5);
  }
  EXPECT_NEAR(ahead[1].viewpoint.z(), 6, 1e-5);  // 6 m in front of sphere 1
}

TEST(PlaceSequence, TheCameraACandidateImpliesIsItsSphereTurnedByItsYawAtItsViewpoint) {
  const auto street = Street(1, 0, 1);
  PlaceCandidate c = Candidate(1, 1, static_cast<float>(M_PI / 2));  // looking to the sphere's right
  c.viewpoint = Eigen::Vector3f(-3, 0.7f, 0);                        // 3 m to its left, 0.7 m lower
  const SE3d T = CandidateCameraPose(c, street.at(1));
  EXPECT_NEAR((T.translation() - Eigen::Vector3d(0, 3, 1.3)).norm(), 0, 1e-6);
  // The camera's optical axis: the sphere's right, world -y.
  EXPECT_NEAR((T.rotationMatrix().col(2) - Eigen::Vector3d(0, -1, 0)).norm(), 0, 1e-6);
}

TEST(PlaceSequence, EarlierFramesWhereTheMotionPutsThemOutvoteARepeatedPlace) {
  // The right street (spheres 1-5 at x = 0..40) and a repeat of its last block far away (spheres
  // 11-15 at x = 1000..1040). The latest frame, at sphere 5, looks more like sphere 15; the two
  // frames before it, 10 and 20 m back, looked like spheres 4 and 3 and like nothing near 1030 or
  // 1020.
  const auto poses = StreetAndItsRepeat();
  const auto pose_of = PoseOf(poses);
  std::vector<SequenceFrame> frames(3);
  frames[0].candidates = {Candidate(3, 0.6f), Candidate(12, 0.3f)};  // 20 m back: x = 20; 1010 is not 1020
  frames[0].T_latest_frame = SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, -20));
  frames[1].candidates = {Candidate(4, 0.7f), Candidate(2, 0.2f)};  // 10 m back: x = 30
  frames[1].T_latest_frame = SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, -10));
  frames[2].candidates = {Candidate(15, 0.8f), Candidate(5, 0.7f), Candidate(14, 0.5f)};
  ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> alone, VoteSequence({frames[2]}, pose_of));
  EXPECT_EQ(alone[0].sphere, 15);  // one frame: its own ranking
  EXPECT_FLOAT_EQ(alone[0].score, 0.8f);
  ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> seq, VoteSequence(frames, pose_of));
  ASSERT_EQ(seq.size(), 3u);
  EXPECT_EQ(seq[0].sphere, 5);
  EXPECT_NEAR(seq[0].score, (0.7f + 0.7f + 0.6f) / 3, 1e-6);
  // Sphere 15 is supported by nothing: each earlier frame adds its lowest score.
  const auto s15 = std::find_if(seq.begin(), seq.end(), [](const PlaceCandidate& c) { return c.sphere == 15; });
  ASSERT_NE(s15, seq.end());
  EXPECT_NEAR(s15->score, (0.8f + 0.2f + 0.3f) / 3, 1e-6);
  // A motion wrong by 15 m finds no support for the right place either.
  frames[1].T_latest_frame = SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, -25));
  frames[0].T_latest_frame = SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, -35));
  ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> off, VoteSequence(frames, pose_of));
  EXPECT_EQ(off[0].sphere, 15);
  // Bad input: no frame; an unknown sphere.
  EXPECT_THAT(VoteSequence({}, pose_of), StatusIs(absl::StatusCode::kInvalidArgument, "no frame"));
  frames[0].candidates.push_back(Candidate(99, 0.1f));
  EXPECT_THAT(VoteSequence(frames, pose_of), StatusIs(absl::StatusCode::kNotFound, "no sphere 99"));
}

TEST(PlaceSequence, EarlierFramesProposeThePlaceTheLatestFrameMissed) {
  // As above, but the latest frame (at x = 40) did not rank its own place (sphere 5) at all. The
  // frames before it, moved by the odometry, put its camera there: the proposal is a candidate of
  // the map's nearest sphere to it, and the sequence ranks it first.
  const auto poses = StreetAndItsRepeat();
  const auto pose_of = PoseOf(poses);
  int lookups = 0;
  NearestSpheres nearest = [&](const Eigen::Vector3d& p, int k) -> Result<std::vector<NearestSphere>> {
    ++lookups;
    return NearestOf(poses, p, k);
  };
  std::vector<SequenceFrame> frames(3);
  frames[0].candidates = {Candidate(3, 0.6f), Candidate(12, 0.3f)};  // x = 20 (or 1010)
  frames[0].T_latest_frame = SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, -20));
  frames[1].candidates = {Candidate(4, 0.7f), Candidate(2, 0.2f)};  // x = 30 (or 10)
  frames[1].T_latest_frame = SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, -10));
  frames[2].candidates = {Candidate(15, 0.8f), Candidate(14, 0.5f)};
  ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> own, VoteSequence(frames, pose_of));
  ASSERT_EQ(own.size(), 2u);  // without the map's nearest spheres: the latest frame's candidates
  EXPECT_EQ(own[0].sphere, 15);
  ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> seq, VoteSequence(frames, pose_of, {}, nearest));
  ASSERT_FALSE(seq.empty());
  EXPECT_EQ(seq[0].sphere, 5);
  EXPECT_NEAR(seq[0].viewpoint.norm(), 0, 1e-4);  // the camera at the sphere, looking its way
  EXPECT_NEAR(seq[0].yaw, 0, 1e-4);
  EXPECT_NEAR(seq[0].position.x(), 40, 1e-4);
  // Frame 0 proposed it (0.6), frame 1 supports it (0.7), the latest adds its lowest score.
  EXPECT_NEAR(seq[0].score, (0.6f + 0.7f + 0.5f) / 3, 1e-6);
  // Frame 1's proposal at the same place, and frame 0's at 1030 (the latest frame's own sphere
  // 14), were merged: one candidate per place.
  EXPECT_EQ(std::count_if(seq.begin(), seq.end(), [](const PlaceCandidate& c) { return c.sphere == 5; }), 1);
  EXPECT_EQ(std::count_if(seq.begin(), seq.end(), [](const PlaceCandidate& c) { return c.sphere == 14; }), 1);
  // Frame 1's second candidate (x = 10) proposes x = 20 (sphere 3), supported by nothing.
  const auto s3 = std::find_if(seq.begin(), seq.end(), [](const PlaceCandidate& c) { return c.sphere == 3; });
  ASSERT_NE(s3, seq.end());
  EXPECT_NEAR(s3->score, (0.3f + 0.2f + 0.5f) / 3, 1e-6);
  EXPECT_EQ(lookups, 2);
  // A proposal far from every sphere is not a place of the map: an odometry 100 m off the street
  // proposes nothing.
  std::vector<SequenceFrame> aside = frames;
  for (int f = 0; f < 2; ++f) {
    aside[f].T_latest_frame = SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(100, 0, 0)) * aside[f].T_latest_frame;
  }
  ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> lost, VoteSequence(aside, pose_of, {}, nearest));
  EXPECT_EQ(lost.size(), 2u);
  // propagate 0: the latest frame's candidates only; the lookup's error is returned.
  SequenceVoteOptions none;
  none.propagate = 0;
  ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> off, VoteSequence(frames, pose_of, none, nearest));
  EXPECT_EQ(off.size(), 2u);
  NearestSpheres broken = [](const Eigen::Vector3d&, int) -> Result<std::vector<NearestSphere>> {
    return absl::UnavailableError("map closed");
  };
  EXPECT_THAT(VoteSequence(frames, pose_of, {}, broken), StatusIs(absl::StatusCode::kUnavailable, "map closed"));
}

TEST(PlaceSequence, AVerifiedPoseIsSupportedWhenTheFramesBeforeItLieWhereTheirCandidatesAre) {
  const auto poses = Street(1, 0, 5);  // x = 0..40, looking along +x
  const auto pose_of = PoseOf(poses);
  std::vector<SequenceFrame> frames(3);
  frames[0].candidates = {Candidate(3, 0.6f)};  // x = 20
  frames[0].T_latest_frame = SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, -20));
  frames[1].candidates = {Candidate(4, 0.7f)};  // x = 30
  frames[1].T_latest_frame = SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, -10));
  frames[2].candidates = {Candidate(5, 0.7f)};
  const SE3d right = CandidateCameraPose(frames[2].candidates[0], poses.at(5));  // at x = 40, looking along +x
  ASSERT_OK_AND_ASSIGN(double all, SequenceSupport(frames, right, pose_of));
  EXPECT_DOUBLE_EQ(all, 1.0);
  // The same place looking the other way (the street's other direction): the frames before it
  // would be at x = 50 and 60, where nothing looked like them.
  const SE3d back = right * SE3d(Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY())), Eigen::Vector3d::Zero());
  ASSERT_OK_AND_ASSIGN(double none, SequenceSupport(frames, back, pose_of));
  EXPECT_DOUBLE_EQ(none, 0.0);
  // 8 m to the side (beyond the 6 m radius): each earlier frame 8 m from its candidate.
  const SE3d side(right.unit_quaternion(), right.translation() + Eigen::Vector3d(0, 8, 0));
  ASSERT_OK_AND_ASSIGN(double far, SequenceSupport(frames, side, pose_of));
  EXPECT_DOUBLE_EQ(far, 0.0);
  // 4 m to the side is within the 6 m radius for both.
  const SE3d near(right.unit_quaternion(), right.translation() + Eigen::Vector3d(0, 4, 0));
  ASSERT_OK_AND_ASSIGN(double close, SequenceSupport(frames, near, pose_of));
  EXPECT_DOUBLE_EQ(close, 1.0);
  // One frame alone has nothing to disagree with; an unknown sphere is an error.
  ASSERT_OK_AND_ASSIGN(double alone, SequenceSupport({frames[2]}, back, pose_of));
  EXPECT_DOUBLE_EQ(alone, 1.0);
  frames[1].candidates.push_back(Candidate(99, 0.1f));
  EXPECT_THAT(SequenceSupport(frames, right, pose_of), StatusIs(absl::StatusCode::kNotFound, "no sphere 99"));
}

}  // namespace
}  // namespace spheremap::localizer::places
