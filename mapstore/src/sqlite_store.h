#pragma once
// SqliteMapStore: the only implementation of MapStore. Schema (version 1):
//   map_info  one row: name, uuid, revision, tile size, geodetic origin, creation, bounds
//   tiles     (tx, ty) cells with revision, order-independent content hash and sphere count
//   spheres   pose (exact doubles), camera, levels, provenance, revision, content hash
//   blobs     (sphere, channel, level) -> codec, size, bytes exactly as encoded
//   edges     from, to, kind, relative pose, 6x6 information
//   sphere_index  R*Tree over (tile origin x, tile origin y, position relative to the tile
//                 origin): float32 boxes stay precise far from the map origin (the tile origin
//                 only has to tell tiles apart), and the tile-origin dimensions, in metres like
//                 the rest, keep the tree's nodes spatially coherent. Exact filtering uses the
//                 doubles of the sphere rows.
//
// Private to mapstore/src: SqliteMapStore's declaration, shared by the files that implement it,
// one job each: sqlite_schema.cc (open, schema, migration), sqlite_connections.cc (the writer and
// the pool of readers), sqlite_writes.cc (write batches, map info), sqlite_queries.cc (headers,
// blobs, nearest, boxes, tiles, edges), sqlite_iterator.cc, sqlite_stats.cc, sqlite_artifacts.cc
// and sqlite_rows.cc (row codecs).

#include <atomic>
#include <fstream>
#include <shared_mutex>
#include <unordered_map>
#include <mutex>
#include <random>

#include "mapstore/blob.h"
#include "mapstore/map_store.h"
#include "position_index.h"
#include "sqlite_util.h"
#include "store_common.h"

namespace spheremap::mapstore::internal {

// Columns of a sphere row, in the order every SELECT of spheres uses.
#define SPHERE_COLUMNS                                                                          \
  "s.id, s.x, s.y, s.z, s.qx, s.qy, s.qz, s.qw, s.stamp, s.camera_kind, s.width, s.height, s.fx, " \
  "s.fy, s.cx, s.cy, s.num_levels, s.provenance, s.revision, t.tx, t.ty"

// R*Tree constraint selecting one tile (by its origin, ?1 ?2, half a tile ?9 of slack) and a
// tile-relative box (?3..?8); bound by BindTileBox.
#define TILE_BOX_WHERE(r)                                                                          \
  r "ox0 >= ?1 - ?9 AND " r "ox1 <= ?1 + ?9 AND " r "oy0 >= ?2 - ?9 AND " r "oy1 <= ?2 + ?9 AND " r \
  "x1 >= ?3 AND " r "x0 <= ?4 AND " r "y1 >= ?5 AND " r "y0 <= ?6 AND " r "z1 >= ?7 AND " r "z0 <= ?8"

// Row codecs (sqlite_rows.cc).
// A sphere row of SPHERE_COLUMNS starting at column c0 (no blob list).
SphereHeader ReadSphereRow(sqlite3_stmt* s, int c0 = 0);
Edge ReadEdgeRow(sqlite3_stmt* s);

class SqliteMapStore;

// Leases one connection from the store; released on destruction.
class Lease {
 public:
  Lease(SqliteMapStore* store, Connection* conn, bool writer) : store_(store), conn_(conn), writer_(writer) {}
  Lease(Lease&& o) noexcept : store_(o.store_), conn_(o.conn_), writer_(o.writer_) { o.conn_ = nullptr; }
  ~Lease();
  Connection& operator*() { return *conn_; }
  Connection* operator->() { return conn_; }

 private:
  SqliteMapStore* store_;
  Connection* conn_;
  bool writer_;
};

// One read transaction over several statements: a consistent snapshot (WAL), and one lock
// acquisition instead of one per statement (measured: the per-statement fcntl/fstat calls were
// a fifth of a nearest query's time). Ends on destruction.
// One snapshot for the statements of a read. BEGIN and COMMIT are prepared once per connection
// (sqlite3_exec would parse them on every query: measurable at thousands of queries a second).
class ReadTransaction {
 public:
  explicit ReadTransaction(Connection& c) : c_(c), ok_(Step("BEGIN")) {}
  ~ReadTransaction() {
    if (ok_) (void)Step("COMMIT");
  }
  bool Step(const char* sql) {
    auto s = c_.Prepare(sql);
    if (!s.ok()) return false;
    const int rc = sqlite3_step(*s);
    sqlite3_reset(*s);
    return rc == SQLITE_DONE;
  }

 private:
  Connection& c_;
  bool ok_;
};

class SqliteMapStore final : public MapStore {
 public:
  SqliteMapStore(const Options& o, std::string path) : options_(o), path_(std::move(path)) {}

  Status Init();
  double tile_size() const override { return tile_size_; }

  Result<MapInfo> GetMapInfo() override;
  Status UpdateMapInfo(const std::string& name, bool has_origin, double lat, double lon, double alt) override;
  Result<WriteResult> Write(const WriteBatch& batch) override;
  Result<SphereHeader> GetSphereHeader(SphereId id) override;
  Result<std::string> GetBlob(SphereId id, Channel channel, int level) override;
  Result<std::vector<std::string>> GetBlobs(SphereId id, const std::vector<std::pair<Channel, int>>& which,
                                            Revision revision) override;
  Result<std::vector<Neighbor>> Nearest(const Eigen::Vector3d& p, int k, double radius) override;
  Result<std::vector<SphereHeader>> SpheresInBox(const Box3& box) override;
  Result<std::vector<TileInfo>> TilesInBox(const Box3& box) override;
  Result<TileInfo> GetTile(TileKey key) override;
  Result<std::vector<SphereHeader>> SpheresOfTile(TileKey key) override;
  Result<std::vector<TileInfo>> TilesChangedSince(Revision since) override;
  Result<Edge> GetEdge(EdgeId id) override;
  Result<std::vector<Edge>> EdgesOf(SphereId id) override;
  Result<Graph> GraphInBox(const Box3& box) override;
  std::unique_ptr<SphereIterator> NewSphereIterator() override;
  Result<MapStats> GetStats() override;
  Result<std::vector<std::string>> IntegrityCheck() override;
  Status Backup(const std::filesystem::path& to) override;
  Status PutArtifact(const std::string& name, std::string_view data) override;
  Result<std::string> GetArtifact(const std::string& name, ArtifactInfo* info) override;
  Result<std::vector<ArtifactInfo>> ListArtifacts(const std::string& prefix) override;
  Result<int> DeleteArtifacts(const std::string& prefix) override;

  // Up to `limit` headers with id >= `from`, ascending (used by the iterator).
  Result<std::vector<SphereHeader>> ScanFrom(SphereId from, int limit);

  Result<Lease> Reader();
  Result<Lease> Writer();
  void Release(Connection* c, bool writer);

 private:
  Status OpenConnection(Connection* c, bool writer);
  Status CreateSchema(Connection& c);
  Status Migrate(Connection& c, int from_version);
  // Keys of the tiles holding spheres in [lo, hi] (inclusive).
  Status ExistingTilesOn(Connection& c, TileKey lo, TileKey hi, std::vector<TileKey>* out);
  Status SpheresInBoxOn(Connection& c, const Box3& box, std::vector<SphereHeader>* out);
  // Binds the parameters of TILE_BOX_WHERE for tile `k` and the map-frame `box`.
  void BindTileBox(sqlite3_stmt* s, TileKey k, const Box3& box) const;
  // (approximate distance to p, id) of indexed spheres in the box within max_dist of p.
  Status IndexCandidatesOn(Connection& c, const Box3& box, const Eigen::Vector3d& p, double max_dist,
                           std::vector<std::pair<double, SphereId>>* out);
  Status FillBlobInfo(Connection& c, SphereHeader* h);
  Result<std::vector<TileInfo>> TileQuery(Connection& c, const char* sql, const std::function<void(sqlite3_stmt*)>& bind);
  // *unchanged: the put replaces a sphere stored with exactly its content, and wrote nothing.
  Status ApplyPut(Connection& c, const WriteBatch::Put& put, Revision rev, bool refuse_replace, SphereId* id_out,
                  bool* unchanged);
  Status RemoveSphere(Connection& c, SphereId id, Revision rev);
  Status DetachSphere(Connection& c, SphereId id, Revision rev, bool* found);
  Status TouchTile(Connection& c, TileKey key, Revision rev, uint64_t hash_xor, int count_delta, int64_t* tile_id);

  const Options options_;
  const std::string path_;
  const bool in_memory_ = path_ == kInMemoryPath;
  double tile_size_ = 50.0;
  // Options::memory_index: built on the first Nearest, then kept up to date by Write.
  Status EnsureIndex();
  std::unique_ptr<PositionIndex> index_;
  std::once_flag index_once_;
  Status index_status_;
  std::atomic<bool> index_ready_{false};
  // With the index: every sphere's header (no blob list) as stored, and its blob list apart, so
  // that Nearest and SpheresInBox read no SQLite.
  mutable std::shared_mutex headers_mu_;
  std::unordered_map<SphereId, SphereHeader> headers_;
  std::unordered_map<SphereId, std::vector<BlobInfo>> blob_lists_;
  // Reads the blob lists of every sphere (ids = nullptr) or of `ids` on `c`.
  Status ReadBlobLists(Connection& c, const std::vector<SphereId>* ids,
                       std::unordered_map<SphereId, std::vector<BlobInfo>>* out);

  std::mutex writer_mu_;
  int64_t batch_spheres_delta_ = 0;  // guarded by writer_mu_: count changes of the batch in flight
  int64_t batch_edges_delta_ = 0;
  std::unique_ptr<Connection> writer_;
  std::mutex pool_mu_;
  std::vector<std::unique_ptr<Connection>> idle_readers_;
  int open_readers_ = 0;
};

}  // namespace spheremap::mapstore::internal
