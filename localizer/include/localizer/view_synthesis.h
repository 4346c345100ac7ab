#pragma once
// Novel view synthesis from augmented spheres (Meilland et al. 2015, 6.3.2): a photo-realistic
// pinhole (or spherical) view at any pose, by forward-warping the nearest sphere's RGB-D pixels into
// the virtual camera with a z-buffer; each sphere pixel covers the footprint its solid angle
// projects to (so near surfaces leave no cracks). Holes the first sphere leaves (disocclusions,
// what it never saw) are filled from the next ones, in order.
// Thread-safety: a free function, reentrant.

#include <vector>

#include "localizer/reference.h"
#include "core/se3.h"
#include "mapstore/map_store.h"
#include "core/status.h"

namespace spheremap::localizer {

struct ViewSource {
  const PreparedSphere* sphere = nullptr;  // needs rgb (keep_rgb) and level-0 depth; not owned
  SE3d T_world_sphere;
};

struct RenderViewOptions {
  // Largest splat half-width in pixels (a sphere pixel seen from close covers many). Default 3.
  int max_splat_radius = 3;
  // A splat replaces what a pixel holds only when it is nearer by this fraction (a sample's own
  // centre pixel: when it is nearer at all), so footprints do not eat into nearer edges. Default 2%.
  double depth_tolerance = 0.02;
};

struct RenderedView {
  ImageU8 rgb;              // 3 channels; holes are black
  ImageF depth;             // the camera's depth convention (z for pinholes), 0 in holes
  std::vector<int> filled;  // pixels filled by each source, in order
  double coverage = 0;      // fraction of pixels filled
};

// Renders `camera` at T_world_camera from `sources` (nearest first). InvalidArgument for a
// source without RGB or depth, or an invalid camera.
Result<RenderedView> RenderView(const std::vector<ViewSource>& sources, const CameraModel& camera,
                                const SE3d& T_world_camera, const RenderViewOptions& options = {});

// The same from a map: the `spheres` nearest spheres within `max_distance` of the camera (decoded
// from the store), nearest first. NotFound when no sphere is that near. `used` (optional) gets the
// ids of the spheres drawn.
Result<RenderedView> RenderViewFromMap(mapstore::MapStore& store, const CameraModel& camera, const SE3d& T_world_camera,
                                       int spheres = 2, double max_distance = 20.0,
                                       std::vector<SphereId>* used = nullptr, const RenderViewOptions& options = {});

}  // namespace spheremap::localizer
