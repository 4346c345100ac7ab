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
#include "client/run_localizer.h"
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
  bool init_gt = false, json = false, verbose = false, quiet = false, no_odometry = false;
  client::LocalizeOptions lo;
  double cache_mib = 64;
  bool no_affine = false;
  app.add_option("--server", co.address, "spheremapd address")->required();
  app.add_option("--map", co.map, "map name on the server")->required();
  app.add_option("--input", input, "run directory (TUM layout)")->required();
  app.add_option("--out", out, "TUM trajectory to write")->required();
  app.add_option("--init", init_str, "first pose T_world_camera 'tx ty tz qx qy qz qw'");
  app.add_flag("--init-from-gt", init_gt, "take the first pose from the run's ground truth (evaluation)");
  app.add_option("--frames-out", frames_out, "per-frame status, one JSON object per line");
  app.add_option("--spheres", lo.spheres, "spheres registered at once (1, or 2 for the two-sphere mode)")
      ->capture_default_str()->check(CLI::Range(1, 4));
  app.add_option("--max-distance", lo.max_distance, "use spheres within this distance (m)")->capture_default_str();
  app.add_option("--max-step", lo.max_step, "largest motion between frames without a motion prior (m)")->capture_default_str();
  app.add_option("--cache-mib", cache_mib, "encoded sphere cache (MiB)")->capture_default_str();
  app.add_option("--wait", lo.wait_s, "seconds to wait for the first spheres")->capture_default_str();
  app.add_flag("--no-affine", no_affine, "no brightness gain and bias between the camera and the map");
  app.add_option("--odometry-weight", lo.odometry_weight, "weight of the previous-frame term against the map's")
      ->capture_default_str();
  app.add_option("--nearest-wait", lo.nearest_wait_s,
                 "seconds a frame waits for the nearest sphere's decoding when only farther ones are ready (0 = never)")
      ->capture_default_str();
  app.add_flag("--no-odometry", no_odometry, "register against the map alone (not with the previous RGB-D frame)");
  app.add_option("--max-frames", lo.max_frames, "localise only the first N frames (0 = all)");
  app.add_flag("--stereo", lo.stereo, "register the right images too (runs with right.txt and stereo.txt)");
  app.add_option("--iterations", lo.registration.iterations, "iterations per level, finest first")->capture_default_str();
  app.add_option("--points", lo.registration.max_points, "salient points per reference and level, finest first")
      ->capture_default_str();
  app.add_option("--odometry-points", lo.odometry_points, "salient points of the previous-frame reference")
      ->capture_default_str();
  app.add_option("--threads", lo.registration.threads, "registration threads")->capture_default_str();
  app.add_flag("--json", json, "print a JSON summary on stdout");
  app.add_flag("-v,--verbose", verbose);
  app.add_flag("-q,--quiet", quiet);
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(verbose, quiet);
  if (no_affine) lo.registration.affine_brightness = false;
  lo.odometry = !no_odometry;
  if (init_str.empty() == !init_gt) {
    return Fail(absl::InvalidArgumentError("give exactly one of --init and --init-from-gt (global relocalisation "
                                           "against a remote map is not available yet)"),
                "localize");
  }
  auto run = localizer::OpenRun(input);
  if (!run.ok()) return Fail(run.status(), "localize --input");
  if (run->frames.empty()) return Fail(absl::InvalidArgumentError("the run has no frames"), "localize");
  if (lo.stereo && (run->stereo_baseline <= 0 || run->frames[0].right.empty())) {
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
  ProgressBar progress(!quiet);
  auto on_frame = [&](const client::FrameResult& fr) {
    const localizer::RunFrame& f = run->frames[fr.index];
    spdlog::debug("frame {}: {} mad {:.2f} inliers {:.2f} hypotheses {}", fr.index, fr.status, fr.residual_mad,
                  fr.inlier_ratio, fr.hypotheses);
    if (frames_file) {
      nlohmann::json fj = {{"index", fr.index}, {"stamp", fr.stamp}, {"status", fr.status}, {"odometry", fr.odometry},
                           {"ms", fr.ms}};
      if (!fr.spheres.empty()) {
        fj["spheres"] = fr.spheres;
        fj["residual_mad"] = fr.residual_mad;
        fj["inlier_ratio"] = fr.inlier_ratio;
        fj["points"] = fr.points;
        fj["iterations"] = fr.iterations;
      }
      if (fr.hypotheses > 1) fj["hypotheses"] = fr.hypotheses;
      if (!fr.rejected.empty()) fj["rejected"] = fr.rejected;
      if (!fr.fallback.empty()) fj["fallback"] = fr.fallback;
      if (f.ground_truth) {
        // Against the ground truth: position error, its components in the camera frame (x right,
        // y down, z forward), and the rotation error.
        fj["prior_error_m"] = (fr.predicted.translation() - f.ground_truth->translation).norm();
        const SE3d gt = SE3d::FromPose(*f.ground_truth);
        const Eigen::Vector3d d = gt.unit_quaternion().conjugate() * (fr.estimate.translation() - gt.translation());
        fj["error_m"] = d.norm();
        fj["error_cam_m"] = {d.x(), d.y(), d.z()};
        fj["error_deg"] =
            SE3d::LogSO3(gt.unit_quaternion().conjugate() * fr.estimate.unit_quaternion()).norm() * 180 / M_PI;
      }
      frames_file << fj.dump() << "\n";
    }
    progress.Update("localize", static_cast<int>(fr.index + 1), static_cast<int>(run->frames.size()));
  };
  auto result = client::LocalizeRun(*run, stream, init, lo, on_frame);
  if (!result.ok()) return Fail(result.status(), "localize");
  const auto& trajectory = result->trajectory;
  const int converged = result->converged, failed = result->failed, no_sphere = result->no_sphere;
  const double total_ms = result->total_ms, wall_s = result->wall_s;
  if (Status st = localizer::WriteTumTrajectory(out, trajectory); !st.ok()) return Fail(st, "localize --out");
  const client::StreamerCounters c = stream.counters();
  nlohmann::json j = {{"frames", trajectory.size()},
                      {"converged", converged},
                      {"failed", failed},
                      {"no_sphere", no_sphere},
                      {"ms_per_frame", total_ms / trajectory.size()},
                      {"register_ms_per_frame", result->register_ms / trajectory.size()},
                      {"wait_ms_per_frame", result->wait_ms / trajectory.size()},
                      {"sphere_wait_ms_per_frame", result->sphere_wait_ms / trajectory.size()},
                      {"nearest_waits", c.nearest_waits},
                      {"odometry_prepare_ms_per_frame", result->odometry_ms / trajectory.size()},
                      {"load_next_ms_per_frame", result->load_next_ms / trajectory.size()},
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
