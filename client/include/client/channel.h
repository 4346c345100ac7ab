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
// The address: HOST:PORT, a list of replicas HOST:PORT,HOST:PORT,... (each host resolved now, the
// channel balancing over every address), or a gRPC target (dns:///NAME:PORT: every address the
// name has, re-resolved as replicas come and go). Every channel balances round robin over the
// replicas that pass gRPC health checking (spheremap.v1.MapService), and retries a read that
// failed with UNAVAILABLE on another (kServiceConfig).
Result<std::shared_ptr<grpc::Channel>> MakeChannel(const ClientOptions& options, int channel_id = 0);
// The gRPC target of an address as above; InvalidArgument for a malformed list or a host that
// does not resolve, Unavailable for a mix of IPv4 and IPv6 replicas.
Result<std::string> ChannelTarget(const std::string& address);
// The channels' service config (JSON): round_robin, health checking, retries of the reads.
extern const char kServiceConfig[];
// `authorization: Bearer <token>` on a call, when options have a token.
void AddCredentials(const ClientOptions& options, grpc::ClientContext* ctx);

}  // namespace spheremap::client
