// spheremap train-places MAP.db [--epochs N] [--group-tiles G] [--force] [--index-only] [--json]
// Learned place recognition as part of map building (localizer/places/place_training.h): a small
// network per group of tiles, trained on views rendered from the group's spheres, stored with its
// sphere index in the map. Groups whose tiles did not change are left as they are.

#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "cli_util.h"
#include "commands.h"
#include "localizer/places/place_training.h"

namespace spheremap::cli {

namespace {

// "x,y,z;x,y,z" (or "none") to offsets.
Result<std::vector<Eigen::Vector3d>> ParseOffsets(const std::string& text) {
  std::vector<Eigen::Vector3d> out;
  if (text == "none") return out;
  std::stringstream all(text);
  std::string item;
  while (std::getline(all, item, ';')) {
    std::stringstream one(item);
    Eigen::Vector3d v;
    char c1 = 0, c2 = 0;
    if (!(one >> v.x() >> c1 >> v.y() >> c2 >> v.z()) || c1 != ',' || c2 != ',' || !(one >> std::ws).eof() ||
        !v.allFinite() || v.norm() > 20) {
      return absl::InvalidArgumentError("'" + item + "' is not an offset x,y,z in metres (at most 20 m)");
    }
    out.push_back(v);
  }
  if (out.empty() || out.size() > 16) return absl::InvalidArgumentError("1 to 16 offsets, or \"none\"");
  return out;
}

}  // namespace

int RunTrainPlaces(int argc, char** argv) {
  CLI::App app{"Train the map's place recognition (a small CNN per group of tiles) and store it in the map."};
  app.name("spheremap train-places");
  std::string path;
  localizer::places::TrainPlacesOptions o;
  bool no_offsets = false;
  CommonFlags flags;
  app.add_option("map_file", path, "map database (written: artifacts places/...)")->required()->check(ExistingMap());
  app.add_option("--epochs", o.train.epochs, "training epochs per group")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--views", o.train.views_per_class, "augmented views per place and epoch")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--channels", o.train.net.base_channels, "channels of the first block (doubled per block)")
      ->capture_default_str()
      ->check(CLI::Range(4, 128));
  const std::map<std::string, localizer::places::PlaceHead> heads = {{"spatial", localizer::places::PlaceHead::kSpatial},
                                                                      {"mean", localizer::places::PlaceHead::kMeanPool}};
  app.add_option("--head", o.train.net.head,
                 "embedding head: spatial (the last feature map's cells, flattened) or mean (global average pool; default)")
      ->transform(CLI::CheckedTransformer(heads, CLI::ignore_case));
  app.add_option("--heading-sectors", o.heading_sectors, "classes per place: sectors of the world heading a view looks along")
      ->capture_default_str()
      ->check(CLI::Range(1, 36));
  app.add_option("--min-fov", o.sampling.min_fov_deg, "narrowest training field of view (deg)")->capture_default_str();
  app.add_option("--max-fov", o.sampling.max_fov_deg, "widest training field of view (deg)")->capture_default_str();
  app.add_option("--place-radius", o.place_radius, "spheres within this many metres are one place (class)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--group-tiles", o.group_tiles, "a model per G x G tiles")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--max-minutes", o.train.max_seconds, "stop training a group after this long (0: no limit)")
      ->transform([](std::string s) { return std::to_string(std::stod(s) * 60); });
  app.add_option("--threads", o.train.threads, "threads")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--seed", o.train.seed, "random seed")->capture_default_str();
  app.add_flag("--no-offsets", no_offsets, "train on the spheres' own views only (no synthesised side views)");
  app.add_option("--signature-yaws", o.signature_yaws, "appearance signatures per viewpoint (0: none)")
      ->capture_default_str()
      ->check(CLI::Range(0, 360));
  std::string signature_offsets;
  app.add_option("--signature-offsets", signature_offsets,
                 "viewpoints synthesised for the signatures, sphere frame (x right, y down, z forward; metres): "
                 "\"x,y,z;x,y,z...\" (\"none\": the centre only); default \"-3,0.7,0;-1.2,0.6,0\"");
  app.add_flag("--force", o.force, "retrain every group, changed or not");
  app.add_flag("--index-only", o.index_only, "no training: describe changed groups' spheres with their stored model");
  AddCommonFlags(app, &flags, "print the report as JSON");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags, /*json_quiets=*/true);
  if (no_offsets) o.offsets.clear();
  if (!signature_offsets.empty()) {
    auto offsets = ParseOffsets(signature_offsets);
    if (!offsets.ok()) return Fail(offsets.status(), "train-places --signature-offsets");
    o.signature_offsets = *offsets;
  }
  auto store = OpenExistingMap(path, true);
  if (!store.ok()) return Fail(store.status(), "train-places " + path);
  ProgressBar bar(!flags.quiet);  // on stderr, --json runs too
  auto rep = localizer::places::TrainPlaces(**store, o, [&](const std::string& s, int d, int t) { bar.Update(s, d, t); });
  if (!rep.ok()) return Fail(rep.status(), "train-places");
  nlohmann::json j;
  j["spheres"] = rep->spheres;
  j["seconds"] = rep->seconds;
  j["model_bytes"] = rep->model_bytes;
  j["index_bytes"] = rep->index_bytes;
  int trained = 0;
  for (const auto& g : rep->groups) {
    trained += g.trained;
    j["groups"].push_back({{"name", g.name},
                           {"spheres", g.spheres},
                           {"places", g.places},
                           {"trained", g.trained},
                           {"described", g.described},
                           {"unchanged", g.unchanged},
                           {"epochs", g.train.epochs},
                           {"images", g.train.images},
                           {"train_accuracy", g.train.last_epoch_accuracy},
                           {"train_seconds", g.train.seconds},
                           {"view_seconds", g.train.view_seconds},
                           {"prepare_seconds", g.prepare_seconds},
                           {"describe_seconds", g.describe_seconds},
                           {"loss", g.train.last_epoch_loss},
                           {"stopped_by_time", g.train.stopped_by_time},
                           {"seconds", g.seconds}});
  }
  if (flags.json) {
    PrintJson(j);
  } else {
    for (const auto& g : rep->groups) {
      spdlog::info("group {}: {} spheres in {} places, {}{}", g.name, g.spheres, g.places,
                   g.unchanged ? "unchanged" : g.trained ? "trained" : g.described ? "re-described" : "skipped (one sphere)",
                   g.trained ? fmt::format(" ({} epochs, {} views, training accuracy {:.2f}, {:.1f} s)", g.train.epochs,
                                           g.train.images, g.train.last_epoch_accuracy, g.seconds)
                             : "");
    }
    spdlog::info("train-places: {} spheres in {} groups ({} trained), models {:.1f} MB, indices {:.1f} MB, {:.1f} s",
                 rep->spheres, rep->groups.size(), trained, rep->model_bytes / 1e6, rep->index_bytes / 1e6, rep->seconds);
  }
  return 0;
}

}  // namespace spheremap::cli
