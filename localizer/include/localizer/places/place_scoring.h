#pragma once
// Scoring place recognition and relocalisation against the truth (`spheremap bench-places` and
// the tests): where the first right place ranks (top-1, top-5, recall at deeper ranks), how close
// the best candidate is, how many relocalisations land within the success bounds, and the oracle
// candidate (the true nearest sphere at the camera's true heading: what the verifier achieves
// when the ranking is perfect). Medians are of what was added. Torch-free (places_core).
// Thread-safety: one PlaceScorer per thread.

#include <vector>

#include <Eigen/Core>

#include "core/se3.h"
#include "localizer/eval.h"
#include "localizer/places/candidate.h"
#include "localizer/places/candidate_verifier.h"

namespace spheremap::localizer::places {

struct PlaceScoringOptions {
  double place_m = 5.0;       // a candidate whose sphere lies within this of the camera is the right place
  double success_m = 0.5;     // a relocalised pose within this and success_deg is a success
  double success_deg = 2.0;
  std::vector<int> recall_ranks = {1, 5, 10, 20, 50};  // increasing
};

// The 0-based rank of the first candidate within `place_m` of `truth` (the camera's position),
// -1 when there is none.
int FirstRightRank(const std::vector<PlaceCandidate>& ranked, const Eigen::Vector3d& truth, double place_m);

// The candidate a perfect ranking would give: `sphere` (the map's nearest to the camera, at
// T_world_sphere) at the camera's true heading in the sphere's frame.
PlaceCandidate OracleCandidate(SphereId sphere, const SE3d& T_world_sphere, const SE3d& T_world_camera);

double Median(std::vector<double> values);  // 0 for none

struct PlaceFigures {
  int queries = 0;
  double top1 = 0, top5 = 0;          // the first right place at rank 1, within the first 5
  double top1_nearest_sphere = 0;     // the first candidate is the map's sphere nearest the camera
  double ranked_by_signatures = 0;    // share of rankings whose first candidate came from signatures
  std::vector<std::pair<int, double>> recall_at;  // (rank, share with a right place within it)
  double first_right_rank_median = 0; // 1-based; a query without one counts as the deepest rank + 1
  double best_candidate_error_m_median = 0;
  double place_ms_median = 0;
  int relocalisations = 0;
  // Shares of the queries: right (within the success bounds), reported, and reported but wrong.
  double reloc_success = 0, reloc_reported_ok = 0, reloc_wrong = 0;
  int reloc_wrong_count = 0;
  // Time per relocalisation: what a client pays with the library defaults (sphere loading and
  // lazy ranking of a sequence's kept frames included), and without those (spheres decoded
  // already, the kept frames ranked as they came).
  double reloc_ms_median = 0, reloc_ms_median_preranked = 0;
  double reloc_position_error_m_median = 0, reloc_rotation_error_deg_median = 0;
  int oracles = 0;
  double oracle_success = 0, oracle_reported_ok = 0;
  double oracle_position_error_m_median = 0, oracle_rotation_error_deg_median = 0, oracle_start_distance_m_median = 0;
};

class PlaceScorer {
 public:
  explicit PlaceScorer(PlaceScoringOptions options = {}) : o_(std::move(options)) {}

  // One query's ranking (best first) of a camera at `truth` whose nearest map sphere is `nearest`,
  // ranked in `ms`. Returns FirstRightRank.
  int AddRanking(const std::vector<PlaceCandidate>& ranked, const Eigen::Vector3d& truth, SphereId nearest, double ms);
  // One query's relocalisation (its pose error against the true T_world_camera is returned; a
  // success needs r.ok and the pose within the bounds; a reported pose outside them is wrong),
  // which took `ms` as a client with the library defaults pays it and `preranked_ms` without
  // sphere loading and a sequence's ranking.
  PoseError AddRelocalisation(const MapRelocaliseResult& r, const SE3d& truth, double ms, double preranked_ms);
  // The oracle candidate's verification, started `start_m` from the camera.
  PoseError AddOracle(const MapRelocaliseResult& r, const SE3d& truth, double start_m);

  PlaceFigures figures() const;
  const PlaceScoringOptions& options() const { return o_; }

 private:
  PlaceScoringOptions o_;
  int queries_ = 0, top1_ = 0, top5_ = 0, top1_nearest_ = 0, by_signature_ = 0;
  std::vector<int> recall_hits_ = std::vector<int>(o_.recall_ranks.size(), 0);
  std::vector<double> first_right_rank_, best_err_m_, place_ms_;
  int relocs_ = 0, reloc_ok_ = 0, reloc_reported_ = 0;
  std::vector<double> reloc_ms_, reloc_preranked_ms_, reloc_pos_, reloc_rot_;
  int oracles_ = 0, oracle_ok_ = 0, oracle_reported_ = 0;
  std::vector<double> oracle_pos_, oracle_rot_, oracle_start_;
};

}  // namespace spheremap::localizer::places
