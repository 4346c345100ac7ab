// PgMapStore: every read, the iterator, stats, the integrity check and backups (pg_store.h).

#include <algorithm>
#include <cmath>
#include <limits>

#include "mapstore/blob.h"
#include "mapstore/map_copy.h"
#include "pg_store.h"
#include "store_common.h"

namespace spheremap::mapstore::internal {

namespace {

#define PG_EDGE_COLUMNS "id, from_id, to_id, kind, x, y, z, qx, qy, qz, qw, information"

std::vector<SphereHeader> ReadSpheres(const PgRows& r) {
  std::vector<SphereHeader> out;
  out.reserve(r.rows());
  for (int i = 0; i < r.rows(); ++i) out.push_back(ReadPgSphere(r, i));
  return out;
}

Edge ReadEdge(const PgRows& r, int i) {
  Edge e;
  e.id = r.Int(i, 0);
  e.from = r.Int(i, 1);
  e.to = r.Int(i, 2);
  e.kind = static_cast<EdgeKind>(r.Int(i, 3));
  e.from_T_to.translation = {r.Double(i, 4), r.Double(i, 5), r.Double(i, 6)};
  e.from_T_to.rotation = Eigen::Quaterniond(r.Double(i, 10), r.Double(i, 7), r.Double(i, 8), r.Double(i, 9));
  const std::string_view info = r.Bytes(i, 11);
  if (info.size() == 36 * 8) std::memcpy(e.information.data(), info.data(), 36 * 8);
  return e;
}

// What a standby answers for what it has not replayed yet: no such sphere, or no such table or
// schema at all (a map created moments ago).
bool NotReplayedYet(const Status& st) { return st.code() == absl::StatusCode::kNotFound || PgRelationMissing(st); }

// An id list as a PostgreSQL array literal, for `= ANY($1::bigint[])`.
std::string IdArray(const std::vector<SphereHeader>& headers) {
  std::string out = "{";
  for (size_t i = 0; i < headers.size(); ++i) out += (i ? "," : "") + std::to_string(headers[i].id);
  return out + "}";
}

// The corners of a box as the parameters $first.. $first+5, clamped into float4's range (the GiST
// keys are float4 boxes; the exact test is on the float8 columns).
void AddBox(PgParams* p, const Box3& box) {
  constexpr double kLim = 1e37;
  for (int i = 0; i < 3; ++i) p->Double(std::clamp(box.min[i], -kLim, kLim));
  for (int i = 0; i < 3; ++i) p->Double(std::clamp(box.max[i], -kLim, kLim));
}

// A 3-D segment whose n-D bounding box is the box of parameters $1..$6 (the &&& operand).
#define PG_BOX_1_6 "ST_MakeLine(ST_MakePoint($1, $2, $3), ST_MakePoint($4, $5, $6))"

}  // namespace

SphereHeader ReadPgSphere(const PgRows& r, int i) {
  SphereHeader h;
  h.id = r.Int(i, 0);
  h.pose.translation = {r.Double(i, 1), r.Double(i, 2), r.Double(i, 3)};
  h.pose.rotation = Eigen::Quaterniond(r.Double(i, 7), r.Double(i, 4), r.Double(i, 5), r.Double(i, 6));
  h.stamp = r.Double(i, 8);
  h.camera.kind = static_cast<CameraKind>(r.Int(i, 9));
  h.camera.width = static_cast<int>(r.Int(i, 10));
  h.camera.height = static_cast<int>(r.Int(i, 11));
  h.camera.fx = r.Double(i, 12);
  h.camera.fy = r.Double(i, 13);
  h.camera.cx = r.Double(i, 14);
  h.camera.cy = r.Double(i, 15);
  h.num_levels = static_cast<int>(r.Int(i, 16));
  h.provenance = r.Text(i, 17);
  h.revision = r.Int(i, 18);
  h.tile = {static_cast<int32_t>(r.Int(i, 19)), static_cast<int32_t>(r.Int(i, 20))};
  return h;
}


Result<MapInfo> PgMapStore::GetMapInfo() {
  for (bool primary : {false, true}) {
    auto info = MapInfoOn(primary);
    if (info.ok() || primary || !loc_.several_hosts || !NotReplayedYet(info.status())) return info;
  }
  return absl::InternalError("unreachable");
}

Result<MapInfo> PgMapStore::MapInfoOn(bool primary) {
  SM_ASSIGN_OR_RETURN(PgLease c, Reader(primary));
  auto r = c->Query(
      "SELECT name, uuid, revision, tile_size, has_origin, origin_lat, origin_lon, origin_alt, created_unix, creator,"
      " min_x, min_y, min_z, max_x, max_y, max_z, sphere_count, edge_count,"
      " (SELECT count(*) FROM tiles WHERE sphere_count > 0) FROM map_info");
  if (!r.ok()) return Named(r.status());
  if (r->rows() != 1) return absl::DataLossError("map_info row is missing");
  MapInfo info;
  info.name = r->Text(0, 0);
  info.uuid = r->Text(0, 1);
  info.revision = r->Int(0, 2);
  info.tile_size = r->Double(0, 3);
  info.has_geodetic_origin = r->Int(0, 4) != 0;
  info.origin_lat_deg = r->Double(0, 5);
  info.origin_lon_deg = r->Double(0, 6);
  info.origin_alt_m = r->Double(0, 7);
  info.created_unix = r->Int(0, 8);
  info.creator = r->Text(0, 9);
  info.bounds.min = {r->Double(0, 10), r->Double(0, 11), r->Double(0, 12)};
  info.bounds.max = {r->Double(0, 13), r->Double(0, 14), r->Double(0, 15)};
  info.sphere_count = r->Int(0, 16);
  info.edge_count = r->Int(0, 17);
  info.tile_count = r->Int(0, 18);
  return info;
}

Status PgMapStore::FillBlobLists(PgConn& c, std::vector<SphereHeader>* headers) {
  if (headers->empty()) return absl::OkStatus();
  const std::string ids = IdArray(*headers);
  PgParams p;
  p.Text(ids);
  SM_ASSIGN_OR_RETURN(PgRows r, c.Query("SELECT sphere_id, channel, level, codec, size FROM blobs"
                                        " WHERE sphere_id = ANY($1::bigint[]) ORDER BY sphere_id, channel, level",
                                        p));
  std::unordered_map<SphereId, std::vector<BlobInfo>> lists;
  for (int i = 0; i < r.rows(); ++i) {
    BlobInfo b;
    b.channel = static_cast<Channel>(r.Int(i, 1));
    b.level = static_cast<int>(r.Int(i, 2));
    b.codec = static_cast<uint8_t>(r.Int(i, 3));
    b.bytes = r.Int(i, 4);
    lists[r.Int(i, 0)].push_back(b);
  }
  for (SphereHeader& h : *headers) {
    auto it = lists.find(h.id);
    h.blobs = it == lists.end() ? std::vector<BlobInfo>{} : std::move(it->second);
  }
  return absl::OkStatus();
}

Result<SphereHeader> PgMapStore::HeaderOn(PgConn& c, SphereId id) {
  PgParams p;
  p.Int64(id);
  // One statement (one snapshot, one round trip): the row once per blob, with the blob's summary.
  SM_ASSIGN_OR_RETURN(PgRows r, c.Query("SELECT s.id, s.x, s.y, s.z, s.qx, s.qy, s.qz, s.qw, s.stamp, s.camera_kind,"
                                        " s.width, s.height, s.fx, s.fy, s.cx, s.cy, s.num_levels, s.provenance,"
                                        " s.revision, s.tx, s.ty, b.channel, b.level, b.codec, b.size FROM spheres s"
                                        " LEFT JOIN blobs b ON b.sphere_id = s.id WHERE s.id = $1"
                                        " ORDER BY b.channel, b.level",
                                        p));
  if (r.rows() == 0) return absl::NotFoundError("unknown sphere " + std::to_string(id));
  SphereHeader h = ReadPgSphere(r, 0);
  for (int i = 0; i < r.rows(); ++i) {
    if (r.null(i, 21)) continue;  // no blob
    BlobInfo b;
    b.channel = static_cast<Channel>(r.Int(i, 21));
    b.level = static_cast<int>(r.Int(i, 22));
    b.codec = static_cast<uint8_t>(r.Int(i, 23));
    b.bytes = r.Int(i, 24);
    h.blobs.push_back(b);
  }
  return h;
}

Result<SphereHeader> PgMapStore::GetSphereHeader(SphereId id) {
  Result<SphereHeader> h = absl::UnavailableError("no reader");
  {
    SM_ASSIGN_OR_RETURN(PgLease c, Reader());
    h = HeaderOn(*c, id);
  }
  if (!h.ok() && NotReplayedYet(h.status()) && loc_.several_hosts) {
    // A standby may not have replayed the sphere yet: the primary says.
    SM_ASSIGN_OR_RETURN(PgLease c, Reader(/*primary=*/true));
    h = HeaderOn(*c, id);
  }
  if (!h.ok() && h.status().code() != absl::StatusCode::kNotFound) return Named(h.status());
  return h;
}

Result<std::string> PgMapStore::GetBlob(SphereId id, Channel channel, int level) {
  Result<std::string> out = absl::UnavailableError("no reader");
  for (bool primary : {false, true}) {
    SM_ASSIGN_OR_RETURN(PgLease c, Reader(primary));
    PgParams p;
    p.Int64(id).Int32(static_cast<int>(channel)).Int32(level);
    // One statement: the blob, or whether the sphere exists (to say which is missing).
    auto r = c->Query("SELECT (SELECT data FROM blobs WHERE sphere_id = $1 AND channel = $2 AND level = $3),"
                      " EXISTS (SELECT 1 FROM spheres WHERE id = $1)",
                      p);
    if (!r.ok()) {
      out = Named(r.status());
    } else if (!r->null(0, 0)) {
      return std::string(r->Bytes(0, 0));
    } else if (r->Int(0, 1) == 0) {
      out = absl::NotFoundError("unknown sphere " + std::to_string(id));
    } else {
      out = absl::NotFoundError("sphere " + std::to_string(id) + " has no " + ChannelName(channel) +
                                " blob at level " + std::to_string(level));
    }
    // What a standby has not replayed yet, the primary may have.
    if (!loc_.several_hosts || !NotReplayedYet(out.status())) return out;
  }
  return out;
}

Result<std::vector<std::string>> PgMapStore::BlobsOn(PgConn& c, SphereId id,
                                                    const std::vector<std::pair<Channel, int>>& which,
                                                    Revision revision, bool* stale) {
  *stale = false;
  std::string keys = "{";
  for (size_t i = 0; i < which.size(); ++i) {
    keys += (i ? "," : "") + std::to_string(static_cast<int>(which[i].first) * 1000 + which[i].second);
  }
  keys += "}";
  PgParams p;
  p.Int64(id).Text(keys);
  // The sphere's revision in the same statement: blobs and revision of one snapshot.
  SM_ASSIGN_OR_RETURN(PgRows r, c.Query("SELECT b.channel, b.level, b.data, s.revision FROM spheres s"
                                        " JOIN blobs b ON b.sphere_id = s.id WHERE s.id = $1 AND"
                                        " b.channel * 1000 + b.level = ANY($2::int[])",
                                        p));
  std::vector<std::string> out(which.size());
  std::vector<bool> found(which.size(), false);
  for (int i = 0; i < r.rows(); ++i) {
    if (revision > 0 && r.Int(i, 3) != revision) {
      *stale = true;
      return out;
    }
    for (size_t j = 0; j < which.size(); ++j) {
      if (!found[j] && static_cast<int>(which[j].first) == r.Int(i, 0) && which[j].second == r.Int(i, 1)) {
        out[j] = std::string(r.Bytes(i, 2));
        found[j] = true;
      }
    }
  }
  for (size_t j = 0; j < which.size(); ++j) {
    if (!found[j]) {
      *stale = true;  // missing here: not there (GetBlob says which), or not replayed yet
      return out;
    }
  }
  return out;
}

Result<std::vector<std::string>> PgMapStore::GetBlobs(SphereId id, const std::vector<std::pair<Channel, int>>& which,
                                                     Revision revision) {
  if (which.empty()) return std::vector<std::string>{};
  bool stale = false;
  for (bool primary : {false, true}) {
    if (primary && !loc_.several_hosts) break;
    SM_ASSIGN_OR_RETURN(PgLease c, Reader(primary));
    auto got = BlobsOn(*c, id, which, revision, &stale);
    if (!got.ok() && !(loc_.several_hosts && !primary && NotReplayedYet(got.status()))) return Named(got.status());
    if (got.ok() && !stale) return got;
  }
  // Not as asked on the primary either: a blob that is not there, or a sphere rewritten since.
  for (const auto& [channel, level] : which) SM_RETURN_IF_ERROR(GetBlob(id, channel, level).status());
  return absl::AbortedError("sphere " + std::to_string(id) + " was rewritten while it was read");
}

Result<std::vector<Neighbor>> PgMapStore::Nearest(const Eigen::Vector3d& p, int k, double radius) {
  SM_RETURN_IF_ERROR(CheckNearestQuery(p, k, radius, options_.world_extent_m));
  if (use_index()) {
    SM_RETURN_IF_ERROR(EnsureIndex());
    const auto cand = index_->Nearest(p, k, radius);
    std::shared_lock<std::shared_mutex> lock(headers_mu_);
    return NeighborsOf(cand, headers_);
  }
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  // One statement, one snapshot: the GiST index's k nearest (by float4 keys: approximate) give an
  // exact upper bound r of the k-th distance (ST_3DDistance on the float8 coordinates); every
  // sphere in the box of half-width r is then read and ranked here on the exact doubles.
  PgParams q;
  q.Double(p.x()).Double(p.y()).Double(p.z()).Int64(k);
  const bool bounded = std::isfinite(radius);
  if (bounded) q.Double(radius);
  static constexpr char kBounded[] =
      "WITH knn AS (SELECT ST_3DDistance(geom, ST_MakePoint($1, $2, $3)) AS d FROM spheres"
      " WHERE ST_3DDWithin(geom, ST_MakePoint($1, $2, $3), $5)"
      " ORDER BY geom <<->> ST_MakePoint($1, $2, $3) LIMIT $4),"
      " lim AS (SELECT max(d) * (1 + 1e-12) + 1e-9 AS r FROM knn)"
      " SELECT " PG_SPHERE_COLUMNS " FROM spheres, lim WHERE geom &&& ST_MakeLine(ST_MakePoint($1 - r, $2 - r, $3 - r),"
      " ST_MakePoint($1 + r, $2 + r, $3 + r))";
  static constexpr char kUnbounded[] =
      "WITH knn AS (SELECT ST_3DDistance(geom, ST_MakePoint($1, $2, $3)) AS d FROM spheres"
      " ORDER BY geom <<->> ST_MakePoint($1, $2, $3) LIMIT $4),"
      " lim AS (SELECT max(d) * (1 + 1e-12) + 1e-9 AS r FROM knn)"
      " SELECT " PG_SPHERE_COLUMNS " FROM spheres, lim WHERE geom &&& ST_MakeLine(ST_MakePoint($1 - r, $2 - r, $3 - r),"
      " ST_MakePoint($1 + r, $2 + r, $3 + r))";
  auto r = c->Query(bounded ? kBounded : kUnbounded, q);
  if (!r.ok()) return Named(r.status());
  std::vector<Neighbor> hits;
  for (int i = 0; i < r->rows(); ++i) {
    SphereHeader h = ReadPgSphere(*r, i);
    const double d = (h.pose.translation - p).norm();
    if (d <= radius) hits.push_back({std::move(h), d});
  }
  std::sort(hits.begin(), hits.end(), [](const Neighbor& a, const Neighbor& b) {
    return a.distance != b.distance ? a.distance < b.distance : a.header.id < b.header.id;
  });
  if (static_cast<int>(hits.size()) > k) hits.resize(k);
  return hits;
}

Status PgMapStore::SpheresInBoxOn(PgConn& c, const Box3& box, std::vector<SphereHeader>* out) {
  PgParams p;
  AddBox(&p, box);
  SM_ASSIGN_OR_RETURN(PgRows r, c.Query("SELECT " PG_SPHERE_COLUMNS " FROM spheres WHERE geom &&& " PG_BOX_1_6
                                        " ORDER BY id",
                                        p));
  for (int i = 0; i < r.rows(); ++i) {
    SphereHeader h = ReadPgSphere(r, i);
    if (box.Contains(h.pose.translation)) out->push_back(std::move(h));
  }
  return absl::OkStatus();
}

Result<std::vector<SphereHeader>> PgMapStore::SpheresInBox(const Box3& box) {
  if (!box.IsValid()) return absl::InvalidArgumentError("box is not finite or has min > max");
  if (use_index()) {
    SM_RETURN_IF_ERROR(EnsureIndex());
    std::vector<SphereId> ids;
    index_->InBox(box, &ids);
    std::shared_lock<std::shared_mutex> lock(headers_mu_);
    return HeadersOf(std::move(ids), headers_, blob_lists_);
  }
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgSnapshot snap(*c);
  SM_RETURN_IF_ERROR(Named(snap.status()));
  std::vector<SphereHeader> out;
  SM_RETURN_IF_ERROR(Named(SpheresInBoxOn(*c, box, &out)));
  SM_RETURN_IF_ERROR(Named(FillBlobLists(*c, &out)));
  return out;
}

Result<std::vector<TileInfo>> PgMapStore::Tiles(PgConn& c, const char* sql, const PgParams& params) {
  SM_ASSIGN_OR_RETURN(PgRows r, c.Query(sql, params));
  std::vector<TileInfo> out;
  out.reserve(r.rows());
  for (int i = 0; i < r.rows(); ++i) {
    TileInfo t;
    t.key = {static_cast<int32_t>(r.Int(i, 0)), static_cast<int32_t>(r.Int(i, 1))};
    t.revision = r.Int(i, 2);
    t.content_hash = static_cast<uint64_t>(r.Int(i, 3));
    t.sphere_count = r.Int(i, 4);
    t.origin = {t.key.tx * tile_size_, t.key.ty * tile_size_};
    out.push_back(t);
  }
  return out;
}

Result<std::vector<TileInfo>> PgMapStore::TilesInBox(const Box3& box) {
  if (!box.IsValid()) return absl::InvalidArgumentError("box is not finite or has min > max");
  const auto range = TileRange(box, tile_size_);
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgParams p;
  p.Int32(range.first.tx).Int32(range.second.tx).Int32(range.first.ty).Int32(range.second.ty);
  auto t = Tiles(*c,
                 "SELECT tx, ty, revision, content_hash, sphere_count FROM tiles WHERE tx BETWEEN $1 AND $2"
                 " AND ty BETWEEN $3 AND $4 AND sphere_count > 0 ORDER BY tx, ty",
                 p);
  if (!t.ok()) return Named(t.status());
  return t;
}

Result<TileInfo> PgMapStore::GetTile(TileKey key) {
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgParams p;
  p.Int32(key.tx).Int32(key.ty);
  auto t = Tiles(*c,
                 "SELECT tx, ty, revision, content_hash, sphere_count FROM tiles WHERE tx = $1 AND ty = $2"
                 " AND sphere_count > 0",
                 p);
  if (!t.ok()) return Named(t.status());
  if (t->empty()) return absl::NotFoundError("no tile (" + std::to_string(key.tx) + ", " + std::to_string(key.ty) + ")");
  return (*t)[0];
}

Result<std::vector<TileInfo>> PgMapStore::TilesChangedSince(Revision since) {
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgParams p;
  p.Int64(since);
  auto t = Tiles(*c,
                 "SELECT tx, ty, revision, content_hash, sphere_count FROM tiles WHERE revision > $1"
                 " ORDER BY revision, tx, ty",
                 p);
  if (!t.ok()) return Named(t.status());
  return t;
}

Result<std::vector<SphereHeader>> PgMapStore::SpheresOfTile(TileKey key) {
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgSnapshot snap(*c);
  SM_RETURN_IF_ERROR(Named(snap.status()));
  PgParams p;
  p.Int32(key.tx).Int32(key.ty);
  auto r = c->Query("SELECT " PG_SPHERE_COLUMNS " FROM spheres WHERE tx = $1 AND ty = $2 ORDER BY id", p);
  if (!r.ok()) return Named(r.status());
  std::vector<SphereHeader> out = ReadSpheres(*r);
  if (out.empty()) return absl::NotFoundError("no tile (" + std::to_string(key.tx) + ", " + std::to_string(key.ty) + ")");
  SM_RETURN_IF_ERROR(Named(FillBlobLists(*c, &out)));
  return out;
}

Result<Edge> PgMapStore::GetEdge(EdgeId id) {
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgParams p;
  p.Int64(id);
  auto r = c->Query("SELECT " PG_EDGE_COLUMNS " FROM edges WHERE id = $1", p);
  if (!r.ok()) return Named(r.status());
  if (r->rows() == 0) return absl::NotFoundError("unknown edge " + std::to_string(id));
  return ReadEdge(*r, 0);
}

Result<std::vector<Edge>> PgMapStore::EdgesOf(SphereId id) {
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgParams p;
  p.Int64(id);
  auto r = c->Query("SELECT " PG_EDGE_COLUMNS " FROM edges WHERE from_id = $1 OR to_id = $1 ORDER BY id", p);
  if (!r.ok()) return Named(r.status());
  std::vector<Edge> out;
  for (int i = 0; i < r->rows(); ++i) out.push_back(ReadEdge(*r, i));
  return out;
}

Result<Graph> PgMapStore::GraphInBox(const Box3& box) {
  if (!box.IsValid()) return absl::InvalidArgumentError("box is not finite or has min > max");
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgSnapshot snap(*c);
  SM_RETURN_IF_ERROR(Named(snap.status()));
  Graph g;
  SM_RETURN_IF_ERROR(Named(SpheresInBoxOn(*c, box, &g.spheres)));
  SM_RETURN_IF_ERROR(Named(FillBlobLists(*c, &g.spheres)));
  if (g.spheres.empty()) return g;
  const std::string ids = IdArray(g.spheres);
  PgParams p;
  p.Text(ids);
  auto r = c->Query("SELECT " PG_EDGE_COLUMNS " FROM edges WHERE from_id = ANY($1::bigint[]) OR"
                    " to_id = ANY($1::bigint[]) ORDER BY id",
                    p);
  if (!r.ok()) return Named(r.status());
  for (int i = 0; i < r->rows(); ++i) g.edges.push_back(ReadEdge(*r, i));
  return g;
}

Result<std::vector<SphereHeader>> PgMapStore::ScanFrom(SphereId from, int limit) {
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgSnapshot snap(*c);
  SM_RETURN_IF_ERROR(Named(snap.status()));
  PgParams p;
  p.Int64(from).Int64(limit);
  auto r = c->Query("SELECT " PG_SPHERE_COLUMNS " FROM spheres WHERE id >= $1 ORDER BY id LIMIT $2", p);
  if (!r.ok()) return Named(r.status());
  std::vector<SphereHeader> out = ReadSpheres(*r);
  SM_RETURN_IF_ERROR(Named(FillBlobLists(*c, &out)));
  return out;
}

std::unique_ptr<SphereIterator> PgMapStore::NewSphereIterator() {
  return NewPagedSphereIterator([this](SphereId from, int limit) { return ScanFrom(from, limit); });
}

Result<MapStats> PgMapStore::GetStats() {
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgSnapshot snap(*c);
  SM_RETURN_IF_ERROR(Named(snap.status()));
  MapStats stats;
  auto ch = c->Query("SELECT channel, level, codec, count(*), sum(size)::bigint FROM blobs"
                     " GROUP BY channel, level, codec ORDER BY channel, level, codec");
  if (!ch.ok()) return Named(ch.status());
  for (int i = 0; i < ch->rows(); ++i) {
    ChannelStat cs;
    cs.channel = static_cast<Channel>(ch->Int(i, 0));
    cs.level = static_cast<int>(ch->Int(i, 1));
    cs.codec = static_cast<uint8_t>(ch->Int(i, 2));
    cs.blobs = ch->Int(i, 3);
    cs.bytes = ch->Int(i, 4);
    stats.channels.push_back(cs);
  }
  auto ed = c->Query("SELECT kind, count(*) FROM edges GROUP BY kind");
  if (!ed.ok()) return Named(ed.status());
  for (int i = 0; i < ed->rows(); ++i) {
    const int64_t kind = ed->Int(i, 0);
    if (kind >= 1 && kind <= 3) stats.edges_by_kind[kind] = ed->Int(i, 1);
  }
  // The map's tables with their indexes and TOAST: what the map costs the database.
  PgParams p;
  p.Text(loc_.schema);
  auto size = c->Query("SELECT coalesce(sum(pg_total_relation_size(c.oid)), 0)::bigint FROM pg_class c"
                       " JOIN pg_namespace n ON n.oid = c.relnamespace WHERE n.nspname = $1 AND c.relkind = 'r'",
                       p);
  if (!size.ok()) return Named(size.status());
  stats.file_bytes = size->Int(0, 0);
  return stats;
}

Result<std::vector<std::string>> PgMapStore::IntegrityCheck() {
  // PostgreSQL keeps its own pages sound (checksums are the cluster's: initdb -k); what can go wrong
  // in a map is between its rows, so each check compares what the rows say of each other.
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgSnapshot snap(*c);
  SM_RETURN_IF_ERROR(Named(snap.status()));
  struct Check {
    const char* what;
    const char* sql;  // one row a problem, its first column a description
  };
  static const Check kChecks[] = {
      {"map_info counts",
       "SELECT 'map_info says ' || m.sphere_count || ' spheres and ' || m.edge_count || ' edges, the tables hold ' ||"
       " (SELECT count(*) FROM spheres) || ' and ' || (SELECT count(*) FROM edges) FROM map_info m"
       " WHERE m.sphere_count <> (SELECT count(*) FROM spheres) OR m.edge_count <> (SELECT count(*) FROM edges)"},
      {"tile counts and hashes",
       "SELECT 'tile (' || t.tx || ', ' || t.ty || '): ' || t.sphere_count || ' spheres and hash ' || t.content_hash ||"
       " ' recorded, ' || count(s.id) || ' and ' || coalesce(bit_xor(s.content_hash), 0) || ' stored'"
       " FROM tiles t LEFT JOIN spheres s ON s.tx = t.tx AND s.ty = t.ty GROUP BY t.tx, t.ty, t.sphere_count,"
       " t.content_hash HAVING t.sphere_count <> count(s.id) OR t.content_hash <> coalesce(bit_xor(s.content_hash), 0)"},
      {"spheres without a tile row",
       "SELECT 'sphere ' || s.id || ' is in tile (' || s.tx || ', ' || s.ty || ') which has no row' FROM spheres s"
       " LEFT JOIN tiles t ON t.tx = s.tx AND t.ty = s.ty WHERE t.tx IS NULL"},
      {"sphere tiles",
       "SELECT 'sphere ' || s.id || ' at x ' || s.x || ', y ' || s.y || ' is filed in tile (' || s.tx || ', ' || s.ty ||"
       " ')' FROM spheres s, map_info m WHERE floor(s.x / m.tile_size) <> s.tx OR floor(s.y / m.tile_size) <> s.ty"},
      {"sphere geometry",
       "SELECT 'sphere ' || id || ': its indexed point differs from its pose' FROM spheres"
       " WHERE ST_X(geom) <> x OR ST_Y(geom) <> y OR ST_Z(geom) <> z"},
      {"blob sizes",
       "SELECT 'blob of sphere ' || sphere_id || ' (channel ' || channel || ', level ' || level || '): size ' || size ||"
       " ' recorded, ' || length(data) || ' stored' FROM blobs WHERE size <> length(data)"},
      {"edges",
       "SELECT 'edge ' || id || ': information of ' || length(information) || ' bytes' FROM edges"
       " WHERE length(information) <> 288"},
  };
  std::vector<std::string> problems;
  for (const Check& check : kChecks) {
    auto r = c->Query(check.sql);
    if (!r.ok()) return Named(r.status());
    for (int i = 0; i < r->rows() && problems.size() < 100; ++i) problems.push_back(r->Text(i, 0));
  }
  return problems;
}

Status PgMapStore::Backup(const std::filesystem::path& to) {
  // A backup of a database map is a map file (what `spheremap copy` makes): a consistent copy
  // taken while writers go on is the database's job (pg_dump); this copy reads the map sphere by
  // sphere and verifies the tiles' content hashes at the end (map_copy.h).
  std::error_code ec;
  if (std::filesystem::exists(to, ec)) return absl::AlreadyExistsError("backup target " + to.string() + " exists");
  SM_ASSIGN_OR_RETURN(MapInfo info, GetMapInfo());
  Options o;
  o.error_if_exists = true;
  o.map_name = info.name;
  o.tile_size = info.tile_size;
  SM_ASSIGN_OR_RETURN(auto dst, MapStore::Open(o, to));
  Status st = CopyMap(*this, *dst).status();
  dst.reset();
  if (!st.ok()) {
    for (const char* side : {"", "-wal", "-shm"}) std::filesystem::remove(to.string() + side, ec);
  }
  return st;
}

Result<std::string> PgMapStore::GetArtifact(const std::string& name, ArtifactInfo* info) {
  if (name.empty() || name.size() > 256) return absl::InvalidArgumentError("artifact name must be 1 to 256 bytes");
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgParams p;
  p.Text(name);
  auto r = c->Query("SELECT map_revision, crc, data FROM artifacts WHERE name = $1", p);
  if (!r.ok()) return Named(r.status());
  if (r->rows() == 0) return absl::NotFoundError("no artifact '" + name + "' in the map");
  std::string data(r->Bytes(0, 2));
  if (Crc32(data) != static_cast<uint32_t>(r->Int(0, 1))) {
    return absl::DataLossError("artifact '" + name + "' fails its checksum");
  }
  if (info) {
    info->name = name;
    info->map_revision = r->Int(0, 0);
    info->bytes = static_cast<int64_t>(data.size());
  }
  return data;
}

Result<std::vector<ArtifactInfo>> PgMapStore::ListArtifacts(const std::string& prefix) {
  SM_ASSIGN_OR_RETURN(PgLease c, Reader());
  PgParams p;
  p.Text(prefix);
  auto r = c->Query("SELECT name, map_revision, length(data)::bigint FROM artifacts"
                    " WHERE left(name, length($1)) = $1 ORDER BY name COLLATE \"C\"",
                    p);
  if (!r.ok()) return Named(r.status());
  std::vector<ArtifactInfo> out;
  for (int i = 0; i < r->rows(); ++i) out.push_back({r->Text(i, 0), r->Int(i, 1), r->Int(i, 2)});
  return out;
}

}  // namespace spheremap::mapstore::internal
