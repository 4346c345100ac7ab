#include "localizer/mapping/rig_stitch.h"

#include <cmath>
#include <fstream>
#include <sstream>

#include "core/image_io.h"
#include "localizer/run_io.h"

namespace spheremap::localizer {

namespace fs = std::filesystem;

Result<Stitched> StitchRig(const std::vector<RigCamera>& cameras, const std::vector<RigView>& views,
                           const CameraModel& sphere, const StitchOptions& o) {
  if (sphere.kind != CameraKind::kEquirectangular || !sphere.IsValid()) {
    return absl::InvalidArgumentError("stitch: the target must be a valid equirectangular sphere");
  }
  if (cameras.size() != views.size() || cameras.empty()) {
    return absl::InvalidArgumentError("stitch: one view per camera, at least one camera");
  }
  for (size_t k = 0; k < cameras.size(); ++k) {
    const CameraModel& c = cameras[k].camera;
    if (!views[k].rgb || !views[k].depth || views[k].rgb->width != c.width || views[k].rgb->height != c.height ||
        views[k].rgb->channels != 3 || views[k].depth->width != c.width || views[k].depth->height != c.height) {
      return absl::InvalidArgumentError("stitch: camera '" + cameras[k].name + "': image or depth does not match its " +
                                        std::to_string(c.width) + "x" + std::to_string(c.height) + " model");
    }
  }
  const int W = sphere.width, H = sphere.height;
  const size_t n = static_cast<size_t>(W) * H;
  std::vector<float> zbuf(n, std::numeric_limits<float>::infinity());
  const double sphere_pixel = 2 * M_PI / W;
  // Visits every (sphere pixel, range, camera k, source pixel) sample of the splats.
  auto for_each_sample = [&](auto&& fn) {
    for (size_t k = 0; k < cameras.size(); ++k) {
      const RigCamera& cam = cameras[k];
      const Eigen::Matrix3f R = cam.T_rig_camera.unit_quaternion().toRotationMatrix().cast<float>();
      const Eigen::Vector3f t = cam.T_rig_camera.translation().cast<float>();
      const double pixel_angle = 2.0 / (cam.camera.fx + cam.camera.fy);
      const int cw = cam.camera.width, ch = cam.camera.height;
      for (int y = 0; y < ch; ++y) {
        for (int x = 0; x < cw; ++x) {
          const float d = views[k].depth->at(x, y);
          if (!(d > 0)) continue;
          const Eigen::Vector3f Pc = cam.camera.Unproject(x, y, d).cast<float>();
          const Eigen::Vector3f P = R * Pc + t;
          double u, v;
          if (!sphere.Project(P.cast<double>(), &u, &v)) continue;
          const float range = P.norm();
          // The camera pixel's footprint on the sphere, in sphere pixels.
          const double footprint = Pc.norm() * pixel_angle / (range * sphere_pixel);
          const int r = std::min(o.max_splat_radius, static_cast<int>(std::floor(0.5 * footprint + 0.5)));
          // Feather: distance to the nearest image border, in pixels (blends seams smoothly).
          const float border = 1.0f + static_cast<float>(std::min(std::min(x, cw - 1 - x), std::min(y, ch - 1 - y)));
          const int cu = static_cast<int>(std::lround(u)), cv = static_cast<int>(std::lround(v));
          for (int dv = -r; dv <= r; ++dv) {
            const int py = cv + dv;
            if (py < 0 || py >= H) continue;
            for (int du = -r; du <= r; ++du) {
              const int px = (((cu + du) % W) + W) % W;
              fn(static_cast<size_t>(py) * W + px, range, k, x, y, border, du == 0 && dv == 0);
            }
          }
        }
      }
    }
  };
  // Pass 1: the nearest surface per sphere pixel.
  for_each_sample([&](size_t i, float range, size_t, int, int, float, bool) { zbuf[i] = std::min(zbuf[i], range); });
  // Pass 2: blend the samples on that surface.
  std::vector<float> acc(n * 3, 0.f), wsum(n, 0.f);
  for_each_sample([&](size_t i, float range, size_t k, int x, int y, float border, bool centre) {
    if (range > zbuf[i] * (1 + o.depth_tolerance)) return;
    const float w = border * (centre ? 1.0f : 0.25f);
    for (int c = 0; c < 3; ++c) acc[i * 3 + c] += w * views[k].rgb->at(x, y, c);
    wsum[i] += w;
  });
  Stitched out;
  out.rgb = ImageU8(W, H, 3);
  out.depth = ImageF(W, H, 1);
  size_t filled = 0;
  for (size_t i = 0; i < n; ++i) {
    if (!(wsum[i] > 0)) continue;
    ++filled;
    out.depth.data[i] = zbuf[i];
    for (int c = 0; c < 3; ++c) out.rgb.data[i * 3 + c] = static_cast<uint8_t>(std::lround(std::clamp(acc[i * 3 + c] / wsum[i], 0.f, 255.f)));
  }
  out.coverage = static_cast<double>(filled) / n;
  return out;
}

Result<RigRun> ReadRigFile(const fs::path& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError("cannot read " + path.string());
  RigRun rig;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (auto hash = line.find('#'); hash != std::string::npos) line.resize(hash);
    std::istringstream ss(line);
    std::string word;
    if (!(ss >> word)) continue;
    auto bad = [&](const std::string& why) {
      return absl::InvalidArgumentError(path.string() + ":" + std::to_string(number) + ": " + why);
    };
    if (word == "sphere") {
      int w, h;
      if (!(ss >> w >> h) || w <= 0 || h <= 0 || w != 2 * h) return bad("expected 'sphere WIDTH HEIGHT' with WIDTH = 2 HEIGHT");
      rig.sphere = CameraModel::Equirectangular(w, h);
    } else if (word == "camera") {
      RigCamera c;
      double fx, fy, cx, cy, tx, ty, tz, qx, qy, qz, qw;
      int w, h;
      if (!(ss >> c.name >> fx >> fy >> cx >> cy >> w >> h >> c.depth_scale >> tx >> ty >> tz >> qx >> qy >> qz >> qw)) {
        return bad("expected 'camera NAME fx fy cx cy width height depth_scale tx ty tz qx qy qz qw'");
      }
      c.camera = CameraModel::Pinhole(w, h, fx, fy, cx, cy);
      const Eigen::Quaterniond q(qw, qx, qy, qz);
      if (!c.camera.IsValid() || !(c.depth_scale > 0) || std::abs(q.norm() - 1) > 1e-6 ||
          !Eigen::Vector3d(tx, ty, tz).allFinite()) {
        return bad("invalid camera, depth scale, or non-unit quaternion");
      }
      c.T_rig_camera = SE3d(q, Eigen::Vector3d(tx, ty, tz));
      rig.cameras.push_back(std::move(c));
    } else {
      return bad("unknown keyword '" + word + "'");
    }
  }
  if (rig.cameras.empty()) return absl::InvalidArgumentError(path.string() + ": no camera");
  if (!rig.sphere.IsValid()) return absl::InvalidArgumentError(path.string() + ": no 'sphere WIDTH HEIGHT' line");
  return rig;
}

Result<int> StitchRigRun(const fs::path& rig_dir, const fs::path& out, const StitchOptions& o, const Progress& progress) {
  SM_ASSIGN_OR_RETURN(RigRun rig, ReadRigFile(rig_dir / "rig.txt"));
  std::vector<Run> runs;
  for (const RigCamera& c : rig.cameras) {
    RunOptions ro;
    ro.intrinsics = RunIntrinsics{c.camera, c.depth_scale};
    SM_ASSIGN_OR_RETURN(Run r, OpenRun(rig_dir / c.name, ro));
    runs.push_back(std::move(r));
  }
  std::vector<TimedPose> gt;
  if (fs::exists(rig_dir / "groundtruth.txt")) {
    SM_ASSIGN_OR_RETURN(gt, ReadTumTrajectory(rig_dir / "groundtruth.txt"));
  }
  fs::create_directories(out / "rgb");
  fs::create_directories(out / "depth");
  const double depth_scale = 1000;
  SM_RETURN_IF_ERROR(WriteIntrinsics(out / "intrinsics.txt", RunIntrinsics{rig.sphere, depth_scale}));
  std::ofstream rgb_list(out / "rgb.txt"), depth_list(out / "depth.txt");
  rgb_list << "# stitched from " << rig_dir.string() << "\n";
  depth_list << "# stitched from " << rig_dir.string() << "\n";
  std::vector<TimedPose> out_gt;
  int written = 0;
  const Run& first = runs[0];
  for (size_t i = 0; i < first.frames.size(); ++i) {
    const double stamp = first.frames[i].stamp;
    std::vector<ImageU8> rgbs(runs.size());
    std::vector<ImageF> depths(runs.size());
    std::vector<RigView> views(runs.size());
    bool complete = true;
    for (size_t k = 0; k < runs.size() && complete; ++k) {
      const RunFrame* f = nullptr;
      for (const RunFrame& g : runs[k].frames) {
        if (std::abs(g.stamp - stamp) < 0.02 && !g.depth.empty()) f = &g;
      }
      if (!f) {
        complete = false;
        break;
      }
      auto rgb = LoadRgb(f->rgb);
      auto depth = LoadDepth(f->depth, rig.cameras[k].depth_scale);
      if (!rgb.ok() || !depth.ok()) {
        complete = false;
        break;
      }
      rgbs[k] = std::move(*rgb);
      depths[k] = std::move(*depth);
      views[k] = {&rgbs[k], &depths[k]};
    }
    if (!complete) continue;  // a camera missed this frame: the sphere would have a hole
    SM_ASSIGN_OR_RETURN(Stitched s, StitchRig(rig.cameras, views, rig.sphere, o));
    char name[32];
    std::snprintf(name, sizeof(name), "%06d.png", written);
    SM_RETURN_IF_ERROR(SaveRgbPng(out / "rgb" / name, s.rgb));
    SM_RETURN_IF_ERROR(SaveDepthPng(out / "depth" / name, s.depth, depth_scale));
    rgb_list << std::fixed << stamp << " rgb/" << name << "\n";
    depth_list << std::fixed << stamp << " depth/" << name << "\n";
    for (const TimedPose& p : gt) {
      if (std::abs(p.stamp - stamp) < 0.02) {
        out_gt.push_back({stamp, p.pose});
        break;
      }
    }
    ++written;
    if (progress) progress("stitch", static_cast<int>(i + 1), static_cast<int>(first.frames.size()));
  }
  if (!out_gt.empty()) SM_RETURN_IF_ERROR(WriteTumTrajectory(out / "groundtruth.txt", out_gt));
  if (!rgb_list || !depth_list) return absl::UnavailableError("cannot write the lists in " + out.string());
  if (written == 0) return absl::InvalidArgumentError(rig_dir.string() + ": no frame has every camera's image and depth");
  return written;
}

}  // namespace spheremap::localizer
