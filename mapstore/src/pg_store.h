#pragma once
// PgMapStore: MapStore in a PostgreSQL database with PostGIS (docs/MAPSTORE.md, "PostgreSQL").
// Opened for `postgresql://...?map=NAME` paths. One map is one schema, "map_NAME", of the database:
//   map_info   one row: name, uuid, revision, tile size, geodetic origin, creation, bounds, counts,
//              schema version
//   tiles      (tx, ty) with revision, order-independent content hash (XOR of its spheres') and count
//   spheres    pose (exact float8), camera, levels, provenance, revision, content hash, its tile
//              (tx, ty) and geom, a PostGIS POINT Z with an n-D GiST index (gist_geometry_ops_nd):
//              nearest by <<->> (KNN), boxes by &&&; exact answers from the float8 columns
//   blobs      (sphere, channel, level) -> codec, size, bytes exactly as encoded (bytea, STORAGE
//              EXTERNAL: the codecs have compressed them already)
//   edges      from, to, kind, relative pose, 6x6 information (288 bytes, float8 in host order as
//              SQLite stores them)
//   artifacts  name -> map revision, CRC-32, bytes
// A write batch is one transaction; `UPDATE map_info ... RETURNING revision` is its first statement,
// so writers from any number of processes are serialised by that row lock, and the commit sends
// NOTIFY spheremap_map_changed, '<schema> <revision>' (replicas listen: docs/FLEET.md).
// Reads of more than one statement run in one REPEATABLE READ READ ONLY transaction (one snapshot).
// Connections: one writer (serialised by a mutex) and a pool of readers, each opened lazily and
// replaced when the server dropped it (a restarted primary costs the statement in flight, not the
// store). A URL of several hosts (a primary and hot standbys, pg_util.h) sends reads to a
// standby; a header or blobs a standby does not have yet (not replayed) are read again on the
// primary, so a reader never sees less than the memory index (which reads the primary) promised.
//
// Options::memory_index (pg_index.cc): Nearest and SpheresInBox from memory, as SQLite's, kept
// current across processes: a DatabaseWatcher on the map's notifications re-reads the tiles changed
// since the index's revision (TilesChangedSince) after every commit of any server, and this store's
// own writes refresh it before Write returns. Between another server's commit and the
// notification's refresh (milliseconds) the index answers as of the revision before.
//
// Private to mapstore/src. Files: pg_store.cc (open, schema, connections), pg_writes.cc (batches, map
// info, artifacts), pg_queries.cc (every read, the iterator, stats, integrity, backup), pg_index.cc.

#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <shared_mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include "mapstore/map_store.h"
#include "mapstore/pg_maps.h"
#include "pg_util.h"
#include "position_index.h"

namespace spheremap::mapstore::internal {

class PgMapStore;

// Columns of a sphere row, in the order ReadPgSphere reads them (pg_queries.cc).
#define PG_SPHERE_COLUMNS                                                                                  \
  "id, x, y, z, qx, qy, qz, qw, stamp, camera_kind, width, height, fx, fy, cx, cy, num_levels, provenance," \
  " revision, tx, ty"
// A sphere row of PG_SPHERE_COLUMNS (no blob list).
SphereHeader ReadPgSphere(const PgRows& r, int row);

// One connection leased from the store; returned on destruction (dropped when it broke).
class PgLease {
 public:
  PgLease(PgMapStore* store, std::unique_ptr<PgConn> conn, bool writer, bool primary_reader = false)
      : store_(store), conn_(std::move(conn)), writer_(writer), primary_reader_(primary_reader) {}
  PgLease(PgLease&& o) noexcept = default;
  ~PgLease();
  PgConn& operator*() { return *conn_; }
  PgConn* operator->() { return conn_.get(); }

 private:
  PgMapStore* store_;
  std::unique_ptr<PgConn> conn_;
  bool writer_;
  bool primary_reader_;
};

// A read snapshot over several statements; rolled back (nothing to commit) on destruction.
class PgSnapshot {
 public:
  explicit PgSnapshot(PgConn& c) : c_(c), status_(c.Exec("BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY")) {}
  ~PgSnapshot() {
    if (status_.ok()) (void)c_.Exec("ROLLBACK");
  }
  const Status& status() const { return status_; }

 private:
  PgConn& c_;
  Status status_;
};

class PgMapStore final : public MapStore {
 public:
  PgMapStore(const Options& o, PgLocation loc, std::string redacted_url)
      : options_(o), loc_(std::move(loc)), url_for_messages_(std::move(redacted_url)) {}
  ~PgMapStore() override { watcher_.reset(); }  // its thread refreshes the index through the pool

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

  // Up to `limit` headers (with blob lists) with id >= `from`, ascending (the iterator).
  Result<std::vector<SphereHeader>> ScanFrom(SphereId from, int limit);

  // A reader on a standby when the URL names several hosts (else the one server); one on the
  // primary (what the memory index reads, and reads that must see the latest commit).
  Result<PgLease> Reader(bool primary = false);
  Result<PgLease> Writer();
  void Release(std::unique_ptr<PgConn> c, bool writer, bool primary_reader);

 private:
  Result<std::unique_ptr<PgConn>> Connect(bool writer, bool primary);
  Result<SphereHeader> HeaderOn(PgConn& c, SphereId id);
  Result<MapInfo> MapInfoOn(bool primary);
  Result<std::vector<std::string>> BlobsOn(PgConn& c, SphereId id, const std::vector<std::pair<Channel, int>>& which,
                                           Revision revision, bool* stale);
  Status CreateSchema(PgConn& c);
  // Rows of SPHERE columns into headers (no blob lists), then their blob lists.
  Status FillBlobLists(PgConn& c, std::vector<SphereHeader>* headers);
  Status SpheresInBoxOn(PgConn& c, const Box3& box, std::vector<SphereHeader>* out);
  Result<std::vector<TileInfo>> Tiles(PgConn& c, const char* sql, const PgParams& params);
  // Batch steps (pg_writes.cc), on the writer inside the batch's transaction.
  struct BatchCounts {
    int64_t spheres = 0, edges = 0;
  };
  Status TouchTile(PgConn& c, TileKey key, Revision rev, uint64_t hash_xor, int count_delta);
  Status DetachSphere(PgConn& c, SphereId id, Revision rev, bool* found);
  Status RemoveSphere(PgConn& c, SphereId id, Revision rev, BatchCounts* counts);
  Status ApplyPut(PgConn& c, const WriteBatch::Put& put, Revision rev, bool refuse_replace, SphereId* id_out,
                  bool* unchanged, BatchCounts* counts);
  Status ApplyEdge(PgConn& c, const Edge& e, bool refuse_replace, EdgeId* id_out, bool* unchanged,
                   BatchCounts* counts);
  // The status with the database URL's password kept out and the map named.
  Status Named(const Status& st) const;

  // Options::memory_index (pg_index.cc). EnsureIndex builds it on first use (one snapshot: the
  // revision, every sphere, every blob list) and starts the watcher; RefreshIndex applies the
  // tiles changed since index_revision_.
  bool use_index() const { return options_.memory_index; }
  Status EnsureIndex();
  Status RefreshIndex();
  // Takes a header (with its blob list) into the index and the caches. REQUIRES: headers_mu_.
  void Keep(SphereHeader h, PositionIndex* index);
  std::mutex index_mu_;  // building and refreshing, one at a time
  std::atomic<bool> index_ready_{false};
  Status index_status_;
  Revision index_revision_ = 0;  // guarded by index_mu_
  std::unique_ptr<PositionIndex> index_;
  mutable std::shared_mutex headers_mu_;
  std::unordered_map<SphereId, SphereHeader> headers_;  // without blob lists (Nearest's headers)
  std::unordered_map<SphereId, std::vector<BlobInfo>> blob_lists_;
  std::map<std::pair<int32_t, int32_t>, std::vector<SphereId>> tile_members_;  // guarded by headers_mu_
  std::unique_ptr<DatabaseWatcher> watcher_;  // stopped first (the destructor)

  const Options options_;
  const PgLocation loc_;
  const std::string url_for_messages_;
  double tile_size_ = 50.0;

  std::mutex writer_mu_;  // one batch at a time from this store (other processes: the row lock)
  std::unique_ptr<PgConn> writer_;
  std::mutex pool_mu_;
  std::vector<std::unique_ptr<PgConn>> idle_readers_;
  std::vector<std::unique_ptr<PgConn>> idle_primary_readers_;  // the same as idle_readers_ for one host
};

// Opens (or creates, per Options) the map named by a postgresql:// URL.
Result<std::unique_ptr<MapStore>> OpenPgMapStore(const Options& options, const std::string& url);

}  // namespace spheremap::mapstore::internal
