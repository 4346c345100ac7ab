// spheremap export-geojson MAP.db --out map.geojson
// The map's spheres, graph edges and tiles as GeoJSON (RFC 7946) on the earth, through the map's
// geodetic origin (mapstore/geojson.h): for a GIS, a web map, a fleet dashboard.

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <fstream>

#include "cli_util.h"
#include "commands.h"
#include "mapstore/geojson.h"

namespace spheremap::cli {

int RunExportGeoJson(int argc, char** argv) {
  CLI::App app{"Write a map's spheres, edges and tiles as GeoJSON in WGS84 (needs the map's geodetic origin)."};
  app.name("spheremap export-geojson");
  std::string path, out;
  CommonFlags flags;
  app.add_option("map_file", path, "map (file or postgresql:// URL)")->required()->check(ExistingMap());
  app.add_option("--out", out, "GeoJSON file to write")->required();
  AddCommonFlags(app, &flags, "");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  auto store = OpenExistingMap(path);
  if (!store.ok()) return Fail(store.status(), "export-geojson " + path);
  auto text = mapstore::MapToGeoJson(**store);
  if (!text.ok()) return Fail(text.status(), "export-geojson");
  std::ofstream f(out, std::ios::binary);
  f << *text;
  if (!f) return Fail(absl::UnavailableError("cannot write " + out), "export-geojson --out");
  spdlog::info("export-geojson: {} bytes -> {}", text->size(), out);
  return 0;
}

}  // namespace spheremap::cli
