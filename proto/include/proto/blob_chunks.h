#pragma once
// Blobs over the wire: a blob larger than a message travels as BlobChunk messages (sphere id,
// channel, level, offset, total_size, data), one blob after the other. One splitter and one
// reassembler for every RPC that carries blobs: the server's GetSphere / GetTile / StreamSpheres
// payloads and its ingest, MapClient's fetches and uploads, and the sphere streamer.
//
//   BlobSplitter split(sphere_id, &blobs);              // sending
//   while (split.Fill(msg.mutable_chunks())) Send(msg);
//   BlobAssembler join;                                 // receiving
//   SM_RETURN_IF_ERROR(join.Add(&chunk));               // for each chunk, in order
//   SM_ASSIGN_OR_RETURN(auto blobs, join.Take());
//
// The assembler treats what it receives as hostile: a first chunk not at offset 0, chunks out of
// order or past their total size, a blob that ends before its total size, a total size over the
// cap (checked before anything is allocated) and unknown channels are InvalidArgument naming the
// problem; the caller says whose fault it was (a client turns a server's into DataLoss).
// Thread-safety: one object per stream.

#include <cstddef>
#include <cstdint>
#include <vector>

#include "mapstore/map_store.h"
#include "core/status.h"
#include "spheremap/v1/map_service.pb.h"

namespace spheremap::proto {

namespace v1 = ::spheremap::v1;

// Blob bytes per message: gRPC's default message limit is 4 MiB, and 1,000,000 bytes of data
// with their fields keep every message under 1 MiB (the server's default ServerLimits::chunk_bytes
// and every client's upload chunk).
inline constexpr size_t kBlobChunkBytes = 1000000;
// The largest blob a reassembler accepts by default: over 20x the largest blob a 4096x2048 map
// stores (an RGB level 0, ~12 MB encoded).
inline constexpr uint64_t kMaxBlobBytes = uint64_t(256) << 20;

class BlobSplitter {
 public:
  BlobSplitter() = default;
  // Splits `blobs` (not owned; must outlive the splitter) of sphere `sphere`. With `consume`, a
  // blob that fits one chunk is moved into its message instead of copied (the blobs are spent).
  BlobSplitter(SphereId sphere, std::vector<mapstore::EncodedBlob>* blobs, size_t chunk_bytes = kBlobChunkBytes,
               bool consume = false)
      : sphere_(sphere), blobs_(blobs), consume_(consume), chunk_bytes_(chunk_bytes > 0 ? chunk_bytes : 1) {}
  // Fills the next chunk (an empty blob is one chunk without data); false when every blob was sent.
  bool Next(v1::BlobChunk* out);
  // Adds chunks to `out` until about chunk_bytes of data (and their fields) are in it, small blobs
  // sharing the message; false when nothing was left.
  bool Fill(google::protobuf::RepeatedPtrField<v1::BlobChunk>* out);
  bool done() const { return !blobs_ || blob_ >= blobs_->size(); }

 private:
  SphereId sphere_ = 0;
  std::vector<mapstore::EncodedBlob>* blobs_ = nullptr;
  bool consume_ = false;
  size_t chunk_bytes_ = kBlobChunkBytes;
  size_t blob_ = 0;
  size_t offset_ = 0;
  size_t limit_ = 0;  // Next's size limit within Fill (0 = chunk_bytes_)
};

class BlobAssembler {
 public:
  explicit BlobAssembler(uint64_t max_blob_bytes = kMaxBlobBytes) : max_blob_bytes_(max_blob_bytes) {}
  // Takes the chunk's data (a blob in one chunk is moved, not copied).
  Status Add(v1::BlobChunk* chunk);
  // The whole blobs so far, and a fresh start; InvalidArgument while a blob is incomplete.
  Result<std::vector<mapstore::EncodedBlob>> Take();
  // A blob has begun and not reached its total size.
  bool open() const { return open_; }
  // Data bytes taken since the last Take.
  int64_t bytes() const { return bytes_; }

 private:
  uint64_t max_blob_bytes_;
  std::vector<mapstore::EncodedBlob> blobs_;
  uint64_t total_ = 0;
  bool open_ = false;
  int64_t bytes_ = 0;
};

}  // namespace spheremap::proto
