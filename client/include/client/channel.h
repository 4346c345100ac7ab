#pragma once
// The channel and per-call credentials every client of spheremapd uses (MapClient, the streamer,
// `spheremap loadtest`): TLS or plaintext and the bearer token, from ClientOptions. One place.
// Thread-safety: reentrant.

#include <memory>

#include <grpcpp/grpcpp.h>

#include "client/map_client.h"
#include "core/status.h"

namespace spheremap::client {

// A channel to options.address: TLS when options name a CA, a client certificate or `tls`.
// `channel_id` > 0 asks for a connection of its own (several channels to one server).
Result<std::shared_ptr<grpc::Channel>> MakeChannel(const ClientOptions& options, int channel_id = 0);
// `authorization: Bearer <token>` on a call, when options have a token.
void AddCredentials(const ClientOptions& options, grpc::ClientContext* ctx);

}  // namespace spheremap::client
