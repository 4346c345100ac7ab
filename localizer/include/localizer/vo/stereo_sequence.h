#pragma once
// A rectified stereo sequence on disk, for stereo VO: a KITTI odometry directory
// (sequences/SS/image_0, image_1, calib.txt, times.txt; poses/SS.txt) or a run in the TUM layout
// with right.txt and stereo.txt (docs/CONVENTIONS.md; the synthetic query runs).

#include <filesystem>
#include <vector>

#include "localizer/eval.h"
#include "localizer/vo/stereo_vo.h"

namespace spheremap::localizer {

struct StereoSequence {
  StereoCamera camera;  // width / height 0 for KITTI until the first image is read
  std::vector<std::filesystem::path> left, right;
  std::vector<double> stamps;
  std::vector<TimedPose> ground_truth;  // T_world_left per pair, may be empty
};

// KITTI when `dir`/sequences exists, else a TUM-layout stereo run. NotFound / InvalidArgument
// with the file at fault.
Result<StereoSequence> OpenStereoSequence(const std::filesystem::path& dir);

}  // namespace spheremap::localizer
