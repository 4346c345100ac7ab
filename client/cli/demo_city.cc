#include "demo_city.h"

#include <spdlog/spdlog.h>

#include <random>

#include "localizer/mapping/builder.h"
#include "localizer/run_io.h"
#include "mapstore/map_store.h"

namespace spheremap::cli {

namespace fs = std::filesystem;

Result<nlohmann::json> BuildDemoCity(DemoCityOptions options, const fs::path& dir, const localizer::Progress& progress) {
  localizer::synth::SynthOptions& so = options.synth;
  so.mapping.height = so.mapping.width / 2;
  so.query.length = options.query_length;
  std::error_code ec;
  fs::remove_all(dir / "world", ec);
  fs::create_directories(dir / "maps");
  spdlog::info("generating the synthetic city (seed {})", so.world.seed);
  SM_RETURN_IF_ERROR(localizer::synth::WriteSynthRuns(so, dir / "world", progress).status());

  SM_ASSIGN_OR_RETURN(localizer::Run mapping, localizer::OpenRun(dir / "world" / "mapping"));
  if (mapping.frames.empty() || !mapping.frames[0].ground_truth) {
    return absl::InternalError("the synthetic mapping run has no first ground-truth pose");
  }
  localizer::BuildOptions bo;
  bo.origin = *mapping.frames[0].ground_truth;
  // The rig's GNSS-aided INS gives roll and pitch (gravity): the poses synth's simulated unit
  // reported (mapping/ins.txt, localizer/synth/ins.h), as tilt-only priors (positions and heading
  // stay the builder's own). The builder's sigma is twice the unit's RMS: its errors are
  // correlated over minutes (a bias and a slow drift), the pose graph takes priors as independent.
  if (options.ins_priors) {
    SM_ASSIGN_OR_RETURN(bo.priors, localizer::ReadTumTrajectory(dir / "world" / "mapping" / "ins.txt"));
    bo.prior_tilt_sigma = 2 * so.ins.tilt.Rms();
  }
  if (options.salient_density > 0) bo.reference.salient_sector_density = options.salient_density;
  mapstore::Options mo;
  mo.map_name = "city";
  mo.creator = "spheremap demo";
  mo.error_if_exists = true;
  SM_ASSIGN_OR_RETURN(auto store, mapstore::MapStore::Open(mo, dir / "maps" / "city.db"));
  spdlog::info("building the map from {} spheres", mapping.frames.size());
  SM_ASSIGN_OR_RETURN(localizer::BuildSummary built, localizer::BuildMap(mapping, *store, bo, progress));
  spdlog::info("map of {} spheres, {} edges ({} of them loop closures; {} loops accepted, {} key spheres merged "
               "into older ones); drift {:.3f}% -> {:.3f}%",
               built.spheres, built.edges, built.loop_closure_edges, built.loop_closures, built.redundant_dropped,
               built.drift_before_pct, built.drift_after_pct);
  // loop_closures: the map's loop-closure edges (what inspect and the map picture show);
  // loops_accepted: the loops the builder verified, some of which joined spheres merged away.
  return nlohmann::json{{"spheres", built.spheres},
                        {"edges", built.edges},
                        {"loop_closures", built.loop_closure_edges},
                        {"loops_accepted", built.loop_closures},
                        {"redundant_merged", built.redundant_dropped},
                        {"drift_before_pct", built.drift_before_pct},
                        {"drift_after_pct", built.drift_after_pct},
                        {"map_ate_rmse_m", built.ate_rmse_m},
                        {"build_s", built.seconds}};
}

}  // namespace spheremap::cli
