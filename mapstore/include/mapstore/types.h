#pragma once
// Plain data types of the map: poses, cameras, images, spheres, edges, tiles, map info.
// Conventions (frames, pose direction, pixel mapping, depth meaning) are in docs/CONVENTIONS.md.
// Thread-safety: plain values; no internal synchronisation.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace spheremap {

using SphereId = int64_t;
constexpr SphereId kInvalidSphereId = 0;  // ids are > 0
using EdgeId = int64_t;
constexpr EdgeId kInvalidEdgeId = 0;
using Revision = int64_t;  // map revision; 0 = empty map, +1 per committed write batch

// A rigid transform `T_a_b`: maps coordinates in frame b into frame a (p_a = R p_b + t).
// A sphere's pose is T_world_sphere. Lie-group operations live in localizer/se3.h.
struct Pose {
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();  // unit, (x y z w)

  static Pose Identity() { return Pose(); }
  // True when every component is finite and the quaternion has unit norm (within 1e-6).
  bool IsValid() const;
  Pose Inverse() const;
  Pose operator*(const Pose& other) const;
  Eigen::Vector3d operator*(const Eigen::Vector3d& p) const { return rotation * p + translation; }
  Eigen::Matrix4d Matrix() const;
};

// Camera model of a sphere or key-frame.
// Values are part of the persistent format: never renumber.
enum class CameraKind : uint8_t {
  kEquirectangular = 1,  // full sphere, W x H, see docs/CONVENTIONS.md
  kPinhole = 2,          // partial sphere: an undistorted pinhole key-frame
};

struct CameraModel {
  CameraKind kind = CameraKind::kEquirectangular;
  int width = 0;
  int height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;  // pinhole only

  static CameraModel Equirectangular(int width, int height);
  static CameraModel Pinhole(int width, int height, double fx, double fy, double cx, double cy);

  // Unit ray (in the camera/sphere frame) through pixel coordinates (u, v); pixel centres are at
  // integer + 0.5. For a pinhole the ray is normalised (unit length).
  Eigen::Vector3d Ray(double u, double v) const;
  // Projects a point in the camera/sphere frame to pixel coordinates; false when the point is
  // behind a pinhole camera or at the centre of a sphere. Bounds are not checked.
  bool Project(const Eigen::Vector3d& p, double* u, double* v) const;
  // The 3-D point of pixel (u, v) with the stored depth value: range along the ray for a sphere,
  // z-depth for a pinhole (docs/CONVENTIONS.md).
  Eigen::Vector3d Unproject(double u, double v, double depth) const;
  // Depth value a point would have in this camera (range for a sphere, z for a pinhole).
  double DepthOf(const Eigen::Vector3d& p) const;
  // The model of pyramid level `level` (each level halves the size).
  CameraModel AtLevel(int level) const;
  bool IsValid() const;
  bool operator==(const CameraModel& o) const;
};

// An owning, row-major, interleaved image.
template <typename T>
struct Image {
  int width = 0;
  int height = 0;
  int channels = 1;
  std::vector<T> data;

  Image() = default;
  Image(int w, int h, int c = 1, T fill = T()) : width(w), height(h), channels(c), data(size_t(w) * h * c, fill) {}
  bool empty() const { return data.empty(); }
  size_t pixels() const { return size_t(width) * height; }
  T& at(int x, int y, int c = 0) { return data[(size_t(y) * width + x) * channels + c]; }
  const T& at(int x, int y, int c = 0) const { return data[(size_t(y) * width + x) * channels + c]; }
  bool operator==(const Image& o) const {
    return width == o.width && height == o.height && channels == o.channels && data == o.data;
  }
};
using ImageU8 = Image<uint8_t>;   // intensity (1 channel) or RGB (3 channels, R G B order)
using ImageU16 = Image<uint16_t>;
using ImageF = Image<float>;      // depth in metres (0 = unknown)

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
  size_t size() const { return index.size(); }
  bool operator==(const SalientPoints& o) const {
    return level == o.level && width == o.width && height == o.height && index == o.index &&
           intensity == o.intensity && depth == o.depth;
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

struct Box3 {
  Eigen::Vector3d min = Eigen::Vector3d::Constant(-1e300);
  Eigen::Vector3d max = Eigen::Vector3d::Constant(1e300);
  bool Contains(const Eigen::Vector3d& p) const {
    return (p.array() >= min.array()).all() && (p.array() <= max.array()).all();
  }
  bool IsValid() const;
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
