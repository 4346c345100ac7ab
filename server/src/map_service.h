#pragma once
// MapServiceImpl: spheremap.v1.MapService on gRPC's callback API. Every RPC's database work is
// handed to the WorkerPool; gRPC's threads only move messages. Streaming reactors live in their
// own files (server_writer.h, stream_spheres.cc, ingest.cc).

#include <atomic>
#include <mutex>
#include <map>
#include <memory>
#include <set>
#include <chrono>
#include <string>

#include <grpcpp/grpcpp.h>

#include "localizer/places/place_recognizer.h"
#include "server/auth.h"
#include "server/map_registry.h"
#include "server/map_server.h"
#include "spheremap/v1/map_service.grpc.pb.h"
#include "budget.h"
#include "sphere_payload.h"
#include "worker_pool.h"

namespace spheremap::server {

namespace v1 = ::spheremap::v1;

// What a StreamSpheres call shows of itself to ListStreams.
struct StreamSnapshot {
  int64_t id = 0;
  std::string map;       // empty until its first message named one
  std::string token_id;
  std::string peer;
  bool has_pose = false;
  Pose pose;
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  int64_t bytes_sent = 0;
  int64_t spheres_sent = 0;
  double connected_s = 0;
  double idle_s = 0;
};

// A stream the server tells when it starts draining, and lists.
class ServedStream {
 public:
  virtual ~ServedStream() = default;
  virtual void Drain() = 0;
  virtual StreamSnapshot Snapshot() = 0;
};

class MapServiceImpl final : public v1::MapService::CallbackService {
 public:
  MapServiceImpl(MapRegistry* registry, WorkerPool* pool, const ServerOptions& options,
                 std::shared_ptr<const Authorizer> auth)
      : streams_budget(options.limits.max_streams), token_streams_budget(options.limits.max_streams_per_token),
        downloads_budget(options.limits.max_downloads), ingests_budget(options.limits.max_ingests),
        ingest_bytes_budget(options.limits.max_ingest_buffered_bytes), renders_budget(options.limits.max_renders),
        blob_cache(options.limits.blob_cache_bytes), registry_(registry), pool_(pool), options_(options), auth_(std::move(auth)) {}
  // Calls admitted from now on are checked against `auth` (SIGHUP re-reads the token file).
  void SetAuthorizer(std::shared_ptr<const Authorizer> auth) {
    std::lock_guard<std::mutex> lock(auth_mu_);
    auth_ = std::move(auth);
  }

  grpc::ServerUnaryReactor* ListMaps(grpc::CallbackServerContext* ctx, const v1::ListMapsRequest* req,
                                     v1::ListMapsResponse* resp) override;
  grpc::ServerUnaryReactor* GetMapInfo(grpc::CallbackServerContext* ctx, const v1::GetMapInfoRequest* req,
                                       v1::MapInfo* resp) override;
  grpc::ServerUnaryReactor* QueryNearest(grpc::CallbackServerContext* ctx, const v1::QueryNearestRequest* req,
                                         v1::QueryNearestResponse* resp) override;
  grpc::ServerWriteReactor<v1::GetSphereResponse>* GetSphere(grpc::CallbackServerContext* ctx,
                                                            const v1::GetSphereRequest* req) override;
  grpc::ServerBidiReactor<v1::StreamSpheresRequest, v1::StreamSpheresResponse>* StreamSpheres(
      grpc::CallbackServerContext* ctx) override;
  grpc::ServerUnaryReactor* ListTiles(grpc::CallbackServerContext* ctx, const v1::ListTilesRequest* req,
                                      v1::ListTilesResponse* resp) override;
  grpc::ServerWriteReactor<v1::GetTileResponse>* GetTile(grpc::CallbackServerContext* ctx,
                                                        const v1::GetTileRequest* req) override;
  grpc::ServerWriteReactor<v1::GetTileCloudResponse>* GetTileCloud(grpc::CallbackServerContext* ctx,
                                                                  const v1::GetTileCloudRequest* req) override;
  grpc::ServerUnaryReactor* RenderView(grpc::CallbackServerContext* ctx, const v1::RenderViewRequest* req,
                                       v1::RenderViewResponse* resp) override;
  grpc::ServerUnaryReactor* RankPlaces(grpc::CallbackServerContext* ctx, const v1::RankPlacesRequest* req,
                                       v1::RankPlacesResponse* resp) override;
  // The deprecated name of RankPlaces: the same answer (its log line says which name was called).
  grpc::ServerUnaryReactor* Relocalise(grpc::CallbackServerContext* ctx, const v1::RankPlacesRequest* req,
                                       v1::RankPlacesResponse* resp) override;
  grpc::ServerUnaryReactor* GetGraph(grpc::CallbackServerContext* ctx, const v1::GetGraphRequest* req,
                                     v1::GetGraphResponse* resp) override;
  grpc::ServerUnaryReactor* GetChanges(grpc::CallbackServerContext* ctx, const v1::GetChangesRequest* req,
                                       v1::GetChangesResponse* resp) override;
  grpc::ServerReadReactor<v1::IngestSpheresRequest>* IngestSpheres(grpc::CallbackServerContext* ctx,
                                                                  v1::IngestSpheresResponse* resp) override;
  grpc::ServerUnaryReactor* DeleteMap(grpc::CallbackServerContext* ctx, const v1::DeleteMapRequest* req,
                                      v1::DeleteMapResponse* resp) override;
  grpc::ServerUnaryReactor* ListStreams(grpc::CallbackServerContext* ctx, const v1::ListStreamsRequest* req,
                                        v1::ListStreamsResponse* resp) override;

  // Streams end after their current sphere; new streams are refused with UNAVAILABLE.
  void StartDraining();
  // Registers a stream (numbered for ListStreams) / forgets it.
  void AddStream(ServedStream* s);
  void RemoveStream(ServedStream* s);
  bool draining() const { return draining_; }

  MapRegistry& registry() { return *registry_; }
  // The global caps of ServiceLimits, taken by each call before it starts.
  Budget streams_budget;
  KeyedBudget token_streams_budget;
  Budget downloads_budget;
  Budget ingests_budget;
  Budget ingest_bytes_budget;
  Budget renders_budget;
  std::atomic<int64_t> stream_spheres_loaded{0};
  VerifiedBlobs verified_blobs;
  BlobCache blob_cache;
  BlobCache* blobs() { return options_.limits.blob_cache_bytes > 0 ? &blob_cache : nullptr; }
  std::atomic<int64_t> active_streams{0};
  std::atomic<int64_t> refused_over_cap{0};  // calls refused by a cap of ServiceLimits
  WorkerPool& pool() { return *pool_; }
  const ServiceLimits& limits() const { return options_.limits; }
  const PlannerOptions& planner() const { return options_.planner; }
  void Log(const char* method, const std::string& map, grpc::CallbackServerContext* ctx, const grpc::Status& st,
           std::chrono::steady_clock::time_point start, int64_t bytes_out);

  // Who is calling and whether they may call `method` (auth.h's table) on `map` ("" = no map yet):
  // UNAUTHENTICATED or PERMISSION_DENIED otherwise. The one entry of every RPC's authorisation.
  Result<Identity> Admit(grpc::CallbackServerContext* ctx, const char* method, const std::string& map) const;

  // CANCELLED or DEADLINE_EXCEEDED when the call should stop, OK otherwise.
  static grpc::Status CheckAlive(grpc::CallbackServerContext* ctx);

 private:
  // Runs fn on the pool, or inline on gRPC's callback thread for short bounded queries when
  // ServerOptions::inline_queries; the request log counts `reply`'s serialised bytes.
  template <typename Fn>
  grpc::ServerUnaryReactor* Unary(const char* method, const std::string& map, grpc::CallbackServerContext* ctx,
                                  const google::protobuf::Message* reply, Fn fn, bool short_query = false);

  MapRegistry* registry_;
  WorkerPool* pool_;
  const ServerOptions& options_;
  mutable std::mutex auth_mu_;
  std::shared_ptr<const Authorizer> auth_;
  // The place recognition of a map, loaded on first use and again when its artifacts change.
  // RankPlaces under either of its names.
  grpc::ServerUnaryReactor* RankPlacesAs(const char* method, grpc::CallbackServerContext* ctx,
                                         const v1::RankPlacesRequest* req, v1::RankPlacesResponse* resp);
  Result<std::shared_ptr<const localizer::places::PlaceRecognizer>> Places(const std::string& map,
                                                                           mapstore::MapStore& store);
  struct LoadedPlaces {
    std::vector<mapstore::ArtifactInfo> stamp;
    std::shared_ptr<const localizer::places::PlaceRecognizer> recognizer;
  };
  std::mutex places_mu_;
  std::map<std::string, LoadedPlaces> places_;

  std::atomic<bool> draining_{false};
  std::mutex streams_mu_;
  int64_t next_stream_id_ = 1;
  std::map<ServedStream*, int64_t> streams_;  // the open streams and their ids
};

}  // namespace spheremap::server
