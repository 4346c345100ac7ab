#include "localizer/vo/stereo_sequence.h"

#include <cstdio>
#include <fstream>
#include <sstream>

#include "localizer/run_io.h"

namespace spheremap::localizer {
namespace {

namespace fs = std::filesystem;

Result<StereoSequence> OpenKitti(const fs::path& root) {
  fs::path seq;
  for (const auto& e : fs::directory_iterator(root / "sequences")) {
    if (e.is_directory()) seq = e.path();
  }
  if (seq.empty()) return absl::NotFoundError(root.string() + ": no sequences/NN directory");
  StereoSequence s;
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

Result<StereoSequence> OpenStereoRun(const fs::path& dir) {
  SM_ASSIGN_OR_RETURN(Run run, OpenRun(dir));
  if (run.stereo_baseline <= 0) return absl::InvalidArgumentError(dir.string() + ": no stereo.txt / right images");
  const CameraModel& c = run.intrinsics.camera;
  if (c.kind != CameraKind::kPinhole) return absl::InvalidArgumentError(dir.string() + ": not a pinhole run");
  StereoSequence s;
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

Result<StereoSequence> OpenStereoSequence(const fs::path& dir) {
  if (!fs::is_directory(dir)) return absl::NotFoundError(dir.string() + ": no such directory");
  return fs::exists(dir / "sequences") ? OpenKitti(dir) : OpenStereoRun(dir);
}

}  // namespace spheremap::localizer
