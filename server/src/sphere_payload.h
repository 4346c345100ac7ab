#pragma once
// What the server sends of one sphere: its header and the selected blobs exactly as stored
// (saliency cut to a budget), and a cursor that splits them into BlobChunk messages.
// Shared by GetSphere, GetTile and StreamSpheres.

#include <mutex>
#include <string>
#include <unordered_set>
#include <vector>

#include "mapstore/map_store.h"
#include "spheremap/v1/map_service.pb.h"

namespace spheremap::server {

struct BlobSelection {
  std::vector<Channel> channels;  // empty = all
  int level = -1;                 // -1 = every level
  uint32_t saliency_budget = 0;   // 0 = as stored
  bool Wants(Channel c, int level) const;
};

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

// Bytes the selection would send of a sphere, from its header's blob list (no blob read).
int64_t SelectedBytes(const SphereHeader& header, const BlobSelection& selection);

class ChunkCursor {
 public:
  ChunkCursor() = default;
  ChunkCursor(const SpherePayload* payload, size_t chunk_bytes) : payload_(payload), chunk_bytes_(chunk_bytes) {}
  // A cursor that may move blobs that fit one chunk into the messages (the payload is consumed).
  ChunkCursor(SpherePayload* payload, size_t chunk_bytes, bool consume)
      : payload_(payload), mutable_(consume ? payload : nullptr), chunk_bytes_(chunk_bytes) {}
  // Fills the next chunk; false when every blob has been sent.
  bool Next(v1::BlobChunk* out);
  // Adds chunks to `out` until about chunk_bytes of data are in it; false when nothing was left.
  bool Fill(google::protobuf::RepeatedPtrField<v1::BlobChunk>* out);
  bool done() const { return !payload_ || blob_ >= payload_->blobs.size(); }

 private:
  const SpherePayload* payload_ = nullptr;
  SpherePayload* mutable_ = nullptr;
  size_t chunk_bytes_ = 1 << 20;
  size_t blob_ = 0;
  size_t offset_ = 0;
  size_t limit_ = 0;  // Next's size limit within Fill (0 = chunk_bytes_)
};

}  // namespace spheremap::server
