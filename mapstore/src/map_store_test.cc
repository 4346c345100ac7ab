#include "mapstore/map_store.h"

#include <algorithm>
#include <chrono>
#include <fstream>
#include <random>
#include <thread>
#include <tuple>

#include <sqlite3.h>

#include "mapstore/codec.h"
#include "support/pg_cluster.h"
#include "matchers.h"

namespace spheremap::mapstore {
namespace {

using ::spheremap::testing::StatusIs;
using ::spheremap::testing::TempDir;

SphereHeader MakeHeader(const Eigen::Vector3d& p, SphereId id = 0) {
  SphereHeader h;
  h.id = id;
  h.pose.translation = p;
  h.camera = CameraModel::Equirectangular(64, 32);
  h.provenance = "test";
  return h;
}

std::vector<EncodedBlob> MakeBlobs(uint8_t seed) {
  ImageU8 img(64, 32, 1);
  for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = uint8_t(i * 7 + seed);
  ImageF d(64, 32, 1, 3.25f);
  std::vector<EncodedBlob> out;
  out.push_back({Channel::kIntensity, 0, *EncodeImage(img)});
  out.push_back({Channel::kDepth, 0, *EncodeDepth(d)});
  return out;
}

// The throwaway PostgreSQL cluster of this test binary (support/pg_cluster.h), started by the first
// test that needs it and stopped at exit; every test gets a map (a schema) of its own in it.
std::string NewPgMapUrl() {
  static std::unique_ptr<support::PgCluster> cluster = [] {
    auto started = support::PgCluster::Start();
    EXPECT_TRUE(started.ok()) << started.status();
    if (!started.ok()) return std::unique_ptr<support::PgCluster>();
    EXPECT_TRUE((*started)->Psql("CREATE DATABASE maps").ok());
    return std::move(*started);
  }();
  static int maps = 0;
  if (!cluster) return "";
  return cluster->url("maps") + "?map=t" + std::to_string(++maps);
}

// Every test runs on every backend (COLMAP database_test style): 0 in memory, 1 a file, 2 a file
// with the in-memory position index for Nearest, 3 a PostgreSQL map, 4 one with the memory index
// (never skipped: a missing PostgreSQL fails the tests, scripts/install-deps.sh installs it).
class MapStoreTest : public ::testing::TestWithParam<int> {
 protected:
  void SetUp() override {
    path_ = GetParam() == 0 ? std::filesystem::path(kInMemoryPath) : dir_.path() / "test.db";
    if (GetParam() >= 3) {
      path_ = NewPgMapUrl();
      ASSERT_FALSE(path_.empty()) << "the throwaway PostgreSQL cluster did not start";
    }
    Options o;
    o.memory_index = GetParam() == 2 || GetParam() == 4;
    ASSERT_OK_AND_ASSIGN(store_, MapStore::Open(o, path_));
  }
  TempDir dir_;
  std::filesystem::path path_;
  std::unique_ptr<MapStore> store_;
};

TEST_P(MapStoreTest, NewMapHasInfoAndNoSpheres) {
  ASSERT_OK_AND_ASSIGN(MapInfo info, store_->GetMapInfo());
  EXPECT_EQ(info.revision, 0);
  EXPECT_EQ(info.sphere_count, 0);
  EXPECT_EQ(info.tile_size, 50.0);
  EXPECT_EQ(info.uuid.size(), 36u);
  ASSERT_OK_AND_ASSIGN(auto near, store_->Nearest({0, 0, 0}, 4));
  EXPECT_TRUE(near.empty());
}

TEST_P(MapStoreTest, PutGetRoundTripBlobsExactlyAsStored) {
  WriteBatch b;
  const auto blobs = MakeBlobs(1);
  b.PutSphere(MakeHeader({10.5, -3.25, 1.0}), blobs);
  ASSERT_OK_AND_ASSIGN(WriteResult r, store_->Write(b));
  ASSERT_EQ(r.sphere_ids.size(), 1u);
  EXPECT_EQ(r.revision, 1);
  ASSERT_OK_AND_ASSIGN(SphereHeader h, store_->GetSphereHeader(r.sphere_ids[0]));
  EXPECT_EQ(h.pose.translation, Eigen::Vector3d(10.5, -3.25, 1.0));
  EXPECT_EQ(h.tile.tx, 0);
  EXPECT_EQ(h.tile.ty, -1);
  EXPECT_EQ(h.blobs.size(), 2u);
  EXPECT_EQ(h.revision, 1);
  ASSERT_OK_AND_ASSIGN(std::string depth, store_->GetBlob(h.id, Channel::kDepth, 0));
  EXPECT_EQ(depth, blobs[1].bytes);
  ASSERT_OK_AND_ASSIGN(ImageF d, ReadDepth(*store_, h.id));
  EXPECT_FLOAT_EQ(d.at(3, 3), 3.25f);
}

TEST_P(MapStoreTest, GetBlobsReadsTheBlobsOfTheHeadersRevisionOrRefuses) {
  WriteBatch b;
  const auto blobs = MakeBlobs(4);
  b.PutSphere(MakeHeader({1, 2, 0}, 5), blobs);
  ASSERT_OK_AND_ASSIGN(WriteResult w, store_->Write(b));
  const std::vector<std::pair<Channel, int>> both = {{Channel::kDepth, 0}, {Channel::kIntensity, 0}};
  ASSERT_OK_AND_ASSIGN(auto got, store_->GetBlobs(5, both, w.revision));
  ASSERT_EQ(got.size(), 2u);
  EXPECT_EQ(got[0], blobs[1].bytes);
  EXPECT_EQ(got[1], blobs[0].bytes);
  ASSERT_OK_AND_ASSIGN(auto any, store_->GetBlobs(5, both));  // no revision asked
  EXPECT_EQ(any, got);
  ASSERT_OK_AND_ASSIGN(auto none, store_->GetBlobs(5, {}, w.revision));
  EXPECT_TRUE(none.empty());
  // Rewritten since the header was read: refused.
  WriteBatch again;
  again.PutSphere(MakeHeader({1, 2, 0.5}, 5), MakeBlobs(6));
  ASSERT_OK(store_->Write(again));
  EXPECT_THAT(store_->GetBlobs(5, both, w.revision), StatusIs(absl::StatusCode::kAborted, "rewritten"));
  EXPECT_THAT(store_->GetBlobs(5, {{Channel::kRgb, 0}}, w.revision + 1), StatusIs(absl::StatusCode::kNotFound, "no rgb blob"));
  EXPECT_THAT(store_->GetBlobs(77, both), StatusIs(absl::StatusCode::kNotFound, "unknown sphere 77"));
}

TEST_P(MapStoreTest, UnknownIdsAreNotFound) {
  EXPECT_THAT(store_->GetSphereHeader(42), StatusIs(absl::StatusCode::kNotFound, "unknown sphere 42"));
  EXPECT_THAT(store_->GetBlob(42, Channel::kRgb, 0), StatusIs(absl::StatusCode::kNotFound, "unknown sphere 42"));
  WriteBatch b;
  b.PutSphere(MakeHeader({0, 0, 0}), MakeBlobs(0));
  ASSERT_OK_AND_ASSIGN(WriteResult r, store_->Write(b));
  EXPECT_THAT(store_->GetBlob(r.sphere_ids[0], Channel::kRgb, 0), StatusIs(absl::StatusCode::kNotFound, "no rgb blob"));
  EXPECT_THAT(store_->GetEdge(7), StatusIs(absl::StatusCode::kNotFound, "unknown edge"));
  EXPECT_THAT(store_->SpheresOfTile({99, 99}), StatusIs(absl::StatusCode::kNotFound, "no tile"));
  WriteBatch del;
  del.DeleteSphere(12345);
  EXPECT_THAT(store_->Write(del), StatusIs(absl::StatusCode::kNotFound, "unknown sphere"));
}

TEST_P(MapStoreTest, NanPoseAndBadBlobsAreRejectedAndTheBatchLeavesNothing) {
  WriteBatch b;
  b.PutSphere(MakeHeader({1, 1, 1}), MakeBlobs(0));
  SphereHeader bad = MakeHeader({2, 2, 2});
  bad.pose.translation.y() = std::nan("");
  b.PutSphere(bad, MakeBlobs(0));
  EXPECT_THAT(store_->Write(b), StatusIs(absl::StatusCode::kInvalidArgument, "pose"));

  WriteBatch c;
  auto blobs = MakeBlobs(0);
  blobs[0].bytes[50] ^= 1;
  c.PutSphere(MakeHeader({1, 1, 1}), blobs);
  EXPECT_THAT(store_->Write(c), StatusIs(absl::StatusCode::kInvalidArgument, "checksum"));

  ASSERT_OK_AND_ASSIGN(MapInfo info, store_->GetMapInfo());
  EXPECT_EQ(info.sphere_count, 0);
  EXPECT_EQ(info.revision, 0);
}

TEST_P(MapStoreTest, FailedBatchIsRolledBack) {
  // The second half of this batch fails inside the transaction (edge to an unknown sphere): the
  // spheres of the first half must not be there afterwards.
  WriteBatch b;
  for (int i = 0; i < 5; ++i) b.PutSphere(MakeHeader({double(i), 0, 0}), MakeBlobs(i));
  Edge e;
  e.from = 1;
  e.to = 999;
  b.PutEdge(e);
  EXPECT_THAT(store_->Write(b), StatusIs(absl::StatusCode::kInvalidArgument, "unknown sphere"));
  ASSERT_OK_AND_ASSIGN(MapInfo info, store_->GetMapInfo());
  EXPECT_EQ(info.sphere_count, 0);
  EXPECT_EQ(info.revision, 0);
  ASSERT_OK_AND_ASSIGN(auto tiles, store_->TilesInBox());
  EXPECT_TRUE(tiles.empty());
}

TEST_P(MapStoreTest, EdgesAndGraph) {
  WriteBatch b;
  for (int i = 1; i <= 3; ++i) b.PutSphere(MakeHeader({double(i) * 2, 0, 0}, i), MakeBlobs(i));
  Edge e;
  e.from = 1;
  e.to = 2;
  e.from_T_to.translation = {2, 0, 0};
  e.information(0, 0) = 100;
  b.PutEdge(e);
  e.from = 2;
  e.to = 3;
  e.kind = EdgeKind::kLoopClosure;
  b.PutEdge(e);
  ASSERT_OK_AND_ASSIGN(WriteResult r, store_->Write(b));
  ASSERT_EQ(r.edge_ids.size(), 2u);
  ASSERT_OK_AND_ASSIGN(Edge got, store_->GetEdge(r.edge_ids[0]));
  EXPECT_EQ(got.information(0, 0), 100);
  EXPECT_EQ(got.from_T_to.translation.x(), 2);
  ASSERT_OK_AND_ASSIGN(auto of2, store_->EdgesOf(2));
  EXPECT_EQ(of2.size(), 2u);
  {
    // The same id again replaces the edge; the count stays.
    WriteBatch again;
    Edge e2 = got;
    e2.information(0, 0) = 7;
    again.PutEdge(e2);
    ASSERT_OK(store_->Write(again));
    ASSERT_OK_AND_ASSIGN(Edge replaced, store_->GetEdge(r.edge_ids[0]));
    EXPECT_EQ(replaced.information(0, 0), 7);
    ASSERT_OK_AND_ASSIGN(MapInfo info, store_->GetMapInfo());
    EXPECT_EQ(info.edge_count, 2);
  }
  Box3 box;
  box.min = {0, -1, -1};
  box.max = {4.5, 1, 1};
  ASSERT_OK_AND_ASSIGN(Graph g, store_->GraphInBox(box));
  EXPECT_EQ(g.spheres.size(), 2u);
  EXPECT_EQ(g.edges.size(), 2u);
  // Replacing a sphere keeps its edges; deleting it removes them.
  WriteBatch rep;
  rep.PutSphere(MakeHeader({4.1, 0, 0}, 2), MakeBlobs(9));
  ASSERT_OK(store_->Write(rep));
  ASSERT_OK_AND_ASSIGN(of2, store_->EdgesOf(2));
  EXPECT_EQ(of2.size(), 2u);
  WriteBatch del;
  del.DeleteSphere(2);
  ASSERT_OK(store_->Write(del));
  ASSERT_OK_AND_ASSIGN(of2, store_->EdgesOf(2));
  EXPECT_TRUE(of2.empty());
  ASSERT_OK_AND_ASSIGN(MapInfo info, store_->GetMapInfo());
  EXPECT_EQ(info.edge_count, 0);
  EXPECT_EQ(info.sphere_count, 2);
  ASSERT_OK_AND_ASSIGN(MapStats stats, store_->GetStats());
  EXPECT_EQ(stats.edges_by_kind[1] + stats.edges_by_kind[2], 0);
}

TEST_P(MapStoreTest, NearestAndBoxAgreeWithBruteForce) {
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> U(-300, 300);
  std::vector<Eigen::Vector3d> pts;
  WriteBatch b;
  for (int i = 0; i < 600; ++i) {
    pts.emplace_back(U(rng), U(rng), U(rng) * 0.01);
    b.PutSphere(MakeHeader(pts.back(), i + 1), {});
  }
  ASSERT_OK(store_->Write(b));
  for (int q = 0; q < 60; ++q) {
    const Eigen::Vector3d p(U(rng) * 1.2, U(rng) * 1.2, 0);
    const int k = 1 + q % 6;
    const double radius = q % 3 == 0 ? 40.0 : std::numeric_limits<double>::infinity();
    std::vector<std::pair<double, int>> brute;
    for (size_t i = 0; i < pts.size(); ++i) {
      const double d = (pts[i] - p).norm();
      if (d <= radius) brute.push_back({d, int(i) + 1});
    }
    std::sort(brute.begin(), brute.end());
    brute.resize(std::min<size_t>(brute.size(), k));
    ASSERT_OK_AND_ASSIGN(auto got, store_->Nearest(p, k, radius));
    ASSERT_EQ(got.size(), brute.size());
    for (size_t i = 0; i < got.size(); ++i) {
      EXPECT_EQ(got[i].header.id, brute[i].second);
      EXPECT_NEAR(got[i].distance, brute[i].first, 1e-9);
    }
    Box3 box;
    box.min = p + Eigen::Vector3d(-70, -30, -10);
    box.max = p + Eigen::Vector3d(50, 90, 10);
    std::vector<SphereId> want;
    for (size_t i = 0; i < pts.size(); ++i)
      if (box.Contains(pts[i])) want.push_back(int(i) + 1);
    ASSERT_OK_AND_ASSIGN(auto in_box, store_->SpheresInBox(box));
    std::vector<SphereId> ids;
    for (auto& h : in_box) ids.push_back(h.id);
    EXPECT_EQ(ids, want);
  }
}

TEST_P(MapStoreTest, NearestFollowsWritesAfterTheFirstQuery) {
  WriteBatch b;
  for (int i = 0; i < 50; ++i) b.PutSphere(MakeHeader({2.0 * i, 0, 0}, i + 1), {});
  ASSERT_OK(store_->Write(b));
  ASSERT_OK_AND_ASSIGN(auto first, store_->Nearest({10.1, 0, 0}, 1));  // builds the index if any
  ASSERT_EQ(first.size(), 1u);
  EXPECT_EQ(first[0].header.id, 6);
  WriteBatch c;
  c.PutSphere(MakeHeader({500, 500, 0}, 6), {});  // moved far away
  c.DeleteSphere(7);
  c.PutSphere(MakeHeader({10.2, 0.1, 0}, 100), {});  // new
  ASSERT_OK(store_->Write(c));
  ASSERT_OK_AND_ASSIGN(auto after, store_->Nearest({10.1, 0, 0}, 3));
  ASSERT_EQ(after.size(), 3u);
  EXPECT_EQ(after[0].header.id, 100);
  ASSERT_OK_AND_ASSIGN(SphereHeader h100, store_->GetSphereHeader(100));
  EXPECT_EQ(after[0].header.tile, h100.tile);
  EXPECT_EQ(after[0].header.revision, h100.revision);
  EXPECT_EQ(after[1].header.id, 5);  // x = 8, 2.1 m away (6 moved, 7 deleted)
  EXPECT_EQ(after[2].header.id, 8);  // x = 14, 3.9 m away
  ASSERT_OK_AND_ASSIGN(auto far, store_->Nearest({600, 600, 0}, 1));
  ASSERT_EQ(far.size(), 1u);
  EXPECT_EQ(far[0].header.id, 6);
  ASSERT_OK_AND_ASSIGN(auto none, store_->Nearest({-1e5, 0, 0}, 2, 10.0));
  EXPECT_TRUE(none.empty());
}

TEST_P(MapStoreTest, SpheresInBoxFollowsWritesWithTheirBlobLists) {
  // The streaming planner reads SpheresInBox per pose update: with the memory index it answers
  // from memory, and must say exactly what the file holds after puts, replaces and deletes.
  auto blob_list = [&](SphereId id) {
    auto h = store_->GetSphereHeader(id);
    EXPECT_TRUE(h.ok()) << h.status();
    std::vector<std::tuple<int, int, int, int64_t>> out;
    if (h.ok()) for (const BlobInfo& b : h->blobs) out.emplace_back(int(b.channel), b.level, b.codec, b.bytes);
    return out;
  };
  auto check_box = [&](const std::vector<SphereId>& want) {
    Box3 box;
    box.min = Eigen::Vector3d(-1, -1, -1);
    box.max = Eigen::Vector3d(30, 1, 1);
    ASSERT_OK_AND_ASSIGN(auto in_box, store_->SpheresInBox(box));
    std::vector<SphereId> ids;
    for (const SphereHeader& h : in_box) {
      ids.push_back(h.id);
      std::vector<std::tuple<int, int, int, int64_t>> got;
      for (const BlobInfo& b : h.blobs) got.emplace_back(int(b.channel), b.level, b.codec, b.bytes);
      EXPECT_EQ(got, blob_list(h.id)) << "sphere " << h.id;
      ASSERT_OK_AND_ASSIGN(SphereHeader stored, store_->GetSphereHeader(h.id));
      EXPECT_EQ(h.revision, stored.revision);
    }
    EXPECT_EQ(ids, want);
  };
  WriteBatch a;
  for (int i = 0; i < 10; ++i) a.PutSphere(MakeHeader({2.0 * i, 0, 0}, i + 1), MakeBlobs(uint8_t(i)));
  ASSERT_OK(store_->Write(a));
  check_box({1, 2, 3, 4, 5, 6, 7, 8, 9, 10});  // the first query (builds the index if any)
  WriteBatch b;
  auto one = MakeBlobs(9);
  one.pop_back();
  b.PutSphere(MakeHeader({3, 0, 0}, 2), one);  // replaced with one blob
  b.PutSphere(MakeHeader({500, 0, 0}, 3), MakeBlobs(1));  // moved out of the box
  b.DeleteSphere(4);
  b.PutSphere(MakeHeader({25, 0, 0}, 20), {});  // new, no blobs
  ASSERT_OK(store_->Write(b));
  check_box({1, 2, 5, 6, 7, 8, 9, 10, 20});
  EXPECT_EQ(blob_list(2).size(), 1u);
}

TEST_P(MapStoreTest, PoisonSpheresAreRefusedAndNothingIsStored) {
  // Every blob is decoded and compared with its sphere's camera at write time (issue 22).
  ImageU8 big(256, 128, 1);
  auto wrong_size = MakeBlobs(0);
  wrong_size[0].bytes = *EncodeImage(big);
  WriteBatch a;
  a.PutSphere(MakeHeader({1, 1, 1}), wrong_size);
  EXPECT_THAT(store_->Write(a), StatusIs(absl::StatusCode::kInvalidArgument, "256x128, the camera at its level is 64x32"));
  // A 65536^2 camera: over the caps whatever its blobs.
  SphereHeader huge = MakeHeader({1, 1, 1});
  huge.camera = CameraModel::Equirectangular(65536, 65536);
  WriteBatch b;
  b.PutSphere(huge, {});
  EXPECT_THAT(store_->Write(b), StatusIs(absl::StatusCode::kInvalidArgument, "over the blob caps"));
  // A level the sphere does not have, a saliency blob of another size.
  auto level = MakeBlobs(0);
  level[1].level = 1;
  WriteBatch c;
  c.PutSphere(MakeHeader({1, 1, 1}), level);
  EXPECT_THAT(store_->Write(c), StatusIs(absl::StatusCode::kInvalidArgument, "level out of range"));
  auto sal = MakeBlobs(0);
  sal.push_back({Channel::kSaliency, 0, *EncodeSaliency({0, 1, 2}, 32, 16)});
  WriteBatch d;
  d.PutSphere(MakeHeader({1, 1, 1}), sal);
  EXPECT_THAT(store_->Write(d), StatusIs(absl::StatusCode::kInvalidArgument, "saliency blob of level 0 is 32x16"));
  // Positions beyond the world extent (x = 1e300 was accepted: its distance read inf).
  WriteBatch e;
  e.PutSphere(MakeHeader({1e300, 0, 0}), {});
  EXPECT_THAT(store_->Write(e), StatusIs(absl::StatusCode::kInvalidArgument, "world extent"));
  // A 3 MB provenance (60 of them made every nearest reply overflow the message limit).
  SphereHeader long_story = MakeHeader({1, 1, 1});
  long_story.provenance.assign(3 << 20, 'p');
  WriteBatch f;
  f.PutSphere(long_story, {});
  EXPECT_THAT(store_->Write(f), StatusIs(absl::StatusCode::kInvalidArgument, "provenance"));
  ASSERT_OK_AND_ASSIGN(MapInfo info, store_->GetMapInfo());
  EXPECT_EQ(info.sphere_count, 0);
  EXPECT_EQ(info.revision, 0);
  // Queries beyond the world extent (x = 1e300 overflowed the grid's cell index).
  EXPECT_THAT(store_->Nearest({1e300, 0, 0}, 1), StatusIs(absl::StatusCode::kInvalidArgument, "world extent"));
}

TEST_P(MapStoreTest, NearestIsBoundedWhenOneSphereIsFarAway) {
  // Spheres at x = 0 and x = 9e6 (1e9 before the world extent froze the server's ring scan): the
  // answer comes from the cells that exist, not from the area between them.
  WriteBatch b;
  b.PutSphere(MakeHeader({0, 0, 0}, 1), {});
  b.PutSphere(MakeHeader({9e6, 0, 0}, 2), {});
  b.PutSphere(MakeHeader({-9e6, 9e6, 0}, 3), {});
  ASSERT_OK(store_->Write(b));
  const auto start = std::chrono::steady_clock::now();
  for (const Eigen::Vector3d& q : {Eigen::Vector3d(4.4e6, 0, 0), Eigen::Vector3d(5e6, 5e6, 0), Eigen::Vector3d(1, 1, 0)}) {
    ASSERT_OK_AND_ASSIGN(auto got, store_->Nearest(q, 3));
    ASSERT_EQ(got.size(), 3u);
    std::vector<std::pair<double, SphereId>> brute;
    for (const auto& [id, p] : {std::pair<SphereId, Eigen::Vector3d>{1, {0, 0, 0}}, {2, {9e6, 0, 0}}, {3, {-9e6, 9e6, 0}}}) {
      brute.push_back({(p - q).norm(), id});
    }
    std::sort(brute.begin(), brute.end());
    for (size_t i = 0; i < 3; ++i) EXPECT_EQ(got[i].header.id, brute[i].second);
  }
  // Generous: the unbounded scan took minutes; the bounded one takes microseconds.
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 2.0);
}

TEST_P(MapStoreTest, FarFromOriginPositionsStayExact) {
  // float32 resolves only ~6 cm at 1e6 m: the index is tile-relative, the row keeps doubles.
  WriteBatch b;
  b.PutSphere(MakeHeader({1e6 + 0.01, 2e6 + 0.02, 5}, 1), {});
  b.PutSphere(MakeHeader({1e6 + 0.03, 2e6 + 0.02, 5}, 2), {});
  ASSERT_OK(store_->Write(b));
  ASSERT_OK_AND_ASSIGN(auto got, store_->Nearest({1e6 + 0.029, 2e6 + 0.02, 5}, 1));
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].header.id, 2);
  EXPECT_EQ(got[0].header.pose.translation.x(), 1e6 + 0.03);
}

TEST_P(MapStoreTest, TilesTrackRevisionsAndContent) {
  WriteBatch b;
  b.PutSphere(MakeHeader({10, 10, 0}, 1), MakeBlobs(1));
  b.PutSphere(MakeHeader({60, 10, 0}, 2), MakeBlobs(2));
  ASSERT_OK(store_->Write(b));
  ASSERT_OK_AND_ASSIGN(auto tiles, store_->TilesInBox());
  ASSERT_EQ(tiles.size(), 2u);
  ASSERT_OK_AND_ASSIGN(TileInfo t0, store_->GetTile({0, 0}));
  EXPECT_EQ(t0.sphere_count, 1);
  EXPECT_EQ(t0.revision, 1);
  WriteBatch c;
  c.PutSphere(MakeHeader({12, 10, 0}, 3), MakeBlobs(3));
  ASSERT_OK(store_->Write(c));
  ASSERT_OK_AND_ASSIGN(auto changed, store_->TilesChangedSince(1));
  ASSERT_EQ(changed.size(), 1u);
  EXPECT_TRUE(changed[0].key == TileKey({0, 0}));
  ASSERT_OK_AND_ASSIGN(TileInfo t0b, store_->GetTile({0, 0}));
  EXPECT_NE(t0b.content_hash, t0.content_hash);
  // Removing the new sphere brings the content hash back (order-independent hash).
  WriteBatch d;
  d.DeleteSphere(3);
  ASSERT_OK(store_->Write(d));
  ASSERT_OK_AND_ASSIGN(TileInfo t0c, store_->GetTile({0, 0}));
  EXPECT_EQ(t0c.content_hash, t0.content_hash);
  EXPECT_EQ(t0c.revision, 3);
  ASSERT_OK_AND_ASSIGN(auto of_tile, store_->SpheresOfTile({1, 0}));
  ASSERT_EQ(of_tile.size(), 1u);
  EXPECT_EQ(of_tile[0].id, 2);
  // Listings carry each sphere's blob list (what a server needs to plan a stream).
  EXPECT_EQ(of_tile[0].blobs.size(), MakeBlobs(2).size());
  ASSERT_OK_AND_ASSIGN(auto in_box, store_->SpheresInBox(Box3()));
  for (const auto& h : in_box) EXPECT_EQ(h.blobs.size(), MakeBlobs(1).size());
}

TEST_P(MapStoreTest, RewritingTheSameContentChangesNothing) {
  // A map written twice (a re-ingest): the second batch replaces every sphere and edge with what
  // is stored, so it writes nothing, makes no revision and touches no tile; a batch that changes
  // one sphere among them makes one revision and touches that sphere's tile only.
  auto batch = [](uint8_t seed_of_3) {
    WriteBatch b;
    b.PutSphere(MakeHeader({10, 10, 0}, 1), MakeBlobs(1));
    b.PutSphere(MakeHeader({60, 10, 0}, 2), MakeBlobs(2));
    b.PutSphere(MakeHeader({12, 10, 0}, 3), MakeBlobs(seed_of_3));
    Edge e;
    e.id = 7;
    e.from = 1;
    e.to = 3;
    e.from_T_to.translation = {2, 0, 0};
    e.information(0, 0) = 100;
    b.PutEdge(e);
    return b;
  };
  ASSERT_OK_AND_ASSIGN(WriteResult first, store_->Write(batch(3)));
  EXPECT_TRUE(first.changed);
  EXPECT_EQ(first.unchanged_spheres, 0);
  ASSERT_OK_AND_ASSIGN(auto tiles, store_->TilesInBox());
  ASSERT_OK_AND_ASSIGN(WriteResult again, store_->Write(batch(3)));
  EXPECT_FALSE(again.changed);
  EXPECT_EQ(again.revision, first.revision);
  EXPECT_EQ(again.unchanged_spheres, 3);
  EXPECT_EQ(again.unchanged_edges, 1);
  EXPECT_EQ(again.sphere_ids, first.sphere_ids);
  EXPECT_EQ(again.edge_ids, first.edge_ids);
  ASSERT_OK_AND_ASSIGN(MapInfo info, store_->GetMapInfo());
  EXPECT_EQ(info.revision, first.revision);
  EXPECT_EQ(info.sphere_count, 3);
  EXPECT_EQ(info.edge_count, 1);
  ASSERT_OK_AND_ASSIGN(auto none, store_->TilesChangedSince(first.revision));
  EXPECT_TRUE(none.empty());
  ASSERT_OK_AND_ASSIGN(auto tiles_again, store_->TilesInBox());
  ASSERT_EQ(tiles_again.size(), tiles.size());
  for (size_t i = 0; i < tiles.size(); ++i) EXPECT_EQ(tiles_again[i].content_hash, tiles[i].content_hash);
  // One sphere's blobs differ: one revision, one tile.
  ASSERT_OK_AND_ASSIGN(WriteResult one, store_->Write(batch(4)));
  EXPECT_TRUE(one.changed);
  EXPECT_EQ(one.revision, first.revision + 1);
  EXPECT_EQ(one.unchanged_spheres, 2);
  ASSERT_OK_AND_ASSIGN(auto changed, store_->TilesChangedSince(first.revision));
  ASSERT_EQ(changed.size(), 1u);
  EXPECT_TRUE(changed[0].key == TileKey({0, 0}));
  // A batch that refuses replacing is refused for an existing id, identical or not.
  WriteBatch strict = batch(4);
  strict.set_refuse_replace(true);
  EXPECT_THAT(store_->Write(strict).status(), StatusIs(absl::StatusCode::kAlreadyExists, "exists"));
}

TEST_P(MapStoreTest, ContentHashIsAFunctionOfTheContentOnly) {
  // The same spheres written into another store, blobs in another order and another batch
  // split: the same tile hashes.
  WriteBatch b;
  b.PutSphere(MakeHeader({10, 10, 0}, 1), MakeBlobs(1));
  b.PutSphere(MakeHeader({12, 10, 0}, 3), MakeBlobs(3));
  ASSERT_OK(store_->Write(b));
  ASSERT_OK_AND_ASSIGN(auto other, MapStore::Open(Options(), kInMemoryPath));
  for (SphereId id : {SphereId(3), SphereId(1)}) {
    std::vector<EncodedBlob> blobs = MakeBlobs(static_cast<uint8_t>(id));
    std::reverse(blobs.begin(), blobs.end());
    WriteBatch one;
    one.PutSphere(MakeHeader({id == 1 ? 10.0 : 12.0, 10, 0}, id), blobs);
    ASSERT_OK(other->Write(one));
  }
  ASSERT_OK_AND_ASSIGN(TileInfo here, store_->GetTile({0, 0}));
  ASSERT_OK_AND_ASSIGN(TileInfo there, other->GetTile({0, 0}));
  EXPECT_EQ(here.content_hash, there.content_hash);
  EXPECT_NE(here.revision, there.revision);  // the revisions are each map's own

  // A -0.0 in a pose is the 0.0 it equals (SQLite reads it back as 0.0, PostgreSQL keeps the
  // sign): the sphere re-written from what this store returns keeps its tile's hash, and a copy
  // of it hashes as its source.
  SphereHeader signed_zero = MakeHeader({-0.0, 20, 0}, 7);
  signed_zero.pose.rotation = Eigen::Quaterniond(-0.0, 0.0, -0.0, 1.0);  // w first
  WriteBatch z;
  z.PutSphere(signed_zero, MakeBlobs(7));
  ASSERT_OK(store_->Write(z));
  ASSERT_OK_AND_ASSIGN(SphereHeader read, store_->GetSphereHeader(7));
  ASSERT_OK_AND_ASSIGN(TileInfo with_zero, store_->GetTile({0, 0}));
  WriteBatch again;
  read.blobs.clear();
  again.PutSphere(read, MakeBlobs(7));
  ASSERT_OK_AND_ASSIGN(WriteResult r, store_->Write(again));
  EXPECT_FALSE(r.changed);
  ASSERT_OK_AND_ASSIGN(TileInfo after, store_->GetTile({0, 0}));
  EXPECT_EQ(after.content_hash, with_zero.content_hash);
}

TEST_P(MapStoreTest, IteratorVisitsAllInOrder) {
  WriteBatch b;
  for (int i = 0; i < 700; ++i) b.PutSphere(MakeHeader({double(i), 0, 0}, 3 * i + 1), {});
  ASSERT_OK(store_->Write(b));
  auto it = store_->NewSphereIterator();
  int n = 0;
  SphereId last = 0;
  for (it->SeekToFirst(); it->Valid(); it->Next()) {
    EXPECT_GT(it->header().id, last);
    last = it->header().id;
    ++n;
  }
  EXPECT_OK(it->status());
  EXPECT_EQ(n, 700);
  it->Seek(301);
  ASSERT_TRUE(it->Valid());
  EXPECT_EQ(it->header().id, 301);
}

TEST_P(MapStoreTest, HugeBoxesListEverything) {
  WriteBatch b;
  for (int i = 0; i < 5; ++i) b.PutSphere(MakeHeader({i * 1e5 - 2e5, -i * 3e4, 0}, i + 1), {});
  ASSERT_OK(store_->Write(b));
  ASSERT_OK_AND_ASSIGN(auto all, store_->SpheresInBox(Box3()));
  EXPECT_EQ(all.size(), 5u);
  ASSERT_OK_AND_ASSIGN(auto tiles, store_->TilesInBox(Box3()));
  EXPECT_EQ(tiles.size(), 5u);
}

TEST_P(MapStoreTest, BadQueriesAreInvalidArgument) {
  EXPECT_THAT(store_->Nearest({std::nan(""), 0, 0}, 1), StatusIs(absl::StatusCode::kInvalidArgument, "finite"));
  EXPECT_THAT(store_->Nearest({0, 0, 0}, 0), StatusIs(absl::StatusCode::kInvalidArgument, "k must"));
  Box3 box;
  box.min = {1, 1, 1};
  box.max = {0, 0, 0};
  EXPECT_THAT(store_->SpheresInBox(box), StatusIs(absl::StatusCode::kInvalidArgument, "min > max"));
}

INSTANTIATE_TEST_SUITE_P(Backends, MapStoreTest, ::testing::Values(0, 1, 2, 3, 4), [](const auto& info) {
  return info.param == 0   ? "memory"
         : info.param == 1 ? "file"
         : info.param == 2 ? "file_with_position_index"
         : info.param == 3 ? "postgresql"
                           : "postgresql_with_position_index";
});

TEST(MapStoreFile, ReopenKeepsDataAndReadOnlyRefusesWrites) {
  TempDir dir;
  const auto path = dir.path() / "m.db";
  {
    ASSERT_OK_AND_ASSIGN(auto s, MapStore::Open(Options(), path));
    WriteBatch b;
    b.PutSphere(MakeHeader({1, 2, 3}, 5), MakeBlobs(1));
    ASSERT_OK(s->Write(b));
  }
  Options ro;
  ro.read_only = true;
  ASSERT_OK_AND_ASSIGN(auto s, MapStore::Open(ro, path));
  ASSERT_OK_AND_ASSIGN(SphereHeader h, s->GetSphereHeader(5));
  EXPECT_EQ(h.pose.translation.z(), 3);
  WriteBatch b;
  b.PutSphere(MakeHeader({1, 2, 3}), {});
  EXPECT_THAT(s->Write(b), StatusIs(absl::StatusCode::kFailedPrecondition, "read-only"));
  Options ex;
  ex.error_if_exists = true;
  EXPECT_THAT(MapStore::Open(ex, path), StatusIs(absl::StatusCode::kAlreadyExists, "exists"));
  Options no_create;
  no_create.create_if_missing = false;
  EXPECT_THAT(MapStore::Open(no_create, dir.path() / "none.db"), StatusIs(absl::StatusCode::kNotFound, "no map"));
}

TEST(MapStoreFile, TruncatedFileIsDataLoss) {
  TempDir dir;
  const auto path = dir.path() / "m.db";
  {
    ASSERT_OK_AND_ASSIGN(auto s, MapStore::Open(Options(), path));
    WriteBatch b;
    for (int i = 0; i < 50; ++i) b.PutSphere(MakeHeader({double(i), 0, 0}), MakeBlobs(i));
    ASSERT_OK(s->Write(b));
  }  // closing checkpoints the WAL into the main file
  const auto size = std::filesystem::file_size(path);
  std::filesystem::resize_file(path, size / 2);
  EXPECT_THAT(MapStore::Open(Options(), path), StatusIs(absl::StatusCode::kDataLoss, "truncated"));
  std::ofstream(path, std::ios::trunc) << "this is not a database at all, just some text of a hundred bytes or more to pass the size check.....";
  EXPECT_THAT(MapStore::Open(Options(), path), StatusIs(absl::StatusCode::kDataLoss, "not a SQLite"));
}

TEST(MapStoreFile, WrongSchemaVersionAndForeignDatabase) {
  TempDir dir;
  const auto path = dir.path() / "m.db";
  { ASSERT_OK(MapStore::Open(Options(), path)); }
  sqlite3* db;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "PRAGMA user_version = 99", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(db);
  EXPECT_THAT(MapStore::Open(Options(), path), StatusIs(absl::StatusCode::kFailedPrecondition, "schema version 99"));
  const auto other = dir.path() / "other.db";
  ASSERT_EQ(sqlite3_open(other.c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "CREATE TABLE x(a)", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(db);
  EXPECT_THAT(MapStore::Open(Options(), other), StatusIs(absl::StatusCode::kFailedPrecondition, "not a spheremap"));
}

TEST(MapStoreFile, CorruptStoredBlobIsDataLossForThatSphereOnly) {
  TempDir dir;
  const auto path = dir.path() / "m.db";
  ASSERT_OK_AND_ASSIGN(auto s, MapStore::Open(Options(), path));
  WriteBatch b;
  b.PutSphere(MakeHeader({0, 0, 0}, 1), MakeBlobs(1));
  b.PutSphere(MakeHeader({1, 0, 0}, 2), MakeBlobs(2));
  ASSERT_OK(s->Write(b));
  // Flip one payload bit of sphere 1's depth blob behind the store's back.
  ASSERT_OK_AND_ASSIGN(std::string blob, s->GetBlob(1, Channel::kDepth, 0));
  blob[blob.size() - 3] ^= 0x10;
  sqlite3* db;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  sqlite3_stmt* st;
  ASSERT_EQ(sqlite3_prepare_v2(db, "UPDATE blobs SET data = ? WHERE sphere_id = 1 AND channel = 3", -1, &st, nullptr), SQLITE_OK);
  sqlite3_bind_blob(st, 1, blob.data(), int(blob.size()), SQLITE_TRANSIENT);
  ASSERT_EQ(sqlite3_step(st), SQLITE_DONE);
  sqlite3_finalize(st);
  sqlite3_close(db);
  EXPECT_THAT(ReadDepth(*s, 1), StatusIs(absl::StatusCode::kDataLoss, "checksum"));
  EXPECT_OK(ReadDepth(*s, 2));
  EXPECT_OK(ReadImage(*s, 1, Channel::kIntensity));
}

TEST(MapStoreFile, ConcurrentReadersWithOneWriter) {
  TempDir dir;
  ASSERT_OK_AND_ASSIGN(auto s, MapStore::Open(Options(), dir.path() / "m.db"));
  std::atomic<bool> stop{false};
  std::atomic<int> errors{0}, reads{0};
  std::vector<std::thread> readers;
  for (int t = 0; t < 3; ++t) {
    readers.emplace_back([&] {
      while (!stop) {
        auto r = s->Nearest({0, 0, 0}, 4);
        if (!r.ok()) ++errors;
        ++reads;
      }
    });
  }
  for (int i = 0; i < 40; ++i) {
    WriteBatch b;
    b.PutSphere(MakeHeader({double(i), 1, 0}), MakeBlobs(i));
    ASSERT_OK(s->Write(b));
  }
  stop = true;
  for (auto& t : readers) t.join();
  EXPECT_EQ(errors, 0);
  EXPECT_GT(reads, 0);
  ASSERT_OK_AND_ASSIGN(MapInfo info, s->GetMapInfo());
  EXPECT_EQ(info.sphere_count, 40);
  EXPECT_EQ(info.revision, 40);
}


TEST_P(MapStoreTest, ArtifactsPutGetListDeleteAndKeepTheMapRevision) {
  MapStore& s = *store_;
  WriteBatch b;
  b.PutSphere(MakeHeader({0, 0, 0}, 1), MakeBlobs(1));
  ASSERT_OK(s.Write(b));
  ASSERT_OK_AND_ASSIGN(MapInfo before, s.GetMapInfo());
  EXPECT_THAT(s.GetArtifact("places/0/model"), StatusIs(absl::StatusCode::kNotFound, "no artifact"));
  std::string big(300000, '\0');
  for (size_t i = 0; i < big.size(); ++i) big[i] = static_cast<char>(i * 7919 >> 3);
  ASSERT_OK(s.PutArtifact("places/0/model", big));
  ASSERT_OK(s.PutArtifact("places/1/model", "one"));
  ASSERT_OK(s.PutArtifact("other", "x"));
  ASSERT_OK(s.PutArtifact("places/1/model", "replaced"));
  ArtifactInfo info;
  ASSERT_OK_AND_ASSIGN(std::string got, s.GetArtifact("places/0/model", &info));
  EXPECT_EQ(got, big);
  EXPECT_EQ(info.bytes, static_cast<int64_t>(big.size()));
  EXPECT_EQ(info.map_revision, before.revision);
  ASSERT_OK_AND_ASSIGN(got, s.GetArtifact("places/1/model"));
  EXPECT_EQ(got, "replaced");
  ASSERT_OK_AND_ASSIGN(MapInfo after, s.GetMapInfo());
  EXPECT_EQ(after.revision, before.revision);  // derived data does not make a new map revision
  ASSERT_OK_AND_ASSIGN(auto list, s.ListArtifacts("places/"));
  ASSERT_EQ(list.size(), 2u);
  EXPECT_EQ(list[0].name, "places/0/model");
  EXPECT_EQ(list[1].bytes, 8);
  ASSERT_OK_AND_ASSIGN(auto all, s.ListArtifacts());
  EXPECT_EQ(all.size(), 3u);
  EXPECT_THAT(s.PutArtifact("", "x"), StatusIs(absl::StatusCode::kInvalidArgument, "artifact name"));
  ASSERT_OK_AND_ASSIGN(int deleted, s.DeleteArtifacts("places/"));
  EXPECT_EQ(deleted, 2);
  ASSERT_OK_AND_ASSIGN(all, s.ListArtifacts());
  ASSERT_EQ(all.size(), 1u);
  EXPECT_EQ(all[0].name, "other");
}

TEST(MapStoreFile, DamagedArtifactIsDataLossAndVersionOneMapsMigrate) {
  TempDir dir;
  const auto path = dir.path() / "m.db";
  {
    ASSERT_OK_AND_ASSIGN(auto s, MapStore::Open(Options(), path));
    ASSERT_OK(s->PutArtifact("a", "some model bytes"));
  }
  sqlite3* db;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "UPDATE artifacts SET data = X'00112233'", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(db);
  {
    ASSERT_OK_AND_ASSIGN(auto s, MapStore::Open(Options(), path));
    EXPECT_THAT(s->GetArtifact("a"), StatusIs(absl::StatusCode::kDataLoss, "checksum"));
  }
  // A map written before artifacts existed (schema 1) opens writable and gains the table.
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "DROP TABLE artifacts; PRAGMA user_version = 1", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(db);
  Options ro;
  ro.read_only = true;
  EXPECT_THAT(MapStore::Open(ro, path), StatusIs(absl::StatusCode::kFailedPrecondition, "migration"));
  ASSERT_OK_AND_ASSIGN(auto s, MapStore::Open(Options(), path));
  ASSERT_OK(s->PutArtifact("b", "after migration"));
  ASSERT_OK_AND_ASSIGN(std::string got, s->GetArtifact("b"));
  EXPECT_EQ(got, "after migration");
}

}  // namespace
}  // namespace spheremap::mapstore
