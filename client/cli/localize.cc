// spheremap localize --map CITY.db --input RUN_DIR --out traj.txt                (a local map file)
// spheremap localize --server ADDR --map NAME --input RUN_DIR --out traj.txt    (a served map)
//                    [--init POSE | --init-from-gt | (neither: relocalise)] [--vo [--correct-every N]]
//                    [--relocalise [--relocalise-frames N]] [--json] [--frames-out FRAMES.jsonl]
// Localises a pinhole (or stereo) run against a map (localizer::Tracker): with --server the client
// streams the spheres around the camera (client::SphereStreamer), without it they are read from the
// map file (localizer::MapReferenceSource); the options and the output are the same. Each frame is
// registered against the nearest decoded spheres (two-sphere mode, Meilland et al. 5.1.3) from a
// constant-velocity motion prior, or with --vo, from stereo visual odometry, the map correcting it
// every N frames. With --relocalise (or without an initial pose) the client relocalises by itself
// through the map's learned place recognition (the map needs `spheremap train-places`; on the
// server's or the file's); with --vo from the last N frames VO tracked (default 10, 3 apart),
// ranked over the whole map with the VO between them.

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/image_io.h"
#include "cli_util.h"
#include "server_flags.h"
#include "client/map_client.h"
#include "localizer/tracking/tracker.h"
#include "client/sphere_streamer.h"
#include "localizer/places/map_relocaliser.h"
#include "localizer/places/tracking_relocaliser.h"
#include "localizer/tracking/map_reference_source.h"
#include "commands.h"
#include "pictures.h"
#include "client/remote_relocaliser.h"
#include "localizer/eval.h"
#include "localizer/registration.h"
#include "localizer/run_io.h"

namespace spheremap::cli {

namespace fs = std::filesystem;
namespace {

// One frame's JSON line (--frames-out): its status and registration, VO, relocalisation, and its
// errors against the ground truth when the run has it.
nlohmann::json FrameLine(const localizer::TrackedFrame& fr, const localizer::RunFrame& f, bool vo) {
  nlohmann::json fj = {{"index", fr.index}, {"stamp", fr.stamp}, {"status", fr.status}, {"odometry", fr.odometry},
                       {"ms", fr.ms}};
  if (!fr.spheres.empty()) {
    fj["spheres"] = fr.spheres;
    fj["residual_mad"] = fr.residual_mad;
    fj["inlier_ratio"] = fr.inlier_ratio;
    fj["points"] = fr.points;
    fj["iterations"] = fr.iterations;
  }
  if (fr.hypotheses > 1) fj["hypotheses"] = fr.hypotheses;
  if (vo) {
    fj["vo_ok"] = fr.vo_ok;
    fj["vo_inliers"] = fr.vo_inliers;
    fj["correction"] = fr.correction;
    fj["vo_ms"] = fr.vo_ms;
    fj["decode_ms"] = fr.decode_ms;
  }
  if (!fr.relocalisation.empty()) fj["relocalisation"] = fr.relocalisation;
  if (!fr.rejected.empty()) fj["rejected"] = fr.rejected;
  if (!fr.fallback.empty()) fj["fallback"] = fr.fallback;
  if (f.ground_truth) {
    // Against the ground truth: position error, its components in the camera frame (x right,
    // y down, z forward), and the rotation error.
    fj["prior_error_m"] = (fr.predicted.translation() - f.ground_truth->translation).norm();
    const localizer::PoseError e = localizer::PoseErrorOf(SE3d::FromPose(*f.ground_truth), fr.estimate);
    fj["error_m"] = e.translation_m;
    fj["error_cam_m"] = {e.translation_in_truth.x(), e.translation_in_truth.y(), e.translation_in_truth.z()};
    fj["error_deg"] = e.rotation_deg;
  }
  return fj;
}

// The run's JSON summary: frame counts by status, time per frame and where it went, and the map
// source's counters (the stream's, or the map file's).
nlohmann::json Summary(const localizer::TrackSummary& r, const client::SphereStreamer* streamer,
                       const localizer::MapReferenceSource* local_source) {
  const double n = static_cast<double>(std::max<size_t>(1, r.trajectory.size()));
  nlohmann::json j = {{"frames", r.trajectory.size()},
                      {"converged", r.converged},
                      {"failed", r.failed},
                      {"no_sphere", r.no_sphere},
                      {"vo", r.vo},
                      {"relocalised", r.relocalised},
                      {"relocalise_attempts", r.relocalise_attempts},
                      {"lost", r.lost},
                      {"ms_per_frame", r.total_ms / n},
                      {"register_ms_per_frame", r.register_ms / n},
                      {"wait_ms_per_frame", r.wait_ms / n},
                      {"sphere_wait_ms_per_frame", r.sphere_wait_ms / n},
                      {"odometry_prepare_ms_per_frame", r.odometry_ms / n},
                      {"load_next_ms_per_frame", r.load_next_ms / n},
                      {"wall_s", r.wall_s},
                      {"map", streamer ? "server" : "file"}};
  if (streamer) {
    const client::StreamerCounters c = streamer->counters();
    j.update({{"level", c.spheres_received > 0 ? "full" : "salient"},
              {"nearest_waits", c.nearest_waits},
              {"cache_hits", c.hits},
              {"cache_misses", c.misses},
              {"stalls", c.stalls},
              {"bytes_received", c.bytes_received},
              {"spheres_received", c.spheres_received},
              {"salient_received", c.salient_received},
              {"decoded", c.decoded},
              {"decode_ms", c.decode_ms}});
  } else if (local_source) {
    const localizer::MapReferenceSourceCounters c = local_source->counters();
    j.update({{"cache_hits", c.hits}, {"decoded", c.decoded}, {"decode_errors", c.decode_errors}, {"decode_ms", c.decode_ms}});
  }
  return j;
}

}  // namespace

int RunLocalize(int argc, char** argv) {
  CLI::App app{"Localise a pinhole (or stereo) run against a map file, or a map served by spheremapd. Writes the\n"
               "TUM trajectory"
               " (T_world_camera per frame) and, with --frames-out, one JSON line of status per frame."};
  app.name("spheremap localize");
  client::ClientOptions co;
  client::StreamerOptions so;
  std::string input, out, init_str, frames_out;
  bool init_gt = false, no_odometry = false;
  CommonFlags flags;
  localizer::TrackerOptions lo;
  double cache_mib = 64;
  double max_lost = 0.1;
  bool full_levels = false;
  bool no_affine = false, relocalise = false;
  double relocalise_radius = 100;
  int relocalise_k = 5;
  ServerFlags sf;
  AddServerFlags(app, &sf, "spheremapd address (without it --map is a map file)");
  app.add_option("--map", co.map, "map file, or the map's name on --server")->required();
  app.add_flag("--full-levels", full_levels,
               "--server: stream and register on the full level of each sphere (default: the lean stream, the salient "
               "sectors the camera sees)");
  app.add_option("--input", input, "run directory (TUM layout)")->required();
  app.add_option("--out", out, "TUM trajectory to write")->required();
  app.add_option("--init", init_str, "first pose T_world_camera 'tx ty tz qx qy qz qw'");
  app.add_flag("--init-from-gt", init_gt, "take the first pose from the run's ground truth (evaluation)");
  app.add_option("--frames-out", frames_out, "per-frame status, one JSON object per line");
  std::string plot_dir;
  app.add_option("--plot", plot_dir,
                 "write DIR/map.png (the map from above, the estimate coloured by its error against the run's ground "
                 "truth) and DIR/views.png (real frames over the views synthesised at their estimates); a map file");
  app.add_option("--spheres", lo.spheres, "spheres registered at once (1, or 2 for the two-sphere mode)")
      ->capture_default_str()->check(CLI::Range(1, 4));
  app.add_option("--max-distance", lo.max_distance, "use spheres within this distance (m)")->capture_default_str();
  app.add_option("--max-step", lo.max_step, "largest motion between frames without a motion prior (m)")->capture_default_str();
  app.add_option("--cache-mib", cache_mib, "encoded sphere cache (MiB)")->capture_default_str();
  app.add_option("--wait", lo.wait_s, "seconds to wait for the first spheres")->capture_default_str();
  app.add_flag("--no-affine", no_affine, "no brightness gain and bias between the camera and the map");
  app.add_option("--odometry-weight", lo.odometry_weight, "weight of the previous-frame term against the map's")
      ->capture_default_str();
  app.add_option("--nearest-wait", lo.nearest_wait_s,
                 "seconds a frame waits for the nearest sphere's decoding when only farther ones are ready (0 = never)")
      ->capture_default_str();
  app.add_flag("--no-odometry", no_odometry, "register against the map alone (not with the previous RGB-D frame)");
  app.add_option("--max-frames", lo.max_frames, "localise only the first N frames (0 = all)");
  app.add_flag("--realtime", lo.realtime,
               "at the camera's pace: frame i no sooner than its stamp after the first (a live replay, e.g. to "
               "watch it in spheremap-web); default: as fast as frames are tracked");
  app.add_option("--max-lost", max_lost,
                 "fraction of the frames that may be lost (no pose from the map, relocalisation or VO) before "
                 "the command fails (exit 1; the trajectory is written all the same)")
      ->capture_default_str()->check(CLI::Range(0.0, 1.0));
  app.add_flag("--stereo", lo.stereo, "register the right images too (runs with right.txt and stereo.txt)");
  app.add_flag("--vo", lo.vo, "stereo visual odometry between frames as the motion prior (stereo runs)");
  app.add_option("--correct-every", lo.correct_every,
                 "with --vo: register against the map every N frames (1 = every frame, 0 = VO alone)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_flag("--relocalise", relocalise,
               "relocalise by place recognition on the server when tracking is lost (the map needs train-places)");
  app.add_option("--relocalise-radius", relocalise_radius,
                 "search places within this distance of the last registered position (m, 0 = the whole map)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--relocalise-k", relocalise_k, "place candidates verified per relocalisation")
      ->capture_default_str()->check(CLI::Range(1, 50));
  double max_tilt_deg = localizer::places::MapRelocaliseOptions().max_tilt_from_level * 180 / M_PI;
  app.add_option("--max-tilt", max_tilt_deg,
                 "relocalisation refuses a pose tilted more than this from level (deg; a camera mounted pitched needs more)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  int relocalise_frames = 10;
  app.add_option("--relocalise-frames", relocalise_frames,
                 "with --vo: relocalise from a run of this many frames, --observe-every apart, with the VO between them "
                 "(places ranked over the whole map; 1 = each frame alone, within --relocalise-radius)")
      ->capture_default_str()->check(CLI::Range(1, 100));
  app.add_option("--observe-every", lo.observe_every, "with --relocalise-frames: frames between two frames of the run")
      ->capture_default_str()->check(CLI::Range(1, 1000));
  app.add_option("--max-unanchored-m", lo.max_unanchored_m,
                 "with --vo: metres driven without a map pose before the VO pose is reported lost (and relocalised)")
      ->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--lost-after", lo.lost_after, "failed registrations in a row before relocalising")
      ->capture_default_str()->check(CLI::Range(1, 1000));
  app.add_option("--iterations", lo.registration.iterations, "iterations per level, finest first")->capture_default_str();
  app.add_option("--points", lo.registration.max_points, "salient points per reference and level, finest first")
      ->capture_default_str();
  app.add_option("--odometry-points", lo.odometry_points, "salient points of the previous-frame reference")
      ->capture_default_str();
  app.add_option("--threads", lo.registration.threads, "registration threads")->capture_default_str();
  AddCommonFlags(app, &flags, "print a JSON summary on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  if (no_affine) lo.registration.affine_brightness = false;
  lo.odometry = !no_odometry;
  if (!init_str.empty() && init_gt) return Fail(absl::InvalidArgumentError("give --init or --init-from-gt, not both"), "localize");
  const bool init_by_relocalisation = init_str.empty() && !init_gt;
  if (init_by_relocalisation) relocalise = true;
  auto run = localizer::OpenRun(input);
  if (!run.ok()) return Fail(run.status(), "localize --input");
  if (run->frames.empty()) return Fail(absl::InvalidArgumentError("the run has no frames"), "localize");
  if (lo.stereo && (run->stereo_baseline <= 0 || run->frames[0].right.empty())) {
    return Fail(absl::InvalidArgumentError("--stereo: the run has no right images or no baseline"), "localize");
  }
  Pose init;
  if (init_by_relocalisation) {
    // Set below, once connected: the first frame relocalised.
  } else if (init_gt) {
    if (!run->frames[0].ground_truth) {
      return Fail(absl::InvalidArgumentError("--init-from-gt: the first frame has no ground truth"), "localize");
    }
    init = *run->frames[0].ground_truth;
  } else {
    auto p = ParsePoseArg(init_str, "--init");
    if (!p.ok()) return Fail(p.status(), "localize");
    init = *p;
  }
  const bool remote = !sf.server.empty();
  if (remote && !plot_dir.empty()) {
    return Fail(absl::InvalidArgumentError("--plot draws from a map file: give --map FILE instead of --server (the "
                                           "demo draws the served map's pictures)"),
                "localize");
  }
  ApplyServerFlags(sf, &co);
  const localizer::Run& r = *run;
  const CameraModel& camera = r.intrinsics.camera;
  // The map: a server's (streamed) or a file's (read where the camera is).
  std::unique_ptr<client::MapClient> client;
  std::unique_ptr<mapstore::MapStore> store;
  if (remote) {
    auto c = client::MapClient::Connect(co);
    if (!c.ok()) return Fail(c.status(), "localize --server");
    client = std::move(*c);
    auto info = client->GetMapInfo();
    if (!info.ok()) return Fail(info.status(), "localize: map '" + co.map + "' at " + co.address);
  } else {
    auto s = OpenExistingMap(co.map);
    if (!s.ok()) return Fail(s.status(), "localize --map");
    store = std::move(*s);
  }
  // Relocalisation: place candidates from the map's place recognition (the server's RankPlaces,
  // or the file's models), verified by dense registration here; with --vo and
  // --relocalise-frames > 1 from the frames VO tracked, ranked over the whole map with the VO
  // between them when a relocalisation needs them (localizer::places::TrackingRelocaliser).
  std::optional<localizer::places::PlaceRecognizer> places;
  std::optional<client::RemoteRelocaliser> remote_relocaliser;
  std::optional<localizer::places::MapRelocaliser> local_relocaliser;
  std::optional<localizer::places::TrackingRelocaliser> relocaliser;
  if (relocalise) {
    localizer::places::MapRelocaliseOptions ro;
    ro.query.k = relocalise_k;
    ro.max_tilt_from_level = max_tilt_deg * M_PI / 180;
    localizer::places::SequenceRelocaliseOptions sro;
    sro.relocalise.query.k = relocalise_k;
    sro.relocalise.max_tilt_from_level = ro.max_tilt_from_level;
    sro.frames = relocalise_frames;
    const bool from_sequence = lo.vo && relocalise_frames > 1;
    localizer::places::SingleFrameRelocaliser single;
    std::optional<localizer::places::SequenceRelocaliser> sequence;
    if (remote) {
      single = [&r = remote_relocaliser.emplace(*client, ro)](FrameView image, const CameraModel& cam,
                                                               const std::optional<Eigen::Vector3d>& prior, double radius) {
        return r.Relocalise(image, cam, prior, radius);
      };
      if (from_sequence) sequence.emplace(client::RemoteSequenceMap(*client), sro);
    } else {
      auto p = localizer::places::PlaceRecognizer::Load(*store);
      if (!p.ok()) return Fail(p.status(), "localize --relocalise: the map's place recognition (spheremap train-places)");
      places.emplace(std::move(*p));
      single = [&r = local_relocaliser.emplace(*store, *places), ro](FrameView image, const CameraModel& cam,
                                                                      const std::optional<Eigen::Vector3d>& prior,
                                                                      double radius) {
        localizer::places::MapRelocaliseOptions o = ro;
        o.query.prior = prior;
        if (prior) o.query.prior_radius = radius;
        return r.Relocalise(image.rgb, cam, o);
      };
      if (from_sequence) sequence.emplace(localizer::places::LocalSequenceMap(*store, *places), sro);
    }
    relocaliser.emplace(camera, std::move(single), std::move(sequence), relocalise_radius);
    relocaliser->AttachTo(&lo);
    // The binary logs what the library does: each relocalisation, and frames not kept (the
    // attached functions wrapped, not written again).
    lo.relocalise = [relocalise = std::move(lo.relocalise), &t = *relocaliser](
                        FrameView image, size_t frame, const std::optional<Eigen::Vector3d>& hint,
                        const std::optional<SE3d>& T_odom) {
      const localizer::RelocaliseAttempt a = relocalise(image, frame, hint, T_odom);
      spdlog::info("localize: frame {} relocalisation{}: {} ({:.0f} ms)", frame,
                   t.last_frames() > 1 ? fmt::format(" over {} frames", t.last_frames()) : "", a.ok ? "ok" : a.message,
                   t.last_ms());
      return a;
    };
    if (lo.observe) {
      lo.observe = [observe = std::move(lo.observe), &t = *relocaliser](FrameView image, size_t frame,
                                                                       const SE3d& T_odom) {
        observe(image, frame, T_odom);
        if (!t.last_observe_status().ok()) {
          spdlog::warn("localize: a frame for relocalisation was not kept: {}", std::string(t.last_observe_status().message()));
        }
      };
    }
    if (init_by_relocalisation) {
      auto first = LoadFrameImage(run->frames[0].rgb);
      if (!first.ok()) return Fail(first.status(), "localize: first frame");
      if (!run->frames[0].depth.empty()) {  // an RGB-D run: the verification registers the depth too
        auto depth = LoadDepth(run->frames[0].depth, run->intrinsics.depth_scale);
        if (!depth.ok()) return Fail(depth.status(), "localize: first frame's depth");
        first->depth = std::move(*depth);
      }
      const localizer::RelocaliseAttempt a = lo.relocalise(*first, 0, std::nullopt, std::nullopt);
      if (!a.ok) {
        spdlog::error("localize: no initial pose: the first frame did not relocalise ({}); give --init", a.message);
        return 1;
      }
      init = a.T_world_camera.ToPose();
    }
  }
  std::unique_ptr<client::SphereStreamer> streamer;
  std::optional<localizer::MapReferenceSource> local_source;
  localizer::ReferenceSource* source = nullptr;
  if (remote) {
    if (full_levels) so = client::FullLevelStreaming();
    so.cache_bytes = static_cast<int64_t>(cache_mib * (1 << 20));
    so.view_half_angle = client::ViewHalfAngleOf(camera);
    auto st = client::SphereStreamer::Start(*client, so);
    if (!st.ok()) return Fail(st.status(), "localize");
    streamer = std::move(*st);
    source = streamer.get();
  } else {
    source = &local_source.emplace(*store);
  }

  std::ofstream frames_file;
  if (!frames_out.empty()) {
    frames_file.open(frames_out);
    if (!frames_file) return Fail(absl::UnavailableError("cannot write " + frames_out), "localize");
  }
  ProgressBar progress(!flags.quiet);
  auto on_frame = [&](const localizer::TrackedFrame& fr) {
    const localizer::RunFrame& f = run->frames[fr.index];
    spdlog::debug("frame {}: {} mad {:.2f} inliers {:.2f} hypotheses {}", fr.index, fr.status, fr.residual_mad,
                  fr.inlier_ratio, fr.hypotheses);
    if (frames_file) frames_file << FrameLine(fr, f, lo.vo).dump() << "\n";
    progress.Update("localize", static_cast<int>(fr.index + 1), static_cast<int>(run->frames.size()));
  };
  auto result = localizer::TrackRun(*run, *source, init, lo, on_frame);
  if (!result.ok()) return Fail(result.status(), "localize");
  const auto& trajectory = result->trajectory;
  const int converged = result->converged, failed = result->failed, no_sphere = result->no_sphere;
  const double total_ms = result->total_ms;
  if (Status st = localizer::WriteTumTrajectory(out, trajectory); !st.ok()) return Fail(st, "localize --out");
  nlohmann::json j = Summary(*result, streamer.get(), local_source ? &*local_source : nullptr);
  if (run->has_ground_truth) {
    auto gt = localizer::GroundTruthFor(*run);
    if (gt.ok()) {
      localizer::EvalOptions eo;
      eo.align = false;  // the map frame is the ground truth's frame
      auto e = localizer::EvaluateTrajectory(*gt, trajectory, eo);
      if (e.ok()) {
        j["ate_rmse_m"] = e->ate_m.rmse;
        j["ate_max_m"] = e->ate_m.max;
        j["ate_alignment"] = "none";  // in the map frame, taken as the ground truth's (eval --no-align)
      }
    }
  }
  if (!plot_dir.empty() && !trajectory.empty()) {
    std::error_code ec;
    fs::create_directories(plot_dir, ec);
    std::vector<localizer::TimedPose> gt;
    if (run->has_ground_truth) {
      auto g = localizer::GroundTruthFor(*run);
      if (g.ok()) gt = std::move(*g);
    }
    if (Status st = DrawMapPicture(*store, gt, trajectory, fs::path(plot_dir) / "map.png"); !st.ok()) {
      return Fail(st, "localize --plot");
    }
    double view_error = 0;
    if (Status st = DrawViews(*store, *run, trajectory, fs::path(plot_dir) / "views.png", &view_error); !st.ok()) {
      return Fail(st, "localize --plot");
    }
    j["view_mean_abs_diff"] = view_error;
    spdlog::info("localize: {} and {}", (fs::path(plot_dir) / "map.png").string(),
                 (fs::path(plot_dir) / "views.png").string());
  }
  if (flags.json) {
    PrintJson(j);
  } else {
    std::printf("frames %zu, converged %d, VO only %d, relocalised %d, lost %d (failed %d, without sphere %d), "
                "%.1f ms/frame\n",
                trajectory.size(), converged, result->vo, result->relocalised, result->lost, failed, no_sphere,
                total_ms / trajectory.size());
    if (streamer) {
      const client::StreamerCounters c = streamer->counters();
      std::printf("stream: %ld full + %ld salient spheres, %.1f MB, %ld hits / %ld misses / %ld stalls\n",
                  static_cast<long>(c.spheres_received), static_cast<long>(c.salient_received), c.bytes_received / 1e6,
                  static_cast<long>(c.hits), static_cast<long>(c.misses), static_cast<long>(c.stalls));
    } else {
      const localizer::MapReferenceSourceCounters c = local_source->counters();
      std::printf("map file: %ld spheres decoded (%.0f ms), %ld damaged\n", static_cast<long>(c.decoded), c.decode_ms,
                  static_cast<long>(c.decode_errors));
    }
    if (j.contains("ate_rmse_m")) {
      std::printf("ATE (no alignment: the map frame taken as the ground truth's; `eval --no-align` gives the same) "
                  "%.4f m rmse\n", j["ate_rmse_m"].get<double>());
    }
  }
  if (!trajectory.empty() && result->lost > max_lost * static_cast<double>(trajectory.size())) {
    spdlog::error("localize: {} of {} frames lost ({} without a sphere within --max-distance {} m, {} failed), over "
                  "--max-lost {:.0f}%: is the first pose in the map's frame (--init, --init-from-gt) and the map "
                  "where the run is?",
                  result->lost, trajectory.size(), no_sphere, lo.max_distance, failed, 100 * max_lost);
    return 1;
  }
  return 0;
}

}  // namespace spheremap::cli
