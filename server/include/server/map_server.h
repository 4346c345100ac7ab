#pragma once
// MapServer: spheremapd's gRPC server in a library, so that tests and benchmarks run it in-process.
//
//   ServerOptions o;  o.maps_dir = "maps";  o.listen = "127.0.0.1:0";
//   auto server = MapServer::Start(o);         // Result<std::unique_ptr<MapServer>>
//   int port = (*server)->port();
//   (*server)->Shutdown(std::chrono::seconds(5));  // drains streams, then closes the maps
//
// The service (spheremap.v1.MapService, proto/spheremap/v1/map_service.proto) runs on gRPC's
// callback API; its database work runs on a bounded pool of worker threads. Standard health
// checking (grpc.health.v1, open to every caller) and, without tokens, server reflection are enabled.
// Every RPC is authorised by server/auth.h (tokens and scopes); TLS and mTLS by TlsOptions.
// Thread-safety: Start/Shutdown from one thread; the server itself serves many clients at once.

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "proto/blob_chunks.h"

#include "mapstore/map_store.h"
#include "server/stream_planner.h"
#include "core/status.h"
#include "server/map_registry.h"
#include "server/service_limits.h"

namespace spheremap::server {


// One finished RPC, for the binary's structured log (libraries never print).
struct RequestRecord {
  std::string method;
  std::string map;
  std::string peer;
  int code = 0;  // grpc::StatusCode
  std::string message;
  double duration_ms = 0;
  int64_t bytes_out = 0;
};

// TLS of the listening port: PEM files read at start. With client_ca_file, clients must present a
// certificate signed by that CA (mTLS).
struct TlsOptions {
  std::filesystem::path cert_file;
  std::filesystem::path key_file;
  std::filesystem::path client_ca_file;
  bool enabled() const { return !cert_file.empty() || !key_file.empty(); }
};

struct ServerOptions {
  std::filesystem::path maps_dir;
  // Instead of maps_dir: every map of this PostgreSQL database (postgresql://...; one schema a map,
  // mapstore/pg_maps.h). Several servers may serve one database.
  std::string database_url;
  // HOST:PORT (server/listen_address.h); port 0 picks a free port (see MapServer::port). A port another
  // process holds is an error (SO_REUSEPORT is off).
  std::string listen = "127.0.0.1:50051";
  // Token file (server/auth.h). Empty: protected mode, every caller anonymous with every scope,
  // and only a loopback `listen` is allowed.
  std::filesystem::path tokens_file;
  TlsOptions tls;
  // Allows a non-loopback `listen` without tokens or without TLS (a trusted network only).
  bool insecure = false;
  int worker_threads = 4;                  // the bounded pool for database work. Default 4.
  size_t max_queued = 4096;                // queued requests before RESOURCE_EXHAUSTED "busy"
  int max_receive_message_bytes = 4 << 20; // larger messages are RESOURCE_EXHAUSTED. Default 4 MiB.
  int max_send_message_bytes = 4 << 20;
  // gRPC server reflection, served only in protected mode (no token file): with tokens it would
  // describe the service to callers without one. Default true.
  bool reflection = true;
  // Short bounded queries (QueryNearest, GetMapInfo: an index lookup, k <= max_k) run on gRPC's
  // callback threads instead of the pool: two thread hand-offs fewer per call. Default true.
  bool inline_queries = true;
  ServiceLimits limits;
  // StreamSpheres' planner (server/stream_planner.h); its defaults.
  PlannerOptions planner;
  // Applied to every map file. Default: mapstore's, with 64 idle reader connections kept (one
  // per concurrent query: beyond the idle limit a reader is opened and closed per query) and the
  // in-memory position index for Nearest (the server is the maps' only writer).
  mapstore::Options store = [] {
    mapstore::Options o;
    o.max_readers = 64;
    o.memory_index = true;
    return o;
  }();
  std::function<void(const RequestRecord&)> on_request;  // optional, called from worker threads
};

class MapServer {
 public:
  static Result<std::unique_ptr<MapServer>> Start(const ServerOptions& options);
  ~MapServer();  // Shutdown(0) if still running

  int port() const { return port_; }
  MapRegistry& registry() { return *registry_; }
  // Stops accepting, lets streams finish their current sphere and RPCs complete within `drain`,
  // cancels what remains, then closes every map.
  void Shutdown(std::chrono::milliseconds drain);
  // SIGHUP: re-reads the token file (an unreadable or malformed one is an error and the tokens in
  // force stay) and the maps folder (MapRegistry::Rescan). Other options need a restart.
  struct ReloadReport {
    size_t tokens = 0;
    std::vector<std::string> added, removed;
  };
  Result<ReloadReport> Reload();
  // Blocks until a Shutdown (from another thread) has completed.
  void Wait();

  // Counters for tests and monitoring.
  struct Stats {
    int64_t stream_spheres_loaded = 0;  // spheres read from the maps for StreamSpheres pushes
    int64_t active_streams = 0;
    int64_t refused_over_cap = 0;  // calls answered RESOURCE_EXHAUSTED by a cap of ServiceLimits
    int64_t ingest_buffered_bytes = 0;  // uncommitted ingest bytes held now
  };
  Stats stats() const;

  struct Impl;

 private:
  MapServer() = default;
  std::unique_ptr<Impl> impl_;
  std::unique_ptr<MapRegistry> registry_;
  int port_ = 0;
};

}  // namespace spheremap::server
