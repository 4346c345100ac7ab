// What the PostgreSQL backend does beyond the backends' shared suite (map_store_test): maps opened
// by URL (errors, no password in messages), two stores on one map seeing each other's writes
// (replicas), concurrent writers from two stores serialised, a server restarted as by a crash in
// the middle of an ingest leaving whole batches or none, the integrity check naming tampered rows,
// a corrupt stored blob or artifact DataLoss for it alone, a hot standby's reads, and copies
// file -> database -> file that round-trip bit-exact. Needs Debian's postgresql-15 and
// postgresql-15-postgis-3 (scripts/install-deps.sh): without them the tests fail, never skip.

#include <atomic>
#include <chrono>
#include <map>
#include <random>
#include <thread>

#include "mapstore/codec.h"
#include "mapstore/map_copy.h"
#include "mapstore/map_store.h"
#include "mapstore/pg_maps.h"
#include "matchers.h"
#include "support/pg_cluster.h"

#include <libpq-fe.h>

namespace spheremap::mapstore {
namespace {

using ::spheremap::testing::StatusIs;
using ::spheremap::testing::TempDir;

class PgStoreTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    auto started = support::PgCluster::Start();
    ASSERT_TRUE(started.ok()) << started.status();
    cluster_ = std::move(*started).release();
    ASSERT_TRUE(cluster_->Psql("CREATE DATABASE maps").ok());
  }
  static void TearDownTestSuite() {
    delete cluster_;
    cluster_ = nullptr;
  }
  void SetUp() override { ASSERT_NE(cluster_, nullptr) << "the throwaway PostgreSQL cluster did not start"; }
  static std::string Url(const std::string& map) { return cluster_->url("maps") + "?map=" + map; }

  static SphereHeader Header(const Eigen::Vector3d& p, SphereId id = 0, const std::string& provenance = "test") {
    SphereHeader h;
    h.id = id;
    h.pose.translation = p;
    h.pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.1 * p.x(), Eigen::Vector3d::UnitZ()));
    h.camera = CameraModel::Equirectangular(64, 32);
    h.provenance = provenance;
    h.stamp = p.x();
    return h;
  }
  static std::vector<EncodedBlob> Blobs(uint8_t seed) {
    ImageU8 img(64, 32, 1);
    for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = uint8_t(i * 7 + seed);
    ImageF d(64, 32, 1, 2.0f + seed * 0.125f);
    return {{Channel::kIntensity, 0, *EncodeImage(img)}, {Channel::kDepth, 0, *EncodeDepth(d)}};
  }

  static support::PgCluster* cluster_;
};
support::PgCluster* PgStoreTest::cluster_ = nullptr;

TEST_F(PgStoreTest, UrlsAndOpenErrorsSayWhatIsWrong) {
  EXPECT_THAT(MapStore::Open(Options(), cluster_->url("maps") + "?map=bad%20name"),
              StatusIs(absl::StatusCode::kInvalidArgument, "map name 'bad name'"));
  Options missing;
  missing.create_if_missing = false;
  EXPECT_THAT(MapStore::Open(missing, Url("absent")), StatusIs(absl::StatusCode::kNotFound, "no such map"));
  ASSERT_OK_AND_ASSIGN(auto made, MapStore::Open(Options(), Url("exists")));
  Options exclusive;
  exclusive.error_if_exists = true;
  EXPECT_THAT(MapStore::Open(exclusive, Url("exists")), StatusIs(absl::StatusCode::kAlreadyExists, "exists"));
  // A server that is not there: Unavailable, and the URL's password is not in the message.
  auto down = MapStore::Open(Options(), "postgresql://postgres:s3cret@127.0.0.1:1/maps?map=x&connect_timeout=2");
  ASSERT_FALSE(down.ok());
  EXPECT_EQ(down.status().code(), absl::StatusCode::kUnavailable) << down.status();
  EXPECT_EQ(std::string(down.status().message()).find("s3cret"), std::string::npos) << down.status();
  // The map is named after the URL's map unless Options says otherwise; its tile size is kept.
  ASSERT_OK_AND_ASSIGN(MapInfo info, made->GetMapInfo());
  EXPECT_EQ(info.name, "exists");
  Options read_only;
  read_only.read_only = true;
  ASSERT_OK_AND_ASSIGN(auto ro, MapStore::Open(read_only, Url("exists")));
  WriteBatch b;
  b.PutSphere(Header({1, 2, 3}), Blobs(1));
  EXPECT_THAT(ro->Write(b), StatusIs(absl::StatusCode::kFailedPrecondition, "read-only"));
}

TEST_F(PgStoreTest, TheDatabaseListsItsMapsAndDropsThem) {
  const std::string db = cluster_->url("maps");
  EXPECT_EQ(DatabaseMapUrl(db + "?map=old&sslmode=disable", "new"), db + "?sslmode=disable&map=new");
  EXPECT_EQ(RedactDatabaseUrl("postgresql://u:pw@h:5/d?map=x"), "postgresql://u:***@h:5/d?map=x");
  { ASSERT_OK(MapStore::Open(Options(), DatabaseMapUrl(db, "listed-1")).status()); }
  { ASSERT_OK(MapStore::Open(Options(), DatabaseMapUrl(db, "listed.2")).status()); }
  ASSERT_OK(cluster_->Psql("CREATE SCHEMA map_not_a_map", "maps"));  // no map_info: not listed
  ASSERT_OK_AND_ASSIGN(auto names, ListDatabaseMaps(db));
  EXPECT_NE(std::find(names.begin(), names.end(), "listed-1"), names.end());
  EXPECT_NE(std::find(names.begin(), names.end(), "listed.2"), names.end());
  EXPECT_EQ(std::find(names.begin(), names.end(), "not_a_map"), names.end());
  ASSERT_OK(DropDatabaseMap(db, "listed-1"));
  EXPECT_THAT(DropDatabaseMap(db, "listed-1"), StatusIs(absl::StatusCode::kNotFound, "no map 'listed-1'"));
  ASSERT_OK_AND_ASSIGN(names, ListDatabaseMaps(db));
  EXPECT_EQ(std::find(names.begin(), names.end(), "listed-1"), names.end());
  Options missing;
  missing.create_if_missing = false;
  EXPECT_THAT(MapStore::Open(missing, DatabaseMapUrl(db, "listed-1")), StatusIs(absl::StatusCode::kNotFound, "no such map"));
}

TEST_F(PgStoreTest, TwoStoresOnOneMapServeEachOthersWritesAtOnce) {
  ASSERT_OK_AND_ASSIGN(auto a, MapStore::Open(Options(), Url("replicas")));
  ASSERT_OK_AND_ASSIGN(auto b, MapStore::Open(Options(), Url("replicas")));
  WriteBatch batch;
  batch.PutSphere(Header({10, 0, 0}), Blobs(1));
  batch.PutSphere(Header({12, 0, 0}), Blobs(2));
  ASSERT_OK_AND_ASSIGN(WriteResult w, a->Write(batch));
  ASSERT_OK_AND_ASSIGN(auto near, b->Nearest({11.9, 0, 0}, 1));
  ASSERT_EQ(near.size(), 1u);
  EXPECT_EQ(near[0].header.id, w.sphere_ids[1]);
  EXPECT_EQ(near[0].header.revision, w.revision);
  ASSERT_OK_AND_ASSIGN(std::string blob, b->GetBlob(w.sphere_ids[1], Channel::kDepth, 0));
  EXPECT_EQ(blob, Blobs(2)[1].bytes);
  WriteBatch del;
  del.DeleteSphere(w.sphere_ids[1]);
  ASSERT_OK(b->Write(del).status());
  ASSERT_OK_AND_ASSIGN(auto after, a->Nearest({11.9, 0, 0}, 1));
  ASSERT_EQ(after.size(), 1u);
  EXPECT_EQ(after[0].header.id, w.sphere_ids[0]);
  ASSERT_OK_AND_ASSIGN(auto changed, a->TilesChangedSince(w.revision));
  ASSERT_EQ(changed.size(), 1u);
  EXPECT_EQ(changed[0].revision, w.revision + 1);
}

// A store opened on a map that another server then deletes (its schema dropped before this
// store built its memory index: replicas_test's race): a query is NotFound, not an internal error
// naming the database's address.
TEST_F(PgStoreTest, AMapDeletedUnderAnOpenStoreIsNotFound) {
  Options o;
  o.memory_index = true;
  ASSERT_OK_AND_ASSIGN(auto store, MapStore::Open(o, Url("dropped")));
  ASSERT_OK(DropDatabaseMap(cluster_->url("maps"), "dropped"));
  auto gone = store->Nearest({0, 0, 0}, 1);
  EXPECT_THAT(gone, StatusIs(absl::StatusCode::kNotFound, "not in the database"));
  EXPECT_EQ(std::string(gone.status().message()).find("postgresql://"), std::string::npos) << gone.status();
}

TEST_F(PgStoreTest, MemoryIndexesOfTwoStoresFollowEachOthersWrites) {
  // Options::memory_index answers Nearest from memory; the map's notifications keep it current
  // when another store (another server) writes: a put, a move to another tile, a delete.
  Options o;
  o.memory_index = true;
  ASSERT_OK_AND_ASSIGN(auto a, MapStore::Open(o, Url("indexed")));
  ASSERT_OK_AND_ASSIGN(auto b, MapStore::Open(o, Url("indexed")));
  WriteBatch first;
  first.PutSphere(Header({5, 5, 0}, 1), Blobs(1));
  ASSERT_OK(a->Write(first).status());
  ASSERT_OK_AND_ASSIGN(auto seen, b->Nearest({0, 0, 0}, 4));  // b builds its index now
  ASSERT_EQ(seen.size(), 1u);
  ASSERT_OK_AND_ASSIGN(auto own, a->Nearest({0, 0, 0}, 4));    // a's index, built after its write
  ASSERT_EQ(own.size(), 1u);
  // Within 1 s, b serves what a writes, and a what b writes.
  auto within_1s = [](auto done) {
    const auto t0 = std::chrono::steady_clock::now();
    while (std::chrono::steady_clock::now() - t0 < std::chrono::seconds(1)) {
      if (done()) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return false;
  };
  WriteBatch more;
  more.PutSphere(Header({7, 5, 0}, 2), Blobs(2));
  more.PutSphere(Header({120, 5, 0}, 3), Blobs(3));
  ASSERT_OK(a->Write(more).status());
  EXPECT_TRUE(within_1s([&] {
    auto n = b->Nearest({119, 5, 0}, 1);
    return n.ok() && n->size() == 1 && n->front().header.id == 3;
  }));
  ASSERT_OK_AND_ASSIGN(auto box, b->SpheresInBox(Box3{{0, 0, -1}, {10, 10, 1}}));
  ASSERT_EQ(box.size(), 2u);
  EXPECT_EQ(box[1].blobs.size(), 2u);  // with blob lists
  WriteBatch move;  // sphere 2 moves to tile (2, 0), sphere 1 goes
  move.set_refuse_replace(false);
  move.PutSphere(Header({118, 5, 0}, 2), Blobs(4));
  move.DeleteSphere(1);
  ASSERT_OK(b->Write(move).status());
  ASSERT_OK_AND_ASSIGN(auto at_b, b->Nearest({0, 0, 0}, 4));  // the writer's own index at once
  ASSERT_EQ(at_b.size(), 2u);
  EXPECT_TRUE(within_1s([&] {
    auto n = a->Nearest({6, 5, 0}, 4);
    return n.ok() && n->size() == 2 && n->front().header.id == 2 && n->front().header.pose.translation.x() == 118;
  }));
  ASSERT_OK_AND_ASSIGN(auto near_origin, a->SpheresInBox(Box3{{0, 0, -1}, {10, 10, 1}}));
  EXPECT_TRUE(near_origin.empty());
}

// Connections of `application` on the server at `port` (pg_stat_activity).
int64_t Connections(int port, const std::string& application) {
  PGconn* c = PQconnectdb(("host=127.0.0.1 port=" + std::to_string(port) + " user=postgres dbname=maps").c_str());
  int64_t n = -1;
  if (PQstatus(c) == CONNECTION_OK) {
    const std::string sql = "SELECT count(*) FROM pg_stat_activity WHERE application_name = '" + application + "'";
    PGresult* r = PQexec(c, sql.c_str());
    if (PQresultStatus(r) == PGRES_TUPLES_OK) n = std::atoll(PQgetvalue(r, 0, 0));
    PQclear(r);
  }
  PQfinish(c);
  return n;
}

TEST_F(PgStoreTest, AHotStandbyServesReadsAndThePrimaryTakesTheWrites) {
  ASSERT_OK_AND_ASSIGN(auto standby, support::PgCluster::StartStandby(*cluster_));
  // The standby first in the list: writes must still find the primary (target_session_attrs).
  const std::string hosts = "postgresql://postgres@127.0.0.1:" + std::to_string(standby->port()) + ",127.0.0.1:" +
                            std::to_string(cluster_->port()) + "/maps";
  ASSERT_OK_AND_ASSIGN(auto store, MapStore::Open(Options(), hosts + "?map=standby&application_name=sm-pair"));
  WriteBatch b;
  for (int i = 0; i < 3; ++i) b.PutSphere(Header({double(i) * 4, 1, 0}), Blobs(uint8_t(i)));
  ASSERT_OK_AND_ASSIGN(WriteResult w, store->Write(b));
  // Read at once (the standby may not have replayed it: the primary answers then), whole.
  ASSERT_OK_AND_ASSIGN(SphereHeader h, store->GetSphereHeader(w.sphere_ids[2]));
  EXPECT_EQ(h.revision, w.revision);
  ASSERT_OK_AND_ASSIGN(auto blobs, store->GetBlobs(h.id, {{Channel::kDepth, 0}, {Channel::kIntensity, 0}}, h.revision));
  EXPECT_EQ(blobs[0], Blobs(2)[1].bytes);
  EXPECT_EQ(blobs[1], Blobs(2)[0].bytes);
  EXPECT_THAT(store->GetBlobs(h.id, {{Channel::kDepth, 0}}, h.revision + 1),
              StatusIs(absl::StatusCode::kAborted, "rewritten"));
  // The standby alone serves what the primary committed, once replayed.
  Options ro;
  ro.read_only = true;
  ro.create_if_missing = false;
  const std::string standby_only = "postgresql://postgres@127.0.0.1:" + std::to_string(standby->port()) + "/maps";
  ASSERT_OK_AND_ASSIGN(auto replica, MapStore::Open(ro, standby_only + "?map=standby&application_name=sm-standby"));
  bool replayed = false;
  for (int i = 0; i < 500 && !replayed; ++i) {
    auto info = replica->GetMapInfo();
    replayed = info.ok() && info->revision == w.revision && info->sphere_count == 3;
    if (!replayed) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_TRUE(replayed) << "the standby did not replay the batch within 5 s";
  ASSERT_OK_AND_ASSIGN(auto near, replica->Nearest({8, 1, 0}, 1));
  ASSERT_EQ(near.size(), 1u);
  EXPECT_EQ(near[0].header.id, w.sphere_ids[2]);
  // A writable store on the standby alone cannot write there: FailedPrecondition, nothing changes.
  ASSERT_OK_AND_ASSIGN(auto wrong, MapStore::Open(Options(), standby_only + "?map=standby"));
  WriteBatch more;
  more.PutSphere(Header({50, 1, 0}), Blobs(9));
  EXPECT_THAT(wrong->Write(more), StatusIs(absl::StatusCode::kFailedPrecondition, "read-only"));
  // The pair's reads went to the standby, its writes to the primary.
  EXPECT_GE(Connections(standby->port(), "sm-pair"), 1);
  EXPECT_GE(Connections(cluster_->port(), "sm-pair"), 1);
}

TEST_F(PgStoreTest, WritersOfTwoStoresAreSerialised) {
  ASSERT_OK_AND_ASSIGN(auto a, MapStore::Open(Options(), Url("writers")));
  ASSERT_OK_AND_ASSIGN(auto b, MapStore::Open(Options(), Url("writers")));
  constexpr int kBatches = 20;
  std::vector<Revision> revisions[2];
  std::atomic<int> failures{0};
  auto write = [&](MapStore* store, int who) {
    for (int i = 0; i < kBatches; ++i) {
      WriteBatch batch;  // store-assigned ids: two writers racing for max(id) + 1 must not collide
      for (int j = 0; j < 3; ++j) batch.PutSphere(Header({double(i), double(j), double(who)}), Blobs(uint8_t(i + j)));
      auto r = store->Write(batch);
      if (!r.ok()) {
        ++failures;
        ADD_FAILURE() << r.status();
        continue;
      }
      revisions[who].push_back(r->revision);
    }
  };
  std::thread ta(write, a.get(), 0), tb(write, b.get(), 1);
  ta.join();
  tb.join();
  EXPECT_EQ(failures.load(), 0);
  std::vector<Revision> all = revisions[0];
  all.insert(all.end(), revisions[1].begin(), revisions[1].end());
  std::sort(all.begin(), all.end());
  ASSERT_EQ(all.size(), 2u * kBatches);
  for (size_t i = 0; i < all.size(); ++i) EXPECT_EQ(all[i], Revision(i + 1));  // one revision each, no gap
  ASSERT_OK_AND_ASSIGN(MapInfo info, a->GetMapInfo());
  EXPECT_EQ(info.sphere_count, 2 * kBatches * 3);
  ASSERT_OK_AND_ASSIGN(auto problems, b->IntegrityCheck());
  EXPECT_TRUE(problems.empty()) << problems[0];
}

TEST_F(PgStoreTest, AServerRestartedMidIngestLeavesWholeBatchesOrNone) {
  ASSERT_OK_AND_ASSIGN(auto store, MapStore::Open(Options(), Url("restart")));
  constexpr int kPerBatch = 6;
  std::atomic<bool> stop{false};
  std::atomic<int> ok_batches{0}, failed_batches{0};
  std::vector<int> acknowledged;
  std::thread writer([&] {
    for (int n = 0; !stop; ++n) {
      WriteBatch batch;
      for (int j = 0; j < kPerBatch; ++j) {
        batch.PutSphere(Header({double(n % 100), double(j), 0}, 0, "batch " + std::to_string(n)), Blobs(uint8_t(n)));
      }
      auto r = store->Write(batch);
      if (r.ok()) {
        ++ok_batches;
        acknowledged.push_back(n);
      } else {
        ++failed_batches;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
    }
  });
  while (ok_batches < 10) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  ASSERT_OK(cluster_->Restart("immediate"));  // as a crash: no shutdown checkpoint
  const int before = ok_batches;
  while (ok_batches < before + 10 && failed_batches < 10000) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  stop = true;
  writer.join();
  EXPECT_GE(ok_batches.load(), before + 10) << "the store did not reconnect after the restart";
  // Every batch is whole or absent, and every acknowledged one is there.
  std::map<std::string, int> per_batch;
  auto it = store->NewSphereIterator();
  for (it->SeekToFirst(); it->Valid(); it->Next()) ++per_batch[it->header().provenance];
  ASSERT_OK(it->status());
  for (const auto& [provenance, count] : per_batch) EXPECT_EQ(count, kPerBatch) << provenance;
  for (int n : acknowledged) EXPECT_EQ(per_batch["batch " + std::to_string(n)], kPerBatch) << n;
  ASSERT_OK_AND_ASSIGN(MapInfo info, store->GetMapInfo());
  int64_t total = 0;
  for (const auto& [provenance, count] : per_batch) total += count;
  EXPECT_EQ(info.sphere_count, total);
  ASSERT_OK_AND_ASSIGN(auto problems, store->IntegrityCheck());
  EXPECT_TRUE(problems.empty()) << problems[0];
}

TEST_F(PgStoreTest, IntegrityCheckNamesRowsThatDisagree) {
  ASSERT_OK_AND_ASSIGN(auto store, MapStore::Open(Options(), Url("tampered")));
  WriteBatch batch;
  for (int i = 0; i < 4; ++i) batch.PutSphere(Header({double(i) * 20, 5, 0}), Blobs(uint8_t(i)));
  ASSERT_OK(store->Write(batch).status());
  ASSERT_OK_AND_ASSIGN(auto clean, store->IntegrityCheck());
  EXPECT_TRUE(clean.empty()) << clean[0];
  ASSERT_OK(cluster_->Psql("UPDATE map_tampered.tiles SET content_hash = content_hash # 1 WHERE tx = 1", "maps"));
  ASSERT_OK(cluster_->Psql("UPDATE map_tampered.spheres SET x = x + 0.5 WHERE id = 1", "maps"));
  ASSERT_OK_AND_ASSIGN(auto problems, store->IntegrityCheck());
  ASSERT_EQ(problems.size(), 2u);
  EXPECT_NE(problems[0].find("tile (1, 0)"), std::string::npos) << problems[0];
  EXPECT_NE(problems[1].find("sphere 1: its indexed point differs"), std::string::npos) << problems[1];
}

TEST_F(PgStoreTest, ACorruptStoredBlobOrArtifactIsDataLossForItAlone) {
  ASSERT_OK_AND_ASSIGN(auto store, MapStore::Open(Options(), Url("corrupt")));
  WriteBatch b;
  b.PutSphere(Header({0, 0, 0}, 1), Blobs(1));
  b.PutSphere(Header({1, 0, 0}, 2), Blobs(2));
  ASSERT_OK(store->Write(b).status());
  ASSERT_OK(store->PutArtifact("places/model", std::string(300, 'a')));
  ASSERT_OK(store->PutArtifact("places/other", std::string(300, 'b')));
  // One payload bit of sphere 1's depth blob and one byte of an artifact flipped behind the store.
  ASSERT_OK(cluster_->Psql("UPDATE map_corrupt.blobs SET data = set_byte(data, length(data) - 3,"
                           " get_byte(data, length(data) - 3) # 16) WHERE sphere_id = 1 AND channel = 3",
                           "maps"));
  ASSERT_OK(cluster_->Psql("UPDATE map_corrupt.artifacts SET data = set_byte(data, 10, 0) WHERE name = 'places/model'",
                           "maps"));
  EXPECT_THAT(ReadDepth(*store, 1), StatusIs(absl::StatusCode::kDataLoss, "checksum"));
  EXPECT_OK(ReadDepth(*store, 2).status());
  EXPECT_OK(ReadImage(*store, 1, Channel::kIntensity).status());
  EXPECT_THAT(store->GetArtifact("places/model"), StatusIs(absl::StatusCode::kDataLoss, "fails its checksum"));
  EXPECT_EQ(*store->GetArtifact("places/other"), std::string(300, 'b'));
}

TEST_F(PgStoreTest, CopiesRoundTripFileToDatabaseToFileBitExact) {
  TempDir dir;
  Options o;
  o.tile_size = 20;
  o.has_geodetic_origin = true;
  o.origin_lat_deg = 48.1;
  o.origin_lon_deg = 11.5;
  ASSERT_OK_AND_ASSIGN(auto file, MapStore::Open(o, dir.path() / "a.db"));
  WriteBatch batch;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-60, 60);
  for (int i = 1; i <= 40; ++i) batch.PutSphere(Header({u(rng), u(rng), u(rng) / 20}, i * 3), Blobs(uint8_t(i)));
  for (int i = 1; i < 40; ++i) {
    Edge e;
    e.from = i * 3;
    e.to = (i + 1) * 3;
    e.kind = i % 7 == 0 ? EdgeKind::kLoopClosure : EdgeKind::kOdometry;
    e.from_T_to.translation = {u(rng), 0.25, -1};
    e.information(0, 0) = 100 + i;
    batch.PutEdge(e);
  }
  ASSERT_OK(file->Write(batch).status());
  ASSERT_OK(file->PutArtifact("places/model", std::string(5000, 'm')));

  Options po;
  po.tile_size = 20;
  ASSERT_OK_AND_ASSIGN(auto db, MapStore::Open(po, Url("copy")));
  ASSERT_OK_AND_ASSIGN(CopyReport there, CopyMap(*file, *db, {7, int64_t(1) << 20}));
  EXPECT_EQ(there.spheres, 40);
  EXPECT_EQ(there.edges, 39);
  EXPECT_EQ(there.artifacts, 1);
  EXPECT_GT(there.tiles_verified, 10);
  ASSERT_OK_AND_ASSIGN(auto back, MapStore::Open(o, dir.path() / "b.db"));
  ASSERT_OK(CopyMap(*db, *back).status());
  // Bit-exact: headers, every blob's bytes, edges, artifacts, the map's name and origin.
  ASSERT_OK_AND_ASSIGN(MapInfo ia, file->GetMapInfo());
  ASSERT_OK_AND_ASSIGN(MapInfo ib, back->GetMapInfo());
  EXPECT_EQ(ib.name, ia.name);
  EXPECT_TRUE(ib.has_geodetic_origin);
  EXPECT_EQ(ib.origin_lat_deg, 48.1);
  auto ita = file->NewSphereIterator(), itb = back->NewSphereIterator();
  int spheres = 0;
  for (ita->SeekToFirst(), itb->SeekToFirst(); ita->Valid(); ita->Next(), itb->Next(), ++spheres) {
    ASSERT_TRUE(itb->Valid());
    const SphereHeader &a = ita->header(), &b = itb->header();
    ASSERT_EQ(a.id, b.id);
    EXPECT_EQ(a.pose.translation, b.pose.translation);
    EXPECT_EQ(a.pose.rotation.coeffs(), b.pose.rotation.coeffs());
    EXPECT_EQ(a.stamp, b.stamp);
    EXPECT_EQ(a.provenance, b.provenance);
    EXPECT_TRUE(a.camera == b.camera);
    ASSERT_EQ(a.blobs.size(), b.blobs.size());
    for (const BlobInfo& bi : a.blobs) {
      EXPECT_EQ(*file->GetBlob(a.id, bi.channel, bi.level), *back->GetBlob(b.id, bi.channel, bi.level));
    }
    ASSERT_OK_AND_ASSIGN(auto ea, file->EdgesOf(a.id));
    ASSERT_OK_AND_ASSIGN(auto eb, back->EdgesOf(b.id));
    ASSERT_EQ(ea.size(), eb.size());
    for (size_t i = 0; i < ea.size(); ++i) {
      EXPECT_EQ(ea[i].id, eb[i].id);
      EXPECT_EQ(ea[i].kind, eb[i].kind);
      EXPECT_EQ(ea[i].from_T_to.translation, eb[i].from_T_to.translation);
      EXPECT_EQ(ea[i].information, eb[i].information);
    }
  }
  EXPECT_EQ(spheres, 40);
  EXPECT_FALSE(itb->Valid());
  EXPECT_EQ(*back->GetArtifact("places/model"), std::string(5000, 'm'));
  // A copy into a map that holds spheres, or of another tile size, is refused.
  EXPECT_THAT(CopyMap(*file, *back), StatusIs(absl::StatusCode::kFailedPrecondition, "not empty"));
  ASSERT_OK_AND_ASSIGN(auto other, MapStore::Open(Options(), Url("copy_other_tiles")));
  EXPECT_THAT(CopyMap(*file, *other), StatusIs(absl::StatusCode::kFailedPrecondition, "tile size"));
  // Backup of a database map writes a map file.
  ASSERT_OK(db->Backup(dir.path() / "backup.db"));
  ASSERT_OK_AND_ASSIGN(auto restored, MapStore::Open(o, dir.path() / "backup.db"));
  ASSERT_OK_AND_ASSIGN(MapInfo ir, restored->GetMapInfo());
  EXPECT_EQ(ir.sphere_count, 40);
  EXPECT_EQ(ir.edge_count, 39);
}

}  // namespace
}  // namespace spheremap::mapstore
