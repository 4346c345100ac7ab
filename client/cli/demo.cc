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
#include "localizer/eval.h"
#include "localizer/synth/runs.h"
#include "localizer/view_synthesis.h"
#include "server/map_server.h"

namespace spheremap::cli {
namespace {

namespace fs = std::filesystem;

// Top view of the map, for a person: a metre grid with labelled axes and a scale bar; graph edges
// (grey; loop-closure edges, as the map stores them, orange); spheres; the query's ground truth
// (thin, black) under its estimate, coloured by the estimate's position error (colour bar).
Status DrawMapPicture(mapstore::MapStore& store, const std::vector<localizer::TimedPose>& gt,
                      const std::vector<localizer::TimedPose>& est, const fs::path& out) {
  SM_ASSIGN_OR_RETURN(mapstore::Graph g, store.GraphInBox(Box3()));
  Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
  auto grow = [&](const Eigen::Vector3d& p) {
    lo = lo.cwiseMin(p.head<2>());
    hi = hi.cwiseMax(p.head<2>());
  };
  for (const auto& s : g.spheres) grow(s.pose.translation);
  for (const auto& p : gt) grow(p.pose.translation);
  for (const auto& p : est) grow(p.pose.translation);
  const double margin = 10, size = 1400;
  const int left = 70, bottom = 50, right = 140, top = 40;  // room for labels and the colour bar
  const double scale = size / std::max(hi.x() - lo.x() + 2 * margin, hi.y() - lo.y() + 2 * margin);
  const int w = static_cast<int>((hi.x() - lo.x() + 2 * margin) * scale), h = static_cast<int>((hi.y() - lo.y() + 2 * margin) * scale);
  const int W = left + w + right, H = top + h + bottom;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  auto px = [&](const Eigen::Vector3d& p) {
    return cv::Point(left + static_cast<int>((p.x() - lo.x() + margin) * scale),
                     top + h - static_cast<int>((p.y() - lo.y() + margin) * scale));
  };
  const cv::Scalar black(0, 0, 0), grid(225, 225, 225);
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  // Grid and axes: a step of 1, 2 or 5 x 10^k metres giving ~8 lines across.
  const double span = std::max(hi.x() - lo.x(), hi.y() - lo.y()) + 2 * margin;
  double step = std::pow(10.0, std::floor(std::log10(span / 8)));
  for (double m : {2.0, 5.0, 10.0}) {
    if (span / step > 10) step = std::pow(10.0, std::floor(std::log10(span / 8))) * m;
  }
  const double x0 = lo.x() - margin, y0 = lo.y() - margin;
  for (double x = std::ceil(x0 / step) * step; x <= x0 + w / scale; x += step) {
    const int u = px({x, 0, 0}).x;
    cv::line(img, {u, top}, {u, top + h}, grid, 1);
    cv::putText(img, std::to_string(static_cast<long long>(std::llround(x))), {u - 12, top + h + 18}, font, 0.45, black, 1, cv::LINE_AA);
  }
  for (double y = std::ceil(y0 / step) * step; y <= y0 + h / scale; y += step) {
    const int v = px({0, y, 0}).y;
    cv::line(img, {left, v}, {left + w, v}, grid, 1);
    cv::putText(img, std::to_string(static_cast<long long>(std::llround(y))), {8, v + 5}, font, 0.45, black, 1, cv::LINE_AA);
  }
  cv::rectangle(img, {left, top}, {left + w, top + h}, black, 1);
  cv::putText(img, "x (m, map frame)", {left + w / 2 - 60, top + h + 40}, font, 0.5, black, 1, cv::LINE_AA);
  cv::putText(img, "y (m)", {8, top - 10}, font, 0.5, black, 1, cv::LINE_AA);
  // Scale bar (one grid step) in the bottom-left corner of the plot.
  const int bar = static_cast<int>(step * scale);
  cv::line(img, {left + 15, top + h - 15}, {left + 15 + bar, top + h - 15}, black, 3);
  cv::putText(img, std::to_string(static_cast<long long>(std::llround(step))) + " m", {left + 20 + bar, top + h - 10}, font,
              0.5, black, 1, cv::LINE_AA);
  // Graph and spheres.
  std::map<SphereId, Eigen::Vector3d> where;
  for (const auto& s : g.spheres) where[s.id] = s.pose.translation;
  int loops = 0;
  for (const auto& e : g.edges) {
    if (!where.count(e.from) || !where.count(e.to)) continue;
    const bool loop = e.kind == EdgeKind::kLoopClosure;
    loops += loop;
    cv::line(img, px(where[e.from]), px(where[e.to]), loop ? cv::Scalar(0, 140, 255) : cv::Scalar(150, 150, 150), loop ? 2 : 1,
             cv::LINE_AA);
  }
  for (const auto& s : g.spheres) cv::circle(img, px(s.pose.translation), 3, cv::Scalar(90, 90, 90), -1, cv::LINE_AA);
  // Ground truth thin, the estimate over it coloured by its error (the ground truth at the nearest stamp).
  for (size_t i = 1; i < gt.size(); ++i) cv::line(img, px(gt[i - 1].pose.translation), px(gt[i].pose.translation), black, 1, cv::LINE_AA);
  auto error_at = [&](const localizer::TimedPose& p) {
    auto it = std::lower_bound(gt.begin(), gt.end(), p.stamp,
                               [](const localizer::TimedPose& a, double t) { return a.stamp < t; });
    if (it == gt.end() || (it != gt.begin() && std::abs((it - 1)->stamp - p.stamp) < std::abs(it->stamp - p.stamp))) --it;
    return it == gt.end() ? 0.0 : (it->pose.translation - p.pose.translation).norm();
  };
  std::vector<double> err(est.size());
  double max_err = 0;
  for (size_t i = 0; i < est.size(); ++i) max_err = std::max(max_err, err[i] = gt.empty() ? 0.0 : error_at(est[i]));
  const double top_err = std::max(max_err, 0.01);
  cv::Mat ramp(256, 1, CV_8UC1);
  for (int i = 0; i < 256; ++i) ramp.at<uint8_t>(i) = static_cast<uint8_t>(i);
  cv::Mat colours;
  cv::applyColorMap(ramp, colours, cv::COLORMAP_TURBO);
  auto colour_of = [&](double e) {
    const cv::Vec3b c = colours.at<cv::Vec3b>(std::clamp(static_cast<int>(255 * e / top_err), 0, 255));
    return cv::Scalar(c[0], c[1], c[2]);
  };
  for (size_t i = 1; i < est.size(); ++i) {
    cv::line(img, px(est[i - 1].pose.translation), px(est[i].pose.translation), colour_of(err[i]), 3, cv::LINE_AA);
  }
  // Colour bar of the estimate's error.
  const int cb_x = left + w + 30, cb_h = std::min(h, 300);
  for (int v = 0; v < cb_h; ++v) {
    cv::line(img, {cb_x, top + cb_h - v}, {cb_x + 20, top + cb_h - v}, colour_of(top_err * v / cb_h), 1);
  }
  cv::rectangle(img, {cb_x, top}, {cb_x + 20, top + cb_h}, black, 1);
  char label[160];
  std::snprintf(label, sizeof label, "%.1f cm", 100 * top_err);
  cv::putText(img, label, {cb_x + 25, top + 10}, font, 0.45, black, 1, cv::LINE_AA);
  cv::putText(img, "0", {cb_x + 25, top + cb_h}, font, 0.45, black, 1, cv::LINE_AA);
  cv::putText(img, "error", {cb_x - 5, top + cb_h + 20}, font, 0.45, black, 1, cv::LINE_AA);
  std::snprintf(label, sizeof label, "%zu spheres, %d loop-closure edges (orange), ground truth (black), estimate by error",
                g.spheres.size(), loops);
  cv::putText(img, label, {left, 25}, font, 0.55, black, 1, cv::LINE_AA);
  if (!cv::imwrite(out.string(), img)) return absl::UnavailableError("cannot write " + out.string());
  return absl::OkStatus();
}

// Real query images (top, labelled with their frame) and the views synthesised from the two
// nearest map spheres at the estimated poses (bottom, labelled with their mean grey difference).
Status DrawViews(mapstore::MapStore& store, const localizer::Run& query, const std::vector<localizer::TimedPose>& est,
                 const fs::path& out, double* mean_error) {
  std::vector<cv::Mat> columns;
  double err_sum = 0;
  int err_n = 0;
  for (double q : {0.15, 0.5, 0.85}) {
    const size_t i = std::min(est.size() - 1, static_cast<size_t>(q * est.size()));
    const SE3d T = SE3d::FromPose(est[i].pose);
    SM_ASSIGN_OR_RETURN(localizer::RenderedView v, localizer::RenderViewFromMap(store, query.intrinsics.camera, T));
    SM_ASSIGN_OR_RETURN(ImageU8 real, LoadRgb(query.frames[i].rgb));
    // Mean absolute difference where the view has content: this column's, and the total's.
    double sum = 0;
    int n = 0;
    for (size_t p = 0; p < v.depth.data.size(); ++p) {
      if (v.depth.data[p] <= 0) continue;
      for (int c = 0; c < 3; ++c) sum += std::abs(int(v.rgb.data[p * 3 + c]) - int(real.data[p * 3 + c]));
      n += 3;
    }
    err_sum += sum;
    err_n += n;
    const double err_here = n ? sum / n : 0.0;
    cv::Mat a(real.height, real.width, CV_8UC3, real.data.data()), b(v.rgb.height, v.rgb.width, CV_8UC3, v.rgb.data.data());
    cv::Mat col;
    cv::vconcat(a, b, col);
    cv::cvtColor(col, col, cv::COLOR_RGB2BGR);
    // Which row is which, and of which frame.
    char label[96];
    std::snprintf(label, sizeof label, "real, frame %zu", i);
    auto put = [&](const char* text, int y) {
      cv::putText(col, text, {8, y}, cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
      cv::putText(col, text, {8, y}, cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    };
    put(label, 22);
    std::snprintf(label, sizeof label, "synthesised at the estimate, |diff| %.1f", err_here);
    put(label, real.height + 22);
    columns.push_back(col.clone());
  }
  cv::Mat all;
  cv::hconcat(columns, all);
  *mean_error = err_n ? err_sum / err_n : 0;
  if (!cv::imwrite(out.string(), all)) return absl::UnavailableError("cannot write " + out.string());
  return absl::OkStatus();
}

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
  auto loc = localizer::TrackRun(*query, **streamer, *query->frames[0].ground_truth, lo,
                                 [&](const localizer::TrackedFrame& f) {
                                   bar.Update("localize", static_cast<int>(f.index + 1), static_cast<int>(query->frames.size()));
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
