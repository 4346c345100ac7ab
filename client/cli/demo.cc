// spheremap demo [--out DIR] [--json]
// The end-to-end demo on the built-in synthetic city: generates the city (a ~465 m loop mapped
// once, plus 40 m past the start), builds the map with the real builder (dense spherical odometry,
// MAD key spheres, loop closure, pose graph: no ground-truth poses), serves it with spheremapd's
// server library on loopback, and localises a pinhole RGB-D camera that drives another path (lane
// offset, an overtaking manoeuvre, other light, moving cars) through the server with streaming.
// Prints the figures, writes a picture of the map graph with the trajectories and synthesised
// views beside the real ones.

#include <CLI/CLI.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <optional>
#include <filesystem>

#include "core/image_io.h"
#include "cli_util.h"
#include "client/map_client.h"
#include "localizer/tracking/tracker.h"
#include "client/sphere_streamer.h"
#include "commands.h"
#include "bench_util.h"
#include "demo_city.h"
#include "pictures.h"
#include "localizer/eval.h"
#include "localizer/synth/runs.h"
#include "localizer/view_synthesis.h"
#include "server/map_server.h"

namespace spheremap::cli {
namespace {

namespace fs = std::filesystem;

}  // namespace

int RunDemo(int argc, char** argv) {
  CLI::App app{"The end-to-end demo on the synthetic city: synth -> build (real builder) -> spheremapd on loopback\n"
               "-> streaming localisation of a pinhole camera on another path -> figures and pictures."};
  app.name("spheremap demo");
  std::string out = "out/demo";
  double query_length = 200;
  bool no_ins_priors = false;
  bool full_levels = false;
  localizer::synth::SynthOptions so;
  CommonFlags flags;
  app.add_option("--out", out, "output directory (the world, the map, the trajectories, the pictures)")->capture_default_str();
  app.add_option("--query-length", query_length, "metres the localised camera drives")->capture_default_str();
  app.add_option("--blocks-x", so.world.route_blocks_x, "city blocks inside the loop along x (a smaller demo: 1)")
      ->capture_default_str();
  app.add_option("--blocks-y", so.world.route_blocks_y, "city blocks inside the loop along y")->capture_default_str();
  app.add_option("--block-pitch", so.world.block_pitch, "street spacing (m)")->capture_default_str();
  app.add_option("--sphere-width", so.mapping.width, "sphere width (height = width / 2)")->capture_default_str();
  app.add_flag("--no-ins-priors", no_ins_priors,
               "build the map without the mapping rig's INS roll/pitch priors (a simulated mid-grade unit: 0.04 deg "
               "RMS, bias and drift; docs/MAPPING.md)");
  app.add_option("--seed", so.world.seed, "the synthetic city's seed (figures tuned on one are reported on others)")
      ->capture_default_str();
  double stream_radius = 0;
  app.add_option("--stream-radius", stream_radius,
                 "metres around the predicted path the server streams spheres of (default: 15 lean, 30 full)")
      ->check(CLI::Range(1.0, 1000.0));
  double sphere_spacing = -1;
  double max_sphere_spacing = client::StreamerOptions().max_sphere_spacing;
  server::PlannerOptions planner;  // the in-process server's
  app.add_option("--max-sphere-spacing", max_sphere_spacing,
                 "metres the server may thin the stream to while the link is late (0 = never)")
      ->capture_default_str()->check(CLI::Range(0.0, 1000.0));
  AddPlannerFlags(app, &planner);
  app.add_option("--sphere-spacing", sphere_spacing,
                 "the lean stream's metres between streamed spheres (default: client::StreamerOptions')")
      ->check(CLI::Range(0.0, 1000.0));
  app.add_flag("--full-levels", full_levels,
               "stream and localise on the full level of each sphere (default: the lean stream, the salient sectors the "
               "camera sees)");
  AddCommonFlags(app, &flags, "print the figures as JSON on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  const auto t_start = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count(); };
  ProgressBar bar(!flags.quiet);
  auto progress = [&](const std::string& s, int d, int t) { bar.Update(s, d, t); };
  const fs::path dir = out;
  std::error_code ec;
  fs::remove_all(dir / "maps", ec);

  // 1-2. The synthetic city and its map, built by the real builder (demo_city.h).
  DemoCityOptions city;
  city.synth = so;
  city.query_length = query_length;
  city.ins_priors = !no_ins_priors;
  auto built = BuildDemoCity(city, dir, progress);
  if (!built.ok()) return Fail(built.status(), "demo: the city");
  nlohmann::json figures = std::move(*built);
  const fs::path map_path = dir / "maps" / "city.db";

  // 3. spheremapd on loopback.
  server::ServerOptions sopt;
  sopt.maps_dir = dir / "maps";
  sopt.listen = "127.0.0.1:0";
  sopt.planner = planner;
  auto srv = server::MapServer::Start(sopt);
  if (!srv.ok()) return Fail(srv.status(), "demo: server");
  const std::string address = "127.0.0.1:" + std::to_string((*srv)->port());
  spdlog::info("demo: spheremapd serving {} on {}", map_path.string(), address);

  // 4. Localise the query run through the server, streaming.
  auto query = localizer::OpenRun(dir / "world" / "query0");
  if (!query.ok()) return Fail(query.status(), "demo");
  client::ClientOptions co;
  co.address = address;
  co.map = "city";
  auto client = client::MapClient::Connect(co);
  if (!client.ok()) return Fail(client.status(), "demo: client");
  auto info = (*client)->GetMapInfo();
  if (!info.ok()) return Fail(info.status(), "demo: map info");
  client::StreamerOptions stream_options = full_levels ? client::FullLevelStreaming() : client::StreamerOptions();
  if (stream_radius > 0) stream_options.radius = stream_radius;
  if (sphere_spacing >= 0) stream_options.sphere_spacing = sphere_spacing;
  stream_options.max_sphere_spacing = max_sphere_spacing;
  stream_options.view_half_angle = client::ViewHalfAngleOf(query->intrinsics.camera);
  auto streamer = client::SphereStreamer::Start(**client, stream_options);
  if (!streamer.ok()) return Fail(streamer.status(), "demo: streamer");
  localizer::TrackerOptions lo;
  // The first pose from the ground truth: global relocalisation without a prior is issue 6's.
  nlohmann::json lost_at = nlohmann::json::array();  // the first frames not converged, and why
  auto loc = localizer::TrackRun(*query, **streamer, *query->frames[0].ground_truth, lo,
                                 [&](const localizer::TrackedFrame& f) {
                                   bar.Update("localize", static_cast<int>(f.index + 1), static_cast<int>(query->frames.size()));
                                   if (f.status != "converged" && lost_at.size() < 16) {
                                     lost_at.push_back({{"frame", f.index}, {"status", f.status}, {"rejected", f.rejected},
                                                        {"residual_mad", f.residual_mad}, {"spheres", f.spheres}});
                                   }
                                 });
  if (!loc.ok()) return Fail(loc.status(), "demo: localise");
  const client::StreamerCounters counters = (*streamer)->counters();
  streamer->reset();
  // 4b. The same drive with stereo VO as the motion prior and the map correcting it every 10
  // frames (issue 6's fusion), through a fresh streamer.
  std::optional<localizer::TrackSummary> fused;
  if (query->stereo_baseline > 0 && !query->frames[0].right.empty()) {
    auto fused_streamer = client::SphereStreamer::Start(**client, stream_options);
    if (!fused_streamer.ok()) return Fail(fused_streamer.status(), "demo: streamer");
    localizer::TrackerOptions fo;
    fo.vo = true;
    auto f = localizer::TrackRun(*query, **fused_streamer, *query->frames[0].ground_truth, fo,
                                 [&](const localizer::TrackedFrame& fr) {
                                   bar.Update("localize (VO + map)", static_cast<int>(fr.index + 1),
                                              static_cast<int>(query->frames.size()));
                                 });
    if (!f.ok()) return Fail(f.status(), "demo: localise with VO");
    fused = std::move(*f);
  }
  client->reset();
  (*srv)->Shutdown(std::chrono::milliseconds(2000));
  (*srv)->Wait();

  // 5. Figures.
  auto gt = localizer::GroundTruthFor(*query);
  if (!gt.ok()) return Fail(gt.status(), "demo");
  // ATE as the TUM benchmark defines it (after rigid alignment), and in the world frame as it is
  // (the map frame is the world frame through the surveyed origin).
  auto err = localizer::EvaluateTrajectory(*gt, loc->trajectory);
  if (!err.ok()) return Fail(err.status(), "demo: eval");
  localizer::EvalOptions world_frame;
  world_frame.align = false;
  auto werr = localizer::EvaluateTrajectory(*gt, loc->trajectory, world_frame);
  if (!werr.ok()) return Fail(werr.status(), "demo: eval");
  if (Status st = localizer::WriteTumTrajectory(dir / "localized.txt", loc->trajectory); !st.ok()) return Fail(st, "demo");
  const int frames = static_cast<int>(loc->trajectory.size());
  const int lost = frames - loc->converged;
  figures["map_bytes"] = static_cast<int64_t>(fs::file_size(map_path));
  figures["frames"] = frames;
  figures["lost_frames"] = lost;
  figures["lost_at_frames"] = lost_at;
  figures["ate_rmse_m"] = err->ate_m.rmse;
  figures["ate_max_m"] = err->ate_m.max;
  figures["ate_rot_rmse_deg"] = err->ate_rot_deg.rmse;
  figures["ate_world_rmse_m"] = werr->ate_m.rmse;
  figures["ate_world_rot_rmse_deg"] = werr->ate_rot_deg.rmse;
  figures["rpe_trans_rmse_m"] = err->rpe_trans_m.rmse;
  figures["rpe_rot_rmse_deg"] = err->rpe_rot_deg.rmse;
  figures["hz"] = frames / std::max(1e-9, loc->wall_s);
  figures["ms_per_frame"] = loc->total_ms / std::max(1, frames);
  // Where a frame's time goes (per frame; the first core registers, the second loads the next
  // frame and prepares it as the odometry reference, the streamer decodes spheres on either).
  figures["split_ms_per_frame"] = {{"register", loc->register_ms / std::max(1, frames)},
                                   {"wait", loc->wait_ms / std::max(1, frames)},
                                   {"sphere_wait", loc->sphere_wait_ms / std::max(1, frames)},
                                   {"odometry_prepare", loc->odometry_ms / std::max(1, frames)},
                                   {"load_next", loc->load_next_ms / std::max(1, frames)},
                                   {"sphere_decode", counters.decode_ms / std::max(1, frames)}};
  figures["bytes_streamed"] = counters.bytes_received;
  figures["spheres_streamed"] = counters.spheres_received;
  figures["salient_streamed"] = counters.salient_received;
  figures["level"] = full_levels ? "full" : "salient";
  double driven = 0;
  for (size_t i = 1; i < query->frames.size(); ++i) {
    if (query->frames[i].ground_truth && query->frames[i - 1].ground_truth) {
      driven += (query->frames[i].ground_truth->translation - query->frames[i - 1].ground_truth->translation).norm();
    }
  }
  figures["driven_m"] = driven;
  figures["bytes_per_m"] = driven > 0 ? counters.bytes_received / driven : 0.0;
  figures["stalls"] = counters.stalls;
  if (fused) {
    // As the map-only figures: after rigid alignment, and in the world frame as it is.
    auto fe = localizer::EvaluateTrajectory(*gt, fused->trajectory);
    auto fwe = localizer::EvaluateTrajectory(*gt, fused->trajectory, world_frame);
    if (!fe.ok() || !fwe.ok()) return Fail(!fe.ok() ? fe.status() : fwe.status(), "demo: eval");
    if (Status st = localizer::WriteTumTrajectory(dir / "localized_vo.txt", fused->trajectory); !st.ok()) {
      return Fail(st, "demo");
    }
    const int n = static_cast<int>(fused->trajectory.size());
    figures["fused_ate_rmse_m"] = fe->ate_m.rmse;
    figures["fused_ate_max_m"] = fe->ate_m.max;
    figures["fused_ate_rot_rmse_deg"] = fe->ate_rot_deg.rmse;
    figures["fused_ate_world_rmse_m"] = fwe->ate_m.rmse;
    figures["fused_corrections"] = fused->converged;
    figures["fused_lost_frames"] = fused->lost;
    figures["fused_hz"] = n / std::max(1e-9, fused->wall_s);
  }

  // 6. Pictures.
  {
    auto store = OpenExistingMap(map_path.string());
    if (!store.ok()) return Fail(store.status(), "demo");
    if (Status st = DrawMapPicture(**store, *gt, loc->trajectory, dir / "map.png"); !st.ok()) return Fail(st, "demo: map.png");
    double view_error = 0;
    if (Status st = DrawViews(**store, *query, loc->trajectory, dir / "views.png", &view_error); !st.ok()) {
      return Fail(st, "demo: views.png");
    }
    figures["synthesised_view_mean_abs_error"] = view_error;
  }
  figures["total_s"] = elapsed();
  figures["out"] = dir.string();
  if (flags.json) {
    PrintJson(figures);
  } else {
    std::printf("map:          %d spheres, %d edges (%d loop closures in the map; %d loops accepted while building, "
                "%d key spheres merged into older ones), %.1f MB\n",
                figures["spheres"].get<int>(), figures["edges"].get<int>(), figures["loop_closures"].get<int>(),
                figures["loops_accepted"].get<int>(), figures["redundant_merged"].get<int>(),
                figures["map_bytes"].get<int64_t>() / 1e6);
    std::printf("mapping:      drift %.3f%% of distance before loop closure, %.3f%% after\n",
                figures["drift_before_pct"].get<double>(), figures["drift_after_pct"].get<double>());
    std::printf("localisation: %d frames, %d lost, ATE %.3f m / %.3f deg (in the world frame, unaligned: %.3f m), "
                "RPE %.4f m / %.3f deg per frame\n",
                frames, lost, err->ate_m.rmse, err->ate_rot_deg.rmse, werr->ate_m.rmse, err->rpe_trans_m.rmse,
                err->rpe_rot_deg.rmse);
    std::printf("rate:         %.1f Hz end to end (%.0f ms per frame), localised on the %s level: %.1f MB streamed "
                "(%.1f KB per metre) in %lld spheres\n",
                figures["hz"].get<double>(), figures["ms_per_frame"].get<double>(), full_levels ? "full" : "salient",
                counters.bytes_received / 1e6, figures["bytes_per_m"].get<double>() / 1e3,
                static_cast<long long>(full_levels ? counters.spheres_received : counters.salient_received));
    if (fused) {
      std::printf("fusion:       stereo VO + a map correction every 10 frames: ATE %.3f m / %.3f deg (world frame: "
                  "%.3f m), %d corrections, %d lost, %.1f Hz\n",
                  figures["fused_ate_rmse_m"].get<double>(), figures["fused_ate_rot_rmse_deg"].get<double>(),
                  figures["fused_ate_world_rmse_m"].get<double>(), figures["fused_corrections"].get<int>(),
                  figures["fused_lost_frames"].get<int>(), figures["fused_hz"].get<double>());
    }
    std::printf("pictures:     %s (map graph and trajectories), %s (real | synthesised views)\n",
                (dir / "map.png").c_str(), (dir / "views.png").c_str());
    std::printf("total:        %.0f s\n", elapsed());
  }
  return 0;
}

}  // namespace spheremap::cli
