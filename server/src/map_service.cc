#include "map_service.h"

#include <algorithm>
#include <cmath>
#include <type_traits>

#include "core/image_header.h"
#include "core/image_io.h"
#include "localizer/run_io.h"
#include "localizer/view_synthesis.h"
#include "mapstore/cloud.h"
#include "mapstore/codec.h"
#include "proto/convert.h"
#include "guard.h"
#include "request_checks.h"
#include "server_writer.h"
#include "sphere_payload.h"

namespace spheremap::server {
namespace {

using mapstore::MapStore;

// Heading of a sphere's forward (z) axis in the map x-y plane.
double HeadingOf(const Pose& pose) {
  const Eigen::Vector3d f = pose.rotation * Eigen::Vector3d::UnitZ();
  return std::atan2(f.y(), f.x());
}

double AngleDiff(double a, double b) {
  double d = std::fmod(std::abs(a - b), 2 * M_PI);
  return d > M_PI ? 2 * M_PI - d : d;
}

class SphereSource final : public MessageSource<v1::GetSphereResponse> {
 public:
  SphereSource(SpherePayload payload, size_t chunk)
      : payload_(std::move(payload)), cursor_(payload_.header.id, &payload_.blobs, chunk, /*consume=*/true) {}
  Result<bool> Next(v1::GetSphereResponse* out) override {
    if (first_) {
      proto::ToProto(payload_.header, out->mutable_header());
      first_ = false;
      cursor_.Fill(out->mutable_chunks());
      return true;
    }
    return cursor_.Fill(out->mutable_chunks());
  }
  bool InMemory() const override { return true; }

 private:
  SpherePayload payload_;
  proto::BlobSplitter cursor_;
  bool first_ = true;
};

class TileSource final : public MessageSource<v1::GetTileResponse> {
 public:
  TileSource(std::shared_ptr<MapStore> store, TileInfo tile, std::vector<SphereHeader> headers, bool with_blobs,
             BlobSelection sel, size_t chunk, VerifiedBlobs* verified, BlobCache* cache)
      : store_(std::move(store)), tile_(tile), headers_(std::move(headers)), with_blobs_(with_blobs),
        sel_(std::move(sel)), chunk_(chunk), verified_(verified), cache_(cache) {}
  Result<bool> Next(v1::GetTileResponse* out) override {
    if (first_) {
      first_ = false;
      proto::ToProto(tile_, out->mutable_tile());
      for (const auto& h : headers_) proto::ToProto(h, out->add_headers());
      return true;
    }
    if (!with_blobs_) return false;
    for (;;) {
      if (loaded_ && cursor_.Fill(out->mutable_chunks())) return true;
      if (next_ >= headers_.size()) return false;
      SM_ASSIGN_OR_RETURN(payload_, LoadSphere(store_, headers_[next_++].id, sel_, verified_, cache_));
      cursor_ = proto::BlobSplitter(payload_.header.id, &payload_.blobs, chunk_);
      loaded_ = true;
    }
  }

 private:
  std::shared_ptr<MapStore> store_;
  TileInfo tile_;
  std::vector<SphereHeader> headers_;
  bool with_blobs_;
  BlobSelection sel_;
  size_t chunk_;
  VerifiedBlobs* verified_;
  BlobCache* cache_;
  bool first_ = true;
  bool loaded_ = false;
  size_t next_ = 0;
  SpherePayload payload_;
  proto::BlobSplitter cursor_;
};

class BytesSource final : public MessageSource<v1::GetTileCloudResponse> {
 public:
  BytesSource(std::string bytes, int64_t points, size_t chunk) : bytes_(std::move(bytes)), points_(points), chunk_(chunk) {}
  Result<bool> Next(v1::GetTileCloudResponse* out) override {
    if (offset_ >= bytes_.size() && !first_) return false;
    if (first_) {
      out->set_points(points_);
      out->set_total_size(bytes_.size());
      first_ = false;
    }
    const size_t n = std::min(chunk_, bytes_.size() - offset_);
    out->set_data(bytes_.data() + offset_, n);
    offset_ += n;
    return true;
  }
  bool InMemory() const override { return true; }

 private:
  std::string bytes_;
  int64_t points_;
  size_t chunk_;
  size_t offset_ = 0;
  bool first_ = true;
};

}  // namespace

void MapServiceImpl::StartDraining() {
  draining_ = true;
  std::lock_guard<std::mutex> lock(streams_mu_);
  for (const auto& [s, id] : streams_) s->Drain();
}

void MapServiceImpl::AddStream(ServedStream* s) {
  std::lock_guard<std::mutex> lock(streams_mu_);
  streams_.emplace(s, next_stream_id_++);
}

void MapServiceImpl::RemoveStream(ServedStream* s) {
  std::lock_guard<std::mutex> lock(streams_mu_);
  streams_.erase(s);
}

grpc::Status MapServiceImpl::CheckAlive(grpc::CallbackServerContext* ctx) {
  if (ctx->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled by the client");
  if (std::chrono::system_clock::now() > ctx->deadline()) {
    return grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED, "deadline passed before the work started");
  }
  return grpc::Status::OK;
}

void MapServiceImpl::Log(const char* method, const std::string& map, grpc::CallbackServerContext* ctx,
                         const grpc::Status& st, std::chrono::steady_clock::time_point start, int64_t bytes_out) {
  if (!options_.on_request) return;
  RequestRecord r;
  r.method = method;
  r.map = map;
  r.peer = ctx->peer();
  r.code = static_cast<int>(st.error_code());
  r.message = st.error_message();
  r.duration_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  r.bytes_out = bytes_out;
  options_.on_request(r);
}

Result<Identity> MapServiceImpl::Admit(grpc::CallbackServerContext* ctx, const char* method,
                                       const std::string& map) const {
  std::string_view authorization;
  const auto& md = ctx->client_metadata();
  if (auto it = md.find("authorization"); it != md.end()) authorization = {it->second.data(), it->second.size()};
  std::shared_ptr<const Authorizer> auth;
  {
    std::lock_guard<std::mutex> lock(auth_mu_);
    auth = auth_;
  }
  SM_ASSIGN_OR_RETURN(Identity who, auth->Authenticate(authorization));
  SM_RETURN_IF_ERROR(Authorizer::Authorize(who, ScopeOfMethod(method), map));
  return who;
}

template <typename Fn>
grpc::ServerUnaryReactor* MapServiceImpl::Unary(const char* method, const std::string& map,
                                                grpc::CallbackServerContext* ctx,
                                                const google::protobuf::Message* reply, Fn fn, bool short_query) {
  grpc::ServerUnaryReactor* reactor = ctx->DefaultReactor();
  const auto start = std::chrono::steady_clock::now();
  Result<Identity> admitted = Admit(ctx, method, map);
  if (!admitted.ok()) {
    const grpc::Status denied = proto::ToGrpc(admitted.status());
    Log(method, map, ctx, denied, start, 0);
    reactor->Finish(denied);
    return reactor;
  }
  // A handler that needs the caller (ListMaps' filter) takes the identity admitted here.
  auto run = [fn = std::move(fn), who = std::move(*admitted)]() mutable -> Status {
    if constexpr (std::is_invocable_v<Fn&, const Identity&>) {
      return fn(who);
    } else {
      return fn();
    }
  };
  if (short_query && options_.inline_queries) {
    // Runs as the request arrives: only the deadline can have passed (a cancellation is seen by
    // gRPC itself when the reply goes out).
    grpc::Status st = std::chrono::system_clock::now() > ctx->deadline()
                          ? grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED, "deadline passed before the work started")
                          : proto::ToGrpc(Guard(run));
    Log(method, map, ctx, st, start, st.ok() ? static_cast<int64_t>(reply->ByteSizeLong()) : 0);
    reactor->Finish(st);
    return reactor;
  }
  const bool queued = pool_->TrySubmit(Lane::kInteractive, [this, reactor, ctx, reply, method, map, start,
                                                              run = std::move(run)]() mutable {
    grpc::Status st = CheckAlive(ctx);
    if (st.ok()) st = proto::ToGrpc(Guard(run));
    Log(method, map, ctx, st, start, st.ok() ? static_cast<int64_t>(reply->ByteSizeLong()) : 0);
    reactor->Finish(st);
  });
  if (!queued) {
    grpc::Status busy(grpc::StatusCode::RESOURCE_EXHAUSTED, "server busy: worker queue full");
    Log(method, map, ctx, busy, start, 0);
    reactor->Finish(busy);
  }
  return reactor;
}

grpc::ServerUnaryReactor* MapServiceImpl::ListMaps(grpc::CallbackServerContext* ctx, const v1::ListMapsRequest*,
                                                   v1::ListMapsResponse* resp) {
  return Unary("ListMaps", "", ctx, resp, [this, resp](const Identity& who) -> Status {
    for (const MapRegistry::Entry& e : registry_->List()) {
      if (!who.MayUse(e.name)) continue;  // only the maps the token may read
      v1::MapEntry* m = resp->add_maps();
      m->set_name(e.name);
      m->set_available(e.store != nullptr);
      if (!e.store) {
        m->set_error(std::string(e.open_status.message()));
        continue;
      }
      auto info = e.store->GetMapInfo();
      if (info.ok()) {
        proto::ToProto(*info, m->mutable_info());
      } else {
        m->set_available(false);
        m->set_error(std::string(info.status().message()));
      }
    }
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapServiceImpl::GetMapInfo(grpc::CallbackServerContext* ctx, const v1::GetMapInfoRequest* req,
                                                     v1::MapInfo* resp) {
  return Unary("GetMapInfo", req->map(), ctx, resp, [this, req, resp]() -> Status {
    SM_ASSIGN_OR_RETURN(auto store, registry_->Get(req->map()));
    SM_ASSIGN_OR_RETURN(MapInfo info, store->GetMapInfo());
    proto::ToProto(info, resp);
    return absl::OkStatus();
  }, /*short_query=*/true);
}

grpc::ServerUnaryReactor* MapServiceImpl::QueryNearest(grpc::CallbackServerContext* ctx,
                                                       const v1::QueryNearestRequest* req,
                                                       v1::QueryNearestResponse* resp) {
  return Unary("QueryNearest", req->map(), ctx, resp, [this, req, resp]() -> Status {
    SM_ASSIGN_OR_RETURN(NearestQuery q, CheckQueryNearest(*req, limits()));
    SM_ASSIGN_OR_RETURN(auto store, registry_->Get(req->map()));
    if (q.wgs84) {
      SM_ASSIGN_OR_RETURN(const MapInfo info, store->GetMapInfo());
      SM_ASSIGN_OR_RETURN(const mapstore::Wgs84 origin, mapstore::GeodeticOriginOf(info));
      SM_ASSIGN_OR_RETURN(const mapstore::GeoFrame frame, mapstore::GeoFrame::Create(origin));
      SM_ASSIGN_OR_RETURN(q.position, frame.ToMap(*q.wgs84));
    }
    SM_ASSIGN_OR_RETURN(auto near, store->Nearest(q.position, q.fetch, q.radius));
    for (const mapstore::Neighbor& n : near) {
      if (resp->neighbors_size() >= q.k) break;
      if (q.heading && n.header.camera.kind == CameraKind::kPinhole &&
          AngleDiff(HeadingOf(n.header.pose), *q.heading) > q.max_heading_difference) {
        continue;
      }
      v1::Neighbor* out = resp->add_neighbors();
      proto::ToProto(n.header, out->mutable_header());
      out->set_distance(n.distance);
    }
    return absl::OkStatus();
  }, /*short_query=*/true);
}

grpc::ServerWriteReactor<v1::GetSphereResponse>* MapServiceImpl::GetSphere(grpc::CallbackServerContext* ctx,
                                                                          const v1::GetSphereRequest* req) {
  return new ServerWriter<v1::GetSphereResponse>(
      this, ctx, "GetSphere", req->map(),
      [this, req]() -> Result<std::unique_ptr<MessageSource<v1::GetSphereResponse>>> {
        SM_ASSIGN_OR_RETURN(BlobSelection sel, CheckSelection(req->channels(), req->level(), req->saliency_budget()));
        SM_ASSIGN_OR_RETURN(auto store, registry_->Get(req->map()));
        SM_ASSIGN_OR_RETURN(SpherePayload payload, LoadSphere(store, req->id(), sel, &verified_blobs, blobs()));
        return std::unique_ptr<MessageSource<v1::GetSphereResponse>>(
            new SphereSource(std::move(payload), limits().chunk_bytes));
      });
}

grpc::ServerUnaryReactor* MapServiceImpl::ListTiles(grpc::CallbackServerContext* ctx, const v1::ListTilesRequest* req,
                                                    v1::ListTilesResponse* resp) {
  return Unary("ListTiles", req->map(), ctx, resp, [this, req, resp]() -> Status {
    SM_ASSIGN_OR_RETURN(const Box3 box, CheckListTiles(*req));
    SM_ASSIGN_OR_RETURN(auto store, registry_->Get(req->map()));
    SM_ASSIGN_OR_RETURN(auto tiles, store->TilesInBox(box));
    for (const TileInfo& t : tiles) proto::ToProto(t, resp->add_tiles());
    return absl::OkStatus();
  });
}

grpc::ServerWriteReactor<v1::GetTileResponse>* MapServiceImpl::GetTile(grpc::CallbackServerContext* ctx,
                                                                      const v1::GetTileRequest* req) {
  return new ServerWriter<v1::GetTileResponse>(
      this, ctx, "GetTile", req->map(), [this, req]() -> Result<std::unique_ptr<MessageSource<v1::GetTileResponse>>> {
        SM_ASSIGN_OR_RETURN(BlobSelection sel, CheckSelection(req->channels(), req->level(), 0));
        SM_ASSIGN_OR_RETURN(auto store, registry_->Get(req->map()));
        const TileKey key = proto::FromProto(req->key());
        SM_ASSIGN_OR_RETURN(TileInfo tile, store->GetTile(key));
        SM_ASSIGN_OR_RETURN(auto headers, store->SpheresOfTile(key));
        return std::unique_ptr<MessageSource<v1::GetTileResponse>>(
            new TileSource(store, tile, std::move(headers), req->with_blobs(), std::move(sel), limits().chunk_bytes, &verified_blobs, blobs()));
      });
}

grpc::ServerWriteReactor<v1::GetTileCloudResponse>* MapServiceImpl::GetTileCloud(grpc::CallbackServerContext* ctx,
                                                                                const v1::GetTileCloudRequest* req) {
  return new ServerWriter<v1::GetTileCloudResponse>(
      this, ctx, "GetTileCloud", req->map(),
      [this, req, ctx]() -> Result<std::unique_ptr<MessageSource<v1::GetTileCloudResponse>>> {
        SM_ASSIGN_OR_RETURN(const TileCloudQuery q, CheckGetTileCloud(*req));
        SM_ASSIGN_OR_RETURN(auto store, registry_->Get(req->map()));
        SM_ASSIGN_OR_RETURN(TileInfo tile, store->GetTile(q.key));
        SM_ASSIGN_OR_RETURN(auto headers, store->SpheresOfTile(q.key));
        const mapstore::CloudOptions& co = q.cloud;
        mapstore::PointCloud cloud;
        const Eigen::Vector3d origin = mapstore::TileCloudOrigin(tile);
        for (const SphereHeader& h : headers) {
          if (ctx->IsCancelled()) return absl::CancelledError("cancelled by the client");
          SM_RETURN_IF_ERROR(mapstore::AppendSpherePoints(*store, h.id, co, origin, &cloud));
          if (static_cast<int64_t>(cloud.size()) > limits().max_cloud_points) {
            refused_over_cap.fetch_add(1, std::memory_order_relaxed);
            return absl::ResourceExhaustedError("the tile's cloud passes " + std::to_string(limits().max_cloud_points) +
                                                " points, the server's limit: ask for a larger stride");
          }
        }
        std::string bytes;
        if (cloud.size() > 0) {
          SM_ASSIGN_OR_RETURN(mapstore::DracoResult d, mapstore::EncodeDraco(cloud));
          bytes = std::move(d.bytes);
        }
        return std::unique_ptr<MessageSource<v1::GetTileCloudResponse>>(
            new BytesSource(std::move(bytes), static_cast<int64_t>(cloud.size()), limits().chunk_bytes));
      });
}

grpc::ServerUnaryReactor* MapServiceImpl::GetGraph(grpc::CallbackServerContext* ctx, const v1::GetGraphRequest* req,
                                                   v1::GetGraphResponse* resp) {
  return Unary("GetGraph", req->map(), ctx, resp, [this, req, resp]() -> Status {
    SM_ASSIGN_OR_RETURN(const Box3 box, CheckGetGraph(*req, limits()));
    SM_ASSIGN_OR_RETURN(auto store, registry_->Get(req->map()));
    SM_ASSIGN_OR_RETURN(mapstore::Graph g, store->GraphInBox(box));
    if (g.spheres.size() > limits().max_graph_nodes) {
      return absl::ResourceExhaustedError("box holds " + std::to_string(g.spheres.size()) + " spheres, over the limit " +
                                   std::to_string(limits().max_graph_nodes) + ": ask for a smaller box");
    }
    for (const auto& h : g.spheres) proto::ToProto(h, resp->add_nodes());
    for (const auto& e : g.edges) proto::ToProto(e, resp->add_edges());
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapServiceImpl::RenderView(grpc::CallbackServerContext* ctx, const v1::RenderViewRequest* req,
                                                     v1::RenderViewResponse* resp) {
  return Unary("RenderView", req->map(), ctx, resp, [this, req, resp]() -> Status {
    SM_ASSIGN_OR_RETURN(const RenderQuery q, CheckRenderView(*req));
    SM_ASSIGN_OR_RETURN(auto store, registry_->Get(req->map()));
    auto slot = renders_budget.TryTake();
    if (!slot) {
      refused_over_cap.fetch_add(1, std::memory_order_relaxed);
      return absl::ResourceExhaustedError("server at its limit of " + std::to_string(renders_budget.cap()) +
                                          " concurrent renders: retry later");
    }
    std::vector<SphereId> used;
    SM_ASSIGN_OR_RETURN(localizer::RenderedView v,
                        localizer::RenderViewFromMap(*store, q.camera, SE3d::FromPose(q.pose), q.spheres,
                                                     q.max_distance, &used));
    // A plain PNG file's bytes (what the proto promises and a viewer opens; not a map blob).
    SM_ASSIGN_OR_RETURN(std::string bytes, EncodeRgbPng(v.rgb));
    resp->set_png(std::move(bytes));
    resp->set_coverage(v.coverage);
    for (SphereId id : used) resp->add_sphere_ids(id);
    return absl::OkStatus();
  });
}

Result<std::shared_ptr<const localizer::places::PlaceRecognizer>> MapServiceImpl::Places(const std::string& map,
                                                                                        mapstore::MapStore& store) {
  SM_ASSIGN_OR_RETURN(std::vector<mapstore::ArtifactInfo> stamp, store.ListArtifacts(localizer::places::kPlacesPrefix));
  {
    std::lock_guard<std::mutex> lock(places_mu_);
    auto it = places_.find(map);
    if (it != places_.end() && it->second.stamp == stamp) return it->second.recognizer;
  }
  auto loaded = localizer::places::PlaceRecognizer::Load(store);
  if (!loaded.ok()) {
    if (loaded.status().code() == absl::StatusCode::kNotFound) {
      return absl::FailedPreconditionError("map '" + map + "' has no place models: run `spheremap train-places` on it");
    }
    return loaded.status();
  }
  auto shared = std::make_shared<const localizer::places::PlaceRecognizer>(std::move(*loaded));
  std::lock_guard<std::mutex> lock(places_mu_);
  places_[map] = {std::move(stamp), shared};
  return shared;
}

grpc::ServerUnaryReactor* MapServiceImpl::RankPlaces(grpc::CallbackServerContext* ctx, const v1::RankPlacesRequest* req,
                                                     v1::RankPlacesResponse* resp) {
  return RankPlacesAs("RankPlaces", ctx, req, resp);
}

grpc::ServerUnaryReactor* MapServiceImpl::Relocalise(grpc::CallbackServerContext* ctx, const v1::RankPlacesRequest* req,
                                                     v1::RankPlacesResponse* resp) {
  return RankPlacesAs("Relocalise", ctx, req, resp);
}

grpc::ServerUnaryReactor* MapServiceImpl::RankPlacesAs(const char* method, grpc::CallbackServerContext* ctx,
                                                       const v1::RankPlacesRequest* req, v1::RankPlacesResponse* resp) {
  return Unary(method, req->map(), ctx, resp, [this, req, resp]() -> Status {
    SM_ASSIGN_OR_RETURN(const PlacesQuery checked, CheckRankPlaces(*req));
    localizer::places::PlaceQueryOptions q;
    q.k = checked.k;
    q.prior = checked.prior;
    if (checked.prior_radius > 0) q.prior_radius = checked.prior_radius;
    SM_ASSIGN_OR_RETURN(auto store, registry_->Get(req->map()));
    SM_ASSIGN_OR_RETURN(auto places, Places(req->map(), *store));
    std::vector<localizer::places::PlaceCandidate> candidates;
    if (checked.kind == PlacesQuery::Kind::kImage) {
      SM_ASSIGN_OR_RETURN(ImageU8 image, DecodeRgb(req->image()));
      if (checked.camera) {
        if (checked.camera->width != image.width || checked.camera->height != image.height) {
          return absl::InvalidArgumentError("RankPlaces: the camera must be a pinhole of the image's size (" +
                                            std::to_string(image.width) + "x" + std::to_string(image.height) + ")");
        }
        q.camera = *checked.camera;
      }
      SM_ASSIGN_OR_RETURN(candidates, places->Query(image, q));
    } else {
      const auto& d = req->place_descriptor();
      SM_ASSIGN_OR_RETURN(candidates, places->QueryDescriptor(d.group(), std::vector<float>(d.values().begin(), d.values().end()), q));
    }
    for (const auto& c : candidates) proto::ToProto(c, resp->add_candidates());
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapServiceImpl::GetChanges(grpc::CallbackServerContext* ctx, const v1::GetChangesRequest* req,
                                                     v1::GetChangesResponse* resp) {
  return Unary("GetChanges", req->map(), ctx, resp, [this, req, resp]() -> Status {
    SM_ASSIGN_OR_RETURN(const Revision since, CheckGetChanges(*req));
    SM_ASSIGN_OR_RETURN(auto store, registry_->Get(req->map()));
    SM_ASSIGN_OR_RETURN(MapInfo info, store->GetMapInfo());
    SM_ASSIGN_OR_RETURN(auto tiles, store->TilesChangedSince(since));
    resp->set_revision(info.revision);
    for (const TileInfo& t : tiles) proto::ToProto(t, resp->add_changed_tiles());
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapServiceImpl::DeleteMap(grpc::CallbackServerContext* ctx, const v1::DeleteMapRequest* req,
                                                    v1::DeleteMapResponse* resp) {
  return Unary("DeleteMap", req->map(), ctx, resp, [this, req]() -> Status { return registry_->Delete(req->map()); });
}

grpc::ServerUnaryReactor* MapServiceImpl::ListStreams(grpc::CallbackServerContext* ctx,
                                                      const v1::ListStreamsRequest* req,
                                                      v1::ListStreamsResponse* resp) {
  return Unary(
      "ListStreams", req->map(), ctx, resp,
      [this, req, resp]() -> Status {
        SM_RETURN_IF_ERROR(MapRegistry::ValidateName(req->map()));
        SM_RETURN_IF_ERROR(registry_->Get(req->map()).status());
        std::vector<StreamSnapshot> shots;
        {
          // Snapshot() takes the stream's own lock; a stream removes itself under streams_mu_
          // before it is deleted, so every pointer here is alive.
          std::lock_guard<std::mutex> lock(streams_mu_);
          shots.reserve(streams_.size());
          for (const auto& [s, id] : streams_) {
            StreamSnapshot shot = s->Snapshot();
            if (shot.map != req->map()) continue;
            shot.id = id;
            shots.push_back(std::move(shot));
          }
        }
        std::sort(shots.begin(), shots.end(), [](const auto& a, const auto& b) { return a.id < b.id; });
        for (const StreamSnapshot& shot : shots) {
          v1::StreamInfo* out = resp->add_streams();
          out->set_id(shot.id);
          out->set_token_id(shot.token_id);
          out->set_peer(shot.peer);
          if (shot.has_pose) proto::ToProto(shot.pose, out->mutable_pose());
          proto::ToProto(shot.velocity, out->mutable_velocity());
          out->set_bytes_sent(shot.bytes_sent);
          out->set_spheres_sent(shot.spheres_sent);
          out->set_connected_s(shot.connected_s);
          out->set_idle_s(shot.idle_s);
        }
        return absl::OkStatus();
      },
      /*short_query=*/true);
}

}  // namespace spheremap::server
