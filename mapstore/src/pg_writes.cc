// PgMapStore: write batches, map info and artifacts (pg_store.h).

#include <algorithm>
#include <cmath>
#include <cstring>

#include "mapstore/blob.h"
#include "pg_store.h"
#include "store_common.h"

namespace spheremap::mapstore::internal {

namespace {

Status CheckArtifactName(const std::string& name) {
  if (name.empty() || name.size() > 256) return absl::InvalidArgumentError("artifact name must be 1 to 256 bytes");
  return absl::OkStatus();
}

// Whether sphere put.header.id is stored with exactly this content (its hash, then every blob).
Result<bool> StoredAsIs(PgConn& c, const WriteBatch::Put& put, uint64_t hash) {
  PgParams id;
  id.Int64(put.header.id);
  SM_ASSIGN_OR_RETURN(PgRows row, c.Query("SELECT content_hash FROM spheres WHERE id = $1", id));
  if (row.rows() != 1 || static_cast<uint64_t>(row.Int(0, 0)) != hash) return false;
  SM_ASSIGN_OR_RETURN(PgRows blobs, c.Query("SELECT channel, level, data FROM blobs WHERE sphere_id = $1", id));
  for (int i = 0; i < blobs.rows(); ++i) {
    const int64_t channel = blobs.Int(i, 0), level = blobs.Int(i, 1);
    const auto same = std::find_if(put.blobs.begin(), put.blobs.end(), [&](const EncodedBlob& b) {
      return static_cast<int>(b.channel) == channel && b.level == level;
    });
    if (same == put.blobs.end() || same->bytes != blobs.Bytes(i, 2)) return false;
  }
  return static_cast<size_t>(blobs.rows()) == put.blobs.size();
}

Result<bool> EdgeStoredAsIs(PgConn& c, const Edge& e) {
  PgParams id;
  id.Int64(e.id);
  SM_ASSIGN_OR_RETURN(PgRows r, c.Query("SELECT from_id, to_id, kind, x, y, z, qx, qy, qz, qw, information"
                                        " FROM edges WHERE id = $1",
                                        id));
  if (r.rows() != 1) return false;
  if (r.Int(0, 0) != e.from || r.Int(0, 1) != e.to || r.Int(0, 2) != static_cast<int>(e.kind)) return false;
  const std::array<double, 7> v = EdgePoseValues(e);
  for (int i = 0; i < 7; ++i) {
    if (r.Double(0, 3 + i) != v[i]) return false;
  }
  const std::string_view info = r.Bytes(0, 10);
  return info.size() == 36 * 8 && std::memcmp(info.data(), e.information.data(), 36 * 8) == 0;
}

// The next free id of a table (max + 1, as SQLite's INTEGER PRIMARY KEY assigns; writers are
// serialised by the map_info row lock).
Result<int64_t> NextId(PgConn& c, const char* sql) {
  SM_ASSIGN_OR_RETURN(PgRows r, c.Query(sql));
  return r.Int(0, 0);
}

}  // namespace

Status PgMapStore::UpdateMapInfo(const std::string& name, bool has_origin, double lat, double lon, double alt) {
  if (options_.read_only) return absl::FailedPreconditionError("map opened read-only");
  SM_RETURN_IF_ERROR(CheckMapInfoUpdate(name, has_origin, lat, lon, alt));
  SM_ASSIGN_OR_RETURN(PgLease c, Writer());
  PgParams p;
  p.Text(name).Int32(has_origin ? 1 : 0).Double(lat).Double(lon).Double(alt).Text(loc_.schema);
  return Named(c->Query("WITH m AS (UPDATE map_info SET name = $1, has_origin = $2::int::bool, origin_lat = $3,"
                        " origin_lon = $4, origin_alt = $5, revision = revision + 1 RETURNING revision)"
                        " SELECT pg_notify('spheremap_map_changed', $6 || ' ' || revision) FROM m",
                        p)
                   .status());
}

Status PgMapStore::TouchTile(PgConn& c, TileKey key, Revision rev, uint64_t hash_xor, int count_delta) {
  PgParams p;
  p.Int32(key.tx).Int32(key.ty).Int64(rev).Int64(static_cast<int64_t>(hash_xor)).Int64(count_delta);
  return c.Query("INSERT INTO tiles(tx, ty, revision, content_hash, sphere_count) VALUES ($1, $2, $3, $4, $5)"
                 " ON CONFLICT (tx, ty) DO UPDATE SET revision = excluded.revision,"
                 " content_hash = tiles.content_hash # excluded.content_hash,"
                 " sphere_count = tiles.sphere_count + excluded.sphere_count",
                 p)
      .status();
}

Status PgMapStore::DetachSphere(PgConn& c, SphereId id, Revision rev, bool* found) {
  PgParams p;
  p.Int64(id);
  SM_ASSIGN_OR_RETURN(PgRows r, c.Query("SELECT tx, ty, content_hash FROM spheres WHERE id = $1", p));
  *found = r.rows() == 1;
  if (!*found) return absl::OkStatus();
  const TileKey key{static_cast<int32_t>(r.Int(0, 0)), static_cast<int32_t>(r.Int(0, 1))};
  const uint64_t hash = static_cast<uint64_t>(r.Int(0, 2));
  SM_RETURN_IF_ERROR(c.Query("DELETE FROM blobs WHERE sphere_id = $1", p).status());
  return TouchTile(c, key, rev, hash, -1);
}

Status PgMapStore::RemoveSphere(PgConn& c, SphereId id, Revision rev, BatchCounts* counts) {
  bool found = false;
  SM_RETURN_IF_ERROR(DetachSphere(c, id, rev, &found));
  if (!found) return absl::NotFoundError("unknown sphere " + std::to_string(id));
  PgParams p;
  p.Int64(id);
  SM_ASSIGN_OR_RETURN(PgRows edges, c.Query("SELECT count(*) FROM edges WHERE from_id = $1 OR to_id = $1", p));
  counts->edges -= edges.Int(0, 0);
  --counts->spheres;
  return c.Query("DELETE FROM spheres WHERE id = $1", p).status();  // cascades to edges
}

Status PgMapStore::ApplyPut(PgConn& c, const WriteBatch::Put& put, Revision rev, bool refuse_replace,
                            SphereId* id_out, bool* unchanged, BatchCounts* counts) {
  const SphereHeader& h = put.header;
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
  SphereId id = h.id;
  if (id != kInvalidSphereId) {
    if (refuse_replace) {
      PgParams p;
      p.Int64(id);
      SM_ASSIGN_OR_RETURN(PgRows r, c.Query("SELECT 1 FROM spheres WHERE id = $1", p));
      if (r.rows() > 0) {
        return absl::AlreadyExistsError("sphere " + std::to_string(id) +
                                        " exists: the batch must ask to replace it (nothing was written)");
      }
    }
    // Replace: drop the old blobs and tile membership; the row is updated in place so that the
    // sphere's edges survive.
    bool found = false;
    SM_RETURN_IF_ERROR(DetachSphere(c, id, rev, &found));
    if (!found) ++counts->spheres;
  } else {
    SM_ASSIGN_OR_RETURN(id, NextId(c, "SELECT coalesce(max(id), 0) + 1 FROM spheres"));
    ++counts->spheres;
  }
  const TileKey key = TileOfPosition(h.pose.translation, tile_size_);
  SM_RETURN_IF_ERROR(TouchTile(c, key, rev, hash, 1));
  {
    const Eigen::Vector3d& t = h.pose.translation;
    const Eigen::Quaterniond q = CanonicalRotation(h.pose.rotation);
    PgParams p;
    p.Int64(id).Int32(key.tx).Int32(key.ty).Double(t.x()).Double(t.y()).Double(t.z());
    p.Double(q.x()).Double(q.y()).Double(q.z()).Double(q.w()).Double(h.stamp);
    p.Int32(static_cast<int>(h.camera.kind)).Int32(h.camera.width).Int32(h.camera.height);
    p.Double(h.camera.fx).Double(h.camera.fy).Double(h.camera.cx).Double(h.camera.cy).Int32(h.num_levels);
    p.Text(h.provenance).Int64(rev).Int64(static_cast<int64_t>(hash));
    SM_RETURN_IF_ERROR(
        c.Query("INSERT INTO spheres(id, tx, ty, x, y, z, qx, qy, qz, qw, stamp, camera_kind, width, height, fx, fy,"
                " cx, cy, num_levels, provenance, revision, content_hash, geom)"
                " VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19, $20,"
                " $21, $22, ST_MakePoint($4, $5, $6))"
                " ON CONFLICT (id) DO UPDATE SET tx = excluded.tx, ty = excluded.ty, x = excluded.x, y = excluded.y,"
                " z = excluded.z, qx = excluded.qx, qy = excluded.qy, qz = excluded.qz, qw = excluded.qw,"
                " stamp = excluded.stamp, camera_kind = excluded.camera_kind, width = excluded.width,"
                " height = excluded.height, fx = excluded.fx, fy = excluded.fy, cx = excluded.cx, cy = excluded.cy,"
                " num_levels = excluded.num_levels, provenance = excluded.provenance, revision = excluded.revision,"
                " content_hash = excluded.content_hash, geom = excluded.geom",
                p)
            .status());
  }
  for (const EncodedBlob& b : put.blobs) {
    PgParams p;
    p.Int64(id).Int32(static_cast<int>(b.channel)).Int32(b.level).Int32(static_cast<uint8_t>(b.bytes[5]));
    p.Int64(static_cast<int64_t>(b.bytes.size())).Bytes(b.bytes);
    SM_RETURN_IF_ERROR(
        c.Query("INSERT INTO blobs(sphere_id, channel, level, codec, size, data) VALUES ($1, $2, $3, $4, $5, $6)", p)
            .status());
  }
  *id_out = id;
  return absl::OkStatus();
}

Status PgMapStore::ApplyEdge(PgConn& c, const Edge& e, bool refuse_replace, EdgeId* id_out, bool* unchanged,
                             BatchCounts* counts) {
  *unchanged = false;
  if (e.id != kInvalidEdgeId && !refuse_replace) {
    SM_ASSIGN_OR_RETURN(*unchanged, EdgeStoredAsIs(c, e));
    if (*unchanged) {
      *id_out = e.id;
      return absl::OkStatus();
    }
  }
  {
    PgParams ends;
    ends.Int64(e.from).Int64(e.to);
    SM_ASSIGN_OR_RETURN(PgRows r, c.Query("SELECT count(*) FROM spheres WHERE id = $1 OR id = $2", ends));
    if (r.Int(0, 0) != (e.from == e.to ? 1 : 2)) {
      return absl::InvalidArgumentError("edge " + std::to_string(e.from) + " -> " + std::to_string(e.to) +
                                        " refers to an unknown sphere");
    }
  }
  EdgeId id = e.id;
  bool replaced = false;
  if (id != kInvalidEdgeId) {
    PgParams p;
    p.Int64(id);
    SM_ASSIGN_OR_RETURN(PgRows del, c.Query("DELETE FROM edges WHERE id = $1", p));
    replaced = del.affected() > 0;
    if (replaced && refuse_replace) {
      return absl::AlreadyExistsError("edge " + std::to_string(id) +
                                      " exists: the batch must ask to replace it (nothing was written)");
    }
  } else {
    SM_ASSIGN_OR_RETURN(id, NextId(c, "SELECT coalesce(max(id), 0) + 1 FROM edges"));
  }
  const std::array<double, 7> v = EdgePoseValues(e);
  PgParams p;
  p.Int64(id).Int64(e.from).Int64(e.to).Int32(static_cast<int>(e.kind));
  for (double x : v) p.Double(x);
  p.Bytes(std::string_view(reinterpret_cast<const char*>(e.information.data()), 36 * 8));
  SM_RETURN_IF_ERROR(c.Query("INSERT INTO edges(id, from_id, to_id, kind, x, y, z, qx, qy, qz, qw, information)"
                             " VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12)",
                             p)
                         .status());
  if (!replaced) ++counts->edges;
  *id_out = id;
  return absl::OkStatus();
}

Result<WriteResult> PgMapStore::Write(const WriteBatch& batch) {
  if (options_.read_only) return absl::FailedPreconditionError("map opened read-only");
  for (const auto& put : batch.puts()) SM_RETURN_IF_ERROR(ValidatePut(put, options_));
  for (const Edge& e : batch.edges()) SM_RETURN_IF_ERROR(ValidateEdge(e));
  SM_ASSIGN_OR_RETURN(PgLease c, Writer());
  SM_RETURN_IF_ERROR(Named(c->Exec("BEGIN")));
  WriteResult result;
  BatchCounts counts;
  auto run = [&]() -> Status {
    {
      // The row lock of this update serialises the writers of every process on this map.
      SM_ASSIGN_OR_RETURN(PgRows r, c->Query("UPDATE map_info SET revision = revision + 1 RETURNING revision"));
      if (r.rows() != 1) return absl::DataLossError("map_info row is missing");
      result.revision = r.Int(0, 0);
    }
    for (SphereId id : batch.deletes()) SM_RETURN_IF_ERROR(RemoveSphere(*c, id, result.revision, &counts));
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = Eigen::Vector3d::Constant(-1e300);
    for (const auto& put : batch.puts()) {
      SphereId id = 0;
      bool unchanged = false;
      SM_RETURN_IF_ERROR(ApplyPut(*c, put, result.revision, batch.refuse_replace(), &id, &unchanged, &counts));
      result.sphere_ids.push_back(id);
      if (unchanged) ++result.unchanged_spheres;
      lo = lo.cwiseMin(put.header.pose.translation);
      hi = hi.cwiseMax(put.header.pose.translation);
    }
    if (!batch.puts().empty()) {
      // Bounds only grow (deletes leave them conservative).
      PgParams p;
      for (int i = 0; i < 3; ++i) p.Double(lo[i]);
      for (int i = 0; i < 3; ++i) p.Double(hi[i]);
      SM_RETURN_IF_ERROR(c->Query("UPDATE map_info SET min_x = least(min_x, $1), min_y = least(min_y, $2),"
                                  " min_z = least(min_z, $3), max_x = greatest(max_x, $4),"
                                  " max_y = greatest(max_y, $5), max_z = greatest(max_z, $6)",
                                  p)
                             .status());
    }
    for (const Edge& e : batch.edges()) {
      EdgeId id = 0;
      bool unchanged = false;
      SM_RETURN_IF_ERROR(ApplyEdge(*c, e, batch.refuse_replace(), &id, &unchanged, &counts));
      result.edge_ids.push_back(id);
      if (unchanged) ++result.unchanged_edges;
    }
    PgParams p;
    p.Int64(counts.spheres).Int64(counts.edges).Text(loc_.schema);
    return c->Query("WITH m AS (UPDATE map_info SET sphere_count = sphere_count + $1, edge_count = edge_count + $2"
                    " RETURNING revision) SELECT pg_notify('spheremap_map_changed', $3 || ' ' || revision) FROM m",
                    p)
        .status();
  };
  Status st = run();
  if (!st.ok()) {
    (void)c->Exec("ROLLBACK");
    return st.code() == absl::StatusCode::kUnavailable ? Named(st) : st;
  }
  if (batch.deletes().empty() && result.unchanged_spheres == static_cast<int64_t>(batch.puts().size()) &&
      result.unchanged_edges == static_cast<int64_t>(batch.edges().size())) {
    // Nothing differs from what is stored: no new revision, nothing written.
    SM_RETURN_IF_ERROR(Named(c->Exec("ROLLBACK")));
    --result.revision;
    result.changed = false;
    return result;
  }
  // A COMMIT that fails (the connection dropped) leaves the batch either whole or absent: the
  // caller sees Unavailable and may retry a batch whose ids it chose.
  SM_RETURN_IF_ERROR(Named(c->Exec("COMMIT")));
  // This store's own reads see its writes at once (other servers' within a notification).
  // A failure here loses nothing (the batch is committed): the next notification refreshes it.
  if (index_ready_) (void)RefreshIndex();
  return result;
}

Status PgMapStore::PutArtifact(const std::string& name, std::string_view data) {
  if (options_.read_only) return absl::FailedPreconditionError("map opened read-only");
  SM_RETURN_IF_ERROR(CheckArtifactName(name));
  if (data.size() > 1'000'000'000) return absl::InvalidArgumentError("artifact larger than 1 GB");
  SM_ASSIGN_OR_RETURN(PgLease c, Writer());
  PgParams p;
  p.Text(name).Int64(Crc32(data)).Bytes(data);
  return Named(c->Query("INSERT INTO artifacts(name, map_revision, crc, data) SELECT $1, revision, $2, $3 FROM map_info"
                        " ON CONFLICT (name) DO UPDATE SET map_revision = excluded.map_revision, crc = excluded.crc,"
                        " data = excluded.data",
                        p)
                   .status());
}

Result<int> PgMapStore::DeleteArtifacts(const std::string& prefix) {
  if (options_.read_only) return absl::FailedPreconditionError("map opened read-only");
  SM_ASSIGN_OR_RETURN(PgLease c, Writer());
  PgParams p;
  p.Text(prefix);
  // A prefix match without LIKE's wildcards: the first length(prefix) characters equal.
  auto r = c->Query("DELETE FROM artifacts WHERE left(name, length($1)) = $1", p);
  if (!r.ok()) return Named(r.status());
  return static_cast<int>(r->affected());
}

}  // namespace spheremap::mapstore::internal
