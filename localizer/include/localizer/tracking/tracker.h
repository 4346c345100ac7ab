#pragma once
// Tracker: localises a run (pinhole or stereo, TUM layout) against a map, frame by frame. The map
// comes from a ReferenceSource (localizer/tracking/reference_source.h): a local map file
// (MapReferenceSource) or the spheres a server streams (client::SphereStreamer). Used by
// `spheremap localize` (--map or --server) and `spheremap demo`.
//
// Each frame goes through named steps (Tracker::Step):
//   Predict    the motion prior: stereo VO's motion when it tracked the frame (FuseVo), else
//              constant velocity in time from the last step;
//   Register   against the nearest decoded spheres (two-sphere mode, Meilland et al. 5.1.3) with
//              the previous RGB-D frame as a third, lightly weighted reference (model + odometry
//              error, 5.3); without a prior several motion hypotheses, the lowest MAD kept;
//   Gate       a converged registration whose residual MAD is over mad_gate x the recent
//              median is a wrong minimum (5.4); with VO a correction must lie within what VO can
//              have drifted since the last map pose;
//   Reanchor   once VO lost the map (tracks lost, or max_unanchored_m without a map pose) only
//              reanchor_agree corrections in a row that agree re-anchor it;
//   Relocalise after lost_after failed registrations in a row (with VO once not anchored), the
//              options' relocaliser gives a pose from the frame's image alone;
//   Advance    the velocity, the previous-frame reference and the statistics.
// Fusion with stereo visual odometry (Bag et al.; `TrackerOptions::vo`, stereo runs): VO tracks
// every frame (while the second core decodes the next pair) and is the motion prior; every
// `correct_every` frames (10 by default, as in the paper) the frame is registered against the
// map, which replaces the drifting VO pose; between corrections the pose is the VO's.
// A second thread loads the next frame (and prepares this one as the next odometry reference)
// while the caller's thread registers.
// Thread-safety: one Tracker per run; a source serves one tracker at a time.

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/image_io.h"
#include "localizer/registration.h"
#include "localizer/run_io.h"
#include "localizer/tracking/reference_source.h"
#include "localizer/vo/stereo_vo.h"

namespace spheremap::localizer {

// A pose for one frame from its image (global relocalisation; the image as loaded, run_io.h). `frame` is the run's frame index;
// `hint` the last position the tracker was sure of (a relocaliser may search around it or ignore
// it); `T_odom_camera` the frame's VO pose when VO tracked it (in VO's own frame, chained with the
// frames given to TrackerOptions::observe since the last `forget`). !ok with a message when it
// found none.
struct RelocaliseAttempt {
  bool ok = false;
  SE3d T_world_camera;
  std::string message;
};
using FrameRelocaliser = std::function<RelocaliseAttempt(FrameView image, size_t frame,
                                                         const std::optional<Eigen::Vector3d>& hint,
                                                         const std::optional<SE3d>& T_odom_camera)>;
// A frame VO tracked, with its VO pose, for a relocaliser that ranks a run of frames.
using FrameObserver = std::function<void(FrameView image, size_t frame, const SE3d& T_odom_camera)>;

struct TrackerOptions {
  int spheres = 2;             // spheres registered at once (1, or 2 for the two-sphere mode)
  // Metres: spheres farther than this are not used. Default 20: a lean stream thinned on a link
  // that is late (3 Mbit/s at 20 m/s) can leave the nearest sphere held 15 m behind the camera
  // for a frame or two; it still registers (MAD 3.0 at 14 m), and at 15 m the frame was lost
  // (the demo city: lost frames in 2 of 7 runs; 20 m: none in 6; docs/PERFORMANCE.md).
  double max_distance = 20;
  double max_step = 2.0;       // metres the camera may move between frames without a motion prior
  double cold_step = 0.5;      // forward steps tried without a prior (metres)
  double cold_yaw = 0.06;      // yaw tried either side without a prior (radians)
  // When VO does not give the motion (no VO, or it lost its tracks) the prior is the last step's motion at constant velocity in time (a frame after a
  // gap of the stream is predicted as far as the camera moved meanwhile), extrapolated over at
  // most this long. Default 5 s.
  double max_extrapolation_s = 5;
  double odometry_weight = 0.05;  // weight of the previous-frame reference against the map's
  size_t odometry_points = 30000;  // saliency order length of the previous-frame reference
  bool odometry = true;        // register against the previous RGB-D frame too (runs with depth)
  bool stereo = false;         // register the right images too
  int max_frames = 0;          // 0 = all
  double wait_s = 20;          // for the first spheres
  // When the first frame (no motion prior) fails on fewer than `spheres` spheres, it waits up to
  // this long for another within max_distance and is registered again: a stream delivers them one
  // after another, and one sphere's partial salient level alone can fail where two converge
  // (measured: the small 512-px city's lean frame 0). Only then: waiting before every first frame
  // made the 3 Mbit/s, 20 m/s lean drive fail (46-66 cm; docs/PERFORMANCE.md session 24).
  // Default 0.5 s; 0 = never.
  double first_spheres_wait_s = 0.5;
  // A live camera's pace: frame i is not tracked before (stamp_i - stamp_0) seconds after the
  // first frame was (which is once the first spheres arrived). false (default): as fast as the
  // frames can be tracked. A frame that comes due while the previous one is still being tracked
  // waits for it (none is skipped); TrackSummary::max_lag_s says how far behind the run fell.
  bool realtime = false;
  // How long a frame waits for the nearest sphere's decoding when only farther ones are ready
  // (ReferenceSource::WaitForNearest). Default 0.1 s; 0 never waits.
  double nearest_wait_s = 0.1;
  // Not in real time (a run processed as fast as it can be): a frame that finds no sphere within
  // max_distance while the frame before had one waits up to this long for one
  // (ReferenceSource::WaitUntilReady): a streamed map's spheres arrive at the network's pace, and
  // a tracker faster than the stream would otherwise lose frames it could register (measured:
  // the streamed tracking test's unpaced map-only drive lost 1-4 frames in 3 of 5 runs once the
  // stream sent only the nearest spheres). Once per stretch without spheres (a run leaving the map
  // is not slowed down frame after frame). Default 1 s; 0 never waits.
  double stream_wait_s = 1.0;
  // A converged registration with a residual MAD above mad_gate x the median of the last 9
  // converged frames' is not taken at once: the other motion hypotheses are tried and the lowest
  // MAD kept. Default 2 (a wrong minimum measured at 18 against a typical 6-8).
  double mad_gate = 2.0;
  int levels = 3;              // pyramid levels of the current frame
  // Stereo VO fusion (see the top of this file). Needs a run with right images and a baseline;
  // the previous-frame RGB-D reference (`odometry`) is not used with it: VO is the motion prior.
  bool vo = false;
  // Register against the map every N frames (and at once after a VO or correction failure).
  // Default 10 (Bag et al.). 1 = every frame, with VO as the prior; 0 = never (VO alone, for
  // comparison: the first pose is `init`).
  int correct_every = 10;
  StereoVoOptions vo_options;
  // A correction must agree with the VO prediction within what VO drifts: at most
  // correction_gate_m + correction_gate_per_m x the distance driven since the last map pose (a
  // dense registration that converges into a wrong minimum moves the pose by more than VO could
  // have drifted), and never more than max_correction. Defaults 0.15 m + 3% of the distance
  // (VO drifts 1-3%), 1.5 m.
  double correction_gate_m = 0.15;
  double correction_gate_per_m = 0.03;
  double max_correction = 1.5;
  // VO poses are reported lost once VO lost its tracks, or after this many metres without a map
  // pose (VO's 1% drift: 0.5 m), until a correction or a relocalisation succeeds. Default 50.
  double max_unanchored_m = 50;
  // Once not anchored, a correction only re-anchors the VO trajectory when `reanchor_agree`
  // corrections in a row put it at the same place (their offsets from the VO poses within
  // correction_gate_m): after a loss the VO pose may be anywhere, and a registration from there
  // converged into a wrong place 22 m off as often as 1 in 10 runs. A relocalisation re-anchors
  // at once. Default 2; 1 = the first converged correction.
  int reanchor_agree = 2;
  // Global relocalisation on loss (may be empty: the client then keeps the VO or predicted pose and
  // reports the frame lost). Tried after `lost_after` failed map registrations in a row — with VO
  // only once the pose is not anchored (VO lost its tracks, or max_unanchored_m without the map) —
  // and then every `lost_after` frames while lost. Default 3.
  FrameRelocaliser relocalise;
  int lost_after = 3;
  // Relocalisation over a run of frames (places::SequenceRelocaliser; with VO): every
  // `observe_every` frames a frame VO tracked goes to `observe` with its VO pose, and `forget`
  // is called when VO loses its tracks (its poses before and after do not chain). Both may be
  // empty. Default every 3 frames (10 frames 3 apart: 3 s at 10 Hz).
  FrameObserver observe;
  std::function<void()> forget;
  int observe_every = 3;
  RegistrationOptions registration = [] {
    RegistrationOptions r;
    // Finest first. The paper's 3/5/8 (coarse to fine) assumes a high frame rate: with 1 m steps
    // between 10 Hz frames it lost the demo. 5/5/10 keeps the big demo's ATE (registration 17 ->
    // 13.5 ms per frame) but lost frames of the small CLI demo, whose map is 19 cm off; 10/10/15
    // held on every run measured.
    r.iterations = {10, 10, 15};
    r.loss = RobustLoss::kTukey;
    r.affine_brightness = true;  // the map was captured under other light
    // Converged when the last update is below 2 mm (the default 1 mm declared one frame of the
    // demo's 201 not converged while its pose was as good as its neighbours').
    r.converged_translation = 2e-3;
    return r;
  }();
};

struct TrackedFrame {
  size_t index = 0;
  double stamp = 0;
  // converged (registered against the map) | vo (VO pose, no map correction this frame) |
  // relocalised (global relocalisation gave the pose) | not_converged | failed | rejected |
  // no_sphere | lost (no source of a pose: the prediction is reported)
  std::string status;
  std::vector<int64_t> spheres;
  double residual_mad = 0, inlier_ratio = 0;
  size_t points = 0;
  std::vector<int> iterations;
  int hypotheses = 1;
  std::string rejected;        // why a registration's pose was not taken
  std::string fallback;        // which fallback gave the pose (e.g. one sphere alone), if any
  bool odometry = false;       // the previous frame was a reference
  // Stereo VO (with TrackerOptions::vo): its inliers, and whether it tracked this frame.
  int vo_inliers = 0;
  bool vo_ok = false;
  double vo_ms = 0;      // VO tracking (first core)
  double decode_ms = 0;  // decoding this frame's images (second core, during the previous frame)
  bool correction = false;     // a map registration was attempted this frame
  std::string relocalisation;  // "ok" or why not, when it was tried this frame
  double ms = 0;
  // Where the frame's time went. First core: registration (all hypotheses), then waiting for the
  // second core. Second core, meanwhile: preparing this frame as the next odometry reference, and
  // loading the next frame (images, pyramids).
  double register_ms = 0, wait_ms = 0;
  double odometry_ms = 0, load_next_ms = 0;
  double sphere_wait_ms = 0;  // waiting for the nearest sphere's decoding (before registration)
  SE3d predicted, estimate;  // T_world_camera
  bool tracked() const { return status == "converged" || status == "relocalised"; }
  // The frame has a pose from the map, relocalisation or VO (not only a prediction).
  bool localised() const { return tracked() || status == "vo"; }
};

struct TrackSummary {
  std::vector<TimedPose> trajectory;
  int converged = 0, failed = 0, no_sphere = 0;
  int vo = 0, relocalised = 0, relocalise_attempts = 0;
  int lost = 0;  // frames without a pose from the map, relocalisation or VO
  double total_ms = 0;  // registration loop, summed over frames
  double register_ms = 0, wait_ms = 0, odometry_ms = 0, load_next_ms = 0;  // summed over frames
  double sphere_wait_ms = 0;                                               // summed over frames
  double wall_s = 0;
  // TrackerOptions::realtime: the longest a frame took from when it was due to when it was done
  // (its own tracking time at least), and the frames done more than one frame interval after
  // they were due (the tracker did not keep up with the camera).
  double max_lag_s = 0;
  int late_frames = 0;
};

class Tracker {
 public:
  // Checks the run and the options (InvalidArgument with the reason). `init` is the first
  // frame's T_world_camera. `run` and `source` must outlive the tracker.
  static Result<std::unique_ptr<Tracker>> Create(const Run& run, ReferenceSource& source, const Pose& init,
                                                 const TrackerOptions& options);
  ~Tracker();
  Tracker(const Tracker&) = delete;
  Tracker& operator=(const Tracker&) = delete;

  // Tracks the run's frames in order, once: waits for the first spheres (options.wait_s), then
  // steps through the frames. `on_frame` (may be empty) sees every frame as it is done. An error
  // (a frame that does not load, the source failing) ends the run.
  Result<TrackSummary> Track(const std::function<void(const TrackedFrame&)>& on_frame = nullptr);

  struct State;  // the tracking state between frames (tracker.cc)

 private:
  Tracker() = default;
  std::unique_ptr<State> state_;
};

// Tracker::Create + Track.
Result<TrackSummary> TrackRun(const Run& run, ReferenceSource& source, const Pose& init, const TrackerOptions& options,
                              const std::function<void(const TrackedFrame&)>& on_frame = nullptr);

}  // namespace spheremap::localizer
