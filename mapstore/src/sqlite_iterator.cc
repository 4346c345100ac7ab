#include "sqlite_store.h"

#include <atomic>
#include <fstream>
#include <shared_mutex>
#include <unordered_map>
#include <mutex>
#include <random>

namespace spheremap::mapstore::internal {

Result<std::vector<SphereHeader>> SqliteMapStore::ScanFrom(SphereId from, int limit) {
  SM_ASSIGN_OR_RETURN(Lease c, Reader());
  ReadTransaction txn(*c);
  SM_ASSIGN_OR_RETURN(sqlite3_stmt * s, c->Prepare("SELECT " SPHERE_COLUMNS " FROM spheres s JOIN tiles t ON t.id = s.tile_id"
                                                   " WHERE s.id >= ? ORDER BY s.id LIMIT ?"));
  std::vector<SphereHeader> out;
  {
    StatementReset reset(s);
    sqlite3_bind_int64(s, 1, from);
    sqlite3_bind_int(s, 2, limit);
    int rc;
    while ((rc = sqlite3_step(s)) == SQLITE_ROW) out.push_back(ReadSphereRow(s));
    if (rc != SQLITE_DONE) return SqliteStatus(c->db(), rc, "scan spheres", __FILE__, __LINE__);
  }
  for (auto& h : out) SM_RETURN_IF_ERROR(FillBlobInfo(*c, &h));
  return out;
}

std::unique_ptr<SphereIterator> SqliteMapStore::NewSphereIterator() {
  return NewPagedSphereIterator([this](SphereId from, int limit) { return ScanFrom(from, limit); });
}

}  // namespace spheremap::mapstore::internal
