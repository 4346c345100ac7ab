// spheremap bench-places --map MAP.db --queries RUN_DIR [--every N] [--k 5] [--json]
// Place recognition and relocalisation from no prior, scored against a query run's ground truth:
// top-1 / top-5 (a candidate sphere within --place-m of the query camera: the right place; also
// the strict rate at which the best candidate is the very nearest sphere), recall at ranks 1-50
// and the median rank of the first right candidate, the distance of the
// best candidate, and relocalisation (place candidates verified and refined by dense
// registration) success and time per query.

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <random>
#include <utility>

#include "core/image_io.h"
#include "core/image.h"
#include "bench_util.h"
#include "cli_util.h"
#include "commands.h"
#include "localizer/places/map_relocaliser.h"
#include "localizer/places/place_recognizer.h"
#include "localizer/places/sequence_relocaliser.h"
#include "localizer/vo/stereo_sequence.h"
#include "localizer/eval.h"
#include "localizer/places/place_scoring.h"
#include "localizer/run_io.h"
#include "core/se3.h"

namespace spheremap::cli {
namespace {

// -v: one relocalisation in detail: its outcome, the verified candidates' coarse and refined MADs,
// and where the truth lay in the chosen candidate's sphere frame (how far the start was).
void LogRelocalisation(size_t i, const localizer::places::MapRelocaliseResult& res, const localizer::PoseError& err,
                       int first, double sequence_support, const Eigen::Vector3d& p, mapstore::MapStore& store,
                       const Pose& ground_truth) {
  const localizer::places::MapRelocaliseResult* r = &res;
  const double em = err.translation_m, ed = err.rotation_deg;
  auto dist = [&](const localizer::places::PlaceCandidate& x) { return (x.position.cast<double>() - p).norm(); };
  const double turned_deg = r->turn_from_candidate * 180 / M_PI;
  spdlog::debug("reloc frame {}: {} ({}), {:.3f} m / {:.2f} deg off, MAD {:.2f}, inliers {:.2f} of {}, ambiguity {:.2f}, "
                "candidate rank {} (viewpoint {:.1f} {:.1f} {:.1f}), turned {:.1f} deg from its yaw, tilted {:.1f} deg, confirmation {:.2f} m, "
                "correlation {:.3f} (whole image {:.3f}), first right rank {}, sequence support {:.2f}",
                i, r->ok ? "ok" : "not ok", r->message, em, ed, r->registration.residual_mad,
                r->registration.inlier_ratio, r->registration.num_valid, r->ambiguity, r->best,
                r->best >= 0 ? r->candidates[r->best].viewpoint.x() : 0.f,
                r->best >= 0 ? r->candidates[r->best].viewpoint.y() : 0.f,
                r->best >= 0 ? r->candidates[r->best].viewpoint.z() : 0.f, turned_deg,
                r->tilt_from_level * 180 / M_PI, r->confirmation_m, r->correlation, r->correlation_whole, first,
                sequence_support);
  std::string per;
  for (size_t k = 0; k < r->candidates.size() && k < r->coarse_mad.size(); ++k) {
    per += fmt::format(" [{} {:.0f}m c{:.2f} f{:.2f}]", k, dist(r->candidates[k]), r->coarse_mad[k],
                       k < r->refined_mad.size() ? r->refined_mad[k] : -1.0);
  }
  spdlog::debug("  candidates (rank, metres from the query, coarse MAD, refined MAD):{}", per);
  if (r->best >= 0) {
    // Where the camera truly was in the chosen candidate's sphere frame (x right, y down, z
    // forward) and its heading there against the candidate's yaw: how far the start was.
    auto h = store.GetSphereHeader(r->candidates[r->best].sphere);
    if (h.ok()) {
      const SE3d T = SE3d::FromPose(h->pose).inverse() * SE3d::FromPose(ground_truth);
      const Eigen::Vector3d z = T.rotationMatrix().col(2);
      spdlog::debug("  truth in the chosen sphere's frame: {:.1f} {:.1f} {:.1f} m, yaw {:.1f} deg from the candidate's",
                    T.translation().x(), T.translation().y(), T.translation().z(),
                    std::remainder(std::atan2(z.x(), z.z()) - r->candidates[r->best].yaw, 2 * M_PI) * 180 / M_PI);
    }
  }
}

}  // namespace

int RunBenchPlaces(int argc, char** argv) {
  CLI::App app{"Score place recognition and relocalisation (from no prior, or a coarse one) on a query run with ground\n"
               "truth."};
  app.name("spheremap bench-places");
  std::string map_path, queries;
  int every = 5, k = 5, limit = 0;
  double success_m = 0.5, success_deg = 2.0, place_m = 5.0;
  bool no_reloc = false;
  CommonFlags flags;
  app.add_option("--map", map_path, "map database with place models (spheremap train-places)")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--queries", queries, "query run (TUM layout, pinhole, with groundtruth.txt)")->required();
  app.add_option("--every", every, "use every N-th frame")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--limit", limit, "at most this many queries (0: all)")->capture_default_str();
  app.add_option("--k", k, "candidates verified by relocalisation")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--success-m", success_m, "relocalisation success: position error below (metres)")->capture_default_str();
  app.add_option("--success-deg", success_deg, "... and rotation error below (degrees)")->capture_default_str();
  app.add_option("--place-m", place_m, "a candidate within this distance of the query is the right place")
      ->capture_default_str();
  app.add_flag("--no-reloc", no_reloc, "place recognition only");
  bool no_signatures = false;
  app.add_flag("--no-signatures", no_signatures,
               "rank by the network's embedding even when the index has appearance signatures (the query camera is not given)");

  double depth_weight = localizer::places::MapRelocaliseOptions().depth_weight;
  app.add_option("--depth-weight", depth_weight,
                 "frames with depth (RGB-D runs): the depth residual's weight in the refinement (0 = the image alone)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  bool oracle = false;
  app.add_flag("--oracle", oracle,
               "also verify the true nearest sphere at the true heading alone (what the verifier does when place "
               "recognition is right)");
  double prior_radius = 0, prior_sigma = 10;
  app.add_option("--prior-radius", prior_radius,
                 "a coarse position is known (GNSS, the last pose): rank only spheres within this radius of it (m; 0 = "
                 "no prior)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--prior-sigma", prior_sigma, "the coarse position is the true one plus Gaussian noise of this sigma (m)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  int sequence = 1, sequence_step = 5;
  app.add_option("--sequence", sequence,
                 "rank by a run of this many frames (the query and those before it, --sequence-step apart), with the "
                 "stereo odometry between them (the run needs right images); 1 = each frame alone")
      ->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--sequence-step", sequence_step, "frames between two frames of a --sequence")
      ->capture_default_str()->check(CLI::PositiveNumber);
  localizer::places::SequenceRelocaliseOptions sro;
  app.add_option("--sequence-place-m", sro.place_radius_m,
                 "with --sequence: verify only candidates whose camera lies within this distance of the best-ranked "
                 "one's (m; 0 = the first --k wherever they are)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--sequence-trusted-mad", sro.trusted_mad,
                 "with --sequence: a pose registered with at most this residual MAD needs no support (0: all do)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--sequence-ahead", sro.ahead_spheres,
                 "with --sequence: spheres ahead of the best-ranked candidate's camera verified first")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--sequence-ahead-m", sro.ahead_m, "with --sequence: ... nearest to this far ahead of it (m)")
      ->capture_default_str();
  app.add_option("--sequence-confirm-m", sro.confirm_m,
                 "with --sequence: an untrusted pose must be confirmed by the frame before it within this (m; 0: no)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--sequence-fallback", sro.fallback_frames,
                 "with --sequence: when the query frame is not verified, verify this many of the kept frames before "
                 "it and carry the pose by the odometry")
      ->capture_default_str();
  app.add_option("--sequence-min-support", sro.vote.min_support,
                 "with --sequence: the share of earlier frames that must support a verified pose")
      ->capture_default_str()->check(CLI::Range(0.0, 1.0));
  int ahead_candidates = localizer::places::MapRelocaliseOptions().ahead_candidates;
  app.add_option("--ahead-candidates", ahead_candidates,
                 "single frames: verify first the spheres ahead of the best N candidates' cameras")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  int search_candidates = localizer::places::MapRelocaliseOptions().search_candidates;
  app.add_option("--search-candidates", search_candidates,
                 "candidates registered again from the grid of positions around them")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  int threads = localizer::places::MapRelocaliseOptions().threads;
  app.add_option("--threads", threads, "candidates registered at once")->capture_default_str()->check(CLI::PositiveNumber);
  double min_correlation = localizer::places::MapRelocaliseOptions().min_correlation;
  app.add_option("--min-correlation", min_correlation,
                 "a reported pose's view must correlate with the image at least this much (-1: no test)")
      ->capture_default_str();
  double max_tilt_deg = localizer::places::MapRelocaliseOptions().max_tilt_from_level * 180 / M_PI;
  app.add_option("--max-tilt", max_tilt_deg, "a relocalised camera tilted more than this from level is refused (deg)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  AddCommonFlags(app, &flags, "print the figures as JSON");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags, /*json_quiets=*/true);
  if (sequence > 1 && prior_radius > 0) {
    return Fail(absl::InvalidArgumentError("--sequence ranks the whole map: it does not take --prior-radius"), "bench-places");
  }
  auto store = OpenExistingMap(map_path);
  if (!store.ok()) return Fail(store.status(), "bench-places --map");
  auto t_load = std::chrono::steady_clock::now();
  auto rec = localizer::places::PlaceRecognizer::Load(**store);
  if (!rec.ok()) return Fail(rec.status(), "bench-places");
  const double load_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_load).count();
  auto run = localizer::OpenRun(queries);
  if (!run.ok()) return Fail(run.status(), "bench-places --queries");
  if (!run->has_ground_truth) return Fail(absl::FailedPreconditionError("the query run has no ground truth"), "bench-places");
  // With --sequence: the stereo odometry over the whole run (T_odom_camera per frame), before
  // the queries.
  std::vector<SE3d> odometry;
  if (sequence > 1) {
    auto seq = localizer::OpenStereoSequence(queries);
    if (!seq.ok()) return Fail(seq.status(), "bench-places --sequence");
    if (seq->left.size() != run->frames.size()) {
      return Fail(absl::FailedPreconditionError("the run's stereo pairs are not its frames"), "bench-places --sequence");
    }
    localizer::StereoVo vo(seq->camera);
    for (size_t i = 0; i < seq->left.size(); ++i) {
      auto l = LoadRgb(seq->left[i]);
      auto r = LoadRgb(seq->right[i]);
      if (!l.ok() || !r.ok()) return Fail(!l.ok() ? l.status() : r.status(), "bench-places --sequence");
      auto st = vo.Track(ToGrey(*l), ToGrey(*r));
      if (!st.ok()) return Fail(st.status(), "bench-places --sequence: odometry of pair " + std::to_string(i));
      odometry.push_back(st->T_world_cur);
    }
  }
  // By frame, for --sequence: its image and candidates (ranked once, for the figures).
  struct RankedFrame {
    FrameImage image;
    std::vector<localizer::places::PlaceCandidate> candidates;
  };
  std::map<size_t, RankedFrame> frame_candidates;
  localizer::places::MapRelocaliser reloc(**store, *rec);
  localizer::places::CandidateVerifier oracle_verifier(localizer::places::StoreLoader(**store));
  localizer::places::MapRelocaliseOptions ro;
  ro.query.k = k;
  ro.query.signatures = !no_signatures;
  ro.ahead_candidates = ahead_candidates;
  ro.max_tilt_from_level = max_tilt_deg * M_PI / 180;
  ro.search_candidates = search_candidates;
  ro.min_correlation = min_correlation;
  ro.threads = threads;
  ro.depth_weight = depth_weight;
  // With --sequence: ranked, verified and checked over the frames before each query
  // (SequenceRelocaliser; its default verification starts a signature candidate at its yaw alone).
  const std::vector<double> sequence_yaws = sro.relocalise.signature_yaw_offsets;
  sro.relocalise = ro;
  sro.relocalise.signature_yaw_offsets = sequence_yaws;
  sro.frames = sequence;
  localizer::places::SequenceRelocaliser seq_reloc(localizer::places::LocalSequenceMap(**store, *rec), sro);
  // The same kept frames added unranked, only to time what the library's lazy ranking of them
  // costs a client (RankKept: rank_threads at once); the figures come from seq_reloc.
  localizer::places::SequenceRelocaliser lazy_probe(localizer::places::LocalSequenceMap(**store, *rec), sro);
  localizer::places::PlaceScoringOptions scoring;
  scoring.place_m = place_m;
  scoring.success_m = success_m;
  scoring.success_deg = success_deg;
  localizer::places::PlaceScorer score(scoring);
  int n = 0;
  std::mt19937 prior_rng(11);
  std::normal_distribution<double> prior_noise(0, prior_sigma);
  ProgressBar bar(!flags.quiet);  // on stderr, --json runs too
  const int total = static_cast<int>((run->frames.size() + every - 1) / every);
  // A frame's image, and its depth when the run has depth and the verification uses it.
  auto load_frame = [&](const localizer::RunFrame& rf) -> Result<FrameImage> {
    FrameImage out;
    SM_ASSIGN_OR_RETURN(out.rgb, LoadRgb(rf.rgb));
    if (depth_weight > 0 && !rf.depth.empty()) {
      SM_ASSIGN_OR_RETURN(out.depth, LoadDepth(rf.depth, run->intrinsics.depth_scale));
    }
    return out;
  };
  size_t with_depth = 0;
  for (size_t i = 0; i < run->frames.size(); i += every) {
    if (limit > 0 && n >= limit) break;
    const auto& f = run->frames[i];
    if (!f.ground_truth) continue;
    auto frame = load_frame(f);
    if (!frame.ok()) return Fail(frame.status(), "bench-places: frame " + std::to_string(i));
    with_depth += !frame->depth.empty();
    const Eigen::Vector3d p = f.ground_truth->translation;
    auto nearest = (*store)->Nearest(p, 1);
    if (!nearest.ok() || nearest->empty()) return Fail(nearest.status(), "bench-places: nearest sphere");
    const SphereId truth = (*nearest)[0].header.id;
    ++n;
    auto t0 = std::chrono::steady_clock::now();
    // One ranking per frame, deep enough for the recall figures (the depth costs nothing but the
    // final partial sort).
    localizer::places::PlaceQueryOptions q;
    q.k = scoring.recall_ranks.back();
    q.camera = run->intrinsics.camera;
    q.signatures = !no_signatures;
    if (prior_radius > 0) {
      q.prior = p + Eigen::Vector3d(prior_noise(prior_rng), prior_noise(prior_rng), 0);
      q.prior_radius = prior_radius;
      ro.query.prior = q.prior;
      ro.query.prior_radius = prior_radius;
    }
    auto c = rec->Query(frame->rgb, q);
    // With --sequence, the ranking of the frames before this one: the library's default ranks
    // them lazily, when the client relocalises (SequenceRelocaliseOptions::rank_on_add), so a
    // client's relocalisation pays for it. The bench ranks each frame once for its figures, and
    // times the library's lazy ranking of the same kept frames (lazy_probe; a client's Relocalise
    // ranks the latest frame with them, here it is ranked again alone inside the timed Relocalise:
    // at most one ranking, ~2-6 ms, over what a client pays).
    double kept_rank_ms = 0;
    if (c.ok() && sequence > 1) {
      // The frames before this one, then this one ranked with them.
      seq_reloc.Reset();
      lazy_probe.Reset();
      for (int m = sequence - 1; m >= 1; --m) {
        if (i < size_t(m) * sequence_step) continue;
        const size_t j = i - size_t(m) * sequence_step;
        auto it = frame_candidates.find(j);
        if (it == frame_candidates.end()) {
          auto img = load_frame(run->frames[j]);
          if (!img.ok()) return Fail(img.status(), "bench-places: frame " + std::to_string(j));
          auto cj = rec->Query(img->rgb, q);
          if (!cj.ok()) return Fail(cj.status(), "bench-places: query");
          it = frame_candidates.emplace(j, RankedFrame{std::move(*img), std::move(*cj)}).first;
        }
        if (Status st = seq_reloc.AddFrame(it->second.image, run->intrinsics.camera, it->second.candidates, odometry[j]);
            !st.ok()) {
          return Fail(st, "bench-places --sequence");
        }
        // The probe only ranks: the image alone (no copy of the depth).
        if (Status st = lazy_probe.AddFrame(it->second.image.rgb, run->intrinsics.camera, odometry[j]); !st.ok()) {
          return Fail(st, "bench-places --sequence");
        }
      }
      const auto t_lazy = std::chrono::steady_clock::now();
      if (Status st = lazy_probe.RankKept(); !st.ok()) return Fail(st, "bench-places --sequence: lazy ranking");
      kept_rank_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_lazy).count();
      frame_candidates[i] = {*frame, *c};
      t0 = std::chrono::steady_clock::now();
      c = seq_reloc.Rank(frame->rgb, run->intrinsics.camera, odometry[i]);
      // Earlier frames are not needed again once the queries have passed them.
      while (!frame_candidates.empty() && frame_candidates.begin()->first + size_t(sequence) * sequence_step < i) {
        frame_candidates.erase(frame_candidates.begin());
      }
    }
    const double ranking_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (!c.ok()) return Fail(c.status(), "bench-places: query");
    // The rank of the first right candidate gives top-1, top-5 and the recall at deeper ranks
    // (how far down the right place is: what a verifier that could afford more would find).
    const int first = score.AddRanking(*c, p, truth, ranking_ms);
    if (!no_reloc) {
      t0 = std::chrono::steady_clock::now();
      // With --sequence the sequence's candidates are verified and the pose checked against the
      // frames before it, else the frame's own.
      double sequence_support = -1;
      auto r = sequence > 1 ? seq_reloc.Relocalise(*frame, run->intrinsics.camera, odometry[i], &sequence_support)
                            : reloc.Relocalise(*frame, run->intrinsics.camera, ro);
      const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      if (!r.ok()) return Fail(r.status(), "bench-places: relocalise");
      // What a client pays with the defaults (the kept frames ranked lazily, spheres loaded as
      // the verifier's cache needs them), and without the first decode of a sphere and the
      // sequence's ranking (a map server keeps its spheres decoded; a client that ranks each
      // frame as it comes).
      const localizer::PoseError err =
          score.AddRelocalisation(*r, SE3d::FromPose(*f.ground_truth), ms + kept_rank_ms, ms - r->load_ms);
      if (flags.verbose) LogRelocalisation(i, *r, err, first, sequence_support, p, **store, *f.ground_truth);
    }
    if (oracle) {
      localizer::places::MapRelocaliseResult r;
      const SE3d T_world_sphere = SE3d::FromPose((*nearest)[0].header.pose);
      const SE3d T_world_camera = SE3d::FromPose(*f.ground_truth);
      r.candidates = {localizer::places::OracleCandidate(truth, T_world_sphere, T_world_camera)};
      if (Status st = oracle_verifier.Verify(*frame, run->intrinsics.camera, ro, &r); !st.ok()) {
        return Fail(st, "bench-places: oracle");
      }
      const double start_m = (T_world_sphere.inverse() * T_world_camera).translation().norm();
      const localizer::PoseError err = score.AddOracle(r, T_world_camera, start_m);
      if (flags.verbose) {
        spdlog::debug("oracle frame {}: sphere {} {:.2f} m away, {}: {:.3f} m / {:.2f} deg off{}", i, truth, start_m,
                      r.ok ? "ok" : r.message, err.translation_m, err.rotation_deg, r.best >= 0 ? "" : " (no pose)");
      }
    }
    bar.Update("queries", n, total);
  }
  if (n == 0) return Fail(absl::FailedPreconditionError("no query frame with ground truth"), "bench-places");
  const localizer::places::PlaceFigures fig = score.figures();
  nlohmann::json j;
  j["queries"] = n;
  j["queries_with_depth"] = with_depth;  // verified with their depth (--depth-weight)
  j["map_spheres"] = rec->spheres();
  j["place_groups"] = rec->group_names().size();
  j["top1"] = fig.top1;
  j["ranked_by_signatures"] = fig.ranked_by_signatures;  // the share of queries ranked by appearance signatures
  j["top5"] = fig.top5;
  j["top1_nearest_sphere"] = fig.top1_nearest_sphere;
  for (const auto& [rank, share] : fig.recall_at) j["recall_at"][std::to_string(rank)] = share;
  j["first_right_rank_median"] = fig.first_right_rank_median;
  j["place_m"] = place_m;
  if (sequence > 1) {
    j["sequence_frames"] = sequence;
    j["sequence_step"] = sequence_step;
  }
  if (prior_radius > 0) {
    j["prior_radius_m"] = prior_radius;
    j["prior_sigma_m"] = prior_sigma;
  }
  j["best_candidate_error_m_median"] = fig.best_candidate_error_m_median;
  j["place_ms_median"] = fig.place_ms_median;
  j["load_ms"] = load_ms;
  if (!no_reloc) {
    j["reloc_success"] = fig.reloc_success;
    j["reloc_reported_ok"] = fig.reloc_reported_ok;
    j["reloc_wrong"] = fig.reloc_wrong;  // reported, but outside the success bounds
    j["reloc_wrong_count"] = fig.reloc_wrong_count;
    j["reloc_ms_median"] = fig.reloc_ms_median;  // with the library defaults (see PlaceFigures)
    j["reloc_ms_median_preranked"] = fig.reloc_ms_median_preranked;
    j["reloc_position_error_m_median"] = fig.reloc_position_error_m_median;
    j["reloc_rotation_error_deg_median"] = fig.reloc_rotation_error_deg_median;
    j["reloc_success_definition"] = fmt::format("position < {} m and rotation < {} deg", success_m, success_deg);
  }
  if (oracle) {
    j["oracle_success"] = fig.oracle_success;
    j["oracle_reported_ok"] = fig.oracle_reported_ok;
    j["oracle_position_error_m_median"] = fig.oracle_position_error_m_median;
    j["oracle_rotation_error_deg_median"] = fig.oracle_rotation_error_deg_median;
    j["oracle_start_distance_m_median"] = fig.oracle_start_distance_m_median;
  }
  if (flags.json) {
    PrintJson(j);
  } else {
    spdlog::info("bench-places: {} queries against {} spheres: top-1 {:.1f}%, top-5 {:.1f}%, best candidate {:.2f} m "
                 "(median), {:.1f} ms per place query",
                 n, rec->spheres(), 100.0 * fig.top1, 100.0 * fig.top5, fig.best_candidate_error_m_median,
                 fig.place_ms_median);
    if (!no_reloc) {
      spdlog::info("relocalisation: {:.1f}% within {} m / {} deg ({:.1f}% reported, {} wrong), median {:.1f} ms with "
                   "the defaults ({:.1f} ms pre-ranked, spheres decoded), errors {:.3f} m / {:.2f} deg (median of the "
                   "reported)",
                   100.0 * fig.reloc_success, success_m, success_deg, 100.0 * fig.reloc_reported_ok,
                   fig.reloc_wrong_count, fig.reloc_ms_median, fig.reloc_ms_median_preranked,
                   fig.reloc_position_error_m_median, fig.reloc_rotation_error_deg_median);
    }
    if (oracle) {
      spdlog::info("verifier from the true nearest sphere ({:.2f} m away, median) at the true heading: {:.1f}% within "
                   "{} m / {} deg ({:.1f}% reported ok), errors {:.3f} m / {:.2f} deg (median)",
                   fig.oracle_start_distance_m_median, 100.0 * fig.oracle_success, success_m, success_deg,
                   100.0 * fig.oracle_reported_ok, fig.oracle_position_error_m_median, fig.oracle_rotation_error_deg_median);
    }
  }
  return 0;
}

}  // namespace spheremap::cli
