#include "client/run_localizer.h"

#include <chrono>
#include <future>

#include "localizer/reference.h"

namespace spheremap::client {

using localizer::SE3d;

Result<LocalizeSummary> LocalizeRun(const localizer::Run& run, SphereStreamer& stream, const Pose& init,
                                    const LocalizeOptions& o, const std::function<void(const FrameResult&)>& on_frame) {
  if (run.frames.empty()) return absl::InvalidArgumentError("the run has no frames");
  if (o.stereo && (run.stereo_baseline <= 0 || run.frames[0].right.empty())) {
    return absl::InvalidArgumentError("stereo: the run has no right images or no baseline");
  }
  if (!init.IsValid()) return absl::InvalidArgumentError("the initial pose is not a valid pose");
  const CameraModel& cam = run.intrinsics.camera;
  SE3d T_world_cam = SE3d::FromPose(init);
  SE3d velocity_delta;  // T_prev^-1 T_cur of the last step, the motion prior
  bool have_velocity = false, last_tracked = false;
  double typical_mad = 0;  // running mean of the accepted frames' residual MAD
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  stream.UpdatePose(init.translation, velocity);
  if (!stream.WaitUntilReady(init.translation, o.max_distance, o.wait_s)) {
    const Status st = stream.status();
    return st.ok() ? absl::DeadlineExceededError("no sphere within " + std::to_string(o.max_distance) +
                                                 " m of the first pose arrived in " + std::to_string(o.wait_s) + " s")
                   : st;
  }
  const bool odometry = o.odometry && !run.frames[0].depth.empty();
  std::optional<localizer::RegistrationReference> last_frame;
  SE3d T_world_last;
  localizer::ReferenceOptions last_options;
  last_options.levels = o.levels;
  last_options.salient_points = 0;
  last_options.max_salient = o.odometry_points;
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
    std::optional<localizer::CurrentFrame> frame, right;
  };
  auto load_into = [&](size_t i, Loaded* l) -> Status {
    const localizer::RunFrame& f = run.frames[i];
    auto where = [&](const Status& st, const std::string& what) {
      return Status(st.code(), what + " of frame " + std::to_string(i) + ": " + std::string(st.message()));
    };
    auto rgb = localizer::LoadRgb(f.rgb);
    if (!rgb.ok()) return where(rgb.status(), "image");
    auto frame = localizer::CurrentFrame::Build(localizer::ToGrey(*rgb), cam, o.levels);
    if (!frame.ok()) return where(frame.status(), "pyramid");
    l->frame = std::move(*frame);
    if (o.stereo) {
      auto r = localizer::LoadRgb(f.right);
      if (!r.ok()) return where(r.status(), "right image");
      auto rf = localizer::CurrentFrame::Build(localizer::ToGrey(*r), cam, o.levels);
      if (!rf.ok()) return where(rf.status(), "right pyramid");
      l->right = std::move(*rf);
    }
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
  auto since = [](std::chrono::steady_clock::time_point t) {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t).count();
  };
  Loaded current = load(0);
  for (size_t i = 0; i < frames; ++i) {
    const localizer::RunFrame& f = run.frames[i];
    const auto t0 = std::chrono::steady_clock::now();
    if (!current.status.ok()) return current.status;
    std::future<Ahead> ahead = std::async(std::launch::async, [&, i]() {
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
    std::optional<localizer::CurrentFrame>& frame = current.frame;
    std::optional<localizer::CurrentFrame>& right = current.right;
    FrameResult fr;
    const auto t_register = std::chrono::steady_clock::now();
    fr.index = i;
    fr.stamp = f.stamp;
    const SE3d predicted = i == 0 ? T_world_cam : T_world_cam * velocity_delta;
    fr.predicted = predicted;
    const double dt = std::max(1e-3, f.stamp - prev_stamp);
    stream.UpdatePose(predicted.translation(), velocity);
    if (o.nearest_wait_s > 0) {
      const auto t_sphere = std::chrono::steady_clock::now();
      stream.WaitForNearest(predicted.translation(), o.max_distance, o.nearest_wait_s);
      fr.sphere_wait_ms = since(t_sphere);
    }
    auto refs = stream.Nearest(predicted.translation(), o.spheres, o.max_distance);
    SE3d estimate = predicted;
    if (refs.empty()) {
      ++summary.no_sphere;
      fr.status = "no_sphere";
    } else {
      const SE3d T_world_first = SE3d::FromPose(refs[0]->header.pose);
      std::vector<localizer::ReferenceInput> inputs;
      for (const auto& r : refs) {
        inputs.push_back({&r->reference, T_world_first.inverse() * SE3d::FromPose(r->header.pose)});
        fr.spheres.push_back(r->header.id);
      }
      if (last_frame) inputs.push_back({&*last_frame, T_world_first.inverse() * T_world_last, o.odometry_weight});
      std::vector<localizer::CameraInput> cams = {{&*frame, SE3d()}};
      if (right) cams.push_back({&*right, SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(-run.stereo_baseline, 0, 0))});
      // Without a motion prior (the first step, or after a failure) the camera may have moved up
      // to `max_step` metres: try forward offsets and yaws (a turning vehicle; yaw is about the
      // camera's y axis, which points down) and keep the best converged one.
      std::vector<SE3d> hypotheses = {predicted};
      bool first_converged_wins = true;
      if (have_velocity) {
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
        const bool better = r.status == localizer::RegistrationStatus::kFailed ||
                            (h.converged() && !r.converged()) ||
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
            fr.fallback = "sphere " + std::to_string(refs[k]->header.id) + " alone";
          }
        }
      }
      fr.hypotheses = tried;
      fr.status = localizer::RegistrationStatusName(r.status);
      fr.residual_mad = r.residual_mad;
      fr.inlier_ratio = r.inlier_ratio;
      fr.points = r.num_valid;
      fr.iterations = r.iterations;
      const SE3d candidate = T_world_first * r.T_cur_ref.inverse();
      const double jump = (candidate.translation() - predicted.translation()).norm();
      if (r.status != localizer::RegistrationStatus::kFailed && jump < o.max_step + 1.0) {
        estimate = candidate;
        if (r.converged()) ++summary.converged;
      } else {
        ++summary.failed;
        if (r.status != localizer::RegistrationStatus::kFailed) fr.rejected = "jump " + std::to_string(jump) + " m";
        if (!fr.rejected.empty()) fr.status = "rejected";
      }
    }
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
    const bool tracked = fr.tracked();
    if (tracked) typical_mad = typical_mad <= 0 ? fr.residual_mad : 0.8 * typical_mad + 0.2 * fr.residual_mad;
    have_velocity = i > 0 && tracked && last_tracked;
    last_tracked = tracked;
    velocity_delta = have_velocity ? T_world_cam.inverse() * estimate : SE3d();
    if (i > 0) velocity = (estimate.translation() - T_world_cam.translation()) / dt;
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
