#pragma once
// MapReferenceSource: a ReferenceSource over a local map file (`spheremap localize --map`). The
// spheres nearest the asked position are read from the store (its spatial index) and decoded
// (intensity, depth and saliency of every level, as a server streams them: the same blobs, so the
// same references as client::SphereStreamer gives); the last `decoded_spheres` decoded stay
// cached, keyed by id and revision. Optionally (`spheres_ahead` > 0) a thread decodes ahead:
// after UpdatePose, the spheres nearest to where the camera will be in `decode_lookahead_s` are
// decoded off the caller's thread, so that Nearest usually finds them ready; what it does not find
// it decodes itself (the answer is the same either way, only its time differs).
//
//   auto store = mapstore::MapStore::Open(options, "city.db");
//   MapReferenceSource source(**store);
//   auto summary = TrackRun(run, source, init, tracker_options);
//
// A sphere whose blobs do not decode is skipped (counted in decode_errors) and not read again;
// a store that fails to answer sets status().
// Thread-safety: every method may be called from any thread; decoding holds no lock, and a sphere
// is decoded once even when both threads want it.

#include <condition_variable>
#include <cstdint>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <utility>

#include "localizer/tracking/reference_source.h"
#include "mapstore/map_store.h"

namespace spheremap::localizer {

struct MapReferenceSourceOptions {
  // Decoded references kept (least recently used evicted). Default 4, as the streamer's.
  int decoded_spheres = 4;
  // Spheres decoded ahead of the camera after each UpdatePose by a thread of their own (0: none,
  // no thread; 2 matches the tracker's two-sphere mode). Default 0: on this project's 2-core
  // machine the tracker's look-ahead thread already holds the second core, and decoding 2 ahead
  // made `localize --map` slower (17.4-18.4 ms per frame against 16.0-16.8, docs/PERFORMANCE.md).
  int spheres_ahead = 0;
  // Where "ahead" is: the position plus the velocity times this. Default 0.5 s, as the streamer's.
  double decode_lookahead_s = 0.5;
  // Spheres farther than this from that point are not decoded ahead. Default 30 m.
  double ahead_radius = 30;
  // Register on each sphere's salient level (all its sectors), as the lean stream does
  // (client::StreamerOptions::full_levels false). Default false: the full level.
  bool salient_level = false;
};

struct MapReferenceSourceCounters {
  int64_t hits = 0;      // a reference Nearest returned was decoded already
  int64_t decoded = 0;   // spheres decoded (by either thread)
  int64_t decoded_ahead = 0;  // of those, by the decoding thread
  int64_t decode_errors = 0;
  double decode_ms = 0;  // time spent decoding
};

class MapReferenceSource final : public ReferenceSource {
 public:
  // `store` must outlive the source.
  explicit MapReferenceSource(mapstore::MapStore& store, MapReferenceSourceOptions options = {});
  ~MapReferenceSource() override;  // stops and joins the decoding thread
  MapReferenceSource(const MapReferenceSource&) = delete;
  MapReferenceSource& operator=(const MapReferenceSource&) = delete;

  // Records where the camera is and goes; the decoding thread (if any) decodes ahead of it.
  // Never blocks.
  void UpdatePose(const Eigen::Vector3d& position, const Eigen::Vector3d& velocity) override;
  std::vector<std::shared_ptr<const ReadySphere>> Nearest(const Eigen::Vector3d& position, int k,
                                                          double max_distance) override;
  // True when the map has a sphere within max_distance that decodes (decoding it now).
  bool WaitUntilReady(const Eigen::Vector3d& position, double max_distance, double timeout_s) override;
  // Blocks while the nearest sphere within max_distance is being decoded ahead (at most
  // timeout_s); true when it is ready or not being decoded (Nearest then decodes it). Without
  // decoding ahead: true at once.
  bool WaitForNearest(const Eigen::Vector3d& position, double max_distance, double timeout_s) override;
  Status status() const override;

  MapReferenceSourceCounters counters() const;

 private:
  using Key = std::pair<SphereId, Revision>;
  // The decoded reference of `header` (cached, or decoded now by this thread, or waited for when
  // the other is decoding it), or null when it does not decode. `ahead`: for the decoding thread
  // (not counted as a hit).
  std::shared_ptr<const ReadySphere> Acquire(const SphereHeader& header, bool ahead);
  Result<std::shared_ptr<const ReadySphere>> Decode(SphereId id);
  void DecodeAheadLoop();

  mapstore::MapStore& store_;
  const MapReferenceSourceOptions options_;
  mutable std::mutex mu_;
  std::condition_variable cv_;  // a decode finished, a pose arrived, or stop
  Status status_;
  MapReferenceSourceCounters counters_;
  int64_t clock_ = 0;  // use counter for the LRU order
  struct Cached {
    std::shared_ptr<const ReadySphere> sphere;
    int64_t last_used = 0;
  };
  std::map<Key, Cached> cache_;
  std::set<Key> bad_;        // spheres that did not decode
  std::set<Key> decoding_;   // spheres being decoded now (by either thread)
  bool have_pose_ = false, pose_dirty_ = false, stop_ = false;
  Eigen::Vector3d ahead_ = Eigen::Vector3d::Zero();
  std::thread thread_;  // last: started once the rest is constructed
};

}  // namespace spheremap::localizer
