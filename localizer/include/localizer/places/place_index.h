#pragma once
// The stored form of a map section's place recognition, kept as map artifacts (MapStore::
// PutArtifact): per group of tiles, "places/<group>/model" (PlaceModel bytes) and
// "places/<group>/index": the embeddings of every sphere of the group seen at `headings` yaws and
// each of `fovs`, and the tiles (with their content hashes) the group was trained on, so that a
// map update retrains only the groups whose tiles changed.
// Thread-safety: plain data.

#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "localizer/places/place_views.h"
#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::localizer::places {

struct GroupKey {
  int gx = 0, gy = 0;
  // "g<gx>_<gy>", the group's part of the artifact names.
  std::string Name() const;
  bool operator==(const GroupKey& o) const { return gx == o.gx && gy == o.gy; }
  bool operator<(const GroupKey& o) const { return gx != o.gx ? gx < o.gx : gy < o.gy; }
};
// The group of a tile: groups are squares of `group_tiles` x `group_tiles` tiles.
GroupKey GroupOfTile(TileKey tile, int group_tiles);
inline std::string ModelArtifact(const GroupKey& g) { return "places/" + g.Name() + "/model"; }
inline std::string IndexArtifact(const GroupKey& g) { return "places/" + g.Name() + "/index"; }
inline constexpr char kPlacesPrefix[] = "places/";

struct TileStamp {
  TileKey tile;
  uint64_t content_hash = 0;
  int64_t spheres = 0;
};

struct PlaceIndex {
  GroupKey group;
  int group_tiles = 4;
  int dim = 0;                  // embedding length
  std::vector<float> yaws;      // radians, per heading
  std::vector<float> fovs_deg;  // per field of view
  std::vector<SphereId> spheres;
  std::vector<Eigen::Vector3f> positions;  // map frame, per sphere
  // Viewpoints per sphere: its centre (viewpoint 0) and the panoramas synthesised beside it.
  int viewpoints = 1;
  // Where viewpoints 1.. were synthesised (sphere frame, metres; TrainPlacesOptions::offsets):
  // viewpoints - 1 of them, or empty when unknown (format 1 and 2 indices).
  std::vector<Eigen::Vector3f> viewpoint_offsets;
  // spheres x viewpoints x yaws x fovs x dim, sphere-major: embeddings less `mean`, renormalised.
  std::vector<float> descriptors;
  // The mean embedding of the group's index views. Embeddings of one network share a large
  // common direction; ranking by the cosine of what is left is what tells places apart.
  std::vector<float> mean;
  std::vector<TileStamp> tiles;  // the tiles the group was built from
  // Appearance signatures (view_signature.h), empty when the index has none: per sphere,
  // signature_viewpoints x signature_yaws views at signature_fov_deg (viewpoint 0 the centre, the
  // others synthesised at TrainPlacesOptions::signature_offsets), kSignatureSize int8 values and a
  // scale each; yaw j is 2 pi j / signature_yaws.
  float signature_fov_deg = 0;
  int signature_yaws = 0;
  int signature_viewpoints = 0;
  std::vector<int8_t> signatures;
  std::vector<float> signature_scales;
  // Where signature viewpoints 1.. were synthesised (sphere frame, metres): signature_viewpoints
  // - 1 of them, or empty when unknown (format 2 indices).
  std::vector<Eigen::Vector3f> signature_offsets;
  bool has_signatures() const { return signature_yaws > 0 && !signatures.empty(); }
  size_t signatures_per_sphere() const { return size_t(signature_yaws) * signature_viewpoints; }
  // Descriptors per viewpoint and per sphere.
  size_t per_viewpoint() const { return yaws.size() * fovs_deg.size(); }
  size_t per_sphere() const { return viewpoints * per_viewpoint(); }
  // The position of embedding (or signature) viewpoint v in its sphere's frame: zero for the
  // centre, and for an offset the index does not know.
  Eigen::Vector3f ViewpointOffset(size_t v) const { return OffsetOf(viewpoint_offsets, v); }
  Eigen::Vector3f SignatureOffset(size_t v) const { return OffsetOf(signature_offsets, v); }
  const float* descriptor(size_t sphere, size_t yaw, size_t fov, size_t viewpoint = 0) const {
    return descriptors.data() + (((sphere * viewpoints + viewpoint) * yaws.size() + yaw) * fovs_deg.size() + fov) * dim;
  }

 private:
  static Eigen::Vector3f OffsetOf(const std::vector<Eigen::Vector3f>& offsets, size_t v) {
    return v >= 1 && v <= offsets.size() ? offsets[v - 1] : Eigen::Vector3f::Zero();
  }
};

// The views of `source` (a view source) the index describes a viewpoint by: yaws x fovs, in the
// descriptor order.
// The same, for many sources of one size: the views' sample positions computed once.
class IndexViewRenderer {
 public:
  IndexViewRenderer(const PlaceIndex& index, int source_width, int source_height);
  bool fits(const ImageU8& source) const { return samplers_.empty() || samplers_[0].fits(source); }
  std::vector<ImageU8> Render(const ImageU8& source) const;

 private:
  std::vector<ViewSampler> samplers_;  // yaw-major, as IndexViews
};
std::vector<ImageU8> IndexViews(const PlaceIndex& index, const ImageU8& source);

// v <- (v - mean) / |v - mean| (v of `mean.size()` floats; left as is when mean is empty).
void CentreDescriptor(const std::vector<float>& mean, float* v);

std::string SerializeIndex(const PlaceIndex& index);
// DataLoss for damaged bytes, Unimplemented for a newer format.
Result<PlaceIndex> DeserializeIndex(std::string_view bytes);

}  // namespace spheremap::localizer::places
