// spheremap odometry --input RUN_DIR --out traj.txt [--gap N] [--json]

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <chrono>

#include "core/image_io.h"
#include "cli_util.h"
#include "commands.h"
#include "localizer/eval.h"
#include "localizer/odometry.h"
#include "localizer/run_io.h"

namespace spheremap::cli {

nlohmann::json ErrorsJson(const localizer::TrajectoryErrors& e);

int RunOdometry(int argc, char** argv) {
  CLI::App app{"Frame-to-frame dense RGB-D odometry over a pinhole run in the TUM layout; writes a TUM\n"
               "trajectory. The first pose is the run's first ground-truth pose when it has one (else the\n"
               "identity); with ground truth (or --gt) the ATE and RPE are reported."};
  app.name("spheremap odometry");
  std::string input, out, gt_path;
  int gap = 1, max_frames = 0;
  localizer::OdometryOptions o;
  CommonFlags flags;
  app.add_option("--input", input, "run directory")->required();
  app.add_option("--out", out, "output TUM trajectory")->required();
  app.add_option("--gap", gap, "use every N-th frame")->capture_default_str();
  app.add_option("--max-frames", max_frames, "stop after this many frames (0 = all)");
  app.add_option("--gt", gt_path, "ground truth for the report (default: the run's groundtruth.txt)");
  app.add_option("--levels", o.reference.levels, "pyramid levels")->capture_default_str();
  AddCommonFlags(app, &flags, "print a JSON summary on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  if (gap < 1) return Fail(absl::InvalidArgumentError("--gap must be >= 1"), "odometry");
  auto run = localizer::OpenRun(input);
  if (!run.ok()) return Fail(run.status(), "odometry");
  if (run->intrinsics.camera.kind != CameraKind::kPinhole) {
    return Fail(absl::InvalidArgumentError("odometry needs a pinhole run"), "odometry");
  }
  SE3d first;
  for (const auto& f : run->frames) {
    if (f.ground_truth) {
      first = SE3d::FromPose(*f.ground_truth);
      break;
    }
  }
  localizer::RgbdOdometry vo(run->intrinsics.camera, o, first);
  std::vector<localizer::TimedPose> traj;
  int failures = 0, not_converged = 0, frames = 0;
  double ms = 0;
  ProgressBar bar(!flags.quiet);
  const int total = static_cast<int>((run->frames.size() + gap - 1) / gap);
  for (size_t i = 0; i < run->frames.size(); i += gap) {
    const auto& f = run->frames[i];
    if (f.depth.empty()) return Fail(absl::InvalidArgumentError(f.rgb.string() + " has no depth"), "odometry");
    auto rgb = LoadRgb(f.rgb);
    if (!rgb.ok()) return Fail(rgb.status(), "odometry");
    auto depth = LoadDepth(f.depth, run->intrinsics.depth_scale);
    if (!depth.ok()) return Fail(depth.status(), "odometry");
    const auto t0 = std::chrono::steady_clock::now();
    auto step = vo.Track(*rgb, *depth);
    if (!step.ok()) return Fail(step.status(), "odometry " + f.rgb.string());
    if (!step->first) ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    failures += step->registration.status == localizer::RegistrationStatus::kFailed;
    not_converged += step->registration.status == localizer::RegistrationStatus::kNotConverged;
    if (step->registration.status != localizer::RegistrationStatus::kConverged) {
      spdlog::debug("frame {}: {} ({})", i, localizer::RegistrationStatusName(step->registration.status),
                    step->registration.message);
    }
    traj.push_back({f.stamp, step->T_world_cur.ToPose()});
    bar.Update("odometry", ++frames, total);
    if (max_frames > 0 && frames >= max_frames) break;
  }
  if (Status st = localizer::WriteTumTrajectory(out, traj); !st.ok()) return Fail(st, "odometry");
  nlohmann::json j = {{"frames", frames},
                      {"failures", failures},
                      {"not_converged", not_converged},
                      {"ms_per_frame", frames > 1 ? ms / (frames - 1) : 0.0},
                      {"out", out}};
  auto gt = localizer::GroundTruthFor(*run, gt_path);
  if (!gt.ok()) return Fail(gt.status(), "odometry ground truth");
  if (!gt->empty()) {
    auto e = localizer::EvaluateTrajectory(*gt, traj);
    if (e.ok()) j["eval"] = ErrorsJson(*e);
  }
  spdlog::info("odometry: {} frames, {} failed, {} not converged, {:.1f} ms per frame -> {}", frames, failures,
               not_converged, j["ms_per_frame"].get<double>(), out);
  if (flags.json) PrintJson(j);
  return 0;
}

}  // namespace spheremap::cli
