#include "localizer/places/tracking_relocaliser.h"

#include <chrono>

namespace spheremap::localizer::places {

RelocaliseAttempt ToAttempt(const Result<MapRelocaliseResult>& res) {
  RelocaliseAttempt attempt;
  if (!res.ok()) {
    attempt.message = std::string(res.status().message());
  } else {
    attempt.ok = res->ok;
    attempt.T_world_camera = res->T_world_camera;
    attempt.message = res->message;
  }
  return attempt;
}

TrackingRelocaliser::TrackingRelocaliser(CameraModel camera, SingleFrameRelocaliser single,
                                         std::optional<SequenceRelocaliser> sequence, double radius_m)
    : camera_(std::move(camera)), single_(std::move(single)), sequence_(std::move(sequence)), radius_m_(radius_m) {}

RelocaliseAttempt TrackingRelocaliser::Relocalise(FrameView image, size_t, const std::optional<Eigen::Vector3d>& hint,
                                                  const std::optional<SE3d>& T_odom_camera) {
  const auto t0 = std::chrono::steady_clock::now();
  RelocaliseAttempt attempt;
  if (sequence_ && T_odom_camera && sequence_->kept() > 0) {
    last_frames_ = static_cast<int>(sequence_->kept()) + 1;
    attempt = ToAttempt(sequence_->Relocalise(image, camera_, *T_odom_camera));
  } else {
    last_frames_ = 1;
    const std::optional<Eigen::Vector3d> prior = radius_m_ > 0 ? hint : std::nullopt;
    attempt = single_ ? ToAttempt(single_(image, camera_, prior, radius_m_))
                      : ToAttempt(absl::FailedPreconditionError("no single-frame relocaliser"));
  }
  last_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return attempt;
}

void TrackingRelocaliser::Observe(FrameView image, size_t, const SE3d& T_odom_camera) {
  observe_status_ = sequence_ ? sequence_->AddFrame(image, camera_, T_odom_camera) : absl::OkStatus();
}

void TrackingRelocaliser::Forget() {
  if (sequence_) sequence_->Reset();
}

void TrackingRelocaliser::AttachTo(TrackerOptions* o) {
  o->relocalise = [this](FrameView image, size_t frame, const std::optional<Eigen::Vector3d>& hint,
                         const std::optional<SE3d>& T_odom) { return Relocalise(image, frame, hint, T_odom); };
  if (sequence_) {
    o->observe = [this](FrameView image, size_t frame, const SE3d& T) { Observe(image, frame, T); };
    o->forget = [this] { Forget(); };
  }
}

}  // namespace spheremap::localizer::places
