#pragma once
// Runs: directories of frames in the TUM RGB-D layout (docs/CONVENTIONS.md):
//   rgb.txt, depth.txt        "timestamp path" per line ('#' comments), paths relative to the run
//   groundtruth.txt           optional TUM trajectory "t tx ty tz qx qy qz qw" (T_world_camera)
//   intrinsics.txt            "fx fy cx cy width height depth_scale" (pinhole) or
//                             "equirectangular width height depth_scale"
//   right.txt, stereo.txt     optional right images of a stereo pair and "baseline B" (metres)
// Depth files: 16-bit PNG (value / depth_scale = metres) or 32-bit float EXR (value in the run's
// units; >= 1e9 or <= 0 = unknown).
// Their images are read with core/image_io.h.
// Thread-safety: free functions, reentrant.

#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::localizer {

struct TimedPose {
  double stamp = 0;
  Pose pose;  // T_world_frame
};

// Reads a TUM trajectory; malformed lines are InvalidArgument with the line number.
Result<std::vector<TimedPose>> ReadTumTrajectory(const std::filesystem::path& path);
Status WriteTumTrajectory(const std::filesystem::path& path, const std::vector<TimedPose>& poses);
// Formats one TUM line (no newline), 9 significant digits for positions.
std::string FormatTumLine(const TimedPose& p);

struct RunIntrinsics {
  CameraModel camera;
  double depth_scale = 5000.0;  // PNG value per metre (TUM's default 5000)
};
// Parses intrinsics.txt (either form, '#' comments allowed).
Result<RunIntrinsics> ReadIntrinsics(const std::filesystem::path& path);
Status WriteIntrinsics(const std::filesystem::path& path, const RunIntrinsics& intr);

struct RunFrame {
  double stamp = 0;
  std::filesystem::path rgb;    // absolute
  std::filesystem::path depth;  // absolute, empty when no depth was associated
  std::filesystem::path right;  // absolute, empty without stereo
  std::optional<Pose> ground_truth;
};

struct Run {
  std::filesystem::path dir;
  RunIntrinsics intrinsics;
  std::vector<RunFrame> frames;
  bool has_ground_truth = false;
  double stereo_baseline = 0;  // metres; 0 without stereo
};

struct RunOptions {
  // Largest time difference when associating rgb, depth and ground truth (TUM's associate.py
  // default). Default: 0.02 s.
  double max_time_difference = 0.02;
  // Overrides intrinsics.txt when set (the CLI flag of the conventions).
  std::optional<RunIntrinsics> intrinsics;
};
Result<Run> OpenRun(const std::filesystem::path& dir, const RunOptions& options = {});

// The ground truth to score a run against: the TUM trajectory at `override_path` when it is not
// empty, else the run's groundtruth.txt, else an empty list.
Result<std::vector<TimedPose>> GroundTruthFor(const Run& run, const std::filesystem::path& override_path = {});

}  // namespace spheremap::localizer
