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

#include "cli_util.h"
#include "commands.h"
#include "localizer/eval.h"
#include "localizer/run_io.h"
#include "localizer/vo/stereo_vo.h"

namespace spheremap::cli {
namespace {

namespace fs = std::filesystem;
using localizer::SE3d;

struct Sequence {
  localizer::StereoCamera camera;
  std::vector<fs::path> left, right;
  std::vector<double> stamps;
  std::vector<localizer::TimedPose> ground_truth;  // T_world_left, may be empty
};

Result<Sequence> OpenKitti(const fs::path& root) {
  fs::path seq;
  for (const auto& e : fs::directory_iterator(root / "sequences")) {
    if (e.is_directory()) seq = e.path();
  }
  if (seq.empty()) return absl::NotFoundError(root.string() + ": no sequences/NN directory");
  Sequence s;
  std::ifstream calib(seq / "calib.txt");
  std::string line;
  double P0[12] = {}, P1[12] = {};
  while (std::getline(calib, line)) {
    std::istringstream in(line);
    std::string key;
    in >> key;
    double* P = key == "P0:" ? P0 : key == "P1:" ? P1 : nullptr;
    if (!P) continue;
    for (int i = 0; i < 12; ++i) in >> P[i];
  }
  if (!(P0[0] > 0) || !(P1[3] < 0)) return absl::InvalidArgumentError((seq / "calib.txt").string() + ": no P0/P1 of a stereo pair");
  s.camera = {P0[0], P0[5], P0[2], P0[6], -P1[3] / P1[0], 0, 0};
  std::ifstream times(seq / "times.txt");
  double t;
  while (times >> t) s.stamps.push_back(t);
  for (size_t i = 0;; ++i) {
    char name[16];
    std::snprintf(name, sizeof(name), "%06zu.png", i);
    if (!fs::exists(seq / "image_0" / name) || !fs::exists(seq / "image_1" / name)) break;
    s.left.push_back(seq / "image_0" / name);
    s.right.push_back(seq / "image_1" / name);
  }
  if (s.left.empty()) return absl::NotFoundError(seq.string() + ": no image_0/image_1 pairs");
  s.stamps.resize(s.left.size(), 0.0);
  const fs::path poses = root / "poses" / (seq.filename().string() + ".txt");
  std::ifstream pin(poses);
  for (size_t i = 0; i < s.left.size() && std::getline(pin, line); ++i) {
    std::istringstream in(line);
    Eigen::Matrix3d R;
    Eigen::Vector3d tr;
    for (int r = 0; r < 3; ++r) in >> R(r, 0) >> R(r, 1) >> R(r, 2) >> tr(r);
    if (!in) return absl::InvalidArgumentError(poses.string() + ": line " + std::to_string(i + 1) + " is not 12 numbers");
    s.ground_truth.push_back({s.stamps[i], SE3d(R, tr).ToPose()});
  }
  return s;
}

Result<Sequence> OpenStereoRun(const fs::path& dir) {
  SM_ASSIGN_OR_RETURN(localizer::Run run, localizer::OpenRun(dir));
  if (run.stereo_baseline <= 0) return absl::InvalidArgumentError(dir.string() + ": no stereo.txt / right images");
  const CameraModel& c = run.intrinsics.camera;
  if (c.kind != CameraKind::kPinhole) return absl::InvalidArgumentError(dir.string() + ": not a pinhole run");
  Sequence s;
  s.camera = {c.fx, c.fy, c.cx, c.cy, run.stereo_baseline, c.width, c.height};
  for (const auto& f : run.frames) {
    if (f.right.empty()) continue;
    s.left.push_back(f.rgb);
    s.right.push_back(f.right);
    s.stamps.push_back(f.stamp);
    if (f.ground_truth) s.ground_truth.push_back({f.stamp, *f.ground_truth});
  }
  return s;
}

}  // namespace

int RunBenchStereo(int argc, char** argv) {
  CLI::App app{"Stereo visual odometry over a rectified sequence (a TUM-layout run with right images, or a KITTI\n"
               "odometry directory): rate, drift against the ground truth, ATE and RPE."};
  app.name("spheremap bench-stereo");
  std::string input, out;
  int max_frames = 0;
  bool json = false, verbose = false, quiet = false;
  app.add_option("--input", input, "run directory or KITTI odometry root")->required()->check(CLI::ExistingDirectory);
  app.add_option("--out", out, "TUM trajectory of the left camera to write");
  app.add_option("--max-frames", max_frames, "use only the first N pairs (0 = all)");
  app.add_flag("--json", json, "print JSON on stdout");
  app.add_flag("-v,--verbose", verbose);
  app.add_flag("-q,--quiet", quiet);
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(verbose, quiet);
  const bool kitti = fs::exists(fs::path(input) / "sequences");
  auto seq = kitti ? OpenKitti(input) : OpenStereoRun(input);
  if (!seq.ok()) return Fail(seq.status(), "bench-stereo");
  size_t n = seq->left.size();
  if (max_frames > 0) n = std::min<size_t>(n, max_frames);
  // Images: loaded before the clock starts (the rate is the odometry's).
  std::vector<ImageU8> L(n), R(n);
  for (size_t i = 0; i < n; ++i) {
    auto l = localizer::LoadRgb(seq->left[i]);
    auto r = localizer::LoadRgb(seq->right[i]);
    if (!l.ok() || !r.ok()) return Fail(!l.ok() ? l.status() : r.status(), "bench-stereo: pair " + std::to_string(i));
    L[i] = localizer::ToGrey(*l);
    R[i] = localizer::ToGrey(*r);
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
  if (json) {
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
