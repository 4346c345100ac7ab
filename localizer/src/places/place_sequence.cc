#include "localizer/places/place_sequence.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

#include "localizer/places/place_views.h"

namespace spheremap::localizer::places {

SE3d CandidateCameraPose(const PlaceCandidate& c, const SE3d& T_world_sphere) {
  ViewDirection d;
  d.yaw = c.yaw;
  const Eigen::Quaterniond R_sphere_camera(ViewRotation(d));
  return T_world_sphere * SE3d(R_sphere_camera, c.viewpoint.cast<double>());
}

namespace {

// Where the candidates of the earlier frames (all but the latest) put their cameras.
struct Implied {
  Eigen::Vector2d xy;  // horizontal, map frame
  float score;
};
struct EarlierFrames {
  std::vector<std::vector<Implied>> implied;  // per earlier frame
  std::vector<float> floor;                   // per earlier frame: its lowest candidate score
};

class SpherePoses {
 public:
  explicit SpherePoses(const std::function<Result<SE3d>(SphereId)>& f) : f_(f) {}
  Result<SE3d> operator()(SphereId id) {
    auto it = poses_.find(id);
    if (it != poses_.end()) return it->second;
    SM_ASSIGN_OR_RETURN(SE3d T, f_(id));
    return poses_.emplace(id, T).first->second;
  }

 private:
  const std::function<Result<SE3d>(SphereId)>& f_;
  std::map<SphereId, SE3d> poses_;  // each sphere looked up once
};

Result<EarlierFrames> Earlier(const std::vector<SequenceFrame>& frames, SpherePoses& pose_of) {
  EarlierFrames e;
  e.implied.resize(frames.size() - 1);
  e.floor.assign(frames.size() - 1, 0.0f);
  for (size_t f = 0; f + 1 < frames.size(); ++f) {
    for (const PlaceCandidate& c : frames[f].candidates) {
      SM_ASSIGN_OR_RETURN(SE3d T, pose_of(c.sphere));
      e.implied[f].push_back({CandidateCameraPose(c, T).translation().head<2>(), c.score});
      e.floor[f] = e.implied[f].size() == 1 ? c.score : std::min(e.floor[f], c.score);
    }
  }
  return e;
}

// The best score of earlier frame f's first `depth` candidates within the radius of `at`, or
// -inf.
float BestNear(const EarlierFrames& e, size_t f, const Eigen::Vector2d& at, double radius,
               size_t depth = std::numeric_limits<size_t>::max()) {
  float best = -std::numeric_limits<float>::infinity();
  for (size_t k = 0; k < e.implied[f].size() && k < depth; ++k) {
    const Implied& i = e.implied[f][k];
    if ((i.xy - at).squaredNorm() <= radius * radius) best = std::max(best, i.score);
  }
  return best;
}

}  // namespace

Result<std::vector<PlaceCandidate>> VoteSequence(const std::vector<SequenceFrame>& frames,
                                                 const std::function<Result<SE3d>(SphereId)>& sphere_pose,
                                                 const SequenceVoteOptions& o) {
  if (frames.empty()) return absl::InvalidArgumentError("VoteSequence: no frame");
  SpherePoses pose_of(sphere_pose);
  SM_ASSIGN_OR_RETURN(EarlierFrames e, Earlier(frames, pose_of));
  std::vector<PlaceCandidate> out = frames.back().candidates;
  for (PlaceCandidate& c : out) {
    SM_ASSIGN_OR_RETURN(SE3d T, pose_of(c.sphere));
    const SE3d T_world_latest = CandidateCameraPose(c, T);
    double sum = c.score;
    for (size_t f = 0; f + 1 < frames.size(); ++f) {
      const Eigen::Vector2d at = (T_world_latest * frames[f].T_latest_frame.translation()).head<2>();
      sum += std::max(e.floor[f], BestNear(e, f, at, o.radius_m));
    }
    c.score = static_cast<float>(sum / frames.size());
  }
  KeepBest(&out, o.k);
  return out;
}

Result<double> SequenceSupport(const std::vector<SequenceFrame>& frames, const SE3d& T_world_latest,
                               const std::function<Result<SE3d>(SphereId)>& sphere_pose,
                               const SequenceVoteOptions& o) {
  if (frames.size() < 2) return 1.0;
  SpherePoses pose_of(sphere_pose);
  SM_ASSIGN_OR_RETURN(EarlierFrames e, Earlier(frames, pose_of));
  int supported = 0;
  for (size_t f = 0; f + 1 < frames.size(); ++f) {
    const Eigen::Vector2d at = (T_world_latest * frames[f].T_latest_frame.translation()).head<2>();
    supported += std::isfinite(BestNear(e, f, at, o.radius_m, static_cast<size_t>(std::max(1, o.support_candidates))));
  }
  return double(supported) / double(frames.size() - 1);
}

}  // namespace spheremap::localizer::places
