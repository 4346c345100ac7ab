// spheremap relocalise --map MAP.db --image IMG --camera INTRINSICS [--json]
// spheremap relocalise --server ADDR --map NAME --image IMG --camera INTRINSICS [--json]
// A pose from one image and no prior: place candidates from the map's learned place recognition
// (on the server: the Relocalise RPC), verified and refined by dense registration here against
// the candidate spheres (fetched with GetSphere) (localizer/places/map_relocaliser.h).

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <fstream>
#include <sstream>

#include "core/image_io.h"
#include "cli_util.h"
#include "server_flags.h"
#include "client/map_client.h"
#include "localizer/reference.h"
#include "commands.h"
#include "client/remote_relocaliser.h"
#include "localizer/places/map_relocaliser.h"
#include "localizer/run_io.h"

namespace spheremap::cli {

int RunRelocalise(int argc, char** argv) {
  CLI::App app{"Relocalise one image against a map without a prior: learned place candidates, verified and\n"
               "refined by dense registration. Prints T_world_camera."};
  app.name("spheremap relocalise");
  std::string map, image_path, camera_str;
  int k = 5;
  CommonFlags flags;
  app.add_option("--map", map, "map database with place models (spheremap train-places), or its name on --server")
      ->required();
  ServerFlags sf;
  AddServerFlags(app, &sf, "spheremapd address: place candidates from the server (RankPlaces)");
  app.add_option("--image", image_path, "query image (any format OpenCV reads)")->required()->check(CLI::ExistingFile);
  app.add_option("--camera", camera_str, "'fx fy cx cy width height' or an intrinsics.txt")->required();
  std::string depth_path;
  double depth_scale = 0;
  app.add_option("--depth", depth_path,
                 "the image's depth (an RGB-D camera: 16-bit PNG or float EXR, the image's size): the refinement "
                 "registers it too")
      ->check(CLI::ExistingFile);
  auto* scale_opt = app.add_option("--depth-scale", depth_scale,
                                   "--depth: PNG value per metre (default: the --camera intrinsics.txt's, else TUM's 5000)")
                        ->check(CLI::PositiveNumber);
  app.add_option("--k", k, "place candidates verified")->capture_default_str()->check(CLI::Range(1, 50));
  double max_tilt_deg = localizer::places::MapRelocaliseOptions().max_tilt_from_level * 180 / M_PI;
  app.add_option("--max-tilt", max_tilt_deg,
                 "refuse a pose tilted more than this from level (deg; a camera mounted pitched needs more)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  AddCommonFlags(app, &flags, "print the result as JSON");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags, /*json_quiets=*/true);
  auto intrinsics = ParseIntrinsics(camera_str);
  if (!intrinsics.ok()) return Fail(intrinsics.status(), "relocalise");
  const CameraModel& camera = intrinsics->camera;
  auto image = LoadFrameImage(image_path);  // pixels, and the bytes sent to a server
  if (!image.ok()) return Fail(image.status(), "relocalise --image");
  if (!depth_path.empty()) {
    auto depth = LoadDepth(depth_path, scale_opt->count() > 0 ? depth_scale : intrinsics->depth_scale);
    if (!depth.ok()) return Fail(depth.status(), "relocalise --depth");
    image->depth = std::move(*depth);
  }
  localizer::places::MapRelocaliseOptions o;
  o.query.k = k;
  o.max_tilt_from_level = max_tilt_deg * M_PI / 180;
  Result<localizer::places::MapRelocaliseResult> r = absl::UnknownError("not run");
  if (!sf.server.empty()) {
    client::ClientOptions co;
    ApplyServerFlags(sf, &co);
    co.map = map;
    auto client = client::MapClient::Connect(co);
    if (!client.ok()) return Fail(client.status(), "relocalise --server");
    client::RemoteRelocaliser remote(**client, o);
    r = remote.Relocalise(*image, camera);
  } else {
    auto store = OpenExistingMap(map);
    if (!store.ok()) return Fail(store.status(), "relocalise --map");
    auto places = localizer::places::PlaceRecognizer::Load(**store);
    if (!places.ok()) return Fail(places.status(), "relocalise");
    localizer::places::MapRelocaliser reloc(**store, *places);
    r = reloc.Relocalise(*image, camera, o);
  }
  if (!r.ok()) return Fail(r.status(), "relocalise");
  const Pose p = r->T_world_camera.ToPose();
  nlohmann::json j;
  j["ok"] = r->ok;
  if (!r->ok) j["message"] = r->message;
  j["used_depth"] = r->used_depth;
  for (const auto& c : r->candidates) {
    j["candidates"].push_back({{"sphere", c.sphere}, {"score", c.score}, {"yaw_deg", c.yaw * 180 / M_PI}, {"group", c.group}});
  }
  if (r->best >= 0) {
    j["sphere"] = r->sphere;
    j["pose"] = {p.translation.x(), p.translation.y(), p.translation.z(),
                 p.rotation.x(),    p.rotation.y(),    p.rotation.z(), p.rotation.w()};
    j["residual_mad"] = r->registration.residual_mad;
    j["inlier_ratio"] = r->registration.inlier_ratio;
    j["correlation"] = r->correlation;  // the verification's (MapRelocaliseOptions::min_correlation)
  }
  j["place_ms"] = r->place_ms;
  j["load_ms"] = r->load_ms;
  j["verify_ms"] = r->verify_ms;
  if (flags.json) {
    PrintJson(j);
  } else if (r->ok) {
    const std::string line = localizer::FormatTumLine({0.0, p});
    std::printf("%s\n", line.substr(line.find(' ') + 1).c_str());  // the pose without a time stamp
    spdlog::info("relocalise: sphere {} (candidate {} of {}), inliers {:.0f}%, correlation {:.2f}, {:.1f} ms places + "
                 "{:.1f} ms registration",
                 r->sphere, r->best + 1, r->candidates.size(), 100 * r->registration.inlier_ratio, r->correlation,
                 r->place_ms, r->verify_ms);
  } else {
    spdlog::error("relocalise: no pose: {}", r->message);
  }
  return r->ok ? 0 : 1;  // no pose: a failure (the README's exit codes), the reason logged above
}

}  // namespace spheremap::cli
