#pragma once
// MapRegistry: the maps a server serves, one `NAME.db` file each in one directory, or every map of
// a PostgreSQL database (OpenDatabase: one schema a map, mapstore/pg_maps.h; several servers may
// serve one database). A map that fails to open (not a spheremap database, newer schema, truncated)
// is kept in the list with its error and the other maps are served (a 0-byte file too: SQLite
// would take it for a new map). Errors never name the server's folders or its database URL. Maps are shared: a reader keeps its map alive while a
// concurrent DeleteMap unlinks the file.
// Thread-safety: every method may be called from any thread.

#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "mapstore/map_store.h"
#include "mapstore/pg_maps.h"
#include "core/status.h"

namespace spheremap::server {

class MapRegistry {
 public:
  struct Entry {
    std::string name;
    std::filesystem::path path;
    std::shared_ptr<mapstore::MapStore> store;  // null when the map failed to open
    Status open_status;
  };

  // Opens every `*.db` in `dir` (which must exist). `options` apply to every map.
  static Result<std::unique_ptr<MapRegistry>> Open(const std::filesystem::path& dir,
                                                   const mapstore::Options& options = {});
  // Opens every map of the PostgreSQL database at `url` (postgresql://...). Rescan re-lists them,
  // and runs by itself when another server creates or drops a map (the database's notifications);
  // GetOrCreate creates a map in the database; Delete drops it.
  static Result<std::unique_ptr<MapRegistry>> OpenDatabase(const std::string& url,
                                                           const mapstore::Options& options = {});

  std::vector<Entry> List() const;
  // NotFound for an unknown name, Unavailable for a map that failed to open.
  Result<std::shared_ptr<mapstore::MapStore>> Get(const std::string& name) const;
  // Get, or create `NAME.db` with the given tile size (ingest of a new map).
  Result<std::shared_ptr<mapstore::MapStore>> GetOrCreate(const std::string& name, double tile_size);
  // Forgets the map and removes its file (and WAL side files). Readers holding it finish. A map
  // with a writer in progress (a WriteLease) is not deleted: FailedPrecondition, nothing lost.
  Status Delete(const std::string& name);

  // Held by an ingest from its first message to its end: DeleteMap of that name fails meanwhile
  // (the map need not exist yet: an ingest that will create it holds the name).
  class WriteLease {
   public:
    WriteLease() = default;
    WriteLease(WriteLease&& o) noexcept : reg_(o.reg_), name_(std::move(o.name_)) { o.reg_ = nullptr; }
    WriteLease& operator=(WriteLease&& o) noexcept;
    ~WriteLease() { Release(); }
    void Release();

   private:
    friend class MapRegistry;
    WriteLease(MapRegistry* reg, std::string name) : reg_(reg), name_(std::move(name)) {}
    MapRegistry* reg_ = nullptr;
    std::string name_;
  };
  Result<WriteLease> BeginWrite(const std::string& name);
  // Writers holding `name` now (monitoring, tests).
  int writers(const std::string& name) const;

  // Re-reads the folder or the database's list of maps (SIGHUP): new maps are opened and served,
  // maps that failed before are tried again, maps that are gone are forgotten (their open streams
  // and readers finish).
  struct RescanReport {
    std::vector<std::string> added, removed;
  };
  Result<RescanReport> Rescan();

  // Names are 1-128 characters of [A-Za-z0-9_.-], not starting with '.'.
  static Status ValidateName(const std::string& name);

 private:
  MapRegistry(std::filesystem::path dir, std::string database_url, mapstore::Options options)
      : dir_(std::move(dir)), database_url_(std::move(database_url)), options_(std::move(options)) {}
  bool database() const { return !database_url_.empty(); }
  // The map's location: its file, or its URL in the database.
  std::filesystem::path LocationOf(const std::string& name) const;
  Entry OpenEntry(const std::string& name, const std::filesystem::path& path) const;
  // The status with the server's folder taken out of its message (messages reach clients).
  Status ForClients(const Status& st) const;

  const std::filesystem::path dir_;
  const std::string database_url_;  // empty: maps are files in dir_
  const mapstore::Options options_;
  mutable std::mutex mu_;
  std::map<std::string, Entry> maps_;
  std::map<std::string, int> writers_;
  // Database mode: maps created or dropped through another server are picked up from the
  // database's notifications (LISTEN) without a SIGHUP. Last member: stopped first.
  std::unique_ptr<mapstore::DatabaseWatcher> watcher_;
};

}  // namespace spheremap::server
