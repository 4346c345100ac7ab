#pragma once
// The images place recognition sees (Bag et al., "learned place recognition", training views):
// small pinhole crops of an augmented sphere seen from its centre at any heading, pitch and field
// of view, the paper's photometric and weather augmentations, and the same small format made
// from a query camera's image so that training and query pixels match.
// Thread-safety: free functions, reentrant; the random generator is the caller's.

#include <random>

#include <Eigen/Core>

#include <memory>

#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::localizer::places {

// The network's input: `kViewWidth` x `kViewHeight` RGB (4:3).
inline constexpr int kViewWidth = 64;
inline constexpr int kViewHeight = 48;

// A pinhole view from a sphere's centre: turned by `yaw` about the sphere's y (down) axis (positive
// yaw turns from +z towards +x), tilted by `pitch` about the camera's x axis (positive looks down),
// rolled by `roll` about its z axis; `hfov_deg` horizontal field of view.
struct ViewDirection {
  double yaw = 0, pitch = 0, roll = 0;  // radians
  double hfov_deg = 70;
};
// R_sphere_camera of a view (columns: the camera's x, y, z in the sphere frame).
Eigen::Matrix3d ViewRotation(const ViewDirection& d);

// The equirectangular image views are cut from, reduced once to about 2 view pixels per degree
// (`width` columns; RGB or grey, area-filtered). InvalidArgument for an empty image or a width < 64.
Result<ImageU8> ViewSource(const ImageU8& equirect, int width = 512);

// Renders a kViewWidth x kViewHeight view of `source` (from ViewSource), 2x2 supersampled and
// bilinear, wrapping in longitude. The output has the source's channels.
ImageU8 RenderSphereView(const ImageU8& source, const ViewDirection& d);

// The same view of many sources of one size, its sample positions computed once (the index
// renders the same yaws and fields of view of every sphere). Render() gives exactly
// RenderSphereView's pixels. Cheap to copy (the table is shared).
class ViewSampler {
 public:
  ViewSampler(const ViewDirection& d, int source_width, int source_height);
  bool fits(const ImageU8& source) const { return source.width == width_ && source.height == height_; }
  // A source of another size is rendered directly (RenderSphereView), at its cost.
  ImageU8 Render(const ImageU8& source) const;

 private:
  struct Taps;
  ViewDirection direction_;
  int width_, height_;
  std::shared_ptr<const Taps> taps_;
};

// A query camera's image in the network's format: the largest centred 4:3 crop, area-reduced.
// Equirectangular images are not accepted here (use RenderSphereView on them).
Result<ImageU8> QueryView(const ImageU8& image);

// The paper's augmentation of a training view, in place: gain, bias, gamma, colour cast, a soft
// shadow ramp, sensor noise and blur; with probability `weather`, synthetic rain (streaks and lost
// contrast) or snow (flakes and haze).
struct AugmentOptions {
  double weather = 0.3;  // probability of rain or snow (half each)
  double photometric = 1.0;  // scale of the photometric jitter (0 = none)
};
void Augment(ImageU8* view, std::mt19937* rng, const AugmentOptions& options = {});

// A random training direction: yaw uniform in [0, 2pi), pitch in +-`max_pitch` (radians), roll in
// +-`max_roll`, field of view uniform in [min_fov, max_fov] (the paper: 40-120 degrees).
struct DirectionSampling {
  double max_pitch = 0.15, max_roll = 0.05;
  double min_fov_deg = 40, max_fov_deg = 120;
};
ViewDirection SampleDirection(std::mt19937* rng, const DirectionSampling& s = {});

}  // namespace spheremap::localizer::places
