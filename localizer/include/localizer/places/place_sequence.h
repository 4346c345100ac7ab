#pragma once
// Place recognition over a short run of frames: SeqSLAM's idea (a place is a stretch of views,
// not one) with the client's own motion between the frames (visual odometry). A single view of a
// repetitive street looks like several places; the places the frames before it looked like must
// lie where the motion puts them. Each candidate of the latest frame is a hypothesis of where its
// camera is (its sphere's pose, the candidate's yaw and viewpoint); an earlier frame supports it
// with its best candidate whose camera lies within `radius_m` of where the hypothesis and the
// motion put that frame. Candidates are ranked by their mean support over the frames.
// Thread-safety: a free function of its inputs.

#include <functional>
#include <vector>

#include "localizer/places/candidate.h"
#include "core/status.h"
#include "core/se3.h"

namespace spheremap::localizer::places {

struct SequenceFrame {
  std::vector<PlaceCandidate> candidates;  // PlaceRecognizer::Query's, best first
  SE3d T_latest_frame;                     // this frame's camera in the latest frame's camera frame
};

struct SequenceVoteOptions {
  // An earlier frame's candidate supports a hypothesis when the camera it implies lies within this
  // horizontal distance (metres) of where the hypothesis and the motion put the frame. Default 6
  // (a place of the index is 5 m; the yaw of a signature candidate is good to a few degrees,
  // which over 20 m of motion is 1-2 m).
  double radius_m = 6.0;
  int k = 10;  // candidates returned
  // A verified pose whose SequenceSupport is below this is not trusted. Default 0.5.
  double min_support = 0.5;
  // SequenceSupport counts only each earlier frame's best this many candidates: deeper lists
  // cover so much of a map that a wrong pose finds support by chance (with 50 of the seed-1
  // city's 253 spheres, poses 120-170 m off were supported by 56-100% of the frames). Default 5.
  int support_candidates = 5;
  // The latest frame's own ranking may miss its place (after a lane change the right place was
  // not among the 50 candidates of 4% of the 1,022-sphere city's queries). Each earlier frame's
  // best `propagate` candidates also propose where the latest camera is (the candidate's camera
  // moved by the odometry to the latest frame), as a candidate of the map sphere nearest to it;
  // a proposal within `propagate_merge_m` of one already made (heading within 30 deg of it) is
  // not added again, nor one farther than `radius_m` from every sphere of the map. Needs
  // VoteSequence's `nearest_sphere`; 0: only the latest frame's candidates are ranked.
  int propagate = 3;
  double propagate_merge_m = 2.0;
};

// A map sphere and its T_world_sphere.
struct NearestSphere {
  SphereId id = kInvalidSphereId;
  SE3d T_world_sphere;
};
// The k map spheres nearest to a position (map frame), nearest first.
using NearestSpheres = std::function<Result<std::vector<NearestSphere>>(const Eigen::Vector3d& position, int k)>;

// The camera pose a candidate implies: its sphere's pose, turned by its yaw about the sphere's
// y and moved to its viewpoint.
SE3d CandidateCameraPose(const PlaceCandidate& candidate, const SE3d& T_world_sphere);

// `frames`: oldest first, the latest last (its T_latest_frame the identity). `sphere_pose` gives
// a candidate sphere's T_world_sphere (the map's headers). The latest frame's candidates and
// those proposed by the earlier frames (`propagate`; with `nearest_sphere`, the map's nearest
// sphere to a position), ranked by the sequence, each with its score replaced by the sequence
// score (the mean over the frames of the supporting candidate's score, the proposing frame's own
// included; a frame without support adds its lowest candidate's score). InvalidArgument when
// there is no frame; errors of `sphere_pose` and `nearest_sphere` are returned as they are.
Result<std::vector<PlaceCandidate>> VoteSequence(const std::vector<SequenceFrame>& frames,
                                                 const std::function<Result<SE3d>(SphereId)>& sphere_pose,
                                                 const SequenceVoteOptions& options = {},
                                                 const NearestSpheres& nearest_sphere = nullptr);

// `c` moved to the camera `T_world_camera`: the same place's candidate of the sphere
// (`T_world_sphere`) with that camera's yaw and its position as the viewpoint.
PlaceCandidate CandidateAt(const PlaceCandidate& c, SphereId sphere, const SE3d& T_world_sphere,
                           const SE3d& T_world_camera);

// Dense registration reaches a camera best from a sphere a few metres ahead of it, which sees what
// the camera sees (on the 1,022-sphere city the right poses had the camera 1.5-4.6 m behind
// their sphere; from a sphere beside or behind it registrations stopped 1-4 m off). The `n` map
// spheres nearest to `ahead_m` in front of the camera `T_world_camera` (e.g. CandidateCameraPose
// of `c`), each as `c` started at that camera (CandidateAt).
Result<std::vector<PlaceCandidate>> CandidatesAhead(const PlaceCandidate& c, const SE3d& T_world_camera, double ahead_m,
                                                    int n, const NearestSpheres& nearest);

// How well the frames before the latest support a pose of the latest camera (a verified
// relocalisation): the share of them (0..1) with one of their best `support_candidates`
// candidates (best first, as Query gives them) whose camera lies within `radius_m`
// of where `T_world_latest` and the motion put that frame. A pose at the right place has the
// frames before it where their own candidates are; a wrong one (a junction's cross street, the
// street's other direction) puts them where nothing looked like them. 1 when there is no earlier
// frame.
Result<double> SequenceSupport(const std::vector<SequenceFrame>& frames, const SE3d& T_world_latest,
                               const std::function<Result<SE3d>(SphereId)>& sphere_pose,
                               const SequenceVoteOptions& options = {});

}  // namespace spheremap::localizer::places
