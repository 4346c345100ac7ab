// spheremap check MAP.db [--json]
// spheremap backup MAP.db --out COPY.db
//
// check: SQLite's integrity check of the file, then every blob of every sphere decoded and compared
// with its sphere's camera (mapstore/blob_check.h, what a write checks). Exit 0 when all is sound,
// 1 with the bad spheres listed (JSON: `ok`, `spheres`, `blobs`, `integrity`, `bad_spheres` with
// each one's id and errors).
// backup: a consistent copy by SQLite's online backup; safe while spheremapd serves the map.
#include <iostream>

#include <spdlog/spdlog.h>

#include "cli_util.h"
#include "commands.h"
#include "mapstore/blob_check.h"

namespace spheremap::cli {

int RunCheck(int argc, char** argv) {
  CLI::App app{"Verify a map file: SQLite integrity and every blob decoded against its sphere."};
  app.name("spheremap check");
  std::string path;
  CommonFlags flags;
  app.add_option("map", path, "map (file or postgresql:// URL)")->required()->check(ExistingMap());
  AddCommonFlags(app, &flags, "print the report as JSON");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  auto store = OpenExistingMap(path);
  if (!store.ok()) return Fail(store.status(), "check " + path);
  auto integrity = (*store)->IntegrityCheck();
  if (!integrity.ok()) return Fail(integrity.status(), "check " + path);
  nlohmann::json bad = nlohmann::json::array();
  int64_t spheres = 0, blobs = 0;
  auto it = (*store)->NewSphereIterator();
  for (it->SeekToFirst(); it->Valid(); it->Next()) {
    const SphereHeader& h = it->header();
    ++spheres;
    nlohmann::json errors = nlohmann::json::array();
    if (Status st = mapstore::CheckSphereCamera(h); !st.ok()) errors.push_back(std::string(st.message()));
    for (const BlobInfo& b : h.blobs) {
      ++blobs;
      auto bytes = (*store)->GetBlob(h.id, b.channel, b.level);
      Status st = bytes.ok() ? mapstore::CheckSphereBlob(h, {b.channel, b.level, std::move(*bytes)}) : bytes.status();
      if (!st.ok()) errors.push_back(std::string(st.message()));
    }
    if (!errors.empty()) bad.push_back({{"id", h.id}, {"errors", errors}});
  }
  if (!it->status().ok()) return Fail(it->status(), "check " + path);
  const bool ok = integrity->empty() && bad.empty();
  if (flags.json) {
    PrintJson({{"map", path}, {"ok", ok}, {"spheres", spheres}, {"blobs", blobs}, {"integrity", *integrity},
               {"bad_spheres", bad}});
  } else {
    std::cout << path << ": " << spheres << " spheres, " << blobs << " blobs: " << (ok ? "ok" : "DAMAGED") << "\n";
    for (const std::string& p : *integrity) std::cout << "  integrity: " << p << "\n";
    for (const auto& b : bad) {
      for (const auto& e : b["errors"]) std::cout << "  sphere " << b["id"] << ": " << e.get<std::string>() << "\n";
    }
  }
  return ok ? 0 : 1;
}

int RunBackup(int argc, char** argv) {
  CLI::App app{"A consistent copy of a map file (SQLite online backup), safe while spheremapd serves it."};
  app.name("spheremap backup");
  std::string path, out;
  CommonFlags flags;
  app.add_option("map", path, "map (file or postgresql:// URL)")->required()->check(ExistingMap());
  app.add_option("--out", out, "the copy (must not exist)")->required();
  AddCommonFlags(app, &flags, "print {map, out, seconds, bytes} as JSON");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  mapstore::Options o;
  o.read_only = true;
  o.create_if_missing = false;
  auto store = mapstore::MapStore::Open(o, path);
  if (!store.ok()) return Fail(store.status(), "backup " + path);
  const auto t0 = std::chrono::steady_clock::now();
  if (Status st = (*store)->Backup(out); !st.ok()) return Fail(st, "backup " + path);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::error_code ec;
  const auto bytes = std::filesystem::file_size(out, ec);
  if (flags.json) {
    PrintJson({{"map", path}, {"out", out}, {"seconds", s}, {"bytes", ec ? 0 : bytes}});
  } else {
    spdlog::info("backup of {} written to {} ({:.2f} s)", path, out, s);
  }
  return 0;
}

}  // namespace spheremap::cli
