#pragma once
// CopyMap: one map into another, across backends (a SQLite file <-> a PostgreSQL map), verified.
//
//   auto src = MapStore::Open(ro, "city.db");
//   auto dst = MapStore::Open(o, "postgresql://db.example/maps?map=city");   // new, empty
//   auto report = CopyMap(**src, **dst);
//
// Copies the map's name and geodetic origin, every sphere with its id, header and blobs exactly as
// stored (no decode), every edge with its id, and every artifact; in batches of whole spheres, so an
// interrupted copy leaves whole spheres. Verified at the end: the destination's tiles (keys, sphere
// counts, content hashes — a function of the spheres' content and their blobs' CRCs and sizes),
// sphere and edge counts and artifact list equal the source's, else DataLoss. The destination must
// be empty (FailedPrecondition otherwise) and have the source's tile size. Reads a consistent map
// only while nothing writes to the source (the copy is not one snapshot).

#include <cstdint>
#include <functional>

#include "core/status.h"
#include "mapstore/map_store.h"

namespace spheremap::mapstore {

struct CopyOptions {
  // Spheres per write batch (and the blob bytes a batch holds at most before it is written).
  int spheres_per_batch = 64;
  int64_t bytes_per_batch = int64_t(64) << 20;
  // Called after each written batch with the spheres copied and the source's count.
  std::function<void(int64_t done, int64_t total)> progress;
};

struct CopyReport {
  int64_t spheres = 0, edges = 0, blobs = 0, artifacts = 0;
  int64_t blob_bytes = 0;
  int64_t tiles_verified = 0;
};

Result<CopyReport> CopyMap(MapStore& from, MapStore& to, const CopyOptions& options = {});

}  // namespace spheremap::mapstore
