#include "sqlite_store.h"

#include <atomic>
#include <fstream>
#include <shared_mutex>
#include <unordered_map>
#include <mutex>
#include <random>

namespace spheremap::mapstore::internal {

namespace {

Status CheckArtifactName(const std::string& name) {
  if (name.empty() || name.size() > 256) return absl::InvalidArgumentError("artifact name must be 1 to 256 bytes");
  return absl::OkStatus();
}

// LIKE-free prefix match: names in [prefix, prefix + U+10FFFF).
std::string PrefixEnd(const std::string& prefix) { return prefix + "\xF4\x8F\xBF\xBF"; }

}  // namespace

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

}  // namespace spheremap::mapstore::internal
