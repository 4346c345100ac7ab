#include "localizer/places/sequence_relocaliser.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <system_error>
#include <thread>
#include "core/image_io.h"

namespace spheremap::localizer::places {
namespace {

bool Finite(const SE3d& T) { return T.translation().allFinite() && T.unit_quaternion().coeffs().allFinite(); }

Status CheckImage(const ImageU8& image, const CameraModel& camera) {
  if (image.empty() || image.width != camera.width || image.height != camera.height) {
    return absl::InvalidArgumentError("sequence relocaliser: the frame's image does not match its camera");
  }
  return absl::OkStatus();
}

}  // namespace

SequenceRelocaliser::SequenceRelocaliser(SequenceMapAccess map, SequenceRelocaliseOptions options)
    : map_(std::move(map)), o_(std::move(options)), verifier_(map_.load) {}

Result<std::vector<PlaceCandidate>> SequenceRelocaliser::Query(FrameView image, const CameraModel& camera,
                                                               const SE3d& T_odom_camera) const {
  if (!Finite(T_odom_camera)) return absl::InvalidArgumentError("sequence relocaliser: the frame's pose is not finite");
  PlaceQueryOptions q = o_.relocalise.query;
  q.k = std::max(q.k, o_.vote.k);
  q.camera = camera;
  return map_.rank(image, q);
}

Status SequenceRelocaliser::AddFrame(FrameView image, const CameraModel& camera, const SE3d& T_odom_camera) {
  SM_RETURN_IF_ERROR(CheckImage(image.rgb, camera));
  std::vector<PlaceCandidate> c;
  if (o_.rank_on_add) {
    SM_ASSIGN_OR_RETURN(c, Query(image, camera, T_odom_camera));
  }
  SM_RETURN_IF_ERROR(AddFrame(image, camera, std::move(c), T_odom_camera));
  kept_.back().ranked = o_.rank_on_add;
  return absl::OkStatus();
}

Status SequenceRelocaliser::AddFrame(FrameView image, const CameraModel& camera,
                                     std::vector<PlaceCandidate> candidates, const SE3d& T_odom_camera) {
  SM_RETURN_IF_ERROR(CheckImage(image.rgb, camera));
  SM_RETURN_IF_ERROR(AddFrame(std::move(candidates), T_odom_camera));
  kept_.back().image = FrameImage{image.rgb, std::string(image.encoded), image.depth ? *image.depth : ImageF()};
  kept_.back().camera = camera;
  return absl::OkStatus();
}

Status SequenceRelocaliser::AddFrame(std::vector<PlaceCandidate> candidates, const SE3d& T_odom_camera) {
  if (!Finite(T_odom_camera)) return absl::InvalidArgumentError("sequence relocaliser: the frame's pose is not finite");
  kept_.push_back({std::nullopt, CameraModel(), true, std::move(candidates), T_odom_camera});
  while (kept_.size() + 1 > static_cast<size_t>(std::max(1, o_.frames))) kept_.pop_front();
  return absl::OkStatus();
}

Result<std::vector<SequenceFrame>> SequenceRelocaliser::Frames(FrameView image, const CameraModel& camera,
                                                               const SE3d& T_odom_camera) {
  // Its own ranking with the kept frames' that are not ranked yet, rank_threads at once.
  std::vector<PlaceCandidate> latest;
  SM_RETURN_IF_ERROR(RankWithKept(&image, &camera, T_odom_camera, &latest));
  std::vector<SequenceFrame> frames;
  const SE3d T_latest_odom = T_odom_camera.inverse();
  for (const Kept& k : kept_) frames.push_back({k.candidates, T_latest_odom * k.T_odom_camera});
  frames.push_back({std::move(latest), SE3d()});
  return frames;
}

Status SequenceRelocaliser::RankKept() { return RankWithKept(nullptr, nullptr, SE3d(), nullptr); }

Status SequenceRelocaliser::RankWithKept(const FrameView* latest, const CameraModel* camera, const SE3d& T_odom_camera,
                                         std::vector<PlaceCandidate>* latest_candidates) {
  // One job per frame to rank: the kept ones not ranked yet, then the latest (when given).
  struct Job {
    FrameView image;
    const CameraModel& camera;
    const SE3d& T_odom_camera;
    std::vector<PlaceCandidate>* out;
    Kept* kept;  // null for the latest frame
    Status status;
  };
  std::vector<Job> jobs;
  for (Kept& k : kept_) {
    if (!k.ranked) jobs.push_back({*k.image, k.camera, k.T_odom_camera, &k.candidates, &k, absl::OkStatus()});
  }
  if (latest) jobs.push_back({*latest, *camera, T_odom_camera, latest_candidates, nullptr, absl::OkStatus()});
  if (jobs.empty()) return absl::OkStatus();
  std::atomic<size_t> next{0};
  auto work = [&] {
    for (size_t i = next++; i < jobs.size(); i = next++) {
      Job& job = jobs[i];
      try {
        auto c = Query(job.image, job.camera, job.T_odom_camera);
        if (c.ok()) {
          *job.out = std::move(*c);
        } else {
          job.status = c.status();
        }
      } catch (const std::exception& e) {  // a thread must not end the process
        job.status = absl::InternalError(std::string("sequence relocaliser: ranking a frame: ") + e.what());
      }
    }
  };
  const size_t threads = std::min(jobs.size(), size_t(std::max(1, o_.rank_threads)));
  std::vector<std::thread> pool;
  for (size_t t = 1; t < threads; ++t) {
    try {
      pool.emplace_back(work);
    } catch (const std::system_error&) {  // no thread to be had: fewer at once
      break;
    }
  }
  work();
  for (std::thread& t : pool) t.join();
  // The kept frames that were ranked stay ranked; the latest frame's error first (it is the one
  // asked about), then the kept frames' in order.
  Status first = absl::OkStatus();
  for (Job& job : jobs) {
    if (job.kept && job.status.ok()) job.kept->ranked = true;
    if (job.kept && !job.status.ok() && first.ok()) first = job.status;
  }
  if (latest && !jobs.back().status.ok()) return jobs.back().status;
  return first;
}

Result<std::vector<PlaceCandidate>> SequenceRelocaliser::Vote(const std::vector<SequenceFrame>& frames) const {
  return VoteSequence(frames, map_.sphere_pose, o_.vote, map_.nearest);
}

Result<std::vector<PlaceCandidate>> SequenceRelocaliser::Rank(FrameView image, const CameraModel& camera,
                                                              const SE3d& T_odom_camera) {
  SM_ASSIGN_OR_RETURN(std::vector<SequenceFrame> frames, Frames(image, camera, T_odom_camera));
  return Vote(frames);
}

Result<std::vector<PlaceCandidate>> SequenceRelocaliser::ToVerify(const std::vector<PlaceCandidate>& ranked) const {
  const size_t k = static_cast<size_t>(std::max(1, o_.relocalise.query.k));
  if (o_.place_radius_m <= 0 || ranked.empty()) {
    return std::vector<PlaceCandidate>(ranked.begin(), ranked.begin() + std::min(k, ranked.size()));
  }
  // The sequence's place: the ranked candidates whose cameras lie near the best one's.
  std::vector<PlaceCandidate> near;
  SE3d first;  // the best one's camera
  for (const PlaceCandidate& c : ranked) {
    if (near.size() >= k) break;
    SM_ASSIGN_OR_RETURN(SE3d T, map_.sphere_pose(c.sphere));
    const SE3d camera = CandidateCameraPose(c, T);
    if (near.empty()) first = camera;
    if ((camera.translation() - first.translation()).head<2>().norm() <= o_.place_radius_m) near.push_back(c);
  }
  // First the spheres ahead of the best candidate's camera, started there.
  std::vector<PlaceCandidate> out;
  if (o_.ahead_spheres > 0) {
    SM_ASSIGN_OR_RETURN(out, CandidatesAhead(near[0], first, o_.ahead_m, o_.ahead_spheres, map_.nearest));
  }
  for (PlaceCandidate& c : near) out.push_back(std::move(c));
  if (out.size() > k) out.resize(k);
  return out;
}

Result<MapRelocaliseResult> SequenceRelocaliser::Relocalise(FrameView image, const CameraModel& camera,
                                                            const SE3d& T_odom_camera, double* sequence_support) {
  if (sequence_support) *sequence_support = -1;
  const auto t0 = std::chrono::steady_clock::now();
  SM_ASSIGN_OR_RETURN(std::vector<SequenceFrame> frames, Frames(image, camera, T_odom_camera));
  SM_ASSIGN_OR_RETURN(std::vector<PlaceCandidate> ranked, Vote(frames));
  MapRelocaliseResult out;
  SM_ASSIGN_OR_RETURN(out.candidates, ToVerify(ranked));
  out.place_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  SM_RETURN_IF_ERROR(verifier_.Verify(image, camera, o_.relocalise, &out));
  fallback_from_ = nullptr;
  if (!out.ok && o_.fallback_frames > 0) SM_RETURN_IF_ERROR(Fallback(ranked, T_odom_camera, &out));
  if (!out.ok) return out;
  SM_ASSIGN_OR_RETURN(double support, SequenceSupport(frames, out.T_world_camera, map_.sphere_pose, o_.vote));
  if (sequence_support) *sequence_support = support;
  // A pose of the latest frame's own that registered very well stands on its own; one a kept
  // frame gave is always checked (the latest frame could not be verified).
  if (out.registration.residual_mad <= o_.trusted_mad && !fallback_from_) return out;
  if (support < o_.vote.min_support) {
    out.ok = false;
    out.message = "the frames before it do not support the pose";
  } else if (o_.confirm_m > 0) {
    SM_RETURN_IF_ERROR(Confirm(T_odom_camera, &out));
  }
  return out;
}

Status SequenceRelocaliser::Fallback(const std::vector<PlaceCandidate>& ranked, const SE3d& T_odom_camera,
                                     MapRelocaliseResult* out) {
  if (ranked.empty()) return absl::OkStatus();
  SM_ASSIGN_OR_RETURN(SE3d T_world_sphere, map_.sphere_pose(ranked[0].sphere));
  const SE3d T_world_latest = CandidateCameraPose(ranked[0], T_world_sphere);  // the best hypothesis
  int tried = 0;
  for (auto it = kept_.rbegin(); it != kept_.rend() && tried < o_.fallback_frames; ++it) {
    if (!it->image) continue;
    ++tried;
    const SE3d T_latest_kept = T_odom_camera.inverse() * it->T_odom_camera;
    MapRelocaliseResult k;
    SM_ASSIGN_OR_RETURN(k.candidates, CandidatesAhead(ranked[0], T_world_latest * T_latest_kept, o_.ahead_m, 1, map_.nearest));
    if (k.candidates.empty()) continue;
    MapRelocaliseOptions one = o_.relocalise;
    one.yaw_offsets = one.signature_yaw_offsets = {0.0};
    SM_RETURN_IF_ERROR(verifier_.Verify(*it->image, it->camera, one, &k));
    if (!k.ok) continue;
    // The kept frame's verified pose, carried to the latest frame by the odometry.
    k.T_world_camera = k.T_world_camera * T_latest_kept.inverse();
    k.message.clear();
    *out = std::move(k);
    fallback_from_ = &*it;
    return absl::OkStatus();
  }
  return absl::OkStatus();
}

Status SequenceRelocaliser::Confirm(const SE3d& T_odom_camera, MapRelocaliseResult* out) {
  const Kept* check = nullptr;
  for (auto it = kept_.rbegin(); it != kept_.rend() && !check; ++it) {
    if (it->image && &*it != fallback_from_) check = &*it;  // not the frame that gave the pose
  }
  if (!check) return absl::OkStatus();  // nothing to confirm with
  const SE3d T_world_check = out->T_world_camera * T_odom_camera.inverse() * check->T_odom_camera;
  // The earlier frame as a candidate of the sphere ahead of where the pose puts it, started there.
  MapRelocaliseResult c;
  SM_ASSIGN_OR_RETURN(c.candidates,
                      CandidatesAhead(out->candidates[out->best], T_world_check, o_.ahead_m, 1, map_.nearest));
  if (c.candidates.empty()) return absl::OkStatus();
  MapRelocaliseOptions one = o_.relocalise;
  one.yaw_offsets = one.signature_yaw_offsets = {0.0};
  one.search_offsets.clear();
  one.refine_candidates = one.depth_refine_candidates = 1;
  SM_RETURN_IF_ERROR(verifier_.Verify(*check->image, check->camera, one, &c));
  const SE3d d = T_world_check.inverse() * c.T_world_camera;
  out->confirmation_m = c.best >= 0 ? d.translation().norm() : std::numeric_limits<double>::infinity();
  if (!c.ok || d.translation().norm() > o_.confirm_m || SE3d::LogSO3(d.unit_quaternion()).norm() > o_.confirm_rad) {
    out->ok = false;
    out->message = "the frame before it does not confirm the pose";
  }
  return absl::OkStatus();
}

}  // namespace spheremap::localizer::places
