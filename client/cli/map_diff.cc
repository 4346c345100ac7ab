// spheremap map-diff OLD.db NEW.db [--apply] [--json]
// Compares a map with a re-mapped version of (part of) its area tile by tile; --apply writes the
// new map's changed and new tiles into OLD.db as one new revision (mapstore/map_diff.h).

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "cli_util.h"
#include "commands.h"
#include "mapstore/map_diff.h"

namespace spheremap::cli {

int RunMapDiff(int argc, char** argv) {
  CLI::App app{"Compare two maps of the same area tile by tile (same frame and tile size). With --apply, the\n"
               "tiles the new map changed or added replace the old map's, as one new revision of OLD."};
  app.name("spheremap map-diff");
  std::string old_path, new_path;
  double seam = 10;
  bool apply = false;
  CommonFlags flags;
  app.add_option("old_map", old_path, "the map to compare (and update with --apply)")->required()->check(CLI::ExistingFile);
  app.add_option("new_map", new_path, "the re-mapped area")->required()->check(CLI::ExistingFile);
  app.add_flag("--apply", apply, "write the changed and new tiles into the old map (one transaction)");
  app.add_option("--seam-distance", seam, "link added spheres to kept ones this close (m)")->capture_default_str();
  AddCommonFlags(app, &flags, "print JSON on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  auto old_map = OpenExistingMap(old_path, apply);
  if (!old_map.ok()) return Fail(old_map.status(), "map-diff " + old_path);
  auto new_map = OpenExistingMap(new_path);
  if (!new_map.ok()) return Fail(new_map.status(), "map-diff " + new_path);
  auto diff = mapstore::DiffMaps(**old_map, **new_map);
  if (!diff.ok()) return Fail(diff.status(), "map-diff");
  nlohmann::json tiles = nlohmann::json::array();
  std::map<std::string, int> counts;
  for (const auto& d : *diff) {
    ++counts[mapstore::TileChangeName(d.change)];
    tiles.push_back({{"tile", {d.key.tx, d.key.ty}},
                     {"change", mapstore::TileChangeName(d.change)},
                     {"old_spheres", d.old_spheres},
                     {"new_spheres", d.new_spheres}});
  }
  nlohmann::json j = {{"tiles", tiles}, {"counts", counts}};
  if (apply) {
    auto r = mapstore::ApplyNewTiles(**old_map, **new_map, *diff, seam);
    if (!r.ok()) return Fail(r.status(), "map-diff --apply");
    j["applied"] = {{"revision", r->revision}, {"tiles", r->tiles}, {"spheres_removed", r->spheres_removed},
                    {"spheres_added", r->spheres_added}, {"edges_added", r->edges_added}};
  }
  if (flags.json) {
    PrintJson(j);
  } else {
    for (const auto& d : *diff) {
      if (d.change == mapstore::TileChange::kSame) continue;
      std::printf("tile %4d %4d  %-8s  %lld -> %lld spheres\n", d.key.tx, d.key.ty, mapstore::TileChangeName(d.change),
                  static_cast<long long>(d.old_spheres), static_cast<long long>(d.new_spheres));
    }
    std::printf("%d same, %d changed, %d only in old, %d only in new\n", counts["same"], counts["changed"],
                counts["only_old"], counts["only_new"]);
    if (apply) {
      std::printf("applied: %d tiles, %d spheres removed, %d added, %d edges added -> revision %lld\n",
                  j["applied"]["tiles"].get<int>(), j["applied"]["spheres_removed"].get<int>(),
                  j["applied"]["spheres_added"].get<int>(), j["applied"]["edges_added"].get<int>(),
                  static_cast<long long>(j["applied"]["revision"].get<int64_t>()));
    }
  }
  return 0;
}

}  // namespace spheremap::cli
