#pragma once
// The map builder (Meilland et al. 2015, 3.4-3.5.2): estimates the poses of a run's frames by
// dense visual odometry (each frame registered against the current key sphere, sphere->sphere for
// equirectangular runs, key-frame->key-frame for pinhole runs), places key spheres by the MAD
// criterion of 3.5.1 (a new key when the median absolute deviation of the photometric error
// against the current key passes `keysphere_mad`, eq. 12), closes loops (SIFT candidates, RANSAC
// + Horn, verified by dense registration), optimises the SE(3) pose graph (Ceres, robust loop
// edges), drops redundant key spheres (the same street mapped twice) and writes the key spheres
// with their reference data (pyramid, saliency order, salient-only level) and the graph to a map
// in one transaction.
//
// Ground truth in the run is never used to build; it only scores the result (drift, ATE).
// Thread-safety: not thread-safe; one build per store.

#include <optional>
#include <string>
#include <vector>

#include "localizer/mapping/loop_detector.h"
#include "localizer/mapping/pose_graph.h"
#include "localizer/progress.h"
#include "localizer/reference.h"
#include "localizer/registration.h"
#include "localizer/run_io.h"
#include "mapstore/map_store.h"

namespace spheremap::localizer {

struct BuildOptions {
  // Key-sphere preparation (what the localiser reads). 4 pyramid levels: sphere-to-sphere
  // registration 2.6 m apart through the start of a turn (12 deg) converges from the previous pose
  // with a 128x64 coarsest level and not with 256x128 (measured on the synthetic city).
  ReferenceOptions reference = [] {
    ReferenceOptions r;
    r.levels = 4;
    return r;
  }();
  EncodeOptions encode;
  // Frame-to-key registration.
  RegistrationOptions odometry = [] {
    RegistrationOptions r;
    // Finest first. 20 at full resolution: 5 stopped short of the minimum with a bias that grows
    // with the pixel size (the 512-px small city's first street 0.53% short; docs/PERFORMANCE.md).
    r.iterations = {20, 20, 20, 40};
    r.loss = RobustLoss::kTukey;
    r.max_points = {40000};
    // Converged when the last update is below 5 mm / 0.1 deg (registrations from the exact pose
    // still move by ~1 mm after 10 iterations at full resolution).
    r.converged_translation = 5e-3;
    r.converged_rotation = 2e-3;
    // Iterate to 10 um / 1e-5 rad: the map's accuracy is worth the time (the localiser's
    // default stops at 0.2 mm).
    r.min_translation_step = 1e-5;
    r.min_rotation_step = 1e-5;
    return r;
  }();
  // lambda of eq. (12), intensity units: a new key sphere when the frame's residual MAD against
  // the current key exceeds it. Smaller = denser map. 0 (default) = DefaultKeysphereMad(camera).
  double keysphere_mad = 0;
  // A registration that converged with a larger MAD is a wrong minimum: the frame is not tracked.
  // Default 20.
  double max_tracking_mad = 20.0;
  // A registration whose MAD is above mad_gate x the running mean of the tracked frames' is
  // treated as a wrong minimum: once no nearer key can be made (eq. 12's re-registration against
  // the previous frame came first), a hypothesis from SIFT matches between the frame and the key
  // (RANSAC + Horn) is registered too (appearance_hypothesis) and the lower MAD kept.
  // Default 1.5 and true (courtyard_equirect_rgbd9: wrong minima at MAD 17 after 6-8 and at
  // 13.75 after 8-10).
  double mad_gate = 1.5;
  bool appearance_hypothesis = true;
  // A new key sphere at the latest after this distance from the current one (metres; 0 = none).
  double max_key_distance = 0;
  // Without a motion prior (the first pair) the camera may have moved this far forward (metres).
  double cold_start_max_step = 3.0;
  // Loop closure.
  bool close_loops = true;
  FeatureOptions features;
  LoopMatchOptions loop_match;
  double loop_min_path = 30.0;        // metres driven between two keys before they may close a loop
  double loop_gate_m = 10.0;          // spatial gate: candidates within gate + gate_fraction * path
  double loop_gate_fraction = 0.05;
  int loop_candidates = 3;            // best-matching candidates verified per key
  double loop_max_mad_factor = 1.5;   // verified when the dense MAD < factor * lambda
  double loop_min_inlier_ratio = 0.5;
  double loop_max_disagreement = 0.5; // metres between the RANSAC and the dense pose
  PoseGraphOptions graph;
  // Odometry edge uncertainty beyond the registration's own covariance (drift model): sigma of
  // translation per metre driven and of rotation (rad) per metre. Defaults 0.01, 0.001.
  double drift_translation = 0.01;
  double drift_rotation = 0.001;
  // Redundant key spheres: one within this distance of an older key it closed a loop with is
  // dropped and its edges re-attached to the older one. 0 keeps all. Default 3 m.
  double redundant_distance = 3.0;
  // Pose of the first key sphere in the map frame (a surveyed origin). Unset: the rig is taken
  // as level (docs/CONVENTIONS.md: camera y down, world z up) and the first key sphere sits at
  // the map's origin looking along +x (LevelCameraPose(0, 0)): a gravity-aligned map frame
  // without options. (Before, the identity: the first camera's own frame, y down.) With priors
  // in use and one at the first frame's stamp, the map frame is the priors' own: the first key
  // takes the prior's attitude (tilt priors: the INS's gravity and heading) and position
  // (position priors).
  std::optional<Pose> origin;
  // Prior poses T_world_frame (GNSS / INS), matched to the key spheres by time stamp (0.02 s) and
  // added to the pose graph as unary priors; never required. Their frame is the map frame: tilt
  // priors alone need `origin` or a prior at the first frame. Sigmas of 0 leave that part unused.
  std::vector<TimedPose> priors;
  double prior_position_sigma = 0;  // metres (GNSS)
  double prior_tilt_sigma = 0;      // radians, roll and pitch (an INS's gravity; ~0.001)
  std::string provenance = "spheremap build";
};

struct SkippedFrame {
  int index = 0;
  std::string reason;
};

// What happened to one frame (for --frames-out and debugging a map).
struct FrameReport {
  int index = 0;
  int key = -1;                  // key sphere it was registered against (-1: none)
  std::string status;            // converged | not_converged | failed | first | skipped
  double residual_mad = 0;
  double inlier_ratio = 0;
  bool became_key = false;
  Pose pose;                     // estimated T_world_frame (map frame)
  double error_m = -1;           // against ground truth, first key anchored (-1: none)
};

// The key-sphere threshold (BuildOptions::keysphere_mad) a camera gets by default. Spheres 1024 px
// wide or more: 10 (the synthetic city at 1024 px: MAD ~4-5 at 2 m from a key, ~10 at 4.7 m; 14
// halves the spheres and the map's ATE grows 5x). Narrower spheres: 8 — a smaller image is smoother,
// its MAD grows more slowly with the distance from the key, and 10 left keys 8 m apart on straight
// streets with a ~10 cm along-track slip between two (the 512-px small city of seed 1: 35 keys,
// map ATE 12.0 cm; 9: 50 keys, 10.2 cm; 8: 72 keys, 3.0 cm; held out, seeds 2 and 3: 8.8 -> 3.7 cm
// and 14.2 -> 4.4 cm; docs/PERFORMANCE.md, session 27; measured at 512 px only, narrower spheres
// take 8 unmeasured). Pinhole key-frames: 5 (livingroom1_micro:
// 10 key-frames over 211 frames; 10 leaves 3).
double DefaultKeysphereMad(const CameraModel& camera);

struct BuildSummary {
  int frames = 0;                // frames read
  int tracked = 0;               // frames registered
  std::vector<SkippedFrame> skipped;  // unreadable, corrupt or lost frames
  int key_spheres = 0;           // before dropping redundant ones
  int spheres = 0;               // written
  int edges = 0;                 // written
  int loop_closures = 0;         // accepted by verification and the pose graph
  // Loop-closure edges as the map stores them: fewer than loop_closures when a loop joined a
  // key sphere that merged into the one it closed with (redundant_distance), or two loops the
  // same pair of spheres after the merge.
  int loop_closure_edges = 0;
  int loop_candidates_verified = 0;
  int loops_rejected_by_graph = 0;
  int redundant_dropped = 0;
  int priors_used = 0;           // key spheres with a GNSS / INS prior
  double path_length_m = 0;      // distance driven between key spheres (estimated)
  int64_t bytes = 0;             // encoded blob bytes written
  double seconds = 0;
  double ms_per_key = 0;
  // With ground truth in the run (scoring only; the first key is anchored to its ground truth):
  bool has_ground_truth = false;
  double drift_before_pct = 0;   // largest key position error / distance driven, odometry only
  double drift_after_pct = 0;    // the same after loop closure and optimisation
  double ate_rmse_m = 0;         // key spheres after optimisation, rigidly aligned (TUM ATE)
  double ate_before_rmse_m = 0;  // the same for the odometry poses
  std::vector<TimedPose> keys_before, keys_after;  // estimated key poses (map frame)
  std::vector<FrameReport> frame_reports;
  std::vector<int> key_frames;   // run frame index of each key sphere, in order
};

Result<BuildSummary> BuildMap(const Run& run, mapstore::MapStore& store, const BuildOptions& options = {},
                              const Progress& progress = nullptr);

}  // namespace spheremap::localizer
