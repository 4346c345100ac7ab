#pragma once
// What MapClient and SphereStreamer share: the channel, the stub, and how a server's malformed
// blob chunks are reported.

#include <grpcpp/grpcpp.h>

#include "client/map_client.h"
#include "proto/blob_chunks.h"
#include "spheremap/v1/map_service.grpc.pb.h"

namespace spheremap::client {

namespace v1 = ::spheremap::v1;

struct MapClient::Impl {
  ClientOptions options;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<v1::MapService::Stub> stub;
  // A context with the call deadline and the credentials.
  void Prepare(grpc::ClientContext* ctx) const;
  // The credentials alone (streams without a deadline): `authorization: Bearer <token>`.
  void Authorize(grpc::ClientContext* ctx) const;
};

// Blob chunks a server sent that do not reassemble (proto::BlobAssembler's InvalidArgument) are
// data loss on this side.
inline Status ServerDataLoss(const Status& st) {
  return st.ok() ? st : absl::DataLossError("the server's blob chunks: " + std::string(st.message()));
}

}  // namespace spheremap::client
