#pragma once
// The demo's city, shared by `spheremap demo` and `spheremap bench-stream`: the synthetic world
// (a loop mapped once, query runs on other paths) and its map built by the real builder (dense
// spherical odometry, MAD key spheres, loop closure, Ceres pose graph). The first sphere's pose is
// the mapping run's first ground-truth pose (a surveyed origin), so the map frame is the world
// frame; the roll/pitch of the rig's simulated GNSS-aided INS (synth/ins.h) are tilt priors.

#include <filesystem>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "localizer/progress.h"
#include "localizer/synth/runs.h"

namespace spheremap::cli {

struct DemoCityOptions {
  localizer::synth::SynthOptions synth;  // mapping.height is set to mapping.width / 2
  double query_length = 200;             // metres the query runs drive
  bool ins_priors = true;                // the INS's roll/pitch as tilt priors (synth.ins: its errors)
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
