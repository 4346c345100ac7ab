#include "localizer/odometry.h"

namespace spheremap::localizer {

RgbdOdometry::RgbdOdometry(const CameraModel& camera, const OdometryOptions& options, const SE3d& T_world_first)
    : camera_(camera), options_(options), T_world_prev_(T_world_first) {}

Result<OdometryStep> RgbdOdometry::Track(const ImageU8& rgb, const ImageF& depth) {
  OdometryStep step;
  SM_ASSIGN_OR_RETURN(PreparedSphere prepared, PrepareReference(rgb, depth, camera_, options_.reference));
  if (!reference_) {
    step.first = true;
    step.registration.status = RegistrationStatus::kConverged;
    step.T_world_cur = T_world_prev_;
  } else {
    SM_ASSIGN_OR_RETURN(CurrentFrame cur, CurrentFrame::Build(rgb, camera_, options_.reference.levels));
    // T_cur_prev: the motion of the reference (previous frame) into the current one.
    const SE3d init = options_.constant_velocity ? T_prev_prevprev_ : SE3d();
    step.registration = Register(*reference_, cur, init, options_.registration);
    const SE3d T_cur_prev = step.registration.status == RegistrationStatus::kFailed ? init : step.registration.T_cur_ref;
    step.T_world_cur = T_world_prev_ * T_cur_prev.inverse();
    T_prev_prevprev_ = T_cur_prev;
    T_world_prev_ = step.T_world_cur;
  }
  SM_ASSIGN_OR_RETURN(RegistrationReference ref, RegistrationReference::FromPrepared(prepared));
  reference_ = std::move(ref);
  return step;
}

}  // namespace spheremap::localizer
