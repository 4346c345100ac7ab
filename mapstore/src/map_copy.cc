#include "mapstore/map_copy.h"

#include <string>
#include <vector>

namespace spheremap::mapstore {

Result<CopyReport> CopyMap(MapStore& from, MapStore& to, const CopyOptions& options) {
  if (options.spheres_per_batch < 1 || options.bytes_per_batch < 1) {
    return absl::InvalidArgumentError("copy batches must hold at least one sphere and one byte");
  }
  SM_ASSIGN_OR_RETURN(const MapInfo src, from.GetMapInfo());
  SM_ASSIGN_OR_RETURN(const MapInfo dst, to.GetMapInfo());
  if (dst.sphere_count != 0 || dst.edge_count != 0) {
    return absl::FailedPreconditionError("the destination map is not empty (" + std::to_string(dst.sphere_count) +
                                         " spheres)");
  }
  if (dst.tile_size != src.tile_size) {
    return absl::FailedPreconditionError("the destination's tile size (" + std::to_string(dst.tile_size) +
                                         " m) differs from the source's (" + std::to_string(src.tile_size) + " m)");
  }
  SM_RETURN_IF_ERROR(to.UpdateMapInfo(src.name, src.has_geodetic_origin, src.origin_lat_deg, src.origin_lon_deg,
                                      src.origin_alt_m));
  CopyReport report;
  WriteBatch batch;
  int64_t batch_bytes = 0;
  auto flush = [&]() -> Status {
    if (batch.empty()) return absl::OkStatus();
    SM_RETURN_IF_ERROR(to.Write(batch).status());
    if (options.progress && !batch.puts().empty()) options.progress(report.spheres, src.sphere_count);
    batch.Clear();
    batch_bytes = 0;
    return absl::OkStatus();
  };
  std::vector<Edge> edges;
  auto it = from.NewSphereIterator();
  for (it->SeekToFirst(); it->Valid(); it->Next()) {
    SphereHeader h = it->header();
    std::vector<EncodedBlob> blobs;
    for (const BlobInfo& b : h.blobs) {
      SM_ASSIGN_OR_RETURN(std::string bytes, from.GetBlob(h.id, b.channel, b.level));
      batch_bytes += static_cast<int64_t>(bytes.size());
      report.blob_bytes += static_cast<int64_t>(bytes.size());
      ++report.blobs;
      blobs.push_back({b.channel, b.level, std::move(bytes)});
    }
    SM_ASSIGN_OR_RETURN(std::vector<Edge> of, from.EdgesOf(h.id));
    for (Edge& e : of) {
      if (e.from == h.id) edges.push_back(std::move(e));  // each edge once, at its first end
    }
    h.blobs.clear();
    batch.PutSphere(std::move(h), std::move(blobs));
    ++report.spheres;
    if (static_cast<int>(batch.puts().size()) >= options.spheres_per_batch || batch_bytes >= options.bytes_per_batch) {
      SM_RETURN_IF_ERROR(flush());
    }
  }
  SM_RETURN_IF_ERROR(it->status());
  SM_RETURN_IF_ERROR(flush());
  // Edges after every sphere (both ends must exist), in batches.
  for (size_t i = 0; i < edges.size(); ++i) {
    batch.PutEdge(edges[i]);
    ++report.edges;
    if (batch.edges().size() >= 4096) SM_RETURN_IF_ERROR(flush());
  }
  SM_RETURN_IF_ERROR(flush());
  SM_ASSIGN_OR_RETURN(const std::vector<ArtifactInfo> artifacts, from.ListArtifacts(""));
  for (const ArtifactInfo& a : artifacts) {
    SM_ASSIGN_OR_RETURN(std::string data, from.GetArtifact(a.name));
    SM_RETURN_IF_ERROR(to.PutArtifact(a.name, data));
    ++report.artifacts;
  }

  // Verification: what the destination holds, against the source.
  SM_ASSIGN_OR_RETURN(const MapInfo got, to.GetMapInfo());
  if (got.sphere_count != report.spheres || got.edge_count != report.edges) {
    return absl::DataLossError("copy: the destination holds " + std::to_string(got.sphere_count) + " spheres and " +
                               std::to_string(got.edge_count) + " edges, " + std::to_string(report.spheres) +
                               " and " + std::to_string(report.edges) + " were copied");
  }
  SM_ASSIGN_OR_RETURN(const std::vector<TileInfo> a, from.TilesInBox());
  SM_ASSIGN_OR_RETURN(const std::vector<TileInfo> b, to.TilesInBox());
  if (a.size() != b.size()) {
    return absl::DataLossError("copy: " + std::to_string(b.size()) + " tiles in the destination, " +
                               std::to_string(a.size()) + " in the source");
  }
  for (size_t i = 0; i < a.size(); ++i) {
    if (!(a[i].key == b[i].key) || a[i].sphere_count != b[i].sphere_count || a[i].content_hash != b[i].content_hash) {
      return absl::DataLossError("copy: tile (" + std::to_string(a[i].key.tx) + ", " + std::to_string(a[i].key.ty) +
                                 ") differs between the source (" + std::to_string(a[i].sphere_count) +
                                 " spheres, hash " + std::to_string(a[i].content_hash) + ") and the destination (" +
                                 std::to_string(b[i].sphere_count) + ", " + std::to_string(b[i].content_hash) + ")");
    }
  }
  report.tiles_verified = static_cast<int64_t>(a.size());
  SM_ASSIGN_OR_RETURN(const std::vector<ArtifactInfo> copied, to.ListArtifacts(""));
  if (copied.size() != artifacts.size()) return absl::DataLossError("copy: the artifacts differ");
  for (size_t i = 0; i < copied.size(); ++i) {
    if (copied[i].name != artifacts[i].name || copied[i].bytes != artifacts[i].bytes) {
      return absl::DataLossError("copy: artifact '" + artifacts[i].name + "' differs");
    }
  }
  return report;
}

}  // namespace spheremap::mapstore
