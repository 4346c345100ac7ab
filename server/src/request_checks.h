#pragma once
// The validation of every request the server reads, apart from the handlers so that it can be
// fuzzed on its own (fuzz/fuzz_requests.cc) and read in one place: each Check* takes the wire
// message and the server's limits and returns the checked values the handler works from, or
// InvalidArgument (a malformed or out-of-range field) / ResourceExhausted (over a cap). Nothing here
// touches a map, allocates by a size the request claims, or throws.
// What needs a map (the sphere exists, the box holds at most max_graph_nodes) stays in the handler.
// Thread-safety: pure functions.

#include <optional>
#include <utility>
#include <vector>

#include "blob_selection.h"
#include "mapstore/cloud.h"
#include "mapstore/geodesy.h"
#include "server/service_limits.h"
#include "server/stream_planner.h"
#include "spheremap/v1/map_service.pb.h"

namespace spheremap::server {

// Channels (known ones only), level (-1 = all, or 0..15) and saliency budget of a download.
Result<BlobSelection> CheckSelection(const google::protobuf::RepeatedField<int>& channels, int level,
                                     uint32_t saliency_budget);

// A box's x-y area against max_box_area_m2.
Status CheckBoxArea(const Box3& box, const ServiceLimits& limits);

struct NearestQuery {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  int k = 1;                                          // 1..max_k
  double radius = 0;                                  // > 0; +inf when the request said 0
  std::optional<double> heading;                      // radians, finite
  double max_heading_difference = 0;                  // > 0 (pi/2 when the request said 0)
  int fetch = 1;  // neighbours to read: k, or up to 8 k with a heading filter (bounded by 8 max_k)
  // A WGS84 query (checked: |lat| <= 90, |lon| <= 180, |height| <= 1e5 m): `position` is then to
  // be set from it through the map's geodetic origin.
  std::optional<mapstore::Wgs84> wgs84;
};
Result<NearestQuery> CheckQueryNearest(const v1::QueryNearestRequest& r, const ServiceLimits& limits);

// ListTiles' box (the default box, every tile, when unset).
Result<Box3> CheckListTiles(const v1::ListTilesRequest& r);

// GetGraph's box: required, finite, within max_box_area_m2.
Result<Box3> CheckGetGraph(const v1::GetGraphRequest& r, const ServiceLimits& limits);

struct TileCloudQuery {
  TileKey key;
  mapstore::CloudOptions cloud;  // level 0..15, stride 1..64 (CloudOptions' when the request said 0)
};
Result<TileCloudQuery> CheckGetTileCloud(const v1::GetTileCloudRequest& r);

struct RenderQuery {
  Pose pose;
  CameraModel camera;   // valid, at most 4096 x 4096
  int spheres = 2;      // 1..8 (2 when the request said 0)
  double max_distance = 20;  // > 0, finite (20 m when the request said 0)
};
Result<RenderQuery> CheckRenderView(const v1::RenderViewRequest& r);

// RankPlaces and Relocalise. An image is checked by the size its header claims (at most
// 4096 x 4096) before anything decodes it; the camera, when given, must be a pinhole (that it is
// the decoded image's size is the handler's check, after decoding).
struct PlacesQuery {
  enum class Kind { kImage, kDescriptor };
  Kind kind = Kind::kImage;
  int k = 10;                       // 1..100 (10 when the request said 0)
  std::optional<Eigen::Vector3d> prior;
  double prior_radius = 0;          // >= 0, finite; 0 = the recogniser's default
  std::optional<CameraModel> camera;
};
Result<PlacesQuery> CheckRankPlaces(const v1::RankPlacesRequest& r);

// GetChanges' since_revision (>= 0).
Result<Revision> CheckGetChanges(const v1::GetChangesRequest& r);

// StreamSpheres: the channels of the first message, then every message's client state (pose,
// velocity up to proto::kMaxStreamSpeed, budget >= 0 (64 MiB when 0), horizon 0..60 s (3 s when
// 0), radius 0..1000 m (30 m when 0), max_lod (salient when unset), view_half_angle >= 0 (0 or
// >= pi: the whole sphere), sphere_spacing 0..1000 m, nearest_spheres 0..kMaxNearestSpheres,
// salient_tiers 0..kMaxSalientTiers, held
// spheres with their level of detail clamped to a known one and their sectors). The held list is
// bounded by the message size gRPC accepts.
inline constexpr uint32_t kMaxNearestSpheres = 16;
inline constexpr uint32_t kMaxSalientTiers = 4;
Result<std::vector<Channel>> CheckStreamChannels(const v1::StreamSpheresRequest& r);
Result<StreamClientState> CheckStreamUpdate(const v1::StreamSpheresRequest& r);

}  // namespace spheremap::server
