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

namespace spheremap::mapstore {
namespace {

constexpr const char* kSchemaV1[] = {
    "CREATE TABLE map_info(singleton INTEGER PRIMARY KEY CHECK (singleton = 1), name TEXT NOT NULL,"
    " uuid TEXT NOT NULL, revision INTEGER NOT NULL, tile_size REAL NOT NULL, has_origin INTEGER NOT NULL,"
    " origin_lat REAL, origin_lon REAL, origin_alt REAL, created_unix INTEGER NOT NULL, creator TEXT NOT NULL,"
    " min_x REAL, min_y REAL, min_z REAL, max_x REAL, max_y REAL, max_z REAL,"
    " sphere_count INTEGER NOT NULL DEFAULT 0, edge_count INTEGER NOT NULL DEFAULT 0)",
    "CREATE TABLE tiles(id INTEGER PRIMARY KEY, tx INTEGER NOT NULL, ty INTEGER NOT NULL,"
    " revision INTEGER NOT NULL, content_hash INTEGER NOT NULL, sphere_count INTEGER NOT NULL, UNIQUE(tx, ty))",
    "CREATE INDEX tiles_by_revision ON tiles(revision)",
    "CREATE TABLE spheres(id INTEGER PRIMARY KEY, tile_id INTEGER NOT NULL REFERENCES tiles(id),"
    " x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL, qx REAL NOT NULL, qy REAL NOT NULL, qz REAL NOT NULL,"
    " qw REAL NOT NULL, stamp REAL NOT NULL, camera_kind INTEGER NOT NULL, width INTEGER NOT NULL,"
    " height INTEGER NOT NULL, fx REAL, fy REAL, cx REAL, cy REAL, num_levels INTEGER NOT NULL,"
    " provenance TEXT NOT NULL, revision INTEGER NOT NULL, content_hash INTEGER NOT NULL)",
    "CREATE INDEX spheres_by_tile ON spheres(tile_id)",
    "CREATE TABLE blobs(id INTEGER PRIMARY KEY, sphere_id INTEGER NOT NULL REFERENCES spheres(id) ON DELETE CASCADE,"
    " channel INTEGER NOT NULL, level INTEGER NOT NULL, codec INTEGER NOT NULL, size INTEGER NOT NULL,"
    " data BLOB NOT NULL, UNIQUE(sphere_id, channel, level))",
    "CREATE TABLE edges(id INTEGER PRIMARY KEY, from_id INTEGER NOT NULL REFERENCES spheres(id) ON DELETE CASCADE,"
    " to_id INTEGER NOT NULL REFERENCES spheres(id) ON DELETE CASCADE, kind INTEGER NOT NULL,"
    " x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL, qx REAL NOT NULL, qy REAL NOT NULL, qz REAL NOT NULL,"
    " qw REAL NOT NULL, information BLOB NOT NULL)",
    "CREATE INDEX edges_by_from ON edges(from_id)",
    "CREATE INDEX edges_by_to ON edges(to_id)",
    "CREATE VIRTUAL TABLE sphere_index USING rtree(id, ox0, ox1, oy0, oy1, x0, x1, y0, y1, z0, z1)",
};

// Added by schema version 2 (Migrate applies it to a version-1 map).
constexpr const char* kSchemaV2[] = {
    "CREATE TABLE artifacts(name TEXT PRIMARY KEY, map_revision INTEGER NOT NULL, crc INTEGER NOT NULL,"
    " data BLOB NOT NULL)",
};

// Columns of a sphere row, in the order every SELECT of spheres uses.
#define SPHERE_COLUMNS                                                                          \
  "s.id, s.x, s.y, s.z, s.qx, s.qy, s.qz, s.qw, s.stamp, s.camera_kind, s.width, s.height, s.fx, " \
  "s.fy, s.cx, s.cy, s.num_levels, s.provenance, s.revision, t.tx, t.ty"

// R*Tree constraint selecting one tile (by its origin, ?1 ?2, half a tile ?9 of slack) and a
// tile-relative box (?3..?8); bound by BindTileBox.
#define TILE_BOX_WHERE(r)                                                                          \
  r "ox0 >= ?1 - ?9 AND " r "ox1 <= ?1 + ?9 AND " r "oy0 >= ?2 - ?9 AND " r "oy1 <= ?2 + ?9 AND " r \
  "x1 >= ?3 AND " r "x0 <= ?4 AND " r "y1 >= ?5 AND " r "y0 <= ?6 AND " r "z1 >= ?7 AND " r "z0 <= ?8"

uint64_t Fnv1a(const void* data, size_t n, uint64_t h = 1469598103934665603ull) {
  const auto* p = static_cast<const uint8_t*>(data);
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  return h;
}

std::string NewUuid() {
  std::random_device rd;
  std::mt19937_64 gen((uint64_t(rd()) << 32) ^ rd());
  char buf[40];
  const uint64_t a = gen(), b = gen();
  std::snprintf(buf, sizeof(buf), "%08x-%04x-4%03x-%04x-%012llx", uint32_t(a >> 32), uint32_t(a >> 16) & 0xffff,
                uint32_t(a) & 0xfff, (uint32_t(b >> 48) & 0x3fff) | 0x8000,
                static_cast<unsigned long long>(b & 0xffffffffffffull));
  return buf;
}

SphereHeader ReadSphereRow(sqlite3_stmt* s, int c0 = 0) {
  SphereHeader h;
  h.id = sqlite3_column_int64(s, c0 + 0);
  h.pose.translation = {sqlite3_column_double(s, c0 + 1), sqlite3_column_double(s, c0 + 2),
                        sqlite3_column_double(s, c0 + 3)};
  h.pose.rotation = Eigen::Quaterniond(sqlite3_column_double(s, c0 + 7), sqlite3_column_double(s, c0 + 4),
                                       sqlite3_column_double(s, c0 + 5), sqlite3_column_double(s, c0 + 6));
  h.stamp = sqlite3_column_double(s, c0 + 8);
  h.camera.kind = static_cast<CameraKind>(sqlite3_column_int(s, c0 + 9));
  h.camera.width = sqlite3_column_int(s, c0 + 10);
  h.camera.height = sqlite3_column_int(s, c0 + 11);
  h.camera.fx = sqlite3_column_double(s, c0 + 12);
  h.camera.fy = sqlite3_column_double(s, c0 + 13);
  h.camera.cx = sqlite3_column_double(s, c0 + 14);
  h.camera.cy = sqlite3_column_double(s, c0 + 15);
  h.num_levels = sqlite3_column_int(s, c0 + 16);
  const auto* prov = sqlite3_column_text(s, c0 + 17);
  h.provenance = prov ? reinterpret_cast<const char*>(prov) : "";
  h.revision = sqlite3_column_int64(s, c0 + 18);
  h.tile = {sqlite3_column_int(s, c0 + 19), sqlite3_column_int(s, c0 + 20)};
  return h;
}

Edge ReadEdgeRow(sqlite3_stmt* s) {
  Edge e;
  e.id = sqlite3_column_int64(s, 0);
  e.from = sqlite3_column_int64(s, 1);
  e.to = sqlite3_column_int64(s, 2);
  e.kind = static_cast<EdgeKind>(sqlite3_column_int(s, 3));
  e.from_T_to.translation = {sqlite3_column_double(s, 4), sqlite3_column_double(s, 5), sqlite3_column_double(s, 6)};
  e.from_T_to.rotation = Eigen::Quaterniond(sqlite3_column_double(s, 10), sqlite3_column_double(s, 7),
                                            sqlite3_column_double(s, 8), sqlite3_column_double(s, 9));
  const void* info = sqlite3_column_blob(s, 11);
  if (info && sqlite3_column_bytes(s, 11) == 36 * 8) std::memcpy(e.information.data(), info, 36 * 8);
  return e;
}

Status ValidatePut(const WriteBatch::Put& put) {
  const SphereHeader& h = put.header;
  const std::string who = "sphere " + std::to_string(h.id) + ": ";
  if (h.id < 0) return absl::InvalidArgumentError(who + "negative id");
  if (!h.pose.IsValid()) return absl::InvalidArgumentError(who + "pose is not finite or its quaternion is not unit");
  if (!std::isfinite(h.stamp)) return absl::InvalidArgumentError(who + "stamp is not finite");
  if (!h.camera.IsValid()) return absl::InvalidArgumentError(who + "invalid camera model");
  if (h.num_levels < 1 || h.num_levels > 16) return absl::InvalidArgumentError(who + "num_levels must be in 1..16");
  for (size_t i = 0; i < put.blobs.size(); ++i) {
    const EncodedBlob& b = put.blobs[i];
    BlobHeader bh;
    std::string_view payload;
    Status st = ParseBlob(b.bytes, &bh, &payload);
    if (!st.ok()) return absl::InvalidArgumentError(who + "blob " + std::to_string(i) + ": " + std::string(st.message()));
    if (bh.channel != b.channel) return absl::InvalidArgumentError(who + "blob channel differs from its header");
    if (b.level < 0 || b.level >= h.num_levels) return absl::InvalidArgumentError(who + "blob level out of range");
    for (size_t j = 0; j < i; ++j) {
      if (put.blobs[j].channel == b.channel && put.blobs[j].level == b.level) {
        return absl::InvalidArgumentError(who + "two blobs for one channel and level");
      }
    }
  }
  return absl::OkStatus();
}

uint64_t SphereHash(const WriteBatch::Put& put) {
  const SphereHeader& h = put.header;
  double v[9] = {h.pose.translation.x(), h.pose.translation.y(), h.pose.translation.z(), h.pose.rotation.x(),
                 h.pose.rotation.y(), h.pose.rotation.z(), h.pose.rotation.w(), h.stamp, double(h.num_levels)};
  uint64_t hash = Fnv1a(v, sizeof(v));
  hash = Fnv1a(&h.id, sizeof(h.id), hash);
  for (const EncodedBlob& b : put.blobs) {
    const uint8_t key[2] = {static_cast<uint8_t>(b.channel), static_cast<uint8_t>(b.level)};
    hash = Fnv1a(key, 2, hash);
    if (b.bytes.size() >= kBlobHeaderSize) hash = Fnv1a(b.bytes.data() + kBlobHeaderSize - 4, 4, hash);
  }
  return hash;
}

// Checks the 100-byte SQLite header against the file size, so that a truncated file is reported
// as DataLoss at Open rather than as a failure deep inside a later query.
Status CheckFileNotTruncated(const std::filesystem::path& path) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) return absl::UnavailableError("cannot stat " + path.string() + ": " + ec.message());
  if (size == 0) return absl::OkStatus();  // a fresh empty file: SQLite initialises it
  if (size < 100) return absl::DataLossError(path.string() + " is truncated (" + std::to_string(size) + " bytes)");
  std::ifstream in(path, std::ios::binary);
  unsigned char hdr[100];
  if (!in.read(reinterpret_cast<char*>(hdr), 100)) return absl::DataLossError("cannot read the header of " + path.string());
  if (std::memcmp(hdr, "SQLite format 3", 16) != 0) {
    return absl::DataLossError(path.string() + " is not a SQLite database (bad header)");
  }
  uint32_t page_size = (uint32_t(hdr[16]) << 8) | hdr[17];
  if (page_size == 1) page_size = 65536;
  const uint32_t pages = (uint32_t(hdr[28]) << 24) | (uint32_t(hdr[29]) << 16) | (uint32_t(hdr[30]) << 8) | hdr[31];
  if (uint64_t(page_size) * pages > size) {
    return absl::DataLossError(path.string() + " is truncated: its header describes " +
                               std::to_string(uint64_t(page_size) * pages) + " bytes, the file has " +
                               std::to_string(size));
  }
  return absl::OkStatus();
}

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

class SqliteIterator;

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
  Status SpheresInBoxOn(Connection& c, const Box3& box, std::vector<SphereHeader>* out);
  // Binds the parameters of TILE_BOX_WHERE for tile `k` and the map-frame `box`.
  void BindTileBox(sqlite3_stmt* s, TileKey k, const Box3& box) const;
  // (approximate distance to p, id) of indexed spheres in the box within max_dist of p.
  Status IndexCandidatesOn(Connection& c, const Box3& box, const Eigen::Vector3d& p, double max_dist,
                           std::vector<std::pair<double, SphereId>>* out);
  Status FillBlobInfo(Connection& c, SphereHeader* h);
  Result<std::vector<TileInfo>> TileQuery(Connection& c, const char* sql, const std::function<void(sqlite3_stmt*)>& bind);
  Status ApplyPut(Connection& c, const WriteBatch::Put& put, Revision rev, SphereId* id);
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
  // With the index: every sphere's header (no blob list) as stored, so Nearest reads no SQLite.
  mutable std::shared_mutex headers_mu_;
  std::unordered_map<SphereId, SphereHeader> headers_;

  std::mutex writer_mu_;
  int64_t batch_spheres_delta_ = 0;  // guarded by writer_mu_: count changes of the batch in flight
  int64_t batch_edges_delta_ = 0;
  std::unique_ptr<Connection> writer_;
  std::mutex pool_mu_;
  std::vector<std::unique_ptr<Connection>> idle_readers_;
  int open_readers_ = 0;
};

Lease::~Lease() {
  if (conn_) store_->Release(conn_, writer_);
}

Status SqliteMapStore::OpenConnection(Connection* c, bool writer) {
  int flags = (options_.read_only || !writer) ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE;
  if (writer && !options_.read_only && options_.create_if_missing) flags |= SQLITE_OPEN_CREATE;
  if (in_memory_) flags = SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE;
  SM_RETURN_IF_ERROR(c->Open(path_, flags));
  SQL_CALL(c->db(), sqlite3_busy_timeout(c->db(), 5000));
  SM_RETURN_IF_ERROR(c->Exec("PRAGMA foreign_keys = ON"));
  if (!in_memory_) {
    // Memory-mapped reads avoid a read() per page on the query path, and a larger page cache
    // keeps the R*Tree's upper levels resident (measured: docs/PERFORMANCE.md).
    SM_RETURN_IF_ERROR(c->Exec("PRAGMA mmap_size = " + std::to_string(options_.mmap_bytes)));
    SM_RETURN_IF_ERROR(c->Exec("PRAGMA cache_size = -" + std::to_string(options_.cache_kib_per_connection)));
  }
  if (!in_memory_ && writer && !options_.read_only) {
    SM_RETURN_IF_ERROR(c->Exec("PRAGMA journal_mode = WAL"));
    SM_RETURN_IF_ERROR(c->Exec("PRAGMA synchronous = NORMAL"));
  }
  return absl::OkStatus();
}

Status SqliteMapStore::Init() {
  if (!in_memory_) {
    std::error_code ec;
    const bool exists = std::filesystem::exists(path_, ec);
    if (exists && options_.error_if_exists) return absl::AlreadyExistsError("map file exists: " + path_);
    if (!exists && (!options_.create_if_missing || options_.read_only)) {
      return absl::NotFoundError("no map file at " + path_);
    }
    if (exists) SM_RETURN_IF_ERROR(CheckFileNotTruncated(path_));
  }
  writer_ = std::make_unique<Connection>();
  SM_RETURN_IF_ERROR(OpenConnection(writer_.get(), true));
  Connection& c = *writer_;
  int version = -1;
  {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("PRAGMA user_version"));
    StatementReset reset(s);
    SQL_CALL(c.db(), sqlite3_step(s));
    version = sqlite3_column_int(s, 0);
  }
  int tables = 0;
  {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("SELECT count(*) FROM sqlite_master"));
    StatementReset reset(s);
    SQL_CALL(c.db(), sqlite3_step(s));
    tables = sqlite3_column_int(s, 0);
  }
  if (version == 0) {
    if (tables != 0) return absl::FailedPreconditionError(path_ + " is a SQLite database but not a spheremap map");
    if (options_.read_only) return absl::FailedPreconditionError(path_ + " is empty and opened read-only");
    SM_RETURN_IF_ERROR(CreateSchema(c));
  } else if (version > kSchemaVersion) {
    return absl::FailedPreconditionError(path_ + " has schema version " + std::to_string(version) +
                                         ", newer than this build (" + std::to_string(kSchemaVersion) +
                                         "): upgrade spheremap");
  } else if (version < kSchemaVersion) {
    if (options_.read_only) return absl::FailedPreconditionError(path_ + " needs a schema migration; open it writable once");
    SM_RETURN_IF_ERROR(Migrate(c, version));
  }
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("SELECT tile_size FROM map_info WHERE singleton = 1"));
  StatementReset reset(s);
  if (sqlite3_step(s) != SQLITE_ROW) return absl::DataLossError(path_ + ": map_info row is missing");
  tile_size_ = sqlite3_column_double(s, 0);
  if (!(tile_size_ > 0)) return absl::DataLossError(path_ + ": invalid tile size in map_info");
  return absl::OkStatus();
}

Status SqliteMapStore::CreateSchema(Connection& c) {
  SM_RETURN_IF_ERROR(c.Exec("BEGIN IMMEDIATE"));
  auto fail = [&](Status st) {
    (void)c.Exec("ROLLBACK");
    return st;
  };
  for (const char* sql : kSchemaV1) {
    Status st = c.Exec(sql);
    if (!st.ok()) return fail(st);
  }
  for (const char* sql : kSchemaV2) {
    Status st = c.Exec(sql);
    if (!st.ok()) return fail(st);
  }
  auto s_or = c.Prepare(
      "INSERT INTO map_info(singleton, name, uuid, revision, tile_size, has_origin, origin_lat, origin_lon,"
      " origin_alt, created_unix, creator, min_x, min_y, min_z, max_x, max_y, max_z)"
      " VALUES (1, ?, ?, 0, ?, ?, ?, ?, ?, ?, ?, 1e300, 1e300, 1e300, -1e300, -1e300, -1e300)");
  if (!s_or.ok()) return fail(s_or.status());
  sqlite3_stmt* s = *s_or;
  {
    StatementReset reset(s);
    std::string name = options_.map_name;
    if (name.empty()) name = in_memory_ ? "map" : std::filesystem::path(path_).stem().string();
    const std::string uuid = NewUuid();
    sqlite3_bind_text(s, 1, name.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(s, 2, uuid.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_double(s, 3, options_.tile_size);
    sqlite3_bind_int(s, 4, options_.has_geodetic_origin ? 1 : 0);
    sqlite3_bind_double(s, 5, options_.origin_lat_deg);
    sqlite3_bind_double(s, 6, options_.origin_lon_deg);
    sqlite3_bind_double(s, 7, options_.origin_alt_m);
    sqlite3_bind_int64(s, 8, static_cast<int64_t>(std::time(nullptr)));
    sqlite3_bind_text(s, 9, options_.creator.c_str(), -1, SQLITE_TRANSIENT);
    const int rc = sqlite3_step(s);
    if (rc != SQLITE_DONE) return fail(SqliteStatus(c.db(), rc, "insert map_info", __FILE__, __LINE__));
  }
  Status st = c.Exec("PRAGMA user_version = " + std::to_string(kSchemaVersion));
  if (!st.ok()) return fail(st);
  return c.Exec("COMMIT");
}

Status SqliteMapStore::Migrate(Connection& c, int from_version) {
  // Forward migrations, one step per version (from_version -> from_version + 1), each in its own
  // transaction.
  for (int v = from_version; v < kSchemaVersion; ++v) {
    if (v != 1) return absl::FailedPreconditionError("no migration from schema version " + std::to_string(v));
    SM_RETURN_IF_ERROR(c.Exec("BEGIN IMMEDIATE"));
    Status st;
    for (const char* sql : kSchemaV2) {
      st = c.Exec(sql);
      if (!st.ok()) break;
    }
    if (st.ok()) st = c.Exec("PRAGMA user_version = 2");
    if (!st.ok()) {
      (void)c.Exec("ROLLBACK");
      return st;
    }
    SM_RETURN_IF_ERROR(c.Exec("COMMIT"));
  }
  return absl::OkStatus();
}

Result<Lease> SqliteMapStore::Writer() {
  writer_mu_.lock();
  return Lease(this, writer_.get(), true);
}

Result<Lease> SqliteMapStore::Reader() {
  if (in_memory_) return Writer();  // one private connection serves everything
  {
    std::lock_guard<std::mutex> lock(pool_mu_);
    if (!idle_readers_.empty()) {
      Connection* c = idle_readers_.back().release();
      idle_readers_.pop_back();
      return Lease(this, c, false);
    }
    ++open_readers_;
  }
  auto c = std::make_unique<Connection>();
  Status st = OpenConnection(c.get(), false);
  if (!st.ok()) {
    std::lock_guard<std::mutex> lock(pool_mu_);
    --open_readers_;
    return st;
  }
  return Lease(this, c.release(), false);
}

void SqliteMapStore::Release(Connection* c, bool writer) {
  if (writer) {
    writer_mu_.unlock();
    return;
  }
  std::lock_guard<std::mutex> lock(pool_mu_);
  if (static_cast<int>(idle_readers_.size()) < options_.max_readers) {
    idle_readers_.emplace_back(c);
  } else {
    --open_readers_;
    delete c;
  }
}

Result<MapInfo> SqliteMapStore::GetMapInfo() {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  MapInfo info;
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c->Prepare("SELECT name, uuid, revision, tile_size, has_origin, origin_lat, origin_lon, origin_alt,"
                                 " created_unix, creator, min_x, min_y, min_z, max_x, max_y, max_z,"
                                 " sphere_count, edge_count,"
                                 " (SELECT count(*) FROM tiles WHERE sphere_count > 0) FROM map_info"));
  StatementReset reset(s);
  const int rc = sqlite3_step(s);
  if (rc != SQLITE_ROW) return SqliteStatus(c->db(), rc == SQLITE_DONE ? SQLITE_CORRUPT : rc, "map_info", __FILE__, __LINE__);
  info.name = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
  info.uuid = reinterpret_cast<const char*>(sqlite3_column_text(s, 1));
  info.revision = sqlite3_column_int64(s, 2);
  info.tile_size = sqlite3_column_double(s, 3);
  info.has_geodetic_origin = sqlite3_column_int(s, 4) != 0;
  info.origin_lat_deg = sqlite3_column_double(s, 5);
  info.origin_lon_deg = sqlite3_column_double(s, 6);
  info.origin_alt_m = sqlite3_column_double(s, 7);
  info.created_unix = sqlite3_column_int64(s, 8);
  info.creator = reinterpret_cast<const char*>(sqlite3_column_text(s, 9));
  info.bounds.min = {sqlite3_column_double(s, 10), sqlite3_column_double(s, 11), sqlite3_column_double(s, 12)};
  info.bounds.max = {sqlite3_column_double(s, 13), sqlite3_column_double(s, 14), sqlite3_column_double(s, 15)};
  info.sphere_count = sqlite3_column_int64(s, 16);
  info.edge_count = sqlite3_column_int64(s, 17);
  info.tile_count = sqlite3_column_int64(s, 18);
  return info;
}

Status SqliteMapStore::UpdateMapInfo(const std::string& name, bool has_origin, double lat, double lon, double alt) {
  if (options_.read_only) return absl::FailedPreconditionError("map opened read-only");
  if (name.empty()) return absl::InvalidArgumentError("map name must not be empty");
  if (has_origin && !(std::isfinite(lat) && std::isfinite(lon) && std::isfinite(alt) && std::abs(lat) <= 90 &&
                      std::abs(lon) <= 180)) {
    return absl::InvalidArgumentError("geodetic origin out of range");
  }
  SM_ASSIGN_OR_RETURN(Lease c, Writer());
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c->Prepare("UPDATE map_info SET name = ?, has_origin = ?, origin_lat = ?, origin_lon = ?,"
                                 " origin_alt = ?, revision = revision + 1"));
  StatementReset reset(s);
  sqlite3_bind_text(s, 1, name.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_int(s, 2, has_origin);
  sqlite3_bind_double(s, 3, lat);
  sqlite3_bind_double(s, 4, lon);
  sqlite3_bind_double(s, 5, alt);
  SQL_CALL(c->db(), sqlite3_step(s));
  return absl::OkStatus();
}

Status SqliteMapStore::TouchTile(Connection& c, TileKey key, Revision rev, uint64_t hash_xor, int count_delta,
                                 int64_t* tile_id) {
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c.Prepare("INSERT INTO tiles(tx, ty, revision, content_hash, sphere_count) VALUES (?, ?, ?, ?, ?)"
                                " ON CONFLICT(tx, ty) DO UPDATE SET revision = excluded.revision,"
                                " content_hash = (content_hash | excluded.content_hash) - (content_hash & excluded.content_hash),"
                                " sphere_count = sphere_count + excluded.sphere_count RETURNING id"));
  StatementReset reset(s);
  sqlite3_bind_int(s, 1, key.tx);
  sqlite3_bind_int(s, 2, key.ty);
  sqlite3_bind_int64(s, 3, rev);
  sqlite3_bind_int64(s, 4, static_cast<int64_t>(hash_xor));
  sqlite3_bind_int(s, 5, count_delta);
  const int rc = sqlite3_step(s);
  if (rc != SQLITE_ROW) return SqliteStatus(c.db(), rc, "upsert tile", __FILE__, __LINE__);
  if (tile_id) *tile_id = sqlite3_column_int64(s, 0);
  return absl::OkStatus();
}

Status SqliteMapStore::DetachSphere(Connection& c, SphereId id, Revision rev, bool* found) {
  int tx = 0, ty = 0;
  uint64_t hash = 0;
  {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("SELECT t.tx, t.ty, s.content_hash FROM spheres s JOIN tiles t"
                                                    " ON t.id = s.tile_id WHERE s.id = ?"));
    StatementReset reset(s);
    sqlite3_bind_int64(s, 1, id);
    const int rc = sqlite3_step(s);
    *found = rc == SQLITE_ROW;
    if (rc == SQLITE_DONE) return absl::OkStatus();
    if (rc != SQLITE_ROW) return SqliteStatus(c.db(), rc, "find sphere", __FILE__, __LINE__);
    tx = sqlite3_column_int(s, 0);
    ty = sqlite3_column_int(s, 1);
    hash = static_cast<uint64_t>(sqlite3_column_int64(s, 2));
  }
  for (const char* sql : {"DELETE FROM sphere_index WHERE id = ?", "DELETE FROM blobs WHERE sphere_id = ?"}) {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare(sql));
    StatementReset reset(s);
    sqlite3_bind_int64(s, 1, id);
    SQL_CALL(c.db(), sqlite3_step(s));
  }
  return TouchTile(c, {tx, ty}, rev, hash, -1, nullptr);
}

Status SqliteMapStore::RemoveSphere(Connection& c, SphereId id, Revision rev) {
  bool found = false;
  SM_RETURN_IF_ERROR(DetachSphere(c, id, rev, &found));
  if (!found) return absl::NotFoundError("unknown sphere " + std::to_string(id));
  {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("SELECT count(*) FROM edges WHERE from_id = ?1 OR to_id = ?1"));
    StatementReset reset(s);
    sqlite3_bind_int64(s, 1, id);
    SQL_CALL(c.db(), sqlite3_step(s));
    batch_edges_delta_ -= sqlite3_column_int64(s, 0);
  }
  --batch_spheres_delta_;
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("DELETE FROM spheres WHERE id = ?"));  // cascades to edges
  StatementReset reset(s);
  sqlite3_bind_int64(s, 1, id);
  SQL_CALL(c.db(), sqlite3_step(s));
  return absl::OkStatus();
}

Status SqliteMapStore::ApplyPut(Connection& c, const WriteBatch::Put& put, Revision rev, SphereId* id_out) {
  SphereHeader h = put.header;
  if (h.id != kInvalidSphereId) {
    // Replace: drop the old blobs, index entry and tile membership; the row is updated in place
    // so that the sphere's edges survive.
    bool found = false;
    SM_RETURN_IF_ERROR(DetachSphere(c, h.id, rev, &found));
    if (!found) ++batch_spheres_delta_;
  } else {
    ++batch_spheres_delta_;
  }
  const TileKey key = TileOfPosition(h.pose.translation, tile_size_);
  const uint64_t hash = SphereHash(put);
  int64_t tile_id = 0;
  SM_RETURN_IF_ERROR(TouchTile(c, key, rev, hash, 1, &tile_id));
  {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                        c.Prepare("INSERT INTO spheres(id, tile_id, x, y, z, qx, qy, qz, qw, stamp, camera_kind, width,"
                                  " height, fx, fy, cx, cy, num_levels, provenance, revision, content_hash)"
                                  " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
                                  " ON CONFLICT(id) DO UPDATE SET tile_id = excluded.tile_id, x = excluded.x,"
                                  " y = excluded.y, z = excluded.z, qx = excluded.qx, qy = excluded.qy,"
                                  " qz = excluded.qz, qw = excluded.qw, stamp = excluded.stamp,"
                                  " camera_kind = excluded.camera_kind, width = excluded.width,"
                                  " height = excluded.height, fx = excluded.fx, fy = excluded.fy, cx = excluded.cx,"
                                  " cy = excluded.cy, num_levels = excluded.num_levels,"
                                  " provenance = excluded.provenance, revision = excluded.revision,"
                                  " content_hash = excluded.content_hash"));
    StatementReset reset(s);
    if (h.id == kInvalidSphereId) sqlite3_bind_null(s, 1); else sqlite3_bind_int64(s, 1, h.id);
    sqlite3_bind_int64(s, 2, tile_id);
    const Eigen::Vector3d& t = h.pose.translation;
    const Eigen::Quaterniond q = h.pose.rotation.normalized();
    const double v[8] = {t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w(), h.stamp};
    for (int i = 0; i < 8; ++i) sqlite3_bind_double(s, 3 + i, v[i]);
    sqlite3_bind_int(s, 11, static_cast<int>(h.camera.kind));
    sqlite3_bind_int(s, 12, h.camera.width);
    sqlite3_bind_int(s, 13, h.camera.height);
    sqlite3_bind_double(s, 14, h.camera.fx);
    sqlite3_bind_double(s, 15, h.camera.fy);
    sqlite3_bind_double(s, 16, h.camera.cx);
    sqlite3_bind_double(s, 17, h.camera.cy);
    sqlite3_bind_int(s, 18, h.num_levels);
    sqlite3_bind_text(s, 19, h.provenance.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_int64(s, 20, rev);
    sqlite3_bind_int64(s, 21, static_cast<int64_t>(hash));
    SQL_CALL(c.db(), sqlite3_step(s));
  }
  const SphereId id = h.id != kInvalidSphereId ? h.id : sqlite3_last_insert_rowid(c.db());
  {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("INSERT INTO sphere_index VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"));
    StatementReset reset(s);
    const double lx = h.pose.translation.x() - key.tx * tile_size_;
    const double ly = h.pose.translation.y() - key.ty * tile_size_;
    const double ox = key.tx * tile_size_, oy = key.ty * tile_size_;
    const double vals[10] = {ox, ox, oy, oy, lx, lx, ly, ly,
                             h.pose.translation.z(), h.pose.translation.z()};
    sqlite3_bind_int64(s, 1, id);
    for (int i = 0; i < 10; ++i) sqlite3_bind_double(s, 2 + i, vals[i]);
    SQL_CALL(c.db(), sqlite3_step(s));
  }
  for (const EncodedBlob& b : put.blobs) {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                        c.Prepare("INSERT INTO blobs(sphere_id, channel, level, codec, size, data) VALUES (?, ?, ?, ?, ?, ?)"));
    StatementReset reset(s);
    sqlite3_bind_int64(s, 1, id);
    sqlite3_bind_int(s, 2, static_cast<int>(b.channel));
    sqlite3_bind_int(s, 3, b.level);
    sqlite3_bind_int(s, 4, static_cast<uint8_t>(b.bytes[5]));
    sqlite3_bind_int64(s, 5, static_cast<int64_t>(b.bytes.size()));
    sqlite3_bind_blob64(s, 6, b.bytes.data(), b.bytes.size(), SQLITE_STATIC);
    SQL_CALL(c.db(), sqlite3_step(s));
  }
  *id_out = id;
  return absl::OkStatus();
}

Result<WriteResult> SqliteMapStore::Write(const WriteBatch& batch) {
  if (options_.read_only) return absl::FailedPreconditionError("map opened read-only");
  for (const auto& put : batch.puts()) SM_RETURN_IF_ERROR(ValidatePut(put));
  for (const Edge& e : batch.edges()) {
    if (!e.from_T_to.IsValid()) return absl::InvalidArgumentError("edge pose is not finite or not unit");
    if (!e.information.allFinite()) return absl::InvalidArgumentError("edge information is not finite");
    if (e.from <= 0 || e.to <= 0) return absl::InvalidArgumentError("edge ends must be sphere ids > 0");
  }
  SM_ASSIGN_OR_RETURN(Lease c, Writer());
  SM_RETURN_IF_ERROR(c->Exec("BEGIN IMMEDIATE"));
  WriteResult result;
  batch_spheres_delta_ = 0;
  batch_edges_delta_ = 0;
  auto run = [&]() -> Status {
    {
      SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("UPDATE map_info SET revision = revision + 1 RETURNING revision"));
      StatementReset reset(s);
      if (sqlite3_step(s) != SQLITE_ROW) return absl::DataLossError("map_info row is missing");
      result.revision = sqlite3_column_int64(s, 0);
    }
    for (SphereId id : batch.deletes()) SM_RETURN_IF_ERROR(RemoveSphere(*c, id, result.revision));
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = Eigen::Vector3d::Constant(-1e300);
    for (const auto& put : batch.puts()) {
      SphereId id = 0;
      SM_RETURN_IF_ERROR(ApplyPut(*c, put, result.revision, &id));
      result.sphere_ids.push_back(id);
      lo = lo.cwiseMin(put.header.pose.translation);
      hi = hi.cwiseMax(put.header.pose.translation);
    }
    if (!batch.puts().empty()) {
      // Bounds only grow (deletes leave them conservative, which Nearest tolerates).
      SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                          c->Prepare("UPDATE map_info SET min_x = min(min_x, ?1), min_y = min(min_y, ?2),"
                                     " min_z = min(min_z, ?3), max_x = max(max_x, ?4), max_y = max(max_y, ?5),"
                                     " max_z = max(max_z, ?6)"));
      StatementReset reset(s);
      for (int i = 0; i < 3; ++i) {
        sqlite3_bind_double(s, 1 + i, lo[i]);
        sqlite3_bind_double(s, 4 + i, hi[i]);
      }
      SQL_CALL(c->db(), sqlite3_step(s));
    }
    for (const Edge& e : batch.edges()) {
      // An edge with the id of an existing one replaces it (re-uploading a map is idempotent).
      bool replaced = false;
      if (e.id != kInvalidEdgeId) {
        SM_ASSIGN_OR_RETURN(sqlite3_stmt * del, c->Prepare("DELETE FROM edges WHERE id = ?"));
        StatementReset reset_del(del);
        sqlite3_bind_int64(del, 1, e.id);
        SQL_CALL(c->db(), sqlite3_step(del));
        replaced = sqlite3_changes(c->db()) > 0;
      }
      SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                          c->Prepare("INSERT INTO edges(id, from_id, to_id, kind, x, y, z, qx, qy, qz, qw, information)"
                                     " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"));
      StatementReset reset(s);
      if (e.id == kInvalidEdgeId) sqlite3_bind_null(s, 1); else sqlite3_bind_int64(s, 1, e.id);
      sqlite3_bind_int64(s, 2, e.from);
      sqlite3_bind_int64(s, 3, e.to);
      sqlite3_bind_int(s, 4, static_cast<int>(e.kind));
      const Eigen::Quaterniond q = e.from_T_to.rotation.normalized();
      const double v[7] = {e.from_T_to.translation.x(), e.from_T_to.translation.y(), e.from_T_to.translation.z(),
                           q.x(), q.y(), q.z(), q.w()};
      for (int i = 0; i < 7; ++i) sqlite3_bind_double(s, 5 + i, v[i]);
      sqlite3_bind_blob(s, 12, e.information.data(), 36 * 8, SQLITE_STATIC);
      const int rc = sqlite3_step(s);
      if (rc == SQLITE_CONSTRAINT_FOREIGNKEY || (rc & 0xff) == SQLITE_CONSTRAINT) {
        return absl::InvalidArgumentError("edge " + std::to_string(e.from) + " -> " + std::to_string(e.to) +
                                          " refers to an unknown sphere");
      }
      if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "insert edge", __FILE__, __LINE__);
      result.edge_ids.push_back(sqlite3_last_insert_rowid(c->db()));
      if (!replaced) ++batch_edges_delta_;
    }
    // Exact counts, kept in map_info so that GetMapInfo never scans the tables.
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                        c->Prepare("UPDATE map_info SET sphere_count = sphere_count + ?, edge_count = edge_count + ?"));
    StatementReset reset(s);
    sqlite3_bind_int64(s, 1, batch_spheres_delta_);
    sqlite3_bind_int64(s, 2, batch_edges_delta_);
    SQL_CALL(c->db(), sqlite3_step(s));
    return absl::OkStatus();
  };
  Status st = run();
  if (!st.ok()) {
    (void)c->Exec("ROLLBACK");
    return st;
  }
  SM_RETURN_IF_ERROR(c->Exec("COMMIT"));
  if (index_ready_) {
    // Still under the writer lease: the headers are read back as stored (exactly what a read
    // returns), then the index and the header cache take them over.
    std::vector<SphereHeader> written;
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                        c->Prepare("SELECT " SPHERE_COLUMNS " FROM spheres s JOIN tiles t ON t.id = s.tile_id WHERE s.id = ?"));
    for (SphereId id : result.sphere_ids) {
      StatementReset reset(s);
      sqlite3_bind_int64(s, 1, id);
      if (sqlite3_step(s) == SQLITE_ROW) written.push_back(ReadSphereRow(s));
    }
    std::unique_lock<std::shared_mutex> lock(headers_mu_);
    for (SphereId id : batch.deletes()) {
      index_->Erase(id);
      headers_.erase(id);
    }
    for (SphereHeader& h : written) {
      index_->Upsert(h.id, h.pose.translation);
      headers_[h.id] = std::move(h);
    }
  }
  return result;
}

Status SqliteMapStore::EnsureIndex() {
  std::call_once(index_once_, [this] {
    auto build = [this]() -> Status {
      // Built under the writer lease (no write can slip between the scan and the index taking
      // over), or on a reader for a read-only map.
      SM_ASSIGN_OR_RETURN(Lease c, options_.read_only ? Reader() : Writer());
      ReadTransaction txn(*c);
      auto index = std::make_unique<PositionIndex>(tile_size_ / 4);
      SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                          c->Prepare("SELECT " SPHERE_COLUMNS " FROM spheres s JOIN tiles t ON t.id = s.tile_id"));
      StatementReset reset(s);
      std::unordered_map<SphereId, SphereHeader> headers;
      int rc;
      while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
        SphereHeader h = ReadSphereRow(s);
        index->Upsert(h.id, h.pose.translation);
        headers.emplace(h.id, std::move(h));
      }
      if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "build position index", __FILE__, __LINE__);
      {
        std::unique_lock<std::shared_mutex> lock(headers_mu_);
        headers_ = std::move(headers);
      }
      index_ = std::move(index);
      index_ready_ = true;
      return absl::OkStatus();
    };
    index_status_ = build();
  });
  return index_status_;
}

Status SqliteMapStore::FillBlobInfo(Connection& c, SphereHeader* h) {
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c.Prepare("SELECT channel, level, codec, size FROM blobs WHERE sphere_id = ? ORDER BY channel, level"));
  StatementReset reset(s);
  sqlite3_bind_int64(s, 1, h->id);
  h->blobs.clear();
  int rc;
  while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
    BlobInfo b;
    b.channel = static_cast<Channel>(sqlite3_column_int(s, 0));
    b.level = sqlite3_column_int(s, 1);
    b.codec = static_cast<uint8_t>(sqlite3_column_int(s, 2));
    b.bytes = sqlite3_column_int64(s, 3);
    h->blobs.push_back(b);
  }
  if (rc != SQLITE_DONE) return SqliteStatus(c.db(), rc, "list blobs", __FILE__, __LINE__);
  return absl::OkStatus();
}

Result<SphereHeader> SqliteMapStore::GetSphereHeader(SphereId id) {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c->Prepare("SELECT " SPHERE_COLUMNS " FROM spheres s JOIN tiles t ON t.id = s.tile_id WHERE s.id = ?"));
  SphereHeader h;
  {
    StatementReset reset(s);
    sqlite3_bind_int64(s, 1, id);
    const int rc = sqlite3_step(s);
    if (rc == SQLITE_DONE) return absl::NotFoundError("unknown sphere " + std::to_string(id));
    if (rc != SQLITE_ROW) return SqliteStatus(c->db(), rc, "get sphere", __FILE__, __LINE__);
    h = ReadSphereRow(s);
  }
  SM_RETURN_IF_ERROR(FillBlobInfo(*c, &h));
  return h;
}

Result<std::string> SqliteMapStore::GetBlob(SphereId id, Channel channel, int level) {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c->Prepare("SELECT data FROM blobs WHERE sphere_id = ? AND channel = ? AND level = ?"));
  StatementReset reset(s);
  sqlite3_bind_int64(s, 1, id);
  sqlite3_bind_int(s, 2, static_cast<int>(channel));
  sqlite3_bind_int(s, 3, level);
  const int rc = sqlite3_step(s);
  if (rc == SQLITE_ROW) {
    const auto* p = static_cast<const char*>(sqlite3_column_blob(s, 0));
    return std::string(p ? p : "", sqlite3_column_bytes(s, 0));
  }
  if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "get blob", __FILE__, __LINE__);
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * e, c->Prepare("SELECT 1 FROM spheres WHERE id = ?"));
  StatementReset reset2(e);
  sqlite3_bind_int64(e, 1, id);
  if (sqlite3_step(e) != SQLITE_ROW) return absl::NotFoundError("unknown sphere " + std::to_string(id));
  return absl::NotFoundError("sphere " + std::to_string(id) + " has no " + ChannelName(channel) + " blob at level " +
                             std::to_string(level));
}

// Tile keys of a box's corners, clamped to the representable tile range (boxes may be huge).
std::pair<TileKey, TileKey> TileRange(const Box3& box, double tile_size) {
  const double lim = 2e9 * tile_size;
  const Eigen::Vector3d lo = box.min.cwiseMax(Eigen::Vector3d::Constant(-lim));
  const Eigen::Vector3d hi = box.max.cwiseMin(Eigen::Vector3d::Constant(lim));
  return {TileOfPosition(lo, tile_size), TileOfPosition(hi, tile_size)};
}

void SqliteMapStore::BindTileBox(sqlite3_stmt* s, TileKey k, const Box3& box) const {
  const double ox = k.tx * tile_size_, oy = k.ty * tile_size_;
  // Clamp to the tile (plus a margin for float32 rounding) to keep the bound values small.
  const double m = 1.0;
  sqlite3_bind_double(s, 1, ox);
  sqlite3_bind_double(s, 2, oy);
  sqlite3_bind_double(s, 3, std::max(box.min.x() - ox, -m));
  sqlite3_bind_double(s, 4, std::min(box.max.x() - ox, tile_size_ + m));
  sqlite3_bind_double(s, 5, std::max(box.min.y() - oy, -m));
  sqlite3_bind_double(s, 6, std::min(box.max.y() - oy, tile_size_ + m));
  sqlite3_bind_double(s, 7, std::max(box.min.z(), -3e38));
  sqlite3_bind_double(s, 8, std::min(box.max.z(), 3e38));
  sqlite3_bind_double(s, 9, tile_size_ * 0.5);
}

Status SqliteMapStore::SpheresInBoxOn(Connection& c, const Box3& box, std::vector<SphereHeader>* out) {
  const auto [lo, hi] = TileRange(box, tile_size_);
  // Existing tiles in the range first, so that a huge box costs what the map holds, not its area.
  std::vector<TileKey> tiles;
  {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("SELECT tx, ty FROM tiles WHERE tx BETWEEN ? AND ? AND"
                                                    " ty BETWEEN ? AND ? AND sphere_count > 0"));
    StatementReset reset(s);
    sqlite3_bind_int(s, 1, lo.tx);
    sqlite3_bind_int(s, 2, hi.tx);
    sqlite3_bind_int(s, 3, lo.ty);
    sqlite3_bind_int(s, 4, hi.ty);
    int rc;
    while ((rc = sqlite3_step(s)) == SQLITE_ROW) tiles.push_back({sqlite3_column_int(s, 0), sqlite3_column_int(s, 1)});
    if (rc != SQLITE_DONE) return SqliteStatus(c.db(), rc, "tiles in box", __FILE__, __LINE__);
  }
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c.Prepare("SELECT " SPHERE_COLUMNS " FROM sphere_index r JOIN spheres s ON s.id = r.id"
                                " JOIN tiles t ON t.id = s.tile_id"
                                " WHERE " TILE_BOX_WHERE("r.")));
  for (const TileKey& k : tiles) {
    StatementReset reset(s);
    BindTileBox(s, k, box);
    int rc;
    while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
      SphereHeader h = ReadSphereRow(s);
      if (box.Contains(h.pose.translation)) out->push_back(std::move(h));
    }
    if (rc != SQLITE_DONE) return SqliteStatus(c.db(), rc, "spheres in box", __FILE__, __LINE__);
  }
  return absl::OkStatus();
}

Result<std::vector<SphereHeader>> SqliteMapStore::SpheresInBox(const Box3& box) {
  if (!box.IsValid()) return absl::InvalidArgumentError("box is not finite or has min > max");
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  std::vector<SphereHeader> out;
  SM_RETURN_IF_ERROR(SpheresInBoxOn(*c, box, &out));
  std::sort(out.begin(), out.end(), [](const SphereHeader& a, const SphereHeader& b) { return a.id < b.id; });
  for (auto& h : out) SM_RETURN_IF_ERROR(FillBlobInfo(*c, &h));
  return out;
}

Result<std::vector<Neighbor>> SqliteMapStore::Nearest(const Eigen::Vector3d& p, int k, double radius) {
  if (!p.allFinite()) return absl::InvalidArgumentError("query position is not finite");
  if (k <= 0) return absl::InvalidArgumentError("k must be positive");
  if (!(radius > 0)) return absl::InvalidArgumentError("radius must be positive");
  if (options_.memory_index && !in_memory_) {
    SM_RETURN_IF_ERROR(EnsureIndex());
    const auto cand = index_->Nearest(p, k, radius);
    std::vector<Neighbor> hits;
    if (cand.empty()) return hits;
    std::shared_lock<std::shared_mutex> lock(headers_mu_);
    for (const auto& [d, id] : cand) {
      auto it = headers_.find(id);
      if (it == headers_.end()) continue;  // deleted since the index answered
      hits.push_back({it->second, d});
    }
    return hits;
  }
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  // Farthest distance at which a sphere can exist, from the map bounds: read only when the
  // first search box does not already hold k spheres (most queries in a mapped area).
  auto reach_of_map = [&]() -> Result<double> {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT min_x, min_y, min_z, max_x, max_y, max_z FROM map_info"));
    StatementReset reset(s);
    if (sqlite3_step(s) != SQLITE_ROW) return absl::DataLossError("map_info row is missing");
    const Eigen::Vector3d mn(sqlite3_column_double(s, 0), sqlite3_column_double(s, 1), sqlite3_column_double(s, 2));
    const Eigen::Vector3d mx(sqlite3_column_double(s, 3), sqlite3_column_double(s, 4), sqlite3_column_double(s, 5));
    if ((mn.array() > mx.array()).any()) return -1.0;  // empty map
    return (p.cwiseMax(mx) - p.cwiseMin(mn)).norm() + 1e-6;
  };
  double limit = radius;
  bool limit_known = false;
  // Candidates come from the index alone (id and float32 box, no row reads); only the final k
  // rows are read. kEps bounds the float32 error of an indexed position (tile-relative x and y,
  // absolute z), so that the exact order is decided on the exact doubles.
  constexpr double kEps = 1e-3;
  double r = std::min(radius, tile_size_ * 0.25);
  std::vector<std::pair<double, SphereId>> cand;
  while (true) {
    cand.clear();
    Box3 box;
    box.min = p.array() - r;
    box.max = p.array() + r;
    SM_RETURN_IF_ERROR(IndexCandidatesOn(*c, box, p, r + kEps, &cand));
    int64_t sure = 0;
    for (const auto& cd : cand) sure += cd.first <= r - kEps;
    if (sure >= k || r >= limit) break;
    if (!limit_known) {
      SM_ASSIGN_OR_RETURN(const double reach, reach_of_map());
      if (reach < 0) return std::vector<Neighbor>{};
      limit = std::min(radius, reach);
      limit_known = true;
      if (r >= limit) break;
    }
    r = std::min(limit, r * 4.0);
  }
  std::sort(cand.begin(), cand.end());
  std::vector<Neighbor> hits;
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c->Prepare("SELECT " SPHERE_COLUMNS " FROM spheres s JOIN tiles t ON t.id = s.tile_id WHERE s.id = ?"));
  const double cutoff = cand.size() > size_t(k) ? cand[k - 1].first + 2 * kEps : 1e300;
  for (const auto& [approx, id] : cand) {
    if (approx > cutoff) break;
    StatementReset reset(s);
    sqlite3_bind_int64(s, 1, id);
    const int rc = sqlite3_step(s);
    if (rc != SQLITE_ROW) return SqliteStatus(c->db(), rc == SQLITE_DONE ? SQLITE_CORRUPT : rc, "index entry without sphere", __FILE__, __LINE__);
    SphereHeader h = ReadSphereRow(s);
    const double d = (h.pose.translation - p).norm();
    if (d <= r && d <= radius) hits.push_back({std::move(h), d});
  }
  std::sort(hits.begin(), hits.end(), [](const Neighbor& a, const Neighbor& b) {
    return a.distance != b.distance ? a.distance < b.distance : a.header.id < b.header.id;
  });
  if (static_cast<int>(hits.size()) > k) hits.resize(k);
  return hits;
}

Status SqliteMapStore::IndexCandidatesOn(Connection& c, const Box3& box, const Eigen::Vector3d& p, double max_dist,
                                         std::vector<std::pair<double, SphereId>>* out) {
  const auto [lo, hi] = TileRange(box, tile_size_);
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c.Prepare("SELECT id, x0, x1, y0, y1, z0, z1 FROM sphere_index r WHERE " TILE_BOX_WHERE("r.")));
  for (int32_t tx = lo.tx; tx <= hi.tx; ++tx) {
    for (int32_t ty = lo.ty; ty <= hi.ty; ++ty) {
      StatementReset reset(s);
      const double ox = tx * tile_size_, oy = ty * tile_size_;
      BindTileBox(s, {tx, ty}, box);
      int rc;
      while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
        const Eigen::Vector3d q(ox + 0.5 * (sqlite3_column_double(s, 1) + sqlite3_column_double(s, 2)),
                                oy + 0.5 * (sqlite3_column_double(s, 3) + sqlite3_column_double(s, 4)),
                                0.5 * (sqlite3_column_double(s, 5) + sqlite3_column_double(s, 6)));
        const double d = (q - p).norm();
        if (d <= max_dist) out->push_back({d, sqlite3_column_int64(s, 0)});
      }
      if (rc != SQLITE_DONE) return SqliteStatus(c.db(), rc, "index candidates", __FILE__, __LINE__);
    }
  }
  return absl::OkStatus();
}

Result<std::vector<TileInfo>> SqliteMapStore::TileQuery(Connection& c, const char* sql,
                                                        const std::function<void(sqlite3_stmt*)>& bind) {
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare(sql));
  StatementReset reset(s);
  bind(s);
  std::vector<TileInfo> out;
  int rc;
  while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
    TileInfo t;
    t.key = {sqlite3_column_int(s, 0), sqlite3_column_int(s, 1)};
    t.revision = sqlite3_column_int64(s, 2);
    t.content_hash = static_cast<uint64_t>(sqlite3_column_int64(s, 3));
    t.sphere_count = sqlite3_column_int64(s, 4);
    t.origin = {t.key.tx * tile_size_, t.key.ty * tile_size_};
    out.push_back(t);
  }
  if (rc != SQLITE_DONE) return SqliteStatus(c.db(), rc, "tile query", __FILE__, __LINE__);
  return out;
}

Result<std::vector<TileInfo>> SqliteMapStore::TilesInBox(const Box3& box) {
  if (!box.IsValid()) return absl::InvalidArgumentError("box is not finite or has min > max");
  const auto [lo, hi] = TileRange(box, tile_size_);
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  return TileQuery(*c,
                   "SELECT tx, ty, revision, content_hash, sphere_count FROM tiles WHERE tx BETWEEN ? AND ?"
                   " AND ty BETWEEN ? AND ? AND sphere_count > 0 ORDER BY tx, ty",
                   [&](sqlite3_stmt* s) {
                     sqlite3_bind_int(s, 1, lo.tx);
                     sqlite3_bind_int(s, 2, hi.tx);
                     sqlite3_bind_int(s, 3, lo.ty);
                     sqlite3_bind_int(s, 4, hi.ty);
                   });
}

Result<TileInfo> SqliteMapStore::GetTile(TileKey key) {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  SM_ASSIGN_OR_RETURN(auto tiles, TileQuery(*c,
                                            "SELECT tx, ty, revision, content_hash, sphere_count FROM tiles"
                                            " WHERE tx = ? AND ty = ? AND sphere_count > 0",
                                            [&](sqlite3_stmt* s) {
                                              sqlite3_bind_int(s, 1, key.tx);
                                              sqlite3_bind_int(s, 2, key.ty);
                                            }));
  if (tiles.empty()) {
    return absl::NotFoundError("no tile (" + std::to_string(key.tx) + ", " + std::to_string(key.ty) + ")");
  }
  return tiles[0];
}

Result<std::vector<TileInfo>> SqliteMapStore::TilesChangedSince(Revision since) {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  return TileQuery(*c,
                   "SELECT tx, ty, revision, content_hash, sphere_count FROM tiles WHERE revision > ?"
                   " ORDER BY revision, tx, ty",
                   [&](sqlite3_stmt* s) { sqlite3_bind_int64(s, 1, since); });
}

Result<std::vector<SphereHeader>> SqliteMapStore::SpheresOfTile(TileKey key) {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT " SPHERE_COLUMNS " FROM tiles t JOIN spheres s ON s.tile_id = t.id"
                                                   " WHERE t.tx = ? AND t.ty = ? ORDER BY s.id"));
  StatementReset reset(s);
  sqlite3_bind_int(s, 1, key.tx);
  sqlite3_bind_int(s, 2, key.ty);
  std::vector<SphereHeader> out;
  int rc;
  while ((rc = sqlite3_step(s)) == SQLITE_ROW) out.push_back(ReadSphereRow(s));
  if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "spheres of tile", __FILE__, __LINE__);
  if (out.empty()) {
    return absl::NotFoundError("no tile (" + std::to_string(key.tx) + ", " + std::to_string(key.ty) + ")");
  }
  for (auto& h : out) SM_RETURN_IF_ERROR(FillBlobInfo(*c, &h));
  return out;
}

Result<Edge> SqliteMapStore::GetEdge(EdgeId id) {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT id, from_id, to_id, kind, x, y, z, qx, qy, qz, qw, information"
                                                   " FROM edges WHERE id = ?"));
  StatementReset reset(s);
  sqlite3_bind_int64(s, 1, id);
  const int rc = sqlite3_step(s);
  if (rc == SQLITE_DONE) return absl::NotFoundError("unknown edge " + std::to_string(id));
  if (rc != SQLITE_ROW) return SqliteStatus(c->db(), rc, "get edge", __FILE__, __LINE__);
  return ReadEdgeRow(s);
}

Result<std::vector<Edge>> SqliteMapStore::EdgesOf(SphereId id) {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT id, from_id, to_id, kind, x, y, z, qx, qy, qz, qw, information"
                                                   " FROM edges WHERE from_id = ?1 OR to_id = ?1 ORDER BY id"));
  StatementReset reset(s);
  sqlite3_bind_int64(s, 1, id);
  std::vector<Edge> out;
  int rc;
  while ((rc = sqlite3_step(s)) == SQLITE_ROW) out.push_back(ReadEdgeRow(s));
  if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "edges of", __FILE__, __LINE__);
  return out;
}

Result<Graph> SqliteMapStore::GraphInBox(const Box3& box) {
  if (!box.IsValid()) return absl::InvalidArgumentError("box is not finite or has min > max");
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  Graph g;
  SM_RETURN_IF_ERROR(SpheresInBoxOn(*c, box, &g.spheres));
  std::sort(g.spheres.begin(), g.spheres.end(), [](const auto& a, const auto& b) { return a.id < b.id; });
  for (auto& h : g.spheres) SM_RETURN_IF_ERROR(FillBlobInfo(*c, &h));
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT id, from_id, to_id, kind, x, y, z, qx, qy, qz, qw, information"
                                                   " FROM edges WHERE from_id = ?1 OR to_id = ?1"));
  std::vector<Edge> edges;
  for (const auto& h : g.spheres) {
    StatementReset reset(s);
    sqlite3_bind_int64(s, 1, h.id);
    int rc;
    while ((rc = sqlite3_step(s)) == SQLITE_ROW) edges.push_back(ReadEdgeRow(s));
    if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "graph edges", __FILE__, __LINE__);
  }
  std::sort(edges.begin(), edges.end(), [](const Edge& a, const Edge& b) { return a.id < b.id; });
  for (size_t i = 0; i < edges.size(); ++i) {
    if (i == 0 || edges[i].id != edges[i - 1].id) g.edges.push_back(edges[i]);
  }
  return g;
}

Result<std::vector<SphereHeader>> SqliteMapStore::ScanFrom(SphereId from, int limit) {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT " SPHERE_COLUMNS " FROM spheres s JOIN tiles t ON t.id = s.tile_id"
                                                   " WHERE s.id >= ? ORDER BY s.id LIMIT ?"));
  std::vector<SphereHeader> out;
  {
    StatementReset reset(s);
    sqlite3_bind_int64(s, 1, from);
    sqlite3_bind_int(s, 2, limit);
    int rc;
    while ((rc = sqlite3_step(s)) == SQLITE_ROW) out.push_back(ReadSphereRow(s));
    if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "scan spheres", __FILE__, __LINE__);
  }
  for (auto& h : out) SM_RETURN_IF_ERROR(FillBlobInfo(*c, &h));
  return out;
}

class SqliteIterator final : public SphereIterator {
 public:
  explicit SqliteIterator(SqliteMapStore* store) : store_(store) {}
  bool Valid() const override { return status_.ok() && pos_ < batch_.size(); }
  void SeekToFirst() override { Seek(std::numeric_limits<SphereId>::min()); }
  void Seek(SphereId id) override { Load(id); }
  void Next() override {
    if (++pos_ >= batch_.size() && !batch_.empty() && batch_.size() == kBatch) Load(batch_.back().id + 1);
  }
  const SphereHeader& header() const override { return batch_[pos_]; }
  Status status() const override { return status_; }

 private:
  static constexpr size_t kBatch = 256;
  void Load(SphereId from) {
    pos_ = 0;
    auto r = store_->ScanFrom(from, kBatch);
    if (!r.ok()) {
      status_ = r.status();
      batch_.clear();
      return;
    }
    batch_ = std::move(*r);
  }
  SqliteMapStore* store_;
  std::vector<SphereHeader> batch_;
  size_t pos_ = 0;
  Status status_;
};

Result<MapStats> SqliteMapStore::GetStats() {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  MapStats stats;
  {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT channel, level, codec, count(*), sum(size) FROM blobs"
                                                     " GROUP BY channel, level, codec ORDER BY channel, level, codec"));
    StatementReset reset(s);
    int rc;
    while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
      ChannelStat cs;
      cs.channel = static_cast<Channel>(sqlite3_column_int(s, 0));
      cs.level = sqlite3_column_int(s, 1);
      cs.codec = static_cast<uint8_t>(sqlite3_column_int(s, 2));
      cs.blobs = sqlite3_column_int64(s, 3);
      cs.bytes = sqlite3_column_int64(s, 4);
      stats.channels.push_back(cs);
    }
    if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "channel stats", __FILE__, __LINE__);
  }
  {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT kind, count(*) FROM edges GROUP BY kind"));
    StatementReset reset(s);
    int rc;
    while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
      const int kind = sqlite3_column_int(s, 0);
      if (kind >= 1 && kind <= 3) stats.edges_by_kind[kind] = sqlite3_column_int64(s, 1);
    }
    if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "edge stats", __FILE__, __LINE__);
  }
  if (!in_memory_) {
    std::error_code ec;
    stats.file_bytes = static_cast<int64_t>(std::filesystem::file_size(path_, ec));
    const auto wal = std::filesystem::file_size(path_ + "-wal", ec);
    if (!ec) stats.file_bytes += static_cast<int64_t>(wal);
  }
  return stats;
}

Status CheckArtifactName(const std::string& name) {
  if (name.empty() || name.size() > 256) return absl::InvalidArgumentError("artifact name must be 1 to 256 bytes");
  return absl::OkStatus();
}

// LIKE-free prefix match: names in [prefix, prefix + U+10FFFF).
std::string PrefixEnd(const std::string& prefix) { return prefix + "\xF4\x8F\xBF\xBF"; }

Status SqliteMapStore::PutArtifact(const std::string& name, std::string_view data) {
  if (options_.read_only) return absl::FailedPreconditionError("map opened read-only");
  SM_RETURN_IF_ERROR(CheckArtifactName(name));
  if (data.size() > 1'000'000'000) return absl::InvalidArgumentError("artifact larger than 1 GB");
  SM_ASSIGN_OR_RETURN(Lease c, Writer());
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c->Prepare("INSERT OR REPLACE INTO artifacts(name, map_revision, crc, data)"
                                 " SELECT ?, revision, ?, ? FROM map_info WHERE singleton = 1"));
  StatementReset reset(s);
  sqlite3_bind_text(s, 1, name.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_int64(s, 2, Crc32(data));
  sqlite3_bind_blob64(s, 3, data.data(), data.size(), SQLITE_STATIC);
  SQL_CALL(c->db(), sqlite3_step(s));
  return absl::OkStatus();
}

Result<std::string> SqliteMapStore::GetArtifact(const std::string& name, ArtifactInfo* info) {
  SM_RETURN_IF_ERROR(CheckArtifactName(name));
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT map_revision, crc, data FROM artifacts WHERE name = ?"));
  StatementReset reset(s);
  sqlite3_bind_text(s, 1, name.c_str(), -1, SQLITE_TRANSIENT);
  const int rc = sqlite3_step(s);
  if (rc == SQLITE_DONE) return absl::NotFoundError("no artifact '" + name + "' in the map");
  if (rc != SQLITE_ROW) return SqliteStatus(c->db(), rc, "get artifact", __FILE__, __LINE__);
  const auto* p = static_cast<const char*>(sqlite3_column_blob(s, 2));
  std::string data(p ? p : "", sqlite3_column_bytes(s, 2));
  if (Crc32(data) != static_cast<uint32_t>(sqlite3_column_int64(s, 1))) {
    return absl::DataLossError("artifact '" + name + "' fails its checksum");
  }
  if (info) {
    info->name = name;
    info->map_revision = sqlite3_column_int64(s, 0);
    info->bytes = static_cast<int64_t>(data.size());
  }
  return data;
}

Result<std::vector<ArtifactInfo>> SqliteMapStore::ListArtifacts(const std::string& prefix) {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT name, map_revision, length(data) FROM artifacts"
                                                   " WHERE name >= ? AND name < ? ORDER BY name"));
  StatementReset reset(s);
  const std::string end = PrefixEnd(prefix);
  sqlite3_bind_text(s, 1, prefix.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s, 2, end.c_str(), -1, SQLITE_TRANSIENT);
  std::vector<ArtifactInfo> out;
  int rc;
  while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
    ArtifactInfo a;
    a.name = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
    a.map_revision = sqlite3_column_int64(s, 1);
    a.bytes = sqlite3_column_int64(s, 2);
    out.push_back(std::move(a));
  }
  if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "list artifacts", __FILE__, __LINE__);
  return out;
}

Result<int> SqliteMapStore::DeleteArtifacts(const std::string& prefix) {
  if (options_.read_only) return absl::FailedPreconditionError("map opened read-only");
  SM_ASSIGN_OR_RETURN(Lease c, Writer());
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("DELETE FROM artifacts WHERE name >= ? AND name < ?"));
  StatementReset reset(s);
  const std::string end = PrefixEnd(prefix);
  sqlite3_bind_text(s, 1, prefix.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s, 2, end.c_str(), -1, SQLITE_TRANSIENT);
  SQL_CALL(c->db(), sqlite3_step(s));
  return sqlite3_changes(c->db());
}

std::unique_ptr<SphereIterator> SqliteMapStore::NewSphereIterator() { return std::make_unique<SqliteIterator>(this); }

}  // namespace

Status Options::Validate() const {
  if (!(tile_size > 0.0) || !std::isfinite(tile_size)) return absl::InvalidArgumentError("tile_size must be > 0");
  if (max_readers < 1) return absl::InvalidArgumentError("max_readers must be >= 1");
  if (has_geodetic_origin && !(std::abs(origin_lat_deg) <= 90 && std::abs(origin_lon_deg) <= 180 &&
                               std::isfinite(origin_alt_m))) {
    return absl::InvalidArgumentError("geodetic origin out of range");
  }
  if (read_only && error_if_exists) return absl::InvalidArgumentError("read_only with error_if_exists");
  return absl::OkStatus();
}

Result<std::unique_ptr<MapStore>> MapStore::Open(const Options& options, const std::filesystem::path& path) {
  SM_RETURN_IF_ERROR(options.Validate());
  auto store = std::make_unique<SqliteMapStore>(options, path.string());
  SM_RETURN_IF_ERROR(store->Init());
  return std::unique_ptr<MapStore>(std::move(store));
}

}  // namespace spheremap::mapstore
