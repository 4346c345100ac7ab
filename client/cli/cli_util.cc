#include "cli_util.h"

#include "mapstore/pg_maps.h"

#include "localizer/run_io.h"

#include <map>
#include <sstream>

#include <unistd.h>

#include <cstdio>
#include <cmath>
#include <fstream>
#include <iostream>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

namespace spheremap::cli {

void SetupLogging(bool verbose, bool quiet) {
  auto logger = spdlog::stderr_color_mt("spheremap");
  spdlog::set_default_logger(logger);
  spdlog::set_pattern("%^[%H:%M:%S.%e %l]%$ %v");
  spdlog::set_level(quiet ? spdlog::level::err : verbose ? spdlog::level::debug : spdlog::level::info);
}

void AddCommonFlags(CLI::App& app, CommonFlags* flags, const std::string& json_help) {
  if (!json_help.empty()) app.add_flag("--json", flags->json, json_help);
  app.add_flag("-v,--verbose", flags->verbose, "debug logs on stderr");
  app.add_flag("-q,--quiet", flags->quiet, "errors only on stderr");
}

void SetupLogging(const CommonFlags& flags, bool json_quiets) {
  SetupLogging(flags.verbose, flags.quiet || (json_quiets && flags.json));
}

int Fail(const Status& status, const std::string& what) {
  spdlog::error("{}: {}", what, status.ToString());
  return absl::IsInvalidArgument(status) ? 2 : 1;
}

ProgressBar::~ProgressBar() {
  if (drawn_) std::fputc('\n', stderr);
}

void ProgressBar::Update(const std::string& stage, int done, int total) {
  if (!enabled_ || total <= 0) return;
  if (stage != stage_) {
    if (drawn_) std::fputc('\n', stderr);
    drawn_ = false;
    stage_ = stage;
    last_decile_ = -1;
    start_ = std::chrono::steady_clock::now();
  }
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double eta = done > 0 ? elapsed * (total - done) / done : 0;
  if (isatty(fileno(stderr))) {
    const int width = 30, filled = width * done / total;
    std::fprintf(stderr, "\r%-10s [%s%s] %d/%d  %.0fs, %.0fs left ", stage.c_str(), std::string(filled, '#').c_str(),
                 std::string(width - filled, '.').c_str(), done, total, elapsed, eta);
    std::fflush(stderr);
    drawn_ = true;
  } else {
    const int decile = 10 * done / total;
    if (decile != last_decile_) {
      last_decile_ = decile;
      // Straight to stderr: a --json run (whose log level is errors only) shows its progress too.
      const double all = std::chrono::duration<double>(std::chrono::steady_clock::now() - begun_).count();
      std::fprintf(stderr, "%s: %d/%d (%d%%), %.1f s (%.1f s since the start)\n", stage.c_str(), done, total,
                   100 * done / total, elapsed, all);
    }
  }
}

void PrintJson(const nlohmann::json& j) { std::cout << j.dump(2) << std::endl; }

Result<Pose> ParsePoseArg(const std::string& text, const std::string& flag) {
  std::istringstream in(text);
  double v[7];
  for (double& x : v) {
    if (!(in >> x)) return absl::InvalidArgumentError(flag + " needs 'tx ty tz qx qy qz qw'");
  }
  Pose p;
  p.translation = {v[0], v[1], v[2]};
  p.rotation = Eigen::Quaterniond(v[6], v[3], v[4], v[5]);
  if (!p.translation.allFinite() || !p.rotation.coeffs().allFinite() || std::abs(p.rotation.norm() - 1) > 1e-3) {
    return absl::InvalidArgumentError(flag + ": not finite or not a unit quaternion");
  }
  p.rotation.normalize();
  return p;
}

}  // namespace spheremap::cli

namespace spheremap::cli {

Status ApplyCodecNames(const std::string& image_codec, const std::string& depth_codec, localizer::EncodeOptions* encode) {
  const std::map<std::string, mapstore::Codec> image_codecs = {
      {"zstd", mapstore::Codec::kImageZstdFiltered}, {"png", mapstore::Codec::kImagePng},
      {"webp", mapstore::Codec::kImageWebpLossless}, {"jpeg", mapstore::Codec::kImageJpeg},
      {"webp-lossy", mapstore::Codec::kImageWebp}};
  auto it = image_codecs.find(image_codec);
  if (it == image_codecs.end()) return absl::InvalidArgumentError("unknown --image-codec " + image_codec);
  encode->image.codec = it->second;
  if (depth_codec == "lossless") {
    encode->depth.codec = mapstore::Codec::kDepthLosslessMm;
  } else if (depth_codec == "inverse") {
    encode->depth.codec = mapstore::Codec::kDepthInverse;
  } else {
    return absl::InvalidArgumentError("unknown --depth-codec " + depth_codec);
  }
  return absl::OkStatus();
}

std::filesystem::path MappingRunDir(const std::filesystem::path& input) {
  if (!std::filesystem::exists(input / "rgb.txt") && std::filesystem::exists(input / "mapping" / "rgb.txt")) {
    return input / "mapping";
  }
  return input;
}

Status PrepareOutputMap(const std::string& path, bool overwrite) {
  if (!std::filesystem::exists(path)) {
    // The folder it goes in is made as `mkdir -p` would (SQLite only says "unable to open").
    const std::filesystem::path parent = std::filesystem::path(path).parent_path();
    std::error_code ec;
    if (!parent.empty() && !std::filesystem::is_directory(parent)) std::filesystem::create_directories(parent, ec);
    if (ec) return absl::UnavailableError("cannot make the folder " + parent.string() + " of " + path + ": " + ec.message());
    return absl::OkStatus();
  }
  if (!overwrite) return absl::AlreadyExistsError(path + " exists (pass --overwrite to replace it)");
  for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(path + suffix);
  return absl::OkStatus();
}

Result<std::unique_ptr<mapstore::MapStore>> CreateOutputMap(const std::string& path, bool overwrite, const std::string& name,
                                                           double tile_size, const std::string& creator,
                                                           const std::optional<mapstore::Wgs84>& geodetic_origin) {
  SM_RETURN_IF_ERROR(PrepareOutputMap(path, overwrite));
  mapstore::Options o;
  o.map_name = name;
  o.tile_size = tile_size;
  o.creator = creator;
  if (geodetic_origin) {
    o.has_geodetic_origin = true;
    o.origin_lat_deg = geodetic_origin->lat_deg;
    o.origin_lon_deg = geodetic_origin->lon_deg;
    o.origin_alt_m = geodetic_origin->height_m;
  }
  o.error_if_exists = true;
  return mapstore::MapStore::Open(o, path);
}

CLI::Validator ExistingMap() {
  return CLI::Validator(
      [](std::string& v) -> std::string {
        if (mapstore::IsDatabaseUrl(v)) return "";
        return CLI::ExistingFile(v);
      },
      "MAP", "an existing map file or a postgresql:// URL");
}

Result<std::unique_ptr<mapstore::MapStore>> OpenExistingMap(const std::string& path, bool writable) {
  mapstore::Options o;
  o.read_only = !writable;
  o.create_if_missing = false;
  return mapstore::MapStore::Open(o, path);
}

Result<CameraModel> ParseCamera(const std::string& text) {
  SM_ASSIGN_OR_RETURN(localizer::RunIntrinsics intr, ParseIntrinsics(text));
  return intr.camera;
}

Result<localizer::RunIntrinsics> ParseIntrinsics(const std::string& text) {
  if (std::filesystem::is_regular_file(text)) return localizer::ReadIntrinsics(text);
  std::istringstream in(text);
  double fx, fy, cx, cy;
  int w, h;
  if (!(in >> fx >> fy >> cx >> cy >> w >> h)) {
    return absl::InvalidArgumentError("--camera: expected 'fx fy cx cy width height' or an intrinsics.txt, got '" + text + "'");
  }
  localizer::RunIntrinsics intr;
  intr.camera = CameraModel::Pinhole(w, h, fx, fy, cx, cy);
  if (!intr.camera.IsValid() || w > 4096 || h > 4096) {
    return absl::InvalidArgumentError("--camera: not a valid pinhole up to 4096 x 4096");
  }
  return intr;
}

Result<mapstore::Wgs84> ParseWgs84Arg(const std::string& text, const std::string& flag) {
  mapstore::Wgs84 g;
  char tail = 0;
  if (std::sscanf(text.c_str(), "%lf,%lf,%lf%c", &g.lat_deg, &g.lon_deg, &g.height_m, &tail) != 3) {
    return absl::InvalidArgumentError(flag + ": expected LAT,LON,HEIGHT (degrees, degrees, metres), got '" + text + "'");
  }
  if (Status st = mapstore::CheckWgs84(g); !st.ok()) return absl::InvalidArgumentError(flag + ": " + std::string(st.message()));
  return g;
}

Result<std::vector<localizer::TimedPose>> ReadGnssPriors(const std::string& path, const mapstore::Wgs84& origin) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError("cannot open " + path);
  SM_ASSIGN_OR_RETURN(mapstore::GeoFrame frame, mapstore::GeoFrame::Create(origin));
  std::vector<localizer::TimedPose> out;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    const size_t first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    double stamp = 0;
    mapstore::Wgs84 g;
    char tail = 0;
    if (std::sscanf(line.c_str(), "%lf %lf %lf %lf %c", &stamp, &g.lat_deg, &g.lon_deg, &g.height_m, &tail) != 4 ||
        !std::isfinite(stamp)) {
      return absl::InvalidArgumentError(path + ":" + std::to_string(n) + ": expected 'stamp lat_deg lon_deg height_m'");
    }
    auto p = frame.ToMap(g);
    if (!p.ok()) return absl::InvalidArgumentError(path + ":" + std::to_string(n) + ": " + std::string(p.status().message()));
    Pose pose;
    pose.translation = *p;
    out.push_back({stamp, pose});
  }
  if (out.empty()) return absl::InvalidArgumentError(path + ": no GNSS fix");
  return out;
}

}  // namespace spheremap::cli
