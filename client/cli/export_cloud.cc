// spheremap export-cloud MAP.db [--box x0 y0 z0 x1 y1 z1 | --tile TX TY] --out cloud.drc|cloud.ply

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <fstream>

#include "cli_util.h"
#include "commands.h"
#include "mapstore/cloud.h"

namespace spheremap::cli {

int RunExportCloud(int argc, char** argv) {
  CLI::App app{"The spheres' 3-D points with colour, in the map frame (metres), as a Draco point cloud\n"
               "(.drc, positions quantised; the bound is printed) or a binary PLY (.ply). Without --box or\n"
               "--tile the whole map is exported."};
  app.name("spheremap export-cloud");
  std::string path, out;
  std::vector<double> box;
  std::vector<int> tile;
  mapstore::CloudOptions co;
  mapstore::DracoOptions dopt;
  CommonFlags flags;
  app.add_option("map", path, "map database")->required();
  app.add_option("--out", out, "output file, .drc or .ply")->required();
  app.add_option("--box", box, "x0 y0 z0 x1 y1 z1 (map frame, m)")->expected(6);
  app.add_option("--tile", tile, "TX TY")->expected(2);
  app.add_option("--level", co.level, "pyramid level of the depth used")->capture_default_str();
  app.add_option("--stride", co.stride, "keep every N-th pixel in x and y")->capture_default_str();
  app.add_option("--max-range", co.max_range, "drop points farther than this from their sphere (m)")->capture_default_str();
  app.add_option("--bits", dopt.position_bits, "Draco position quantisation bits")->capture_default_str();
  AddCommonFlags(app, &flags, "print a JSON summary on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  const std::string ext = std::filesystem::path(out).extension().string();
  if (ext != ".drc" && ext != ".ply") return Fail(absl::InvalidArgumentError("--out must end in .drc or .ply"), "export-cloud");
  if (!box.empty() && !tile.empty()) return Fail(absl::InvalidArgumentError("give --box or --tile, not both"), "export-cloud");
  auto store = OpenExistingMap(path);
  if (!store.ok()) return Fail(store.status(), "export-cloud " + path);
  Result<std::vector<SphereHeader>> spheres = absl::InternalError("unset");
  if (!tile.empty()) {
    spheres = (*store)->SpheresOfTile({tile[0], tile[1]});
  } else {
    Box3 b;
    if (!box.empty()) {
      b.min = {box[0], box[1], box[2]};
      b.max = {box[3], box[4], box[5]};
    }
    spheres = (*store)->SpheresInBox(b);
  }
  if (!spheres.ok()) return Fail(spheres.status(), "export-cloud");
  if (spheres->empty()) return Fail(absl::NotFoundError("no spheres in the selection"), "export-cloud");
  // Points relative to an origin keep float32 precise far from the map origin; the origin is
  // written beside the cloud. A tile's is the one GetTileCloud uses (its corner at z = 0), so the
  // two give the same points; a box's is the first sphere's position, rounded down.
  Eigen::Vector3d origin = spheres->front().pose.translation.array().floor();
  if (!tile.empty()) {
    auto t = (*store)->GetTile({tile[0], tile[1]});
    if (!t.ok()) return Fail(t.status(), "export-cloud --tile");
    origin = mapstore::TileCloudOrigin(*t);
  }
  mapstore::PointCloud cloud;
  for (const auto& h : *spheres) {
    Status st = mapstore::AppendSpherePoints(**store, h.id, co, origin, &cloud);
    if (!st.ok()) return Fail(st, "export-cloud sphere " + std::to_string(h.id));
  }
  double bound = 0;
  if (ext == ".drc") {
    auto enc = mapstore::EncodeDraco(cloud, dopt);
    if (!enc.ok()) return Fail(enc.status(), "export-cloud");
    std::ofstream f(out, std::ios::binary);
    f.write(enc->bytes.data(), static_cast<std::streamsize>(enc->bytes.size()));
    if (!f) return Fail(absl::UnavailableError("cannot write " + out), "export-cloud");
    bound = enc->max_position_error;
  } else {
    Status st = mapstore::WritePly(out, cloud);
    if (!st.ok()) return Fail(st, "export-cloud");
  }
  std::ofstream(out + ".origin.txt") << "# map-frame origin (m) to add to every point of " << out << "\n"
                                     << origin.x() << ' ' << origin.y() << ' ' << origin.z() << "\n";
  spdlog::info("export-cloud: {} points from {} spheres -> {} (origin {} {} {}{})", cloud.size(), spheres->size(), out,
               origin.x(), origin.y(), origin.z(),
               ext == ".drc" ? fmt::format(", quantisation error <= {:.4f} m per axis", bound) : std::string());
  if (flags.json) {
    PrintJson({{"points", cloud.size()}, {"spheres", spheres->size()}, {"out", out},
               {"origin", {origin.x(), origin.y(), origin.z()}}, {"max_position_error_m", bound}});
  }
  return 0;
}

}  // namespace spheremap::cli
