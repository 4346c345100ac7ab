#pragma once
// The tracker's relocaliser (localizer/tracking/tracker.h: TrackerOptions::relocalise, observe,
// forget) over a map's place recognition: with frames kept from the odometry and the frame's
// odometry pose, relocalisation from the run of frames (SequenceRelocaliser); otherwise from the
// frame alone, near the last position the tracker was sure of when `radius_m` > 0. The map is a
// server's (client::RemoteRelocaliser, client::RemoteSequenceMap) or a file's (MapRelocaliser,
// LocalSequenceMap): this class takes the single-frame relocaliser as a function and the sequence
// relocaliser built over either, so that `localize --server` and `localize --map` share it.
// Torch-free (places_core). Thread-safety: one call at a time (the tracker's thread).

#include <functional>
#include <optional>

#include "core/image_io.h"
#include "localizer/places/candidate_verifier.h"
#include "localizer/places/sequence_relocaliser.h"
#include "localizer/tracking/tracker.h"

namespace spheremap::localizer::places {

// A pose for one frame alone; with `prior`, only places within `prior_radius` metres of it.
using SingleFrameRelocaliser = std::function<Result<MapRelocaliseResult>(
    FrameView image, const CameraModel& camera, const std::optional<Eigen::Vector3d>& prior, double prior_radius)>;

// A relocalisation's result as the tracker takes it: an error becomes a message (the run goes on).
RelocaliseAttempt ToAttempt(const Result<MapRelocaliseResult>& result);

class TrackingRelocaliser {
 public:
  // `camera`: the run's (left) camera. `sequence` empty: single frames only. `radius_m` 0: single
  // frames are relocalised over the whole map.
  TrackingRelocaliser(CameraModel camera, SingleFrameRelocaliser single, std::optional<SequenceRelocaliser> sequence,
                      double radius_m);

  RelocaliseAttempt Relocalise(FrameView image, size_t frame, const std::optional<Eigen::Vector3d>& hint,
                               const std::optional<SE3d>& T_odom_camera);
  // A frame the odometry tracked, kept for the sequence (a frame that cannot be kept is not: the
  // reason is in last_observe_status()).
  void Observe(FrameView image, size_t frame, const SE3d& T_odom_camera);
  // The odometry lost its tracks: the kept frames do not chain with the next ones.
  void Forget();
  // Sets options->relocalise, and observe / forget when there is a sequence. This object must
  // outlive the tracking.
  void AttachTo(TrackerOptions* options);

  // The last Relocalise: how many frames it used (1: the frame alone) and how long it took.
  int last_frames() const { return last_frames_; }
  double last_ms() const { return last_ms_; }
  const Status& last_observe_status() const { return observe_status_; }

 private:
  CameraModel camera_;
  SingleFrameRelocaliser single_;
  std::optional<SequenceRelocaliser> sequence_;
  double radius_m_;
  int last_frames_ = 0;
  double last_ms_ = 0;
  Status observe_status_;
};

}  // namespace spheremap::localizer::places
