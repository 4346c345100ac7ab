#include "localizer/synth/runs.h"

#include <chrono>
#include <cmath>
#include <fstream>

#include "core/image_io.h"
#include "localizer/run_io.h"
#include "texture.h"

namespace spheremap::localizer::synth {
namespace fs = std::filesystem;
namespace {

constexpr double kOvertakeStart = 0.3;   // fraction of the query length where the manoeuvre starts
constexpr double kOvertakeRamp = 25.0;   // metres to change lane
constexpr double kOvertakeHold = 40.0;   // metres in the other lane

Status WriteList(const fs::path& path, const std::string& header, const std::vector<std::pair<double, std::string>>& rows) {
  std::ofstream out(path);
  if (!out) return absl::UnavailableError("cannot write " + path.string());
  out << "# " << header << "\n";
  char buf[64];
  for (const auto& [t, p] : rows) {
    std::snprintf(buf, sizeof(buf), "%.6f ", t);
    out << buf << p << "\n";
  }
  return out ? absl::OkStatus() : absl::UnavailableError("write failed: " + path.string());
}

std::string FrameName(int i, const char* ext) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06d%s", i, ext);
  return buf;
}

double QueryLength(const World& w, const QueryRunOptions& q) { return q.length > 0 ? q.length : w.route().loop_length(); }

}  // namespace

double QueryOffset(const QueryRunOptions& q, double s, double s_begin) {
  if (!q.overtake) return q.offset;
  const double a = s_begin;  // manoeuvre start (arc length)
  auto ramp = [](double u) { return 0.5 - 0.5 * std::cos(M_PI * std::clamp(u, 0.0, 1.0)); };
  double f = 0;
  if (s >= a && s < a + kOvertakeRamp) f = ramp((s - a) / kOvertakeRamp);
  else if (s >= a + kOvertakeRamp && s < a + kOvertakeRamp + kOvertakeHold) f = 1;
  else if (s >= a + kOvertakeRamp + kOvertakeHold && s < a + 2 * kOvertakeRamp + kOvertakeHold)
    f = 1 - ramp((s - a - kOvertakeRamp - kOvertakeHold) / kOvertakeRamp);
  return q.offset + f * (q.overtake_offset - q.offset);
}

Traffic QueryTraffic(const World& w, const QueryRunOptions& q, uint32_t seed) {
  Traffic t;
  Rng rng(seed);
  const double L = w.route().loop_length();
  const double len = QueryLength(w, q);
  if (q.overtake) {
    // A slower car in the query's lane that the query passes in the middle of the manoeuvre.
    const double s_a = q.start + kOvertakeStart * len;
    const double s_mid = s_a + kOvertakeRamp + kOvertakeHold / 2;
    const double v_car = 0.5 * q.speed;
    const double t_mid = (s_mid - q.start) / q.speed;
    t.cars.push_back({s_mid - v_car * t_mid, v_car, q.offset, {0.15f, 0.25f, 0.6f}});
  }
  if (!q.traffic) return t;
  for (double s = rng.Uniform(0, 30); s < L; s += rng.Uniform(35, 70)) {
    const Eigen::Vector3f colour(float(rng.Uniform(0.1, 0.9)), float(rng.Uniform(0.1, 0.9)), float(rng.Uniform(0.1, 0.9)));
    t.cars.push_back({s, -rng.Uniform(7, 11), -3.5, colour});
  }
  for (double s = rng.Uniform(0, 20); s < L; s += rng.Uniform(20, 45)) {
    Pedestrian p;
    const double side = rng.Uniform() < 0.5 ? 8.5 : -8.5 - 1.0;
    p.a = w.route().AtOffset(s, side);
    p.b = w.route().AtOffset(s + rng.Uniform(6, 12), side);
    p.speed = rng.Uniform(0.9, 1.6);
    p.phase = rng.Uniform(0, 10);
    p.colour = Eigen::Vector3f(float(rng.Uniform(0.1, 0.8)), float(rng.Uniform(0.1, 0.8)), float(rng.Uniform(0.1, 0.8)));
    t.pedestrians.push_back(p);
  }
  return t;
}

Result<SynthSummary> WriteSynthRuns(const SynthOptions& o, const fs::path& out, const localizer::Progress& progress) {
  const auto start = std::chrono::steady_clock::now();
  if (!(o.mapping.spacing > 0) || o.mapping.width <= 0 || o.mapping.height <= 0 || o.query_runs < 0 ||
      !(o.query.fps > 0) || !(o.query.speed > 0) || !o.query.camera.IsValid()) {
    return absl::InvalidArgumentError("synth: invalid options (spacing, sizes, fps and speed must be positive)");
  }
  if (o.world.route_blocks_x < 1 || o.world.route_blocks_y < 1 || !(o.world.block_pitch > 2 * o.world.street_width)) {
    return absl::InvalidArgumentError("synth: the route needs >= 1x1 blocks and a block pitch > 2 street widths");
  }
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) return absl::UnavailableError("cannot create " + out.string() + ": " + ec.message());
  const auto world = World::Generate(o.world);
  SynthSummary summary;
  summary.route_length_m = world->route().loop_length();

  {
    std::ofstream info(out / "synth.txt");
    info << "# spheremap synthetic world\nseed " << o.world.seed << "\nroute_blocks " << o.world.route_blocks_x << ' '
         << o.world.route_blocks_y << "\nblock_pitch " << o.world.block_pitch << "\nroute_length_m "
         << summary.route_length_m << "\nsphere_size " << o.mapping.width << ' ' << o.mapping.height
         << "\nsphere_spacing " << o.mapping.spacing << "\nquery_runs " << o.query_runs << "\n";
  }

  // Mapping run.
  {
    const fs::path dir = out / "mapping";
    fs::create_directories(dir / "rgb");
    fs::create_directories(dir / "depth");
    const CameraModel cam = CameraModel::Equirectangular(o.mapping.width, o.mapping.height);
    const double total = o.mapping.length > 0 ? std::min(o.mapping.length, summary.route_length_m + o.mapping.overlap)
                                              : summary.route_length_m + o.mapping.overlap;
    const int n = static_cast<int>(std::floor(total / o.mapping.spacing)) + 1;
    Traffic traffic;
    if (o.mapping.traffic) {
      QueryRunOptions q;
      q.overtake = false;
      traffic = QueryTraffic(*world, q, o.world.seed + 17);
    }
    std::vector<std::pair<double, std::string>> rgb, depth;
    std::vector<TimedPose> gt;
    for (int i = 0; i < n; ++i) {
      const double s = i * o.mapping.spacing;
      const double t = s / o.mapping.speed;
      const Pose pose = world->VehiclePose(s, o.mapping.offset, o.mapping.height_m);
      RenderOptions ro;
      ro.lighting = o.mapping.lighting;
      ro.traffic = o.mapping.traffic ? &traffic : nullptr;
      ro.time = t;
      ro.intensity_noise_sigma = o.mapping.intensity_noise_sigma;
      ro.noise_seed = o.world.seed * 100000u + i;
      ro.threads = o.threads;
      const Rendered r = world->Render(pose, cam, ro);
      const std::string rn = "rgb/" + FrameName(i, ".png"), dn = "depth/" + FrameName(i, ".png");
      SM_RETURN_IF_ERROR(SaveRgbPng(dir / rn, r.rgb));
      SM_RETURN_IF_ERROR(SaveDepthPng(dir / dn, r.depth, o.mapping.depth_scale));
      rgb.emplace_back(t, rn);
      depth.emplace_back(t, dn);
      gt.push_back({t, pose});
      if (progress) progress("mapping", i + 1, n);
    }
    SM_RETURN_IF_ERROR(WriteList(dir / "rgb.txt", "timestamp filename", rgb));
    SM_RETURN_IF_ERROR(WriteList(dir / "depth.txt", "timestamp filename (16-bit PNG, range = value / depth_scale)", depth));
    SM_RETURN_IF_ERROR(WriteTumTrajectory(dir / "groundtruth.txt", gt));
    // What the rig's GNSS-aided INS reported (the builder's priors: `build --priors`).
    SM_ASSIGN_OR_RETURN(const std::vector<TimedPose> ins, SimulateIns(gt, o.ins));
    SM_RETURN_IF_ERROR(WriteTumTrajectory(dir / "ins.txt", ins));
    SM_RETURN_IF_ERROR(WriteIntrinsics(dir / "intrinsics.txt", {cam, o.mapping.depth_scale}));
    summary.spheres = n;
  }

  // Query runs.
  for (int k = 0; k < o.query_runs; ++k) {
    QueryRunOptions q = o.query;
    q.start += 17.0 * k;
    q.lighting.sun_azimuth_deg += 25.0 * k;
    q.lighting.cloud_offset += Eigen::Vector2d(31.0 * k, 11.0 * k);
    const fs::path dir = out / ("query" + std::to_string(k));
    fs::create_directories(dir / "rgb");
    fs::create_directories(dir / "depth");
    if (q.stereo_baseline > 0) fs::create_directories(dir / "right");
    const Traffic traffic = QueryTraffic(*world, q, o.world.seed * 31u + k);
    const double len = QueryLength(*world, q);
    const double s_overtake = q.start + kOvertakeStart * len;
    const int n = static_cast<int>(std::floor(len / q.speed * q.fps)) + 1;
    std::vector<std::pair<double, std::string>> rgb, depth, right;
    std::vector<TimedPose> gt;
    for (int i = 0; i < n; ++i) {
      const double t = i / q.fps;
      const double s = q.start + q.speed * t;
      const double off = QueryOffset(q, s, s_overtake);
      // Heading follows the path's tangent, including the lane change.
      const Eigen::Vector2d p0 = world->route().AtOffset(s - 0.5, QueryOffset(q, s - 0.5, s_overtake));
      const Eigen::Vector2d p1 = world->route().AtOffset(s + 0.5, QueryOffset(q, s + 0.5, s_overtake));
      const Eigen::Vector2d p = world->route().AtOffset(s, off);
      const Pose pose = World::CameraPose({p.x(), p.y(), q.height_m}, std::atan2(p1.y() - p0.y(), p1.x() - p0.x()));
      RenderOptions ro;
      ro.lighting = q.lighting;
      ro.traffic = &traffic;
      ro.time = t;
      ro.intensity_noise_sigma = q.intensity_noise_sigma;
      ro.inverse_depth_noise_sigma = q.inverse_depth_noise_sigma;
      ro.noise_seed = o.world.seed * 7000000u + k * 100000u + i;
      ro.threads = o.threads;
      const Rendered r = world->Render(pose, q.camera, ro);
      const std::string rn = "rgb/" + FrameName(i, ".png"), dn = "depth/" + FrameName(i, ".png");
      SM_RETURN_IF_ERROR(SaveRgbPng(dir / rn, r.rgb));
      SM_RETURN_IF_ERROR(SaveDepthPng(dir / dn, r.depth, q.depth_scale));
      rgb.emplace_back(t, rn);
      depth.emplace_back(t, dn);
      if (q.stereo_baseline > 0) {
        Pose right_pose = pose;
        right_pose.translation += pose.rotation * Eigen::Vector3d(q.stereo_baseline, 0, 0);
        ro.noise_seed += 50000u;
        const Rendered rr = world->Render(right_pose, q.camera, ro);
        const std::string name = "right/" + FrameName(i, ".png");
        SM_RETURN_IF_ERROR(SaveRgbPng(dir / name, rr.rgb));
        right.emplace_back(t, name);
      }
      gt.push_back({t, pose});
      if (progress) progress("query" + std::to_string(k), i + 1, n);
    }
    SM_RETURN_IF_ERROR(WriteList(dir / "rgb.txt", "timestamp filename", rgb));
    SM_RETURN_IF_ERROR(WriteList(dir / "depth.txt", "timestamp filename (16-bit PNG, z-depth = value / depth_scale)", depth));
    if (!right.empty()) {
      SM_RETURN_IF_ERROR(WriteList(dir / "right.txt", "timestamp filename (right camera of the stereo pair)", right));
      std::ofstream st(dir / "stereo.txt");
      st << "# right camera = left camera translated by +baseline along its x axis (metres)\nbaseline "
         << q.stereo_baseline << "\n";
    }
    SM_RETURN_IF_ERROR(WriteTumTrajectory(dir / "groundtruth.txt", gt));
    SM_RETURN_IF_ERROR(WriteIntrinsics(dir / "intrinsics.txt", {q.camera, q.depth_scale}));
    summary.query_frames += n;
  }
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace spheremap::localizer::synth
