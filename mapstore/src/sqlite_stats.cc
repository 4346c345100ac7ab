#include "sqlite_store.h"

#include <atomic>
#include <fstream>
#include <shared_mutex>
#include <unordered_map>
#include <mutex>
#include <random>

namespace spheremap::mapstore::internal {

Result<MapStats> SqliteMapStore::GetStats() {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  MapStats stats;
  {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT channel, level, codec, count(*), sum(size) FROM blobs"
                                                     " GROUP BY channel, level, codec ORDER BY channel, level, codec"));
    StatementReset reset(s);
    int rc;
    while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
      ChannelStat cs;
      cs.channel = static_cast<Channel>(sqlite3_column_int(s, 0));
      cs.level = sqlite3_column_int(s, 1);
      cs.codec = static_cast<uint8_t>(sqlite3_column_int(s, 2));
      cs.blobs = sqlite3_column_int64(s, 3);
      cs.bytes = sqlite3_column_int64(s, 4);
      stats.channels.push_back(cs);
    }
    if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "channel stats", __FILE__, __LINE__);
  }
  {
    SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT kind, count(*) FROM edges GROUP BY kind"));
    StatementReset reset(s);
    int rc;
    while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
      const int kind = sqlite3_column_int(s, 0);
      if (kind >= 1 && kind <= 3) stats.edges_by_kind[kind] = sqlite3_column_int64(s, 1);
    }
    if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "edge stats", __FILE__, __LINE__);
  }
  if (!in_memory_) {
    std::error_code ec;
    stats.file_bytes = static_cast<int64_t>(std::filesystem::file_size(path_, ec));
    const auto wal = std::filesystem::file_size(path_ + "-wal", ec);
    if (!ec) stats.file_bytes += static_cast<int64_t>(wal);
  }
  return stats;
}

}  // namespace spheremap::mapstore::internal
