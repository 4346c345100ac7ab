#include "client/run_localizer.h"

#include <algorithm>
#include <chrono>
#include <deque>
#include <condition_variable>
#include <future>
#include <mutex>
#include <thread>

#include "localizer/reference.h"

namespace spheremap::client {

using localizer::SE3d;

namespace {
// One thread for a whole run that does each frame's look-ahead (the next frame's loading, this
// frame's odometry reference) while the caller's thread registers. A std::async per frame started
// a thread every frame, and with it fresh thread-local scratch (the saliency order's and the
// registration's buffers, megabytes zeroed again each frame). The destructor runs what was
// submitted, then joins: declared after what the jobs use, it outlives every job.
template <typename T>
class LookAheadThread {
 public:
  LookAheadThread() : thread_([this] { Loop(); }) {}
  ~LookAheadThread() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  LookAheadThread(const LookAheadThread&) = delete;
  LookAheadThread& operator=(const LookAheadThread&) = delete;

  // One job at a time: the previous one's future has been waited for.
  std::future<T> Submit(std::function<T()> job) {
    std::packaged_task<T()> task(std::move(job));
    std::future<T> done = task.get_future();
    {
      std::lock_guard<std::mutex> lock(mu_);
      task_ = std::move(task);
      pending_ = true;
    }
    cv_.notify_all();
    return done;
  }

 private:
  void Loop() {
    for (;;) {
      std::packaged_task<T()> task;
      {
        std::unique_lock<std::mutex> lock(mu_);
        cv_.wait(lock, [&] { return stop_ || pending_; });
        if (!pending_) return;
        task = std::move(task_);
        pending_ = false;
      }
      task();
    }
  }

  std::mutex mu_;
  std::condition_variable cv_;
  std::packaged_task<T()> task_;
  bool pending_ = false, stop_ = false;
  std::thread thread_;  // last: started once the rest is constructed
};
}  // namespace

Result<LocalizeSummary> LocalizeRun(const localizer::Run& run, SphereStreamer& stream, const Pose& init,
                                    const LocalizeOptions& o, const std::function<void(const FrameResult&)>& on_frame) {
  if (run.frames.empty()) return absl::InvalidArgumentError("the run has no frames");
  if (o.stereo && (run.stereo_baseline <= 0 || run.frames[0].right.empty())) {
    return absl::InvalidArgumentError("stereo: the run has no right images or no baseline");
  }
  if (!init.IsValid()) return absl::InvalidArgumentError("the initial pose is not a valid pose");
  const CameraModel& cam = run.intrinsics.camera;
  const bool use_vo = o.vo;
  if (use_vo) {
    if (run.stereo_baseline <= 0 || run.frames[0].right.empty()) {
      return absl::InvalidArgumentError("vo: stereo visual odometry needs a run with right images and a baseline");
    }
    if (cam.kind != CameraKind::kPinhole) return absl::InvalidArgumentError("vo: the run's camera is not a pinhole");
    if (o.correct_every < 0) return absl::InvalidArgumentError("vo: correct_every must be >= 0");
  }
  if (o.lost_after < 1) return absl::InvalidArgumentError("lost_after must be >= 1");
  if (o.observe_every < 1) return absl::InvalidArgumentError("observe_every must be >= 1");
  if (o.reanchor_agree < 1) return absl::InvalidArgumentError("reanchor_agree must be >= 1");
  if (!(o.max_extrapolation_s >= 0)) return absl::InvalidArgumentError("max_extrapolation_s must be >= 0");
  std::optional<localizer::StereoVo> vo;
  if (use_vo) {
    localizer::StereoCamera sc{cam.fx, cam.fy, cam.cx, cam.cy, run.stereo_baseline, cam.width, cam.height};
    vo.emplace(sc, o.vo_options, SE3d::FromPose(init));
  }
  SE3d T_world_cam = SE3d::FromPose(init);
  SE3d velocity_delta;  // T_prev^-1 T_cur of the last step, the motion prior
  double velocity_dt = 0;  // that step's duration (s)
  bool have_velocity = false, last_localised = false;
  int failures_in_a_row = 0;  // map registrations (or frames without VO) that gave no pose
  bool retry_correction = false;
  double driven_since_fix = 0;  // metres predicted since the last map (or relocalised) pose
  // With VO: the pose is anchored to the map until VO loses its tracks or drives farther than
  // max_unanchored_m without a map pose; VO poses that are not anchored are reported lost.
  bool anchored = true;
  bool coarse_fix = false;  // the last fix was a relocalisation: the next correction may move far
  // Not anchored: the corrections in a row that agree so far, and their offset of the VO
  // trajectory (T_world_map-pose * T_world_vo-pose^-1).
  int agreeing = 0;
  SE3d reanchor_offset;
  std::optional<Eigen::Vector3d> last_sure = init.translation;  // the last map-registered position
  // The typical residual MAD: the median over the last converged frames (0 before any). Not a
  // running mean: the first frame, registered without a motion prior, had twice the tracked
  // frames' MAD on the demo and kept the gate that loose for several frames, long enough to let a
  // wrong minimum through (MAD 22 against a typical 8) at the first change of spheres.
  std::deque<double> recent_mads;
  double typical_mad = 0;
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  stream.UpdatePose(init.translation, velocity);
  if (!stream.WaitUntilReady(init.translation, o.max_distance, o.wait_s)) {
    const Status st = stream.status();
    return st.ok() ? absl::DeadlineExceededError("no sphere within " + std::to_string(o.max_distance) +
                                                 " m of the first pose arrived in " + std::to_string(o.wait_s) + " s")
                   : st;
  }
  const bool odometry = !use_vo && o.odometry && !run.frames[0].depth.empty();
  std::optional<localizer::RegistrationReference> last_frame;
  SE3d T_world_last;
  localizer::ReferenceOptions last_options;
  last_options.levels = o.levels;
  last_options.salient_points = 0;
  // Per level, no longer than the registration takes from a reference there (the previous frame
  // sees what this one sees: its most salient points are visible), nor than odometry_points.
  last_options.max_salient.clear();
  for (int l = 0; l < o.levels; ++l) {
    last_options.max_salient.push_back(std::min(o.odometry_points, o.registration.MaxPointsAt(l)));
  }
  last_options.keep_rgb = false;
  LocalizeSummary summary;
  double prev_stamp = run.frames[0].stamp;
  const auto t_start = std::chrono::steady_clock::now();
  const size_t frames = o.max_frames > 0 ? std::min<size_t>(o.max_frames, run.frames.size()) : run.frames.size();
  // Images of one frame, loaded (and their pyramids built) ahead of its registration.
  struct Loaded {
    Status status;
    ImageU8 rgb;
    ImageF depth;
    ImageU8 grey, grey_right;
    std::optional<localizer::CurrentFrame> frame, right;
    double decode_ms = 0;  // image decoding (+ pyramids without VO)
  };
  auto since = [](std::chrono::steady_clock::time_point t) {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t).count();
  };
  // The registration's pyramids of a loaded frame. Built while loading without VO; with VO only
  // for the frames that are registered against the map (on the first core, when needed).
  auto build_frames = [&](Loaded* l) -> Status {
    if (l->frame) return absl::OkStatus();
    auto frame = localizer::CurrentFrame::Build(l->grey, cam, o.levels);
    if (!frame.ok()) return frame.status();
    l->frame = std::move(*frame);
    if (o.stereo) {
      auto rf = localizer::CurrentFrame::Build(l->grey_right, cam, o.levels);
      if (!rf.ok()) return rf.status();
      l->right = std::move(*rf);
    }
    return absl::OkStatus();
  };
  auto load_into = [&](size_t i, Loaded* l) -> Status {
    const localizer::RunFrame& f = run.frames[i];
    auto where = [&](const Status& st, const std::string& what) {
      return Status(st.code(), what + " of frame " + std::to_string(i) + ": " + std::string(st.message()));
    };
    const auto t_decode = std::chrono::steady_clock::now();
    auto rgb = localizer::LoadRgb(f.rgb);
    if (!rgb.ok()) return where(rgb.status(), "image");
    l->grey = localizer::ToGrey(*rgb);
    if (o.stereo || use_vo) {
      if (f.right.empty()) return where(absl::InvalidArgumentError("no right image"), "right image");
      auto r = localizer::LoadRgb(f.right);
      if (!r.ok()) return where(r.status(), "right image");
      l->grey_right = localizer::ToGrey(*r);
    }
    if (!use_vo) {
      if (Status st = build_frames(l); !st.ok()) return where(st, "pyramid");
    }
    l->decode_ms = since(t_decode);
    if (odometry) {
      auto depth = localizer::LoadDepth(f.depth, run.intrinsics.depth_scale);
      if (!depth.ok()) return where(depth.status(), "depth");
      l->depth = std::move(*depth);
    }
    l->rgb = std::move(*rgb);
    return absl::OkStatus();
  };
  auto load = [&](size_t i) {
    Loaded l;
    l.status = load_into(i, &l);
    return l;
  };
  // The second core's share of a frame, run while the first registers it: preparing the frame as
  // the next frame's odometry reference (pyramid, saliency order, reference Jacobians), then
  // loading the next frame.
  struct Ahead {
    std::optional<localizer::RegistrationReference> reference;
    Loaded next;
    double odometry_ms = 0, load_ms = 0;
  };
  // One registration of the frame against the nearest spheres from `predicted` (and the previous
  // frame's reference, when there is one). Fills the frame's statistics; returns the registration
  // and its pose in the world (T_world_camera) through `pose`.
  auto register_map = [&](const Loaded& cur, const SE3d& predicted, bool have_prior, bool vo_prior,
                          const std::vector<std::shared_ptr<const ReadySphere>>& refs, FrameResult* fr,
                          SE3d* pose) -> localizer::RegistrationResult {
    const SE3d T_world_first = SE3d::FromPose(refs[0]->header.pose);
    std::vector<localizer::ReferenceInput> inputs;
    for (const auto& r : refs) {
      inputs.push_back({&r->reference, T_world_first.inverse() * SE3d::FromPose(r->header.pose)});
      fr->spheres.push_back(r->header.id);
    }
    if (last_frame) inputs.push_back({&*last_frame, T_world_first.inverse() * T_world_last, o.odometry_weight});
    std::vector<localizer::CameraInput> cams = {{&*cur.frame, SE3d()}};
    if (cur.right) {
      cams.push_back({&*cur.right, SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(-run.stereo_baseline, 0, 0))});
    }
    // Without a motion prior (the first step, or after a failure) the camera may have moved up
    // to `max_step` metres: try forward offsets and yaws (a turning vehicle; yaw is about the
    // camera's y axis, which points down) and keep the best converged one.
    std::vector<SE3d> hypotheses = {predicted};
    bool first_converged_wins = true;
    if (vo_prior) {
      // VO measured the motion: other guesses only find other minima (a converged wrong one
      // was seen from the previous pose).
    } else if (have_prior) {
      // The constant-velocity prior overshoots when a turn ends: then the translation alone
      // (previous orientation), then the previous pose.
      hypotheses.push_back(SE3d(T_world_cam.unit_quaternion(), predicted.translation()));
      hypotheses.push_back(T_world_cam);
    } else {
      first_converged_wins = false;
      for (double d = 0; d <= o.max_step + 1e-9; d += o.cold_step) {
        for (double yaw : {0.0, -o.cold_yaw, o.cold_yaw}) {
          if (d > 0 || yaw != 0) {
            hypotheses.push_back(predicted * SE3d(Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY())),
                                                  Eigen::Vector3d(0, 0, d)));
          }
        }
      }
    }
    // A converged registration whose residual MAD is far above the recent frames' is a wrong
    // minimum more often than not (5.4's divergence test).
    const auto implausible = [&](const localizer::RegistrationResult& x) {
      return !x.converged() || (typical_mad > 0 && x.residual_mad > o.mad_gate * typical_mad);
    };
    localizer::RegistrationResult r;
    int tried = 0;
    for (const SE3d& hypothesis : hypotheses) {
      auto h = localizer::RegisterMulti(inputs, cams, hypothesis.inverse() * T_world_first, o.registration);
      ++tried;
      const bool better = r.status == localizer::RegistrationStatus::kFailed || (h.converged() && !r.converged()) ||
                          (h.converged() == r.converged() && h.status != localizer::RegistrationStatus::kFailed &&
                           h.residual_mad < r.residual_mad);
      if (better) r = std::move(h);
      if (first_converged_wins && !implausible(r)) break;  // else the other hypotheses, the best kept
    }
    // Still no plausible result with two spheres: the map's two spheres may disagree there (a
    // map error of a few centimetres tears the stacked residuals apart). Each sphere alone,
    // from the prediction; the lowest MAD wins.
    if (refs.size() > 1 && implausible(r)) {
      for (size_t k = 0; k < refs.size(); ++k) {
        std::vector<localizer::ReferenceInput> one = {inputs[k]};
        if (last_frame) one.push_back(inputs.back());
        auto h = localizer::RegisterMulti(one, cams, predicted.inverse() * T_world_first, o.registration);
        ++tried;
        if (h.converged() && (!r.converged() || h.residual_mad < r.residual_mad)) {
          r = std::move(h);
          fr->fallback = "sphere " + std::to_string(refs[k]->header.id) + " alone";
        }
      }
    }
    fr->hypotheses = tried;
    fr->residual_mad = r.residual_mad;
    fr->inlier_ratio = r.inlier_ratio;
    fr->points = r.num_valid;
    fr->iterations = r.iterations;
    if (r.converged() && implausible(r)) fr->rejected = "residual MAD " + std::to_string(r.residual_mad) + " over the gate";
    *pose = T_world_first * r.T_cur_ref.inverse();
    return r;
  };

  Loaded current = load(0);
  LookAheadThread<Ahead> look_ahead;
  for (size_t i = 0; i < frames; ++i) {
    const localizer::RunFrame& f = run.frames[i];
    const auto t0 = std::chrono::steady_clock::now();
    if (!current.status.ok()) return current.status;
    std::future<Ahead> ahead = look_ahead.Submit([&, i]() {
      Ahead a;
      const auto t_prepare = std::chrono::steady_clock::now();
      if (odometry) {
        auto prepared = localizer::PrepareReference(current.rgb, current.depth, cam, last_options);
        if (prepared.ok()) {
          auto ref = localizer::RegistrationReference::FromPrepared(*prepared);
          if (ref.ok()) a.reference = std::move(*ref);
        }
      }
      a.odometry_ms = since(t_prepare);
      const auto t_load = std::chrono::steady_clock::now();
      if (i + 1 < frames) a.next = load(i + 1);
      a.load_ms = since(t_load);
      return a;
    });
    FrameResult fr;
    const auto t_register = std::chrono::steady_clock::now();
    fr.index = i;
    fr.stamp = f.stamp;
    // The prediction: VO's motion when it tracked, else constant velocity.
    // Constant velocity in time, not per frame: a frame that comes after a gap in the stream (a
    // sensor dropout) is predicted as far as the vehicle drove meanwhile.
    const double dt = std::max(1e-3, f.stamp - prev_stamp);
    SE3d predicted = T_world_cam;
    if (i > 0 && have_velocity) {
      const double scale = velocity_dt > 0 ? std::min(dt, o.max_extrapolation_s) / velocity_dt : 1.0;
      predicted = T_world_cam * SE3d::exp(scale * velocity_delta.log());
    }
    bool have_prior = have_velocity;
    std::optional<SE3d> vo_pose;  // this frame's, when VO tracked it
    fr.decode_ms = current.decode_ms;
    if (use_vo) {
      // VO on this core (frames in order), while the other decodes the next pair.
      const auto t_vo = std::chrono::steady_clock::now();
      auto tracked = vo->Track(current.grey, current.grey_right);
      if (!tracked.ok()) {
        return Status(tracked.status().code(), "stereo VO of frame " + std::to_string(i) + ": " +
                                                   std::string(tracked.status().message()));
      }
      const localizer::StereoVoStep& step = *tracked;
      fr.vo_ms = since(t_vo);
      fr.vo_inliers = step.inliers;
      fr.vo_ok = i == 0 || step.ok;
      if (fr.vo_ok) vo_pose = step.T_world_cur;
      if (i > 0 && step.ok) {
        predicted = T_world_cam * step.T_prev_cur;
        have_prior = true;
      }
    }
    fr.predicted = predicted;
    driven_since_fix += (predicted.translation() - T_world_cam.translation()).norm();
    stream.UpdatePose(predicted.translation(), velocity);
    // Register against the map this frame? Always without VO; with it, every correct_every
    // frames, and at once after a VO loss or a failed correction.
    const bool correct = !use_vo || (o.correct_every > 0 && (i % o.correct_every == 0 || !fr.vo_ok || retry_correction));
    SE3d estimate = predicted;
    bool accepted = false;
    bool counted_agreement = false;  // this frame's correction counted towards re-anchoring
    if (correct) {
      fr.correction = true;
      if (o.nearest_wait_s > 0) {
        const auto t_sphere = std::chrono::steady_clock::now();
        stream.WaitForNearest(predicted.translation(), o.max_distance, o.nearest_wait_s);
        fr.sphere_wait_ms = since(t_sphere);
      }
      auto refs = stream.Nearest(predicted.translation(), o.spheres, o.max_distance);
      if (Status st = build_frames(&current); !st.ok()) {
        return Status(st.code(), "pyramid of frame " + std::to_string(i) + ": " + std::string(st.message()));
      }
      if (refs.empty() && !stream.status().ok()) {
        const Status st = stream.status();
        return Status(st.code(), "the sphere stream ended at frame " + std::to_string(i) + ": " + std::string(st.message()));
      }
      if (refs.empty()) {
        ++summary.no_sphere;
        fr.status = "no_sphere";
      } else {
        SE3d candidate;
        const localizer::RegistrationResult r = register_map(current, predicted, have_prior, use_vo && i > 0 && fr.vo_ok, refs,
                                                                 &fr, &candidate);
        fr.status = localizer::RegistrationStatusName(r.status);
        const double jump = (candidate.translation() - predicted.translation()).norm();
        if (use_vo) {
          // The VO pose is already a pose: a correction must be a sound one, within what VO
          // can have drifted since the last map pose.
          // Not anchored (VO lost its tracks: the pose is a coasting prediction) the agreement of
          // consecutive corrections replaces the tight gate.
          const double gate = coarse_fix || !anchored ? o.max_correction
                                         : std::min(o.max_correction,
                                                    o.correction_gate_m + o.correction_gate_per_m * driven_since_fix);
          if (r.converged() && fr.rejected.empty() && jump < gate) {
            if (anchored || coarse_fix || o.reanchor_agree <= 1) {
              accepted = true;
            } else {
              // Where the last agreeing corrections' offset puts this frame's VO pose.
              const bool agrees = agreeing > 0 && ((reanchor_offset * predicted).translation() - candidate.translation())
                                                          .norm() < o.correction_gate_m;
              agreeing = agrees ? agreeing + 1 : 1;
              counted_agreement = true;
              reanchor_offset = candidate * predicted.inverse();
              if (agreeing >= o.reanchor_agree) {
                accepted = true;
              } else {
                fr.rejected = "re-anchoring: " + std::to_string(agreeing) + " of " + std::to_string(o.reanchor_agree) +
                              " agreeing corrections";
              }
            }
          } else if (fr.rejected.empty()) {
            fr.rejected = r.converged() ? "correction of " + std::to_string(jump) + " m over the gate of " +
                                              std::to_string(gate) + " m"
                                        : fr.status;
          }
        } else if (r.status != localizer::RegistrationStatus::kFailed && jump < o.max_step + 1.0) {
          accepted = true;  // a not-converged registration still beats the bare prediction
          fr.rejected.clear();
        } else {
          ++summary.failed;
          if (r.status != localizer::RegistrationStatus::kFailed) {
            fr.rejected = "jump " + std::to_string(jump) + " m";
            fr.status = "rejected";
          }
        }
        if (accepted) {
          estimate = candidate;
          if (r.converged()) ++summary.converged;
        }
      }
      if (!accepted && use_vo) fr.status = fr.vo_ok ? "vo" : "lost";
    } else {
      fr.status = fr.vo_ok ? "vo" : "lost";
    }
    // Loss and relocalisation: a frame that was to be registered and was not.
    const bool got_pose = accepted && fr.status == "converged";
    if (use_vo && !fr.vo_ok) anchored = false;
    // Agreeing corrections are consecutive ones along one VO track.
    if (got_pose || !fr.vo_ok || (correct && !counted_agreement)) agreeing = 0;
    if (got_pose) {
      anchored = true;
      coarse_fix = false;
      failures_in_a_row = 0;
      driven_since_fix = 0;
    } else if (correct || !fr.vo_ok) {
      ++failures_in_a_row;  // a registration that gave no pose, or VO lost without one
    }
    retry_correction = correct && !got_pose;
    if (driven_since_fix > o.max_unanchored_m) anchored = false;
    // Relocalise when tracking is lost: without VO after lost_after failed registrations in a
    // row; with VO once it is not anchored any more (VO lost its tracks, or drove too far without
    // the map) and lost_after registrations failed (while VO tracks, failed corrections only
    // mean that this stretch of the map is hard to register).
    if (o.relocalise && (!use_vo || !anchored) && failures_in_a_row >= o.lost_after &&
        (failures_in_a_row - o.lost_after) % o.lost_after == 0) {
      ++summary.relocalise_attempts;
      const RelocaliseAttempt attempt = o.relocalise(current.rgb, i, last_sure, vo_pose);
      if (attempt.ok) {
        estimate = attempt.T_world_camera;
        fr.status = "relocalised";
        fr.relocalisation = "ok";
        fr.rejected.clear();
        ++summary.relocalised;
        failures_in_a_row = 0;
        // A relocalised pose is coarser than a map pose (metres, not centimetres): the next frame
        // is registered against the nearest spheres at once, its correction allowed up to
        // max_correction.
        driven_since_fix = 0;
        coarse_fix = true;
        retry_correction = true;
        anchored = true;
      } else {
        fr.relocalisation = attempt.message.empty() ? "no pose" : attempt.message;
      }
    }
    // The run of frames a sequence relocaliser ranks: every observe_every-th frame VO tracked,
    // after this frame's own relocalisation (the latest frame is not among them).
    if (use_vo && !fr.vo_ok && o.forget) o.forget();
    if (use_vo && vo_pose && i % o.observe_every == 0 && o.observe) o.observe(current.rgb, i, *vo_pose);
    if (fr.status == "vo" && !anchored) fr.status = "lost";
    if (fr.status == "vo") ++summary.vo;
    if (!fr.localised()) ++summary.lost;
    fr.odometry = last_frame.has_value();
    fr.register_ms = since(t_register) - fr.sphere_wait_ms;
    const auto t_wait = std::chrono::steady_clock::now();
    // This frame becomes the odometry reference of the next one.
    Ahead a = ahead.get();
    fr.wait_ms = since(t_wait);
    fr.odometry_ms = a.odometry_ms;
    fr.load_next_ms = a.load_ms;
    last_frame = std::move(a.reference);
    if (last_frame) T_world_last = estimate;
    current = std::move(a.next);
    if (fr.tracked()) last_sure = estimate.translation();
    if (fr.status == "converged") {
      recent_mads.push_back(fr.residual_mad);
      if (recent_mads.size() > 9) recent_mads.pop_front();
      std::vector<double> sorted(recent_mads.begin(), recent_mads.end());
      std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
      typical_mad = sorted[sorted.size() / 2];
    }
    const bool localised = fr.localised();
    // A relocalised pose has no motion behind it: no velocity until the next frame tracks.
    // With VO, a frame it could not track (its pose is the prediction) coasts: the velocity stays.
    const bool coasting = use_vo && have_velocity && !localised && fr.status != "relocalised";
    if (!coasting) {
      have_velocity = i > 0 && localised && last_localised && fr.status != "relocalised";
      velocity_delta = have_velocity ? T_world_cam.inverse() * estimate : SE3d();
      velocity_dt = dt;
    }
    last_localised = localised || coasting;
    // (A relocalisation's jump is not a speed: the streamer prefetches along this velocity.)
    velocity = i > 0 && fr.status != "relocalised" ? Eigen::Vector3d((estimate.translation() - T_world_cam.translation()) / dt)
                                                   : Eigen::Vector3d::Zero();
    T_world_cam = estimate;
    prev_stamp = f.stamp;
    fr.estimate = estimate;
    fr.ms = since(t0);
    summary.total_ms += fr.ms;
    summary.register_ms += fr.register_ms;
    summary.sphere_wait_ms += fr.sphere_wait_ms;
    summary.wait_ms += fr.wait_ms;
    summary.odometry_ms += fr.odometry_ms;
    summary.load_next_ms += fr.load_next_ms;
    summary.trajectory.push_back({f.stamp, estimate.ToPose()});
    if (on_frame) on_frame(fr);
  }
  summary.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return summary;
}

}  // namespace spheremap::client
