#include "sqlite_store.h"

#include <atomic>
#include <fstream>
#include <shared_mutex>
#include <unordered_map>
#include <mutex>
#include <random>

namespace spheremap::mapstore::internal {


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
      std::unordered_map<SphereId, std::vector<BlobInfo>> blob_lists;
      SM_RETURN_IF_ERROR(ReadBlobLists(*c, nullptr, &blob_lists));
      {
        std::unique_lock<std::shared_mutex> lock(headers_mu_);
        headers_ = std::move(headers);
        blob_lists_ = std::move(blob_lists);
      }
      index_ = std::move(index);
      index_ready_ = true;
      return absl::OkStatus();
    };
    index_status_ = build();
  });
  return index_status_;
}

namespace {

// A blob-list row's (channel, level, codec, size) from column `first` on.
BlobInfo ReadBlobInfoRow(sqlite3_stmt* s, int first) {
  BlobInfo b;
  b.channel = static_cast<Channel>(sqlite3_column_int(s, first));
  b.level = sqlite3_column_int(s, first + 1);
  b.codec = static_cast<uint8_t>(sqlite3_column_int(s, first + 2));
  b.bytes = sqlite3_column_int64(s, first + 3);
  return b;
}

}  // namespace

Status SqliteMapStore::ReadBlobLists(Connection& c, const std::vector<SphereId>* ids,
                                     std::unordered_map<SphereId, std::vector<BlobInfo>>* out) {
  auto read = [&](sqlite3_stmt* s) -> Status {
    int rc;
    while ((rc = sqlite3_step(s)) == SQLITE_ROW) (*out)[sqlite3_column_int64(s, 0)].push_back(ReadBlobInfoRow(s, 1));
    if (rc != SQLITE_DONE) return SqliteStatus(c.db(), rc, "list blobs", __FILE__, __LINE__);
    return absl::OkStatus();
  };
  if (!ids) {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("SELECT sphere_id, channel, level, codec, size FROM blobs"
                                                    " ORDER BY sphere_id, channel, level"));
    StatementReset reset(s);
    return read(s);
  }
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("SELECT sphere_id, channel, level, codec, size FROM blobs"
                                                  " WHERE sphere_id = ? ORDER BY channel, level"));
  for (SphereId id : *ids) {
    StatementReset reset(s);
    sqlite3_bind_int64(s, 1, id);
    (*out)[id];  // a sphere without blobs has an empty list
    SM_RETURN_IF_ERROR(read(s));
  }
  return absl::OkStatus();
}

Status SqliteMapStore::FillBlobInfo(Connection& c, SphereHeader* h) {
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c.Prepare("SELECT channel, level, codec, size FROM blobs WHERE sphere_id = ? ORDER BY channel, level"));
  StatementReset reset(s);
  sqlite3_bind_int64(s, 1, h->id);
  h->blobs.clear();
  int rc;
  while ((rc = sqlite3_step(s)) == SQLITE_ROW) h->blobs.push_back(ReadBlobInfoRow(s, 0));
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

Result<std::vector<std::string>> SqliteMapStore::GetBlobs(SphereId id, const std::vector<std::pair<Channel, int>>& which,
                                                         Revision revision) {
  if (which.empty()) return std::vector<std::string>{};
  std::vector<std::string> out;
  size_t missing = which.size();  // the first blob not found, if any
  {
    // One snapshot: the revision checked and the blobs read agree (no second header read).
    SM_ASSIGN_OR_RETURN(Lease c, Reader());
    ReadTransaction txn(*c);
    if (revision > 0) {
      SM_ASSIGN_OR_RETURN(sqlite3_stmt * r, c->Prepare("SELECT revision FROM spheres WHERE id = ?"));
      StatementReset reset(r);
      sqlite3_bind_int64(r, 1, id);
      const int rc = sqlite3_step(r);
      if (rc == SQLITE_DONE) return absl::NotFoundError("unknown sphere " + std::to_string(id));
      if (rc != SQLITE_ROW) return SqliteStatus(c->db(), rc, "sphere revision", __FILE__, __LINE__);
      if (sqlite3_column_int64(r, 0) != revision) {
        return absl::AbortedError("sphere " + std::to_string(id) + " was rewritten while it was read");
      }
    }
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                        c->Prepare("SELECT data FROM blobs WHERE sphere_id = ? AND channel = ? AND level = ?"));
    for (size_t i = 0; i < which.size() && missing == which.size(); ++i) {
      StatementReset reset(s);
      sqlite3_bind_int64(s, 1, id);
      sqlite3_bind_int(s, 2, static_cast<int>(which[i].first));
      sqlite3_bind_int(s, 3, which[i].second);
      const int rc = sqlite3_step(s);
      if (rc == SQLITE_ROW) {
        const auto* p = static_cast<const char*>(sqlite3_column_blob(s, 0));
        out.emplace_back(p ? p : "", sqlite3_column_bytes(s, 0));
      } else if (rc == SQLITE_DONE) {
        missing = i;
      } else {
        return SqliteStatus(c->db(), rc, "get blobs", __FILE__, __LINE__);
      }
    }
  }
  if (missing < which.size()) return GetBlob(id, which[missing].first, which[missing].second).status();  // says which
  return out;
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

Status SqliteMapStore::ExistingTilesOn(Connection& c, TileKey lo, TileKey hi, std::vector<TileKey>* out) {
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c.Prepare("SELECT tx, ty FROM tiles WHERE tx BETWEEN ? AND ? AND"
                                                  " ty BETWEEN ? AND ? AND sphere_count > 0"));
  StatementReset reset(s);
  sqlite3_bind_int(s, 1, lo.tx);
  sqlite3_bind_int(s, 2, hi.tx);
  sqlite3_bind_int(s, 3, lo.ty);
  sqlite3_bind_int(s, 4, hi.ty);
  int rc;
  while ((rc = sqlite3_step(s)) == SQLITE_ROW) out->push_back({sqlite3_column_int(s, 0), sqlite3_column_int(s, 1)});
  if (rc != SQLITE_DONE) return SqliteStatus(c.db(), rc, "tiles in box", __FILE__, __LINE__);
  return absl::OkStatus();
}

Status SqliteMapStore::SpheresInBoxOn(Connection& c, const Box3& box, std::vector<SphereHeader>* out) {
  const auto range = TileRange(box, tile_size_);
  const TileKey lo = range.first, hi = range.second;
  // Existing tiles in the range first, so that a huge box costs what the map holds, not its area.
  std::vector<TileKey> tiles;
  SM_RETURN_IF_ERROR(ExistingTilesOn(c, lo, hi, &tiles));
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
  if (options_.memory_index && !in_memory_) {
    SM_RETURN_IF_ERROR(EnsureIndex());
    std::vector<SphereId> ids;
    index_->InBox(box, &ids);
    std::shared_lock<std::shared_mutex> lock(headers_mu_);
    return HeadersOf(std::move(ids), headers_, blob_lists_);
  }
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  std::vector<SphereHeader> out;
  SM_RETURN_IF_ERROR(SpheresInBoxOn(*c, box, &out));
  std::sort(out.begin(), out.end(), [](const SphereHeader& a, const SphereHeader& b) { return a.id < b.id; });
  for (auto& h : out) SM_RETURN_IF_ERROR(FillBlobInfo(*c, &h));
  return out;
}

Result<std::vector<Neighbor>> SqliteMapStore::Nearest(const Eigen::Vector3d& p, int k, double radius) {
  SM_RETURN_IF_ERROR(CheckNearestQuery(p, k, radius, options_.world_extent_m));
  if (options_.memory_index && !in_memory_) {
    SM_RETURN_IF_ERROR(EnsureIndex());
    const auto cand = index_->Nearest(p, k, radius);
    if (cand.empty()) return std::vector<Neighbor>{};
    std::shared_lock<std::shared_mutex> lock(headers_mu_);
    return NeighborsOf(cand, headers_);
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
  const auto range = TileRange(box, tile_size_);
  const TileKey lo = range.first, hi = range.second;
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s,
                      c.Prepare("SELECT id, x0, x1, y0, y1, z0, z1 FROM sphere_index r WHERE " TILE_BOX_WHERE("r.")));
  // A few tiles are read from the grid directly; a wider range (a far-away sphere makes the
  // nearest search's box grow to the map's extent) costs the tiles that exist, not its area.
  std::vector<TileKey> tiles;
  if ((int64_t(hi.tx) - lo.tx + 1) * (int64_t(hi.ty) - lo.ty + 1) <= 16) {
    for (int32_t tx = lo.tx; tx <= hi.tx; ++tx) {
      for (int32_t ty = lo.ty; ty <= hi.ty; ++ty) tiles.push_back({tx, ty});
    }
  } else {
    SM_RETURN_IF_ERROR(ExistingTilesOn(c, lo, hi, &tiles));
  }
  for (const TileKey& key : tiles) {
    {
      const int32_t tx = key.tx, ty = key.ty;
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
  const auto range = TileRange(box, tile_size_);
  const TileKey lo = range.first, hi = range.second;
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

}  // namespace spheremap::mapstore::internal
