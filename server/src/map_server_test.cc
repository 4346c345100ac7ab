// The map server in-process on an ephemeral loopback port: every RPC through the client library
// (and raw stubs where the library would hide what is tested), chunking, back-pressure,
// cancellation, GetChanges after an ingest, health checking, reflection, and every bad input of
// the issue: the server answers with the right code and keeps serving.

#include "core/image_io.h"
#include "server/map_server.h"

#include <cmath>
#include <fstream>
#include <limits>
#include <mutex>
#include <thread>

#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <sqlite3.h>

#include "client/map_client.h"
#include "client/sphere_streamer.h"
#include "localizer/places/place_training.h"
#include "localizer/reference.h"
#include "localizer/run_io.h"
#include "localizer/synth/world.h"
#include "mapstore/cloud.h"
#include "mapstore/geodesy.h"
#include "mapstore/map_store.h"
#include "grpc_health.h"
#include "map_files.h"
#include "synthetic_street.h"
#include "matchers.h"
#include "localizer/view_synthesis.h"
#include "mapstore/codec.h"
#include "proto/convert.h"
#include "spheremap/v1/map_service.grpc.pb.h"

namespace spheremap::server {
namespace {

namespace fs = std::filesystem;
namespace v1 = ::spheremap::v1;
using ::spheremap::testing::StatusIs;
using absl::StatusCode;

constexpr int kSpheres = 40;

// 40 spheres of 256x128 every 2 m along the synthetic route, linked by odometry edges.
void BuildCity(const fs::path& path) { ASSERT_OK(testing::WriteSyntheticStreet(path, {.spheres = kSpheres})); }

// Flips a byte in the middle of one stored blob (a disk error the checksum must catch).
void CorruptBlob(const fs::path& path, SphereId id, Channel channel, int level) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  const std::string sql = "UPDATE blobs SET data = substr(data, 1, 100) || x'00' || substr(data, 102)"
                          " WHERE sphere_id = " + std::to_string(id) + " AND channel = " +
                          std::to_string(static_cast<int>(channel)) + " AND level = " + std::to_string(level);
  char* err = nullptr;
  ASSERT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err), SQLITE_OK) << (err ? err : "");
  ASSERT_EQ(sqlite3_changes(db), 1);
  sqlite3_close(db);
}

constexpr mapstore::Wgs84 kEarthOrigin{48.85, 2.35, 35};

class MapServerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    fs::create_directories(dir_->path() / "maps");
    BuildCity(dir_->path() / "maps" / "city.db");
    fs::copy_file(dir_->path() / "maps" / "city.db", dir_->path() / "maps" / "damaged.db");
    CorruptBlob(dir_->path() / "maps" / "damaged.db", 5, Channel::kDepth, 0);
    // The same map anchored to the earth (queries in WGS84).
    fs::copy_file(dir_->path() / "maps" / "city.db", dir_->path() / "maps" / "earth.db");
    {
      auto earth = mapstore::MapStore::Open(mapstore::Options(), dir_->path() / "maps" / "earth.db");
      ASSERT_TRUE(earth.ok()) << earth.status();
      ASSERT_TRUE((*earth)->UpdateMapInfo("earth", true, kEarthOrigin.lat_deg, kEarthOrigin.lon_deg, kEarthOrigin.height_m).ok());
    }
    std::ofstream(dir_->path() / "maps" / "notamap.db") << "this is not a spheremap database, nor SQLite at all";
    ServerOptions o;
    o.maps_dir = dir_->path() / "maps";
    o.listen = "127.0.0.1:0";
    o.worker_threads = 2;
    o.limits.chunk_bytes = 4 * 1024;  // many chunks per blob
    o.limits.max_k = 16;
    o.limits.max_box_area_m2 = 1e5;
    o.limits.max_ingest_batch_bytes = 1500 * 1024;
    o.limits.max_stream_updates_per_s = 50;
    o.on_request = [](const RequestRecord& r) {
      std::lock_guard<std::mutex> lock(log_mu_);
      log_->push_back(r);
    };
    log_ = new std::vector<RequestRecord>();
    auto s = MapServer::Start(o);
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = s->release();
    address_ = "127.0.0.1:" + std::to_string(server_->port());
  }
  static void TearDownTestSuite() {
    delete server_;
    delete log_;
    delete dir_;
  }

  static std::unique_ptr<client::MapClient> Client(const std::string& map) {
    client::ClientOptions o;
    o.address = address_;
    o.map = map;
    return *client::MapClient::Connect(o);
  }
  static std::unique_ptr<v1::MapService::Stub> Stub() {
    return v1::MapService::NewStub(grpc::CreateChannel(address_, grpc::InsecureChannelCredentials()));
  }
  static std::vector<RequestRecord> Log() {
    std::lock_guard<std::mutex> lock(log_mu_);
    return *log_;
  }
  static mapstore::MapStore& Local() {
    static std::unique_ptr<mapstore::MapStore> local = testing::OpenReadOnlyMap(dir_->path() / "maps" / "city.db");
    return *local;
  }

  static testing::TempDir* dir_;
  static MapServer* server_;
  static std::string address_;
  static std::mutex log_mu_;
  static std::vector<RequestRecord>* log_;
};
testing::TempDir* MapServerTest::dir_ = nullptr;
MapServer* MapServerTest::server_ = nullptr;
std::string MapServerTest::address_;
std::mutex MapServerTest::log_mu_;
std::vector<RequestRecord>* MapServerTest::log_ = nullptr;

TEST_F(MapServerTest, ListMapsReportsTheFileThatIsNotAMapAndServesTheOthers) {
  ASSERT_OK_AND_ASSIGN(auto maps, Client("city")->ListMaps());
  ASSERT_EQ(maps.size(), 4u);
  std::map<std::string, client::RemoteMap> by;
  for (auto& m : maps) by[m.name] = m;
  EXPECT_TRUE(by["city"].available);
  EXPECT_EQ(by["city"].info.sphere_count, kSpheres);
  EXPECT_FALSE(by["notamap"].available);
  EXPECT_FALSE(by["notamap"].error.empty());
  EXPECT_THAT(Client("notamap")->GetMapInfo().status(), StatusIs(StatusCode::kUnavailable, "failed to open"));
  EXPECT_THAT(Client("nosuchmap")->GetMapInfo().status(), StatusIs(StatusCode::kNotFound, "unknown map"));
}

TEST_F(MapServerTest, GetMapInfoMatchesTheStore) {
  ASSERT_OK_AND_ASSIGN(MapInfo info, Client("city")->GetMapInfo());
  ASSERT_OK_AND_ASSIGN(MapInfo local, Local().GetMapInfo());
  EXPECT_EQ(info.name, local.name);
  EXPECT_EQ(info.uuid, local.uuid);
  EXPECT_EQ(info.revision, local.revision);
  EXPECT_EQ(info.tile_size, 20);
  EXPECT_EQ(info.edge_count, kSpheres - 1);
  EXPECT_EQ(info.tile_count, local.tile_count);
  EXPECT_TRUE(info.bounds.min.isApprox(local.bounds.min));
}

TEST_F(MapServerTest, QueryNearestAgreesWithTheStore) {
  auto c = Client("city");
  ASSERT_OK_AND_ASSIGN(SphereHeader h10, Local().GetSphereHeader(10));
  const Eigen::Vector3d q = h10.pose.translation + Eigen::Vector3d(0.3, -0.2, 0);
  ASSERT_OK_AND_ASSIGN(auto remote, c->QueryNearest(q, 5));
  ASSERT_OK_AND_ASSIGN(auto local, Local().Nearest(q, 5));
  ASSERT_EQ(remote.size(), 5u);
  for (size_t i = 0; i < 5; ++i) {
    EXPECT_EQ(remote[i].header.id, local[i].header.id);
    EXPECT_DOUBLE_EQ(remote[i].distance, local[i].distance);
    EXPECT_EQ(remote[i].header.pose.translation, local[i].header.pose.translation);  // exact doubles
  }
  EXPECT_EQ(remote[0].header.id, 10);
  ASSERT_OK_AND_ASSIGN(auto within, c->QueryNearest(q, 16, 2.5));
  for (const auto& n : within) EXPECT_LE(n.distance, 2.5);
  EXPECT_LT(within.size(), 16u);
}

TEST_F(MapServerTest, QueryNearestBadInputIsInvalidArgument) {
  auto c = Client("city");
  EXPECT_THAT(c->QueryNearest({0, 0, 0}, 0).status(), StatusIs(StatusCode::kInvalidArgument, "k must be positive"));
  EXPECT_THAT(c->QueryNearest({0, 0, 0}, -3).status(), StatusIs(StatusCode::kInvalidArgument, ""));
  EXPECT_THAT(c->QueryNearest({0, 0, 0}, 17).status(), StatusIs(StatusCode::kInvalidArgument, "over the server limit"));
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  EXPECT_THAT(c->QueryNearest({nan, 0, 0}, 4).status(), StatusIs(StatusCode::kInvalidArgument, "not finite"));
  EXPECT_THAT(c->QueryNearest({0, inf, 0}, 4).status(), StatusIs(StatusCode::kInvalidArgument, "not finite"));
  // A pose with a NaN rotation, and a request with neither position nor pose (raw stub).
  auto stub = Stub();
  v1::QueryNearestRequest req;
  req.set_map("city");
  req.set_k(2);
  req.mutable_pose()->mutable_rotation()->set_w(nan);
  v1::QueryNearestResponse resp;
  {
    grpc::ClientContext ctx;
    EXPECT_EQ(stub->QueryNearest(&ctx, req, &resp).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  }
  req.clear_pose();
  {
    grpc::ClientContext ctx;
    EXPECT_EQ(stub->QueryNearest(&ctx, req, &resp).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  }
  // The server keeps serving.
  EXPECT_OK(c->QueryNearest({0, 0, 0}, 1).status());
}

TEST_F(MapServerTest, QueryNearestByPoseAndHeading) {
  auto stub = Stub();
  ASSERT_OK_AND_ASSIGN(SphereHeader h, Local().GetSphereHeader(3));
  v1::QueryNearestRequest req;
  req.set_map("city");
  req.set_k(3);
  proto::ToProto(h.pose, req.mutable_pose());
  req.set_heading(0.5);  // spheres see every way: the heading filters pinhole key-frames only
  v1::QueryNearestResponse resp;
  grpc::ClientContext ctx;
  ASSERT_TRUE(stub->QueryNearest(&ctx, req, &resp).ok());
  ASSERT_EQ(resp.neighbors_size(), 3);
  EXPECT_EQ(resp.neighbors(0).header().id(), 3);
  EXPECT_EQ(resp.neighbors(0).distance(), 0);
}

TEST_F(MapServerTest, QueryNearestInWgs84OnAMapAnchoredToTheEarth) {
  // Sphere 3's position on the earth, through the map's origin: the nearest sphere to it is
  // sphere 3, within a millimetre. A map without an origin cannot answer; a bad point is refused.
  ASSERT_OK_AND_ASSIGN(SphereHeader h, Local().GetSphereHeader(3));
  ASSERT_OK_AND_ASSIGN(mapstore::GeoFrame frame, mapstore::GeoFrame::Create(kEarthOrigin));
  ASSERT_OK_AND_ASSIGN(mapstore::Wgs84 g, frame.ToWgs84(h.pose.translation));
  auto stub = Stub();
  v1::QueryNearestRequest req;
  req.set_map("earth");
  req.set_k(2);
  req.mutable_wgs84()->set_lat_deg(g.lat_deg);
  req.mutable_wgs84()->set_lon_deg(g.lon_deg);
  req.mutable_wgs84()->set_height_m(g.height_m);
  {
    v1::QueryNearestResponse resp;
    grpc::ClientContext ctx;
    ASSERT_TRUE(stub->QueryNearest(&ctx, req, &resp).ok());
    ASSERT_EQ(resp.neighbors_size(), 2);
    EXPECT_EQ(resp.neighbors(0).header().id(), 3);
    EXPECT_LT(resp.neighbors(0).distance(), 1e-3);
  }
  {
    req.set_map("city");
    v1::QueryNearestResponse resp;
    grpc::ClientContext ctx;
    const grpc::Status st = stub->QueryNearest(&ctx, req, &resp);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
    EXPECT_NE(st.error_message().find("no geodetic origin"), std::string::npos) << st.error_message();
  }
  {
    req.set_map("earth");
    req.mutable_wgs84()->set_lat_deg(95);
    v1::QueryNearestResponse resp;
    grpc::ClientContext ctx;
    EXPECT_EQ(stub->QueryNearest(&ctx, req, &resp).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  }
}

TEST_F(MapServerTest, GetSphereSendsTheBlobsExactlyAsStoredInChunks) {
  auto c = Client("city");
  ASSERT_OK_AND_ASSIGN(client::RemoteSphere s, c->GetSphere(7));
  ASSERT_OK_AND_ASSIGN(SphereHeader local, Local().GetSphereHeader(7));
  EXPECT_EQ(s.header.id, 7);
  EXPECT_EQ(s.header.revision, local.revision);
  ASSERT_EQ(s.blobs.size(), local.blobs.size());
  size_t largest = 0;
  for (const auto& b : s.blobs) {
    ASSERT_OK_AND_ASSIGN(std::string stored, Local().GetBlob(7, b.channel, b.level));
    EXPECT_EQ(b.bytes, stored) << ChannelName(b.channel) << " " << b.level;
    largest = std::max(largest, b.bytes.size());
  }
  EXPECT_GT(largest, 3u * 4 * 1024);  // so the largest blob came in several chunks
  // What arrived decodes into the reference the localiser uses.
  ASSERT_OK_AND_ASSIGN(auto prepared, localizer::DecodePreparedSphere(s.header, s.blobs));
  ASSERT_OK_AND_ASSIGN(auto from_store, localizer::ReadPreparedSphere(Local(), 7));
  EXPECT_EQ(prepared.levels[0].depth.data, from_store.levels[0].depth.data);
  // Every message of the raw stream stays under 1 MiB even with the default chunk size.
  auto stub = Stub();
  v1::GetSphereRequest req;
  req.set_map("city");
  req.set_id(7);
  req.set_level(-1);
  grpc::ClientContext ctx;
  auto reader = stub->GetSphere(&ctx, req);
  v1::GetSphereResponse msg;
  int messages = 0;
  while (reader->Read(&msg)) {
    EXPECT_LE(msg.ByteSizeLong(), 1u << 20);
    EXPECT_EQ(msg.has_header(), messages == 0);
    ++messages;
  }
  EXPECT_TRUE(reader->Finish().ok());
  // Small blobs share messages, large ones span several: about total / chunk size messages.
  EXPECT_GE(messages, static_cast<int>(s.bytes() / (4 * 1024)));
  EXPECT_LE(messages, static_cast<int>(s.bytes() / (4 * 1024)) + static_cast<int>(s.blobs.size()) + 1);
}

TEST_F(MapServerTest, GetSphereSelectsChannelsLevelsAndSaliencyBudget) {
  auto c = Client("city");
  client::SphereSelection sel;
  sel.channels = {Channel::kDepth, Channel::kSaliency};
  sel.level = 1;
  sel.saliency_budget = 100;
  ASSERT_OK_AND_ASSIGN(client::RemoteSphere s, c->GetSphere(8, sel));
  ASSERT_EQ(s.blobs.size(), 2u);
  for (const auto& b : s.blobs) EXPECT_EQ(b.level, 1);
  const auto& sal = s.blobs[0].channel == Channel::kSaliency ? s.blobs[0] : s.blobs[1];
  ASSERT_OK_AND_ASSIGN(auto order, mapstore::DecodeSaliency(sal.bytes));
  ASSERT_OK_AND_ASSIGN(auto full, mapstore::ReadSaliency(Local(), 8, 1));
  EXPECT_EQ(order.size(), std::min(full.size(), mapstore::kSaliencyChunk));  // one whole chunk
  EXPECT_TRUE(std::equal(order.begin(), order.end(), full.begin()));
  sel.channels = {static_cast<Channel>(77)};
  EXPECT_THAT(c->GetSphere(8, sel).status(), StatusIs(StatusCode::kInvalidArgument, "unknown channel"));
}

TEST_F(MapServerTest, UnknownSphereIsNotFoundAndACorruptBlobIsDataLossForThatSphereOnly) {
  EXPECT_THAT(Client("city")->GetSphere(999).status(), StatusIs(StatusCode::kNotFound, "unknown sphere 999"));
  auto damaged = Client("damaged");
  EXPECT_THAT(damaged->GetSphere(5).status(), StatusIs(StatusCode::kDataLoss, "sphere 5 depth level 0"));
  // The other channels of that sphere, and the other spheres, are served.
  client::SphereSelection intensity;
  intensity.channels = {Channel::kIntensity};
  EXPECT_OK(damaged->GetSphere(5, intensity).status());
  EXPECT_OK(damaged->GetSphere(6).status());
  EXPECT_OK(damaged->QueryNearest({0, 0, 0}, 3).status());
}

TEST_F(MapServerTest, TilesGraphAndCloud) {
  auto c = Client("city");
  ASSERT_OK_AND_ASSIGN(auto tiles, c->ListTiles());
  ASSERT_OK_AND_ASSIGN(auto local_tiles, Local().TilesInBox());
  ASSERT_EQ(tiles.size(), local_tiles.size());
  int64_t total = 0;
  for (size_t i = 0; i < tiles.size(); ++i) {
    EXPECT_EQ(tiles[i].key, local_tiles[i].key);
    EXPECT_EQ(tiles[i].content_hash, local_tiles[i].content_hash);
    total += tiles[i].sphere_count;
  }
  EXPECT_EQ(total, kSpheres);
  ASSERT_OK_AND_ASSIGN(auto tile, c->GetTile(tiles[0].key));
  EXPECT_EQ(static_cast<int64_t>(tile.second.size()), tiles[0].sphere_count);
  EXPECT_FALSE(tile.second[0].blobs.empty());
  EXPECT_THAT(c->GetTile({999, 999}).status(), StatusIs(StatusCode::kNotFound, ""));
  // The tile's cloud decodes, with points near the tile (origin-relative coordinates).
  int64_t points = 0;
  ASSERT_OK_AND_ASSIGN(std::string drc, c->GetTileCloud(tiles[0].key, 1, 2, &points));
  ASSERT_OK_AND_ASSIGN(mapstore::PointCloud cloud, mapstore::DecodeDraco(drc));
  EXPECT_EQ(static_cast<int64_t>(cloud.size()), points);
  EXPECT_GT(points, 1000);
  // Graph: nodes in the box and the edges touching them.
  Box3 box;
  box.min = Eigen::Vector3d(-1000, -1000, -100);
  box.max = Eigen::Vector3d(-1000 + 300, -1000 + 300, 100);
  ASSERT_OK_AND_ASSIGN(MapInfo info, c->GetMapInfo());
  box.min = info.bounds.min - Eigen::Vector3d::Constant(1);
  box.max = info.bounds.max + Eigen::Vector3d::Constant(1);
  ASSERT_OK_AND_ASSIGN(mapstore::Graph g, c->GetGraph(box));
  EXPECT_EQ(g.spheres.size(), static_cast<size_t>(kSpheres));
  EXPECT_EQ(g.edges.size(), static_cast<size_t>(kSpheres - 1));
  // Bad boxes: inverted, empty, over the area limit (1e5 m^2 here).
  Box3 inverted = box;
  std::swap(inverted.min, inverted.max);
  EXPECT_THAT(c->GetGraph(inverted).status(), StatusIs(StatusCode::kInvalidArgument, "empty or inverted"));
  Box3 empty = box;
  empty.max.x() = empty.min.x();
  EXPECT_THAT(c->GetGraph(empty).status(), StatusIs(StatusCode::kInvalidArgument, "empty or inverted"));
  Box3 huge;
  huge.min = Eigen::Vector3d(0, 0, 0);
  huge.max = Eigen::Vector3d(1000, 1000, 10);
  EXPECT_THAT(c->GetGraph(huge).status(), StatusIs(StatusCode::kInvalidArgument, "over the server limit"));
  EXPECT_THAT(c->ListTiles(&inverted).status(), StatusIs(StatusCode::kInvalidArgument, ""));
}

TEST_F(MapServerTest, RenderViewMatchesTheLocalRenderAndRejectsBadRequests) {
  auto c = Client("city");
  auto world = localizer::synth::World::Generate({});
  const Pose cam_pose = world->VehiclePose(31.0, 2.0, 1.5, 0.2);  // between spheres 10 and 11
  const CameraModel cam = CameraModel::Pinhole(160, 120, 120, 120, 79.5, 59.5);
  ASSERT_OK_AND_ASSIGN(auto r, c->RenderView(cam_pose, cam, 2, 10));
  ASSERT_EQ(r.spheres.size(), 2u);
  EXPECT_GT(r.coverage, 0.5);
  // A plain PNG file (its signature first, as a viewer reads it), not a map blob.
  ASSERT_GE(r.png.size(), 8u);
  EXPECT_EQ(r.png.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  ASSERT_OK_AND_ASSIGN(ImageU8 served, DecodeRgb(r.png));
  std::vector<SphereId> used;
  ASSERT_OK_AND_ASSIGN(localizer::RenderedView local,
                       localizer::RenderViewFromMap(Local(), cam, SE3d::FromPose(cam_pose), 2, 10, &used));
  EXPECT_EQ(used, r.spheres);
  EXPECT_EQ(served.width, cam.width);
  EXPECT_EQ(served.channels, 3);
  EXPECT_TRUE(served == local.rgb) << "the RPC renders what the library renders";
  // Against the world's exact render: close where both have content.
  localizer::synth::RenderOptions ro;
  const auto truth = world->Render(cam_pose, cam, ro);
  double err = 0;
  int n = 0;
  for (size_t i = 0; i < local.depth.data.size(); ++i) {
    if (local.depth.data[i] > 0 && truth.depth.data[i] > 0) {
      for (int ch = 0; ch < 3; ++ch) err += std::abs(int(served.data[i * 3 + ch]) - int(truth.rgb.data[i * 3 + ch]));
      n += 3;
    }
  }
  ASSERT_GT(n, 0);
  EXPECT_LT(err / n, 25.0);
  // Bad requests.
  EXPECT_THAT(c->RenderView(cam_pose, CameraModel(), 2, 10).status(), StatusIs(StatusCode::kInvalidArgument, "camera"));
  EXPECT_THAT(c->RenderView(cam_pose, cam, 9, 10).status(), StatusIs(StatusCode::kInvalidArgument, "spheres"));
  EXPECT_THAT(c->RenderView(cam_pose, CameraModel::Pinhole(5000, 100, 100, 100, 50, 50), 2, 10).status(),
              StatusIs(StatusCode::kInvalidArgument, "4096"));
  Pose far = cam_pose;
  far.translation.x() += 5000;
  EXPECT_THAT(c->RenderView(far, cam, 2, 10).status(), StatusIs(StatusCode::kNotFound, "no sphere"));
  Pose nan = cam_pose;
  nan.translation.y() = std::nan("");
  EXPECT_THAT(c->RenderView(nan, cam, 2, 10).status(), StatusIs(StatusCode::kInvalidArgument, ""));
  EXPECT_THAT(Client("nosuchmap")->RenderView(cam_pose, cam, 2, 10).status(), StatusIs(StatusCode::kNotFound, "nosuchmap"));
}

TEST_F(MapServerTest, IngestThenGetChangesThenDelete) {
  auto copy = Client("copy");
  client::IngestOptions io;
  io.spheres_per_batch = 4;
  ASSERT_OK_AND_ASSIGN(client::IngestReport r, copy->Ingest(Local(), io));
  EXPECT_EQ(r.spheres, kSpheres);
  EXPECT_EQ(r.edges, kSpheres - 1);
  EXPECT_EQ(r.batches, kSpheres / 4 + 1);  // the edges travel in a batch of their own
  ASSERT_OK_AND_ASSIGN(MapInfo info, copy->GetMapInfo());
  EXPECT_EQ(info.sphere_count, kSpheres);
  EXPECT_EQ(info.edge_count, kSpheres - 1);
  EXPECT_EQ(info.revision, r.revision);
  // Ids and blobs are kept.
  ASSERT_OK_AND_ASSIGN(client::RemoteSphere s, copy->GetSphere(12));
  ASSERT_OK_AND_ASSIGN(std::string stored, Local().GetBlob(12, Channel::kDepth, 0));
  bool found = false;
  for (const auto& b : s.blobs) found = found || (b.channel == Channel::kDepth && b.level == 0 && b.bytes == stored);
  EXPECT_TRUE(found);
  // Every tile changed since revision 0; none since now.
  ASSERT_OK_AND_ASSIGN(client::Changes all, copy->GetChanges(0));
  EXPECT_EQ(all.revision, r.revision);
  EXPECT_EQ(static_cast<int64_t>(all.tiles.size()), info.tile_count);
  ASSERT_OK_AND_ASSIGN(client::Changes none, copy->GetChanges(r.revision));
  EXPECT_TRUE(none.tiles.empty());
  // The served copy's tiles have the local map's content hashes (a function of the content only).
  ASSERT_OK_AND_ASSIGN(auto local_tiles, Local().TilesInBox());
  ASSERT_OK_AND_ASSIGN(auto served_tiles, copy->ListTiles());
  ASSERT_EQ(served_tiles.size(), local_tiles.size());
  for (const TileInfo& t : local_tiles) {
    bool same = false;
    for (const TileInfo& u : served_tiles) same = same || (u.key == t.key && u.content_hash == t.content_hash);
    EXPECT_TRUE(same) << "tile " << t.key.tx << "," << t.key.ty;
  }
  // A second ingest of the same ids is refused without `replace` (write protection), nothing of it
  // written; with it, nothing differs from what is stored: no revision, no change reported, every
  // sphere and edge counted as unchanged.
  EXPECT_THAT(copy->Ingest(Local(), io).status(), StatusIs(StatusCode::kAlreadyExists, "ask to replace"));
  ASSERT_OK_AND_ASSIGN(MapInfo unchanged, copy->GetMapInfo());
  EXPECT_EQ(unchanged.revision, r.revision);
  io.replace = true;
  ASSERT_OK_AND_ASSIGN(client::IngestReport r2, copy->Ingest(Local(), io));
  EXPECT_EQ(r2.revision, r.revision);
  EXPECT_EQ(r2.unchanged_spheres, info.sphere_count);
  EXPECT_EQ(r2.unchanged_edges, info.edge_count);
  ASSERT_OK_AND_ASSIGN(client::Changes again, copy->GetChanges(r.revision));
  EXPECT_TRUE(again.tiles.empty());
  EXPECT_THAT(copy->GetChanges(-1).status(), StatusIs(StatusCode::kInvalidArgument, ""));
  // Delete, then the map is gone (and its file).
  ASSERT_OK(copy->DeleteMap());
  EXPECT_THAT(copy->GetMapInfo().status(), StatusIs(StatusCode::kNotFound, "unknown map"));
  EXPECT_FALSE(fs::exists(dir_->path() / "maps" / "copy.db"));
  EXPECT_THAT(copy->DeleteMap(), StatusIs(StatusCode::kNotFound, ""));
}

TEST_F(MapServerTest, OversizedIngestIsResourceExhaustedWithNothingWritten) {
  auto big = Client("big");
  client::IngestOptions io;
  io.spheres_per_batch = 1000;  // the whole map in one batch: over the 1.5 MB limit
  EXPECT_THAT(big->Ingest(Local(), io).status(), StatusIs(StatusCode::kResourceExhausted, "nothing of it was written"));
  // Nothing committed: not even the map's file was created.
  EXPECT_THAT(big->GetMapInfo().status(), StatusIs(StatusCode::kNotFound, "unknown map"));
  EXPECT_FALSE(fs::exists(dir_->path() / "maps" / "big.db"));
  // Without create_if_missing an unknown map is NOT_FOUND; a bad map name INVALID_ARGUMENT.
  client::IngestOptions no_create;
  no_create.create_if_missing = false;
  EXPECT_THAT(Client("absent")->Ingest(Local(), no_create).status(), StatusIs(StatusCode::kNotFound, ""));
  EXPECT_THAT(Client("../escape")->Ingest(Local(), io).status(), StatusIs(StatusCode::kInvalidArgument, ""));
}

TEST_F(MapServerTest, MalformedIngestItemsAreInvalidArgumentAndWriteNothing) {
  auto stub = Stub();
  grpc::ClientContext ctx;
  v1::IngestSpheresResponse resp;
  auto w = stub->IngestSpheres(&ctx, &resp);
  v1::IngestSpheresRequest m;
  m.set_map("malformed");
  m.set_create_if_missing(true);
  ASSERT_TRUE(w->Write(m));
  m.Clear();
  ASSERT_OK_AND_ASSIGN(SphereHeader h, Local().GetSphereHeader(1));
  h.pose.translation.x() = std::numeric_limits<double>::quiet_NaN();
  proto::ToProto(h, m.mutable_header());
  w->Write(m);
  w->WritesDone();
  const grpc::Status st = w->Finish();
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << st.error_message();
  EXPECT_THAT(Client("malformed")->GetMapInfo().status(), StatusIs(StatusCode::kNotFound, "unknown map"));
  // A chunk out of order.
  grpc::ClientContext ctx2;
  auto w2 = stub->IngestSpheres(&ctx2, &resp);
  m.Clear();
  m.set_map("malformed");
  m.set_create_if_missing(true);
  ASSERT_OK_AND_ASSIGN(SphereHeader good, Local().GetSphereHeader(1));
  proto::ToProto(good, m.mutable_header());
  w2->Write(m);
  m.Clear();
  m.mutable_chunk()->set_channel(v1::DEPTH);
  m.mutable_chunk()->set_offset(10);
  m.mutable_chunk()->set_total_size(20);
  m.mutable_chunk()->set_data("0123456789");
  w2->Write(m);
  w2->WritesDone();
  EXPECT_EQ(w2->Finish().error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_FALSE(fs::exists(dir_->path() / "maps" / "malformed.db"));
}

// The lean stream (the default: salient levels, registered on) and the full one (full_levels).
TEST_F(MapServerTest, StreamerFollowsAMovingClientAndLocalisationNeverWaits) {
 for (const bool full : {false, true}) {
  SCOPED_TRACE(full ? "full levels" : "lean");
  auto c = Client("city");
  client::StreamerOptions so;
  so.full_levels = full;
  so.cache_bytes = full ? 2 << 20 : 256 << 10;  // a few spheres only: eviction and drops happen
  so.radius = 8;
  so.horizon_s = 1;
  so.sphere_spacing = 0;  // every sphere of the path (thinning: stream_planner_test)
  ASSERT_OK_AND_ASSIGN(auto streamer, client::SphereStreamer::Start(*c, so));
  std::vector<Eigen::Vector3d> path;
  for (SphereId id = 1; id <= kSpheres; ++id) path.push_back((*Local().GetSphereHeader(id)).pose.translation);
  streamer->UpdatePose(path[0], (path[1] - path[0]) * 5);
  ASSERT_TRUE(streamer->WaitUntilReady(path[0], 3.0, 20)) << streamer->status();
  int served = 0;
  for (size_t i = 0; i + 1 < path.size(); ++i) {
    const Eigen::Vector3d v = (path[i + 1] - path[i]) * 5;  // 10 m/s
    for (int k = 0; k < 4; ++k) {
      const Eigen::Vector3d p = path[i] + (path[i + 1] - path[i]) * (k / 4.0);
      streamer->UpdatePose(p, v);
      const auto t0 = std::chrono::steady_clock::now();
      auto near = streamer->Nearest(p, 2, 5.0);
      EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 0.01);
      if (!near.empty()) {
        ++served;
        EXPECT_LE((near[0]->header.pose.translation - p).norm(), 5.0);
        EXPECT_FALSE(near[0]->reference.levels().empty());
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  const client::StreamerCounters n = streamer->counters();
  EXPECT_OK(streamer->status());
  EXPECT_GT(served, static_cast<int>(path.size() * 4 * 0.8));
  if (full) {
    EXPECT_GT(n.spheres_received, kSpheres / 2);
  } else {
    EXPECT_EQ(n.spheres_received, 0);  // the lean stream sends no full level
  }
  EXPECT_GT(n.salient_received, kSpheres / 2);  // the salient level first
  EXPECT_LE(n.cache_bytes, so.cache_bytes);
  EXPECT_GT(n.evictions + n.drops, 0);
  EXPECT_GT(n.decoded, 10);
  std::printf("streamer %s: %lld bytes for %d spheres\n", full ? "full levels" : "lean", static_cast<long long>(n.bytes_received), kSpheres);
 }
}

// A pose jump (a relocalisation: tens of metres in one frame) or a NaN velocity is not a speed:
// the streamer clamps what it sends, so the server does not end the stream, and it keeps serving.
TEST_F(MapServerTest, StreamerSurvivesAPoseJumpAndANanVelocity) {
  auto c = Client("city");
  ASSERT_OK_AND_ASSIGN(auto streamer, client::SphereStreamer::Start(*c, {}));
  const Eigen::Vector3d first = (*Local().GetSphereHeader(1)).pose.translation;
  const Eigen::Vector3d last = (*Local().GetSphereHeader(kSpheres)).pose.translation;
  streamer->UpdatePose(first, {0, 0, 0});
  ASSERT_TRUE(streamer->WaitUntilReady(first, 3.0, 20)) << streamer->status();
  streamer->UpdatePose(last, (last - first) / 1e-3);  // far over kMaxStreamSpeed
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  streamer->UpdatePose(last, Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN()));
  EXPECT_TRUE(streamer->WaitUntilReady(last, 3.0, 20)) << streamer->status();
  EXPECT_OK(streamer->status());
  EXPECT_GT((last - first).norm() / 1e-3, proto::kMaxStreamSpeed);
}

// ListStreams: the vehicles streaming a map, with their last pose, speed and bytes; none of
// another map; gone once the stream ends; an unknown map is NOT_FOUND.
TEST_F(MapServerTest, ListStreamsShowsEachVehicleWithItsLastPose) {
  auto c = Client("city");
  // The suite shares one server: an earlier test's stream ends shortly after its streamer is gone.
  const auto wait_until_none = [&c]() -> absl::Status {
    for (int i = 0; i < 100; ++i) {
      auto listed = c->ListStreams();
      if (!listed.ok()) return listed.status();
      if (listed->empty()) return absl::OkStatus();
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return absl::DeadlineExceededError("a stream is still listed after 2 s");
  };
  ASSERT_OK(wait_until_none());
  const Eigen::Vector3d p = (*Local().GetSphereHeader(5)).pose.translation;
  const Eigen::Vector3d v(3, 4, 0);
  {
    ASSERT_OK_AND_ASSIGN(auto streamer, client::SphereStreamer::Start(*c, {}));
    streamer->UpdatePose(p, v);
    ASSERT_TRUE(streamer->WaitUntilReady(p, 3.0, 20)) << streamer->status();
    ASSERT_OK_AND_ASSIGN(auto streams, c->ListStreams());
    ASSERT_EQ(streams.size(), 1u);
    const client::RemoteStream& s = streams[0];
    EXPECT_TRUE(s.has_pose);
    EXPECT_LT((s.pose.translation - p).norm(), 1e-9);
    EXPECT_LT((s.velocity - v).norm(), 1e-9);
    EXPECT_GT(s.bytes_sent, 10000);
    EXPECT_GE(s.spheres_sent, 1);
    EXPECT_GT(s.connected_s, 0);
    EXPECT_LT(s.idle_s, 5);
    EXPECT_NE(s.peer.find("127.0.0.1"), std::string::npos) << s.peer;
    ASSERT_OK_AND_ASSIGN(auto other, Client("earth")->ListStreams());
    EXPECT_TRUE(other.empty());
  }
  // The streamer is gone: its stream ends shortly after.
  EXPECT_OK(wait_until_none());
  EXPECT_THAT(Client("nowhere")->ListStreams().status(), StatusIs(StatusCode::kNotFound, "nowhere"));
}

// Raw StreamSpheres: back-pressure (a client that does not read gets at most a window's worth),
// cancellation (stops the server's work), bad messages.
TEST_F(MapServerTest, StreamSpheresBackPressureAndCancellation) {
  // A 64 KiB stream window and no BDP probing: what the client has not read stays small.
  grpc::ChannelArguments args;
  args.SetInt("grpc.http2.lookahead_bytes", 64 * 1024);
  args.SetInt("grpc.http2.bdp_probe", 0);
  auto stub = v1::MapService::NewStub(grpc::CreateCustomChannel(address_, grpc::InsecureChannelCredentials(), args));
  const int64_t loaded0 = server_->stats().stream_spheres_loaded;
  grpc::ClientContext ctx;
  auto stream = stub->StreamSpheres(&ctx);
  v1::StreamSpheresRequest req;
  req.set_map("city");
  ASSERT_OK_AND_ASSIGN(SphereHeader first, Local().GetSphereHeader(1));
  proto::ToProto(first.pose, req.mutable_pose());
  req.set_radius(200);
  req.set_budget_bytes(int64_t(1) << 30);
  ASSERT_TRUE(stream->Write(req));
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // not reading
  const int64_t loaded_idle = server_->stats().stream_spheres_loaded - loaded0;
  // 40 spheres x 2 levels of detail are planned; without reads the server stops after a
  // flow-control window's worth and holds at most one sphere in its outbox.
  EXPECT_LT(loaded_idle, 2 * kSpheres);
  v1::StreamSpheresResponse msg;
  int complete = 0;
  while (complete < 3 && stream->Read(&msg)) complete += msg.sphere_complete();
  EXPECT_EQ(complete, 3);
  ctx.TryCancel();
  while (stream->Read(&msg)) {
  }
  EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::CANCELLED);
  // The server notices and stops: no more spheres are loaded for that stream.
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const int64_t after_cancel = server_->stats().stream_spheres_loaded;
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  EXPECT_EQ(server_->stats().stream_spheres_loaded, after_cancel);
  for (int i = 0; i < 100 && server_->stats().active_streams > 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_EQ(server_->stats().active_streams, 0);
  bool logged = false;
  for (const auto& r : Log()) logged = logged || (r.method == "StreamSpheres" && r.code == grpc::StatusCode::CANCELLED);
  EXPECT_TRUE(logged);
}

TEST_F(MapServerTest, StreamSpheresRejectsBadMessages) {
  auto stub = Stub();
  auto expect_code = [&](const v1::StreamSpheresRequest& req, grpc::StatusCode code) {
    grpc::ClientContext ctx;
    auto stream = stub->StreamSpheres(&ctx);
    stream->Write(req);
    stream->WritesDone();
    v1::StreamSpheresResponse msg;
    while (stream->Read(&msg)) {
    }
    EXPECT_EQ(stream->Finish().error_code(), code) << req.ShortDebugString();
  };
  v1::StreamSpheresRequest no_map;
  expect_code(no_map, grpc::StatusCode::INVALID_ARGUMENT);
  v1::StreamSpheresRequest unknown;
  unknown.set_map("nosuchmap");
  expect_code(unknown, grpc::StatusCode::NOT_FOUND);
  v1::StreamSpheresRequest nan_pose;
  nan_pose.set_map("city");
  nan_pose.mutable_pose()->mutable_translation()->set_y(std::numeric_limits<double>::quiet_NaN());
  expect_code(nan_pose, grpc::StatusCode::INVALID_ARGUMENT);
  v1::StreamSpheresRequest bad_radius;
  bad_radius.set_map("city");
  bad_radius.set_radius(-1);
  expect_code(bad_radius, grpc::StatusCode::INVALID_ARGUMENT);
  // Over the update rate (50/s here).
  grpc::ClientContext ctx;
  auto stream = stub->StreamSpheres(&ctx);
  v1::StreamSpheresRequest ok;
  ok.set_map("city");
  ok.set_radius(1);
  for (int i = 0; i < 200; ++i) {
    if (!stream->Write(ok)) break;
  }
  stream->WritesDone();
  v1::StreamSpheresResponse msg;
  while (stream->Read(&msg)) {
  }
  EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
}

// An expired deadline fails at once. (gRPC fails it on the client side before the server sees
// it: the server's own check before queued work starts, CheckAlive, is not exercised here.)
TEST_F(MapServerTest, ExpiredDeadlinesFailAtOnce) {
  auto stub = Stub();
  v1::QueryNearestRequest req;
  req.set_map("city");
  req.set_k(1);
  req.mutable_position();
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() - std::chrono::seconds(1));
  v1::QueryNearestResponse resp;
  EXPECT_EQ(stub->QueryNearest(&ctx, req, &resp).error_code(), grpc::StatusCode::DEADLINE_EXCEEDED);
}

TEST_F(MapServerTest, OversizedMessagesAreResourceExhausted) {
  auto stub = Stub();
  v1::QueryNearestRequest req;
  req.set_map(std::string(5 << 20, 'x'));  // over the 4 MiB default
  req.set_k(1);
  grpc::ClientContext ctx;
  v1::QueryNearestResponse resp;
  EXPECT_EQ(stub->QueryNearest(&ctx, req, &resp).error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
}

// grpc.health.v1 and server reflection, spoken with a generic stub (no generated code needed).
TEST_F(MapServerTest, HealthCheckingAndReflection) {
  auto channel = grpc::CreateChannel(address_, grpc::InsecureChannelCredentials());
  grpc::GenericStub generic(channel);
  {
    std::string reply;
    const grpc::Status status = ::spheremap::testing::HealthCheck(channel, &reply);
    ASSERT_TRUE(status.ok()) << status.error_message();
    EXPECT_EQ(reply, std::string("\x08\x01", 2));  // status: SERVING
  }
  {
    // ServerReflectionRequest{list_services: ""} = field 7, length 0.
    grpc::ClientContext ctx;
    grpc::CompletionQueue cq;
    auto call = generic.PrepareCall(&ctx, "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", &cq);
    void* tag;
    bool ok;
    call->StartCall(reinterpret_cast<void*>(1));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    grpc::Slice req_slice(std::string("\x3a\x00", 2));
    grpc::ByteBuffer req(&req_slice, 1);
    call->Write(req, reinterpret_cast<void*>(2));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    grpc::ByteBuffer resp;
    call->Read(&resp, reinterpret_cast<void*>(3));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    std::vector<grpc::Slice> slices;
    ASSERT_TRUE(resp.Dump(&slices).ok());
    std::string bytes;
    for (auto& s : slices) bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
    EXPECT_NE(bytes.find("spheremap.v1.MapService"), std::string::npos);
    call->WritesDone(reinterpret_cast<void*>(4));
    cq.Next(&tag, &ok);
    grpc::Status st;
    call->Finish(&st, reinterpret_cast<void*>(5));
    while (cq.Next(&tag, &ok) && tag != reinterpret_cast<void*>(5)) {
    }
    cq.Shutdown();
    while (cq.Next(&tag, &ok)) {
    }
  }
}

TEST_F(MapServerTest, RequestsAreLogged) {
  auto c = Client("city");
  ASSERT_OK(c->GetMapInfo().status());
  ASSERT_OK_AND_ASSIGN(auto near, c->QueryNearest({0, 0, 0}, 3));
  // What the reply weighs, as the client received it.
  v1::QueryNearestResponse reply;
  for (const auto& n : near) {
    v1::Neighbor* out = reply.add_neighbors();
    proto::ToProto(n.header, out->mutable_header());
    out->set_distance(n.distance);
  }
  bool info = false, nearest = false;
  for (const auto& r : Log()) {
    if (r.method == "GetMapInfo" && r.map == "city" && r.code == 0) {
      info = true;
      EXPECT_GE(r.duration_ms, 0);
      EXPECT_FALSE(r.peer.empty());
      EXPECT_GT(r.bytes_out, 0);  // unary replies are counted too
    }
    if (r.method == "QueryNearest" && r.map == "city" && r.code == 0 &&
        r.bytes_out == static_cast<int64_t>(reply.ByteSizeLong())) {
      nearest = true;
    }
  }
  EXPECT_TRUE(info);
  EXPECT_TRUE(nearest) << "a QueryNearest logged with its reply's " << reply.ByteSizeLong() << " bytes";
}

// Graceful shutdown: a server with an open stream drains and closes its maps cleanly.
TEST(MapServerShutdown, DrainsStreamsAndClosesMaps) {
  testing::TempDir dir;
  fs::create_directories(dir.path() / "maps");
  BuildCity(dir.path() / "maps" / "m.db");
  ServerOptions o;
  o.maps_dir = dir.path() / "maps";
  o.listen = "127.0.0.1:0";
  ASSERT_OK_AND_ASSIGN(auto server, MapServer::Start(o));
  client::ClientOptions co;
  co.address = "127.0.0.1:" + std::to_string(server->port());
  co.map = "m";
  auto c = *client::MapClient::Connect(co);
  ASSERT_OK_AND_ASSIGN(auto streamer, client::SphereStreamer::Start(*c, {}));
  streamer->UpdatePose({0, 0, 0}, {0, 0, 0});
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto t0 = std::chrono::steady_clock::now();
  server->Shutdown(std::chrono::seconds(5));
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 2.0);  // drained, not timed out
  for (int i = 0; i < 100 && streamer->status().ok(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_FALSE(streamer->status().ok());  // the stream ended
  // The map file is closed and consistent: it opens and reads.
  mapstore::Options ro;
  ro.create_if_missing = false;
  ASSERT_OK_AND_ASSIGN(auto store, mapstore::MapStore::Open(ro, dir.path() / "maps" / "m.db"));
  ASSERT_OK_AND_ASSIGN(MapInfo info, store->GetMapInfo());
  EXPECT_EQ(info.sphere_count, kSpheres);
}

TEST_F(MapServerTest, RelocaliseRanksPlacesOnceTheMapIsTrainedAndRejectsBadRequests) {
  auto c = Client("city");
  // A query: the view of sphere 10 from its centre at yaw 0 and 60 degrees (one of its indexed views).
  const fs::path png = dir_->path() / "query.png";
  {
    mapstore::Options ro;
    ro.read_only = true;
    auto store = *mapstore::MapStore::Open(ro, dir_->path() / "maps" / "city.db");
    auto src = *localizer::places::SphereViewSource(*store, 10, 256);
    localizer::places::ViewDirection d;
    d.hfov_deg = 60;
    ASSERT_OK(SaveRgbPng(png, localizer::places::RenderSphereView(src, d)));
  }
  std::ifstream in(png, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_THAT(c->RankPlaces(bytes, 5).status(), StatusIs(StatusCode::kFailedPrecondition, "train-places"));
  {
    // Training while the server serves the map (another connection to the file).
    auto store = *mapstore::MapStore::Open(mapstore::Options(), dir_->path() / "maps" / "city.db");
    localizer::places::TrainPlacesOptions o;
    o.train.epochs = 2;
    o.train.views_per_class = 8;
    o.train.net.base_channels = 4;
    o.train.net.embedding = 16;
    o.source_width = 256;
    o.offsets.clear();
    ASSERT_OK(localizer::places::TrainPlaces(*store, o));
  }
  ASSERT_OK_AND_ASSIGN(auto cands, c->RankPlaces(bytes, 5));
  ASSERT_EQ(cands.size(), 5u);
  EXPECT_EQ(cands[0].sphere, 10);
  EXPECT_NEAR(cands[0].score, 1.0, 1e-3);
  for (size_t i = 1; i < cands.size(); ++i) EXPECT_LE(cands[i].score, cands[i - 1].score);
  // With the image's camera (a 60-degree pinhole, the index's signature field of view): ranked by
  // appearance signatures; a camera that is not the image's is refused.
  const double f60 = 32 / std::tan(30 * M_PI / 180);
  const CameraModel pin = CameraModel::Pinhole(64, 48, f60, f60, 32, 24);
  ASSERT_OK_AND_ASSIGN(auto by_sig, c->RankPlaces(bytes, 5, nullptr, 0, &pin));
  ASSERT_EQ(by_sig.size(), 5u);
  EXPECT_EQ(by_sig[0].sphere, 10);
  EXPECT_TRUE(by_sig[0].by_signature);
  EXPECT_NEAR(by_sig[0].score, 1.0, 1e-2);
  // The sphere's own view matches best from its centre: viewpoint zero (sent as a field).
  EXPECT_LT(by_sig[0].viewpoint.norm(), 1e-6);
  for (const auto& cand : by_sig) EXPECT_TRUE(cand.viewpoint.allFinite());
  EXPECT_FALSE(cands[0].by_signature);
  const CameraModel other = CameraModel::Pinhole(640, 480, 500, 500, 320, 240);
  EXPECT_THAT(c->RankPlaces(bytes, 5, nullptr, 0, &other).status(), StatusIs(StatusCode::kInvalidArgument, "image's size"));
  // A prior far from every sphere leaves nothing to rank.
  const Eigen::Vector3d far(5000, 5000, 0);
  ASSERT_OK_AND_ASSIGN(auto none, c->RankPlaces(bytes, 5, &far, 10));
  EXPECT_TRUE(none.empty());
  EXPECT_THAT(c->RankPlaces("not an image", 5).status(), StatusIs(StatusCode::kInvalidArgument, "decode"));
  EXPECT_THAT(c->RankPlaces(bytes, 500).status(), StatusIs(StatusCode::kInvalidArgument, "k must be"));
  EXPECT_THAT(Client("nosuchmap")->RankPlaces(bytes, 5).status(), StatusIs(StatusCode::kNotFound, "nosuchmap"));
  // A request with neither image nor descriptor, and a descriptor of the wrong length.
  v1::RankPlacesRequest req;
  req.set_map("city");
  v1::RankPlacesResponse resp;
  grpc::ClientContext ctx1;
  EXPECT_EQ(Stub()->RankPlaces(&ctx1, req, &resp).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  req.mutable_place_descriptor()->set_group(cands[0].group);
  req.mutable_place_descriptor()->add_values(1.0f);
  grpc::ClientContext ctx2;
  EXPECT_EQ(Stub()->RankPlaces(&ctx2, req, &resp).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  // The deprecated name of RankPlaces answers the same request the same way.
  v1::RankPlacesRequest by_image;
  by_image.set_map("city");
  by_image.set_image(bytes);
  by_image.set_k(5);
  v1::RankPlacesResponse new_name, old_name;
  grpc::ClientContext ctx3, ctx4;
  ASSERT_TRUE(Stub()->RankPlaces(&ctx3, by_image, &new_name).ok());
  ASSERT_TRUE(Stub()->Relocalise(&ctx4, by_image, &old_name).ok());
  EXPECT_GT(new_name.candidates_size(), 0);
  EXPECT_EQ(new_name.SerializeAsString(), old_name.SerializeAsString());
  // The server keeps serving.
  EXPECT_OK(c->GetMapInfo());
}

}  // namespace
}  // namespace spheremap::server
