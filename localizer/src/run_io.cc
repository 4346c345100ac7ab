#include "localizer/run_io.h"



#include <algorithm>
#include <cmath>
#include <cstring>
#include <cstdio>
#include <fstream>
#include <sstream>

namespace spheremap::localizer {
namespace fs = std::filesystem;
namespace {

// Lines of a text file without comments and blank lines, with their 1-based line numbers.
Result<std::vector<std::pair<int, std::string>>> ReadLines(const fs::path& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError("cannot open " + path.string());
  std::vector<std::pair<int, std::string>> out;
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    const auto hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    if (line.find_first_not_of(" \t\r,") == std::string::npos) continue;
    std::replace(line.begin(), line.end(), ',', ' ');
    out.emplace_back(n, line);
  }
  return out;
}

struct Stamped {
  double t;
  std::string path;
};

Result<std::vector<Stamped>> ReadList(const fs::path& path) {
  SM_ASSIGN_OR_RETURN(auto lines, ReadLines(path));
  std::vector<Stamped> out;
  for (const auto& [n, l] : lines) {
    std::istringstream ss(l);
    Stamped s;
    if (!(ss >> s.t >> s.path) || !std::isfinite(s.t)) {
      return absl::InvalidArgumentError(path.string() + ":" + std::to_string(n) + ": expected 'timestamp path'");
    }
    out.push_back(s);
  }
  return out;
}

// Index of the entry of `sorted` nearest in time to t, or -1 beyond max_dt.
template <typename T, typename F>
int Nearest(const std::vector<T>& sorted, double t, double max_dt, F stamp) {
  auto it = std::lower_bound(sorted.begin(), sorted.end(), t, [&](const T& a, double v) { return stamp(a) < v; });
  int best = -1;
  double best_dt = max_dt;
  for (auto c : {it, it == sorted.begin() ? it : it - 1}) {
    if (c == sorted.end()) continue;
    const double dt = std::abs(stamp(*c) - t);
    if (dt <= best_dt) {
      best_dt = dt;
      best = static_cast<int>(c - sorted.begin());
    }
  }
  return best;
}

}  // namespace

std::string FormatTumLine(const TimedPose& p) {
  char buf[256];
  const auto& t = p.pose.translation;
  const auto& q = p.pose.rotation;
  std::snprintf(buf, sizeof(buf), "%.6f %.9g %.9g %.9g %.9g %.9g %.9g %.9g", p.stamp, t.x(), t.y(), t.z(), q.x(),
                q.y(), q.z(), q.w());
  return buf;
}

Result<std::vector<TimedPose>> ReadTumTrajectory(const fs::path& path) {
  SM_ASSIGN_OR_RETURN(auto lines, ReadLines(path));
  std::vector<TimedPose> out;
  for (const auto& [n, l] : lines) {
    std::istringstream ss(l);
    double v[8];
    for (double& x : v) {
      std::string token;
      char* end = nullptr;
      if (!(ss >> token) || (x = std::strtod(token.c_str(), &end), end != token.c_str() + token.size())) {
        return absl::InvalidArgumentError(path.string() + ":" + std::to_string(n) +
                                          ": expected 't tx ty tz qx qy qz qw'");
      }
    }
    TimedPose p;
    p.stamp = v[0];
    p.pose.translation = {v[1], v[2], v[3]};
    p.pose.rotation = Eigen::Quaterniond(v[7], v[4], v[5], v[6]);
    const double norm = p.pose.rotation.norm();
    if (!std::isfinite(p.stamp) || !p.pose.translation.allFinite() || !std::isfinite(norm) ||
        std::abs(norm - 1.0) > 1e-3) {
      return absl::InvalidArgumentError(path.string() + ":" + std::to_string(n) +
                                        ": pose is not finite or its quaternion is not unit");
    }
    p.pose.rotation.normalize();
    out.push_back(p);
  }
  std::stable_sort(out.begin(), out.end(), [](const TimedPose& a, const TimedPose& b) { return a.stamp < b.stamp; });
  return out;
}

Status WriteTumTrajectory(const fs::path& path, const std::vector<TimedPose>& poses) {
  std::ofstream out(path);
  if (!out) return absl::UnavailableError("cannot write " + path.string());
  out << "# timestamp tx ty tz qx qy qz qw  (T_world_frame, spheremap conventions)\n";
  for (const auto& p : poses) out << FormatTumLine(p) << '\n';
  if (!out) return absl::UnavailableError("write failed: " + path.string());
  return absl::OkStatus();
}

Result<RunIntrinsics> ReadIntrinsics(const fs::path& path) {
  SM_ASSIGN_OR_RETURN(auto lines, ReadLines(path));
  if (lines.empty()) return absl::InvalidArgumentError(path.string() + ": no intrinsics line");
  std::istringstream ss(lines[0].second);
  RunIntrinsics r;
  std::string first;
  ss >> first;
  if (first == "equirectangular") {
    int w = 0, h = 0;
    if (!(ss >> w >> h >> r.depth_scale)) {
      return absl::InvalidArgumentError(path.string() + ": expected 'equirectangular width height depth_scale'");
    }
    r.camera = CameraModel::Equirectangular(w, h);
  } else {
    double fx, fy, cx, cy;
    int w = 0, h = 0;
    std::istringstream all(lines[0].second);
    if (!(all >> fx >> fy >> cx >> cy >> w >> h >> r.depth_scale)) {
      return absl::InvalidArgumentError(path.string() + ": expected 'fx fy cx cy width height depth_scale'");
    }
    r.camera = CameraModel::Pinhole(w, h, fx, fy, cx, cy);
  }
  if (!r.camera.IsValid() || !(r.depth_scale > 0)) {
    return absl::InvalidArgumentError(path.string() + ": invalid camera or depth scale");
  }
  return r;
}

Status WriteIntrinsics(const fs::path& path, const RunIntrinsics& r) {
  std::ofstream out(path);
  if (!out) return absl::UnavailableError("cannot write " + path.string());
  const CameraModel& c = r.camera;
  if (c.kind == CameraKind::kEquirectangular) {
    out << "# equirectangular width height depth_scale\nequirectangular " << c.width << ' ' << c.height << ' '
        << r.depth_scale << '\n';
  } else {
    char buf[256];
    std::snprintf(buf, sizeof(buf), "%.10g %.10g %.10g %.10g %d %d %.10g", c.fx, c.fy, c.cx, c.cy, c.width, c.height,
                  r.depth_scale);
    out << "# fx fy cx cy width height depth_scale\n" << buf << '\n';
  }
  return out ? absl::OkStatus() : absl::UnavailableError("write failed: " + path.string());
}

Result<Run> OpenRun(const fs::path& dir, const RunOptions& options) {
  if (!fs::is_directory(dir)) return absl::NotFoundError("no run directory " + dir.string());
  Run run;
  run.dir = fs::absolute(dir);
  if (options.intrinsics) {
    run.intrinsics = *options.intrinsics;
  } else {
    if (!fs::exists(dir / "intrinsics.txt")) {
      return absl::InvalidArgumentError(dir.string() + " has no intrinsics.txt (pass the intrinsics explicitly)");
    }
    SM_ASSIGN_OR_RETURN(run.intrinsics, ReadIntrinsics(dir / "intrinsics.txt"));
  }
  SM_ASSIGN_OR_RETURN(auto rgb, ReadList(dir / "rgb.txt"));
  std::vector<Stamped> depth, right;
  if (fs::exists(dir / "depth.txt")) {
    SM_ASSIGN_OR_RETURN(depth, ReadList(dir / "depth.txt"));
  }
  if (fs::exists(dir / "right.txt")) {
    SM_ASSIGN_OR_RETURN(right, ReadList(dir / "right.txt"));
  }
  std::vector<TimedPose> gt;
  if (fs::exists(dir / "groundtruth.txt")) {
    SM_ASSIGN_OR_RETURN(gt, ReadTumTrajectory(dir / "groundtruth.txt"));
  }
  if (fs::exists(dir / "stereo.txt")) {
    SM_ASSIGN_OR_RETURN(auto lines, ReadLines(dir / "stereo.txt"));
    std::string key;
    if (lines.empty() || !(std::istringstream(lines[0].second) >> key >> run.stereo_baseline) || key != "baseline" ||
        !(run.stereo_baseline > 0)) {
      return absl::InvalidArgumentError((dir / "stereo.txt").string() + ": expected 'baseline B' with B > 0");
    }
  }
  auto by_time = [](auto& v) { std::stable_sort(v.begin(), v.end(), [](auto& a, auto& b) { return a.t < b.t; }); };
  by_time(depth);
  by_time(right);
  const auto st = [](const Stamped& s) { return s.t; };
  for (const Stamped& r : rgb) {
    RunFrame f;
    f.stamp = r.t;
    f.rgb = run.dir / r.path;
    if (!depth.empty()) {
      const int i = Nearest(depth, r.t, options.max_time_difference, st);
      if (i >= 0) f.depth = run.dir / depth[i].path;
    }
    if (!right.empty()) {
      const int i = Nearest(right, r.t, options.max_time_difference, st);
      if (i >= 0) f.right = run.dir / right[i].path;
    }
    if (!gt.empty()) {
      const int i = Nearest(gt, r.t, options.max_time_difference, [](const TimedPose& p) { return p.stamp; });
      if (i >= 0) f.ground_truth = gt[i].pose;
    }
    run.frames.push_back(std::move(f));
  }
  run.has_ground_truth = !gt.empty();
  return run;
}

Result<std::vector<TimedPose>> GroundTruthFor(const Run& run, const fs::path& override_path) {
  if (!override_path.empty()) return ReadTumTrajectory(override_path);
  if (run.has_ground_truth) return ReadTumTrajectory(run.dir / "groundtruth.txt");
  return std::vector<TimedPose>{};
}

}  // namespace spheremap::localizer
