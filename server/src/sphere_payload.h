#pragma once
// What the server sends of one sphere: its header and the selected blobs exactly as stored
// (saliency cut to a budget), and a cursor that splits them into BlobChunk messages.
// Shared by GetSphere, GetTile and StreamSpheres.

#include <string>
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

// Reads the header and the selected blobs. NotFound for an unknown sphere; DataLoss when a blob
// fails its checksum (the sphere is not sent half-verified).
Result<SpherePayload> LoadSphere(mapstore::MapStore& store, SphereId id, const BlobSelection& selection);

// Bytes the selection would send of a sphere, from its header's blob list (no blob read).
int64_t SelectedBytes(const SphereHeader& header, const BlobSelection& selection);

class ChunkCursor {
 public:
  ChunkCursor() = default;
  ChunkCursor(const SpherePayload* payload, size_t chunk_bytes) : payload_(payload), chunk_bytes_(chunk_bytes) {}
  // Fills the next chunk; false when every blob has been sent.
  bool Next(v1::BlobChunk* out);

 private:
  const SpherePayload* payload_ = nullptr;
  size_t chunk_bytes_ = 1 << 20;
  size_t blob_ = 0;
  size_t offset_ = 0;
};

}  // namespace spheremap::server
