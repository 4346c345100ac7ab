#pragma once
// The maps of a PostgreSQL database (docs/MAPSTORE.md, "PostgreSQL"): a database holds any number
// of maps, one schema each ("map_NAME"); a map is opened by MapStore::Open with the database's URL
// and `map=NAME` (DatabaseMapUrl). For the server's registry and `spheremap copy`.
//
//   auto names = ListDatabaseMaps("postgresql://maps.db.internal/spheremap");
//   auto store = MapStore::Open(o, DatabaseMapUrl("postgresql://maps.db.internal/spheremap", "city"));
//
// Passwords: in the URL, or better PGPASSWORD / a PGPASSFILE (libpq's own); no message of these
// functions contains a password.

#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"

namespace spheremap::mapstore {

// Whether `location` is a postgresql:// or postgres:// URL (else it is a file path).
bool IsDatabaseUrl(std::string_view location);
// The URL of map `map` in the database of `database_url` (any map= it had is replaced).
std::string DatabaseMapUrl(std::string_view database_url, const std::string& map);
// The URL without its password, for logs and messages.
std::string RedactDatabaseUrl(std::string_view url);
// Names of the maps of the database, sorted. Unavailable when the server cannot be reached.
Result<std::vector<std::string>> ListDatabaseMaps(std::string_view database_url);
// Drops map `map` with everything it holds (one transaction). NotFound for an unknown map.
Status DropDatabaseMap(std::string_view database_url, const std::string& map);

// What a commit did to a map of the database, as a DatabaseWatcher reports it.
struct MapChange {
  enum class Kind {
    kWritten,  // a batch or a map-info update committed `revision`
    kCreated,
    kDropped,
    kResync,   // the watcher (re)connected: notifications before may have been missed (map empty)
  };
  Kind kind = Kind::kWritten;
  std::string map;
  int64_t revision = 0;
};

// Listens to the database's map notifications (LISTEN spheremap_map_changed: every PostgreSQL
// MapStore commit, map creation and drop sends one) and calls `on_change` from its own thread,
// in commit order. Connects on its own thread; once listening (the first time too) it reports
// kResync, since commits before then were not heard; reconnects by itself (every 0.5 s while the
// server is away). Start fails only for a malformed URL; a server that is down is retried.
class DatabaseWatcher {
 public:
  static Result<std::unique_ptr<DatabaseWatcher>> Start(std::string_view database_url,
                                                        std::function<void(const MapChange&)> on_change);
  // Stops the thread (at once: it is woken, not polled).
  ~DatabaseWatcher();
  DatabaseWatcher(const DatabaseWatcher&) = delete;
  DatabaseWatcher& operator=(const DatabaseWatcher&) = delete;
  // Whether the watcher is connected and listening now.
  bool listening() const;
  // Until listening, at most timeout_s; whether it is.
  bool WaitUntilListening(double timeout_s) const;

  struct Impl;

 private:
  DatabaseWatcher() = default;
  std::unique_ptr<Impl> impl_;
};

}  // namespace spheremap::mapstore
