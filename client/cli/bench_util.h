#pragma once
// Shared pieces of the bench-* commands: timing, percentiles, the header-only city map (one
// sphere every 2 m along a street grid) used by bench-store and bench-server, and the stream
// planner's flags of bench-stream and the demo.

#include <CLI/CLI.hpp>

#include <chrono>
#include <filesystem>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "mapstore/types.h"
#include "server/stream_planner.h"

namespace spheremap::cli {

using BenchClock = std::chrono::steady_clock;

// --sector-lead-s, --sector-add-slack-deg and --late-grace-s, bound to the in-process server's
// planner options (defaults: PlannerOptions').
void AddPlannerFlags(CLI::App& app, server::PlannerOptions* planner);

inline double Ms(BenchClock::time_point a, BenchClock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

// Median wall time (ms) of `reps` calls of f.
template <typename F>
double TimeMs(int reps, F&& f) {
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) {
    const auto a = BenchClock::now();
    f();
    t.push_back(Ms(a, BenchClock::now()));
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

double Percentile(std::vector<double> v, double p);

// Positions along a street grid (100 m blocks, one sphere every 2 m), like a mapped city.
Eigen::Vector3d StreetPosition(int64_t i, int64_t streets_per_axis);
int64_t StreetsFor(int64_t n);

// A map of n sphere headers (no blobs) on the street grid; writes ingest_headers_per_s, build_s.
Status BuildHeaderMap(const std::filesystem::path& path, int64_t n, nlohmann::json* out);

}  // namespace spheremap::cli
