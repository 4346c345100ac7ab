// spheremap render --map MAP.db --pose POSE --camera INTRINSICS --out view.png
// spheremap render --server ADDR --map NAME --pose POSE --camera INTRINSICS --out view.png
// A synthesised view (Meilland et al. 6.3.2) at any pose from the nearest spheres of a local map
// file, or from a served map through the RenderView RPC.

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/image_io.h"
#include "cli_util.h"
#include "server_flags.h"
#include "client/map_client.h"
#include "commands.h"
#include "localizer/run_io.h"
#include "localizer/view_synthesis.h"
#include "mapstore/map_store.h"

namespace spheremap::cli {

int RunRender(int argc, char** argv) {
  CLI::App app{"Synthesise the view of a camera at any pose from the nearest spheres of a map (local file, or a\n"
               "served map with --server). Holes of the nearest sphere are filled from the next ones."};
  app.name("spheremap render");
  std::string map, pose_str, camera_str, out;
  int spheres = 2;
  double max_distance = 20;
  CommonFlags flags;
  app.add_option("--map", map, "map database, or the map's name on --server")->required();
  ServerFlags sf;
  AddServerFlags(app, &sf, "spheremapd address: render on the server (RenderView)");
  app.add_option("--pose", pose_str, "T_world_camera 'tx ty tz qx qy qz qw' (map frame)")->required();
  app.add_option("--camera", camera_str, "'fx fy cx cy width height' or an intrinsics.txt")->required();
  app.add_option("--out", out, "PNG to write")->required();
  app.add_option("--spheres", spheres, "nearest spheres drawn")->capture_default_str()->check(CLI::Range(1, 8));
  app.add_option("--max-distance", max_distance, "use spheres within this distance (m)")->capture_default_str();
  AddCommonFlags(app, &flags, "print coverage and spheres as JSON");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  auto pose = ParsePoseArg(pose_str, "--pose");
  if (!pose.ok()) return Fail(pose.status(), "render");
  auto camera = ParseCamera(camera_str);
  if (!camera.ok()) return Fail(camera.status(), "render");
  double coverage = 0;
  std::vector<SphereId> used;
  if (!sf.server.empty()) {
    client::ClientOptions co;
    ApplyServerFlags(sf, &co);
    co.map = map;
    auto c = client::MapClient::Connect(co);
    if (!c.ok()) return Fail(c.status(), "render --server");
    auto r = (*c)->RenderView(*pose, *camera, spheres, max_distance);
    if (!r.ok()) return Fail(r.status(), "render: RenderView on " + sf.server);
    std::ofstream f(out, std::ios::binary);
    f << r->png;
    if (!f) return Fail(absl::UnavailableError("cannot write " + out), "render");
    coverage = r->coverage;
    used = r->spheres;
  } else {
    auto store = OpenExistingMap(map);
    if (!store.ok()) return Fail(store.status(), "render " + map);
    auto v = localizer::RenderViewFromMap(**store, *camera, SE3d::FromPose(*pose), spheres, max_distance, &used);
    if (!v.ok()) return Fail(v.status(), "render");
    if (Status st = SaveRgbPng(out, v->rgb); !st.ok()) return Fail(st, "render --out");
    coverage = v->coverage;
  }
  if (flags.json) {
    PrintJson({{"out", out}, {"coverage", coverage}, {"spheres", used}});
  } else {
    spdlog::info("render: {} ({:.1f}% of the pixels drawn from {} sphere(s))", out, 100 * coverage, used.size());
  }
  return 0;
}

}  // namespace spheremap::cli
