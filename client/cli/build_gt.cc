// spheremap build-gt --input RUN_DIR --out MAP.db

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <filesystem>

#include "cli_util.h"
#include "commands.h"
#include "localizer/mapping/build_gt.h"

namespace spheremap::cli {

int RunBuildGt(int argc, char** argv) {
  CLI::App app{"Make a map from a run with known poses (groundtruth.txt): one sphere per frame with its\n"
               "pyramid, saliency order and salient-only level, odometry edges with the known relative poses.\n"
               "INPUT may be a run or a `spheremap synth` output directory (its mapping/ run is used)."};
  app.name("spheremap build-gt");
  std::string input, out, name, image_codec = "zstd", depth_codec = "lossless";
  localizer::BuildGtOptions o;
  double tile_size = 50;
  bool overwrite = false;
  CommonFlags flags;
  app.add_option("--input", input, "run directory (TUM layout) or synth output")->required();
  app.add_option("--out", out, "map database to create")->required();
  app.add_option("--name", name, "map name (default: the file stem)");
  app.add_option("--tile-size", tile_size, "tile size (m)")->capture_default_str();
  app.add_option("--levels", o.reference.levels, "pyramid levels")->capture_default_str();
  app.add_option("--max-salient", o.reference.max_salient, "saliency order length per level, finest first (the last repeats)")->capture_default_str();
  app.add_option("--salient-points", o.reference.salient_points, "points of the salient level at level 0 (half as many per coarser level; 0 = none)")->capture_default_str();
  app.add_option("--stride", o.stride, "use every N-th frame")->capture_default_str();
  app.add_option("--min-spacing", o.min_spacing, "skip frames closer than this to the last sphere (m)")->capture_default_str();
  app.add_option("--image-codec", image_codec, "zstd | png | webp | jpeg | webp-lossy")->capture_default_str();
  app.add_option("--depth-codec", depth_codec, "lossless | inverse")->capture_default_str();
  app.add_option("--inverse-step", o.encode.depth.inverse_step, "inverse-depth step (1/m) of --depth-codec inverse")
      ->capture_default_str();
  app.add_option("--threads", o.threads, "frames prepared in parallel")->capture_default_str();
  app.add_flag("--overwrite", overwrite, "replace an existing map file");
  std::string geodetic_origin;
  app.add_option("--geodetic-origin", geodetic_origin,
                 "WGS84 LAT,LON,HEIGHT of the map frame's origin (the map frame is then east-north-up there)");
  AddCommonFlags(app, &flags, "print a JSON summary on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  std::optional<mapstore::Wgs84> origin;
  if (!geodetic_origin.empty()) {
    auto g = ParseWgs84Arg(geodetic_origin, "--geodetic-origin");
    if (!g.ok()) return Fail(g.status(), "build-gt");
    origin = *g;
  }

  if (Status st = ApplyCodecNames(image_codec, depth_codec, &o.encode); !st.ok()) return Fail(st, "build-gt");
  const std::filesystem::path run_dir = MappingRunDir(input);
  auto run = localizer::OpenRun(run_dir);
  if (!run.ok()) return Fail(run.status(), "build-gt");
  auto store = CreateOutputMap(out, overwrite, name, tile_size, "spheremap build-gt", origin);
  if (!store.ok()) return Fail(store.status(), "build-gt");
  spdlog::info("build-gt: {} frames from {}", run->frames.size(), run_dir.string());
  ProgressBar bar(!flags.quiet);
  auto summary = localizer::BuildMapFromGroundTruth(*run, **store, o, [&](const std::string& s, int d, int t) { bar.Update(s, d, t); });
  if (!summary.ok()) return Fail(summary.status(), "build-gt");
  spdlog::info("build-gt: {} spheres, {} edges, {:.1f} MB of blobs in {:.1f} s -> {}", summary->spheres, summary->edges,
               summary->bytes / 1e6, summary->seconds, out);
  if (flags.json) {
    PrintJson({{"spheres", summary->spheres}, {"edges", summary->edges}, {"blob_bytes", summary->bytes},
               {"seconds", summary->seconds}, {"out", out}});
  }
  return 0;
}

}  // namespace spheremap::cli
