#pragma once
// The demo's city, shared by `spheremap demo` and `spheremap bench-stream`: the synthetic world
// (a loop mapped once, query runs on other paths) and its map built by the real builder (dense
// spherical odometry, MAD key spheres, loop closure, Ceres pose graph). The first sphere's pose is
// the mapping run's first ground-truth pose (a surveyed origin), so the map frame is the world
// frame; the rig's INS roll/pitch stand in as tilt priors (ground truth plus noise).

#include <filesystem>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "localizer/progress.h"
#include "localizer/synth/runs.h"

namespace spheremap::cli {

struct DemoCityOptions {
  localizer::synth::SynthOptions synth;  // mapping.height is set to mapping.width / 2
  double query_length = 200;             // metres the query runs drive
  double ins_tilt_deg = 0.05;            // noise of the tilt priors; 0 = none
  // The map's salient level: points per sector as a multiple of salient_points / sectors
  // (localizer::ReferenceOptions::salient_sector_density); 0 = the builder's default.
  double salient_density = 0;
};

// Writes dir/world (the runs) and builds dir/maps/city.db (map "city"; refuses to overwrite one).
// Returns the builder's figures: spheres, edges, loop_closures, drift_before_pct,
// drift_after_pct, map_ate_rmse_m, build_s.
Result<nlohmann::json> BuildDemoCity(DemoCityOptions options, const std::filesystem::path& dir,
                                     const localizer::Progress& progress);

}  // namespace spheremap::cli
