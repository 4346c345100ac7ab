#pragma once
// MapReferenceSource: a ReferenceSource over a local map file (`spheremap localize --map`). The
// spheres nearest the asked position are read from the store (its spatial index) and decoded on
// the caller's thread when first asked for (intensity, depth and saliency of every level, as a
// server streams them: the same blobs, so the same references as client::SphereStreamer gives);
// the last `decoded_spheres` decoded stay cached, keyed by id and revision.
//
//   auto store = mapstore::MapStore::Open(options, "city.db");
//   MapReferenceSource source(**store);
//   auto summary = TrackRun(run, source, init, tracker_options);
//
// A sphere whose blobs do not decode is skipped (counted in decode_errors) and not read again;
// a store that fails to answer sets status().
// Thread-safety: every method may be called from any thread (one mutex; decoding holds it).

#include <cstdint>
#include <map>
#include <set>
#include <mutex>
#include <utility>

#include "localizer/tracking/reference_source.h"
#include "mapstore/map_store.h"

namespace spheremap::localizer {

struct MapReferenceSourceOptions {
  // Decoded references kept (least recently used evicted). Default 4, as the streamer's.
  int decoded_spheres = 4;
};

struct MapReferenceSourceCounters {
  int64_t hits = 0;      // a reference asked for was decoded already
  int64_t decoded = 0;   // spheres decoded
  int64_t decode_errors = 0;
  double decode_ms = 0;  // time spent decoding
};

class MapReferenceSource final : public ReferenceSource {
 public:
  // `store` must outlive the source.
  explicit MapReferenceSource(mapstore::MapStore& store, MapReferenceSourceOptions options = {});

  void UpdatePose(const Eigen::Vector3d& position, const Eigen::Vector3d& velocity) override;
  std::vector<std::shared_ptr<const ReadySphere>> Nearest(const Eigen::Vector3d& position, int k,
                                                          double max_distance) override;
  // True when the map has a sphere within max_distance that decodes (decoding it now).
  bool WaitUntilReady(const Eigen::Vector3d& position, double max_distance, double timeout_s) override;
  // Always true: Nearest decodes what it returns.
  bool WaitForNearest(const Eigen::Vector3d& position, double max_distance, double timeout_s) override;
  Status status() const override;

  MapReferenceSourceCounters counters() const;

 private:
  // The decoded reference of `header` (cached), or null when it does not decode. REQUIRES: mu_.
  std::shared_ptr<const ReadySphere> Decoded(const SphereHeader& header);

  mapstore::MapStore& store_;
  const MapReferenceSourceOptions options_;
  mutable std::mutex mu_;
  Status status_;
  MapReferenceSourceCounters counters_;
  int64_t clock_ = 0;  // use counter for the LRU order
  struct Cached {
    std::shared_ptr<const ReadySphere> sphere;
    int64_t last_used = 0;
  };
  std::map<std::pair<SphereId, Revision>, Cached> cache_;
  std::set<std::pair<SphereId, Revision>> bad_;  // spheres that did not decode
};

}  // namespace spheremap::localizer
