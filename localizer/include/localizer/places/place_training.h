#pragma once
// `spheremap train-places MAP.db`: place recognition as part of map building. The map is cut
// into groups of tiles; each group gets its own small network (Bag et al.: smaller models trained
// on sections of a map localise best), trained on views rendered from the group's own spheres
// (a sphere per class) with the paper's augmentation, and an index of every sphere's embeddings.
// Both are stored in the map (place_index.h). A group whose tiles did not change since it was
// trained is left as it is; `index_only` re-describes changed groups with their existing model
// instead (new spheres join without retraining).
// Thread-safety: one call per map at a time (it writes artifacts).

#include <string>
#include <vector>

#include "localizer/places/place_index.h"
#include "localizer/places/place_model.h"
#include "localizer/progress.h"
#include "mapstore/map_store.h"

namespace spheremap::localizer::places {

struct TrainPlacesOptions {
  int group_tiles = 4;     // groups of 4 x 4 tiles (200 m squares at the default 50 m tiles)
  // Classes are places: spheres within `place_radius` metres (x-y) of a place's first sphere join
  // it (in id order), so that spheres a step apart, or the same street mapped twice, are one class.
  double place_radius = 5.0;
  // ... and each place is split by the world heading a view looks along into this many classes,
  // so that the views of a class look alike (north and south of one street do not).
  int heading_sectors = 4;
  int source_width = 512;  // panorama width views are cut from (about 1.4 px per degree)
  // Beyond the paper: each sphere's RGB-D is also re-rendered (view synthesis) as panoramas from
  // these offsets (sphere frame: x right, y down, z forward; metres), so that the network learns
  // places seen from beside the mapped path (another lane, a lower camera). Empty: none.
  std::vector<Eigen::Vector3d> offsets = {{-1.2, 0.6, 2.0}, {1.2, 0.6, -2.0}, {-1.2, 0.3, -2.0}, {1.2, 0.3, 2.0}};
  PlaceTrainOptions train;
  DirectionSampling sampling;
  // The index: embeddings at `index_headings` yaws and each of `index_fovs_deg`.
  int index_headings = 12;
  std::vector<float> index_fovs_deg = {60, 90};
  bool force = false;       // retrain every group
  bool index_only = false;  // no training: re-describe changed groups with their stored model
  // Describe the synthesised offset panoramas too (a query off the mapped path finds the sphere
  // seen from near where it is).
  bool index_offsets = true;
  // Appearance signatures (view_signature.h) of every sphere at `signature_yaws` yaws and
  // `signature_fov_deg`, from its centre and from panoramas synthesised at `signature_offsets`
  // (sphere frame; the defaults: 3 m and 1.2 m towards the road's centre and a lower camera — a
  // car in the next lane or overtaking). signature_yaws = 0: none.
  int signature_yaws = 36;
  float signature_fov_deg = 60;
  std::vector<Eigen::Vector3d> signature_offsets = {{-3.0, 0.7, 0.0}, {-1.2, 0.6, 0.0}};
};

struct GroupReport {
  std::string name;
  int spheres = 0;
  int places = 0;          // classes of the new model
  bool trained = false;    // a new model
  bool described = false;  // a new index
  bool unchanged = false;  // tiles as when it was trained: nothing done
  PlaceTrainReport train;
  double seconds = 0;
  // Of `seconds`: reading the spheres and synthesising the offset panoramas, and describing the
  // index (the rest is training, `train.seconds`).
  double prepare_seconds = 0, describe_seconds = 0;
};

struct TrainPlacesReport {
  std::vector<GroupReport> groups;
  int spheres = 0;
  double seconds = 0;
  int64_t model_bytes = 0, index_bytes = 0;
};

// FailedPrecondition for an empty map or (index_only) a changed group without a model.
Result<TrainPlacesReport> TrainPlaces(mapstore::MapStore& store, const TrainPlacesOptions& options = {},
                                      const Progress& progress = nullptr);

// Places of spheres (PlaceTrainOptions::place_radius): the place index of each position.
std::vector<int> ClusterPlaces(const std::vector<Eigen::Vector3d>& positions, double radius, int* places);

// The yaw (ViewDirection::yaw) of a sphere's view that looks along world `heading` (radians in
// the x-y plane, 0 = +x), for a sphere at R_world_sphere.
double YawOfWorldHeading(const Eigen::Matrix3d& R_world_sphere, double heading);

// The view source (ViewSource) of a stored sphere: its RGB when stored, else its intensity.
Result<ImageU8> SphereViewSource(mapstore::MapStore& store, SphereId id, int width);

// Panoramas of `source` (a view source) seen from `offsets` (sphere frame), synthesised from the
// sphere's depth (resized to the source); what the sphere never saw (sky, disocclusions) is taken
// from the source in the same direction. Grey sources are returned as they are (no offsets).
std::vector<ImageU8> OffsetSources(const ImageU8& source, const ImageF& depth, const std::vector<Eigen::Vector3d>& offsets);

// Embeddings of each sphere's viewpoints (its view source first, then its offset panoramas; every
// sphere with index->viewpoints of them) at the index's yaws x fovs: fills index->descriptors and
// index->mean for index->spheres, whose viewpoints are given in the same order. Views are
// rendered on `threads` threads.
Status DescribeSpheres(const PlaceModel& model, const std::vector<std::vector<const ImageU8*>>& viewpoints,
                       PlaceIndex* index, int threads = 2);

// Appearance signatures of each sphere's viewpoints (as DescribeSpheres: its view source first,
// then its synthesised panoramas, the same number for every sphere) at `yaws` yaws and `fov_deg`:
// fills index->signatures for index->spheres, in the same order. Views are rendered on `threads`
// threads.
Status DescribeSignatures(const std::vector<std::vector<const ImageU8*>>& viewpoints, int yaws, float fov_deg,
                          PlaceIndex* index, int threads = 2);

}  // namespace spheremap::localizer::places
