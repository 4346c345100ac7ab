#pragma once
// What every MapStore backend checks and computes the same way (private to mapstore/src): the
// validation of a put and of an edge, the content hashes that make a tile's hash a function of its
// content only (identical in a SQLite file, a PostgreSQL map and a served copy), the tile range of
// a box.

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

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

// InvalidArgument for a Nearest query whose position is not finite or beyond the world extent, or
// whose k or radius is not positive.
Status CheckNearestQuery(const Eigen::Vector3d& p, int k, double radius, double world_extent_m);

// InvalidArgument for an empty name or a geodetic origin out of range (UpdateMapInfo).
Status CheckMapInfoUpdate(const std::string& name, bool has_origin, double lat, double lon, double alt);

// A random (version 4) UUID, the map's identity.
std::string NewUuid();

// The SphereIterator of every backend: pages of `kPage` headers (with blob lists) read by `scan`
// (ids >= from, ascending, at most `limit`), each page a fresh read.
using ScanFn = std::function<Result<std::vector<SphereHeader>>(SphereId from, int limit)>;
std::unique_ptr<SphereIterator> NewPagedSphereIterator(ScanFn scan);

// The answers of a memory index (Options::memory_index), from its caches of headers as stored
// (no blob list) and blob lists; ids gone from the caches since the index answered are skipped.
// The caller holds the caches' lock.
using HeaderCache = std::unordered_map<SphereId, SphereHeader>;
using BlobListCache = std::unordered_map<SphereId, std::vector<BlobInfo>>;
std::vector<Neighbor> NeighborsOf(const std::vector<std::pair<double, SphereId>>& candidates, const HeaderCache& headers);
// Headers with their blob lists, ascending ids.
std::vector<SphereHeader> HeadersOf(std::vector<SphereId> ids, const HeaderCache& headers, const BlobListCache& blobs);

// Tile keys of a box's corners, clamped to the representable tile range (boxes may be huge).
std::pair<TileKey, TileKey> TileRange(const Box3& box, double tile_size);

}  // namespace spheremap::mapstore::internal
