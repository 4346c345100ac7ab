// spheremap synth --out DIR --seed N ...

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "cli_util.h"
#include "commands.h"
#include "localizer/synth/runs.h"

namespace spheremap::cli {

int RunSynth(int argc, char** argv) {
  CLI::App app{"Generate the synthetic city: OUT/mapping (equirectangular RGB-D spheres along a loop route)\n"
               "and OUT/query* (a pinhole RGB-D + stereo camera on another path, other lighting, traffic)."};
  app.name("spheremap synth");
  localizer::synth::SynthOptions o;
  std::string out;
  bool no_overtake = false, no_traffic = false;
  CommonFlags flags;
  app.add_option("--out", out, "output directory")->required();
  app.add_option("--seed", o.world.seed, "city seed")->capture_default_str();
  app.add_option("--blocks-x", o.world.route_blocks_x, "blocks enclosed by the loop along x")->capture_default_str();
  app.add_option("--blocks-y", o.world.route_blocks_y, "blocks enclosed by the loop along y")->capture_default_str();
  app.add_option("--block-pitch", o.world.block_pitch, "street spacing (m)")->capture_default_str();
  app.add_option("--sphere-width", o.mapping.width, "sphere width (height = width / 2)")->capture_default_str();
  app.add_option("--spacing", o.mapping.spacing, "metres between spheres")->capture_default_str();
  app.add_option("--overlap", o.mapping.overlap, "metres driven past the start (loop closure)")->capture_default_str();
  app.add_option("--mapping-length", o.mapping.length, "metres mapped from the start (0 = the loop + overlap)")
      ->capture_default_str();
  app.add_flag("--mapping-traffic", o.mapping.traffic, "moving cars and pedestrians in the mapping run too");
  app.add_option("--query-runs", o.query_runs, "number of query runs")->capture_default_str();
  app.add_option("--query-fps", o.query.fps, "query frame rate (Hz)")->capture_default_str();
  app.add_option("--query-speed", o.query.speed, "query speed (m/s)")->capture_default_str();
  app.add_option("--query-length", o.query.length, "metres driven by the query (0 = one loop)")->capture_default_str();
  app.add_option("--query-offset", o.query.offset, "query lane offset right of the centreline (m)")->capture_default_str();
  app.add_option("--query-depth-noise", o.query.inverse_depth_noise_sigma, "query inverse-depth noise (1/m)")
      ->capture_default_str();
  app.add_option("--baseline", o.query.stereo_baseline, "stereo baseline (m), 0 = no right images")->capture_default_str();
  app.add_flag("--no-overtake", no_overtake, "no overtaking manoeuvre");
  app.add_flag("--no-traffic", no_traffic, "no oncoming cars or pedestrians in the query");
  app.add_option("--threads", o.threads, "render threads")->capture_default_str();
  AddCommonFlags(app, &flags, "print a JSON summary on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  o.mapping.height = o.mapping.width / 2;
  o.query.overtake = !no_overtake;
  o.query.traffic = !no_traffic;
  ProgressBar bar(!flags.quiet);
  auto summary = localizer::synth::WriteSynthRuns(o, out, [&](const std::string& s, int d, int t) { bar.Update(s, d, t); });
  if (!summary.ok()) return Fail(summary.status(), "synth");
  spdlog::info("synth: {} spheres, {} query frames, route {:.0f} m, {:.1f} s -> {}", summary->spheres,
               summary->query_frames, summary->route_length_m, summary->seconds, out);
  if (flags.json) {
    PrintJson({{"spheres", summary->spheres},
               {"query_frames", summary->query_frames},
               {"route_length_m", summary->route_length_m},
               {"seconds", summary->seconds},
               {"out", out}});
  }
  return 0;
}

}  // namespace spheremap::cli
