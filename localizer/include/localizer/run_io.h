#pragma once
// Runs: directories of frames in the TUM RGB-D layout (docs/CONVENTIONS.md):
//   rgb.txt, depth.txt        "timestamp path" per line ('#' comments), paths relative to the run
//   groundtruth.txt           optional TUM trajectory "t tx ty tz qx qy qz qw" (T_world_camera)
//   intrinsics.txt            "fx fy cx cy width height depth_scale" (pinhole) or
//                             "equirectangular width height depth_scale"
//   right.txt, stereo.txt     optional right images of a stereo pair and "baseline B" (metres)
// Depth files: 16-bit PNG (value / depth_scale = metres) or 32-bit float EXR (value in the run's
// units; >= 1e9 or <= 0 = unknown).
// Thread-safety: free functions, reentrant.

#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "mapstore/status.h"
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

// Image loading. RGB (3 channels, R G B; grey images in all three) from any format OpenCV reads;
// 8-bit RGB and grey PNGs (and LoadDepth's 16-bit grey ones) through a faster reader over
// libdeflate (png_reader.h). A corrupt
// or truncated PNG is a DataLoss error naming the file.
Result<ImageU8> LoadRgb(const std::filesystem::path& path);
// One frame's image as LoadRgb decodes it, with the file's bytes as read (PNG/JPEG): for a
// client that sends the frame on (a relocalisation request) without reading or encoding it again.
struct FrameImage {
  ImageU8 rgb;
  std::string encoded;
};
Result<FrameImage> LoadFrameImage(const std::filesystem::path& path);
// A frame's image as a query takes it, owning nothing: the pixels and, when the caller has them,
// the bytes they were decoded from (empty otherwise: a client that sends the frame encodes it).
struct FrameView {
  FrameView(const ImageU8& pixels) : rgb(pixels) {}  // NOLINT: implicit, pixels alone
  FrameView(const FrameImage& f) : rgb(f.rgb), encoded(f.encoded) {}  // NOLINT: implicit
  const ImageU8& rgb;
  std::string_view encoded;
};
// The same from encoded bytes (PNG, JPEG, ...: a network request); InvalidArgument for bytes that
// do not decode or an image over `max_side` pixels on a side.
Result<ImageU8> DecodeRgb(std::string_view bytes, int max_side = 4096);
// Depth in metres: PNG16 / depth_scale, or EXR float as is; unknown -> 0.
Result<ImageF> LoadDepth(const std::filesystem::path& path, double depth_scale);
Status SaveRgbPng(const std::filesystem::path& path, const ImageU8& rgb);
// Writes depth as 16-bit PNG at depth_scale; values beyond 65535 / depth_scale become 0 (unknown).
Status SaveDepthPng(const std::filesystem::path& path, const ImageF& depth, double depth_scale);

// Grey value of an RGB image (ITU-R BT.601 weights, as OpenCV's RGB2GRAY).
ImageU8 ToGrey(const ImageU8& rgb);

}  // namespace spheremap::localizer
