#pragma once
// A map file of real spheres for server and client tests: rendered from the synthetic world along
// its route (localizer/synth), prepared and encoded as the builder stores them, linked by
// odometry edges (and a loop closure from the last to the first when asked).

#include <filesystem>

#include "core/status.h"

namespace spheremap::testing {

struct SyntheticStreet {
  int spheres = 40;
  int width = 256;            // equirectangular width (height = width / 2)
  double spacing_m = 2.0;     // along the route, from 10 m
  double tile_size = 20.0;
  size_t salient_points = 4000;
  bool rgb = false;           // an RGB blob beside the reference channels
  bool loop_closure = false;  // an edge from the last sphere to the first
};

// Writes the map (ids 1..spheres, provenance "test/i") in one batch to a new file at `path`.
Status WriteSyntheticStreet(const std::filesystem::path& path, const SyntheticStreet& street = {});

}  // namespace spheremap::testing
