#pragma once
// MapClient: a connection to one map of a spheremapd server (spheremap.v1.MapService), with the
// RPCs as plain calls returning Status/Result (gRPC codes map to absl codes one to one). Blobs
// arrive exactly as the server stores them and are verified (checksum) when decoded.
//
//   auto client = MapClient::Connect({.address = "127.0.0.1:50051", .map = "city"});
//   auto near = (*client)->QueryNearest(position, 4);
//   auto sphere = (*client)->GetSphere(near->front().header.id);
//
// Thread-safety: a MapClient may be used from many threads at once (each call is one RPC).

#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "localizer/places/candidate.h"
#include "mapstore/map_store.h"
#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::client {

struct ClientOptions {
  std::string address = "127.0.0.1:50051";
  std::string map;                       // the map the calls address
  double timeout_s = 30;                 // deadline of each call (streams excepted). Default 30 s.
  int max_message_bytes = 8 << 20;       // largest message accepted. Default 8 MiB.
  // Bearer token sent with every call (`spheremap token create`). Empty: none (a server without a
  // token file). The CLI reads --token or SPHEREMAP_TOKEN.
  std::string token;
  // TLS: the CA that signed the server's certificate (PEM). Empty: plaintext, unless `tls`.
  std::string ca_file;
  bool tls = false;  // TLS with the system's roots when ca_file is empty
  // mTLS: this client's certificate and key (PEM), for a server started with --tls-client-ca.
  std::string client_cert_file;
  std::string client_key_file;
  // Name the server's certificate must carry when it differs from the address's host.
  std::string tls_server_name;
  // HTTP/2 receive window per stream (bytes, gRPC's bandwidth-delay probing off): how much the
  // server may have sent that this client has not read yet. gRPC's own (0) grows to megabytes, and
  // a slow link's queues then hold seconds of stream pushes planned for where the vehicle was:
  // the demo city's lean stream through 3 Mbit/s / 150 ms at 20 m/s lost 55 frames with it, 4
  // with 64, 128 or 256 KiB (docs/PERFORMANCE.md, session 20). Default 256 KiB: a link's
  // bandwidth-delay product up to 10 Mbit/s at 200 ms; a bulk download's rate is at most the
  // window per round trip (26 Mbit/s at 80 ms). 0 = gRPC's default.
  int receive_window_bytes = 256 << 10;
};

struct RemoteMap {
  std::string name;
  bool available = false;
  std::string error;  // why a map is not available
  MapInfo info;
};

struct SphereSelection {
  std::vector<Channel> channels;  // empty = all
  int level = -1;                 // -1 = every level
  uint32_t saliency_budget = 0;   // saliency entries per level (0 = all)
};

struct RemoteSphere {
  SphereHeader header;
  std::vector<mapstore::EncodedBlob> blobs;
  int64_t bytes() const;
};

struct Changes {
  Revision revision = 0;
  std::vector<TileInfo> tiles;  // changed after the revision asked for
};

// A StreamSpheres call open on the server (ListStreams): a vehicle localising on the map.
struct RemoteStream {
  int64_t id = 0;  // the server's number of the stream (one replica's)
  std::string token_id;
  std::string peer;
  bool has_pose = false;
  Pose pose;  // last reported T_world_camera
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();  // m/s
  int64_t bytes_sent = 0, spheres_sent = 0;
  double connected_s = 0, idle_s = 0;
};

struct IngestOptions {
  bool create_if_missing = true;
  int spheres_per_batch = 8;  // one transaction per batch. Default 8.
  // Overwrite spheres and edges whose ids the map already holds (the token needs `ingest` on the
  // map). Default false: such a batch is refused with AlreadyExists and nothing of it is written.
  bool replace = false;
  std::function<void(int done, int total)> progress;
};

struct IngestReport {
  Revision revision = 0;
  int64_t spheres = 0, edges = 0, batches = 0, bytes = 0;
  // Of those, the ones the map held with exactly this content (nothing written for them).
  int64_t unchanged_spheres = 0, unchanged_edges = 0;
};

class MapClient {
 public:
  // Creates the channel; no RPC is made (so a map that does not exist yet can be ingested).
  static Result<std::unique_ptr<MapClient>> Connect(const ClientOptions& options);
  ~MapClient();

  const ClientOptions& options() const;
  // A client of the same server over this one's channel (no new connection) for `map` with
  // `token` (empty: none): a gateway serving many users' calls (spheremap-web) shares one channel.
  std::unique_ptr<MapClient> Share(const std::string& map, const std::string& token) const;

  Result<std::vector<RemoteMap>> ListMaps();
  Result<MapInfo> GetMapInfo();
  // Nearest first; radius 0 = unlimited.
  Result<std::vector<mapstore::Neighbor>> QueryNearest(const Eigen::Vector3d& position, int k, double radius = 0);
  Result<RemoteSphere> GetSphere(SphereId id, const SphereSelection& selection = {});
  Result<std::vector<TileInfo>> ListTiles(const Box3* box = nullptr);
  Result<std::pair<TileInfo, std::vector<SphereHeader>>> GetTile(TileKey key);
  // The tile's Draco point cloud (map frame minus the tile origin (origin_x, origin_y, 0)).
  Result<std::string> GetTileCloud(TileKey key, int level, int stride, int64_t* points = nullptr);
  Result<mapstore::Graph> GetGraph(const Box3& box);
  // A synthesised view at T_world_camera (RenderView): the RGB PNG bytes, the fraction of pixels
  // drawn and the spheres used.
  struct RenderedPng {
    std::string png;
    double coverage = 0;
    std::vector<SphereId> spheres;
  };
  Result<RenderedPng> RenderView(const Pose& T_world_camera, const CameraModel& camera, int spheres = 2,
                                 double max_distance = 20);
  // Place candidates for an encoded query image (the RankPlaces RPC; the map needs `spheremap
  // train-places`), best first: verify them with localizer::places::CandidateVerifier
  // (client::RemoteRelocaliser does). `camera`: the image's pinhole camera, optional (with it the
  // server can rank by appearance signatures).
  Result<std::vector<localizer::places::PlaceCandidate>> RankPlaces(std::string_view encoded_image, int k = 10,
                                                                    const Eigen::Vector3d* prior = nullptr,
                                                                    double prior_radius = 0,
                                                                    const CameraModel* camera = nullptr);
  Result<Changes> GetChanges(Revision since);
  // The StreamSpheres calls open on the map at the server answering (oldest first).
  Result<std::vector<RemoteStream>> ListStreams();
  // Streams every sphere (with its blobs, ids kept) and edge of `source` into the map.
  Result<IngestReport> Ingest(mapstore::MapStore& source, const IngestOptions& options = {});
  Status DeleteMap();

  struct Impl;
  Impl& impl() { return *impl_; }

 private:
  MapClient() = default;
  std::unique_ptr<Impl> impl_;
};

}  // namespace spheremap::client
