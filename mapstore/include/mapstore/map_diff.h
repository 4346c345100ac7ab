#pragma once
// Re-mapping an area: compare a map with a newer map of (part of) the same area tile by tile, and
// apply the newer map's tiles to the older one as one new revision (one transaction: all the
// replaced tiles or none). Both maps must share their frame and tile size.
// Thread-safety: free functions; the stores' own rules apply.

#include <vector>

#include "mapstore/map_store.h"

namespace spheremap::mapstore {

enum class TileChange {
  kSame,      // both have the tile with the same content hash
  kChanged,   // both have it, contents differ
  kOnlyOld,   // only the old map has it (not re-mapped)
  kOnlyNew,   // only the new map has it (newly mapped area)
};
const char* TileChangeName(TileChange c);

struct TileDiff {
  TileKey key;
  TileChange change = TileChange::kSame;
  int64_t old_spheres = 0, new_spheres = 0;
  uint64_t old_hash = 0, new_hash = 0;
};

// Every tile of either map, in key order. InvalidArgument when the tile sizes differ.
Result<std::vector<TileDiff>> DiffMaps(MapStore& old_map, MapStore& new_map);

struct ApplyReport {
  Revision revision = 0;      // the old map's revision after the apply
  int tiles = 0;              // tiles replaced or added
  int spheres_removed = 0, spheres_added = 0;
  int edges_added = 0;        // the new map's edges among the added spheres + links at the seams
};

// Replaces, in `old_map`, the spheres of every tile that is kChanged or kOnlyNew by the new map's
// spheres of that tile (blobs as stored, fresh ids), with the new map's edges among them; each added
// sphere within `seam_distance` of a kept old sphere (the seams of the re-mapped area) is linked to
// the nearest one by an external edge (relative pose from the two poses).
Result<ApplyReport> ApplyNewTiles(MapStore& old_map, MapStore& new_map, const std::vector<TileDiff>& diff,
                                  double seam_distance = 10.0);

}  // namespace spheremap::mapstore
