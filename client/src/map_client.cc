#include "client/map_client.h"

#include <netdb.h>
#include <sys/socket.h>
#include <arpa/inet.h>

#include <algorithm>

#include "client/channel.h"
#include "core/file_io.h"
#include "client_impl.h"
#include "proto/convert.h"

namespace spheremap::client {

using proto::FromGrpc;

int64_t RemoteSphere::bytes() const {
  int64_t n = 0;
  for (const auto& b : blobs) n += static_cast<int64_t>(b.bytes.size());
  return n;
}

void MapClient::Impl::Prepare(grpc::ClientContext* ctx) const {
  ctx->set_deadline(std::chrono::system_clock::now() +
                    std::chrono::microseconds(static_cast<int64_t>(options.timeout_s * 1e6)));
  Authorize(ctx);
}

void MapClient::Impl::Authorize(grpc::ClientContext* ctx) const { AddCredentials(options, ctx); }

void AddCredentials(const ClientOptions& options, grpc::ClientContext* ctx) {
  if (!options.token.empty()) ctx->AddMetadata("authorization", "Bearer " + options.token);
}

namespace {

Result<std::shared_ptr<grpc::ChannelCredentials>> ChannelCredentials(const ClientOptions& o) {
  if (o.ca_file.empty() && !o.tls && o.client_cert_file.empty()) return grpc::InsecureChannelCredentials();
  if (o.client_cert_file.empty() != o.client_key_file.empty()) {
    return absl::InvalidArgumentError("a client certificate needs its key, and a key its certificate");
  }
  grpc::SslCredentialsOptions ssl;
  if (!o.ca_file.empty()) {
    SM_ASSIGN_OR_RETURN(ssl.pem_root_certs, ReadWholeFile(o.ca_file, "CA file"));
  }
  if (!o.client_cert_file.empty()) {
    SM_ASSIGN_OR_RETURN(ssl.pem_cert_chain, ReadWholeFile(o.client_cert_file, "client certificate"));
    SM_ASSIGN_OR_RETURN(ssl.pem_private_key, ReadWholeFile(o.client_key_file, "client key"));
  }
  return grpc::SslCredentials(ssl);
}

}  // namespace

// Reads may go to any replica and be retried on another; writes (IngestSpheres, DeleteMap) and
// the stream are not retried by gRPC (the streamer resumes its stream itself).
const char kServiceConfig[] = R"({
  "loadBalancingConfig": [{"round_robin": {}}],
  "healthCheckConfig": {"serviceName": "spheremap.v1.MapService"},
  "methodConfig": [{
    "name": [
      {"service": "spheremap.v1.MapService", "method": "ListMaps"},
      {"service": "spheremap.v1.MapService", "method": "GetMapInfo"},
      {"service": "spheremap.v1.MapService", "method": "QueryNearest"},
      {"service": "spheremap.v1.MapService", "method": "GetSphere"},
      {"service": "spheremap.v1.MapService", "method": "ListTiles"},
      {"service": "spheremap.v1.MapService", "method": "GetTile"},
      {"service": "spheremap.v1.MapService", "method": "GetTileCloud"},
      {"service": "spheremap.v1.MapService", "method": "GetGraph"},
      {"service": "spheremap.v1.MapService", "method": "GetChanges"},
      {"service": "spheremap.v1.MapService", "method": "ListStreams"},
      {"service": "spheremap.v1.MapService", "method": "RenderView"},
      {"service": "spheremap.v1.MapService", "method": "RankPlaces"}
    ],
    "retryPolicy": {
      "maxAttempts": 4,
      "initialBackoff": "0.02s",
      "maxBackoff": "0.5s",
      "backoffMultiplier": 2,
      "retryableStatusCodes": ["UNAVAILABLE"]
    }
  }]
})";

Result<std::string> ChannelTarget(const std::string& address) {
  if (address.find(',') == std::string::npos) return address;  // one server, or a gRPC target
  std::vector<std::string> v4, v6;
  size_t start = 0;
  while (start <= address.size()) {
    const size_t comma = std::min(address.find(',', start), address.size());
    const std::string item = address.substr(start, comma - start);
    start = comma + 1;
    const size_t colon = item.rfind(':');
    if (item.empty() || colon == std::string::npos || colon == 0 || colon + 1 == item.size()) {
      return absl::InvalidArgumentError("server list: '" + item + "' is not HOST:PORT");
    }
    std::string host = item.substr(0, colon);
    const std::string port = item.substr(colon + 1);
    if (host.size() > 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
    addrinfo hints{};
    hints.ai_socktype = SOCK_STREAM;
    addrinfo* found = nullptr;
    if (getaddrinfo(host.c_str(), port.c_str(), &hints, &found) != 0 || !found) {
      return absl::InvalidArgumentError("server list: cannot resolve '" + host + "'");
    }
    for (addrinfo* a = found; a; a = a->ai_next) {
      char text[INET6_ADDRSTRLEN] = {};
      if (a->ai_family == AF_INET) {
        inet_ntop(AF_INET, &reinterpret_cast<sockaddr_in*>(a->ai_addr)->sin_addr, text, sizeof(text));
        const std::string one = std::string(text) + ":" + port;
        if (std::find(v4.begin(), v4.end(), one) == v4.end()) v4.push_back(one);
      } else if (a->ai_family == AF_INET6) {
        inet_ntop(AF_INET6, &reinterpret_cast<sockaddr_in6*>(a->ai_addr)->sin6_addr, text, sizeof(text));
        const std::string one = "[" + std::string(text) + "]:" + port;
        if (std::find(v6.begin(), v6.end(), one) == v6.end()) v6.push_back(one);
      }
    }
    freeaddrinfo(found);
    if (comma == address.size()) break;
  }
  if (!v4.empty() && !v6.empty()) {
    return absl::UnavailableError("server list mixes IPv4 and IPv6 replicas: give one family (or a dns:/// name)");
  }
  std::string target = v4.empty() ? "ipv6:" : "ipv4:";
  const std::vector<std::string>& all = v4.empty() ? v6 : v4;
  for (size_t i = 0; i < all.size(); ++i) target += (i ? "," : "") + all[i];
  return target;
}

Result<std::shared_ptr<grpc::Channel>> MakeChannel(const ClientOptions& options, int channel_id) {
  SM_ASSIGN_OR_RETURN(std::shared_ptr<grpc::ChannelCredentials> credentials, ChannelCredentials(options));
  SM_ASSIGN_OR_RETURN(const std::string target, ChannelTarget(options.address));
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(options.max_message_bytes);
  args.SetMaxSendMessageSize(options.max_message_bytes);
  if (!options.tls_server_name.empty()) args.SetSslTargetNameOverride(options.tls_server_name);
  if (options.address.find(',') != std::string::npos) {
    // A list's channel is named (its :authority, the name its TLS certificates must carry) after
    // the first replica's host, as each replica would be on its own.
    args.SetString(GRPC_ARG_DEFAULT_AUTHORITY, options.address.substr(0, options.address.find(',')));
  }
  if (channel_id > 0) args.SetInt("spheremap.channel_id", channel_id);  // distinct args: its own connection
  if (options.receive_window_bytes > 0) {
    args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
    args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, options.receive_window_bytes);
  }
  args.SetServiceConfigJSON(kServiceConfig);
  return grpc::CreateCustomChannel(target, credentials, args);
}

Result<std::unique_ptr<MapClient>> MapClient::Connect(const ClientOptions& options) {
  if (options.address.empty()) return absl::InvalidArgumentError("server address is empty");
  if (!(options.timeout_s > 0)) return absl::InvalidArgumentError("timeout must be positive");
  std::unique_ptr<MapClient> c(new MapClient());
  c->impl_ = std::make_unique<Impl>();
  c->impl_->options = options;
  SM_ASSIGN_OR_RETURN(c->impl_->channel, MakeChannel(options));
  c->impl_->stub = v1::MapService::NewStub(c->impl_->channel);
  return c;
}

MapClient::~MapClient() = default;

std::unique_ptr<MapClient> MapClient::Share(const std::string& map, const std::string& token) const {
  std::unique_ptr<MapClient> c(new MapClient());
  c->impl_ = std::make_unique<Impl>();
  c->impl_->options = impl_->options;
  c->impl_->options.map = map;
  c->impl_->options.token = token;
  c->impl_->channel = impl_->channel;
  c->impl_->stub = v1::MapService::NewStub(c->impl_->channel);
  return c;
}

const ClientOptions& MapClient::options() const { return impl_->options; }

Result<std::vector<RemoteMap>> MapClient::ListMaps() {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::ListMapsResponse resp;
  SM_RETURN_IF_ERROR(FromGrpc(impl_->stub->ListMaps(&ctx, v1::ListMapsRequest(), &resp)));
  std::vector<RemoteMap> out;
  for (const auto& m : resp.maps()) {
    RemoteMap r;
    r.name = m.name();
    r.available = m.available();
    r.error = m.error();
    r.info = proto::FromProto(m.info());
    out.push_back(std::move(r));
  }
  return out;
}

Result<MapInfo> MapClient::GetMapInfo() {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::GetMapInfoRequest req;
  req.set_map(impl_->options.map);
  v1::MapInfo resp;
  SM_RETURN_IF_ERROR(FromGrpc(impl_->stub->GetMapInfo(&ctx, req, &resp)));
  return proto::FromProto(resp);
}

Result<std::vector<mapstore::Neighbor>> MapClient::QueryNearest(const Eigen::Vector3d& position, int k, double radius) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::QueryNearestRequest req;
  req.set_map(impl_->options.map);
  proto::ToProto(position, req.mutable_position());
  req.set_k(k);
  req.set_radius(radius);
  v1::QueryNearestResponse resp;
  SM_RETURN_IF_ERROR(FromGrpc(impl_->stub->QueryNearest(&ctx, req, &resp)));
  std::vector<mapstore::Neighbor> out;
  for (const auto& n : resp.neighbors()) {
    mapstore::Neighbor nb;
    SM_ASSIGN_OR_RETURN(nb.header, proto::FromProto(n.header()));
    nb.distance = n.distance();
    out.push_back(std::move(nb));
  }
  return out;
}

Result<RemoteSphere> MapClient::GetSphere(SphereId id, const SphereSelection& sel) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::GetSphereRequest req;
  req.set_map(impl_->options.map);
  req.set_id(id);
  for (Channel c : sel.channels) req.add_channels(proto::ToProto(c));
  req.set_level(sel.level);
  req.set_saliency_budget(sel.saliency_budget);
  auto reader = impl_->stub->GetSphere(&ctx, req);
  v1::GetSphereResponse msg;
  RemoteSphere out;
  proto::BlobAssembler blobs;
  bool have_header = false;
  Status bad;
  while (reader->Read(&msg)) {
    if (!bad.ok()) continue;  // drain so that Finish reports the server's status
    if (msg.has_header()) {
      auto h = proto::FromProto(msg.header());
      if (!h.ok()) {
        bad = h.status();
        continue;
      }
      out.header = std::move(*h);
      have_header = true;
    }
    for (auto& c : *msg.mutable_chunks()) {
      if (bad.ok()) bad = ServerDataLoss(blobs.Add(&c));
    }
  }
  SM_RETURN_IF_ERROR(FromGrpc(reader->Finish()));
  SM_RETURN_IF_ERROR(bad);
  if (!have_header) return absl::DataLossError("GetSphere: the server sent no header");
  auto taken = blobs.Take();
  if (!taken.ok()) return ServerDataLoss(taken.status());
  out.blobs = std::move(*taken);
  return out;
}

Result<std::vector<TileInfo>> MapClient::ListTiles(const Box3* box) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::ListTilesRequest req;
  req.set_map(impl_->options.map);
  if (box) proto::ToProto(*box, req.mutable_box());
  v1::ListTilesResponse resp;
  SM_RETURN_IF_ERROR(FromGrpc(impl_->stub->ListTiles(&ctx, req, &resp)));
  std::vector<TileInfo> out;
  for (const auto& t : resp.tiles()) out.push_back(proto::FromProto(t));
  return out;
}

Result<std::pair<TileInfo, std::vector<SphereHeader>>> MapClient::GetTile(TileKey key) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::GetTileRequest req;
  req.set_map(impl_->options.map);
  proto::ToProto(key, req.mutable_key());
  auto reader = impl_->stub->GetTile(&ctx, req);
  v1::GetTileResponse msg;
  std::pair<TileInfo, std::vector<SphereHeader>> out;
  Status bad;
  while (reader->Read(&msg)) {
    if (msg.has_tile()) out.first = proto::FromProto(msg.tile());
    for (const auto& h : msg.headers()) {
      auto hh = proto::FromProto(h);
      if (!hh.ok()) {
        bad = hh.status();
        continue;
      }
      out.second.push_back(std::move(*hh));
    }
  }
  SM_RETURN_IF_ERROR(FromGrpc(reader->Finish()));
  SM_RETURN_IF_ERROR(bad);
  return out;
}

Result<std::string> MapClient::GetTileCloud(TileKey key, int level, int stride, int64_t* points) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::GetTileCloudRequest req;
  req.set_map(impl_->options.map);
  proto::ToProto(key, req.mutable_key());
  req.set_level(level);
  req.set_stride(stride);
  auto reader = impl_->stub->GetTileCloud(&ctx, req);
  v1::GetTileCloudResponse msg;
  std::string bytes;
  uint64_t total = 0;
  while (reader->Read(&msg)) {
    if (msg.total_size() > 0) {
      total = msg.total_size();
      bytes.reserve(total);
      if (points) *points = msg.points();
    }
    bytes += msg.data();
  }
  SM_RETURN_IF_ERROR(FromGrpc(reader->Finish()));
  if (bytes.size() != total) return absl::DataLossError("GetTileCloud: the cloud arrived short");
  return bytes;
}

Result<MapClient::RenderedPng> MapClient::RenderView(const Pose& T_world_camera, const CameraModel& camera, int spheres,
                                                   double max_distance) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::RenderViewRequest req;
  req.set_map(impl_->options.map);
  proto::ToProto(T_world_camera, req.mutable_pose());
  proto::ToProto(camera, req.mutable_camera());
  req.set_spheres(spheres);
  req.set_max_distance(max_distance);
  v1::RenderViewResponse resp;
  SM_RETURN_IF_ERROR(FromGrpc(impl_->stub->RenderView(&ctx, req, &resp)));
  RenderedPng out;
  out.png = std::move(*resp.mutable_png());
  out.coverage = resp.coverage();
  for (int64_t id : resp.sphere_ids()) out.spheres.push_back(id);
  return out;
}

Result<std::vector<localizer::places::PlaceCandidate>> MapClient::RankPlaces(std::string_view encoded_image, int k,
                                                                             const Eigen::Vector3d* prior,
                                                                             double prior_radius,
                                                                             const CameraModel* camera) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::RankPlacesRequest req;
  req.set_map(impl_->options.map);
  req.set_image(encoded_image.data(), encoded_image.size());
  req.set_k(k);
  if (prior) {
    proto::ToProto(*prior, req.mutable_prior());
    req.set_prior_radius(prior_radius);
  }
  if (camera) proto::ToProto(*camera, req.mutable_camera());
  v1::RankPlacesResponse resp;
  SM_RETURN_IF_ERROR(FromGrpc(impl_->stub->RankPlaces(&ctx, req, &resp)));
  std::vector<localizer::places::PlaceCandidate> out;
  for (const auto& c : resp.candidates()) {
    auto candidate = proto::FromProto(c);
    if (!candidate.ok()) return absl::DataLossError("RankPlaces: " + std::string(candidate.status().message()));
    out.push_back(std::move(*candidate));
  }
  return out;
}

Result<mapstore::Graph> MapClient::GetGraph(const Box3& box) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::GetGraphRequest req;
  req.set_map(impl_->options.map);
  proto::ToProto(box, req.mutable_box());
  v1::GetGraphResponse resp;
  SM_RETURN_IF_ERROR(FromGrpc(impl_->stub->GetGraph(&ctx, req, &resp)));
  mapstore::Graph g;
  for (const auto& n : resp.nodes()) {
    SM_ASSIGN_OR_RETURN(SphereHeader h, proto::FromProto(n));
    g.spheres.push_back(std::move(h));
  }
  for (const auto& e : resp.edges()) {
    SM_ASSIGN_OR_RETURN(Edge ed, proto::FromProto(e));
    g.edges.push_back(ed);
  }
  return g;
}

Result<Changes> MapClient::GetChanges(Revision since) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::GetChangesRequest req;
  req.set_map(impl_->options.map);
  req.set_since_revision(since);
  v1::GetChangesResponse resp;
  SM_RETURN_IF_ERROR(FromGrpc(impl_->stub->GetChanges(&ctx, req, &resp)));
  Changes out;
  out.revision = resp.revision();
  for (const auto& t : resp.changed_tiles()) out.tiles.push_back(proto::FromProto(t));
  return out;
}

Result<std::vector<RemoteStream>> MapClient::ListStreams() {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::ListStreamsRequest req;
  req.set_map(impl_->options.map);
  v1::ListStreamsResponse resp;
  SM_RETURN_IF_ERROR(FromGrpc(impl_->stub->ListStreams(&ctx, req, &resp)));
  std::vector<RemoteStream> out;
  out.reserve(resp.streams_size());
  for (const auto& s : resp.streams()) {
    RemoteStream r;
    r.id = s.id();
    r.token_id = s.token_id();
    r.peer = s.peer();
    r.has_pose = s.has_pose();
    if (s.has_pose()) {
      SM_ASSIGN_OR_RETURN(r.pose, proto::FromProto(s.pose()));
    }
    SM_ASSIGN_OR_RETURN(r.velocity, proto::FromProto(s.velocity()));
    r.bytes_sent = s.bytes_sent();
    r.spheres_sent = s.spheres_sent();
    r.connected_s = s.connected_s();
    r.idle_s = s.idle_s();
    out.push_back(std::move(r));
  }
  return out;
}

Result<IngestReport> MapClient::Ingest(mapstore::MapStore& source, const IngestOptions& o) {
  if (o.spheres_per_batch < 1) return absl::InvalidArgumentError("spheres_per_batch must be >= 1");
  SM_ASSIGN_OR_RETURN(MapInfo info, source.GetMapInfo());
  grpc::ClientContext ctx;  // no deadline: an ingest takes as long as the map is large
  impl_->Authorize(&ctx);
  v1::IngestSpheresResponse resp;
  auto writer = impl_->stub->IngestSpheres(&ctx, &resp);
  IngestReport report;
  v1::IngestSpheresRequest msg;
  msg.set_map(impl_->options.map);
  msg.set_create_if_missing(o.create_if_missing);
  msg.set_tile_size(info.tile_size);
  msg.set_replace(o.replace);
  bool stream_ok = writer->Write(msg);
  int in_batch = 0;
  int done = 0;
  Status local;
  std::vector<SphereId> ids;
  auto it = source.NewSphereIterator();
  for (it->SeekToFirst(); stream_ok && it->Valid(); it->Next()) ids.push_back(it->header().id);
  SM_RETURN_IF_ERROR(it->status());
  for (SphereId id : ids) {
    if (!stream_ok) break;
    auto h = source.GetSphereHeader(id);
    if (!h.ok()) {
      local = h.status();
      break;
    }
    msg.Clear();
    proto::ToProto(*h, msg.mutable_header());
    stream_ok = writer->Write(msg);
    for (const BlobInfo& b : h->blobs) {
      auto bytes = source.GetBlob(id, b.channel, b.level);
      if (!bytes.ok()) {
        local = bytes.status();
        break;
      }
      const int64_t size = static_cast<int64_t>(bytes->size());
      std::vector<mapstore::EncodedBlob> one = {{b.channel, b.level, std::move(*bytes)}};
      proto::BlobSplitter split(id, &one, proto::kBlobChunkBytes, /*consume=*/true);
      while (stream_ok && !split.done()) {
        msg.Clear();
        if (!split.Next(msg.mutable_chunk())) break;
        stream_ok = writer->Write(msg);
      }
      report.bytes += size;
    }
    if (!local.ok()) break;
    ++report.spheres;
    if (++in_batch == o.spheres_per_batch) {
      msg.Clear();
      msg.set_commit(true);
      stream_ok = stream_ok && writer->Write(msg);
      in_batch = 0;
    }
    if (o.progress) o.progress(++done, static_cast<int>(ids.size()));
  }
  if (local.ok() && stream_ok) {
    // Edges last: both ends exist by then.
    auto graph = source.GraphInBox(Box3());
    if (!graph.ok()) {
      local = graph.status();
    } else {
      for (const Edge& e : graph->edges) {
        msg.Clear();
        proto::ToProto(e, msg.mutable_edge());
        if (!(stream_ok = writer->Write(msg))) break;
        ++report.edges;
      }
    }
  }
  if (!local.ok()) {
    ctx.TryCancel();  // the open batch is not written
    writer->Finish();
    return local;
  }
  // The last batch (and the edges) are written only by a commit.
  msg.Clear();
  msg.set_commit(true);
  if (stream_ok) writer->Write(msg);
  writer->WritesDone();
  SM_RETURN_IF_ERROR(FromGrpc(writer->Finish()));
  report.revision = resp.revision();
  report.batches = resp.batches();
  report.unchanged_spheres = resp.unchanged_spheres();
  report.unchanged_edges = resp.unchanged_edges();
  return report;
}

Status MapClient::DeleteMap() {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx);
  v1::DeleteMapRequest req;
  req.set_map(impl_->options.map);
  v1::DeleteMapResponse resp;
  return FromGrpc(impl_->stub->DeleteMap(&ctx, req, &resp));
}

}  // namespace spheremap::client
