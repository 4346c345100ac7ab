#pragma once
// A place candidate (a map sphere the query looks like, where and how it looked most like it) and
// the options of a place query: the vocabulary shared by place recognition (place_recognizer.h,
// on libtorch), its verification (candidate_verifier.h), sequence relocalisation and the wire
// (proto/convert.h). Torch-free, like everything in spheremap::places_core.

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mapstore/types.h"

namespace spheremap::localizer::places {

struct PlaceCandidate {
  SphereId sphere = kInvalidSphereId;
  float score = 0;  // cosine similarity (of embeddings or of signatures, `by_signature`), higher is better
  bool by_signature = false;
  // R_sphere_camera of the query is ViewRotation({yaw}) (pinhole queries), or the query panorama's
  // frame is the sphere's turned by `yaw` about y (panorama queries).
  float yaw = 0;
  // Where in the sphere's frame (metres) the view that looked most like the query was seen
  // from: zero for the sphere's centre, else one of the index's synthesised viewpoints (another
  // lane, a lower camera). The verifier's registration starts there.
  Eigen::Vector3f viewpoint = Eigen::Vector3f::Zero();
  Eigen::Vector3f position = Eigen::Vector3f::Zero();  // the sphere's, map frame
  std::string group;
};

struct PlaceQueryOptions {
  int k = 10;  // candidates returned
  // A coarse position: only spheres within `prior_radius` metres of it are ranked.
  std::optional<Eigen::Vector3d> prior;
  double prior_radius = 150;
  // The query camera (Query only). A pinhole camera that sees the index's signature view
  // (SeesSignatureView) ranks by appearance signatures; otherwise (or when some group has none,
  // or `signatures` is false) the network's embedding ranks.
  std::optional<CameraModel> camera;
  bool signatures = true;
};

// Keeps the best `k` by score (descending), in place.
void KeepBest(std::vector<PlaceCandidate>* candidates, int k);

}  // namespace spheremap::localizer::places
