#include "localizer/places/place_sequence.h"

#include <algorithm>
#include <map>

#include "localizer/places/place_views.h"

namespace spheremap::localizer::places {

SE3d CandidateCameraPose(const PlaceCandidate& c, const SE3d& T_world_sphere) {
  ViewDirection d;
  d.yaw = c.yaw;
  const Eigen::Quaterniond R_sphere_camera(ViewRotation(d));
  return T_world_sphere * SE3d(R_sphere_camera, c.viewpoint.cast<double>());
}

Result<std::vector<PlaceCandidate>> VoteSequence(const std::vector<SequenceFrame>& frames,
                                                 const std::function<Result<SE3d>(SphereId)>& sphere_pose,
                                                 const SequenceVoteOptions& o) {
  if (frames.empty()) return absl::InvalidArgumentError("VoteSequence: no frame");
  std::map<SphereId, SE3d> poses;  // each sphere looked up once
  auto pose_of = [&](SphereId id) -> Result<SE3d> {
    auto it = poses.find(id);
    if (it != poses.end()) return it->second;
    SM_ASSIGN_OR_RETURN(SE3d T, sphere_pose(id));
    return poses.emplace(id, T).first->second;
  };
  // Per frame: the camera position each candidate implies (horizontal), its score, and the
  // frame's lowest score (what a frame without support adds).
  struct Implied {
    Eigen::Vector2d xy;
    float score;
  };
  std::vector<std::vector<Implied>> implied(frames.size());
  std::vector<float> floor(frames.size(), 0.0f);
  for (size_t f = 0; f + 1 < frames.size(); ++f) {
    for (const PlaceCandidate& c : frames[f].candidates) {
      SM_ASSIGN_OR_RETURN(SE3d T, pose_of(c.sphere));
      implied[f].push_back({CandidateCameraPose(c, T).translation().head<2>(), c.score});
      floor[f] = implied[f].size() == 1 ? c.score : std::min(floor[f], c.score);
    }
  }
  std::vector<PlaceCandidate> out = frames.back().candidates;
  const double r2 = o.radius_m * o.radius_m;
  for (PlaceCandidate& c : out) {
    SM_ASSIGN_OR_RETURN(SE3d T, pose_of(c.sphere));
    const SE3d T_world_latest = CandidateCameraPose(c, T);
    double sum = c.score;
    for (size_t f = 0; f + 1 < frames.size(); ++f) {
      const Eigen::Vector2d at = (T_world_latest * frames[f].T_latest_frame.translation()).head<2>();
      float best = floor[f];
      for (const Implied& i : implied[f]) {
        if ((i.xy - at).squaredNorm() <= r2) best = std::max(best, i.score);
      }
      sum += best;
    }
    c.score = static_cast<float>(sum / frames.size());
  }
  KeepBest(&out, o.k);
  return out;
}

}  // namespace spheremap::localizer::places
