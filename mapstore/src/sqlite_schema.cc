#include "pg_store.h"
#include "sqlite_store.h"

#include <atomic>
#include <fstream>
#include <shared_mutex>
#include <unordered_map>
#include <mutex>
#include <random>

namespace spheremap::mapstore::internal {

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

}  // namespace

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
    SM_RETURN_IF_ERROR(c->Exec(options_.synchronous_full ? "PRAGMA synchronous = FULL" : "PRAGMA synchronous = NORMAL"));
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

}  // namespace spheremap::mapstore::internal

namespace spheremap::mapstore {

Status Options::Validate() const {
  if (!(tile_size > 0.0) || !std::isfinite(tile_size)) return absl::InvalidArgumentError("tile_size must be > 0");
  if (max_readers < 1) return absl::InvalidArgumentError("max_readers must be >= 1");
  if (has_geodetic_origin && !(std::abs(origin_lat_deg) <= 90 && std::abs(origin_lon_deg) <= 180 &&
                               std::isfinite(origin_alt_m))) {
    return absl::InvalidArgumentError("geodetic origin out of range");
  }
  if (read_only && error_if_exists) return absl::InvalidArgumentError("read_only with error_if_exists");
  if (!(world_extent_m > 0) || !std::isfinite(world_extent_m)) {
    return absl::InvalidArgumentError("world_extent_m must be finite and > 0");
  }
  return absl::OkStatus();
}

Result<std::unique_ptr<MapStore>> MapStore::Open(const Options& options, const std::filesystem::path& path) {
  SM_RETURN_IF_ERROR(options.Validate());
  if (internal::IsPgUrl(path.string())) return internal::OpenPgMapStore(options, path.string());
  auto store = std::make_unique<internal::SqliteMapStore>(options, path.string());
  SM_RETURN_IF_ERROR(store->Init());
  return std::unique_ptr<MapStore>(std::move(store));
}

}  // namespace spheremap::mapstore
