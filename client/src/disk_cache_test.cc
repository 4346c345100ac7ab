// The persistent cache: round trip, restart, corrupt entries (the entry's CRC and a blob's own),
// revisions, the byte bound with least-recently-used eviction, the spatial lookup.
#include "client/disk_cache.h"

#include <sqlite3.h>

#include <gtest/gtest.h>

#include <filesystem>

#include "mapstore/blob.h"
#include "matchers.h"

namespace spheremap::client {
namespace {

namespace fs = std::filesystem;

CachedSphere MakeSphere(SphereId id, Revision revision, const Eigen::Vector3d& at, size_t payload_bytes = 20000) {
  CachedSphere s;
  s.header.id = id;
  s.header.revision = revision;
  s.header.pose.translation = at;
  s.header.camera = CameraModel::Equirectangular(64, 32);
  s.header.num_levels = 1;
  s.sectors = 0x3;
  for (Channel c : {Channel::kIntensity, Channel::kDepth}) {
    std::string payload(payload_bytes, '\0');
    for (size_t i = 0; i < payload.size(); ++i) payload[i] = static_cast<char>((i * 31 + id * 7 + revision) & 0xff);
    mapstore::BlobHeader h;
    h.codec = mapstore::Codec::kRaw;
    h.channel = c;
    h.width = static_cast<uint32_t>(payload_bytes);
    h.height = 1;
    h.raw_size = payload_bytes;
    s.blobs.push_back({c, 0, mapstore::AssembleBlob(h, payload)});
  }
  return s;
}

class DiskCacheTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = tmp_.path();
    options_.path = dir_ / "sub" / "cache.db";
  }
  // Runs `sql` on the cache file behind the cache's back (a damaged disk).
  void Tamper(const std::string& sql) {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(options_.path.c_str(), &db), SQLITE_OK);
    char* err = nullptr;
    EXPECT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err), SQLITE_OK) << (err ? err : "");
    sqlite3_free(err);
    sqlite3_close(db);
  }
  spheremap::testing::TempDir tmp_;
  fs::path dir_;
  DiskCacheOptions options_;
};

TEST_F(DiskCacheTest, RoundTripSurvivesARestart) {
  const CachedSphere a = MakeSphere(7, 3, {1, 2, 3});
  {
    auto cache = DiskCache::Open(options_);
    ASSERT_TRUE(cache.ok()) << cache.status();
    ASSERT_TRUE((*cache)->Store("map-uuid", a).ok());
    EXPECT_EQ((*cache)->entries(), 1);
  }
  auto cache = DiskCache::Open(options_);
  ASSERT_TRUE(cache.ok());
  EXPECT_EQ((*cache)->entries(), 1);
  EXPECT_GT((*cache)->bytes(), 40000);
  auto near = (*cache)->Near("map-uuid", {1, 2, 3.5}, 1.0);
  ASSERT_TRUE(near.ok());
  ASSERT_EQ(near->size(), 1u);
  EXPECT_EQ((*near)[0].id, 7);
  EXPECT_EQ((*near)[0].revision, 3);
  EXPECT_EQ((*near)[0].sectors, 0x3u);
  EXPECT_FALSE((*near)[0].full_level);
  auto got = (*cache)->Load("map-uuid", 7);
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->header.id, 7);
  EXPECT_EQ(got->header.revision, 3);
  EXPECT_EQ(got->header.camera.width, 64);
  EXPECT_EQ(got->header.pose.translation, a.header.pose.translation);
  EXPECT_EQ(got->sectors, 0x3u);
  ASSERT_EQ(got->blobs.size(), a.blobs.size());
  for (size_t i = 0; i < a.blobs.size(); ++i) {
    EXPECT_EQ(got->blobs[i].channel, a.blobs[i].channel);
    EXPECT_EQ(got->blobs[i].bytes, a.blobs[i].bytes);
  }
  EXPECT_EQ((*cache)->Load("map-uuid", 8).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ((*cache)->Load("other-map", 7).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(DiskCacheTest, NearKeepsToTheMapAndTheRadius) {
  auto cache = DiskCache::Open(options_);
  ASSERT_TRUE(cache.ok());
  ASSERT_TRUE((*cache)->Store("a", MakeSphere(1, 1, {0, 0, 0}, 100)).ok());
  ASSERT_TRUE((*cache)->Store("a", MakeSphere(2, 1, {10, 0, 0}, 100)).ok());
  ASSERT_TRUE((*cache)->Store("a", MakeSphere(3, 1, {7, 7, 0}, 100)).ok());  // 9.9 m away
  ASSERT_TRUE((*cache)->Store("b", MakeSphere(4, 1, {0, 0, 0}, 100)).ok());
  auto near = (*cache)->Near("a", {0, 0, 0}, 9.5);
  ASSERT_TRUE(near.ok());
  ASSERT_EQ(near->size(), 1u);  // not 3: the box holds it, the radius does not
  EXPECT_EQ((*near)[0].id, 1);
  EXPECT_EQ((*cache)->Near("a", {0, 0, 0}, 10.0)->size(), 3u);
  EXPECT_EQ((*cache)->Near("a", {0, 0, 0}, -1).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(DiskCacheTest, ACorruptEntryIsDroppedNeverReturned) {
  {
    auto cache = DiskCache::Open(options_);
    ASSERT_TRUE(cache.ok());
    ASSERT_TRUE((*cache)->Store("m", MakeSphere(1, 1, {0, 0, 0})).ok());
    ASSERT_TRUE((*cache)->Store("m", MakeSphere(2, 1, {1, 0, 0})).ok());
  }
  // Sphere 1: a byte of its data flipped (the entry's CRC catches it).
  Tamper("UPDATE spheres SET data = substr(data, 1, 100) || x'ff' || substr(data, 102) WHERE id = 1");
  // Sphere 2: a byte of its last blob flipped and the entry's CRC forged to match (the blob's
  // own checksum catches it).
  Tamper("UPDATE spheres SET data = substr(data, 1, length(data) - 10) || x'00' || substr(data, length(data) - 8)"
         " WHERE id = 2");
  {
    // The forged CRC: computed here over the tampered bytes.
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(options_.path.c_str(), &db), SQLITE_OK);
    sqlite3_stmt* st = nullptr;
    ASSERT_EQ(sqlite3_prepare_v2(db, "SELECT data FROM spheres WHERE id = 2", -1, &st, nullptr), SQLITE_OK);
    ASSERT_EQ(sqlite3_step(st), SQLITE_ROW);
    const std::string data(static_cast<const char*>(sqlite3_column_blob(st, 0)), sqlite3_column_bytes(st, 0));
    sqlite3_finalize(st);
    sqlite3_close(db);
    Tamper("UPDATE spheres SET crc = " + std::to_string(mapstore::Crc32(data)) + " WHERE id = 2");
  }
  auto cache = DiskCache::Open(options_);
  ASSERT_TRUE(cache.ok());
  EXPECT_EQ((*cache)->entries(), 2);
  for (SphereId id : {1, 2}) {
    auto got = (*cache)->Load("m", id);
    EXPECT_EQ(got.status().code(), absl::StatusCode::kDataLoss) << id << " " << got.status();
    EXPECT_EQ((*cache)->Load("m", id).status().code(), absl::StatusCode::kNotFound) << id;  // erased
  }
  EXPECT_EQ((*cache)->entries(), 0);
  EXPECT_EQ((*cache)->bytes(), 0);
  EXPECT_EQ((*cache)->counters().corrupt, 2);
  // And the cache goes on: the sphere fetched again is stored and served.
  ASSERT_TRUE((*cache)->Store("m", MakeSphere(1, 1, {0, 0, 0})).ok());
  EXPECT_TRUE((*cache)->Load("m", 1).ok());
}

TEST_F(DiskCacheTest, ANewerRevisionReplacesItsEntry) {
  auto cache = DiskCache::Open(options_);
  ASSERT_TRUE(cache.ok());
  ASSERT_TRUE((*cache)->Store("m", MakeSphere(5, 1, {0, 0, 0})).ok());
  const int64_t one = (*cache)->bytes();
  CachedSphere v2 = MakeSphere(5, 9, {0.5, 0, 0});
  v2.full_level = true;
  v2.sectors = 0;
  ASSERT_TRUE((*cache)->Store("m", v2).ok());
  EXPECT_EQ((*cache)->entries(), 1);
  EXPECT_NEAR((*cache)->bytes(), one, 64);  // one entry: only the header differs
  auto got = (*cache)->Load("m", 5);
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->header.revision, 9);
  EXPECT_TRUE(got->full_level);
  EXPECT_EQ(got->sectors, 0u);
  EXPECT_EQ(got->blobs[0].bytes, v2.blobs[0].bytes);
  auto near = (*cache)->Near("m", {0.5, 0, 0}, 0.1);
  ASSERT_EQ(near->size(), 1u);
  EXPECT_EQ((*near)[0].revision, 9);
}

TEST_F(DiskCacheTest, TheByteBoundEvictsTheLeastRecentlyUsed) {
  auto probe = DiskCache::Open({dir_ / "probe.db"});
  ASSERT_TRUE((*probe)->Store("m", MakeSphere(1, 1, {0, 0, 0})).ok());
  const int64_t entry = (*probe)->bytes();
  options_.max_bytes = 3 * entry + entry / 2;  // room for three
  auto cache = DiskCache::Open(options_);
  ASSERT_TRUE(cache.ok());
  for (SphereId id = 1; id <= 3; ++id) ASSERT_TRUE((*cache)->Store("m", MakeSphere(id, 1, {double(id), 0, 0})).ok());
  ASSERT_TRUE((*cache)->Load("m", 1).ok());  // 1 is used again: 2 is now the least recent
  ASSERT_TRUE((*cache)->Store("m", MakeSphere(4, 1, {4, 0, 0})).ok());
  ASSERT_TRUE((*cache)->Store("m", MakeSphere(5, 1, {5, 0, 0})).ok());
  EXPECT_EQ((*cache)->entries(), 3);
  EXPECT_LE((*cache)->bytes(), options_.max_bytes);
  EXPECT_EQ((*cache)->counters().evictions, 2);
  EXPECT_TRUE((*cache)->Load("m", 1).ok());
  EXPECT_EQ((*cache)->Load("m", 2).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ((*cache)->Load("m", 3).status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE((*cache)->Load("m", 4).ok());
  EXPECT_TRUE((*cache)->Load("m", 5).ok());
  // The bound holds across a restart too.
  cache->reset();
  auto again = DiskCache::Open(options_);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ((*again)->entries(), 3);
  EXPECT_LE((*again)->bytes(), options_.max_bytes);
}

TEST_F(DiskCacheTest, RefusesBadOptionsAndAForeignFile) {
  EXPECT_EQ(DiskCache::Open({dir_ / "x.db", 0}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(DiskCache::Open({fs::path(), 1}).status().code(), absl::StatusCode::kInvalidArgument);
  {
    auto cache = DiskCache::Open(options_);
    ASSERT_TRUE(cache.ok());
  }
  Tamper("UPDATE cache_meta SET value = 99 WHERE key = 'format'");
  EXPECT_EQ(DiskCache::Open(options_).status().code(), absl::StatusCode::kDataLoss);
  EXPECT_EQ((*DiskCache::Open({dir_ / "ok.db"}))->Store("m", CachedSphere()).code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace spheremap::client
