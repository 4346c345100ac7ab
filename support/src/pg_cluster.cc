#include "support/pg_cluster.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <pwd.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

namespace spheremap::support {
namespace fs = std::filesystem;
namespace {

// A port the kernel just gave a listening socket on 127.0.0.1 (closed again: a small race with
// other processes, retried by Start).
int FreeLoopbackPort() {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  if (s < 0) return 0;
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t len = sizeof(a);
  int port = 0;
  if (::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof(a)) == 0 &&
      ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &len) == 0) {
    port = ntohs(a.sin_port);
  }
  ::close(s);
  return port;
}

// Single-quoted for sh (the paths are ours, but a quote in one must not break the command).
std::string Quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

// Runs `command` through sh, its output into `log`; the exit status (-1 when it did not run).
int Run(const std::string& command, const fs::path& log) {
  const std::string full = command + " >" + Quote(log.string()) + " 2>&1";
  const int rc = std::system(full.c_str());
  return rc == -1 ? -1 : WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

std::string Tail(const fs::path& log, size_t max_chars = 2000) {
  std::ifstream in(log);
  std::stringstream ss;
  ss << in.rdbuf();
  std::string s = ss.str();
  return s.size() > max_chars ? s.substr(s.size() - max_chars) : s;
}

}  // namespace

std::string PgCluster::AsUser(const std::string& command) const {
  return root_ ? "runuser -u " + Quote(options_.os_user) + " -- " + command : command;
}

Result<std::unique_ptr<PgCluster>> PgCluster::NewFolder(const PgClusterOptions& options) {
  for (const char* tool : {"initdb", "pg_ctl", "postgres", "pg_basebackup", "psql"}) {
    const fs::path p = std::string(tool) == "psql" ? fs::path("/usr/bin/psql") : options.bin_dir / tool;
    if (!fs::exists(p)) {
      return absl::UnavailableError("PgCluster: " + p.string() +
                                    " not found (Debian: apt-get install postgresql-15; scripts/install-deps.sh)");
    }
  }
  std::unique_ptr<PgCluster> c(new PgCluster());
  c->options_ = options;
  c->root_ = ::geteuid() == 0;
  char tmpl[] = "/tmp/spheremap-pg-XXXXXX";
  if (::mkdtemp(tmpl) == nullptr) return absl::UnavailableError("PgCluster: mkdtemp failed");
  c->dir_ = tmpl;
  if (c->root_) {
    const passwd* pw = ::getpwnam(options.os_user.c_str());
    if (pw == nullptr) {
      std::error_code ec;
      fs::remove_all(c->dir_, ec);
      return absl::UnavailableError("PgCluster: running as root and there is no user '" + options.os_user +
                                    "' to run PostgreSQL as (Debian's postgresql package creates it)");
    }
    if (::chown(c->dir_.c_str(), pw->pw_uid, pw->pw_gid) != 0) {
      std::error_code ec;
      fs::remove_all(c->dir_, ec);
      return absl::UnavailableError("PgCluster: chown of " + c->dir_.string() + " failed");
    }
  }
  return c;
}

Status PgCluster::StartServer() {
  std::string settings;
  for (const std::string& s : options_.settings) settings += " -c " + s;
  const std::string pg_ctl = (options_.bin_dir / "pg_ctl").string();
  const fs::path data = dir_ / "data";
  for (int attempt = 0; attempt < 3; ++attempt) {
    port_ = FreeLoopbackPort();
    if (port_ == 0) continue;
    const std::string server_options = "-p " + std::to_string(port_) + " -k " + dir_.string() +
                                       " -c listen_addresses=127.0.0.1" + settings;
    const int timeout = std::max(1, static_cast<int>(options_.start_timeout_s));
    if (Run(AsUser(Quote(pg_ctl) + " -D " + Quote(data.string()) + " -l " + Quote((dir_ / "server.log").string()) +
                   " -o " + Quote(server_options) + " -t " + std::to_string(timeout) + " -w start"),
            dir_ / "pg_ctl.out") == 0) {
      running_ = true;
      server_options_ = server_options;
      return absl::OkStatus();
    }
  }
  const std::string why = Tail(dir_ / "server.log") + Tail(dir_ / "pg_ctl.out");
  std::error_code ec;
  fs::remove_all(dir_, ec);
  dir_.clear();
  return absl::UnavailableError("PgCluster: the server did not start: " + why);
}

Result<std::unique_ptr<PgCluster>> PgCluster::Start(const PgClusterOptions& options) {
  SM_ASSIGN_OR_RETURN(std::unique_ptr<PgCluster> c, NewFolder(options));
  const fs::path data = c->dir_ / "data";
  const std::string initdb = (options.bin_dir / "initdb").string();
  if (Run(c->AsUser(Quote(initdb) + " -D " + Quote(data.string()) + " -U postgres -A trust -E UTF8 --no-sync"),
          c->dir_ / "initdb.out") != 0) {
    const std::string why = Tail(c->dir_ / "initdb.out");
    std::error_code ec;
    fs::remove_all(c->dir_, ec);
    return absl::UnavailableError("PgCluster: initdb failed: " + why);
  }
  SM_RETURN_IF_ERROR(c->StartServer());
  return c;
}

Result<std::unique_ptr<PgCluster>> PgCluster::StartStandby(const PgCluster& primary) {
  if (!primary.running_) return absl::FailedPreconditionError("PgCluster: the primary is not running");
  SM_ASSIGN_OR_RETURN(std::unique_ptr<PgCluster> c, NewFolder(primary.options_));
  const fs::path data = c->dir_ / "data";
  // A base backup of the primary with -R: standby.signal and primary_conninfo written, so that
  // the copy starts as a hot standby streaming the primary's WAL.
  const std::string basebackup = (primary.options_.bin_dir / "pg_basebackup").string();
  if (Run(c->AsUser(Quote(basebackup) + " -h 127.0.0.1 -p " + std::to_string(primary.port_) + " -U postgres -D " +
                    Quote(data.string()) + " -R -X stream --checkpoint=fast --no-sync"),
          c->dir_ / "basebackup.out") != 0) {
    const std::string why = Tail(c->dir_ / "basebackup.out");
    std::error_code ec;
    fs::remove_all(c->dir_, ec);
    return absl::UnavailableError("PgCluster: pg_basebackup failed: " + why);
  }
  SM_RETURN_IF_ERROR(c->StartServer());
  return c;
}

std::string PgCluster::conninfo(const std::string& dbname) const {
  return "host=127.0.0.1 port=" + std::to_string(port_) + " user=postgres dbname=" + dbname + " connect_timeout=10";
}

std::string PgCluster::url(const std::string& dbname) const {
  return "postgresql://postgres@127.0.0.1:" + std::to_string(port_) + "/" + dbname;
}

Status PgCluster::Psql(const std::string& sql, const std::string& dbname) const {
  if (!running_) return absl::FailedPreconditionError("PgCluster: not running");
  const fs::path out = dir_ / "psql.out";
  const std::string cmd = "/usr/bin/psql -X -q -v ON_ERROR_STOP=1 -h 127.0.0.1 -p " + std::to_string(port_) +
                          " -U postgres -d " + Quote(dbname) + " -c " + Quote(sql);
  // psql runs as this process's user: the connection is TCP with trust authentication.
  if (Run(cmd, out) != 0) return absl::InternalError("PgCluster: psql failed: " + Tail(out));
  return absl::OkStatus();
}

Status PgCluster::Restart(const std::string& mode) {
  if (!running_) return absl::FailedPreconditionError("PgCluster: not running");
  if (mode != "immediate" && mode != "fast") return absl::InvalidArgumentError("PgCluster: restart mode " + mode);
  const std::string pg_ctl = (options_.bin_dir / "pg_ctl").string();
  const int timeout = std::max(1, static_cast<int>(options_.start_timeout_s));
  if (Run(AsUser(Quote(pg_ctl) + " -D " + Quote((dir_ / "data").string()) + " -l " +
                 Quote((dir_ / "server.log").string()) + " -o " + Quote(server_options_) + " -m " + mode + " -t " +
                 std::to_string(timeout) + " -w restart"),
          dir_ / "restart.out") != 0) {
    return absl::InternalError("PgCluster: pg_ctl restart failed: " + Tail(dir_ / "restart.out") +
                               Tail(dir_ / "server.log"));
  }
  return absl::OkStatus();
}

Status PgCluster::Stop() {
  Status st = absl::OkStatus();
  if (running_) {
    running_ = false;
    const std::string pg_ctl = (options_.bin_dir / "pg_ctl").string();
    if (Run(AsUser(Quote(pg_ctl) + " -D " + Quote((dir_ / "data").string()) + " -m fast -w stop"), dir_ / "stop.out") != 0) {
      st = absl::InternalError("PgCluster: pg_ctl stop failed: " + Tail(dir_ / "stop.out"));
    }
  }
  if (!dir_.empty()) {
    std::error_code ec;
    fs::remove_all(dir_, ec);
    dir_.clear();
  }
  return st;
}

PgCluster::~PgCluster() { (void)Stop(); }

}  // namespace spheremap::support
