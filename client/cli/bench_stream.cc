// spheremap bench-stream [--out DIR] [--reuse] [--json]
// Remote localisation over a cellular link (issue 23): the demo's city and query drive, driven in
// real time at each speed through each shaped link (support/link_proxy.h: rate, one-way delay,
// loss), streaming the full levels (the old path) and the lean stream (salient sectors) side by
// side in one run; then the lean drive again with a warm disk cache. Prints bytes per metre, ATE,
// stalls, lost and late frames per case, the time to the first fix from a cold start, and the
// repeat drive's bytes; also both levels over plain loopback without pacing (the rate the demo
// reports) as the reference.

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <chrono>
#include <filesystem>
#include <optional>

#include "bench_util.h"
#include "cli_util.h"
#include "client/disk_cache.h"
#include "client/map_client.h"
#include "client/sphere_streamer.h"
#include "commands.h"
#include "demo_city.h"
#include "localizer/eval.h"
#include "localizer/run_io.h"
#include "localizer/tracking/tracker.h"
#include "server/map_server.h"
#include "support/link_proxy.h"

namespace spheremap::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

struct Link {
  std::string name;  // "10mbit-80ms"
  double rate_bps = 0, rtt_s = 0, loss = 0;
};

struct DriveSpec {
  bool lean = true;
  client::StreamerOptions lean_stream;  // the lean stream's knobs (the flags); the full one's are FullLevelStreaming()
  int window_kib = 256;                 // the lean stream's receive window (0 = gRPC's)
  double view_margin_rad = 5 * M_PI / 180;  // the lean stream's view margin (ViewHalfAngleOf)
  double speed = 0;               // m/s; 0 = unpaced (as fast as it tracks)
  std::optional<Link> link;       // none = plain loopback
  std::shared_ptr<client::DiskCache> disk_cache;
};

// The query run re-stamped so that it drives at `speed` m/s along its ground truth.
localizer::Run AtSpeed(const localizer::Run& run, double speed) {
  localizer::Run r = run;
  double s = 0;
  for (size_t i = 0; i < r.frames.size(); ++i) {
    if (i > 0) s += (run.frames[i].ground_truth->translation - run.frames[i - 1].ground_truth->translation).norm();
    r.frames[i].stamp = run.frames[0].stamp + s / speed;
  }
  return r;
}

double Driven(const localizer::Run& run) {
  double d = 0;
  for (size_t i = 1; i < run.frames.size(); ++i) {
    d += (run.frames[i].ground_truth->translation - run.frames[i - 1].ground_truth->translation).norm();
  }
  return d;
}

Result<nlohmann::json> Drive(const localizer::Run& query, int server_port, const DriveSpec& spec) {
  const localizer::Run run = spec.speed > 0 ? AtSpeed(query, spec.speed) : query;
  std::unique_ptr<support::LinkProxy> proxy;
  int port = server_port;
  if (spec.link) {
    support::LinkProfile p;
    p.rate_bps = spec.link->rate_bps;
    p.delay_s = spec.link->rtt_s / 2;
    p.loss = spec.link->loss;
    SM_ASSIGN_OR_RETURN(proxy, support::LinkProxy::Start("127.0.0.1", server_port, p));
    port = proxy->port();
  }
  const auto t0 = Clock::now();
  client::ClientOptions co;
  co.address = "127.0.0.1:" + std::to_string(port);
  co.map = "city";
  if (spec.lean) co.receive_window_bytes = spec.window_kib * 1024;
  SM_ASSIGN_OR_RETURN(auto client, client::MapClient::Connect(co));
  // The full stream as it was (every sphere within 30 m); the lean one with the knobs asked for.
  client::StreamerOptions so = spec.lean ? spec.lean_stream : client::FullLevelStreaming();
  so.view_half_angle = client::ViewHalfAngleOf(run.intrinsics.camera, spec.view_margin_rad);
  so.disk_cache = spec.disk_cache;
  SM_ASSIGN_OR_RETURN(auto streamer, client::SphereStreamer::Start(*client, so));
  localizer::TrackerOptions to;
  to.realtime = spec.speed > 0;
  to.wait_s = 60;
  double first_fix_s = -1;
  std::vector<int> lost_at;  // the first frames not converged (where a drive lost the track)
  int index = 0;
  SM_ASSIGN_OR_RETURN(localizer::TrackSummary sum,
                      localizer::TrackRun(run, *streamer, *run.frames[0].ground_truth, to, [&](const localizer::TrackedFrame& f) {
                        if (first_fix_s < 0 && f.status == "converged") {
                          first_fix_s = std::chrono::duration<double>(Clock::now() - t0).count();
                        }
                        if (f.status != "converged" && lost_at.size() < 16) lost_at.push_back(index);
                        ++index;
                      }));
  const client::StreamerCounters c = streamer->counters();
  SM_RETURN_IF_ERROR(streamer->status());
  streamer.reset();
  client.reset();
  // The ground truth at the run's own stamps (re-stamped for the speed; the run's groundtruth.txt
  // has the original ones).
  std::vector<localizer::TimedPose> gt;
  for (const auto& f : run.frames) gt.push_back({f.stamp, *f.ground_truth});
  SM_ASSIGN_OR_RETURN(localizer::TrajectoryErrors err, localizer::EvaluateTrajectory(gt, sum.trajectory));
  const int frames = static_cast<int>(sum.trajectory.size());
  const double driven = Driven(run);
  // What crossed the link (gRPC and HTTP/2 framing included) when there is one; else the
  // messages' bytes as the streamer counted them.
  const int64_t bytes = proxy ? proxy->counters().bytes_down : c.bytes_received;
  nlohmann::json j = {{"level", spec.lean ? "salient" : "full"},
                      {"speed_mps", spec.speed},
                      {"link", spec.link ? spec.link->name : "loopback"},
                      {"disk_cache", spec.disk_cache != nullptr},
                      {"frames", frames},
                      {"driven_m", driven},
                      {"bytes", bytes},
                      {"bytes_per_m", bytes / std::max(1e-9, driven)},
                      {"stream_message_bytes", c.bytes_received},
                      {"ate_rmse_m", err.ate_m.rmse},
                      {"ate_max_m", err.ate_m.max},
                      {"lost_frames", frames - sum.converged},
                      {"stalls", c.stalls},
                      {"late_frames", sum.late_frames},
                      {"max_lag_s", sum.max_lag_s},
                      {"hz_processing", 1000.0 * frames / std::max(1e-9, sum.total_ms)},
                      {"hz_wall", frames / std::max(1e-9, sum.wall_s)},
                      {"time_to_first_fix_s", first_fix_s},
                      {"spheres_received", spec.lean ? c.salient_received : c.spheres_received},
                      {"sector_adds", c.sector_adds},
                      {"sector_add_bytes", c.sector_add_bytes},
                      {"thinned_pushes", c.thinned_pushes},
                      {"max_plan_spacing_m", c.max_plan_spacing},
                      {"disk_loads", c.disk_loads},
                      {"disk_load_errors", c.disk_load_errors},
                      {"lost_at_frames", lost_at}};
  if (proxy) j["segments_lost"] = proxy->counters().segments_lost;
  spdlog::info("{} {} m/s over {}: {:.1f} KB/m, ATE {:.3f} m, {} lost, {} stalls, {} late, first fix {:.2f} s",
               j["level"].get<std::string>(), spec.speed, j["link"].get<std::string>(), j["bytes_per_m"].get<double>() / 1e3,
               err.ate_m.rmse, frames - sum.converged, c.stalls, sum.late_frames, first_fix_s);
  return j;
}

double Max(const std::vector<nlohmann::json>& cases, const char* key) {
  double m = 0;
  for (const auto& c : cases) m = std::max(m, c[key].get<double>());
  return m;
}

}  // namespace

int RunBenchStream(int argc, char** argv) {
  CLI::App app{"Remote localisation over shaped links: the demo's drive in real time at each speed through each link,\n"
               "full levels and the lean stream side by side, the cold start and the repeat drive with a warm disk cache."};
  app.name("spheremap bench-stream");
  std::string out = "out/bench-stream";
  bool reuse = false;
  DemoCityOptions city;
  std::vector<double> speeds = {10, 20};
  std::vector<std::string> links = {"10:80", "3:150"};
  double loss = 0;
  bool reference_only = false;
  double view_margin_deg = 5;
  server::ServerOptions sopt;  // the in-process server; its planner takes the flags
  DriveSpec base;  // the lean stream's knobs, for every drive: the client's defaults unless flagged
  base.window_kib = client::ClientOptions().receive_window_bytes / 1024;
  client::StreamerOptions& lean = base.lean_stream;
  CommonFlags flags;
  app.add_option("--out", out, "output directory (the city, its map, the disk cache)")->capture_default_str();
  app.add_flag("--reuse", reuse, "reuse the city and map in --out when they are there (else they are built)");
  app.add_option("--seed", city.synth.world.seed, "the synthetic city's seed")->capture_default_str();
  app.add_option("--blocks-x", city.synth.world.route_blocks_x, "city blocks inside the loop along x")->capture_default_str();
  app.add_option("--blocks-y", city.synth.world.route_blocks_y, "city blocks inside the loop along y")->capture_default_str();
  app.add_option("--sphere-width", city.synth.mapping.width, "sphere width (height = width / 2)")->capture_default_str();
  app.add_option("--query-length", city.query_length, "metres the query drives")->capture_default_str();
  app.add_option("--salient-density", city.salient_density,
                 "the map's salient points per sector, x salient_points / sectors (0 = the builder's default)")
      ->capture_default_str()->check(CLI::Range(0.0, 8.0));
  app.add_option("--speeds", speeds, "speeds driven (m/s)")->capture_default_str()->check(CLI::Range(0.5, 60.0));
  app.add_option("--links", links, "links as MBIT_PER_S:RTT_MS")->capture_default_str();
  app.add_option("--loss", loss, "segment loss probability of every link")->capture_default_str()->check(CLI::Range(0.0, 0.5));
  app.add_option("--sphere-spacing", lean.sphere_spacing, "the lean stream's metres between streamed spheres")
      ->capture_default_str()->check(CLI::Range(0.0, 1000.0));
  AddPlannerFlags(app, &sopt.planner);
  app.add_option("--max-sphere-spacing", lean.max_sphere_spacing,
                 "the lean stream's most metres between spheres while the link is late (0 = never thinned)")
      ->capture_default_str()->check(CLI::Range(0.0, 1000.0));
  app.add_option("--nearest-spheres", lean.nearest_spheres, "the lean stream's spheres nearest the path (0 = all within the radius)")
      ->capture_default_str()->check(CLI::Range(0, 16));
  app.add_option("--horizon-s", lean.horizon_s, "the lean stream's seconds of predicted path")
      ->capture_default_str()->check(CLI::Range(0.1, 60.0));
  app.add_option("--receive-window-kib", base.window_kib, "the lean stream's HTTP/2 receive window (0 = gRPC's default)")
      ->capture_default_str()->check(CLI::Range(0, 1 << 20));
  app.add_option("--salient-tiers", lean.salient_tiers, "the lean stream's salient tiers (0 = all)")
      ->capture_default_str()->check(CLI::Range(0, 4));
  app.add_option("--stream-radius", lean.radius, "the lean stream's metres around the predicted path")
      ->capture_default_str()->check(CLI::Range(1.0, 1000.0));
  app.add_option("--view-margin-deg", view_margin_deg, "the lean stream's margin around the camera's field of view")
      ->capture_default_str()->check(CLI::Range(0.0, 90.0));
  app.add_flag("--reference-only", reference_only, "only the two loopback drives (for a quick look)");
  AddCommonFlags(app, &flags, "print the figures as JSON on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags, /*json_quiets=*/false);
  std::vector<Link> parsed;
  for (const std::string& l : links) {
    Link k;
    const size_t colon = l.find(':');
    try {
      if (colon == std::string::npos) throw std::invalid_argument(l);
      k.rate_bps = std::stod(l.substr(0, colon)) * 1e6;
      k.rtt_s = std::stod(l.substr(colon + 1)) / 1e3;
    } catch (const std::exception&) {
      return Fail(absl::InvalidArgumentError("--links: '" + l + "' is not MBIT_PER_S:RTT_MS"), "bench-stream");
    }
    if (!(k.rate_bps > 0) || !(k.rtt_s >= 0) || k.rtt_s > 5) {
      return Fail(absl::InvalidArgumentError("--links: '" + l + "': a positive rate and an RTT up to 5000 ms"),
                  "bench-stream");
    }
    k.loss = loss;
    k.name = l.substr(0, colon) + "mbit-" + l.substr(colon + 1) + "ms";
    parsed.push_back(k);
  }
  if (parsed.empty() || speeds.empty()) return Fail(absl::InvalidArgumentError("no link or no speed"), "bench-stream");

  ProgressBar bar(!flags.quiet);
  const fs::path dir = out;
  const fs::path map_path = dir / "maps" / "city.db";
  nlohmann::json figures;
  if (!(reuse && fs::exists(map_path) && fs::exists(dir / "world" / "query0"))) {
    std::error_code ec;
    fs::remove_all(dir / "maps", ec);
    auto built = BuildDemoCity(city, dir, [&](const std::string& s, int d, int t) { bar.Update(s, d, t); });
    if (!built.ok()) return Fail(built.status(), "bench-stream: the city");
    figures["map"] = *built;
  }
  auto query = localizer::OpenRun(dir / "world" / "query0");
  if (!query.ok()) return Fail(query.status(), "bench-stream");
  for (const auto& f : query->frames) {
    if (!f.ground_truth) return Fail(absl::InvalidArgumentError("the query run lacks ground truth"), "bench-stream");
  }
  sopt.maps_dir = dir / "maps";
  sopt.listen = "127.0.0.1:0";
  auto srv = server::MapServer::Start(sopt);
  if (!srv.ok()) return Fail(srv.status(), "bench-stream: server");
  const int port = (*srv)->port();

  // The reference: both levels over loopback, unpaced (the demo's rate and the full level's ATE
  // when it gets every byte it asks for).
  base.view_margin_rad = view_margin_deg * M_PI / 180;
  nlohmann::json reference = nlohmann::json::array();
  for (bool lean : {false, true}) {
    DriveSpec d = base;
    d.lean = lean;
    auto r = Drive(*query, port, d);
    if (!r.ok()) return Fail(r.status(), "bench-stream: loopback drive");
    reference.push_back(*r);
  }
  if (reference_only) {
    (*srv)->Shutdown(std::chrono::milliseconds(2000));
    (*srv)->Wait();
    figures["reference_loopback"] = reference;
    PrintJson(figures);
    return 0;
  }
  // The shaped cases; the first lean one starts with an empty disk cache (the cold start).
  const fs::path cache_path = dir / "cache" / "spheres.db";
  fs::remove_all(cache_path.parent_path());
  auto cache = client::DiskCache::Open({cache_path});
  if (!cache.ok()) return Fail(cache.status(), "bench-stream: disk cache");
  std::vector<nlohmann::json> full_cases, lean_cases;
  std::optional<nlohmann::json> cold;
  for (const Link& link : parsed) {
    for (double speed : speeds) {
      for (bool lean : {false, true}) {
        DriveSpec d = base;
        d.lean = lean;
        d.speed = speed;
        d.link = link;
        if (lean && !cold) d.disk_cache = *cache;
        auto r = Drive(*query, port, d);
        if (!r.ok()) return Fail(r.status(), "bench-stream: drive");
        if (lean && !cold) cold = *r;
        (lean ? lean_cases : full_cases).push_back(*r);
      }
    }
  }
  // The repeat drive: the cold case again, with the disk cache it filled.
  DriveSpec again = base;
  again.speed = speeds.front();
  again.link = parsed.front();
  again.disk_cache = *cache;
  auto warm = Drive(*query, port, again);
  if (!warm.ok()) return Fail(warm.status(), "bench-stream: repeat drive");
  (*srv)->Shutdown(std::chrono::milliseconds(2000));
  (*srv)->Wait();

  const nlohmann::json& ref_full = reference[0];
  const nlohmann::json& ref_lean = reference[1];
  figures["reference_loopback"] = reference;
  figures["cases"] = full_cases;
  for (const auto& c : lean_cases) figures["cases"].push_back(c);
  figures["repeat_drive"] = *warm;
  // The headline keys (issue 23): the full level as it costs when it gets every byte; the lean
  // stream's worst case over the links and speeds.
  figures["bytes_per_m_full"] = ref_full["bytes_per_m"];
  figures["bytes_per_m_full_shaped_max"] = Max(full_cases, "bytes_per_m");
  figures["bytes_per_m_lean"] = Max(lean_cases, "bytes_per_m");
  figures["ate_rmse_m_full"] = ref_full["ate_rmse_m"];
  figures["ate_rmse_m_full_shaped_max"] = Max(full_cases, "ate_rmse_m");
  figures["ate_rmse_m_lean"] = Max(lean_cases, "ate_rmse_m");
  figures["hz_full"] = ref_full["hz_wall"];  // today's demo rate, this run
  figures["hz_lean"] = ref_lean["hz_wall"];
  figures["stalls_lean"] = Max(lean_cases, "stalls");
  figures["lost_frames_lean"] = Max(lean_cases, "lost_frames");
  figures["late_frames_lean"] = Max(lean_cases, "late_frames");
  figures["stalls_full_shaped_max"] = Max(full_cases, "stalls");
  figures["lost_frames_full_shaped_max"] = Max(full_cases, "lost_frames");
  figures["time_to_first_fix_s"] = (*cold)["time_to_first_fix_s"];
  figures["repeat_drive_bytes_ratio"] =
      warm->at("bytes").get<double>() / std::max(1.0, cold->at("bytes").get<double>());
  figures["sphere_width"] = city.synth.mapping.width;
  figures["sphere_spacing"] = lean.sphere_spacing;
  figures["max_sphere_spacing"] = lean.max_sphere_spacing;
  figures["sector_lead_s"] = sopt.planner.sector_lead_s;
  figures["sector_add_slack_deg"] = sopt.planner.sector_add_slack_deg;
  figures["late_grace_s"] = sopt.planner.late_grace_s;
  figures["nearest_spheres"] = lean.nearest_spheres;
  figures["salient_tiers"] = lean.salient_tiers;
  figures["horizon_s"] = lean.horizon_s;
  figures["receive_window_kib"] = base.window_kib;
  figures["stream_radius"] = lean.radius;
  figures["view_margin_deg"] = view_margin_deg;
  if (flags.json) {
    PrintJson(figures);
    return 0;
  }
  std::printf("%-8s %6s %-16s %10s %9s %6s %7s %6s %8s\n", "level", "m/s", "link", "KB/m", "ATE m", "lost", "stalls",
              "late", "Hz proc");
  auto row = [](const nlohmann::json& c) {
    std::printf("%-8s %6.0f %-16s %10.1f %9.3f %6d %7lld %6d %8.1f\n", c["level"].get<std::string>().c_str(),
                c["speed_mps"].get<double>(), c["link"].get<std::string>().c_str(), c["bytes_per_m"].get<double>() / 1e3,
                c["ate_rmse_m"].get<double>(), c["lost_frames"].get<int>(),
                static_cast<long long>(c["stalls"].get<int64_t>()), c["late_frames"].get<int>(),
                c["hz_processing"].get<double>());
  };
  for (const auto& c : reference) row(c);
  for (const auto& c : figures["cases"]) row(c);
  row(*warm);
  std::printf("bytes per metre: lean %.1f KB (worst case) vs full %.1f KB (%.3fx); ATE lean %.3f m vs full %.3f m\n",
              figures["bytes_per_m_lean"].get<double>() / 1e3, figures["bytes_per_m_full"].get<double>() / 1e3,
              figures["bytes_per_m_lean"].get<double>() / std::max(1.0, figures["bytes_per_m_full"].get<double>()),
              figures["ate_rmse_m_lean"].get<double>(), figures["ate_rmse_m_full"].get<double>());
  std::printf("rate: lean %.1f Hz, full %.1f Hz (loopback, unpaced); first fix %.2f s; repeat drive %.4f of the bytes\n",
              figures["hz_lean"].get<double>(), figures["hz_full"].get<double>(),
              figures["time_to_first_fix_s"].get<double>(), figures["repeat_drive_bytes_ratio"].get<double>());
  return 0;
}

}  // namespace spheremap::cli
