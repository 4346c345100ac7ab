#pragma once
// 3-D point clouds of a map's spheres (for viewers and desktop tools): each sphere's depth
// unprojected with its camera model and moved into the map frame with T_world_sphere, coloured
// from its RGB (or intensity) channel. Encoded as Draco (the format three.js and Cesium decode)
// or written as binary PLY.
// Thread-safety: free functions, reentrant; the store's own guarantees apply.

#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include "mapstore/map_store.h"

namespace spheremap::mapstore {

struct PointCloud {
  std::vector<Eigen::Vector3f> points;         // map frame, metres
  std::vector<std::array<uint8_t, 3>> colours;  // R G B
  size_t size() const { return points.size(); }
};

// The one set of defaults of `export-cloud` and GetTileCloud (a request's 0 stride is this one).
struct CloudOptions {
  int level = 0;        // pyramid level of the depth used. Default 0 (full size).
  int stride = 4;       // keep every stride-th pixel in x and y. Default 4.
  double max_range = 80;  // metres; farther points are dropped (their depth is least precise)
};

// The origin the points of a tile's cloud are relative to (GetTileCloud, `export-cloud --tile`):
// the tile's corner at z = 0.
Eigen::Vector3d TileCloudOrigin(const TileInfo& tile);

// Appends the points of one sphere to `cloud`. Points are relative to `origin` (subtract a
// map-frame origin to keep float32 precise far from the map origin).
Status AppendSpherePoints(MapStore& store, SphereId id, const CloudOptions& options, const Eigen::Vector3d& origin,
                          PointCloud* cloud);

struct DracoOptions {
  // Position quantisation in bits over the cloud's bounding box: the stated error bound is
  // box_extent / 2^bits / 2 per axis (reported by EncodeDraco). Default 16.
  int position_bits = 16;
  int speed = 5;  // Draco encoder speed 0 (best) .. 10 (fastest). Default 5.
};
struct DracoResult {
  std::string bytes;
  double max_position_error = 0;  // metres, per axis (half a quantisation step)
};
Result<DracoResult> EncodeDraco(const PointCloud& cloud, const DracoOptions& options = {});
// Decodes a Draco point cloud from untrusted bytes. Draco allocates what its header's point count
// says before reading the data, so the header is read first: the Draco magic, a point cloud (not a
// mesh), no metadata (EncodeDraco writes none) and at most `max_points` points, or DataLoss /
// ResourceExhausted before Draco runs. Default cap 4M points (the server's max_cloud_points).
inline constexpr int64_t kDefaultMaxDecodedPoints = int64_t(4) << 20;
Result<PointCloud> DecodeDraco(std::string_view bytes, int64_t max_points = kDefaultMaxDecodedPoints);

Status WritePly(const std::filesystem::path& path, const PointCloud& cloud);

}  // namespace spheremap::mapstore
