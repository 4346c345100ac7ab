#include "mapstore/pg_maps.h"

#include <poll.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <thread>

#include "pg_util.h"

namespace spheremap::mapstore {

bool IsDatabaseUrl(std::string_view location) { return internal::IsPgUrl(location); }

std::string DatabaseMapUrl(std::string_view database_url, const std::string& map) {
  auto loc = internal::ParsePgUrl(database_url);  // drops a map= it had
  const std::string base = loc.ok() ? loc->conninfo : std::string(database_url);
  return base + (base.find('?') == std::string::npos ? "?" : "&") + "map=" + map;
}

std::string RedactDatabaseUrl(std::string_view url) { return internal::RedactPgUrl(url); }

Result<std::vector<std::string>> ListDatabaseMaps(std::string_view database_url) {
  SM_ASSIGN_OR_RETURN(internal::PgLocation loc, internal::ParsePgUrl(database_url));
  internal::PgConn c;
  Status st = c.Connect(loc.conninfo);
  if (!st.ok()) return Status(st.code(), internal::RedactPgUrl(database_url) + ": " + std::string(st.message()));
  SM_ASSIGN_OR_RETURN(internal::PgRows r,
                      c.Query("SELECT substr(n.nspname, 5) FROM pg_namespace n WHERE left(n.nspname, 4) = 'map_' AND"
                              " EXISTS (SELECT 1 FROM pg_class t WHERE t.relnamespace = n.oid AND"
                              " t.relname = 'map_info') ORDER BY 1"));
  std::vector<std::string> names;
  for (int i = 0; i < r.rows(); ++i) names.push_back(r.Text(i, 0));
  return names;
}

Status DropDatabaseMap(std::string_view database_url, const std::string& map) {
  SM_ASSIGN_OR_RETURN(internal::PgLocation loc, internal::ParsePgUrl(DatabaseMapUrl(database_url, map)));
  internal::PgConn c;
  Status st = c.Connect(loc.conninfo);
  if (!st.ok()) return Status(st.code(), internal::RedactPgUrl(database_url) + ": " + std::string(st.message()));
  internal::PgParams p;
  p.Text(loc.schema);
  SM_ASSIGN_OR_RETURN(internal::PgRows r, c.Query("SELECT 1 FROM pg_namespace WHERE nspname = $1", p));
  if (r.rows() == 0) return absl::NotFoundError("no map '" + map + "' in the database");
  SM_RETURN_IF_ERROR(c.Exec("BEGIN"));
  Status dropped = c.Exec("DROP SCHEMA " + internal::PgIdent(loc.schema) + " CASCADE");
  if (dropped.ok()) {
    internal::PgParams payload;
    const std::string text = loc.schema + " dropped";
    payload.Text(text);
    dropped = c.Query("SELECT pg_notify('spheremap_map_changed', $1)", payload).status();
  }
  if (!dropped.ok()) {
    (void)c.Exec("ROLLBACK");
    return dropped;
  }
  return c.Exec("COMMIT");
}

struct DatabaseWatcher::Impl {
  std::string conninfo;
  std::function<void(const MapChange&)> on_change;
  std::atomic<bool> stop{false};
  std::atomic<bool> listening{false};
  int wake[2] = {-1, -1};
  std::thread thread;

  // "<schema> <revision>" | "<schema> created" | "<schema> dropped"
  static bool Parse(const char* payload, MapChange* out) {
    const std::string text = payload ? payload : "";
    const size_t space = text.find(' ');
    if (space == std::string::npos || text.rfind("map_", 0) != 0) return false;
    out->map = text.substr(4, space - 4);
    const std::string what = text.substr(space + 1);
    if (what == "created") {
      out->kind = MapChange::Kind::kCreated;
    } else if (what == "dropped") {
      out->kind = MapChange::Kind::kDropped;
    } else {
      out->kind = MapChange::Kind::kWritten;
      out->revision = std::strtoll(what.c_str(), nullptr, 10);
    }
    return true;
  }

  void Run() {
    internal::PgConn c;
    while (!stop) {
      if (!c.healthy()) {
        listening = false;
        if (c.Connect(conninfo).ok() && c.Exec("LISTEN spheremap_map_changed").ok()) {
          listening = true;
          // The first time too: what was committed before the LISTEN was not heard.
          on_change({MapChange::Kind::kResync, "", 0});
        } else {
          Wait(-1, 500);
          continue;
        }
      }
      Wait(PQsocket(c.raw()), 1000);
      if (stop) break;
      if (PQconsumeInput(c.raw()) == 0) continue;  // broken: healthy() is false now, reconnect
      while (PGnotify* n = PQnotifies(c.raw())) {
        MapChange change;
        if (Parse(n->extra, &change)) on_change(change);
        PQfreemem(n);
      }
    }
    listening = false;
  }

  // Until `fd` is readable, the wake pipe is written or `ms` pass.
  void Wait(int fd, int ms) {
    pollfd fds[2] = {{wake[0], POLLIN, 0}, {fd, POLLIN, 0}};
    (void)::poll(fds, fd >= 0 ? 2 : 1, ms);
  }
};

Result<std::unique_ptr<DatabaseWatcher>> DatabaseWatcher::Start(std::string_view database_url,
                                                                std::function<void(const MapChange&)> on_change) {
  SM_ASSIGN_OR_RETURN(internal::PgLocation loc, internal::ParsePgUrl(database_url));
  std::unique_ptr<DatabaseWatcher> w(new DatabaseWatcher());
  w->impl_ = std::make_unique<Impl>();
  Impl& impl = *w->impl_;
  impl.conninfo = loc.primary_conninfo;  // a standby cannot LISTEN: notifications come from the primary
  impl.on_change = std::move(on_change);
  if (::pipe(impl.wake) != 0) return absl::ResourceExhaustedError("DatabaseWatcher: no pipe");
  impl.thread = std::thread([&impl] { impl.Run(); });
  return w;
}

DatabaseWatcher::~DatabaseWatcher() {
  if (!impl_) return;
  impl_->stop = true;
  const char byte = 1;
  (void)!::write(impl_->wake[1], &byte, 1);
  if (impl_->thread.joinable()) impl_->thread.join();
  ::close(impl_->wake[0]);
  ::close(impl_->wake[1]);
}

bool DatabaseWatcher::listening() const { return impl_ && impl_->listening; }

bool DatabaseWatcher::WaitUntilListening(double timeout_s) const {
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                                            std::chrono::duration<double>(timeout_s));
  while (!listening()) {
    if (std::chrono::steady_clock::now() >= until) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return true;
}

}  // namespace spheremap::mapstore
