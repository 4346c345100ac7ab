#include "server/map_registry.h"

#include <set>
#include <system_error>

#include "mapstore/pg_maps.h"

namespace spheremap::server {

Status MapRegistry::ValidateName(const std::string& name) {
  if (name.empty() || name.size() > 128 || name[0] == '.') {
    return absl::InvalidArgumentError("map name must be 1-128 characters and not start with '.'");
  }
  for (char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
                    c == '-' || c == '.';
    if (!ok) return absl::InvalidArgumentError("map name '" + name + "' has characters outside [A-Za-z0-9_.-]");
  }
  return absl::OkStatus();
}

Result<std::unique_ptr<MapRegistry>> MapRegistry::Open(const std::filesystem::path& dir,
                                                       const mapstore::Options& options) {
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) {
    return absl::NotFoundError("maps directory " + dir.string() + " does not exist");
  }
  std::unique_ptr<MapRegistry> reg(new MapRegistry(dir, "", options));
  SM_RETURN_IF_ERROR(reg->Rescan().status());
  return reg;
}

Result<std::unique_ptr<MapRegistry>> MapRegistry::OpenDatabase(const std::string& url,
                                                               const mapstore::Options& options) {
  if (!mapstore::IsDatabaseUrl(url)) return absl::InvalidArgumentError("not a postgresql:// URL");
  std::unique_ptr<MapRegistry> reg(new MapRegistry("", url, options));
  SM_RETURN_IF_ERROR(reg->Rescan().status());
  MapRegistry* self = reg.get();
  SM_ASSIGN_OR_RETURN(reg->watcher_, mapstore::DatabaseWatcher::Start(url, [self](const mapstore::MapChange& c) {
    bool known = true;
    if (c.kind == mapstore::MapChange::Kind::kWritten) {
      std::lock_guard<std::mutex> lock(self->mu_);
      known = self->maps_.count(c.map) > 0;
    }
    if (!known || c.kind != mapstore::MapChange::Kind::kWritten) (void)self->Rescan();
  }));
  return reg;
}

std::filesystem::path MapRegistry::LocationOf(const std::string& name) const {
  return database() ? std::filesystem::path(mapstore::DatabaseMapUrl(database_url_, name)) : dir_ / (name + ".db");
}

Status MapRegistry::ForClients(const Status& st) const {
  // Messages go to clients: the server's folders are not theirs to know.
  std::string msg(st.message());
  if (database()) {
    // A database URL (up to the next space or ':' + space) becomes "the database".
    for (const char* scheme : {"postgresql://", "postgres://"}) {
      for (size_t at; (at = msg.find(scheme)) != std::string::npos;) {
        size_t end = msg.find(' ', at);
        if (end == std::string::npos) end = msg.size();
        if (end > at && msg[end - 1] == ':') --end;
        msg.replace(at, end - at, "the database");
      }
    }
    return Status(st.code(), msg);
  }
  for (const std::string& prefix : {dir_.string() + "/", std::filesystem::absolute(dir_).string() + "/"}) {
    for (size_t at; (at = msg.find(prefix)) != std::string::npos;) msg.erase(at, prefix.size());
  }
  return Status(st.code(), msg);
}

MapRegistry::Entry MapRegistry::OpenEntry(const std::string& name, const std::filesystem::path& path) const {
  Entry e;
  e.name = name;
  e.path = path;
  std::error_code ec;
  if (!database() && std::filesystem::file_size(path, ec) == 0 && !ec) {
    // SQLite would take an empty file for an empty database and make it a new map.
    e.open_status = absl::DataLossError("map file " + path.filename().string() + " is empty (0 bytes): not a map");
    return e;
  }
  mapstore::Options o = options_;
  o.create_if_missing = false;
  auto store = mapstore::MapStore::Open(o, path);
  if (store.ok()) {
    e.store = std::move(*store);
  } else {
    e.open_status = ForClients(store.status());
  }
  return e;
}

Result<MapRegistry::RescanReport> MapRegistry::Rescan() {
  std::vector<std::string> names;
  if (database()) {
    auto listed = mapstore::ListDatabaseMaps(database_url_);
    if (!listed.ok()) return ForClients(listed.status());
    for (std::string& n : *listed) {
      if (ValidateName(n).ok()) names.push_back(std::move(n));
    }
  } else {
    std::error_code ec;
    for (const auto& de : std::filesystem::directory_iterator(dir_, ec)) {
      if (!de.is_regular_file() || de.path().extension() != ".db") continue;
      if (Status st = ValidateName(de.path().stem().string()); !st.ok()) continue;
      names.push_back(de.path().stem().string());
    }
    if (ec) return absl::UnavailableError("cannot list the maps folder: " + ec.message());
  }
  RescanReport report;
  const std::set<std::string> present(names.begin(), names.end());
  std::vector<std::string> to_open;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = maps_.begin(); it != maps_.end();) {
      // A removed file is forgotten; streams and readers holding its store finish with it.
      if (!present.count(it->first) && !writers_.count(it->first)) {
        report.removed.push_back(it->first);
        it = maps_.erase(it);
      } else {
        ++it;
      }
    }
    for (const auto& n : names) {
      auto it = maps_.find(n);
      // New maps, and maps that failed to open before (they may have been fixed).
      if (it == maps_.end() || !it->second.store) to_open.push_back(n);
    }
  }
  for (const auto& n : to_open) {
    Entry e = OpenEntry(n, LocationOf(n));  // outside the lock: opening reads the file
    std::lock_guard<std::mutex> lock(mu_);
    auto it = maps_.find(e.name);
    if (it != maps_.end() && it->second.store) continue;  // created meanwhile by an ingest
    if (it == maps_.end() || e.store) report.added.push_back(e.name);
    maps_[e.name] = std::move(e);
  }
  return report;
}

std::vector<MapRegistry::Entry> MapRegistry::List() const {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<Entry> out;
  for (const auto& [name, e] : maps_) out.push_back(e);
  return out;
}

Result<std::shared_ptr<mapstore::MapStore>> MapRegistry::Get(const std::string& name) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = maps_.find(name);
  if (it == maps_.end()) return absl::NotFoundError("unknown map '" + name + "'");
  if (!it->second.store) {
    return absl::UnavailableError("map '" + name + "' failed to open: " + std::string(it->second.open_status.message()));
  }
  return it->second.store;
}

Result<std::shared_ptr<mapstore::MapStore>> MapRegistry::GetOrCreate(const std::string& name, double tile_size) {
  SM_RETURN_IF_ERROR(ValidateName(name));
  std::lock_guard<std::mutex> lock(mu_);
  auto it = maps_.find(name);
  if (it != maps_.end()) {
    if (!it->second.store) {
      return absl::UnavailableError("map '" + name + "' failed to open: " +
                                    std::string(it->second.open_status.message()));
    }
    return it->second.store;
  }
  mapstore::Options o = options_;
  o.create_if_missing = true;
  o.error_if_exists = true;
  o.map_name = name;
  if (tile_size > 0) o.tile_size = tile_size;
  Entry e;
  e.name = name;
  e.path = LocationOf(name);
  if (database()) {
    // Another server on the database may create it at the same moment: the store serialises
    // creators (an advisory lock) and the second opens the first's.
    o.error_if_exists = false;
    auto opened = mapstore::MapStore::Open(o, e.path);
    if (!opened.ok()) return ForClients(opened.status());
    e.store = std::move(*opened);
    auto shared = e.store;
    maps_[name] = std::move(e);
    return shared;
  }
  // Made under a hidden name and renamed once complete, so that a crash while creating leaves no
  // NAME.db without its schema (Rescan skips names starting with '.').
  const std::filesystem::path creating = dir_ / ("." + name + ".creating");
  std::error_code ec;
  for (const char* side : {"", "-wal", "-shm"}) std::filesystem::remove(creating.string() + side, ec);
  {
    auto made = mapstore::MapStore::Open(o, creating);
    if (!made.ok()) return ForClients(made.status());
  }  // closed: WAL checkpointed into the file
  for (const char* side : {"-wal", "-shm"}) std::filesystem::remove(creating.string() + side, ec);
  if (std::filesystem::exists(e.path, ec)) {
    std::filesystem::remove(creating, ec);
    return absl::AlreadyExistsError("a file for map '" + name + "' is in the maps folder but not served: reload (SIGHUP)");
  }
  std::filesystem::rename(creating, e.path, ec);
  if (ec) return absl::UnavailableError("cannot create the file of map '" + name + "': " + ec.message());
  o.create_if_missing = false;
  o.error_if_exists = false;
  auto opened = mapstore::MapStore::Open(o, e.path);
  if (!opened.ok()) return ForClients(opened.status());
  std::unique_ptr<mapstore::MapStore> store = std::move(*opened);
  e.store = std::move(store);
  auto shared = e.store;
  maps_[name] = std::move(e);
  return shared;
}

Result<MapRegistry::WriteLease> MapRegistry::BeginWrite(const std::string& name) {
  SM_RETURN_IF_ERROR(ValidateName(name));
  std::lock_guard<std::mutex> lock(mu_);
  ++writers_[name];
  return WriteLease(this, name);
}

int MapRegistry::writers(const std::string& name) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = writers_.find(name);
  return it == writers_.end() ? 0 : it->second;
}

MapRegistry::WriteLease& MapRegistry::WriteLease::operator=(WriteLease&& o) noexcept {
  if (this != &o) {
    Release();
    reg_ = o.reg_;
    name_ = std::move(o.name_);
    o.reg_ = nullptr;
  }
  return *this;
}

void MapRegistry::WriteLease::Release() {
  if (!reg_) return;
  std::lock_guard<std::mutex> lock(reg_->mu_);
  auto it = reg_->writers_.find(name_);
  if (it != reg_->writers_.end() && --it->second == 0) reg_->writers_.erase(it);
  reg_ = nullptr;
}

Status MapRegistry::Delete(const std::string& name) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = maps_.find(name);
  if (it == maps_.end()) return absl::NotFoundError("unknown map '" + name + "'");
  if (auto w = writers_.find(name); w != writers_.end() && w->second > 0) {
    return absl::FailedPreconditionError("map '" + name + "' has " + std::to_string(w->second) +
                                         " ingest(s) in progress: delete it when they end (nothing was deleted)");
  }
  const std::filesystem::path path = it->second.path;
  maps_.erase(it);
  if (database()) return ForClients(mapstore::DropDatabaseMap(database_url_, name));
  std::error_code ec;
  std::filesystem::remove(path, ec);
  if (ec) return absl::UnavailableError("cannot remove the file of map '" + name + "': " + ec.message());
  std::filesystem::remove(path.string() + "-wal", ec);
  std::filesystem::remove(path.string() + "-shm", ec);
  return absl::OkStatus();
}

}  // namespace spheremap::server
