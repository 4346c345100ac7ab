#pragma once
// What MapClient and SphereStreamer share: the channel, the stub and blob reassembly.

#include <grpcpp/grpcpp.h>

#include "client/map_client.h"
#include "spheremap/v1/map_service.grpc.pb.h"

namespace spheremap::client {

namespace v1 = ::spheremap::v1;

struct MapClient::Impl {
  ClientOptions options;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<v1::MapService::Stub> stub;
  // A context with the call deadline.
  void Prepare(grpc::ClientContext* ctx) const;
};

// Reassembles blobs from BlobChunk messages (in order, one blob at a time per sphere).
class BlobAssembler {
 public:
  // Takes the chunk's data (a blob in one chunk is moved, not copied).
  Status Add(v1::BlobChunk* chunk);
  // The blobs so far; fails when one is incomplete.
  Result<std::vector<mapstore::EncodedBlob>> Take();
  int64_t bytes() const { return bytes_; }

 private:
  std::vector<mapstore::EncodedBlob> blobs_;
  uint64_t total_ = 0;
  bool open_ = false;
  int64_t bytes_ = 0;
};

}  // namespace spheremap::client
