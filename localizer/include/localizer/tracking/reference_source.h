#pragma once
// ReferenceSource: where a Tracker (localizer/tracking/tracker.h) gets the map's spheres from,
// decoded into registration references. Two implementations:
//   - MapReferenceSource (localizer/tracking/map_reference_source.h): a local map file;
//   - client::SphereStreamer (client/sphere_streamer.h): the spheres a server streams.
// The tracker tells the source where the camera is and goes (UpdatePose, every frame), asks for
// the decoded references nearest its predicted position (Nearest) and may wait for them
// (WaitUntilReady before the first frame, WaitForNearest before a registration).
// Thread-safety: implementations allow every method from any thread.

#include <memory>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "localizer/registration.h"
#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::localizer {

// One map sphere decoded for registration: its header (pose T_world_sphere, id, revision) and
// its reference (pyramid, saliency order, Jacobians).
struct ReadySphere {
  SphereHeader header;
  RegistrationReference reference;
};

class ReferenceSource {
 public:
  virtual ~ReferenceSource() = default;

  // The camera's position (map frame) and velocity (m/s): a source may fetch and decode ahead
  // along it. Never blocks.
  virtual void UpdatePose(const Eigen::Vector3d& position, const Eigen::Vector3d& velocity) = 0;
  // The camera's orientation R_world_camera (its +z looks forward): a source that fetches part of
  // each sphere fetches the part the camera sees. Never blocks. Default: ignored.
  virtual void UpdateView(const Eigen::Quaterniond& R_world_camera) { (void)R_world_camera; }
  // Decoded references nearest `position` within `max_distance` metres, nearest first, at most k.
  // Empty when none is ready (or none exists); status() then says whether the source failed.
  virtual std::vector<std::shared_ptr<const ReadySphere>> Nearest(const Eigen::Vector3d& position, int k,
                                                                  double max_distance) = 0;
  // Blocks until Nearest(position, 1, max_distance) would return a sphere, at most timeout_s.
  // False on the timeout or when the source failed.
  virtual bool WaitUntilReady(const Eigen::Vector3d& position, double max_distance, double timeout_s) = 0;
  // Blocks while the nearest sphere within max_distance is known but not decoded yet and a
  // farther one is, at most timeout_s. True when the nearest one is ready or none is known.
  virtual bool WaitForNearest(const Eigen::Vector3d& position, double max_distance, double timeout_s) = 0;
  // The source's error (a stream that ended, a map that cannot be read); OK while it works.
  virtual Status status() const = 0;
};

}  // namespace spheremap::localizer
