// PgMapStore's memory index (Options::memory_index), kept current by the map's notifications
// (pg_store.h).

#include <algorithm>

#include "pg_store.h"
#include "store_common.h"

namespace spheremap::mapstore::internal {

namespace {

// Every sphere of the tiles in `tiles` (all of them when null), with blob lists, on `c` (inside the
// caller's snapshot).
Result<std::vector<SphereHeader>> ReadTiles(PgConn& c, const std::vector<TileInfo>* tiles) {
  std::string where;
  PgParams p;
  std::string txs, tys;
  if (tiles) {
    if (tiles->empty()) return std::vector<SphereHeader>{};
    txs = "{";
    tys = "{";
    for (size_t i = 0; i < tiles->size(); ++i) {
      txs += (i ? "," : "") + std::to_string((*tiles)[i].key.tx);
      tys += (i ? "," : "") + std::to_string((*tiles)[i].key.ty);
    }
    txs += "}";
    tys += "}";
    p.Text(txs).Text(tys);
  }
  static constexpr char kAll[] = "SELECT " PG_SPHERE_COLUMNS " FROM spheres";
  static constexpr char kSome[] =
      "SELECT " PG_SPHERE_COLUMNS " FROM spheres WHERE (tx, ty) IN"
      " (SELECT * FROM unnest($1::int[], $2::int[]))";
  SM_ASSIGN_OR_RETURN(PgRows rows, c.Query(tiles ? kSome : kAll, p));
  std::vector<SphereHeader> out;
  out.reserve(rows.rows());
  std::unordered_map<SphereId, size_t> at;
  for (int i = 0; i < rows.rows(); ++i) {
    at[rows.Int(i, 0)] = out.size();
    out.push_back(ReadPgSphere(rows, i));
  }
  static constexpr char kAllBlobs[] =
      "SELECT sphere_id, channel, level, codec, size FROM blobs ORDER BY sphere_id, channel, level";
  static constexpr char kSomeBlobs[] =
      "SELECT b.sphere_id, b.channel, b.level, b.codec, b.size FROM blobs b JOIN spheres s ON s.id = b.sphere_id"
      " WHERE (s.tx, s.ty) IN (SELECT * FROM unnest($1::int[], $2::int[])) ORDER BY b.sphere_id, b.channel, b.level";
  SM_ASSIGN_OR_RETURN(PgRows blobs, c.Query(tiles ? kSomeBlobs : kAllBlobs, p));
  for (int i = 0; i < blobs.rows(); ++i) {
    auto it = at.find(blobs.Int(i, 0));
    if (it == at.end()) continue;
    BlobInfo b;
    b.channel = static_cast<Channel>(blobs.Int(i, 1));
    b.level = static_cast<int>(blobs.Int(i, 2));
    b.codec = static_cast<uint8_t>(blobs.Int(i, 3));
    b.bytes = blobs.Int(i, 4);
    out[it->second].blobs.push_back(b);
  }
  return out;
}

}  // namespace

void PgMapStore::Keep(SphereHeader h, PositionIndex* index) {
  index->Upsert(h.id, h.pose.translation);
  tile_members_[{h.tile.tx, h.tile.ty}].push_back(h.id);
  const SphereId id = h.id;
  blob_lists_[id] = std::move(h.blobs);
  h.blobs.clear();
  headers_[id] = std::move(h);
}

Status PgMapStore::EnsureIndex() {
  if (index_ready_) return absl::OkStatus();
  std::lock_guard<std::mutex> lock(index_mu_);
  if (index_ready_) return absl::OkStatus();
  if (!index_status_.ok()) return index_status_;
  auto build = [&]() -> Status {
    // The watcher first, listening before the scan, so that no commit between the scan and the
    // LISTEN is missed: a notification before the scan finishes only makes a refresh that finds
    // nothing new. (Start returned before its thread's LISTEN: a commit in between was lost and
    // the index stale until the next one — pg_store_test under load.) A watcher not listening in
    // 5 s (the server away) reports kResync once it is, and the refresh then catches up.
    const std::string schema = loc_.schema;
    SM_ASSIGN_OR_RETURN(watcher_, DatabaseWatcher::Start(loc_.conninfo, [this](const MapChange& c) {
      if (c.kind == MapChange::Kind::kResync || (c.kind == MapChange::Kind::kWritten && c.map == loc_.map)) {
        (void)RefreshIndex();  // an error leaves the index as it was: the next notification retries
      }
    }));
    (void)watcher_->WaitUntilListening(5.0);
    SM_ASSIGN_OR_RETURN(PgLease c, Reader(/*primary=*/true));
    PgSnapshot snap(*c);
    SM_RETURN_IF_ERROR(snap.status());
    SM_ASSIGN_OR_RETURN(PgRows rev, c->Query("SELECT revision FROM map_info"));
    if (rev.rows() != 1) return absl::DataLossError("map_info row is missing");
    SM_ASSIGN_OR_RETURN(std::vector<SphereHeader> all, ReadTiles(*c, nullptr));
    auto index = std::make_unique<PositionIndex>(tile_size_ / 4);
    std::unique_lock<std::shared_mutex> hold(headers_mu_);
    for (SphereHeader& h : all) Keep(std::move(h), index.get());
    index_ = std::move(index);
    index_revision_ = rev.Int(0, 0);
    return absl::OkStatus();
  };
  Status st = build();
  if (!st.ok()) {
    watcher_.reset();
    // The map's schema dropped after this store was opened (another replica deleted the map):
    // what a client asks of it is not found, not an internal error naming the database.
    if (PgRelationMissing(st)) return absl::NotFoundError("map '" + loc_.map + "' is not in the database (deleted)");
    return Named(st);  // not kept: the next query tries again (the database may be back)
  }
  index_ready_ = true;
  return absl::OkStatus();
}

Status PgMapStore::RefreshIndex() {
  if (!index_ready_) return absl::OkStatus();
  std::lock_guard<std::mutex> lock(index_mu_);
  SM_ASSIGN_OR_RETURN(PgLease c, Reader(/*primary=*/true));  // as new as the notification
  PgSnapshot snap(*c);
  SM_RETURN_IF_ERROR(snap.status());
  SM_ASSIGN_OR_RETURN(PgRows rev, c->Query("SELECT revision FROM map_info"));
  if (rev.rows() != 1) return absl::DataLossError("map_info row is missing");
  const Revision now = rev.Int(0, 0);
  if (now <= index_revision_) return absl::OkStatus();
  PgParams since;
  since.Int64(index_revision_);
  SM_ASSIGN_OR_RETURN(std::vector<TileInfo> changed,
                      Tiles(*c, "SELECT tx, ty, revision, content_hash, sphere_count FROM tiles WHERE revision > $1",
                            since));
  SM_ASSIGN_OR_RETURN(std::vector<SphereHeader> fresh, ReadTiles(*c, &changed));
  std::unique_lock<std::shared_mutex> hold(headers_mu_);
  // Every sphere of a changed tile is replaced by what the tile holds now (a sphere that moved
  // between tiles is in both: gone from one, read in the other).
  for (const TileInfo& t : changed) {
    auto it = tile_members_.find({t.key.tx, t.key.ty});
    if (it == tile_members_.end()) continue;
    for (SphereId id : it->second) {
      index_->Erase(id);
      headers_.erase(id);
      blob_lists_.erase(id);
    }
    tile_members_.erase(it);
  }
  for (SphereHeader& h : fresh) {
    Keep(std::move(h), index_.get());
  }
  index_revision_ = now;
  return absl::OkStatus();
}

}  // namespace spheremap::mapstore::internal
