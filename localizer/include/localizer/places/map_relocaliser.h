#pragma once
// Global relocalisation against a map without a prior (Meilland et al. 5.4, shortened by learned
// place recognition): the query image's place candidates (PlaceRecognizer), each verified by dense
// registration at the coarsest pyramid levels from the candidate's yaw and its neighbours, the
// best refined at full resolution (localizer/relocalise.h). Candidate spheres are decoded from the
// map once and kept (a bounded cache).
// Thread-safety: one Relocalise at a time per object.

#include <map>
#include <memory>
#include <vector>

#include "localizer/places/place_recognizer.h"
#include "localizer/registration.h"
#include "localizer/relocalise.h"
#include "mapstore/map_store.h"

namespace spheremap::localizer::places {

struct MapRelocaliseOptions {
  PlaceQueryOptions query = [] {
    PlaceQueryOptions q;
    q.k = 5;  // candidates verified
    return q;
  }();
  // Yaw offsets (radians) tried around each candidate's yaw. Default: 0, +-30 degrees.
  std::vector<double> yaw_offsets = {0.0, 0.5236, -0.5236};
  // Accept the best candidate only when its refined registration converged with at least this
  // inlier ratio and this many usable points. Defaults 0.4, 500.
  double min_inlier_ratio = 0.4;
  size_t min_valid_points = 500;
  size_t max_cached_spheres = 256;
};

struct MapRelocaliseResult {
  bool ok = false;
  std::string message;  // why not, when !ok
  std::vector<PlaceCandidate> candidates;
  int best = -1;  // index into candidates
  SphereId sphere = kInvalidSphereId;
  SE3d T_world_camera;
  RegistrationResult registration;
  double place_ms = 0, load_ms = 0, verify_ms = 0;
};

class MapRelocaliser {
 public:
  // `store` and `places` must outlive this object.
  MapRelocaliser(mapstore::MapStore& store, const PlaceRecognizer& places) : store_(store), places_(places) {}

  // A pinhole query image (RGB or grey) and its camera. InvalidArgument for an image that does
  // not match the camera; a query that finds no place is !ok with a message, not an error.
  Result<MapRelocaliseResult> Relocalise(const ImageU8& image, const CameraModel& camera,
                                         const MapRelocaliseOptions& options = {});

 private:
  struct Cached {
    RegistrationReference reference;
    SE3d T_world_sphere;
    int levels = 0;
  };
  Result<const Cached*> Load(SphereId id, size_t max_cached);
  mapstore::MapStore& store_;
  const PlaceRecognizer& places_;
  std::map<SphereId, std::unique_ptr<Cached>> cache_;
};

}  // namespace spheremap::localizer::places
