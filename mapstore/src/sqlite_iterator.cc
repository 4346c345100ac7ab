#include "sqlite_store.h"

#include <atomic>
#include <fstream>
#include <shared_mutex>
#include <unordered_map>
#include <mutex>
#include <random>

namespace spheremap::mapstore::internal {

namespace {

class SqliteIterator final : public SphereIterator {
 public:
  explicit SqliteIterator(SqliteMapStore* store) : store_(store) {}
  bool Valid() const override { return status_.ok() && pos_ < batch_.size(); }
  void SeekToFirst() override { Seek(std::numeric_limits<SphereId>::min()); }
  void Seek(SphereId id) override { Load(id); }
  void Next() override {
    if (++pos_ >= batch_.size() && !batch_.empty() && batch_.size() == kBatch) Load(batch_.back().id + 1);
  }
  const SphereHeader& header() const override { return batch_[pos_]; }
  Status status() const override { return status_; }

 private:
  static constexpr size_t kBatch = 256;
  void Load(SphereId from) {
    pos_ = 0;
    auto r = store_->ScanFrom(from, kBatch);
    if (!r.ok()) {
      status_ = r.status();
      batch_.clear();
      return;
    }
    batch_ = std::move(*r);
  }
  SqliteMapStore* store_;
  std::vector<SphereHeader> batch_;
  size_t pos_ = 0;
  Status status_;
};

}  // namespace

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

std::unique_ptr<SphereIterator> SqliteMapStore::NewSphereIterator() { return std::make_unique<SqliteIterator>(this); }

}  // namespace spheremap::mapstore::internal
