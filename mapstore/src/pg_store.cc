// PgMapStore: open, schema, connections (pg_store.h).

#include "pg_store.h"
#include "store_common.h"

#include <cmath>
#include <ctime>
#include <random>

namespace spheremap::mapstore::internal {

namespace {

constexpr int kPgSchemaVersion = 1;

// The tables of a map, created in its schema (search_path) in one transaction.
constexpr const char* kPgSchema[] = {
    "CREATE TABLE map_info(singleton int PRIMARY KEY CHECK (singleton = 1), name text NOT NULL,"
    " uuid text NOT NULL, revision bigint NOT NULL, tile_size float8 NOT NULL, has_origin bool NOT NULL,"
    " origin_lat float8 NOT NULL, origin_lon float8 NOT NULL, origin_alt float8 NOT NULL,"
    " created_unix bigint NOT NULL, creator text NOT NULL,"
    " min_x float8 NOT NULL, min_y float8 NOT NULL, min_z float8 NOT NULL,"
    " max_x float8 NOT NULL, max_y float8 NOT NULL, max_z float8 NOT NULL,"
    " sphere_count bigint NOT NULL DEFAULT 0, edge_count bigint NOT NULL DEFAULT 0,"
    " schema_version int NOT NULL)",
    "CREATE TABLE tiles(tx int NOT NULL, ty int NOT NULL, revision bigint NOT NULL, content_hash bigint NOT NULL,"
    " sphere_count bigint NOT NULL, PRIMARY KEY (tx, ty))",
    "CREATE INDEX tiles_by_revision ON tiles(revision)",
    "CREATE TABLE spheres(id bigint PRIMARY KEY, tx int NOT NULL, ty int NOT NULL,"
    " x float8 NOT NULL, y float8 NOT NULL, z float8 NOT NULL, qx float8 NOT NULL, qy float8 NOT NULL,"
    " qz float8 NOT NULL, qw float8 NOT NULL, stamp float8 NOT NULL, camera_kind int NOT NULL, width int NOT NULL,"
    " height int NOT NULL, fx float8 NOT NULL, fy float8 NOT NULL, cx float8 NOT NULL, cy float8 NOT NULL,"
    " num_levels int NOT NULL, provenance text NOT NULL, revision bigint NOT NULL, content_hash bigint NOT NULL,"
    " geom public.geometry(PointZ) NOT NULL)",
    "CREATE INDEX spheres_by_tile ON spheres(tx, ty)",
    "CREATE INDEX spheres_geom ON spheres USING gist (geom public.gist_geometry_ops_nd)",
    "CREATE TABLE blobs(sphere_id bigint NOT NULL REFERENCES spheres(id) ON DELETE CASCADE,"
    " channel int NOT NULL, level int NOT NULL, codec int NOT NULL, size bigint NOT NULL, data bytea NOT NULL,"
    " PRIMARY KEY (sphere_id, channel, level))",
    "ALTER TABLE blobs ALTER COLUMN data SET STORAGE EXTERNAL",
    "CREATE TABLE edges(id bigint PRIMARY KEY, from_id bigint NOT NULL REFERENCES spheres(id) ON DELETE CASCADE,"
    " to_id bigint NOT NULL REFERENCES spheres(id) ON DELETE CASCADE, kind int NOT NULL,"
    " x float8 NOT NULL, y float8 NOT NULL, z float8 NOT NULL, qx float8 NOT NULL, qy float8 NOT NULL,"
    " qz float8 NOT NULL, qw float8 NOT NULL, information bytea NOT NULL)",
    "CREATE INDEX edges_by_from ON edges(from_id)",
    "CREATE INDEX edges_by_to ON edges(to_id)",
    "CREATE TABLE artifacts(name text PRIMARY KEY, map_revision bigint NOT NULL, crc bigint NOT NULL,"
    " data bytea NOT NULL)",
    "ALTER TABLE artifacts ALTER COLUMN data SET STORAGE EXTERNAL",
};


}  // namespace

PgLease::~PgLease() {
  if (store_ && conn_) store_->Release(std::move(conn_), writer_, primary_reader_);
}

Status PgMapStore::Named(const Status& st) const {
  if (st.ok()) return st;
  return Status(st.code(), "map '" + loc_.map + "' at " + url_for_messages_ + ": " + std::string(st.message()));
}

Result<std::unique_ptr<PgConn>> PgMapStore::Connect(bool writer, bool primary) {
  auto c = std::make_unique<PgConn>();
  SM_RETURN_IF_ERROR(c->Connect(writer || primary ? loc_.primary_conninfo : loc_.reader_conninfo));
  // The map's schema first, PostGIS's (public) after; notices stay in the server's log.
  SM_RETURN_IF_ERROR(c->Exec("SET search_path TO " + PgIdent(loc_.schema) + ", public; SET client_min_messages = warning"));
  if (options_.read_only || !writer) SM_RETURN_IF_ERROR(c->Exec("SET default_transaction_read_only = on"));
  return c;
}

Result<PgLease> PgMapStore::Reader(bool primary) {
  primary = primary && loc_.several_hosts;
  {
    std::lock_guard<std::mutex> lock(pool_mu_);
    auto& idle = primary ? idle_primary_readers_ : idle_readers_;
    while (!idle.empty()) {
      std::unique_ptr<PgConn> c = std::move(idle.back());
      idle.pop_back();
      if (c->healthy()) return PgLease(this, std::move(c), false, primary);
    }
  }
  auto c = Connect(false, primary);
  if (!c.ok()) return Named(c.status());
  return PgLease(this, std::move(*c), false, primary);
}

Result<PgLease> PgMapStore::Writer() {
  writer_mu_.lock();
  std::unique_ptr<PgConn> c = std::move(writer_);
  if (!c || !c->healthy()) {
    auto made = Connect(!options_.read_only, true);
    if (!made.ok()) {
      writer_mu_.unlock();
      return Named(made.status());
    }
    c = std::move(*made);
  }
  return PgLease(this, std::move(c), true);
}

void PgMapStore::Release(std::unique_ptr<PgConn> c, bool writer, bool primary_reader) {
  // A connection left inside a transaction (an error between BEGIN and its end) is rolled back
  // before reuse; a broken one is dropped and reopened by the next lease.
  if (c->healthy() && c->in_transaction()) (void)c->Exec("ROLLBACK");
  if (writer) {
    if (c->healthy()) writer_ = std::move(c);
    writer_mu_.unlock();
    return;
  }
  if (!c->healthy()) return;
  std::lock_guard<std::mutex> lock(pool_mu_);
  auto& idle = primary_reader ? idle_primary_readers_ : idle_readers_;
  if (static_cast<int>(idle.size()) < options_.max_readers) idle.push_back(std::move(c));
}

Status PgMapStore::CreateSchema(PgConn& c) {
  SM_RETURN_IF_ERROR(c.Exec("CREATE SCHEMA " + PgIdent(loc_.schema)));
  for (const char* sql : kPgSchema) SM_RETURN_IF_ERROR(c.Exec(sql));
  std::string name = options_.map_name.empty() ? loc_.map : options_.map_name;
  const std::string uuid = NewUuid();
  PgParams p;
  p.Text(name).Text(uuid).Double(options_.tile_size).Int32(options_.has_geodetic_origin ? 1 : 0);
  p.Double(options_.origin_lat_deg).Double(options_.origin_lon_deg).Double(options_.origin_alt_m);
  p.Int64(static_cast<int64_t>(std::time(nullptr))).Text(options_.creator).Int32(kPgSchemaVersion);
  PgParams created;
  const std::string payload = loc_.schema + " created";
  created.Text(payload);
  SM_RETURN_IF_ERROR(c.Query("SELECT pg_notify('spheremap_map_changed', $1)", created).status());
  return c.Query("INSERT INTO map_info(singleton, name, uuid, revision, tile_size, has_origin, origin_lat, origin_lon,"
                 " origin_alt, created_unix, creator, min_x, min_y, min_z, max_x, max_y, max_z, schema_version)"
                 " VALUES (1, $1, $2, 0, $3, $4::int::bool, $5, $6, $7, $8, $9, 1e300, 1e300, 1e300, -1e300, -1e300,"
                 " -1e300, $10)",
                 p)
      .status();
}

Status PgMapStore::Init() {
  SM_ASSIGN_OR_RETURN(PgLease c, Writer());
  // Whether the map's schema exists, under an advisory lock on its name so that two processes
  // creating the same map do not race (the second finds the first's).
  SM_RETURN_IF_ERROR(Named(c->Exec("BEGIN")));
  auto fail = [&](const Status& st) {
    (void)c->Exec("ROLLBACK");
    return Named(st);
  };
  PgParams name;
  name.Text(loc_.schema);
  if (!options_.read_only) {
    auto locked = c->Query("SELECT pg_advisory_xact_lock(hashtext($1))", name);
    if (!locked.ok()) return fail(locked.status());
  }
  auto found = c->Query("SELECT 1 FROM pg_namespace WHERE nspname = $1", name);
  if (!found.ok()) return fail(found.status());
  const bool exists = found->rows() > 0;
  if (exists && options_.error_if_exists) return fail(absl::AlreadyExistsError("the map exists"));
  if (!exists) {
    if (!options_.create_if_missing || options_.read_only) return fail(absl::NotFoundError("no such map in the database"));
    auto postgis = c->Query("SELECT 1 FROM pg_extension WHERE extname = 'postgis'");
    if (!postgis.ok()) return fail(postgis.status());
    if (postgis->rows() == 0) {
      Status made = c->Exec("CREATE EXTENSION IF NOT EXISTS postgis");
      if (!made.ok()) {
        return fail(absl::FailedPreconditionError(
            "PostGIS is not installed in the database and this user cannot install it (a superuser: CREATE "
            "EXTENSION postgis): " + std::string(made.message())));
      }
    }
    Status st = CreateSchema(*c);
    if (!st.ok()) return fail(st);
  }
  auto info = c->Query("SELECT tile_size, schema_version FROM map_info WHERE singleton = 1");
  if (!info.ok()) {
    return fail(absl::FailedPreconditionError("schema " + loc_.schema + " is not a spheremap map: " +
                                              std::string(info.status().message())));
  }
  if (info->rows() != 1) return fail(absl::DataLossError("map_info row is missing"));
  tile_size_ = info->Double(0, 0);
  const int64_t version = info->Int(0, 1);
  if (version > kPgSchemaVersion) {
    return fail(absl::FailedPreconditionError("schema version " + std::to_string(version) +
                                              " is newer than this build's (" + std::to_string(kPgSchemaVersion) +
                                              "): upgrade spheremap"));
  }
  if (!(tile_size_ > 0) || !std::isfinite(tile_size_)) return fail(absl::DataLossError("invalid tile size in map_info"));
  return Named(c->Exec("COMMIT"));
}

Result<std::unique_ptr<MapStore>> OpenPgMapStore(const Options& options, const std::string& url) {
  SM_ASSIGN_OR_RETURN(PgLocation loc, ParsePgUrl(url));
  auto store = std::make_unique<PgMapStore>(options, std::move(loc), RedactPgUrl(url));
  SM_RETURN_IF_ERROR(store->Init());
  return std::unique_ptr<MapStore>(std::move(store));
}

}  // namespace spheremap::mapstore::internal
