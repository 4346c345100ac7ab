#pragma once
// A throwaway PostgreSQL cluster for the tests and benchmarks (issue 24: "real components, started
// by the project's own scripts"), and hot standbys of it (StartStandby): initdb into a new temporary folder, the server on a free
// loopback port (TCP on 127.0.0.1 only, its Unix socket in the folder), trust authentication for
// the local user `postgres`; stopped (pg_ctl stop -m fast) and the folder removed by Stop() or the
// destructor. Binaries: Debian's postgresql-15 (/usr/lib/postgresql/15/bin) unless given.
// initdb and postgres refuse to run as root: a root process runs them as `os_user` (runuser).
// Thread-safety: one owner; port() and conninfo() may be read from any thread.

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "core/status.h"

namespace spheremap::support {

struct PgClusterOptions {
  std::filesystem::path bin_dir = "/usr/lib/postgresql/15/bin";  // initdb, pg_ctl, postgres
  std::string os_user = "postgres";  // the server's user when this process is root
  // Extra server settings, "name=value" (postgres -c): e.g. "fsync=off" for a test that does not
  // test durability. Default: fsync off (the cluster is thrown away), 20 connections.
  std::vector<std::string> settings = {"fsync=off", "max_connections=20"};
  double start_timeout_s = 60;
};

class PgCluster {
 public:
  // Unavailable (with the command and its log) when a binary is missing or the server does not
  // start; the folder is removed then.
  static Result<std::unique_ptr<PgCluster>> Start(const PgClusterOptions& options = {});
  // A hot standby of `primary` (pg_basebackup -R: streaming replication, read-only queries) in a
  // folder and on a port of its own, with the primary's options. Stopped and removed as a cluster.
  static Result<std::unique_ptr<PgCluster>> StartStandby(const PgCluster& primary);
  ~PgCluster();
  PgCluster(const PgCluster&) = delete;
  PgCluster& operator=(const PgCluster&) = delete;

  int port() const { return port_; }
  const std::filesystem::path& dir() const { return dir_; }
  // A libpq connection string for `dbname` (host=127.0.0.1 port=... user=postgres).
  std::string conninfo(const std::string& dbname = "postgres") const;
  // The same as a URL, postgresql://postgres@127.0.0.1:PORT/dbname (what `--store` and MapStore take).
  std::string url(const std::string& dbname = "postgres") const;
  // Runs SQL through psql as the cluster's superuser (set-up a test needs before it connects).
  Status Psql(const std::string& sql, const std::string& dbname = "postgres") const;
  // Stops the server (mode "immediate": as a crash would, committed transactions recovered from the
  // WAL; "fast": a clean shutdown) and starts it again on the same port and data.
  Status Restart(const std::string& mode = "immediate");
  // Stops the server and removes the folder; idempotent.
  Status Stop();

 private:
  PgCluster() = default;
  std::string AsUser(const std::string& command) const;  // prefixed with runuser when root
  static Result<std::unique_ptr<PgCluster>> NewFolder(const PgClusterOptions& options);
  Status StartServer();  // on a free port; the folder is removed when it fails

  PgClusterOptions options_;
  std::filesystem::path dir_;
  int port_ = 0;
  std::string server_options_;  // postgres's options (port, socket folder, settings)
  bool root_ = false;
  bool running_ = false;
};

}  // namespace spheremap::support
