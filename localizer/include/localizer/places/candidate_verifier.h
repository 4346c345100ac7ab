#pragma once
// Verification of place candidates by dense registration (Meilland et al. 5.4): each candidate
// registered at the coarsest pyramid levels from its yaw, its viewpoint and a grid about it, the
// best refined at full resolution (localizer/relocalise.h). Candidate spheres come from a loader
// (a map file, or a server's GetSphere) and are kept decoded (a bounded cache), so that candidates
// ranked locally (map_relocaliser.h) or by a server (the RankPlaces RPC) are verified the same way.
// Torch-free (spheremap::places_core).
// Thread-safety: one Verify at a time per object.

#include <cmath>
#include <functional>
#include <map>
#include <memory>
#include <vector>

#include "core/image_io.h"
#include "localizer/places/candidate.h"
#include "localizer/places/place_sequence.h"
#include "localizer/registration.h"
#include "localizer/relocalise.h"
#include "mapstore/map_store.h"

namespace spheremap::localizer::places {

// A 3x3 grid of `step` metres in a sphere's horizontal plane (x, z), at the sphere's height and,
// unless `drop` is 0, `drop` metres below it (+y): 17 positions (8 without a drop), the sphere's
// centre excluded.
std::vector<Eigen::Vector3d> SearchOffsets(double step, double drop);

// How well a registered pose explains the image: the correlation (Pearson) of the reference's
// intensities at `level` with the current image's where its points project under T_cur_ref
// (bilinear; points outside the image are left out). Brightness-invariant, and normalised by the
// picture's own contrast as a residual MAD is not. Computed in a grid of cells over the image
// and over the whole image; the result is the `quantile` of the cells' correlations (cells with
// at least `min_cell_points`): every part of the picture must agree, not only its strongest
// pattern (a zebra crossing at a junction of another block correlates over the whole image as
// well as the right pose does; its facades do not). 0 when no cell has enough points.
struct CorrelationOptions {
  int cells_x = 4, cells_y = 3;
  int min_cell_points = 30;
  double quantile = 1.0 / 3;  // two thirds of the cells at least this (traffic may hide the rest)
};
struct CorrelationStats {
  size_t points = 0;        // compared
  int cells = 0;            // with enough points
  double whole = 0;         // over the whole image
  double cell_quantile = 0; // the result
};
double IntensityCorrelation(const RegistrationReference& reference, const CurrentFrame& current, const SE3d& T_cur_ref,
                            int level, const CorrelationOptions& options = {}, CorrelationStats* stats = nullptr);

// InvalidArgument unless `camera` is a valid pinhole camera of the image's size (and the depth,
// when there is one, of that size too).
Status CheckPinholeQuery(const ImageU8& image, const CameraModel& camera, const ImageF* depth = nullptr);

struct MapRelocaliseOptions {
  PlaceQueryOptions query = [] {
    PlaceQueryOptions q;
    q.k = 5;  // candidates verified
    return q;
  }();
  // Yaw offsets (radians) tried around each candidate's yaw. Default: 0, +-30 degrees.
  std::vector<double> yaw_offsets = {0.0, 0.5236, -0.5236};
  // The same for a candidate ranked by appearance signatures, whose yaw is good to a few degrees
  // (10 deg steps, refined by a parabola). Default: as yaw_offsets. Its yaw alone relocalises more
  // (the seed-1 city 75.5% -> 80.6%) but reports more wrong poses (5.8% -> 9%; the 1,022-sphere
  // city 8% -> 15%): from +-30 deg a wrong picture's registration turns and the turn test below
  // refuses it. With a sequence's check of the pose (places::SequenceSupport) the yaw alone is
  // the better choice (bench-places --sequence; docs/PERFORMANCE.md, session 14).
  std::vector<double> signature_yaw_offsets = {0.0, 0.5236, -0.5236};
  // Accept the best candidate only when its refined registration converged with at least this
  // inlier ratio and this many usable points. Defaults 0.4, 500.
  double min_inlier_ratio = 0.4;
  size_t min_valid_points = 500;
  // Ambiguity: the best candidate's coarse residual MAD over the best of the candidates at another
  // place (farther than `other_place_m` from it). A repetitive street registers almost as well
  // from the wrong place: above `max_ambiguity` the pose is not reported. Defaults 0.9, 5 m.
  double max_ambiguity = 0.9;
  double other_place_m = 5.0;
  // A pose farther than this from every candidate sphere (and candidate viewpoint) slid away
  // from what was verified.
  // Default 4 m. (Measured from the best candidate's sphere alone, two right poses of the
  // 1,022-sphere city, 5 mm off with MAD 2, were refused: they had refined onto a neighbour.)
  double max_distance_from_sphere = 4.0;
  // A candidate ranked by appearance signatures knows its heading to a few degrees (the right
  // poses of the 1,022-sphere city turned at most 3 deg from it); a registration that turned
  // farther than this from it converged from one of the yaw offsets onto another picture (7 of
  // the 10 wrong poses reported there turned 24-34 deg). Radians; default 10 deg (one signature
  // yaw step). Not applied to embedding candidates (their yaw is a 30 deg step).
  double max_turn_from_signature_yaw = 10 * M_PI / 180;
  // The place index renders level views and the registration starts level: a pose whose camera
  // tilted (pitch and roll in its sphere's frame) more than this converged into a wrong minimum.
  // On the seed-1 city the right poses tilted at most 0.3 deg, the wrong ones beside the overtaken
  // car 3.4-13.8 deg. Radians; default 5 deg (a road vehicle's camera and a roof rig are level
  // to a few degrees). A camera mounted pitched, or a map of tilted spheres, needs it larger
  // (infinity: no test).
  double max_tilt_from_level = 5 * M_PI / 180;
  size_t max_cached_spheres = 256;  // decoded candidate spheres kept between queries
  // Camera positions around a candidate sphere (its frame: x right, y down, z forward) from which
  // the `search_candidates` best candidates (at their best heading) are registered again
  // (RelocaliseOptions::offsets):
  // dense registration from a sphere's centre does not reach a camera a metre or more away. Default
  // SearchOffsets(1.0, 0.7): a 3x3 grid of 1 m in the horizontal plane, at the sphere's height and
  // 0.7 m below it (a car's camera at about 1.5 m in a map of a roof rig at 2.2 m); 10 candidates
  // (all of the default k). Measured on the 1,022-sphere city, queries on another lane with a
  // 50 m prior: within 0.5 m / 2 deg 0% -> 23.5% of the queries, 38 -> 137 ms (2 candidates:
  // 9.8%, 66 ms); from the right sphere at the right heading 2% -> 41%. With the brightness
  // model and local_step_m as well: 44.6%, 173 ms (docs/PERFORMANCE.md).
  std::vector<Eigen::Vector3d> search_offsets = SearchOffsets(1.0, 0.7);
  int search_candidates = 10;
  // RelocaliseOptions::local_step. Default 0.3 m.
  double local_step_m = 0.3;
  // RelocaliseOptions::refine_candidates. With more than one, the ambiguity is measured between
  // the refined registrations (a place whose refinement did not converge is no rival). Default 3:
  // on the seed-1 city (queries from another lane, no prior) 65.2% -> 75.5% relocalised, 134 ->
  // 171 ms (4: 76.1%, 193 ms; docs/PERFORMANCE.md).
  int refine_candidates = 3;
  // The map sphere nearest to `ahead_m` in front of the camera of each of the best
  // `ahead_candidates` place candidates is verified first, started at that camera, within the
  // query's k (CandidatesAhead; MapRelocaliser and the client's RemoteRelocaliser). 0: none.
  // Default 1: on the seed-1 city 75.5% -> 87.1% relocalised (wrong poses reported 5.8% ->
  // 3.9%), on the 1,022-sphere city 71.3% -> 85.1% (8% -> 2% wrong), 162 -> 191 ms; 2: the same
  // success, 219 ms (docs/PERFORMANCE.md, session 15).
  int ahead_candidates = 1;
  double ahead_m = 2.5;
  // The best registration must explain the image: its IntensityCorrelation at the finest level
  // (two thirds of the image's cells) at least this. Default 0.5 (-1: no test). A residual MAD
  // does not separate a wrong place from a right pose in a picture of high contrast; the
  // correlation is normalised by it, and taken per cell it needs the whole picture to agree. Chosen on the seed-1 city (right poses 0.54-0.85, wrong
  // ones at most 0.48: one 1.1 m off, the others 90-160 m off) and a 31-sphere map asked from all
  // of its 465 m route (right 0.59-0.78, wrong at most 0.37): wrong poses reported 6 of 155 -> 0
  // and 48 of 155 -> 0 (docs/PERFORMANCE.md, session 22).
  double min_correlation = 0.5;
  CorrelationOptions correlation;
  // RelocaliseOptions::threads: candidates registered at once. Default 2.
  int threads = 2;
  // A query with depth (an RGB-D camera: FrameView::depth) is refined with the depth residual
  // too, at this weight against the intensity's (RegistrationOptions::geometric_weight; the
  // coarse registrations stay photometric). 0: the depth is not used. Default 1. Beside a car
  // the map does not have, the right candidate's photometric refinement slid 2-7 m along the
  // street on a shrinking set of points; the depth holds it: single frames of the seed-1 city
  // 87.1% -> 89.7% relocalised (tuning run), held out 78.1-87.1% -> 84.5-91.6% and 3 wrong poses
  // -> 0 (seeds 2 and 4, seed 1's other query run), sequences 87.1-94.8% -> 91.6-96.1%
  // (docs/PERFORMANCE.md, session 29). Tukey instead of Huber for the depth residual was worse
  // (tuning run 88.4%, 1 wrong). With the three options below and the depth residual's AVX2
  // kernel (session 30): held out single frames 85.8-92.9%, sequences 95.5-99.4%, 0 wrong,
  // 100-163 ms a single frame.
  double depth_weight = 1.0;
  // With the query's depth (depth_weight > 0) these replace local_step_m and refine_candidates:
  // the depth residual widens the refinement's basin, so the 26 coarse restarts of the local step
  // (~24 ms a refined candidate) buy nothing, and that time refines more candidates. Defaults 0 m
  // and 6: seed-1 city tuning run single frames 89.7% -> 91.6%, 170 -> 144 ms (local step 0 and 3
  // candidates: 89.7%, 130 ms; 10 candidates: 91.6%, 157 ms; docs/PERFORMANCE.md, session 30).
  // search_candidates stays 10 (5: 92.3% -> 91.6% with the occlusion test, 153 -> 111 ms).
  double depth_local_step_m = 0.0;
  int depth_refine_candidates = 6;
  // RegistrationOptions::occlusion_ratio of the refinement with the query's depth: a map point
  // behind the query's depth by more than this fraction is hidden by something the map does not
  // hold (the overtaken car) and drops out of both residuals. Default 0.3 (tuning run 91.6% ->
  // 92.3%, sequences 96.1% -> 98.1% with the two above). 0: off.
  double depth_occlusion_ratio = 0.3;
};

struct MapRelocaliseResult {
  bool ok = false;
  std::string message;  // why not, when !ok
  std::vector<PlaceCandidate> candidates;
  int best = -1;  // index into candidates
  SphereId sphere = kInvalidSphereId;
  SE3d T_world_camera;
  double turn_from_candidate = 0;  // radians: the registered heading against the best candidate's yaw
  double tilt_from_level = 0;      // radians: the registered camera's pitch and roll in its sphere's frame
  RegistrationResult registration;
  // Per candidate (RelocaliseResult::scores and refined_scores): its best coarse residual MAD,
  // and its refined one (infinity: failed, not refined or not converged).
  std::vector<double> coarse_mad, refined_mad;
  // See MapRelocaliseOptions::max_ambiguity (0: no other place registered, or with
  // refine_candidates > 1 none whose refinement converged).
  double ambiguity = 0;
  double place_ms = 0, load_ms = 0, verify_ms = 0;
  // SequenceRelocaliser: how far an earlier frame's registration moved from where this pose put it
  // (SequenceRelocaliseOptions::confirm_m; -1: not confirmed, infinity: it did not register).
  double confirmation_m = -1;
  // IntensityCorrelation of the best candidate's registration (MapRelocaliseOptions::
  // min_correlation), and its correlation over the whole image.
  double correlation = 0, correlation_whole = 0;
  bool used_depth = false;  // the refinement had the query's depth (MapRelocaliseOptions::depth_weight)
};

// Verifies place candidates by dense registration. Candidate spheres come from `loader` (the
// map, or a server) and are kept decoded (a bounded cache).
class CandidateVerifier {
 public:
  struct LoadedSphere {
    PreparedSphere prepared;
    SE3d T_world_sphere;
  };
  using Loader = std::function<Result<LoadedSphere>(SphereId)>;
  explicit CandidateVerifier(Loader loader) : loader_(std::move(loader)) {}

  // `out->candidates` are verified (in their order); fills the rest of `out`. InvalidArgument
  // for an image (or depth) that does not match a valid pinhole camera.
  Status Verify(FrameView image, const CameraModel& camera, const MapRelocaliseOptions& options,
                MapRelocaliseResult* out);

 private:
  struct Cached {
    RegistrationReference reference;
    SE3d T_world_sphere;
    int levels = 0;
  };
  Result<const Cached*> Load(SphereId id);
  Loader loader_;
  std::map<SphereId, std::unique_ptr<Cached>> cache_;
};

// A loader reading spheres from a map (ReadPreparedSphere); a map's sphere poses (its headers) and
// nearest spheres (`store` must outlive what these return).
CandidateVerifier::Loader StoreLoader(mapstore::MapStore& store);
std::function<Result<SE3d>(SphereId)> StoreSpherePose(mapstore::MapStore& store);
NearestSpheres StoreNearest(mapstore::MapStore& store);
// A map's (or a server's) nearest spheres as NearestSpheres gives them.
std::vector<NearestSphere> ToNearestSpheres(const std::vector<mapstore::Neighbor>& neighbours);

// MapRelocaliseOptions::ahead_candidates: the spheres ahead of the best candidates' cameras
// (CandidatesAhead) put first among `candidates`, which keep `options.query.k` of them.
Status PutCandidatesAhead(const std::function<Result<SE3d>(SphereId)>& sphere_pose, const NearestSpheres& nearest,
                          const MapRelocaliseOptions& options, std::vector<PlaceCandidate>* candidates);

}  // namespace spheremap::localizer::places
