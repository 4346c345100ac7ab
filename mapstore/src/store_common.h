#pragma once
// What every MapStore backend checks and computes the same way (private to mapstore/src): the
// validation of a put and of an edge, the content hashes that make a tile's hash a function of its
// content only (identical in a SQLite file, a PostgreSQL map and a served copy), the tile range of
// a box.

#include <array>
#include <cstdint>
#include <utility>

#include "core/status.h"
#include "mapstore/map_store.h"

namespace spheremap::mapstore::internal {

// FNV-1a over bytes, chained through `h` (content hashes of spheres and tiles).
uint64_t Fnv1a(const void* data, size_t n, uint64_t h = 1469598103934665603ull);

// InvalidArgument naming the sphere and the problem: negative id, pose not finite or not unit,
// outside the world extent, stamp, provenance over kMaxProvenanceBytes, camera, blobs (decoded and
// checked against the sphere when options.validate_blobs, else their headers), two blobs for one
// channel and level.
Status ValidatePut(const WriteBatch::Put& put, const Options& options);
// InvalidArgument for an edge whose pose or information is not finite or whose ends are not ids > 0.
Status ValidateEdge(const Edge& e);

// A function of the sphere's content as stored (the quaternion as CanonicalRotation keeps it, so
// that a map re-ingested from its own rows stores and hashes the values it read; not its id, which
// a batch may leave to the map) and of its blobs in any order.
uint64_t SphereHash(const WriteBatch::Put& put);

// An edge's relative pose as stored: translation, then the canonical quaternion (x, y, z, w).
std::array<double, 7> EdgePoseValues(const Edge& e);

// Tile keys of a box's corners, clamped to the representable tile range (boxes may be huge).
std::pair<TileKey, TileKey> TileRange(const Box3& box, double tile_size);

}  // namespace spheremap::mapstore::internal
