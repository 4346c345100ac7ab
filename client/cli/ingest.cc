// spheremap ingest --server ADDR --map NAME MAP.db [--batch N] [--no-create] [--json]
// Streams a local map (every sphere with its blobs and ids, every edge) into a served map, one
// transaction per batch of spheres.

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "cli_util.h"
#include "server_flags.h"
#include "client/map_client.h"
#include "commands.h"
#include "mapstore/map_store.h"

namespace spheremap::cli {

int RunIngest(int argc, char** argv) {
  CLI::App app{"Upload a local map into a map served by spheremapd (created when missing)."};
  app.name("spheremap ingest");
  client::ClientOptions co;
  client::IngestOptions io;
  std::string path;
  bool no_create = false;
  CommonFlags flags;
  app.add_option("map_file", path, "local map (file or postgresql:// URL)")->required()->check(ExistingMap());
  ServerFlags sf;
  AddServerFlags(app, &sf, "spheremapd address", /*required=*/true);
  app.add_option("--map", co.map, "name of the map on the server")->required();
  app.add_option("--batch", io.spheres_per_batch, "spheres per transaction")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_flag("--no-create", no_create, "fail when the map does not exist on the server");
  app.add_flag("--replace", io.replace, "overwrite spheres and edges whose ids the server's map holds already");
  AddCommonFlags(app, &flags, "print a JSON summary on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  io.create_if_missing = !no_create;
  ApplyServerFlags(sf, &co);
  auto store = OpenExistingMap(path);
  if (!store.ok()) return Fail(store.status(), "ingest " + path);
  auto client = client::MapClient::Connect(co);
  if (!client.ok()) return Fail(client.status(), "ingest --server");
  ProgressBar progress(!flags.quiet);
  io.progress = [&](int done, int total) { progress.Update("ingest", done, total); };
  const auto t0 = std::chrono::steady_clock::now();
  auto report = (*client)->Ingest(**store, io);
  if (!report.ok()) return Fail(report.status(), "ingest into '" + co.map + "' at " + co.address);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  nlohmann::json j = {{"map", co.map},          {"spheres", report->spheres}, {"edges", report->edges},
                      {"batches", report->batches}, {"bytes", report->bytes},   {"revision", report->revision},
                      {"seconds", s},            {"mb_per_s", report->bytes / 1e6 / std::max(s, 1e-9)},
                      {"unchanged_spheres", report->unchanged_spheres}, {"unchanged_edges", report->unchanged_edges}};
  if (flags.json) {
    PrintJson(j);
  } else {
    std::printf("ingested %lld spheres and %lld edges (%.1f MB in %lld batches, %.1f MB/s) into '%s', revision %lld\n",
                static_cast<long long>(report->spheres), static_cast<long long>(report->edges), report->bytes / 1e6,
                static_cast<long long>(report->batches), j["mb_per_s"].get<double>(), co.map.c_str(),
                static_cast<long long>(report->revision));
    if (report->unchanged_spheres > 0 || report->unchanged_edges > 0) {
      std::printf("of them %lld spheres and %lld edges were already there as they are (nothing written for them)\n",
                  static_cast<long long>(report->unchanged_spheres), static_cast<long long>(report->unchanged_edges));
    }
  }
  return 0;
}

}  // namespace spheremap::cli
