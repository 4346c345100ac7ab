// spheremap export-trajectory MAP.db --out poses.txt
// Writes every sphere's pose (T_world_sphere) with its capture time as a TUM trajectory, ordered by
// time, so that any TUM tool (or `spheremap eval`) can score a map.

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>

#include "cli_util.h"
#include "commands.h"
#include "localizer/run_io.h"
#include "mapstore/map_store.h"

namespace spheremap::cli {

int RunExportTrajectory(int argc, char** argv) {
  CLI::App app{"Write the spheres' poses of a map (T_world_sphere, capture time) as a TUM trajectory."};
  app.name("spheremap export-trajectory");
  std::string path, out;
  CommonFlags flags;
  app.add_option("map_file", path, "map (file or postgresql:// URL)")->required()->check(ExistingMap());
  app.add_option("--out", out, "TUM trajectory to write")->required();
  AddCommonFlags(app, &flags, "");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  auto store = OpenExistingMap(path);
  if (!store.ok()) return Fail(store.status(), "export-trajectory " + path);
  auto headers = (*store)->SpheresInBox(Box3());
  if (!headers.ok()) return Fail(headers.status(), "export-trajectory");
  std::vector<localizer::TimedPose> poses;
  for (const auto& h : *headers) poses.push_back({h.stamp, h.pose});
  std::stable_sort(poses.begin(), poses.end(), [](const auto& a, const auto& b) { return a.stamp < b.stamp; });
  if (Status st = localizer::WriteTumTrajectory(out, poses); !st.ok()) return Fail(st, "export-trajectory --out");
  spdlog::info("export-trajectory: {} poses -> {}", poses.size(), out);
  return 0;
}

}  // namespace spheremap::cli
