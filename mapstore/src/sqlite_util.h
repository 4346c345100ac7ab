#pragma once
// Every sqlite3_* call goes through SQL_CALL, which turns a SQLite result code into a Status with
// file:line and sqlite3_errmsg (internal to mapstore).

#include <sqlite3.h>

#include <string>
#include <unordered_map>

#include "core/status.h"

namespace spheremap::mapstore {

Status SqliteStatus(sqlite3* db, int rc, const char* what, const char* file, int line);

#define SQL_CALL(db, expr)                                                             \
  do {                                                                                 \
    const int sm_rc_ = (expr);                                                         \
    if (sm_rc_ != SQLITE_OK && sm_rc_ != SQLITE_DONE && sm_rc_ != SQLITE_ROW)          \
      return ::spheremap::mapstore::SqliteStatus((db), sm_rc_, #expr, __FILE__, __LINE__); \
  } while (false)

// One SQLite connection with its prepared statements (prepared once, reset after each use).
class Connection {
 public:
  Connection() = default;
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  Status Open(const std::string& path, int flags);
  Status Exec(const std::string& sql);
  // A cached prepared statement, reset and with bindings cleared.
  Result<sqlite3_stmt*> Prepare(const char* sql);
  sqlite3* db() const { return db_; }

 private:
  sqlite3* db_ = nullptr;
  std::unordered_map<const char*, sqlite3_stmt*> statements_;  // keyed by the literal's address
};

// Resets a statement when it goes out of scope.
class StatementReset {
 public:
  explicit StatementReset(sqlite3_stmt* s) : s_(s) {}
  ~StatementReset() {
    sqlite3_reset(s_);
    sqlite3_clear_bindings(s_);
  }

 private:
  sqlite3_stmt* s_;
};

}  // namespace spheremap::mapstore
