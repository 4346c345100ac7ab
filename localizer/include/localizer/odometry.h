#pragma once
// Frame-to-frame RGB-D odometry with the dense photometric registration: each frame becomes the
// reference (pinhole key-frame: pyramid, saliency, reference Jacobians) for the next one, which is
// registered against it starting from the constant-velocity prediction.
// Thread-safety: not thread-safe; one instance per image stream.

#include <optional>

#include "localizer/reference.h"
#include "localizer/registration.h"

namespace spheremap::localizer {

struct OdometryOptions {
  // 40,000 salient pixels of a 640x480 frame (of ~300,000 with depth), a quarter of that per
  // coarser level: measured on livingroom1_micro, the same relative-pose error as 120,000 at a
  // third of the time, and as 40,000 on every level at 0.6x the time (docs/PERFORMANCE.md).
  ReferenceOptions reference = [] {
    ReferenceOptions r;
    r.keep_rgb = false;
    r.salient_points = 0;
    r.max_salient = {40000, 10000, 2500};
    return r;
  }();
  RegistrationOptions registration = [] {
    RegistrationOptions r;
    r.max_points = {40000, 10000, 2500};
    return r;
  }();
  bool constant_velocity = true;  // start from the last relative motion (else the identity)
};

struct OdometryStep {
  RegistrationResult registration;  // of this frame against the previous one
  SE3d T_world_cur;                 // accumulated pose
  bool first = false;               // the first frame: no registration, pose = the initial pose
};

class RgbdOdometry {
 public:
  RgbdOdometry(const CameraModel& camera, const OdometryOptions& options, const SE3d& T_world_first = SE3d());

  // Registers the frame against the previous one and makes it the next reference. A failed
  // registration keeps the predicted pose (and says so in the step's status).
  Result<OdometryStep> Track(const ImageU8& rgb, const ImageF& depth);

 private:
  CameraModel camera_;
  OdometryOptions options_;
  SE3d T_world_prev_;
  SE3d T_prev_prevprev_;  // last relative motion, T_prev_prevprev (for the prediction)
  std::optional<RegistrationReference> reference_;
};

}  // namespace spheremap::localizer
