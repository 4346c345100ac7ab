// spheremap bench-peers --input RUN_DIR --gap N [--gt FILE] --json
// Pinhole-to-pinhole relative poses of frame pairs (i, i + gap) by spheremap's dense registration
// and, when they were found at build time, by OpenCV's cv::rgbd::RgbdOdometry and Open3D's
// ComputeRGBDOdometry, each with its defaults, on one core, in the same run. A failure is no result
// or an error over 10 cm / 5 degrees. Pairs whose ground truth is missing are skipped.

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <omp.h>

#include <chrono>
#include <functional>
#include <optional>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#if SPHEREMAP_HAVE_OPENCV_RGBD
#include <opencv2/rgbd.hpp>
#endif
#if SPHEREMAP_HAVE_OPEN3D
#include <open3d/camera/PinholeCameraIntrinsic.h>
#include <open3d/geometry/Image.h>
#include <open3d/geometry/RGBDImage.h>
#include <open3d/pipelines/odometry/Odometry.h>
#include <open3d/utility/Logging.h>
#endif

#include "core/image_io.h"
#include "core/image.h"
#include "cli_util.h"
#include "commands.h"
#include "localizer/eval.h"
#include "localizer/registration.h"
#include "localizer/run_io.h"

namespace spheremap::cli {
namespace {

struct Frame {
  ImageU8 rgb, grey;
  ImageF depth;
};

// A method estimates T_dst_src (maps source coordinates into the destination frame), or nothing.
using Method = std::function<std::optional<SE3d>(const Frame& src, const Frame& dst)>;

// Where spheremap's time per pair goes (milliseconds, summed over the pairs).
struct Split {
  double prepare = 0, reference = 0, current = 0, registration = 0;
  double warp = 0, robust = 0, accumulate = 0, solve = 0;  // inside the registration
  int iterations = 0;
};

std::optional<SE3d> Spheremap(const CameraModel& cam, size_t points, const Frame& src, const Frame& dst, Split* split) {
  using Clock = std::chrono::steady_clock;
  auto ms = [](Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); };
  localizer::ReferenceOptions ro;
  ro.keep_rgb = false;
  ro.salient_points = 0;
  ro.max_salient = {points, points / 4, points / 16};  // as OdometryOptions
  localizer::RegistrationOptions o;
  o.max_points = ro.max_salient;
  const auto t0 = Clock::now();
  auto prepared = localizer::PrepareReference(src.rgb, src.depth, cam, ro);
  if (!prepared.ok()) return std::nullopt;
  const auto t1 = Clock::now();
  auto ref = localizer::RegistrationReference::FromPrepared(*prepared);
  const auto t2 = Clock::now();
  auto cur = localizer::CurrentFrame::Build(dst.rgb, cam, ro.levels);
  if (!ref.ok() || !cur.ok()) return std::nullopt;
  const auto t3 = Clock::now();
  const auto r = localizer::Register(*ref, *cur, SE3d(), o);
  const auto t4 = Clock::now();
  split->prepare += ms(t0, t1);
  split->reference += ms(t1, t2);
  split->current += ms(t2, t3);
  split->registration += ms(t3, t4);
  split->warp += r.warp_ms;
  split->robust += r.robust_ms;
  split->accumulate += r.accumulate_ms;
  split->solve += r.solve_ms;
  for (int it : r.iterations) split->iterations += it;
  if (r.status == localizer::RegistrationStatus::kFailed) return std::nullopt;
  return r.T_cur_ref;
}

#if SPHEREMAP_HAVE_OPENCV_RGBD
std::optional<SE3d> OpenCvRgbd(const CameraModel& cam, const Frame& src, const Frame& dst) {
  const cv::Mat K = (cv::Mat_<float>(3, 3) << cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  static thread_local cv::Ptr<cv::rgbd::RgbdOdometry> odo;
  if (!odo) odo = cv::rgbd::RgbdOdometry::create(K);
  auto mat8 = [](const ImageU8& g) { return cv::Mat(g.height, g.width, CV_8UC1, const_cast<uint8_t*>(g.data.data())); };
  auto matf = [](const ImageF& d) { return cv::Mat(d.height, d.width, CV_32FC1, const_cast<float*>(d.data.data())); };
  cv::Mat srcd = matf(src.depth).clone(), dstd = matf(dst.depth).clone();
  for (cv::Mat* m : {&srcd, &dstd}) m->setTo(std::numeric_limits<float>::quiet_NaN(), *m == 0);  // unknown depth
  cv::Mat Rt;
  try {
    if (!odo->compute(mat8(src.grey), srcd, cv::Mat(), mat8(dst.grey), dstd, cv::Mat(), Rt)) return std::nullopt;
  } catch (const cv::Exception&) {
    return std::nullopt;
  }
  const cv::Mat& M = Rt;
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) R(r, c) = M.at<double>(r, c);
    t[r] = M.at<double>(r, 3);
  }
  return SE3d(R, t);
}
#endif

#if SPHEREMAP_HAVE_OPEN3D
std::optional<SE3d> Open3d(const CameraModel& cam, double depth_scale, const Frame& src, const Frame& dst) {
  auto rgbd = [&](const Frame& f) {
    open3d::geometry::Image color, depth;
    color.Prepare(f.rgb.width, f.rgb.height, 3, 1);
    std::memcpy(color.data_.data(), f.rgb.data.data(), f.rgb.data.size());
    depth.Prepare(f.depth.width, f.depth.height, 1, 2);
    auto* d = reinterpret_cast<uint16_t*>(depth.data_.data());
    for (size_t i = 0; i < f.depth.data.size(); ++i) d[i] = uint16_t(std::lround(f.depth.data[i] * depth_scale));
    return open3d::geometry::RGBDImage::CreateFromColorAndDepth(color, depth, depth_scale);
  };
  const auto s = rgbd(src), t = rgbd(dst);
  const open3d::camera::PinholeCameraIntrinsic K(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy);
  const auto [ok, T, info] = open3d::pipelines::odometry::ComputeRGBDOdometry(*s, *t, K);
  if (!ok) return std::nullopt;
  return SE3d(Eigen::Matrix3d(T.topLeftCorner<3, 3>()), Eigen::Vector3d(T.topRightCorner<3, 1>()));
}
#endif

}  // namespace

int RunBenchPeers(int argc, char** argv) {
  CLI::App app{"Relative poses of frame pairs (i, i+gap) of a pinhole RGB-D run by spheremap and by its peers, on the\n"
               "same pairs, one core each:\n"
               "  spheremap: dense photometric registration (ESM, Huber/Tukey with MAD scale, 4 levels) of --points\n"
               "    salient points of the first frame, from the identity;\n"
               "  opencv_rgbd_odometry: cv::rgbd::RgbdOdometry::create(K) with OpenCV's defaults (Steinbruecker et al.:\n"
               "    depth 0-4 m, depth difference 0.07 m, iterations 7/7/7/10, gradient magnitude 10, 7% of the pixels);\n"
               "  open3d_rgbd_odometry: ComputeRGBDOdometry with Open3D's defaults (hybrid photometric and depth term,\n"
               "    iterations 20/10/5, depth 0-4 m, depth difference 0.03 m).\n"
               "Errors are scored over the pairs every method returned (rpe_*, common_pairs) and over each method's own\n"
               "(rpe_*_own, own_pairs): a method that returns nothing for a hard pair is not rewarded for it."};
  app.name("spheremap bench-peers");
  std::string input, gt_path, only;
  int gap = 1, max_pairs = 0, fragment = 0;
  size_t points = 40000;
  CommonFlags flags;
  app.add_option("--input", input, "run directory (TUM layout)")->required();
  app.add_option("--gap", gap, "frame gap of the pairs")->capture_default_str();
  app.add_option("--gt", gt_path, "ground truth (default: the run's groundtruth.txt)");
  app.add_option("--max-pairs", max_pairs, "stop after this many pairs (0 = all)");
  app.add_option("--fragment-size", fragment,
                 "skip pairs that cross a multiple of N frames (livingroom1_micro's reference is wrong there: 100)");
  app.add_option("--points", points, "spheremap's salient points at full resolution (a quarter per coarser level)")
      ->capture_default_str()
      ->check(CLI::Range(size_t(200), size_t(1) << 22));
  app.add_option("--only", only, "run this method alone (spheremap, opencv_rgbd_odometry, open3d_rgbd_odometry)");
  AddCommonFlags(app, &flags, "print a JSON array on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  if (gap < 1) return Fail(absl::InvalidArgumentError("--gap must be >= 1"), "bench-peers");
  cv::setNumThreads(1);
  omp_set_num_threads(1);  // Open3D parallelises with OpenMP: every method gets one core
#if SPHEREMAP_HAVE_OPEN3D
  open3d::utility::SetVerbosityLevel(open3d::utility::VerbosityLevel::Error);
#endif
  auto run = localizer::OpenRun(input);
  if (!run.ok()) return Fail(run.status(), "bench-peers");
  const CameraModel cam = run->intrinsics.camera;
  if (cam.kind != CameraKind::kPinhole) return Fail(absl::InvalidArgumentError("bench-peers needs a pinhole run"), "bench-peers");
  auto gt_or = localizer::GroundTruthFor(*run, gt_path);
  if (!gt_or.ok()) return Fail(gt_or.status(), "bench-peers ground truth");
  const std::vector<localizer::TimedPose> gt = std::move(*gt_or);
  auto gt_at = [&](double t) -> std::optional<SE3d> {
    for (const auto& p : gt)
      if (std::abs(p.stamp - t) <= 0.02) return SE3d::FromPose(p.pose);
    return std::nullopt;
  };
  struct Entry {
    std::string name;
    Method method;
    // Per pair (in order): the errors, none when the method returned nothing.
    std::vector<std::optional<std::pair<double, double>>> err;
    int failures = 0;
    double ms = 0;
  };
  std::vector<Entry> methods;
  auto add = [&](const char* name, Method m) {
    if (only.empty() || only == name) methods.push_back(Entry{name, std::move(m), {}, 0, 0.0});
  };
  Split split;
  add("spheremap", [&](const Frame& a, const Frame& b) { return Spheremap(cam, points, a, b, &split); });
#if SPHEREMAP_HAVE_OPENCV_RGBD
  add("opencv_rgbd_odometry", [&](const Frame& a, const Frame& b) { return OpenCvRgbd(cam, a, b); });
#else
  spdlog::warn("bench-peers: SKIPPED OpenCV RgbdOdometry (opencv2/rgbd.hpp was not found at build time)");
#endif
#if SPHEREMAP_HAVE_OPEN3D
  const double scale = run->intrinsics.depth_scale;
  add("open3d_rgbd_odometry", [&](const Frame& a, const Frame& b) { return Open3d(cam, scale, a, b); });
#else
  spdlog::warn("bench-peers: SKIPPED Open3D (libopen3d-dev was not found at build time: scripts/install-deps.sh --peers)");
#endif
  if (methods.empty()) return Fail(absl::InvalidArgumentError("--only " + only + ": no such method in this build"), "bench-peers");
  auto load = [&](size_t i) -> Result<Frame> {
    Frame f;
    SM_ASSIGN_OR_RETURN(f.rgb, LoadRgb(run->frames[i].rgb));
    SM_ASSIGN_OR_RETURN(f.depth, LoadDepth(run->frames[i].depth, run->intrinsics.depth_scale));
    f.grey = ToGrey(f.rgb);
    return f;
  };
  int pairs = 0;
  ProgressBar bar(!flags.quiet);
  const int total = std::max(0, int(run->frames.size()) - gap);
  for (size_t i = 0; i + gap < run->frames.size(); ++i) {
    if (max_pairs > 0 && pairs >= max_pairs) break;
    if (fragment > 0 && i / fragment != (i + gap) / fragment) continue;
    const auto ga = gt_at(run->frames[i].stamp), gb = gt_at(run->frames[i + gap].stamp);
    if (!ga || !gb) continue;
    auto a = load(i), b = load(i + gap);
    if (!a.ok() || !b.ok()) return Fail(a.ok() ? b.status() : a.status(), "bench-peers");
    const SE3d truth = gb->inverse() * *ga;  // T_dst_src
    for (Entry& e : methods) {
      const auto t0 = std::chrono::steady_clock::now();
      const std::optional<SE3d> est = e.method(*a, *b);
      e.ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      if (!est) {
        ++e.failures;
        e.err.emplace_back();
        continue;
      }
      const localizer::PoseError err = localizer::PoseErrorOf(truth, *est);
      if (err.translation_m > 0.1 || err.rotation_deg > 5.0) ++e.failures;
      e.err.emplace_back(std::make_pair(err.translation_m, err.rotation_deg));
    }
    bar.Update("bench-peers", int(i) + 1, total);
    ++pairs;
  }
  if (pairs == 0) return Fail(absl::InvalidArgumentError("no frame pair has ground truth at both ends"), "bench-peers");
  // The pairs every method returned a pose for.
  std::vector<bool> common(pairs, true);
  int common_pairs = 0;
  for (int i = 0; i < pairs; ++i) {
    for (const Entry& e : methods) common[i] = common[i] && e.err[i].has_value();
    common_pairs += common[i];
  }
  nlohmann::json out = nlohmann::json::array();
  for (const Entry& e : methods) {
    std::vector<double> te, re, te_own, re_own;
    for (int i = 0; i < pairs; ++i) {
      if (!e.err[i]) continue;
      te_own.push_back(e.err[i]->first);
      re_own.push_back(e.err[i]->second);
      if (common[i]) {
        te.push_back(e.err[i]->first);
        re.push_back(e.err[i]->second);
      }
    }
    const auto t = localizer::Stats(te), r = localizer::Stats(re);
    const auto to = localizer::Stats(te_own), ro = localizer::Stats(re_own);
    out.push_back({{"method", e.name}, {"pairs", pairs}, {"gap", gap}, {"common_pairs", common_pairs},
                   {"rpe_trans_median_m", t.median}, {"rpe_trans_rmse_m", t.rmse}, {"rpe_rot_median_deg", r.median},
                   {"rpe_rot_rmse_deg", r.rmse}, {"own_pairs", te_own.size()}, {"rpe_trans_median_m_own", to.median},
                   {"rpe_trans_rmse_m_own", to.rmse}, {"rpe_rot_median_deg_own", ro.median},
                   {"rpe_rot_rmse_deg_own", ro.rmse}, {"failures", e.failures}, {"ms_per_pair", e.ms / pairs}});
    if (e.name == "spheremap") {
      out.back()["split_ms_per_pair"] = {{"prepare_reference", split.prepare / pairs}, {"reference_points", split.reference / pairs},
                                         {"current_pyramid", split.current / pairs}, {"registration", split.registration / pairs},
                                         {"registration_warp", split.warp / pairs}, {"registration_robust", split.robust / pairs},
                                         {"registration_accumulate", split.accumulate / pairs},
                                         {"registration_solve", split.solve / pairs}};
      out.back()["iterations_per_pair"] = double(split.iterations) / pairs;
    }
    spdlog::info("{:>22}: over the {} common pairs median {:.2f} mm, rmse {:.2f} mm, {:.3f} deg; over its own {} "
                 "rmse {:.2f} mm; {} failures, {:.1f} ms per pair",
                 e.name, common_pairs, t.median * 1e3, t.rmse * 1e3, r.median, te_own.size(), to.rmse * 1e3,
                 e.failures, e.ms / pairs);
  }
  if (flags.json) PrintJson(out);
  return 0;
}

}  // namespace spheremap::cli
