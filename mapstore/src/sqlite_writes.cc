#include "sqlite_store.h"

#include "store_common.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <string_view>
#include <fstream>
#include <shared_mutex>
#include <unordered_map>
#include <mutex>
#include <random>

namespace spheremap::mapstore::internal {

namespace {

// Whether sphere `id` is stored with exactly this content (its hash, then every blob's bytes).
Result<bool> StoredAsIs(Connection& c, const WriteBatch::Put& put, uint64_t hash) {
  {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("SELECT content_hash FROM spheres WHERE id = ?"));
    StatementReset reset(s);
    sqlite3_bind_int64(s, 1, put.header.id);
    if (sqlite3_step(s) != SQLITE_ROW || static_cast<uint64_t>(sqlite3_column_int64(s, 0)) != hash) return false;
  }
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("SELECT channel, level, data FROM blobs WHERE sphere_id = ?"));
  StatementReset reset(s);
  sqlite3_bind_int64(s, 1, put.header.id);
  size_t stored = 0;
  int rc;
  while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
    ++stored;
    const int channel = sqlite3_column_int(s, 0), level = sqlite3_column_int(s, 1);
    const std::string_view data(static_cast<const char*>(sqlite3_column_blob(s, 2)),
                                static_cast<size_t>(sqlite3_column_bytes(s, 2)));
    const auto same = std::find_if(put.blobs.begin(), put.blobs.end(), [&](const EncodedBlob& b) {
      return static_cast<int>(b.channel) == channel && b.level == level;
    });
    if (same == put.blobs.end() || same->bytes != data) return false;
  }
  if (rc != SQLITE_DONE) return SqliteStatus(c.db(), rc, "read blobs", __FILE__, __LINE__);
  return stored == put.blobs.size();
}

// Whether edge e.id is stored with exactly this content.
Result<bool> EdgeStoredAsIs(Connection& c, const Edge& e) {
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("SELECT from_id, to_id, kind, x, y, z, qx, qy, qz, qw, information"
                                                  " FROM edges WHERE id = ?"));
  StatementReset reset(s);
  sqlite3_bind_int64(s, 1, e.id);
  if (sqlite3_step(s) != SQLITE_ROW) return false;
  const std::array<double, 7> v = EdgePoseValues(e);
  if (sqlite3_column_int64(s, 0) != e.from || sqlite3_column_int64(s, 1) != e.to ||
      sqlite3_column_int(s, 2) != static_cast<int>(e.kind)) {
    return false;
  }
  for (int i = 0; i < 7; ++i) {
    if (sqlite3_column_double(s, 3 + i) != v[i]) return false;
  }
  return sqlite3_column_bytes(s, 10) == 36 * 8 &&
         std::memcmp(sqlite3_column_blob(s, 10), e.information.data(), 36 * 8) == 0;
}

}  // namespace

Status SqliteMapStore::UpdateMapInfo(const std::string& name, bool has_origin, double lat, double lon, double alt) {
  if (options_.read_only) return absl::FailedPreconditionError("map opened read-only");
  SM_RETURN_IF_ERROR(CheckMapInfoUpdate(name, has_origin, lat, lon, alt));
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

// The tile's hash is the XOR of its spheres' (order-independent), in bit operations only: the
// subtraction form (a | b) - (a & b) overflows 64-bit integers, which SQLite then stores as a
// REAL, and the hash was lost for some tiles.
Status SqliteMapStore::TouchTile(Connection& c, TileKey key, Revision rev, uint64_t hash_xor, int count_delta,
                                 int64_t* tile_id) {
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c.Prepare("INSERT INTO tiles(tx, ty, revision, content_hash, sphere_count) VALUES (?, ?, ?, ?, ?)"
                                " ON CONFLICT(tx, ty) DO UPDATE SET revision = excluded.revision,"
                                " content_hash = (content_hash | excluded.content_hash) & ~(content_hash & excluded.content_hash),"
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

Status SqliteMapStore::ApplyPut(Connection& c, const WriteBatch::Put& put, Revision rev, bool refuse_replace,
                                SphereId* id_out, bool* unchanged) {
  SphereHeader h = put.header;
  const uint64_t hash = SphereHash(put);
  *unchanged = false;
  if (h.id != kInvalidSphereId && !refuse_replace) {
    // A replacement with the very content stored writes nothing (re-ingesting a map is a no-op).
    SM_ASSIGN_OR_RETURN(*unchanged, StoredAsIs(c, put, hash));
    if (*unchanged) {
      *id_out = h.id;
      return absl::OkStatus();
    }
  }
  if (h.id != kInvalidSphereId) {
    // Replace: drop the old blobs, index entry and tile membership; the row is updated in place
    // so that the sphere's edges survive.
    bool found = false;
    if (refuse_replace) {
      SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("SELECT 1 FROM spheres WHERE id = ?"));
      StatementReset reset(s);
      sqlite3_bind_int64(s, 1, h.id);
      if (sqlite3_step(s) == SQLITE_ROW) {
        return absl::AlreadyExistsError("sphere " + std::to_string(h.id) +
                                        " exists: the batch must ask to replace it (nothing was written)");
      }
    }
    SM_RETURN_IF_ERROR(DetachSphere(c, h.id, rev, &found));
    if (!found) ++batch_spheres_delta_;
  } else {
    ++batch_spheres_delta_;
  }
  const TileKey key = TileOfPosition(h.pose.translation, tile_size_);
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
    const Eigen::Quaterniond q = CanonicalRotation(h.pose.rotation);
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
  for (const auto& put : batch.puts()) SM_RETURN_IF_ERROR(ValidatePut(put, options_));
  for (const Edge& e : batch.edges()) SM_RETURN_IF_ERROR(ValidateEdge(e));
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
      bool unchanged = false;
      SM_RETURN_IF_ERROR(ApplyPut(*c, put, result.revision, batch.refuse_replace(), &id, &unchanged));
      result.sphere_ids.push_back(id);
      if (unchanged) ++result.unchanged_spheres;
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
      if (e.id != kInvalidEdgeId && !batch.refuse_replace()) {
        SM_ASSIGN_OR_RETURN(const bool same, EdgeStoredAsIs(*c, e));
        if (same) {
          result.edge_ids.push_back(e.id);
          ++result.unchanged_edges;
          continue;
        }
      }
      if (e.id != kInvalidEdgeId) {
        SM_ASSIGN_OR_RETURN(sqlite3_stmt * del, c->Prepare("DELETE FROM edges WHERE id = ?"));
        StatementReset reset_del(del);
        sqlite3_bind_int64(del, 1, e.id);
        SQL_CALL(c->db(), sqlite3_step(del));
        replaced = sqlite3_changes(c->db()) > 0;
        if (replaced && batch.refuse_replace()) {
          return absl::AlreadyExistsError("edge " + std::to_string(e.id) +
                                          " exists: the batch must ask to replace it (nothing was written)");
        }
      }
      SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                          c->Prepare("INSERT INTO edges(id, from_id, to_id, kind, x, y, z, qx, qy, qz, qw, information)"
                                     " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"));
      StatementReset reset(s);
      if (e.id == kInvalidEdgeId) sqlite3_bind_null(s, 1); else sqlite3_bind_int64(s, 1, e.id);
      sqlite3_bind_int64(s, 2, e.from);
      sqlite3_bind_int64(s, 3, e.to);
      sqlite3_bind_int(s, 4, static_cast<int>(e.kind));
      const std::array<double, 7> v = EdgePoseValues(e);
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
  if (batch.deletes().empty() && result.unchanged_spheres == static_cast<int64_t>(batch.puts().size()) &&
      result.unchanged_edges == static_cast<int64_t>(batch.edges().size())) {
    // Nothing differs from what is stored: no new revision, nothing written.
    SM_RETURN_IF_ERROR(c->Exec("ROLLBACK"));
    --result.revision;
    result.changed = false;
    return result;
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
    std::unordered_map<SphereId, std::vector<BlobInfo>> blob_lists;
    SM_RETURN_IF_ERROR(ReadBlobLists(*c, &result.sphere_ids, &blob_lists));
    std::unique_lock<std::shared_mutex> lock(headers_mu_);
    for (SphereId id : batch.deletes()) {
      index_->Erase(id);
      headers_.erase(id);
      blob_lists_.erase(id);
    }
    for (SphereHeader& h : written) {
      index_->Upsert(h.id, h.pose.translation);
      blob_lists_[h.id] = std::move(blob_lists[h.id]);
      headers_[h.id] = std::move(h);
    }
  }
  return result;
}

}  // namespace spheremap::mapstore::internal
