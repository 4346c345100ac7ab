#pragma once
// What the server sends of one sphere: its header and the selected blobs exactly as stored
// (saliency cut to a budget), split into BlobChunk messages by proto::BlobSplitter
// (proto/blob_chunks.h). Shared by GetSphere, GetTile and StreamSpheres.

#include <mutex>
#include <string>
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

// Reads the header and the selected blobs. NotFound for an unknown sphere; DataLoss when a blob
// fails its checksum (the sphere is not sent half-verified). `verified` (optional) skips the
// checksum of blobs verified before.
Result<SpherePayload> LoadSphere(mapstore::MapStore& store, SphereId id, const BlobSelection& selection,
                                 VerifiedBlobs* verified = nullptr);

}  // namespace spheremap::server
