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

PlaceCandidate CandidateAt(const PlaceCandidate& c, SphereId sphere, const SE3d& T_world_sphere,
                           const SE3d& T_world_camera) {
  const SE3d T_sphere_camera = T_world_sphere.inverse() * T_world_camera;
  const Eigen::Vector3d z = T_sphere_camera.rotationMatrix().col(2);
  PlaceCandidate out = c;
  out.sphere = sphere;
  out.position = T_world_sphere.translation().cast<float>();
  out.viewpoint = T_sphere_camera.translation().cast<float>();
  out.yaw = static_cast<float>(std::atan2(z.x(), z.z()));
  return out;
}

Result<std::vector<PlaceCandidate>> CandidatesAhead(const PlaceCandidate& c, const SE3d& camera, double ahead_m,
                                                    int n, const NearestSpheres& nearest) {
  SM_ASSIGN_OR_RETURN(std::vector<NearestSphere> spheres, nearest(camera * Eigen::Vector3d(0, 0, ahead_m), n));
  std::vector<PlaceCandidate> out;
  for (const NearestSphere& s : spheres) out.push_back(CandidateAt(c, s.id, s.T_world_sphere, camera));
  return out;
}

namespace {

// Where the candidates of the frames put their cameras.
struct Implied {
  Eigen::Vector2d xy;  // horizontal, map frame
  float score;
};
struct FrameCameras {
  std::vector<std::vector<Implied>> implied;  // per frame
  std::vector<float> floor;                   // per frame: its lowest candidate score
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

// Every frame's (the latest's too: it supports a proposal of an earlier frame).
Result<FrameCameras> Cameras(const std::vector<SequenceFrame>& frames, SpherePoses& pose_of) {
  FrameCameras e;
  e.implied.resize(frames.size());
  e.floor.assign(frames.size(), 0.0f);
  for (size_t f = 0; f < frames.size(); ++f) {
    for (const PlaceCandidate& c : frames[f].candidates) {
      SM_ASSIGN_OR_RETURN(SE3d T, pose_of(c.sphere));
      e.implied[f].push_back({CandidateCameraPose(c, T).translation().head<2>(), c.score});
      e.floor[f] = e.implied[f].size() == 1 ? c.score : std::min(e.floor[f], c.score);
    }
  }
  return e;
}

// The heading of a camera in the map's horizontal plane (its optical axis).
double Heading(const SE3d& T_world_camera) {
  const Eigen::Vector3d z = T_world_camera.rotationMatrix().col(2);
  return std::atan2(z.y(), z.x());
}

// The best score of frame f's first `depth` candidates within the radius of `at`, or
// -inf.
float BestNear(const FrameCameras& e, size_t f, const Eigen::Vector2d& at, double radius,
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
                                                 const SequenceVoteOptions& o, const NearestSpheres& nearest_sphere) {
  if (frames.empty()) return absl::InvalidArgumentError("VoteSequence: no frame");
  SpherePoses pose_of(sphere_pose);
  SM_ASSIGN_OR_RETURN(FrameCameras e, Cameras(frames, pose_of));
  const size_t latest = frames.size() - 1;
  // The hypotheses: the latest frame's candidates, then the earlier frames' proposals (their
  // cameras, the proposing frame).
  struct Hypothesis {
    PlaceCandidate candidate;
    SE3d T_world_latest;
    size_t from;  // the proposing frame
    float own_score;  // its candidate's score
  };
  std::vector<Hypothesis> hypotheses;
  for (const PlaceCandidate& c : frames[latest].candidates) {
    SM_ASSIGN_OR_RETURN(SE3d T, pose_of(c.sphere));
    hypotheses.push_back({c, CandidateCameraPose(c, T), latest, c.score});
  }
  if (nearest_sphere && o.propagate > 0) {
    for (size_t f = 0; f < latest; ++f) {
      const SE3d T_frame_latest = frames[f].T_latest_frame.inverse();
      for (size_t k = 0; k < frames[f].candidates.size() && k < size_t(o.propagate); ++k) {
        const PlaceCandidate& c = frames[f].candidates[k];
        SM_ASSIGN_OR_RETURN(SE3d T, pose_of(c.sphere));
        const SE3d T_world_latest = CandidateCameraPose(c, T) * T_frame_latest;
        const Eigen::Vector2d at = T_world_latest.translation().head<2>();
        bool made = false;  // already proposed: a hypothesis near it, heading the same way
        for (size_t h = 0; h < hypotheses.size() && !made; ++h) {
          made = (hypotheses[h].T_world_latest.translation().head<2>() - at).norm() < o.propagate_merge_m &&
                 std::abs(std::remainder(Heading(hypotheses[h].T_world_latest) - Heading(T_world_latest), 2 * M_PI)) <
                     M_PI / 6;
        }
        if (made) continue;
        SM_ASSIGN_OR_RETURN(std::vector<NearestSphere> nearest, nearest_sphere(T_world_latest.translation(), 1));
        // Not a place of the map (the odometry, or the candidate, is wrong).
        if (nearest.empty() || (nearest[0].T_world_sphere.translation() - T_world_latest.translation()).norm() > o.radius_m) {
          continue;
        }
        const NearestSphere& n = nearest[0];
        hypotheses.push_back({CandidateAt(c, n.id, n.T_world_sphere, T_world_latest), T_world_latest, f, c.score});
      }
    }
  }
  std::vector<PlaceCandidate> out;
  out.reserve(hypotheses.size());
  for (const Hypothesis& h : hypotheses) {
    double sum = 0;
    for (size_t f = 0; f < frames.size(); ++f) {
      if (f == h.from) {
        sum += h.own_score;
        continue;
      }
      const Eigen::Vector2d at = (h.T_world_latest * frames[f].T_latest_frame.translation()).head<2>();
      sum += std::max(e.floor[f], BestNear(e, f, at, o.radius_m));
    }
    out.push_back(h.candidate);
    out.back().score = static_cast<float>(sum / frames.size());
  }
  KeepBest(&out, o.k);
  return out;
}

Result<double> SequenceSupport(const std::vector<SequenceFrame>& frames, const SE3d& T_world_latest,
                               const std::function<Result<SE3d>(SphereId)>& sphere_pose,
                               const SequenceVoteOptions& o) {
  if (frames.size() < 2) return 1.0;
  SpherePoses pose_of(sphere_pose);
  SM_ASSIGN_OR_RETURN(FrameCameras e, Cameras(frames, pose_of));
  int supported = 0;
  for (size_t f = 0; f + 1 < frames.size(); ++f) {
    const Eigen::Vector2d at = (T_world_latest * frames[f].T_latest_frame.translation()).head<2>();
    supported += std::isfinite(BestNear(e, f, at, o.radius_m, static_cast<size_t>(std::max(1, o.support_candidates))));
  }
  return double(supported) / double(frames.size() - 1);
}

}  // namespace spheremap::localizer::places
