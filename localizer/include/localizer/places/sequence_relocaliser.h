#pragma once
// Relocalisation from a short run of frames (place_sequence.h): a client ranks a frame every few
// frames while it drives (AddFrame, with its odometry pose), and when it needs a pose the latest
// frame is ranked with the kept ones (VoteSequence), verified by dense registration
// (CandidateVerifier): the sequence's place only, first from the sphere ahead of its camera; a
// pose that did not register very well is checked against the kept frames (SequenceSupport) and
// confirmed by the last of them (its registration from where the pose puts it).
// Measured on the synthetic cities (docs/PERFORMANCE.md, sessions 14-15): top-1 88% -> 99-100%
// with 10 frames 3 apart, relocalisation 85-87% (single frames) -> 97.0% (1,022 spheres, none
// wrong) and 91.0% (seed-1 city, 0.6% wrong: beside the car it overtakes).
// Thread-safety: one call at a time per object.

#include <cmath>
#include <deque>
#include <functional>
#include <memory>
#include <optional>

#include "core/image_io.h"
#include "localizer/places/candidate_verifier.h"
#include "localizer/places/place_sequence.h"

namespace spheremap::localizer::places {

struct SequenceRelocaliseOptions {
  // Verification. Default: MapRelocaliseOptions with a signature candidate started at its yaw
  // alone (the sequence check refuses the wrong pictures its +-30 deg starts would expose).
  MapRelocaliseOptions relocalise = [] {
    MapRelocaliseOptions o;
    o.signature_yaw_offsets = {0.0};
    return o;
  }();
  // Each frame's ranking depth, the vote's radius and the pose check (SequenceVoteOptions).
  // Default k 50.
  SequenceVoteOptions vote = [] {
    SequenceVoteOptions v;
    v.k = 50;
    return v;
  }();
  // Frames of a sequence, the latest included. Default 10 (Bag et al.'s n; 3 frames apart at
  // 10 Hz: 3 s of driving).
  int frames = 10;
  // Only the sequence's place is verified: the ranked candidates whose camera (CandidateCameraPose)
  // lies within this horizontal distance (metres) of the best-ranked one's, `relocalise.query.k`
  // of them. 0: the first `relocalise.query.k` ranked candidates, wherever they are.
  double place_radius_m = 8.0;
  // The `ahead_spheres` map spheres nearest to `ahead_m` in front of the best-ranked candidate's
  // camera are verified first, each started at that camera (CandidatesAhead). 0: none.
  int ahead_spheres = 1;
  double ahead_m = 2.5;
  // A verified pose whose registration residual MAD (grey levels) is at most this needs no
  // support from the frames before it: a wrong place does not register that well (on the
  // synthetic cities wrong poses converged at MAD >= 11, right ones mostly at 2-7), while the
  // frames before a right pose may not have recognised their own places (after an overtaking
  // manoeuvre). 0: every pose needs the support.
  double trusted_mad = 8.0;
  // AddFrame(image) ranks the frame at once (true) or keeps its image and ranks it when a Rank or
  // Relocalise first needs it (false, the default: a client that stays localised never pays for
  // it, and one that lost its place pays for their ranking when it relocalises: `rank_threads`
  // at once, measured ~19 ms per kept frame one at a time on the 1,022-sphere city before the
  // signatures' AVX2 dot product; on the 253-sphere cities 9 kept frames and the spheres loaded
  // cost 23-33 ms in all (bench-places --sequence 10: with the defaults minus pre-ranked),
  // or one server RankPlaces call each, two in flight).
  bool rank_on_add = false;
  // Kept frames ranked at once when they are ranked lazily (RankKept): the map's `rank` is then
  // called from that many threads (the local recogniser's and the map server client's allow it).
  // Default 2 (this project's 2-core machine; a server's ranking RPCs overlap their round trips).
  int rank_threads = 2;
  // A verified pose that is not trusted (residual MAD above `trusted_mad`) must be confirmed by
  // the latest kept frame that came with its image: registered from where the pose and the
  // odometry put that frame (against the sphere ahead of it), it must converge within
  // `confirm_m` and `confirm_rad` of there. A wrong minimum a metre or more off puts the earlier
  // frame where its own registration does not stay. 0 m: no confirmation.
  double confirm_m = 0.25;
  double confirm_rad = 1.0 * M_PI / 180;
  // When the latest frame's own verification fails (a car beside it hides the street, the
  // camera is between lanes), the `fallback_frames` latest kept frames with an image are
  // verified instead, each from the sphere ahead of where the sequence's best hypothesis and the
  // odometry put it, and the first that is verified gives the latest frame's pose through the
  // odometry (a few metres of it: centimetres). That pose is always checked (support and
  // confirmation by another kept frame), never trusted on its MAD alone. 0: none. Default 2:
  // the seed-1 city's tuning run 91.0% -> 92.3% relocalised, none wrong (5: the same; the
  // rest are along-track slips of ~1 m beside the overtaken car, refused; session 22).
  int fallback_frames = 2;
};

// What a sequence relocaliser reads of a map: a map file and its place models
// (LocalSequenceMap, map_relocaliser.h), or a map server (client::RemoteSequenceMap,
// client/remote_relocaliser.h).
struct SequenceMapAccess {
  // A frame's place candidates (a place query; `options.camera` is the frame's). Called from
  // several threads at once (SequenceRelocaliseOptions::rank_threads).
  std::function<Result<std::vector<PlaceCandidate>>(FrameView image, const PlaceQueryOptions& options)> rank;
  std::function<Result<SE3d>(SphereId)> sphere_pose;  // T_world_sphere
  NearestSpheres nearest;
  CandidateVerifier::Loader load;  // a candidate sphere for its verification

};

class SequenceRelocaliser {
 public:
  explicit SequenceRelocaliser(SequenceMapAccess map, SequenceRelocaliseOptions options = {});

  // A frame of the sequence: its image (with the bytes it came in, when the caller has them: a
  // server's ranking gets them as they are) and camera (ranked now or when first needed:
  // `rank_on_add`) or its candidates (ranked by the caller with at least `vote.k` of depth), and
  // its camera's pose in the odometry's frame. The last `frames` - 1 are kept. InvalidArgument for a non-finite pose or an image
  // that does not match its camera.
  Status AddFrame(FrameView image, const CameraModel& camera, const SE3d& T_odom_camera);
  Status AddFrame(std::vector<PlaceCandidate> candidates, const SE3d& T_odom_camera);
  // Both: ranked by the caller, its image kept to confirm a pose (confirm_m).
  Status AddFrame(FrameView image, const CameraModel& camera, std::vector<PlaceCandidate> candidates,
                  const SE3d& T_odom_camera);
  // The places of `image` (the latest frame, not added) ranked with the kept frames
  // (VoteSequence, with the kept frames' proposals), `vote.k` deep. With no kept frame: the
  // frame's own ranking.
  Result<std::vector<PlaceCandidate>> Rank(FrameView image, const CameraModel& camera, const SE3d& T_odom_camera);
  // The pose of `image` (the latest frame, not added) from it and the kept frames: Rank, then the
  // sequence's place verified (place_radius_m, ahead_spheres; the result's candidates, coarse_mad
  // and refined_mad cover those), the pose checked by SequenceSupport unless it registered within
  // `trusted_mad` (its share in `sequence_support` when the pose was verified, else -1). A pose
  // the kept frames do not support is !ok with a message. With no kept frame this is
  // single-frame relocalisation of the place ranking's first candidates.
  Result<MapRelocaliseResult> Relocalise(FrameView image, const CameraModel& camera, const SE3d& T_odom_camera,
                                         double* sequence_support = nullptr);
  // Ranks the kept frames not ranked yet (Rank and Relocalise do it first), `rank_threads` at
  // once: a client may call it when it has time before it relocalises. The first error is
  // returned; the frames that were ranked stay ranked.
  Status RankKept();
  // The odometry was lost: the kept frames are forgotten.
  void Reset() { kept_.clear(); }
  size_t kept() const { return kept_.size(); }

 private:
  struct Kept {
    std::optional<FrameImage> image;  // pixels, and the bytes they came in when the caller had them
    CameraModel camera;
    bool ranked = false;
    std::vector<PlaceCandidate> candidates;
    SE3d T_odom_camera;
  };
  // confirm_m: the pose `out` of the latest frame (at T_odom_camera) against the latest kept frame
  // with an image; `out` refused when it does not confirm it.
  Status Confirm(const SE3d& T_odom_camera, MapRelocaliseResult* out);
  // fallback_frames: `out` (not ok) replaced by the pose a kept frame's verification gives the
  // latest frame (at T_odom_camera), when one is verified; `ranked` are the sequence's places.
  Status Fallback(const std::vector<PlaceCandidate>& ranked, const SE3d& T_odom_camera, MapRelocaliseResult* out);
  // One frame's own ranking, `vote.k` deep (InvalidArgument for a non-finite pose).
  Result<std::vector<PlaceCandidate>> Query(FrameView image, const CameraModel& camera,
                                            const SE3d& T_odom_camera) const;
  // The kept frames not ranked yet and (when `latest` is given) the latest frame ranked,
  // rank_threads at once: the latest's candidates into *latest_candidates.
  Status RankWithKept(const FrameView* latest, const CameraModel* camera, const SE3d& T_odom_camera,
                      std::vector<PlaceCandidate>* latest_candidates);
  // The kept frames (ranked now if not yet) and the latest (its candidates ranked alone) as
  // VoteSequence takes them.
  Result<std::vector<SequenceFrame>> Frames(FrameView image, const CameraModel& camera, const SE3d& T_odom_camera);
  Result<std::vector<PlaceCandidate>> Vote(const std::vector<SequenceFrame>& frames) const;
  // The candidates Relocalise verifies, from the sequence's ranking (place_radius_m, ahead_*).
  Result<std::vector<PlaceCandidate>> ToVerify(const std::vector<PlaceCandidate>& ranked) const;
  SequenceMapAccess map_;
  SequenceRelocaliseOptions o_;
  CandidateVerifier verifier_;
  const Kept* fallback_from_ = nullptr;  // the kept frame that gave this Relocalise's pose, if any
  std::deque<Kept> kept_;
};

}  // namespace spheremap::localizer::places
