#pragma once
// Localises a run (pinhole or stereo, TUM layout) against a served map, frame by frame: the
// streamer brings the spheres around the camera, each frame is registered against the nearest
// decoded spheres (two-sphere mode, Meilland et al. 5.1.3) from a constant-velocity motion prior,
// with the previous RGB-D frame as a third, lightly weighted reference (model + odometry error,
// 5.3). Used by `spheremap localize` and `spheremap demo`.
// Thread-safety: one call per streamer at a time.

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "client/sphere_streamer.h"
#include "localizer/registration.h"
#include "localizer/run_io.h"

namespace spheremap::client {

struct LocalizeOptions {
  int spheres = 2;             // spheres registered at once (1, or 2 for the two-sphere mode)
  double max_distance = 15;    // metres: spheres farther than this are not used
  double max_step = 2.0;       // metres the camera may move between frames without a motion prior
  double cold_step = 0.5;      // forward steps tried without a prior (metres)
  double cold_yaw = 0.06;      // yaw tried either side without a prior (radians)
  double odometry_weight = 0.05;  // weight of the previous-frame reference against the map's
  size_t odometry_points = 30000;  // saliency order length of the previous-frame reference
  bool odometry = true;        // register against the previous RGB-D frame too (runs with depth)
  bool stereo = false;         // register the right images too
  int max_frames = 0;          // 0 = all
  double wait_s = 20;          // for the first spheres
  // How long a frame waits for the nearest sphere's decoding when only farther ones are ready
  // (SphereStreamer::WaitForNearest). Default 0.1 s; 0 never waits.
  double nearest_wait_s = 0.1;
  // A converged registration with a residual MAD above mad_gate x the running mean of the
  // tracked frames' is not taken at once: the other motion hypotheses are tried and the lowest
  // MAD kept. Default 2 (a wrong minimum measured at 18 against a typical 6-8).
  double mad_gate = 2.0;
  int levels = 3;              // pyramid levels of the current frame
  localizer::RegistrationOptions registration = [] {
    localizer::RegistrationOptions r;
    // Finest first. The paper's 3/5/8 (coarse to fine) assumes a high frame rate: with 1 m steps
    // between 10 Hz frames it lost the demo. 5/5/10 keeps the big demo's ATE (registration 17 ->
    // 13.5 ms per frame) but lost frames of the small CLI demo, whose map is 19 cm off; 10/10/15
    // held on every run measured.
    r.iterations = {10, 10, 15};
    r.loss = localizer::RobustLoss::kTukey;
    r.affine_brightness = true;  // the map was captured under other light
    // Converged when the last update is below 2 mm (the default 1 mm declared one frame of the
    // demo's 201 not converged while its pose was as good as its neighbours').
    r.converged_translation = 2e-3;
    return r;
  }();
};

struct FrameResult {
  size_t index = 0;
  double stamp = 0;
  std::string status;          // converged | not_converged | failed | no_sphere
  std::vector<int64_t> spheres;
  double residual_mad = 0, inlier_ratio = 0;
  size_t points = 0;
  std::vector<int> iterations;
  int hypotheses = 1;
  std::string rejected;        // why a registration's pose was not taken
  std::string fallback;        // which fallback gave the pose (e.g. one sphere alone), if any
  bool odometry = false;       // the previous frame was a reference
  double ms = 0;
  // Where the frame's time went. First core: registration (all hypotheses), then waiting for the
  // second core. Second core, meanwhile: preparing this frame as the next odometry reference, and
  // loading the next frame (images, pyramids).
  double register_ms = 0, wait_ms = 0;
  double odometry_ms = 0, load_next_ms = 0;
  double sphere_wait_ms = 0;  // waiting for the nearest sphere's decoding (before registration)
  localizer::SE3d predicted, estimate;  // T_world_camera
  bool tracked() const { return status == "converged"; }
};

struct LocalizeSummary {
  std::vector<localizer::TimedPose> trajectory;
  int converged = 0, failed = 0, no_sphere = 0;
  double total_ms = 0;  // registration loop, summed over frames
  double register_ms = 0, wait_ms = 0, odometry_ms = 0, load_next_ms = 0;  // summed over frames
  double sphere_wait_ms = 0;                                               // summed over frames
  double wall_s = 0;
};

// `init` is the first frame's T_world_camera. `on_frame` (may be empty) sees every frame.
Result<LocalizeSummary> LocalizeRun(const localizer::Run& run, SphereStreamer& stream, const Pose& init,
                                    const LocalizeOptions& options,
                                    const std::function<void(const FrameResult&)>& on_frame = nullptr);

}  // namespace spheremap::client
