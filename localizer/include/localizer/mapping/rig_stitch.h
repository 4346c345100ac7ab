#pragma once
// Augmented spheres from a multi-camera RGB-D rig (Meilland et al. 2015, 4.3): every camera's
// pixels are lifted to 3-D with their depth, moved into the rig (sphere) frame by the camera's
// extrinsics T_rig_camera, and projected onto the equirectangular sphere with a z-buffer (range).
// Where cameras overlap, the samples on the nearest surface (within a depth tolerance) are
// blended, each weighted by its distance to its own image border (feathered seams).
//
// A rig run on disk (`spheremap build --input RIG_DIR` stitches it first):
//   RIG_DIR/rig.txt         "sphere WIDTH HEIGHT" and, per camera,
//                           "camera NAME fx fy cx cy width height depth_scale tx ty tz qx qy qz qw"
//                           (T_rig_camera, translation + unit quaternion)
//   RIG_DIR/NAME/           each camera's frames in the TUM layout (rgb.txt, depth.txt), frames
//                           associated across cameras by time stamp
//   RIG_DIR/groundtruth.txt optional T_world_rig trajectory
// Thread-safety: free functions, reentrant.

#include <filesystem>
#include <string>
#include <vector>

#include "localizer/progress.h"
#include "core/se3.h"
#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::localizer {

struct RigCamera {
  std::string name;
  CameraModel camera;  // pinhole
  double depth_scale = 1000;
  SE3d T_rig_camera;
};

struct RigView {
  const ImageU8* rgb = nullptr;   // 3 channels, the camera's size; not owned
  const ImageF* depth = nullptr;  // z-depth in metres, 0 = unknown; not owned
};

struct StitchOptions {
  double depth_tolerance = 0.03;  // samples within 3% of the nearest range blend. Default 0.03.
  int max_splat_radius = 2;       // pixels on the sphere one camera pixel may cover. Default 2.
};

struct Stitched {
  ImageU8 rgb;   // equirectangular, 3 channels
  ImageF depth;  // range in metres, 0 = no camera saw it
  double coverage = 0;
};

// Stitches one rig frame onto a sphere of `sphere` (equirectangular). InvalidArgument for sizes
// that do not match the cameras or a non-equirectangular target.
Result<Stitched> StitchRig(const std::vector<RigCamera>& cameras, const std::vector<RigView>& views,
                           const CameraModel& sphere, const StitchOptions& options = {});

struct RigRun {
  CameraModel sphere;
  std::vector<RigCamera> cameras;
};
Result<RigRun> ReadRigFile(const std::filesystem::path& rig_txt);

// Stitches every frame of a rig run directory into an equirectangular run in the TUM layout
// (docs/CONVENTIONS.md) at `out` (depth as 16-bit PNG at 1000 per metre), ground truth copied.
// Returns the number of frames written.
Result<int> StitchRigRun(const std::filesystem::path& rig_dir, const std::filesystem::path& out,
                         const StitchOptions& options = {}, const Progress& progress = nullptr);

}  // namespace spheremap::localizer
