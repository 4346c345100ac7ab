// spheremap build --input RUN_DIR --out MAP.db [--server ADDR --map NAME] [--json]
// The map builder: dense spherical (or key-frame) odometry, MAD key-sphere selection, loop
// closure and pose-graph optimisation, redundant spheres dropped (localizer/mapping/builder.h).

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <fstream>

#include "cli_util.h"
#include "server_flags.h"
#include "client/map_client.h"
#include "commands.h"
#include "localizer/mapping/builder.h"
#include "localizer/mapping/rig_stitch.h"

namespace spheremap::cli {

int RunBuild(int argc, char** argv) {
  CLI::App app{"Build a map from an RGB-D run (equirectangular spheres, a pinhole camera in the TUM layout, or a\n"
               "multi-camera rig directory with rig.txt, stitched onto spheres first):\n"
               "poses by dense visual odometry, key spheres by the MAD criterion, loops closed and the pose\n"
               "graph optimised. Ground truth in the run is used only to score the result.\n"
               "INPUT may be a run or a `spheremap synth` output directory (its mapping/ run is used)."};
  app.name("spheremap build");
  std::string priors_path, frames_out, input, out, name, image_codec = "zstd", depth_codec = "lossless", origin_str;
  localizer::BuildOptions o;
  double tile_size = 50;
  int max_frames = 0;
  bool overwrite = false, no_loops = false;
  CommonFlags flags;
  app.add_option("--input", input, "run directory (TUM layout) or synth output")->required();
  app.add_option("--out", out, "map database to create")->required();
  app.add_option("--name", name, "map name (default: the file stem)");
  app.add_option("--keysphere-mad", o.keysphere_mad,
                 "lambda of the MAD criterion: a new key sphere when the photometric MAD against the current one "
                 "exceeds it (intensity units; smaller = denser; 0 = 10 for spheres, 5 for pinhole key-frames)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--max-key-distance", o.max_key_distance, "a new key sphere at the latest after this distance (m, 0 = none)")
      ->capture_default_str();
  app.add_flag("--no-loops", no_loops, "no loop closure (odometry only)");
  app.add_option("--odometry-points", o.odometry.max_points, "salient points per level of the frame-to-key registration")
      ->capture_default_str();
  app.add_option("--odometry-iterations", o.odometry.iterations, "iterations per level (finest first) of the frame-to-key registration")
      ->capture_default_str();
  app.add_option("--redundant-distance", o.redundant_distance,
                 "drop a key sphere this close to an older one it closed a loop with (m, 0 keeps all)")
      ->capture_default_str();
  app.add_option("--origin", origin_str, "pose of the first sphere in the map frame 'tx ty tz qx qy qz qw' (a surveyed origin)");
  double tilt_sigma_deg = 0;
  app.add_option("--priors", priors_path,
                 "prior poses (GNSS / INS) as a TUM trajectory in the map frame; without --origin the map frame is "
                 "theirs (the first frame's prior: its attitude with --prior-tilt-sigma-deg, its position with "
                 "--prior-position-sigma), e.g. synth's mapping/ins.txt");
  std::string geodetic_origin, gnss_path;
  app.add_option("--geodetic-origin", geodetic_origin,
                 "WGS84 LAT,LON,HEIGHT of the map frame's origin (the map frame is then east-north-up there)");
  app.add_option("--gnss", gnss_path,
                 "GNSS position priors in WGS84, lines 'stamp lat_deg lon_deg height_m' (needs --geodetic-origin and "
                 "--prior-position-sigma)");
  app.add_option("--prior-position-sigma", o.prior_position_sigma, "use the priors' positions with this sigma (m, 0 = not)")
      ->capture_default_str();
  app.add_option("--prior-tilt-sigma-deg", tilt_sigma_deg, "use the priors' roll and pitch with this sigma (deg, 0 = not)")
      ->capture_default_str();
  app.add_option("--frames-out", frames_out, "one JSON line per frame: key, status, residual MAD, pose, error");
  app.add_option("--max-frames", max_frames, "use only the first N frames (0 = all)");
  app.add_option("--tile-size", tile_size, "tile size (m)")->capture_default_str();
  app.add_option("--levels", o.reference.levels, "pyramid levels")->capture_default_str();
  app.add_option("--image-codec", image_codec, "zstd | png | webp | jpeg | webp-lossy")->capture_default_str();
  app.add_option("--depth-codec", depth_codec, "lossless | inverse")->capture_default_str();
  ServerFlags sf;
  AddServerFlags(app, &sf, "also ingest the built map into this spheremapd (map name: --name or the file stem)");
  app.add_flag("--overwrite", overwrite, "replace an existing map file");
  AddCommonFlags(app, &flags, "print a JSON summary on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  o.close_loops = !no_loops;
  o.prior_tilt_sigma = tilt_sigma_deg * M_PI / 180;
  if (!priors_path.empty()) {
    auto p = localizer::ReadTumTrajectory(priors_path);
    if (!p.ok()) return Fail(p.status(), "build --priors");
    o.priors = std::move(*p);
  }
  std::optional<mapstore::Wgs84> geo_origin;
  if (!geodetic_origin.empty()) {
    auto g = ParseWgs84Arg(geodetic_origin, "--geodetic-origin");
    if (!g.ok()) return Fail(g.status(), "build");
    geo_origin = *g;
  }
  if (!gnss_path.empty()) {
    if (!geo_origin || !(o.prior_position_sigma > 0) || !priors_path.empty() || tilt_sigma_deg > 0) {
      return Fail(absl::InvalidArgumentError("--gnss needs --geodetic-origin and --prior-position-sigma (its fixes have no attitude: not with --priors or --prior-tilt-sigma-deg)"),
                  "build");
    }
    auto fixes = ReadGnssPriors(gnss_path, *geo_origin);
    if (!fixes.ok()) return Fail(fixes.status(), "build --gnss");
    o.priors = std::move(*fixes);
  }
  if (Status st = ApplyCodecNames(image_codec, depth_codec, &o.encode); !st.ok()) return Fail(st, "build");
  if (!origin_str.empty()) {
    auto p = ParsePoseArg(origin_str, "--origin");
    if (!p.ok()) return Fail(p.status(), "build");
    o.origin = *p;
  }
  std::filesystem::path run_dir = MappingRunDir(input);
  if (std::filesystem::exists(run_dir / "rig.txt")) {
    // A multi-camera rig: stitched onto spheres first (4.3), beside the map file.
    const std::filesystem::path stitched = out + ".stitched";
    std::error_code ec;
    std::filesystem::remove_all(stitched, ec);
    ProgressBar sbar(!flags.quiet);
    auto n = localizer::StitchRigRun(run_dir, stitched, {}, [&](const std::string& st, int d, int t) { sbar.Update(st, d, t); });
    if (!n.ok()) return Fail(n.status(), "build: stitching the rig");
    spdlog::info("build: stitched {} rig frames into {}", *n, stitched.string());
    run_dir = stitched;
  }
  auto run = localizer::OpenRun(run_dir);
  if (!run.ok()) return Fail(run.status(), "build");
  if (max_frames > 0 && static_cast<size_t>(max_frames) < run->frames.size()) run->frames.resize(max_frames);
  auto store = CreateOutputMap(out, overwrite, name, tile_size, "spheremap build", geo_origin);
  if (!store.ok()) return Fail(store.status(), "build");
  spdlog::info("build: {} frames from {}", run->frames.size(), run_dir.string());
  ProgressBar bar(!flags.quiet);
  auto s = localizer::BuildMap(*run, **store, o, [&](const std::string& st, int d, int t) { bar.Update(st, d, t); });
  if (!s.ok()) return Fail(s.status(), "build");
  if (!frames_out.empty()) {
    std::ofstream f(frames_out);
    for (const auto& r : s->frame_reports) {
      nlohmann::json fj = {{"index", r.index}, {"key", r.key}, {"status", r.status}, {"residual_mad", r.residual_mad},
                           {"inlier_ratio", r.inlier_ratio}, {"became_key", r.became_key},
                           {"t", {r.pose.translation.x(), r.pose.translation.y(), r.pose.translation.z()}}};
      if (r.error_m >= 0) fj["error_m"] = r.error_m;
      f << fj.dump() << "\n";
    }
    if (!f) return Fail(absl::UnavailableError("cannot write " + frames_out), "build --frames-out");
  }
  for (const auto& k : s->skipped) spdlog::warn("build: frame {} skipped: {}", k.index, k.reason);
  nlohmann::json j = {{"frames", s->frames},
                      {"tracked", s->tracked},
                      {"skipped", s->skipped.size()},
                      {"key_spheres", s->key_spheres},
                      {"spheres", s->spheres},
                      {"edges", s->edges},
                      {"loop_closures", s->loop_closures},
                      {"loop_closure_edges", s->loop_closure_edges},
                      {"loop_candidates_verified", s->loop_candidates_verified},
                      {"loops_rejected_by_graph", s->loops_rejected_by_graph},
                      {"redundant_dropped", s->redundant_dropped},
                      {"priors_used", s->priors_used},
                      {"path_length_m", s->path_length_m},
                      {"blob_bytes", s->bytes},
                      {"seconds", s->seconds},
                      {"ms_per_key_sphere", s->ms_per_key},
                      {"out", out}};
  if (s->has_ground_truth) {
    j["drift_pct"] = s->drift_after_pct;
    j["drift_before_pct"] = s->drift_before_pct;
    j["drift_after_pct"] = s->drift_after_pct;
    j["ate_rmse_m"] = s->ate_rmse_m;
    j["ate_before_rmse_m"] = s->ate_before_rmse_m;
  }
  if (!sf.server.empty()) {
    client::ClientOptions co;
    ApplyServerFlags(sf, &co);
    co.map = name.empty() ? std::filesystem::path(out).stem().string() : name;
    auto client = client::MapClient::Connect(co);
    if (!client.ok()) return Fail(client.status(), "build --server");
    client::IngestOptions io;
    io.progress = [&](int done, int total) { bar.Update("ingest", done, total); };
    auto report = (*client)->Ingest(**store, io);
    if (!report.ok()) return Fail(report.status(), "build: ingest into '" + co.map + "' at " + sf.server);
    j["ingested_revision"] = report->revision;
  }
  if (flags.json) {
    PrintJson(j);
  } else {
    std::printf("%d frames (%d tracked, %zu skipped) -> %d key spheres, %d written, %d edges (%d of them loop "
                "closures; %d loops accepted), %d merged as redundant, %.1f m, %.1f MB, %.1f s (%.0f ms per key sphere)\n",
                s->frames, s->tracked, s->skipped.size(), s->key_spheres, s->spheres, s->edges, s->loop_closure_edges,
                s->loop_closures, s->redundant_dropped, s->path_length_m, s->bytes / 1e6, s->seconds, s->ms_per_key);
    if (s->has_ground_truth) {
      std::printf("against ground truth: drift %.3f%% before loop closure, %.3f%% after; ATE %.4f m (before %.4f m)\n",
                  s->drift_before_pct, s->drift_after_pct, s->ate_rmse_m, s->ate_before_rmse_m);
    }
  }
  return 0;
}

}  // namespace spheremap::cli
