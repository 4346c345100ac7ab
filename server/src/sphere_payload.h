#pragma once
// What the server sends of one sphere: its header and the selected blobs exactly as stored
// (saliency cut to a budget), split into BlobChunk messages by proto::BlobSplitter
// (proto/blob_chunks.h). Shared by GetSphere, GetTile and StreamSpheres.

#include <list>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "blob_selection.h"
#include "mapstore/map_store.h"
#include "proto/blob_chunks.h"
#include "spheremap/v1/map_service.pb.h"

namespace spheremap::server {

struct SpherePayload {
  SphereHeader header;
  std::vector<mapstore::EncodedBlob> blobs;
  int64_t bytes() const;
};

// Blobs whose checksum this server has verified, by map, sphere, channel, level and the sphere's
// revision: a blob is verified on its first read after the server starts or the sphere is
// rewritten, not on every read (the CRC costs as much as a copy of the blob); clients verify every
// blob they decode. Bounded: forgets everything past `max_entries`. Thread-safe.
class VerifiedBlobs {
 public:
  explicit VerifiedBlobs(size_t max_entries = size_t(1) << 22) : max_(max_entries) {}
  bool Contains(const void* store, SphereId id, Channel c, int level, Revision rev) const;
  void Insert(const void* store, SphereId id, Channel c, int level, Revision rev);

 private:
  static uint64_t Key(const void* store, SphereId id, Channel c, int level, Revision rev);
  mutable std::mutex mu_;
  std::unordered_set<uint64_t> set_;
  size_t max_;
};

// Verified blobs in memory, least recently used first out past `max_bytes`, keyed exactly by map
// store, sphere, channel, level and the sphere's revision: a blob of a revision never changes (a
// rewrite makes a new revision), so an entry is right for as long as its store lives, and no
// notification is needed to keep it so. An entry of a store that was closed (a deleted map) is
// never returned, even if a new store takes its address (the entry holds it weakly). It spares a
// database round trip and its copy per blob (bench-fleet: GetSphere over PostgreSQL).
// Thread-safe.
class BlobCache {
 public:
  explicit BlobCache(int64_t max_bytes) : max_(max_bytes) {}
  std::shared_ptr<const std::string> Get(const mapstore::MapStore* store, SphereId id, Channel c, int level,
                                         Revision rev);
  void Put(const std::shared_ptr<mapstore::MapStore>& store, SphereId id, Channel c, int level, Revision rev,
           std::shared_ptr<const std::string> bytes);
  int64_t bytes() const;

 private:
  struct Key {
    const mapstore::MapStore* store;
    SphereId id;
    int channel, level;
    Revision rev;
    bool operator==(const Key& o) const {
      return store == o.store && id == o.id && channel == o.channel && level == o.level && rev == o.rev;
    }
  };
  struct KeyHash {
    size_t operator()(const Key& k) const;
  };
  struct Entry {
    std::weak_ptr<mapstore::MapStore> owner;
    std::shared_ptr<const std::string> bytes;
    std::list<Key>::iterator lru;
  };
  const int64_t max_;
  mutable std::mutex mu_;
  std::unordered_map<Key, Entry, KeyHash> entries_;
  std::list<Key> lru_;  // most recent first
  int64_t bytes_ = 0;
};

// Reads the header and the selected blobs. NotFound for an unknown sphere; DataLoss when a blob
// fails its checksum (the sphere is not sent half-verified). `verified` (optional) skips the
// checksum of blobs verified before; `cache` (optional) serves and keeps verified blobs.
Result<SpherePayload> LoadSphere(const std::shared_ptr<mapstore::MapStore>& store, SphereId id,
                                 const BlobSelection& selection, VerifiedBlobs* verified = nullptr,
                                 BlobCache* cache = nullptr);

}  // namespace spheremap::server
