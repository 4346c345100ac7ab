// spheremap bench-stereo --input DIR [--json]
// Stereo visual odometry (localizer/vo/stereo_vo.h) over a rectified stereo sequence: a run in the
// TUM layout with right.txt and stereo.txt (the synthetic query runs), or a KITTI odometry
// directory (sequences/SS/image_0, image_1, calib.txt; poses/SS.txt). Prints the rate and the drift
// against the ground truth (end-point error / distance, and the TUM ATE/RPE).

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/image_io.h"
#include "core/image.h"
#include "cli_util.h"
#include "commands.h"
#include "localizer/eval.h"
#include "localizer/run_io.h"
#include "localizer/vo/stereo_sequence.h"
#include "localizer/vo/stereo_vo.h"

namespace spheremap::cli {
namespace {

namespace fs = std::filesystem;

}  // namespace

int RunBenchStereo(int argc, char** argv) {
  CLI::App app{"Stereo visual odometry over a rectified sequence (a TUM-layout run with right images, or a KITTI\n"
               "odometry directory): rate, drift against the ground truth, ATE and RPE."};
  app.name("spheremap bench-stereo");
  std::string input, out;
  int max_frames = 0;
  CommonFlags flags;
  app.add_option("--input", input, "run directory or KITTI odometry root")->required()->check(CLI::ExistingDirectory);
  app.add_option("--out", out, "TUM trajectory of the left camera to write");
  app.add_option("--max-frames", max_frames, "use only the first N pairs (0 = all)");
  AddCommonFlags(app, &flags, "print JSON on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  auto seq = localizer::OpenStereoSequence(input);
  if (!seq.ok()) return Fail(seq.status(), "bench-stereo");
  size_t n = seq->left.size();
  if (max_frames > 0) n = std::min<size_t>(n, max_frames);
  // Images: loaded before the clock starts (the rate is the odometry's).
  std::vector<ImageU8> L(n), R(n);
  for (size_t i = 0; i < n; ++i) {
    auto l = LoadRgb(seq->left[i]);
    auto r = LoadRgb(seq->right[i]);
    if (!l.ok() || !r.ok()) return Fail(!l.ok() ? l.status() : r.status(), "bench-stereo: pair " + std::to_string(i));
    L[i] = ToGrey(*l);
    R[i] = ToGrey(*r);
  }
  seq->camera.width = L[0].width;
  seq->camera.height = L[0].height;
  const SE3d first = seq->ground_truth.empty() ? SE3d() : SE3d::FromPose(seq->ground_truth[0].pose);
  localizer::StereoVo vo(seq->camera, {}, first);
  std::vector<localizer::TimedPose> est;
  int ok = 0;
  double inliers = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (size_t i = 0; i < n; ++i) {
    auto st = vo.Track(L[i], R[i]);
    if (!st.ok()) return Fail(st.status(), "bench-stereo: pair " + std::to_string(i));
    ok += st->ok;
    inliers += st->inliers;
    est.push_back({seq->stamps[i], st->T_world_cur.ToPose()});
  }
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  nlohmann::json j = {{"frames", n},
                      {"ok", ok},
                      {"hz", n / std::max(1e-9, s)},
                      {"ms_per_frame", 1000 * s / n},
                      {"mean_inliers", inliers / std::max<size_t>(1, n - 1)},
                      {"width", seq->camera.width},
                      {"height", seq->camera.height}};
  if (seq->ground_truth.size() >= n && n > 1) {
    double path = 0;
    for (size_t i = 1; i < n; ++i) path += (seq->ground_truth[i].pose.translation - seq->ground_truth[i - 1].pose.translation).norm();
    const double end_err = (est[n - 1].pose.translation - seq->ground_truth[n - 1].pose.translation).norm();
    j["path_m"] = path;
    j["drift_pct"] = 100 * end_err / std::max(1e-9, path);
    const SE3d gt_step = SE3d::FromPose(seq->ground_truth[0].pose).inverse() * SE3d::FromPose(seq->ground_truth[n - 1].pose);
    const SE3d est_step = SE3d::FromPose(est[0].pose).inverse() * SE3d::FromPose(est[n - 1].pose);
    j["scale_ratio"] = est_step.translation().norm() / std::max(1e-9, gt_step.translation().norm());
    j["direction_error_deg"] =
        std::acos(std::clamp(est_step.translation().normalized().dot(gt_step.translation().normalized()), -1.0, 1.0)) * 180 / M_PI;
    localizer::EvalOptions eo;
    eo.align = false;
    eo.max_time_difference = 1e-3;
    std::vector<localizer::TimedPose> gt(seq->ground_truth.begin(), seq->ground_truth.begin() + n);
    if (auto e = localizer::EvaluateTrajectory(gt, est, eo); e.ok()) {
      j["ate_rmse_m"] = e->ate_m.rmse;
      j["rpe_trans_rmse_m"] = e->rpe_trans_m.rmse;
      j["rpe_rot_rmse_deg"] = e->rpe_rot_deg.rmse;
    }
  }
  if (!out.empty()) {
    if (Status st = localizer::WriteTumTrajectory(out, est); !st.ok()) return Fail(st, "bench-stereo --out");
  }
  if (flags.json) {
    PrintJson(j);
  } else {
    std::printf("%zu pairs %dx%d: %.1f Hz (%.1f ms per pair), %d tracked", n, seq->camera.width, seq->camera.height,
                j["hz"].get<double>(), j["ms_per_frame"].get<double>(), ok);
    if (j.contains("drift_pct")) std::printf(", drift %.2f%% over %.1f m", j["drift_pct"].get<double>(), j["path_m"].get<double>());
    std::printf("\n");
  }
  return 0;
}

}  // namespace spheremap::cli
