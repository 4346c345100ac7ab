#pragma once
// The synthetic world: a deterministic, seeded procedural city at metric scale (street grid with
// textured facades, asphalt with markings, kerbs, poles, trees, parked cars) rendered by ray
// casting into equirectangular or pinhole RGB-D images with exact ground truth. Moving cars and
// pedestrians, global and local illumination change and sensor noise are options of a render.
//
// World frame: metric, right-handed, z up, ground at z = 0. Streets run along x and y at multiples
// of the block pitch. Thread-safety: a World is immutable after Generate; Render may be called
// from many threads at once.

#include <cstdint>
#include <memory>
#include <vector>

#include "localizer/synth/route.h"
#include "mapstore/types.h"

namespace spheremap::localizer::synth {

struct WorldOptions {
  uint32_t seed = 1;
  // Blocks enclosed by the loop route (the city has one more ring of blocks around them).
  int route_blocks_x = 2;
  int route_blocks_y = 1;
  double block_pitch = 80.0;   // street centreline spacing, metres
  double street_width = 20.0;  // kerb to kerb 14 m plus 3 m sidewalks each side
  double fillet_radius = 9.0;  // corner radius of the route
};

struct Lighting {
  double gain = 1.0;   // global illumination: out = gain * shaded + bias
  double bias = 0.0;
  double sun_azimuth_deg = 135.0;
  double sun_elevation_deg = 50.0;
  double ambient = 0.45;         // fraction of light that is not directional
  double cloud_shadow = 0.0;     // local illumination change: 0 = none, 1 = full-strength shadows
  Eigen::Vector2d cloud_offset = Eigen::Vector2d::Zero();  // shifts the cloud pattern (metres)
};

// A car driving along the route at a lateral offset (positive = right of the centreline).
struct MovingCar {
  double s0 = 0;        // arc length at time 0
  double speed = 10;    // m/s along the route; negative drives against the route's direction
  double offset = 0;    // metres to the right of the centreline
  Eigen::Vector3f colour = {0.6f, 0.1f, 0.1f};
};

// A pedestrian walking back and forth between two points.
struct Pedestrian {
  Eigen::Vector2d a = Eigen::Vector2d::Zero(), b = Eigen::Vector2d::Zero();
  double speed = 1.3;  // m/s
  double phase = 0;    // metres along the walk at time 0
  Eigen::Vector3f colour = {0.2f, 0.3f, 0.6f};
};

struct Traffic {
  std::vector<MovingCar> cars;
  std::vector<Pedestrian> pedestrians;
};

struct RenderOptions {
  Lighting lighting;
  const Traffic* traffic = nullptr;  // moving objects, or none; not owned
  double time = 0;                   // seconds, positions the moving objects
  double intensity_noise_sigma = 0;  // Gaussian noise on each 8-bit channel
  double inverse_depth_noise_sigma = 0;  // Gaussian noise on 1/depth (1/m), stereo-like
  uint32_t noise_seed = 0;
  double max_range = 500;            // metres; farther surfaces are not rendered (depth 0)
  int threads = 2;
};

struct Rendered {
  ImageU8 rgb;   // 3 channels
  ImageF depth;  // range (sphere) or z-depth (pinhole), metres, 0 = sky / unknown
};

class World {
 public:
  static std::shared_ptr<const World> Generate(const WorldOptions& options);
  ~World();

  // Renders the camera at T_world_camera (camera frame: x right, y down, z forward).
  Rendered Render(const Pose& T_world_camera, const CameraModel& camera, const RenderOptions& options) const;

  // Distance along the unit ray (world frame) to the first surface, or a negative value.
  double Cast(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, const RenderOptions& options) const;

  const WorldOptions& options() const { return options_; }
  // The loop around the route blocks along the street centrelines, counter-clockwise.
  const Route& route() const { return route_; }
  size_t primitive_count() const;

  // Pose of a vehicle-mounted camera looking forward along the route at arc length s, lateral
  // offset `offset` (right positive), height `height`, with an extra yaw (radians, left positive).
  Pose VehiclePose(double s, double offset, double height, double yaw = 0) const;
  // Pose looking along `heading` at `position` (camera z forward, y down).
  static Pose CameraPose(const Eigen::Vector3d& position, double heading);

  struct Scene;  // internal

 private:
  explicit World(const WorldOptions& o);
  WorldOptions options_;
  Route route_;
  std::unique_ptr<Scene> scene_;
};

}  // namespace spheremap::localizer::synth
