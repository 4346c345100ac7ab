// spheremap localize --server ADDR --map NAME --input RUN_DIR --out traj.txt
//                    [--init POSE | --init-from-gt] [--json] [--frames-out FRAMES.jsonl]
// Localises a pinhole (or stereo) run against a remote map: the client streams the spheres
// around the camera (SphereStreamer), and each frame is registered against the nearest decoded
// spheres (two-sphere mode, Meilland et al. 5.1.3) from a constant-velocity motion prior.

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <fstream>
#include <sstream>

#include "cli_util.h"
#include "client/map_client.h"
#include "client/sphere_streamer.h"
#include "commands.h"
#include "localizer/eval.h"
#include "localizer/registration.h"
#include "localizer/run_io.h"

namespace spheremap::cli {
namespace {

using localizer::SE3d;

}  // namespace

int RunLocalize(int argc, char** argv) {
  CLI::App app{"Localise a pinhole (or stereo) run against a map served by spheremapd. Writes the TUM trajectory\n"
               "(T_world_camera per frame) and, with --frames-out, one JSON line of status per frame."};
  app.name("spheremap localize");
  client::ClientOptions co;
  client::StreamerOptions so;
  std::string input, out, init_str, frames_out;
  bool init_gt = false, json = false, verbose = false, quiet = false, stereo = false, no_odometry = false;
  int spheres = 2, max_frames = 0;
  double max_distance = 15, wait_s = 20, cache_mib = 64, max_step = 2.0, cold_step = 0.5, cold_yaw = 0.06, odometry_weight = 0.05;
  localizer::RegistrationOptions ro;
  ro.iterations = {10, 10, 15};
  ro.loss = localizer::RobustLoss::kTukey;
  ro.affine_brightness = true;  // the map was captured under other light
  bool no_affine = false;
  app.add_option("--server", co.address, "spheremapd address")->required();
  app.add_option("--map", co.map, "map name on the server")->required();
  app.add_option("--input", input, "run directory (TUM layout)")->required();
  app.add_option("--out", out, "TUM trajectory to write")->required();
  app.add_option("--init", init_str, "first pose T_world_camera 'tx ty tz qx qy qz qw'");
  app.add_flag("--init-from-gt", init_gt, "take the first pose from the run's ground truth (evaluation)");
  app.add_option("--frames-out", frames_out, "per-frame status, one JSON object per line");
  app.add_option("--spheres", spheres, "spheres registered at once (1, or 2 for the two-sphere mode)")
      ->capture_default_str()->check(CLI::Range(1, 4));
  app.add_option("--max-distance", max_distance, "use spheres within this distance (m)")->capture_default_str();
  app.add_option("--max-step", max_step, "largest motion between frames without a motion prior (m)")->capture_default_str();
  app.add_option("--cache-mib", cache_mib, "encoded sphere cache (MiB)")->capture_default_str();
  app.add_option("--wait", wait_s, "seconds to wait for the first spheres")->capture_default_str();
  app.add_flag("--no-affine", no_affine, "no brightness gain and bias between the camera and the map");
  app.add_option("--odometry-weight", odometry_weight, "weight of the previous-frame term against the map's")
      ->capture_default_str();
  app.add_flag("--no-odometry", no_odometry, "register against the map alone (not with the previous RGB-D frame)");
  app.add_option("--max-frames", max_frames, "localise only the first N frames (0 = all)");
  app.add_flag("--stereo", stereo, "register the right images too (runs with right.txt and stereo.txt)");
  app.add_option("--threads", ro.threads, "registration threads")->capture_default_str();
  app.add_flag("--json", json, "print a JSON summary on stdout");
  app.add_flag("-v,--verbose", verbose);
  app.add_flag("-q,--quiet", quiet);
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(verbose, quiet);
  if (no_affine) ro.affine_brightness = false;
  if (init_str.empty() == !init_gt) {
    return Fail(absl::InvalidArgumentError("give exactly one of --init and --init-from-gt (global relocalisation "
                                           "against a remote map is not available yet)"),
                "localize");
  }
  auto run = localizer::OpenRun(input);
  if (!run.ok()) return Fail(run.status(), "localize --input");
  if (run->frames.empty()) return Fail(absl::InvalidArgumentError("the run has no frames"), "localize");
  if (stereo && (run->stereo_baseline <= 0 || run->frames[0].right.empty())) {
    return Fail(absl::InvalidArgumentError("--stereo: the run has no right images or no baseline"), "localize");
  }
  Pose init;
  if (init_gt) {
    if (!run->frames[0].ground_truth) {
      return Fail(absl::InvalidArgumentError("--init-from-gt: the first frame has no ground truth"), "localize");
    }
    init = *run->frames[0].ground_truth;
  } else {
    auto p = ParsePoseArg(init_str, "--init");
    if (!p.ok()) return Fail(p.status(), "localize");
    init = *p;
  }
  auto client = client::MapClient::Connect(co);
  if (!client.ok()) return Fail(client.status(), "localize --server");
  auto info = (*client)->GetMapInfo();
  if (!info.ok()) return Fail(info.status(), "localize: map '" + co.map + "' at " + co.address);
  so.cache_bytes = static_cast<int64_t>(cache_mib * (1 << 20));
  auto streamer = client::SphereStreamer::Start(**client, so);
  if (!streamer.ok()) return Fail(streamer.status(), "localize");
  client::SphereStreamer& stream = **streamer;

  std::ofstream frames_file;
  if (!frames_out.empty()) {
    frames_file.open(frames_out);
    if (!frames_file) return Fail(absl::UnavailableError("cannot write " + frames_out), "localize");
  }
  const CameraModel& cam = run->intrinsics.camera;
  const int levels = 3;
  SE3d T_world_cam = SE3d::FromPose(init);
  SE3d velocity_delta;  // T_prev^-1 T_cur of the last step, the motion prior
  bool have_velocity = false, last_tracked = false;
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  stream.UpdatePose(init.translation, velocity);
  if (!stream.WaitUntilReady(init.translation, max_distance, wait_s)) {
    const Status st = stream.status();
    return Fail(st.ok() ? absl::DeadlineExceededError("no sphere within " + std::to_string(max_distance) +
                                                      " m of the first pose arrived in " + std::to_string(wait_s) + " s")
                        : st,
                "localize");
  }
  // Model + odometry error (Meilland et al. 5.3): with depth in the run, the previous frame (at its
  // estimated pose) joins the spheres as a reference, which carries the registration through
  // lighting the map did not see and objects that moved.
  const bool odometry = !no_odometry && !run->frames[0].depth.empty();
  std::optional<localizer::RegistrationReference> last_frame;
  SE3d T_world_last;
  localizer::ReferenceOptions last_options;
  last_options.levels = levels;
  last_options.salient_points = 0;
  last_options.max_salient = 30000;
  last_options.keep_rgb = false;
  std::vector<localizer::TimedPose> trajectory;
  int converged = 0, failed = 0, no_sphere = 0;
  double total_ms = 0;
  double prev_stamp = run->frames[0].stamp;
  ProgressBar progress(!quiet);
  const auto t_start = std::chrono::steady_clock::now();
  const size_t frames = max_frames > 0 ? std::min<size_t>(max_frames, run->frames.size()) : run->frames.size();
  for (size_t i = 0; i < frames; ++i) {
    const localizer::RunFrame& f = run->frames[i];
    const auto t0 = std::chrono::steady_clock::now();
    auto rgb = localizer::LoadRgb(f.rgb);
    if (!rgb.ok()) return Fail(rgb.status(), "localize: frame " + std::to_string(i));
    auto frame = localizer::CurrentFrame::Build(localizer::ToGrey(*rgb), cam, levels);
    if (!frame.ok()) return Fail(frame.status(), "localize: frame " + std::to_string(i));
    std::optional<localizer::CurrentFrame> right;
    if (stereo) {
      auto r = localizer::LoadRgb(f.right);
      if (!r.ok()) return Fail(r.status(), "localize: right frame " + std::to_string(i));
      auto rf = localizer::CurrentFrame::Build(localizer::ToGrey(*r), cam, levels);
      if (!rf.ok()) return Fail(rf.status(), "localize: right frame " + std::to_string(i));
      right = std::move(*rf);
    }
    const SE3d predicted = i == 0 ? T_world_cam : T_world_cam * velocity_delta;
    const double dt = std::max(1e-3, f.stamp - prev_stamp);
    stream.UpdatePose(predicted.translation(), velocity);
    auto refs = stream.Nearest(predicted.translation(), spheres, max_distance);
    nlohmann::json fj = {{"index", i}, {"stamp", f.stamp}};
    SE3d estimate = predicted;
    if (refs.empty()) {
      ++no_sphere;
      fj["status"] = "no_sphere";
    } else {
      const SE3d T_world_first = SE3d::FromPose(refs[0]->header.pose);
      std::vector<localizer::ReferenceInput> inputs;
      std::vector<int64_t> ids;
      for (const auto& r : refs) {
        inputs.push_back({&r->reference, T_world_first.inverse() * SE3d::FromPose(r->header.pose)});
        ids.push_back(r->header.id);
      }
      if (last_frame) inputs.push_back({&*last_frame, T_world_first.inverse() * T_world_last, odometry_weight});
      std::vector<localizer::CameraInput> cams = {{&*frame, SE3d()}};
      if (right) cams.push_back({&*right, SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(-run->stereo_baseline, 0, 0))});
      // Without a motion prior (the first step, or after a failure) the camera may have moved up
      // to `max_step` metres: try forward offsets and keep the best converged one.
      // Yaw (about the camera's y axis, which points down) is tried too: a turning vehicle.
      std::vector<SE3d> hypotheses = {predicted};
      bool first_converged_wins = true;
      if (have_velocity) {
        // The constant-velocity prior overshoots when a turn ends: then the translation alone
        // (previous orientation), then the previous pose.
        hypotheses.push_back(SE3d(T_world_cam.unit_quaternion(), predicted.translation()));
        hypotheses.push_back(T_world_cam);
      } else {
        first_converged_wins = false;
        for (double d = 0; d <= max_step + 1e-9; d += cold_step) {
          for (double yaw : {0.0, -cold_yaw, cold_yaw}) {
            if (d > 0 || yaw != 0) {
              hypotheses.push_back(predicted *
                                   SE3d(Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY())),
                                        Eigen::Vector3d(0, 0, d)));
            }
          }
        }
      }
      localizer::RegistrationResult r;
      int tried = 0;
      for (const SE3d& hypothesis : hypotheses) {
        auto h = localizer::RegisterMulti(inputs, cams, hypothesis.inverse() * T_world_first, ro);
        ++tried;
        spdlog::debug("frame {} hypothesis {}: {} mad {:.2f} inliers {:.2f}{}", i, tried,
                      localizer::RegistrationStatusName(h.status), h.residual_mad, h.inlier_ratio,
                      f.ground_truth ? fmt::format(" error {:.3f} m", ((T_world_first * h.T_cur_ref.inverse()).translation() -
                                                                        f.ground_truth->translation).norm())
                                     : std::string());
        const bool better = r.status == localizer::RegistrationStatus::kFailed ||
                            (h.converged() && !r.converged()) ||
                            (h.converged() == r.converged() && h.status != localizer::RegistrationStatus::kFailed &&
                             h.residual_mad < r.residual_mad);
        if (better) r = std::move(h);
        if (first_converged_wins && r.converged()) break;
      }
      if (tried > 1) fj["hypotheses"] = tried;
      fj["status"] = localizer::RegistrationStatusName(r.status);
      fj["spheres"] = ids;
      fj["residual_mad"] = r.residual_mad;
      fj["inlier_ratio"] = r.inlier_ratio;
      fj["points"] = r.num_valid;
      fj["iterations"] = r.iterations;
      const SE3d candidate = T_world_first * r.T_cur_ref.inverse();
      const double jump = (candidate.translation() - predicted.translation()).norm();
      if (r.status != localizer::RegistrationStatus::kFailed && jump < max_step + 1.0) {
        estimate = candidate;
        if (r.converged()) ++converged;
      } else {
        ++failed;
        if (r.status != localizer::RegistrationStatus::kFailed) fj["rejected"] = "jump " + std::to_string(jump) + " m";
      }
    }
    fj["odometry"] = last_frame.has_value();
    if (odometry) {
      // This frame becomes the odometry reference of the next one.
      last_frame.reset();
      auto depth = localizer::LoadDepth(f.depth, run->intrinsics.depth_scale);
      if (!depth.ok()) return Fail(depth.status(), "localize: depth of frame " + std::to_string(i));
      auto prepared = localizer::PrepareReference(*rgb, *depth, cam, last_options);
      if (prepared.ok()) {
        auto ref = localizer::RegistrationReference::FromPrepared(*prepared);
        if (ref.ok()) {
          last_frame = std::move(*ref);
          T_world_last = estimate;
        }
      }
    }
    const bool tracked = fj.contains("status") && fj["status"] == "converged";
    have_velocity = i > 0 && tracked && last_tracked;
    last_tracked = tracked;
    velocity_delta = have_velocity ? T_world_cam.inverse() * estimate : SE3d();
    if (i > 0) velocity = (estimate.translation() - T_world_cam.translation()) / dt;
    T_world_cam = estimate;
    prev_stamp = f.stamp;
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    total_ms += ms;
    fj["ms"] = ms;
    if (f.ground_truth) {
      fj["prior_error_m"] = (predicted.translation() - f.ground_truth->translation).norm();
      // Against the ground truth: position error, and its components in the camera frame (x right,
      // y down, z forward), and the rotation error.
      const SE3d gt = SE3d::FromPose(*f.ground_truth);
      const Eigen::Vector3d d = gt.unit_quaternion().conjugate() * (estimate.translation() - gt.translation());
      fj["error_m"] = d.norm();
      fj["error_cam_m"] = {d.x(), d.y(), d.z()};
      fj["error_deg"] = SE3d::LogSO3(gt.unit_quaternion().conjugate() * estimate.unit_quaternion()).norm() * 180 / M_PI;
    }
    if (frames_file) frames_file << fj.dump() << "\n";
    trajectory.push_back({f.stamp, estimate.ToPose()});
    progress.Update("localize", static_cast<int>(i + 1), static_cast<int>(run->frames.size()));
  }
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  if (Status st = localizer::WriteTumTrajectory(out, trajectory); !st.ok()) return Fail(st, "localize --out");
  const client::StreamerCounters c = stream.counters();
  nlohmann::json j = {{"frames", trajectory.size()},
                      {"converged", converged},
                      {"failed", failed},
                      {"no_sphere", no_sphere},
                      {"ms_per_frame", total_ms / trajectory.size()},
                      {"wall_s", wall_s},
                      {"cache_hits", c.hits},
                      {"cache_misses", c.misses},
                      {"stalls", c.stalls},
                      {"bytes_received", c.bytes_received},
                      {"spheres_received", c.spheres_received},
                      {"salient_received", c.salient_received},
                      {"decoded", c.decoded},
                      {"decode_ms", c.decode_ms}};
  if (run->has_ground_truth) {
    auto gt = localizer::GroundTruthFor(*run);
    if (gt.ok()) {
      localizer::EvalOptions eo;
      eo.align = false;  // the map frame is the ground truth's frame
      auto e = localizer::EvaluateTrajectory(*gt, trajectory, eo);
      if (e.ok()) {
        j["ate_rmse_m"] = e->ate_m.rmse;
        j["ate_max_m"] = e->ate_m.max;
      }
    }
  }
  if (json) {
    PrintJson(j);
  } else {
    std::printf("frames %zu, converged %d, failed %d, without sphere %d, %.1f ms/frame\n", trajectory.size(), converged,
                failed, no_sphere, total_ms / trajectory.size());
    std::printf("stream: %ld full + %ld salient spheres, %.1f MB, %ld hits / %ld misses / %ld stalls\n",
                static_cast<long>(c.spheres_received), static_cast<long>(c.salient_received), c.bytes_received / 1e6,
                static_cast<long>(c.hits), static_cast<long>(c.misses), static_cast<long>(c.stalls));
    if (j.contains("ate_rmse_m")) std::printf("ATE (no alignment) %.4f m rmse\n", j["ate_rmse_m"].get<double>());
  }
  return 0;
}

}  // namespace spheremap::cli
