#include "client/disk_cache.h"

#include <sqlite3.h>

#include <mutex>

#include "mapstore/blob.h"
#include "proto/blob_chunks.h"
#include "proto/convert.h"

namespace spheremap::client {
namespace {

constexpr int kFormat = 1;  // the entry format below; another value is not ours to read

// An entry's bytes: the header and the blobs (one chunk each, moved in) as a GetSphereResponse.
std::string Serialise(CachedSphere* s) {
  v1::GetSphereResponse msg;
  proto::ToProto(s->header, msg.mutable_header());
  proto::BlobSplitter split(s->header.id, &s->blobs, proto::kMaxBlobBytes, /*consume=*/true);
  v1::BlobChunk chunk;
  while (split.Next(&chunk)) *msg.add_chunks() = std::move(chunk);
  return msg.SerializeAsString();
}

Result<CachedSphere> Parse(std::string_view bytes, SphereId id) {
  v1::GetSphereResponse msg;
  if (!msg.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) {
    return absl::DataLossError("disk cache: an entry does not parse");
  }
  CachedSphere s;
  SM_ASSIGN_OR_RETURN(s.header, proto::FromProto(msg.header()));
  if (s.header.id != id) return absl::DataLossError("disk cache: an entry holds another sphere");
  proto::BlobAssembler join;
  for (auto& c : *msg.mutable_chunks()) SM_RETURN_IF_ERROR(join.Add(&c));
  SM_ASSIGN_OR_RETURN(s.blobs, join.Take());
  for (const auto& b : s.blobs) {
    mapstore::BlobHeader h;
    std::string_view payload;
    SM_RETURN_IF_ERROR(mapstore::ParseBlob(b.bytes, &h, &payload));  // each blob's own checksum
  }
  return s;
}

struct Statement {
  sqlite3_stmt* s = nullptr;
  ~Statement() { sqlite3_finalize(s); }
};

}  // namespace

struct DiskCache::Impl {
  DiskCacheOptions options;
  sqlite3* db = nullptr;
  mutable std::mutex mu;
  int64_t bytes = 0, entries = 0, clock = 0;
  DiskCacheCounters counters;

  Status Error(const std::string& what) const {
    return absl::UnavailableError("disk cache " + options.path.string() + ": " + what + ": " + sqlite3_errmsg(db));
  }
  Status Exec(const char* sql) {
    char* err = nullptr;
    if (sqlite3_exec(db, sql, nullptr, nullptr, &err) != SQLITE_OK) {
      const std::string why = err ? err : "?";
      sqlite3_free(err);
      return absl::UnavailableError("disk cache " + options.path.string() + ": " + why);
    }
    return absl::OkStatus();
  }
  Status Prepare(const char* sql, Statement* st) {
    if (sqlite3_prepare_v2(db, sql, -1, &st->s, nullptr) != SQLITE_OK) return Error("prepare");
    return absl::OkStatus();
  }
  Status EraseLocked(const std::string& map, SphereId id) {
    Statement st;
    SM_RETURN_IF_ERROR(Prepare("DELETE FROM spheres WHERE map = ?1 AND id = ?2 RETURNING bytes", &st));
    sqlite3_bind_text(st.s, 1, map.data(), static_cast<int>(map.size()), SQLITE_TRANSIENT);
    sqlite3_bind_int64(st.s, 2, id);
    int rc;
    while ((rc = sqlite3_step(st.s)) == SQLITE_ROW) {
      bytes -= sqlite3_column_int64(st.s, 0);
      --entries;
    }
    return rc == SQLITE_DONE ? absl::OkStatus() : Error("erase");
  }
};

Result<std::shared_ptr<DiskCache>> DiskCache::Open(const DiskCacheOptions& options) {
  if (options.max_bytes <= 0) return absl::InvalidArgumentError("disk cache: max_bytes must be positive");
  if (options.path.empty()) return absl::InvalidArgumentError("disk cache: no path");
  std::error_code ec;
  if (options.path.has_parent_path()) std::filesystem::create_directories(options.path.parent_path(), ec);
  std::shared_ptr<DiskCache> cache(new DiskCache());
  cache->impl_ = std::make_unique<Impl>();
  Impl& m = *cache->impl_;
  m.options = options;
  if (sqlite3_open_v2(options.path.c_str(), &m.db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX,
                      nullptr) != SQLITE_OK) {
    return m.Error("cannot open");
  }
  sqlite3_busy_timeout(m.db, 2000);
  SM_RETURN_IF_ERROR(m.Exec("PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL;"));
  SM_RETURN_IF_ERROR(m.Exec(
      "CREATE TABLE IF NOT EXISTS cache_meta(key TEXT PRIMARY KEY, value INTEGER NOT NULL);"
      "CREATE TABLE IF NOT EXISTS spheres(map TEXT NOT NULL, id INTEGER NOT NULL, revision INTEGER NOT NULL,"
      " full_level INTEGER NOT NULL, sectors INTEGER NOT NULL, x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,"
      " bytes INTEGER NOT NULL, used INTEGER NOT NULL, crc INTEGER NOT NULL, data BLOB NOT NULL,"
      " PRIMARY KEY(map, id));"
      "CREATE INDEX IF NOT EXISTS spheres_by_x ON spheres(map, x);"
      "CREATE INDEX IF NOT EXISTS spheres_by_use ON spheres(used);"));
  {
    Statement st;
    SM_RETURN_IF_ERROR(m.Prepare("INSERT OR IGNORE INTO cache_meta(key, value) VALUES('format', ?1)", &st));
    sqlite3_bind_int(st.s, 1, kFormat);
    if (sqlite3_step(st.s) != SQLITE_DONE) return m.Error("format");
  }
  {
    Statement st;
    SM_RETURN_IF_ERROR(m.Prepare("SELECT value FROM cache_meta WHERE key = 'format'", &st));
    if (sqlite3_step(st.s) != SQLITE_ROW || sqlite3_column_int(st.s, 0) != kFormat) {
      return absl::DataLossError("disk cache " + options.path.string() + ": not a cache of format " +
                                 std::to_string(kFormat));
    }
  }
  {
    Statement st;
    SM_RETURN_IF_ERROR(m.Prepare("SELECT COALESCE(SUM(bytes), 0), COUNT(*), COALESCE(MAX(used), 0) FROM spheres", &st));
    if (sqlite3_step(st.s) != SQLITE_ROW) return m.Error("totals");
    m.bytes = sqlite3_column_int64(st.s, 0);
    m.entries = sqlite3_column_int64(st.s, 1);
    m.clock = sqlite3_column_int64(st.s, 2);
  }
  return cache;
}

DiskCache::~DiskCache() {
  if (impl_) sqlite3_close(impl_->db);
}

Result<std::vector<CachedSphereInfo>> DiskCache::Near(const std::string& map_uuid, const Eigen::Vector3d& p,
                                                      double radius) {
  if (!(radius >= 0) || !p.allFinite()) return absl::InvalidArgumentError("disk cache: bad position or radius");
  std::lock_guard<std::mutex> lock(impl_->mu);
  Statement st;
  SM_RETURN_IF_ERROR(impl_->Prepare(
      "SELECT id, revision, full_level, sectors, x, y, z, bytes FROM spheres WHERE map = ?1 AND x BETWEEN ?2 AND ?3"
      " AND y BETWEEN ?4 AND ?5 AND z BETWEEN ?6 AND ?7",
      &st));
  sqlite3_bind_text(st.s, 1, map_uuid.data(), static_cast<int>(map_uuid.size()), SQLITE_TRANSIENT);
  for (int a = 0; a < 3; ++a) {
    sqlite3_bind_double(st.s, 2 + 2 * a, p[a] - radius);
    sqlite3_bind_double(st.s, 3 + 2 * a, p[a] + radius);
  }
  std::vector<CachedSphereInfo> out;
  int rc;
  while ((rc = sqlite3_step(st.s)) == SQLITE_ROW) {
    CachedSphereInfo e;
    e.id = sqlite3_column_int64(st.s, 0);
    e.revision = sqlite3_column_int64(st.s, 1);
    e.full_level = sqlite3_column_int(st.s, 2) != 0;
    e.sectors = static_cast<uint32_t>(sqlite3_column_int64(st.s, 3));
    e.position = {sqlite3_column_double(st.s, 4), sqlite3_column_double(st.s, 5), sqlite3_column_double(st.s, 6)};
    e.bytes = sqlite3_column_int64(st.s, 7);
    if ((e.position - p).norm() <= radius) out.push_back(e);
  }
  if (rc != SQLITE_DONE) return impl_->Error("near");
  return out;
}

Result<CachedSphere> DiskCache::Load(const std::string& map_uuid, SphereId id) {
  std::lock_guard<std::mutex> lock(impl_->mu);
  Impl& m = *impl_;
  std::string data;
  uint32_t crc = 0;
  bool full = false;
  uint32_t sectors = 0;
  Revision revision = 0;
  {
    Statement st;
    SM_RETURN_IF_ERROR(m.Prepare(
        "SELECT data, crc, full_level, sectors, revision FROM spheres WHERE map = ?1 AND id = ?2", &st));
    sqlite3_bind_text(st.s, 1, map_uuid.data(), static_cast<int>(map_uuid.size()), SQLITE_TRANSIENT);
    sqlite3_bind_int64(st.s, 2, id);
    const int rc = sqlite3_step(st.s);
    if (rc == SQLITE_DONE) return absl::NotFoundError("disk cache: sphere " + std::to_string(id) + " not cached");
    if (rc != SQLITE_ROW) return m.Error("load");
    const void* blob = sqlite3_column_blob(st.s, 0);
    data.assign(static_cast<const char*>(blob), static_cast<size_t>(sqlite3_column_bytes(st.s, 0)));
    crc = static_cast<uint32_t>(sqlite3_column_int64(st.s, 1));
    full = sqlite3_column_int(st.s, 2) != 0;
    sectors = static_cast<uint32_t>(sqlite3_column_int64(st.s, 3));
    revision = sqlite3_column_int64(st.s, 4);
  }
  Result<CachedSphere> s = mapstore::Crc32(data) == crc ? Parse(data, id)
                                                        : Result<CachedSphere>(absl::DataLossError("checksum mismatch"));
  if (s.ok() && s->header.revision != revision) s = absl::DataLossError("revision mismatch");
  if (!s.ok()) {
    ++m.counters.corrupt;
    SM_RETURN_IF_ERROR(m.EraseLocked(map_uuid, id));
    return absl::DataLossError("disk cache: sphere " + std::to_string(id) + " was corrupt (" +
                               std::string(s.status().message()) + "); erased");
  }
  s->full_level = full;
  s->sectors = sectors;
  {
    Statement st;
    SM_RETURN_IF_ERROR(m.Prepare("UPDATE spheres SET used = ?3 WHERE map = ?1 AND id = ?2", &st));
    sqlite3_bind_text(st.s, 1, map_uuid.data(), static_cast<int>(map_uuid.size()), SQLITE_TRANSIENT);
    sqlite3_bind_int64(st.s, 2, id);
    sqlite3_bind_int64(st.s, 3, ++m.clock);
    if (sqlite3_step(st.s) != SQLITE_DONE) return m.Error("touch");
  }
  ++m.counters.loads;
  return s;
}

Status DiskCache::Store(const std::string& map_uuid, CachedSphere sphere) {
  if (sphere.header.id == kInvalidSphereId) return absl::InvalidArgumentError("disk cache: a sphere without an id");
  const std::string data = Serialise(&sphere);
  std::lock_guard<std::mutex> lock(impl_->mu);
  Impl& m = *impl_;
  SM_RETURN_IF_ERROR(m.Exec("BEGIN IMMEDIATE"));
  auto body = [&]() -> Status {
    SM_RETURN_IF_ERROR(m.EraseLocked(map_uuid, sphere.header.id));
    Statement st;
    SM_RETURN_IF_ERROR(m.Prepare(
        "INSERT INTO spheres(map, id, revision, full_level, sectors, x, y, z, bytes, used, crc, data)"
        " VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12)",
        &st));
    const Eigen::Vector3d& p = sphere.header.pose.translation;
    sqlite3_bind_text(st.s, 1, map_uuid.data(), static_cast<int>(map_uuid.size()), SQLITE_TRANSIENT);
    sqlite3_bind_int64(st.s, 2, sphere.header.id);
    sqlite3_bind_int64(st.s, 3, sphere.header.revision);
    sqlite3_bind_int(st.s, 4, sphere.full_level ? 1 : 0);
    sqlite3_bind_int64(st.s, 5, sphere.sectors);
    for (int a = 0; a < 3; ++a) sqlite3_bind_double(st.s, 6 + a, p[a]);
    sqlite3_bind_int64(st.s, 9, static_cast<int64_t>(data.size()));
    sqlite3_bind_int64(st.s, 10, ++m.clock);
    sqlite3_bind_int64(st.s, 11, mapstore::Crc32(data));
    sqlite3_bind_blob(st.s, 12, data.data(), static_cast<int>(data.size()), SQLITE_STATIC);
    if (sqlite3_step(st.s) != SQLITE_DONE) return m.Error("store");
    m.bytes += static_cast<int64_t>(data.size());
    ++m.entries;
    // The byte bound: least recently used first (the new entry last of all).
    while (m.bytes > m.options.max_bytes && m.entries > 0) {
      Statement ev;
      SM_RETURN_IF_ERROR(
          m.Prepare("DELETE FROM spheres WHERE rowid = (SELECT rowid FROM spheres ORDER BY used LIMIT 1) RETURNING bytes",
                    &ev));
      if (sqlite3_step(ev.s) != SQLITE_ROW) return m.Error("evict");
      m.bytes -= sqlite3_column_int64(ev.s, 0);
      --m.entries;
      ++m.counters.evictions;
    }
    return absl::OkStatus();
  };
  const int64_t bytes_before = m.bytes, entries_before = m.entries, evictions_before = m.counters.evictions;
  Status st = body();
  if (!st.ok()) {
    m.Exec("ROLLBACK").IgnoreError();
    m.bytes = bytes_before;
    m.entries = entries_before;
    m.counters.evictions = evictions_before;
    return st;
  }
  SM_RETURN_IF_ERROR(m.Exec("COMMIT"));
  ++m.counters.stores;
  return absl::OkStatus();
}

Status DiskCache::Erase(const std::string& map_uuid, SphereId id) {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->EraseLocked(map_uuid, id);
}

int64_t DiskCache::bytes() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->bytes;
}

int64_t DiskCache::entries() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->entries;
}

DiskCacheCounters DiskCache::counters() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->counters;
}

}  // namespace spheremap::client
