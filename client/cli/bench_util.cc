#include "bench_util.h"

#include <algorithm>
#include <cmath>

#include "mapstore/map_store.h"

namespace spheremap::cli {

void AddPlannerFlags(CLI::App& app, server::PlannerOptions* planner) {
  app.add_option("--sector-lead-s", planner->sector_lead_s,
                 "the server planner's seconds before the closest approach at which a held sphere gets the sectors the view turned to")
      ->capture_default_str()->check(CLI::Range(0.0, 60.0));
  app.add_option("--sector-add-slack-deg", planner->sector_add_slack_deg,
                 "the server planner's degrees by which the view that re-pushes a sector is narrower than the client's")
      ->capture_default_str()->check(CLI::Range(0.0, 90.0));
  app.add_option("--late-grace-s", planner->late_grace_s,
                 "the server planner's seconds after the closest approach at which a push counts as late (thinning)")
      ->capture_default_str()->check(CLI::Range(0.0, 10.0));
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(p * v.size()))];
}

Eigen::Vector3d StreetPosition(int64_t i, int64_t streets_per_axis) {
  const int64_t per_street = 50 * streets_per_axis;  // 2 m spacing over 100 m per block
  const int64_t street = i / per_street, along = i % per_street;
  const bool x_street = street % 2 == 0;
  const double fixed = 100.0 * (street / 2), run = 2.0 * along;
  return x_street ? Eigen::Vector3d(run, fixed + 3.0, 2.2) : Eigen::Vector3d(fixed + 3.0, run + 1.0, 2.2);
}

int64_t StreetsFor(int64_t n) {
  return std::max<int64_t>(2, static_cast<int64_t>(std::ceil(std::sqrt(n / 100.0))) * 2);
}

Status BuildHeaderMap(const std::filesystem::path& path, int64_t n, nlohmann::json* out) {
  mapstore::Options o;
  o.error_if_exists = true;
  SM_ASSIGN_OR_RETURN(auto store, mapstore::MapStore::Open(o, path));
  const int64_t streets = StreetsFor(n);
  const auto t0 = BenchClock::now();
  const int64_t batch_size = 20000;
  for (int64_t start = 0; start < n; start += batch_size) {
    mapstore::WriteBatch b;
    for (int64_t i = start; i < std::min(n, start + batch_size); ++i) {
      SphereHeader h;
      h.id = i + 1;
      h.pose.translation = StreetPosition(i, streets);
      h.camera = CameraModel::Equirectangular(2048, 1024);
      h.num_levels = 3;
      h.provenance = "bench";
      b.PutSphere(std::move(h), {});
    }
    SM_RETURN_IF_ERROR(store->Write(b).status());
  }
  const double s = Ms(t0, BenchClock::now()) / 1000.0;
  (*out)["ingest_headers_per_s"] = n / s;
  (*out)["build_s"] = s;
  return absl::OkStatus();
}

}  // namespace spheremap::cli
