#include "mapstore/map_diff.h"

#include <algorithm>
#include <map>
#include <set>

namespace spheremap::mapstore {

const char* TileChangeName(TileChange c) {
  switch (c) {
    case TileChange::kSame: return "same";
    case TileChange::kChanged: return "changed";
    case TileChange::kOnlyOld: return "only_old";
    case TileChange::kOnlyNew: return "only_new";
  }
  return "unknown";
}

Result<std::vector<TileDiff>> DiffMaps(MapStore& old_map, MapStore& new_map) {
  if (std::abs(old_map.tile_size() - new_map.tile_size()) > 1e-9) {
    return absl::InvalidArgumentError("map-diff: tile sizes differ (" + std::to_string(old_map.tile_size()) + " m vs " +
                                      std::to_string(new_map.tile_size()) + " m)");
  }
  SM_ASSIGN_OR_RETURN(std::vector<TileInfo> a, old_map.TilesInBox());
  SM_ASSIGN_OR_RETURN(std::vector<TileInfo> b, new_map.TilesInBox());
  std::map<TileKey, TileDiff> all;
  auto add = [&](const std::vector<TileInfo>& tiles, int64_t TileDiff::*count, uint64_t TileDiff::*hash) {
    for (const TileInfo& t : tiles) {
      if (t.sphere_count == 0) continue;  // a tile that lost all its spheres
      TileDiff& d = all[t.key];
      d.key = t.key;
      d.*count = t.sphere_count;
      d.*hash = t.content_hash;
    }
  };
  add(a, &TileDiff::old_spheres, &TileDiff::old_hash);
  add(b, &TileDiff::new_spheres, &TileDiff::new_hash);
  std::vector<TileDiff> out;
  for (auto& [key, d] : all) {
    if (d.old_spheres == 0) {
      d.change = TileChange::kOnlyNew;
    } else if (d.new_spheres == 0) {
      d.change = TileChange::kOnlyOld;
    } else {
      d.change = d.old_hash == d.new_hash ? TileChange::kSame : TileChange::kChanged;
    }
    out.push_back(d);
  }
  return out;
}

Result<ApplyReport> ApplyNewTiles(MapStore& old_map, MapStore& new_map, const std::vector<TileDiff>& diff,
                                  double seam_distance) {
  ApplyReport report;
  WriteBatch batch;
  std::set<SphereId> removed;
  std::vector<SphereHeader> added;  // new-map headers
  for (const TileDiff& d : diff) {
    if (d.change != TileChange::kChanged && d.change != TileChange::kOnlyNew) continue;
    ++report.tiles;
    if (d.change == TileChange::kChanged) {
      SM_ASSIGN_OR_RETURN(auto olds, old_map.SpheresOfTile(d.key));
      for (const auto& h : olds) {
        batch.DeleteSphere(h.id);
        removed.insert(h.id);
      }
    }
    SM_ASSIGN_OR_RETURN(auto news, new_map.SpheresOfTile(d.key));
    for (auto& h : news) added.push_back(std::move(h));
  }
  if (report.tiles == 0) {
    SM_ASSIGN_OR_RETURN(MapInfo info, old_map.GetMapInfo());
    report.revision = info.revision;
    return report;
  }
  // Fresh ids above both maps' ids.
  SphereId next = 1;
  {
    auto it = old_map.NewSphereIterator();
    for (it->SeekToFirst(); it->Valid(); it->Next()) next = std::max(next, it->header().id + 1);
    SM_RETURN_IF_ERROR(it->status());
  }
  std::map<SphereId, SphereId> new_id;  // new-map id -> id in the old map
  std::map<SphereId, Pose> pose_of;     // by id in the old map
  for (SphereHeader h : added) {
    std::vector<EncodedBlob> blobs;
    for (const BlobInfo& b : h.blobs) {
      SM_ASSIGN_OR_RETURN(std::string bytes, new_map.GetBlob(h.id, b.channel, b.level));
      blobs.push_back({b.channel, b.level, std::move(bytes)});
    }
    const SphereId id = next++;
    new_id[h.id] = id;
    h.id = id;
    pose_of[id] = h.pose;
    batch.PutSphere(std::move(h), std::move(blobs));
  }
  report.spheres_added = static_cast<int>(added.size());
  report.spheres_removed = static_cast<int>(removed.size());
  // The new map's edges among the added spheres.
  std::set<std::pair<SphereId, SphereId>> linked;
  std::set<SphereId> has_edge;
  for (const SphereHeader& h : added) {
    SM_ASSIGN_OR_RETURN(auto edges, new_map.EdgesOf(h.id));
    for (Edge e : edges) {
      if (!new_id.count(e.from) || !new_id.count(e.to)) continue;
      const auto pair = std::make_pair(std::min(e.from, e.to), std::max(e.from, e.to));
      if (!linked.insert(pair).second) continue;
      e.id = kInvalidEdgeId;
      e.from = new_id[e.from];
      e.to = new_id[e.to];
      has_edge.insert(e.from);
      has_edge.insert(e.to);
      batch.PutEdge(e);
      ++report.edges_added;
    }
  }
  // Seams: each added sphere is linked to the nearest kept old sphere nearby, so that the graph
  // stays connected across the boundary of the re-mapped area.
  for (const auto& [old_id_in_new, id] : new_id) {
    SM_ASSIGN_OR_RETURN(auto near, old_map.Nearest(pose_of[id].translation, 8, seam_distance));
    for (const Neighbor& n : near) {
      if (removed.count(n.header.id)) continue;
      Edge e;
      e.from = n.header.id;
      e.to = id;
      e.kind = EdgeKind::kExternal;
      e.from_T_to = n.header.pose.Inverse() * pose_of[id];
      batch.PutEdge(e);
      ++report.edges_added;
      break;
    }
  }
  SM_ASSIGN_OR_RETURN(WriteResult w, old_map.Write(batch));
  report.revision = w.revision;
  return report;
}

}  // namespace spheremap::mapstore
