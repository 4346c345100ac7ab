#pragma once
// Plain data types of the map: spheres, edges, tiles, channels, map info (poses, cameras, images
// and boxes are the base layer's, core/types.h).
// Conventions (frames, pose direction, pixel mapping, depth meaning) are in docs/CONVENTIONS.md.
// Thread-safety: plain values; no internal synchronisation.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/types.h"

namespace spheremap {

using SphereId = int64_t;
constexpr SphereId kInvalidSphereId = 0;  // ids are > 0
using EdgeId = int64_t;
constexpr EdgeId kInvalidEdgeId = 0;
using Revision = int64_t;  // map revision; 0 = empty map, +1 per committed write batch

// Channels stored per sphere. Values are part of the persistent format: never renumber.
enum class Channel : uint8_t {
  kIntensity = 1,      // 8-bit grey
  kRgb = 2,            // 8-bit RGB
  kDepth = 3,          // metres: range for spheres, z for pinhole key-frames
  kSaliency = 4,       // pixel indices ordered from most to least salient
  kSalientPoints = 5,  // level of detail "salient-only": the N most salient pixels with data
};
const char* ChannelName(Channel c);

// The salient-only level of detail: the first N pixels of the saliency order of one pyramid
// level, each with its intensity and depth, so a client can localise before the full sphere
// arrives. Index i is y * width + x of the level's image.
struct SalientPoints {
  int level = 0;
  int width = 0;   // size of the level the indices refer to
  int height = 0;
  std::vector<uint32_t> index;
  std::vector<uint8_t> intensity;
  std::vector<float> depth;
  // The intensity gradient at each point, doubled so that it is an integer: I(x+1) - I(x-1) and
  // I(y+1) - I(y-1) inside, 2 (I(x+1) - I(x)) etc. at a border (what the registration's reference
  // side needs, localizer/registration.h). Empty in points stored without them (codec
  // kSalientPoints); one per point otherwise (kSalientPointsGrad).
  std::vector<int16_t> grad2_u, grad2_v;
  // Stored in azimuth sectors and tiers (codec kSalientPointsSectors, mapstore/codec.h): the
  // sector count S, the tier count, and the frames present (bit t S + s: tier t of the columns
  // [s W / S, (s + 1) W / S)); 0, 1 and 0 for a whole-sphere blob.
  int sectors = 0;
  int tiers = 1;
  uint32_t sector_mask = 0;
  size_t size() const { return index.size(); }
  bool has_gradients() const { return !index.empty() && grad2_u.size() == index.size() && grad2_v.size() == index.size(); }
  bool operator==(const SalientPoints& o) const {
    return level == o.level && width == o.width && height == o.height && index == o.index &&
           intensity == o.intensity && depth == o.depth && grad2_u == o.grad2_u && grad2_v == o.grad2_v;
  }
};

// Edge kinds. Persistent values: never renumber.
enum class EdgeKind : uint8_t { kOdometry = 1, kLoopClosure = 2, kExternal = 3 };
const char* EdgeKindName(EdgeKind k);

struct Edge {
  EdgeId id = kInvalidEdgeId;  // assigned by the store when 0
  SphereId from = kInvalidSphereId;
  SphereId to = kInvalidSphereId;
  EdgeKind kind = EdgeKind::kOdometry;
  Pose from_T_to;  // T_from_to: pose of `to` in the frame of `from`
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Identity();
};

struct TileKey {
  int32_t tx = 0;
  int32_t ty = 0;
  bool operator==(const TileKey& o) const { return tx == o.tx && ty == o.ty; }
  bool operator<(const TileKey& o) const { return tx != o.tx ? tx < o.tx : ty < o.ty; }
};

struct TileInfo {
  TileKey key;
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();  // map-frame (x, y) of the tile's min corner
  Revision revision = 0;       // map revision of the last change to this tile
  uint64_t content_hash = 0;   // order-independent hash of the tile's spheres and blobs
  int64_t sphere_count = 0;
};

// Summary of one stored blob.
struct BlobInfo {
  Channel channel = Channel::kIntensity;
  int level = 0;
  uint8_t codec = 0;  // mapstore::Codec value
  int64_t bytes = 0;
};

// A sphere's metadata (no pixel data).
struct SphereHeader {
  SphereId id = kInvalidSphereId;
  Pose pose;                 // T_world_sphere
  double stamp = 0;          // capture time, seconds
  CameraModel camera;        // level-0 model
  int num_levels = 1;        // pyramid levels stored (level 0 = full resolution)
  std::string provenance;    // free text: run, frame, builder
  TileKey tile;              // filled by the store
  Revision revision = 0;     // map revision that last wrote this sphere; filled by the store
  std::vector<BlobInfo> blobs;  // filled by the store on read (not by Nearest, the fast path)
};

struct MapInfo {
  std::string name;
  std::string uuid;
  Revision revision = 0;
  double tile_size = 50.0;  // metres
  bool has_geodetic_origin = false;
  double origin_lat_deg = 0, origin_lon_deg = 0, origin_alt_m = 0;
  int64_t created_unix = 0;
  std::string creator;
  int64_t sphere_count = 0;
  int64_t edge_count = 0;
  int64_t tile_count = 0;
  Box3 bounds;  // of sphere positions; invalid (min > max) when empty
};

}  // namespace spheremap
