// Several spheremapd on one PostgreSQL database (issue 24, "replicas that stay coherent"): two
// MapServers in-process over a throwaway cluster, every call through the client library. A map
// served by both answers both the same; a sphere ingested through one is served by the other at
// once with its revision; a map created or deleted through one appears on or leaves the other
// without a reload (the database's notifications); a map's errors do not name the database.
// Needs Debian's postgresql-15 and postgresql-15-postgis-3: without them the tests fail, never skip.

#include <chrono>
#include <thread>

#include "client/map_client.h"
#include "mapstore/codec.h"
#include "mapstore/map_copy.h"
#include "mapstore/map_store.h"
#include "matchers.h"
#include "server/map_server.h"
#include "support/pg_cluster.h"

namespace spheremap::server {
namespace {

using Clock = std::chrono::steady_clock;

SphereHeader Header(const Eigen::Vector3d& p) {
  SphereHeader h;
  h.pose.translation = p;
  h.camera = CameraModel::Equirectangular(64, 32);
  h.provenance = "replicas_test";
  return h;
}

std::vector<mapstore::EncodedBlob> Blobs(uint8_t seed) {
  ImageU8 img(64, 32, 1);
  for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = uint8_t(i * 5 + seed);
  ImageF d(64, 32, 1, 4.0f);
  return {{Channel::kIntensity, 0, *mapstore::EncodeImage(img)}, {Channel::kDepth, 0, *mapstore::EncodeDepth(d)}};
}

// A map of `n` spheres 3 m apart along x, in memory.
std::unique_ptr<mapstore::MapStore> Route(int n, double y = 0) {
  auto store = *mapstore::MapStore::Open(mapstore::Options(), mapstore::kInMemoryPath);
  mapstore::WriteBatch b;
  for (int i = 0; i < n; ++i) b.PutSphere(Header({3.0 * i, y, 0}), Blobs(uint8_t(i)));
  EXPECT_TRUE(store->Write(b).ok());
  return store;
}

class ReplicasTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    auto started = support::PgCluster::Start();
    ASSERT_TRUE(started.ok()) << started.status();
    cluster_ = std::move(*started).release();
    ASSERT_TRUE(cluster_->Psql("CREATE DATABASE maps").ok());
    {
      auto city = *mapstore::MapStore::Open(mapstore::Options(), cluster_->url("maps") + "?map=city");
      ASSERT_TRUE(mapstore::CopyMap(*Route(12), *city).ok());
    }
    for (MapServer*& s : servers_) {
      ServerOptions o;
      o.database_url = cluster_->url("maps");
      o.listen = "127.0.0.1:0";
      o.worker_threads = 2;
      auto started_server = MapServer::Start(o);
      ASSERT_TRUE(started_server.ok()) << started_server.status();
      s = started_server->release();
    }
  }
  static void TearDownTestSuite() {
    for (MapServer*& s : servers_) {
      delete s;
      s = nullptr;
    }
    delete cluster_;
  }
  void SetUp() override { ASSERT_NE(servers_[1], nullptr); }

  static std::unique_ptr<client::MapClient> Client(int server, const std::string& map) {
    client::ClientOptions o;
    o.address = "127.0.0.1:" + std::to_string(servers_[server]->port());
    o.map = map;
    return *client::MapClient::Connect(o);
  }
  static bool Lists(int server, const std::string& map) {
    auto maps = Client(server, "city")->ListMaps();
    if (!maps.ok()) return false;
    for (const auto& m : *maps) {
      if (m.name == map && m.available) return true;
    }
    return false;
  }
  // Milliseconds until `done()` holds (polled every 5 ms), or -1 after 5 s.
  template <typename F>
  static double MsUntil(F done) {
    const auto t0 = Clock::now();
    while (Clock::now() - t0 < std::chrono::seconds(5)) {
      if (done()) return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return -1;
  }

  static support::PgCluster* cluster_;
  static MapServer* servers_[2];
};
support::PgCluster* ReplicasTest::cluster_ = nullptr;
MapServer* ReplicasTest::servers_[2] = {nullptr, nullptr};

TEST_F(ReplicasTest, BothServeTheMapAlike) {
  ASSERT_OK_AND_ASSIGN(auto a, Client(0, "city")->QueryNearest({10, 0.5, 0}, 3));
  ASSERT_OK_AND_ASSIGN(auto b, Client(1, "city")->QueryNearest({10, 0.5, 0}, 3));
  ASSERT_EQ(a.size(), 3u);
  ASSERT_EQ(b.size(), 3u);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(a[i].header.id, b[i].header.id);
    EXPECT_EQ(a[i].distance, b[i].distance);
  }
  EXPECT_EQ(a[0].header.pose.translation, Eigen::Vector3d(9, 0, 0));
  ASSERT_OK_AND_ASSIGN(auto sphere, Client(1, "city")->GetSphere(a[0].header.id));
  ASSERT_EQ(sphere.blobs.size(), 2u);
  ASSERT_OK_AND_ASSIGN(auto ia, Client(0, "city")->GetMapInfo());
  ASSERT_OK_AND_ASSIGN(auto ib, Client(1, "city")->GetMapInfo());
  EXPECT_EQ(ia.uuid, ib.uuid);
  EXPECT_EQ(ia.revision, ib.revision);
}

TEST_F(ReplicasTest, ASphereIngestedThroughOneIsServedByTheOtherAtOnce) {
  auto extra = *mapstore::MapStore::Open(mapstore::Options(), mapstore::kInMemoryPath);
  {
    SphereHeader h = Header({0, 40, 0});
    h.id = 100;  // ingest keeps ids: one the map does not hold
    mapstore::WriteBatch b;
    b.PutSphere(h, Blobs(100));
    ASSERT_OK(extra->Write(b).status());
  }
  ASSERT_OK_AND_ASSIGN(auto before, Client(1, "city")->GetMapInfo());
  ASSERT_OK_AND_ASSIGN(client::IngestReport report, Client(0, "city")->Ingest(*extra));
  EXPECT_GT(report.revision, before.revision);
  // No wait: the other server reads the same database.
  ASSERT_OK_AND_ASSIGN(auto near, Client(1, "city")->QueryNearest({0, 40, 0}, 1));
  ASSERT_EQ(near.size(), 1u);
  EXPECT_EQ(near[0].header.pose.translation, Eigen::Vector3d(0, 40, 0));
  EXPECT_EQ(near[0].header.revision, report.revision);
  ASSERT_OK_AND_ASSIGN(auto changes, Client(1, "city")->GetChanges(before.revision));
  EXPECT_EQ(changes.revision, report.revision);
  EXPECT_FALSE(changes.tiles.empty());
}

TEST_F(ReplicasTest, AMapCreatedOrDeletedThroughOneAppearsOnOrLeavesTheOther) {
  ASSERT_FALSE(Lists(1, "fresh"));
  auto fresh = Route(3, -20);
  ASSERT_OK(Client(0, "fresh")->Ingest(*fresh).status());
  const double appeared_ms = MsUntil([] { return Lists(1, "fresh"); });
  EXPECT_GE(appeared_ms, 0) << "the other server never listed the new map";
  EXPECT_LT(appeared_ms, 1000);
  ASSERT_OK_AND_ASSIGN(auto near, Client(1, "fresh")->QueryNearest({3, -20, 0}, 1));
  ASSERT_EQ(near.size(), 1u);
  ASSERT_OK(Client(1, "fresh")->DeleteMap());
  const double left_ms = MsUntil([] { return !Lists(0, "fresh"); });
  EXPECT_GE(left_ms, 0) << "the first server still lists the deleted map";
  EXPECT_LT(left_ms, 1000);
  auto gone = Client(0, "fresh")->QueryNearest({3, -20, 0}, 1);
  ASSERT_FALSE(gone.ok());
  EXPECT_EQ(gone.status().code(), absl::StatusCode::kNotFound) << gone.status();
  EXPECT_EQ(std::string(gone.status().message()).find("postgresql://"), std::string::npos) << gone.status();
}

}  // namespace
}  // namespace spheremap::server
