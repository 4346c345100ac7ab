#pragma once
// The map as GeoJSON (RFC 7946; `spheremap export-geojson`): a FeatureCollection of the spheres
// (Point, [lon, lat, height]; properties kind "sphere", id, revision, stamp, tile), the graph's
// edges (LineString between the two spheres; kind "edge", id, edge_kind, from, to) and the tiles
// (Polygon of the tile's cell at the map frame's z = 0, counter-clockwise; kind "tile", tx, ty,
// spheres, revision). Positions go through the map's geodetic origin (mapstore/geodesy.h):
// FailedPrecondition for a map without one.
// Thread-safety: as MapStore's reads.

#include <string>

#include "core/status.h"
#include "mapstore/geodesy.h"
#include "mapstore/map_store.h"

namespace spheremap::mapstore {

// The GeoJSON text (coordinates with 9 decimals of a degree, ~0.1 mm).
Result<std::string> MapToGeoJson(MapStore& store);

}  // namespace spheremap::mapstore
