// spheremap copy SRC DST: a map between backends (a map file, a PostgreSQL database), verified.
#include <chrono>

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "cli_util.h"
#include "commands.h"
#include "mapstore/map_copy.h"
#include "mapstore/pg_maps.h"

namespace spheremap::cli {

int RunCopy(int argc, char** argv) {
  CLI::App app{
      "Copy a map into a new one, across backends: a map file (NAME.db) or a map of a PostgreSQL database "
      "(postgresql://[USER@]HOST[:PORT]/DB?map=NAME; password from PGPASSWORD or a PGPASSFILE). Every sphere, "
      "blob (bytes as stored), edge and artifact, ids kept; verified at the end (tile content hashes, counts). "
      "Exit 0 copied and verified, 1 failed (a partial destination is removed when it is a file), 2 bad arguments."};
  app.name("spheremap copy");
  std::string src, dst;
  int batch = 64;
  CommonFlags flags;
  app.add_option("src", src, "the map to copy (file or postgresql:// URL)")->required();
  app.add_option("dst", dst, "the new map (must not exist)")->required();
  app.add_option("--batch", batch, "spheres per write transaction")->capture_default_str()->check(CLI::Range(1, 100000));
  AddCommonFlags(app, &flags, "print {src, dst, spheres, edges, blobs, blob_bytes, artifacts, tiles_verified, seconds} as JSON");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  const std::string src_name = mapstore::RedactDatabaseUrl(src), dst_name = mapstore::RedactDatabaseUrl(dst);
  auto from = OpenExistingMap(src, /*writable=*/false);
  if (!from.ok()) return Fail(from.status(), "copy: open " + src_name);
  auto info = (*from)->GetMapInfo();
  if (!info.ok()) return Fail(info.status(), "copy: read " + src_name);
  mapstore::Options o;
  o.error_if_exists = true;
  o.map_name = info->name;
  o.tile_size = info->tile_size;
  o.creator = info->creator;
  auto to = mapstore::MapStore::Open(o, dst);
  if (!to.ok()) return Fail(to.status(), "copy: create " + dst_name);
  const auto t0 = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  mapstore::CopyOptions co;
  co.spheres_per_batch = batch;
  co.progress = [&](int64_t done, int64_t total) {
    spdlog::info("copy: {}/{} spheres ({:.1f} s)", done, total, elapsed());
  };
  auto report = mapstore::CopyMap(**from, **to, co);
  if (!report.ok()) {
    to->reset();
    if (!mapstore::IsDatabaseUrl(dst)) {
      std::error_code ec;
      for (const char* side : {"", "-wal", "-shm"}) std::filesystem::remove(dst + side, ec);
    }
    return Fail(report.status(), "copy " + src_name + " -> " + dst_name);
  }
  const double s = elapsed();
  if (flags.json) {
    PrintJson({{"src", src_name}, {"dst", dst_name}, {"spheres", report->spheres}, {"edges", report->edges},
               {"blobs", report->blobs}, {"blob_bytes", report->blob_bytes}, {"artifacts", report->artifacts},
               {"tiles_verified", report->tiles_verified}, {"seconds", s}});
  } else {
    spdlog::info("copied {} -> {}: {} spheres, {} edges, {} blobs ({:.1f} MB), {} artifacts; {} tiles verified ({:.2f} s)",
                 src_name, dst_name, report->spheres, report->edges, report->blobs, report->blob_bytes / 1e6,
                 report->artifacts, report->tiles_verified, s);
  }
  return 0;
}

}  // namespace spheremap::cli
