#pragma once
// Shared pieces of the CLI: logging set-up, progress display, status reporting, JSON output.

#include <chrono>
#include <filesystem>
#include <optional>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "localizer/reference.h"
#include "localizer/run_io.h"
#include "mapstore/geodesy.h"
#include "mapstore/map_store.h"
#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::cli {

// Logs to stderr; `verbose` adds debug messages, `quiet` keeps only errors.
void SetupLogging(bool verbose, bool quiet);

// The flags every command takes: --json (its figures as JSON on stdout), -v/--verbose (debug
// logs), -q/--quiet (errors only).
struct CommonFlags {
  bool json = false, verbose = false, quiet = false;
};
// Adds them to `app` (`flags` must outlive its parsing); `json_help` says what --json prints, and
// an empty one leaves --json out (a command that prints no figures).
void AddCommonFlags(CLI::App& app, CommonFlags* flags, const std::string& json_help = "print JSON on stdout");
// After parsing: the log level the flags ask for; with `json_quiets`, --json also keeps info logs
// off (a command whose JSON is read by a program beside its log).
void SetupLogging(const CommonFlags& flags, bool json_quiets = false);

// Reports a failed status on stderr and returns the exit code for it (1; 2 for bad arguments).
int Fail(const Status& status, const std::string& what);

// A progress bar on stderr when it is a terminal, else a line every 10% of a stage, with the
// stage's and the command's elapsed time (shown in --json runs too: stdout stays the JSON).
class ProgressBar {
 public:
  explicit ProgressBar(bool enabled = true) : enabled_(enabled) {}
  ~ProgressBar();
  void Update(const std::string& stage, int done, int total);

 private:
  bool enabled_;
  std::string stage_;
  int last_decile_ = -1;
  bool drawn_ = false;
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();        // of the stage
  const std::chrono::steady_clock::time_point begun_ = std::chrono::steady_clock::now();  // of the command
};

// A --camera argument: "fx fy cx cy width height" or a path to an intrinsics.txt (either form of
// docs/CONVENTIONS.md). InvalidArgument otherwise. ParseIntrinsics gives the file's depth scale
// too (RunIntrinsics' default, TUM's 5000, for the inline form).
Result<localizer::RunIntrinsics> ParseIntrinsics(const std::string& text);
Result<CameraModel> ParseCamera(const std::string& text);

// Parses a pose argument 'tx ty tz qx qy qz qw' (TUM order); `flag` names it in errors.
Result<Pose> ParsePoseArg(const std::string& text, const std::string& flag);

// Sets the codecs of `encode` from the CLI names (--image-codec zstd|png|webp|jpeg|webp-lossy,
// --depth-codec lossless|inverse).
Status ApplyCodecNames(const std::string& image_codec, const std::string& depth_codec, localizer::EncodeOptions* encode);
// A run directory, or a `spheremap synth` output directory whose mapping/ run is meant.
std::filesystem::path MappingRunDir(const std::filesystem::path& input);
// Removes an existing map file (and its -wal/-shm) when `overwrite`, else AlreadyExists.
Status PrepareOutputMap(const std::string& path, bool overwrite);

// Creates a new map file at `path` (PrepareOutputMap first): name (empty = the file stem), tile
// size, the creating command and optionally the geodetic origin (the map frame is then ENU there).
Result<std::unique_ptr<mapstore::MapStore>> CreateOutputMap(const std::string& path, bool overwrite, const std::string& name,
                                                           double tile_size, const std::string& creator,
                                                           const std::optional<mapstore::Wgs84>& geodetic_origin = std::nullopt);
// Opens an existing map file or database map (postgresql://...?map=NAME; never creates one),
// read-only unless `writable`.
Result<std::unique_ptr<mapstore::MapStore>> OpenExistingMap(const std::string& path, bool writable = false);
// The check of a map argument: an existing file, or a postgresql:// URL (checked when opened).
CLI::Validator ExistingMap();

// Prints `j` pretty to stdout followed by a newline.
void PrintJson(const nlohmann::json& j);

// "LAT,LON,HEIGHT" (degrees, degrees, ellipsoidal metres) of a --geodetic-origin flag.
Result<mapstore::Wgs84> ParseWgs84Arg(const std::string& text, const std::string& flag);

// GNSS fixes in WGS84 ("stamp lat_deg lon_deg height_m" per line, '#' comments) as position priors
// in the map frame of `origin` (rotations identity: the builder uses their positions only, with
// --prior-position-sigma). InvalidArgument names the line of a malformed or out-of-range fix.
Result<std::vector<localizer::TimedPose>> ReadGnssPriors(const std::string& path, const mapstore::Wgs84& origin);

}  // namespace spheremap::cli

// Parses CLI11 options; on --help or a bad argument prints what CLI11 says and returns from the
// calling Run<Name> with 0 or 2.
#define SPHEREMAP_PARSE(app, argc, argv)     \
  do {                                       \
    try {                                    \
      (app).parse((argc), (argv));           \
    } catch (const CLI::ParseError& e) {     \
      return (app).exit(e) == 0 ? 0 : 2;     \
    }                                        \
  } while (false)
