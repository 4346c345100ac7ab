// The inspector's HTTP API against a real spheremapd (in-process, tokens on) over loopback HTTP:
// every route's answer checked against the map, and every bad request's status: bad boxes,
// unknown ids and maps, missing and wrong tokens, other methods, the page not built.

#include <fstream>
#include <thread>

#include <nlohmann/json.hpp>

#include "client/map_client.h"
#include "client/sphere_streamer.h"
#include "core/image_io.h"
#include "mapstore/cloud.h"
#include "mapstore/codec.h"
#include "mapstore/map_store.h"
#include "map_files.h"
#include "synthetic_street.h"
#include "matchers.h"
#include "server/auth.h"
#include "server/map_server.h"
#include "web/inspector.h"
#include "../src/api.h"

// After Eigen (glibc's <resolv.h> defines `_res`, a parameter name of Eigen's).
#include <httplib.h>

namespace spheremap::web {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr int kSpheres = 12;

// 12 spheres of 128x64 every 4 m along the synthetic route (tiles of 20 m: several tiles), with
// RGB, odometry edges and one loop closure; `earth`: anchored to a WGS84 origin.
void BuildMap(const fs::path& path, bool earth) {
  testing::SyntheticStreet street;
  street.spheres = kSpheres;
  street.width = 128;
  street.spacing_m = 4;
  street.salient_points = 1000;
  street.rgb = true;
  street.loop_closure = true;
  ASSERT_OK(testing::WriteSyntheticStreet(path, street));
  if (earth) {
    auto store = *mapstore::MapStore::Open(mapstore::Options(), path);
    ASSERT_OK(store->UpdateMapInfo("earth", true, 48.8566, 2.3522, 35.0));
  }
}

class InspectorApiTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    fs::create_directories(dir_->path() / "maps");
    BuildMap(dir_->path() / "maps" / "city.db", false);
    BuildMap(dir_->path() / "maps" / "earth.db", true);
    std::ofstream file(dir_->path() / "tokens");
    auto add = [&](const char* scopes, std::vector<std::string> maps, std::string* out) {
      auto t = server::CreateToken(*server::ParseScopes(scopes), maps);
      ASSERT_TRUE(t.ok()) << t.status();
      *out = t->token;
      file << t->entry << "\n";
    };
    add("read", {"city"}, &read_city_);
    add("localize", {"city"}, &localize_city_);
    add("read", {"*"}, &read_all_);
    file.close();
    server::ServerOptions so;
    so.maps_dir = dir_->path() / "maps";
    so.listen = "127.0.0.1:0";
    so.worker_threads = 2;
    so.tokens_file = dir_->path() / "tokens";
    auto s = server::MapServer::Start(so);
    ASSERT_TRUE(s.ok()) << s.status();
    grpc_ = s->release();
    InspectorOptions io;
    io.listen = "127.0.0.1:0";
    io.backend.address = "127.0.0.1:" + std::to_string(grpc_->port());
    io.max_graph_spheres = 8;  // the city's 12 spheres in one box are over it
    io.web_root = dir_->path() / "page";  // not built: / is 503
    auto w = InspectorServer::Start(io);
    ASSERT_TRUE(w.ok()) << w.status();
    web_ = w->release();
  }
  static void TearDownTestSuite() {
    delete web_;
    delete grpc_;
    delete dir_;
  }

  struct Reply {
    int status = 0;
    std::string body;
    std::string content_type;
    httplib::Headers headers;
    json Json() const { return json::parse(body); }
  };
  static Reply Get(const std::string& path, const std::string& token) {
    httplib::Client c("127.0.0.1", web_->port());
    c.set_read_timeout(30);
    httplib::Headers h;
    if (!token.empty()) h.emplace("Authorization", "Bearer " + token);
    auto r = c.Get(path.c_str(), h);
    Reply out;
    if (!r) return out;
    out.status = r->status;
    out.body = r->body;
    out.content_type = r->get_header_value("Content-Type");
    out.headers = r->headers;
    return out;
  }
  static mapstore::MapStore& Local() {
    static std::unique_ptr<mapstore::MapStore> local = testing::OpenReadOnlyMap(dir_->path() / "maps" / "city.db");
    return *local;
  }

  static testing::TempDir* dir_;
  static server::MapServer* grpc_;
  static InspectorServer* web_;
  static std::string read_city_, localize_city_, read_all_;
};
testing::TempDir* InspectorApiTest::dir_ = nullptr;
server::MapServer* InspectorApiTest::grpc_ = nullptr;
InspectorServer* InspectorApiTest::web_ = nullptr;
std::string InspectorApiTest::read_city_, InspectorApiTest::localize_city_, InspectorApiTest::read_all_;

TEST_F(InspectorApiTest, MissingOrWrongTokensAreRefusedWithTheServersCode) {
  Reply none = Get("/api/maps/city", "");
  EXPECT_EQ(none.status, 401) << none.body;
  EXPECT_EQ(none.Json()["code"], "UNAUTHENTICATED");
  EXPECT_EQ(Get("/api/maps/city/graph?box=0,0,10,10", "garbage").status, 401);
  // A token of another map, and one without the read scope.
  EXPECT_EQ(Get("/api/maps/earth", read_city_).status, 403);
  EXPECT_EQ(Get("/api/maps/city/tiles", localize_city_).status, 403);
  // ListMaps shows only what the token may read.
  Reply maps = Get("/api/maps", read_city_);
  ASSERT_EQ(maps.status, 200) << maps.body;
  ASSERT_EQ(maps.Json()["maps"].size(), 1u);
  EXPECT_EQ(maps.Json()["maps"][0]["name"], "city");
  EXPECT_EQ(Get("/api/maps", read_all_).Json()["maps"].size(), 2u);
}

TEST_F(InspectorApiTest, MapInfoTilesAndOverviewAgreeWithTheStore) {
  const MapInfo info = *Local().GetMapInfo();
  Reply r = Get("/api/maps/city", read_city_);
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(r.content_type, "application/json");
  const json j = r.Json();
  EXPECT_EQ(j["spheres"], kSpheres);
  EXPECT_EQ(j["edges"], kSpheres);
  EXPECT_EQ(j["tile_size"], 20.0);
  EXPECT_EQ(j["revision"], info.revision);
  EXPECT_NEAR(j["bounds"]["min"][0].get<double>(), info.bounds.min.x(), 1e-3);
  EXPECT_TRUE(j["origin"].is_null());

  Reply t = Get("/api/maps/city/tiles", read_city_);
  ASSERT_EQ(t.status, 200) << t.body;
  const auto tiles = *Local().TilesInBox(Box3());
  const json tj = t.Json();
  ASSERT_EQ(tj["tiles"].size(), tiles.size());
  EXPECT_GE(tiles.size(), 2u);
  int64_t sum = 0;
  for (const auto& tile : tj["tiles"]) sum += tile["spheres"].get<int64_t>();
  EXPECT_EQ(sum, kSpheres);
  EXPECT_EQ(tj["tiles"][0]["content_hash"].get<std::string>().size(), 16u);

  Reply o = Get("/api/maps/city/overview", read_city_);
  ASSERT_EQ(o.status, 200) << o.body;
  EXPECT_EQ(o.Json()["spheres"], kSpheres);
  int64_t cells = 0;
  const json oj = o.Json();
  for (const auto& c : oj["cells"]) cells += c[2].get<int64_t>();
  EXPECT_EQ(cells, kSpheres);
  // A box away from the map: nothing in it.
  EXPECT_EQ(Get("/api/maps/city/overview?box=5000,5000,6000,6000", read_city_).Json()["spheres"], 0);
}

TEST_F(InspectorApiTest, GraphByBoxHasEverySphereAndEdgeKindAndRefusesBadBoxes) {
  const MapInfo info = *Local().GetMapInfo();
  // Two halves (the whole map is over this inspector's limit of 8): together every sphere.
  const double xmid = (info.bounds.min.x() + info.bounds.max.x()) / 2;
  auto box = [&](double x0, double x1) {
    return "/api/maps/city/graph?box=" + std::to_string(x0) + "," + std::to_string(info.bounds.min.y() - 1) + "," +
           std::to_string(x1) + "," + std::to_string(info.bounds.max.y() + 1);
  };
  Reply a = Get(box(info.bounds.min.x() - 1, xmid), read_city_);
  Reply b = Get(box(xmid, info.bounds.max.x() + 1), read_city_);
  ASSERT_EQ(a.status, 200) << a.body;
  ASSERT_EQ(b.status, 200) << b.body;
  std::set<int64_t> ids, edges;
  bool loop = false;
  for (const Reply* r : {&a, &b}) {
    const json j = r->Json();
    for (const auto& n : j["nodes"]) {
      ids.insert(n[0].get<int64_t>());
      const SphereHeader h = *Local().GetSphereHeader(n[0].get<int64_t>());
      EXPECT_NEAR(n[1].get<double>(), h.pose.translation.x(), 1e-4);
      EXPECT_NEAR(n[2].get<double>(), h.pose.translation.y(), 1e-4);
    }
    for (const auto& e : j["edges"]) {
      edges.insert(e[0].get<int64_t>());
      loop = loop || e[3].get<int>() == 2;
    }
  }
  EXPECT_EQ(ids.size(), size_t(kSpheres));
  EXPECT_EQ(edges.size(), size_t(kSpheres));  // 11 odometry + 1 loop closure, each once
  EXPECT_TRUE(loop);
  // Over the limit: 413 saying what to do.
  Reply all = Get(box(info.bounds.min.x() - 1, info.bounds.max.x() + 1), read_city_);
  EXPECT_EQ(all.status, 413) << all.body;
  EXPECT_NE(all.Json()["error"].get<std::string>().find("smaller box"), std::string::npos);
  // Bad boxes.
  for (const char* bad : {"", "?box=1,2,3", "?box=1,2,3,4,5", "?box=3,0,1,4", "?box=0,0,0,4", "?box=a,b,c,d",
                          "?box=nan,0,1,1", "?box=0,0,1e12,1", "?box=0,0,1,1x"}) {
    SCOPED_TRACE(bad);
    Reply r = Get(std::string("/api/maps/city/graph") + bad, read_city_);
    EXPECT_EQ(r.status, 400) << r.body;
    EXPECT_EQ(r.Json()["code"], "INVALID_ARGUMENT");
  }
  // Over spheremapd's box area limit (4 km^2): its INVALID_ARGUMENT passed on.
  EXPECT_EQ(Get("/api/maps/city/graph?box=0,0,10000,10000", read_city_).status, 400);
}

TEST_F(InspectorApiTest, SphereHeaderAndChannelImages) {
  const SphereHeader h = *Local().GetSphereHeader(3);
  Reply r = Get("/api/maps/city/spheres/3", read_city_);
  ASSERT_EQ(r.status, 200) << r.body;
  const json j = r.Json();
  EXPECT_EQ(j["id"], 3);
  EXPECT_NEAR(j["position"][0].get<double>(), h.pose.translation.x(), 1e-4);
  EXPECT_NEAR(j["rotation"][3].get<double>(), h.pose.rotation.w(), 1e-8);
  EXPECT_EQ(j["blobs"].size(), h.blobs.size());
  int64_t total = 0;
  for (const auto& b : h.blobs) total += b.bytes;
  EXPECT_EQ(j["blob_bytes"], total);
  EXPECT_EQ(j["camera"]["width"], 128);
  for (const char* channel : {"rgb", "intensity", "depth", "saliency"}) {
    SCOPED_TRACE(channel);
    Reply png = Get(std::string("/api/maps/city/spheres/3/") + channel + ".png", read_city_);
    ASSERT_EQ(png.status, 200) << png.body;
    EXPECT_EQ(png.content_type, "image/png");
    ASSERT_OK_AND_ASSIGN(ImageU8 img, DecodeRgb(png.body));
    EXPECT_EQ(img.width, 128);
    EXPECT_EQ(img.height, 64);
    // Not a blank picture.
    int distinct = 0;
    std::set<int> seen;
    for (size_t i = 0; i < img.pixels(); i += 7) seen.insert(img.data[i * img.channels] * 65536 + img.data[i * img.channels + 1] * 256 + img.data[i * img.channels + 2]);
    distinct = static_cast<int>(seen.size());
    EXPECT_GT(distinct, 10);
  }
  Reply depth = Get("/api/maps/city/spheres/3/depth.png?level=1", read_city_);
  ASSERT_EQ(depth.status, 200);
  EXPECT_EQ(depth.headers.find("X-Image-Size")->second, "64x32");
  EXPECT_NE(depth.headers.count("X-Depth-Range"), 0u);
  // Unknown ids, channels, levels and malformed ids.
  EXPECT_EQ(Get("/api/maps/city/spheres/999", read_city_).status, 404);
  EXPECT_EQ(Get("/api/maps/city/spheres/999/rgb.png", read_city_).status, 404);
  EXPECT_EQ(Get("/api/maps/city/spheres/3/thermal.png", read_city_).status, 404);
  EXPECT_EQ(Get("/api/maps/city/spheres/3/depth.png?level=9", read_city_).status, 404);
  EXPECT_EQ(Get("/api/maps/city/spheres/3/depth.png?level=x", read_city_).status, 400);
  EXPECT_EQ(Get("/api/maps/city/spheres/abc", read_city_).status, 400);
  EXPECT_EQ(Get("/api/maps/city/spheres/-4", read_city_).status, 400);
  EXPECT_EQ(Get("/api/maps/city/spheres/99999999999999999999999", read_city_).status, 400);
  EXPECT_EQ(Get("/api/maps/nowhere/spheres/3", read_all_).status, 404);
}

TEST_F(InspectorApiTest, TileCloudIsDracoOfTheTilesPoints) {
  const auto tiles = *Local().TilesInBox(Box3());
  const TileKey key = tiles.front().key;
  const std::string path =
      "/api/maps/city/tiles/" + std::to_string(key.tx) + "/" + std::to_string(key.ty) + "/cloud.drc?stride=4";
  Reply r = Get(path, read_city_);
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(r.content_type, "application/octet-stream");
  ASSERT_OK_AND_ASSIGN(mapstore::PointCloud cloud, mapstore::DecodeDraco(r.body));
  EXPECT_GT(cloud.points.size(), 100u);
  EXPECT_EQ(std::to_string(cloud.points.size()), r.headers.find("X-Points")->second);
  EXPECT_EQ(Get("/api/maps/city/tiles/9999/9999/cloud.drc", read_city_).status, 404);
  EXPECT_EQ(Get("/api/maps/city/tiles/x/0/cloud.drc", read_city_).status, 400);
  EXPECT_EQ(Get(path + "&stride=0", read_city_).status, 400);
}

TEST_F(InspectorApiTest, ChangesFeedAndGraticule) {
  const MapInfo info = *Local().GetMapInfo();
  Reply all = Get("/api/maps/city/changes?since=0", read_city_);
  ASSERT_EQ(all.status, 200) << all.body;
  EXPECT_EQ(all.Json()["revision"], info.revision);
  EXPECT_EQ(all.Json()["tiles"].size(), Local().TilesInBox(Box3())->size());
  Reply none = Get("/api/maps/city/changes?since=" + std::to_string(info.revision), read_city_);
  EXPECT_EQ(none.Json()["tiles"].size(), 0u);
  EXPECT_EQ(Get("/api/maps/city/changes?since=-1", read_city_).status, 400);
  // WGS84 lines on the georeferenced map; a map without an origin has none (409).
  Reply g = Get("/api/maps/earth/graticule?box=-100,-100,100,100", read_all_);
  ASSERT_EQ(g.status, 200) << g.body;
  EXPECT_GE(g.Json()["lat"].size(), 2u);
  EXPECT_GE(g.Json()["lon"].size(), 2u);
  const json gj = g.Json();
  for (const auto& line : gj["lat"]) {
    EXPECT_GT(line["deg"].get<double>(), 48.85);
    EXPECT_LT(line["deg"].get<double>(), 48.86);
  }
  EXPECT_EQ(Get("/api/maps/city/graticule?box=-100,-100,100,100", read_city_).status, 409);
}

TEST_F(InspectorApiTest, VehiclesAreTheMapsStreams) {
  Reply none = Get("/api/maps/city/vehicles", read_city_);
  ASSERT_EQ(none.status, 200) << none.body;
  EXPECT_EQ(none.Json()["vehicles"].size(), 0u);
  client::ClientOptions co;
  co.address = "127.0.0.1:" + std::to_string(grpc_->port());
  co.map = "city";
  co.token = localize_city_;
  auto c = *client::MapClient::Connect(co);
  auto streamer = *client::SphereStreamer::Start(*c, {});
  const Eigen::Vector3d p = Local().GetSphereHeader(4)->pose.translation;
  streamer->UpdatePose(p, Eigen::Vector3d(6, 8, 0));
  ASSERT_TRUE(streamer->WaitUntilReady(p, 3.0, 20)) << streamer->status();
  Reply one = Get("/api/maps/city/vehicles", read_city_);
  ASSERT_EQ(one.status, 200) << one.body;
  ASSERT_EQ(one.Json()["vehicles"].size(), 1u);
  const json v = one.Json()["vehicles"][0];
  EXPECT_NEAR(v["position"][0].get<double>(), p.x(), 1e-3);
  EXPECT_NEAR(v["speed"].get<double>(), 10.0, 1e-6);
  EXPECT_GT(v["bytes_sent"].get<int64_t>(), 1000);
  EXPECT_FALSE(v["token_id"].get<std::string>().empty());
}

// --server A,B: the vehicles of every replica, each named; a replica gone is listed as unreachable
// while the other answers.
TEST_F(InspectorApiTest, VehiclesOfEveryReplicaOfAList) {
  server::ServerOptions so;
  so.maps_dir = dir_->path() / "maps";
  so.listen = "127.0.0.1:0";
  so.worker_threads = 2;
  so.tokens_file = dir_->path() / "tokens";
  ASSERT_OK_AND_ASSIGN(auto second, server::MapServer::Start(so));
  const std::string a = "127.0.0.1:" + std::to_string(grpc_->port());
  const std::string b = "127.0.0.1:" + std::to_string(second->port());
  InspectorOptions io;
  io.listen = "127.0.0.1:0";
  io.backend.address = a + "," + b;
  ASSERT_OK_AND_ASSIGN(auto web, InspectorServer::Start(io));
  auto get = [&](const std::string& path) {
    httplib::Client c("127.0.0.1", web->port());
    auto r = c.Get(path.c_str(), {{"Authorization", "Bearer " + read_city_}});
    return r ? std::make_pair(r->status, r->body) : std::make_pair(0, std::string());
  };
  std::vector<std::unique_ptr<client::MapClient>> clients;
  std::vector<std::unique_ptr<client::SphereStreamer>> streamers;
  const Eigen::Vector3d p = Local().GetSphereHeader(6)->pose.translation;
  for (const std::string& address : {a, b}) {
    client::ClientOptions co;
    co.address = address;
    co.map = "city";
    co.token = localize_city_;
    clients.push_back(*client::MapClient::Connect(co));
    streamers.push_back(*client::SphereStreamer::Start(*clients.back(), {}));
    streamers.back()->UpdatePose(p, Eigen::Vector3d(1, 0, 0));
    ASSERT_TRUE(streamers.back()->WaitUntilReady(p, 3.0, 20)) << streamers.back()->status();
  }
  auto [status, body] = get("/api/maps/city/vehicles");
  ASSERT_EQ(status, 200) << body;
  json j = json::parse(body);
  ASSERT_EQ(j["vehicles"].size(), 2u) << body;
  EXPECT_EQ(j["replicas"], 2);
  std::set<std::string> replicas;
  for (const auto& v : j["vehicles"]) replicas.insert(v["replica"].get<std::string>());
  EXPECT_EQ(replicas, (std::set<std::string>{a, b}));
  // The second replica goes away: its vehicle is gone with it, the first still answers.
  streamers.back().reset();
  second.reset();
  std::tie(status, body) = get("/api/maps/city/vehicles");
  ASSERT_EQ(status, 200) << body;
  j = json::parse(body);
  ASSERT_EQ(j["vehicles"].size(), 1u) << body;
  EXPECT_EQ(j["vehicles"][0]["replica"], a);
  ASSERT_EQ(j["unreachable"].size(), 1u);
  EXPECT_EQ(j["unreachable"][0], b);
  // A token refused is an error, not "unreachable".
  httplib::Client c("127.0.0.1", web->port());
  auto none = c.Get("/api/maps/city/vehicles");
  ASSERT_TRUE(none);
  EXPECT_EQ(none->status, 401);
}

TEST_F(InspectorApiTest, OnlyGetIsServedAndThePageSaysHowToBuildIt) {
  httplib::Client c("127.0.0.1", web_->port());
  auto post = c.Post("/api/maps/city", "{}", "application/json");
  ASSERT_TRUE(post);
  EXPECT_EQ(post->status, 405);
  auto del = c.Delete("/api/maps/city");
  ASSERT_TRUE(del);
  EXPECT_EQ(del->status, 405);
  Reply page = Get("/", "");
  EXPECT_EQ(page.status, 503);
  EXPECT_NE(page.body.find("not built"), std::string::npos);
  Reply route = Get("/api/nothing", read_city_);
  EXPECT_EQ(route.status, 404);
  Reply sec = Get("/api/maps", read_city_);
  EXPECT_NE(sec.headers.find("Content-Security-Policy")->second.find("default-src 'self'"), std::string::npos);
  EXPECT_EQ(sec.headers.find("Cache-Control")->second, "no-store");
}

TEST(InspectorStart, BadOptionsAreClearErrors) {
  InspectorOptions o;
  o.listen = "nonsense";
  EXPECT_THAT(InspectorServer::Start(o).status(), testing::StatusIs(absl::StatusCode::kInvalidArgument, "HOST:PORT"));
  o.listen = "127.0.0.1:99999";
  EXPECT_THAT(InspectorServer::Start(o).status(), testing::StatusIs(absl::StatusCode::kInvalidArgument, "0..65535"));
  o.listen = "127.0.0.1:0";
  o.tls_cert_file = "/nonexistent.pem";
  EXPECT_THAT(InspectorServer::Start(o).status(), testing::StatusIs(absl::StatusCode::kInvalidArgument, "key"));
}

}  // namespace
}  // namespace spheremap::web
