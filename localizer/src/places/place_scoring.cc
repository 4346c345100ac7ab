#include "localizer/places/place_scoring.h"

#include <algorithm>
#include <cmath>

namespace spheremap::localizer::places {

int FirstRightRank(const std::vector<PlaceCandidate>& ranked, const Eigen::Vector3d& truth, double place_m) {
  for (size_t r = 0; r < ranked.size(); ++r) {
    if ((ranked[r].position.cast<double>() - truth).norm() <= place_m) return static_cast<int>(r);
  }
  return -1;
}

PlaceCandidate OracleCandidate(SphereId sphere, const SE3d& T_world_sphere, const SE3d& T_world_camera) {
  PlaceCandidate c;
  c.sphere = sphere;
  const SE3d T_sphere_cam = T_world_sphere.inverse() * T_world_camera;
  const Eigen::Vector3d z = T_sphere_cam.unit_quaternion() * Eigen::Vector3d::UnitZ();
  c.yaw = static_cast<float>(std::atan2(z.x(), z.z()));
  c.position = T_world_sphere.translation().cast<float>();
  return c;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

int PlaceScorer::AddRanking(const std::vector<PlaceCandidate>& ranked, const Eigen::Vector3d& truth, SphereId nearest,
                            double ms) {
  ++queries_;
  place_ms_.push_back(ms);
  const int first = FirstRightRank(ranked, truth, o_.place_m);
  if (!ranked.empty()) {
    by_signature_ += ranked[0].by_signature;
    top1_nearest_ += ranked[0].sphere == nearest;
    top1_ += first == 0;
    top5_ += first >= 0 && first < 5;
    best_err_m_.push_back((ranked[0].position.cast<double>() - truth).norm());
  }
  for (size_t a = 0; a < o_.recall_ranks.size(); ++a) recall_hits_[a] += first >= 0 && first < o_.recall_ranks[a];
  const int deepest = o_.recall_ranks.empty() ? static_cast<int>(ranked.size()) : o_.recall_ranks.back();
  first_right_rank_.push_back(first >= 0 ? first + 1 : deepest + 1);
  return first;
}

PoseError PlaceScorer::AddRelocalisation(const MapRelocaliseResult& r, const SE3d& truth, double ms,
                                         double preranked_ms) {
  ++relocs_;
  reloc_ms_.push_back(ms);
  reloc_preranked_ms_.push_back(preranked_ms);
  reloc_reported_ += r.ok;
  const PoseError e = PoseErrorOf(truth, r.T_world_camera);
  if (r.ok) {
    reloc_pos_.push_back(e.translation_m);
    reloc_rot_.push_back(e.rotation_deg);
    reloc_ok_ += e.translation_m < o_.success_m && e.rotation_deg < o_.success_deg;
  }
  return e;
}

PoseError PlaceScorer::AddOracle(const MapRelocaliseResult& r, const SE3d& truth, double start_m) {
  ++oracles_;
  oracle_start_.push_back(start_m);
  oracle_reported_ += r.ok;
  const PoseError e = PoseErrorOf(truth, r.T_world_camera);
  if (r.best >= 0) {
    oracle_pos_.push_back(e.translation_m);
    oracle_rot_.push_back(e.rotation_deg);
  }
  oracle_ok_ += r.ok && e.translation_m < o_.success_m && e.rotation_deg < o_.success_deg;
  return e;
}

PlaceFigures PlaceScorer::figures() const {
  PlaceFigures f;
  f.queries = queries_;
  const double n = std::max(1, queries_);
  f.top1 = top1_ / n;
  f.top5 = top5_ / n;
  f.top1_nearest_sphere = top1_nearest_ / n;
  f.ranked_by_signatures = by_signature_ / n;
  for (size_t a = 0; a < o_.recall_ranks.size(); ++a) f.recall_at.push_back({o_.recall_ranks[a], recall_hits_[a] / n});
  f.first_right_rank_median = Median(first_right_rank_);
  f.best_candidate_error_m_median = Median(best_err_m_);
  f.place_ms_median = Median(place_ms_);
  f.relocalisations = relocs_;
  f.reloc_success = reloc_ok_ / n;
  f.reloc_reported_ok = reloc_reported_ / n;
  f.reloc_wrong_count = reloc_reported_ - reloc_ok_;
  f.reloc_wrong = f.reloc_wrong_count / n;
  f.reloc_ms_median = Median(reloc_ms_);
  f.reloc_ms_median_preranked = Median(reloc_preranked_ms_);
  f.reloc_position_error_m_median = Median(reloc_pos_);
  f.reloc_rotation_error_deg_median = Median(reloc_rot_);
  f.oracles = oracles_;
  f.oracle_success = oracle_ok_ / n;
  f.oracle_reported_ok = oracle_reported_ / n;
  f.oracle_position_error_m_median = Median(oracle_pos_);
  f.oracle_rotation_error_deg_median = Median(oracle_rot_);
  f.oracle_start_distance_m_median = Median(oracle_start_);
  return f;
}

}  // namespace spheremap::localizer::places
