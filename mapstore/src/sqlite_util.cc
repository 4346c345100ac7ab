#include "sqlite_util.h"

#include <mutex>

namespace spheremap::mapstore {

Status SqliteStatus(sqlite3* db, int rc, const char* what, const char* file, int line) {
  std::string msg = std::string("sqlite: ") + (db ? sqlite3_errmsg(db) : sqlite3_errstr(rc)) + " (" +
                    sqlite3_errstr(rc) + ") in " + what + " at " + file + ":" + std::to_string(line);
  switch (rc & 0xff) {
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB:
      return absl::DataLossError(msg);
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
      return absl::UnavailableError(msg);
    case SQLITE_CANTOPEN:
    case SQLITE_IOERR:
      return absl::UnavailableError(msg);
    case SQLITE_READONLY:
      return absl::FailedPreconditionError(msg);
    case SQLITE_CONSTRAINT:
      return absl::InvalidArgumentError(msg);
    case SQLITE_FULL:
    case SQLITE_NOMEM:
    case SQLITE_TOOBIG:
      return absl::ResourceExhaustedError(msg);
    default:
      return absl::InternalError(msg);
  }
}

Connection::~Connection() {
  for (auto& [sql, stmt] : statements_) sqlite3_finalize(stmt);
  if (db_) sqlite3_close_v2(db_);
}

Status Connection::Open(const std::string& path, int flags) {
  // SQLite's allocation statistics take a process-wide mutex on every malloc; nothing here reads
  // them, and with many concurrent readers that mutex is contended. Off before SQLite initialises
  // (a no-op, SQLITE_MISUSE, if the process initialised it already).
  static std::once_flag once;
  std::call_once(once, [] { sqlite3_config(SQLITE_CONFIG_MEMSTATUS, 0); });
  const int rc = sqlite3_open_v2(path.c_str(), &db_, flags | SQLITE_OPEN_NOMUTEX, nullptr);
  if (rc != SQLITE_OK) return SqliteStatus(db_, rc, "sqlite3_open_v2", __FILE__, __LINE__);
  sqlite3_extended_result_codes(db_, 1);
  return absl::OkStatus();
}

Status Connection::Exec(const std::string& sql) {
  char* err = nullptr;
  const int rc = sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err);
  if (err) sqlite3_free(err);
  if (rc != SQLITE_OK) return SqliteStatus(db_, rc, sql.substr(0, 60).c_str(), __FILE__, __LINE__);
  return absl::OkStatus();
}

Result<sqlite3_stmt*> Connection::Prepare(const char* sql) {
  auto it = statements_.find(sql);
  if (it != statements_.end()) return it->second;
  sqlite3_stmt* stmt = nullptr;
  const int rc = sqlite3_prepare_v3(db_, sql, -1, SQLITE_PREPARE_PERSISTENT, &stmt, nullptr);
  if (rc != SQLITE_OK) return SqliteStatus(db_, rc, sql, __FILE__, __LINE__);
  statements_.emplace(sql, stmt);
  return stmt;
}

}  // namespace spheremap::mapstore
