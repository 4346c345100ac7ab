#pragma once
// DiskCache: the client's persistent sphere cache (issue 23): what a drive received, kept on disk
// so that the next drive over the same route downloads only what changed.
//
// One SQLite file. An entry is keyed by (map uuid, sphere id) and holds the sphere's revision,
// its level of detail (the salient level, or the full level too), the salient sectors it holds,
// its position (to find the entries near the client) and the sphere's header and blobs exactly as
// the server sent them. The cache is bounded in bytes (`max_bytes` of entry data): storing past
// the bound evicts the least recently used entries.
//
// Integrity: an entry carries a CRC-32 of its bytes and every blob its own checksum
// (mapstore/blob.h); Load verifies both and parses the header, and an entry that fails is erased
// and reported as DataLoss, never returned. A re-mapped sphere (a newer revision) replaces its
// entry when it is stored; the cache never decides freshness itself (the server's revision does:
// the streamer announces what the cache holds and the server sends what is newer).
//
//   auto cache = DiskCache::Open({"/var/cache/spheremap/cache.db", 2LL << 30});
//   StreamerOptions o; o.disk_cache = *cache;   // shared with the streamer
//
// Thread-safety: every method may be called from any thread (one connection behind a mutex).

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "core/status.h"
#include "mapstore/map_store.h"

namespace spheremap::client {

struct DiskCacheOptions {
  std::filesystem::path path;                 // the SQLite file (created, with its folder)
  int64_t max_bytes = int64_t(2) << 30;       // entry data kept. Default 2 GiB.
};

struct CachedSphereInfo {
  SphereId id = kInvalidSphereId;
  Revision revision = 0;
  bool full_level = false;  // the full level (every channel) besides the salient one
  uint32_t sectors = 0;     // salient sectors held (bit s); 0 = all
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  int64_t bytes = 0;
};

struct CachedSphere {
  SphereHeader header;
  bool full_level = false;
  uint32_t sectors = 0;
  std::vector<mapstore::EncodedBlob> blobs;
};

struct DiskCacheCounters {
  int64_t stores = 0;
  int64_t loads = 0;
  int64_t corrupt = 0;    // entries that failed verification (erased)
  int64_t evictions = 0;  // entries evicted for the byte bound
};

class DiskCache {
 public:
  // Opens (or creates) the cache. InvalidArgument for max_bytes <= 0; Unavailable when the file
  // cannot be opened; DataLoss when it is not a cache of this format.
  static Result<std::shared_ptr<DiskCache>> Open(const DiskCacheOptions& options);
  ~DiskCache();

  // The entries of map `map_uuid` within `radius` of `position` (index only, nothing verified).
  Result<std::vector<CachedSphereInfo>> Near(const std::string& map_uuid, const Eigen::Vector3d& position,
                                             double radius);
  // The entry, verified (NotFound; DataLoss for a corrupt one, which is erased). Marks it used.
  Result<CachedSphere> Load(const std::string& map_uuid, SphereId id);
  // Stores (or replaces) the entry, then evicts least recently used entries past max_bytes (the
  // new one last). InvalidArgument for a header without an id.
  Status Store(const std::string& map_uuid, CachedSphere sphere);  // its blobs are consumed
  Status Erase(const std::string& map_uuid, SphereId id);

  int64_t bytes() const;    // entry data held
  int64_t entries() const;
  DiskCacheCounters counters() const;

  struct Impl;

 private:
  DiskCache() = default;
  std::unique_ptr<Impl> impl_;
};

}  // namespace spheremap::client
