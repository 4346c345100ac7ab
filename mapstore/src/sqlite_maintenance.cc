// Maintenance of a map file: SQLite's integrity check and an online backup.
#include "sqlite_store.h"

namespace spheremap::mapstore::internal {

Result<std::vector<std::string>> SqliteMapStore::IntegrityCheck() {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  std::vector<std::string> problems;
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("PRAGMA integrity_check(100)"));
  StatementReset reset(s);
  int rc;
  while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
    const char* text = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
    const std::string line = text ? text : "";
    if (line != "ok") problems.push_back(line);
  }
  if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "integrity_check", __FILE__, __LINE__);
  return problems;
}

Status SqliteMapStore::Backup(const std::filesystem::path& to) {
  if (in_memory_) return absl::FailedPreconditionError("an in-memory map has no file to back up");
  std::error_code ec;
  if (std::filesystem::exists(to, ec)) return absl::AlreadyExistsError("backup target " + to.string() + " exists");
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  sqlite3* dst = nullptr;
  int rc = sqlite3_open_v2(to.c_str(), &dst, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr);
  if (rc != SQLITE_OK) {
    const std::string msg = dst ? sqlite3_errmsg(dst) : "out of memory";
    sqlite3_close(dst);
    return absl::UnavailableError("cannot create " + to.string() + ": " + msg);
  }
  // Step by 1024 pages and yield between steps, so the server's writers are held only briefly; a
  // write in between restarts the copy from the source's new state (SQLite's online backup).
  sqlite3_backup* b = sqlite3_backup_init(dst, "main", c->db(), "main");
  if (!b) {
    const std::string msg = sqlite3_errmsg(dst);
    sqlite3_close(dst);
    std::filesystem::remove(to, ec);
    return absl::InternalError("backup init: " + msg);
  }
  do {
    rc = sqlite3_backup_step(b, 1024);
    if (rc == SQLITE_BUSY || rc == SQLITE_LOCKED) sqlite3_sleep(5);
  } while (rc == SQLITE_OK || rc == SQLITE_BUSY || rc == SQLITE_LOCKED);
  sqlite3_backup_finish(b);
  const int final_rc = rc == SQLITE_DONE ? sqlite3_errcode(dst) : rc;
  sqlite3_close(dst);
  if (rc != SQLITE_DONE || final_rc != SQLITE_OK) {
    std::filesystem::remove(to, ec);
    return absl::InternalError(std::string("backup: ") + sqlite3_errstr(rc));
  }
  return absl::OkStatus();
}

}  // namespace spheremap::mapstore::internal
