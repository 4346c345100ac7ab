#include "sqlite_store.h"

#include <atomic>
#include <fstream>
#include <shared_mutex>
#include <unordered_map>
#include <mutex>
#include <random>

namespace spheremap::mapstore::internal {

Lease::~Lease() {
  if (conn_) store_->Release(conn_, writer_);
}

Result<Lease> SqliteMapStore::Writer() {
  writer_mu_.lock();
  return Lease(this, writer_.get(), true);
}

Result<Lease> SqliteMapStore::Reader() {
  if (in_memory_) return Writer();  // one private connection serves everything
  {
    std::lock_guard<std::mutex> lock(pool_mu_);
    if (!idle_readers_.empty()) {
      Connection* c = idle_readers_.back().release();
      idle_readers_.pop_back();
      return Lease(this, c, false);
    }
    ++open_readers_;
  }
  auto c = std::make_unique<Connection>();
  Status st = OpenConnection(c.get(), false);
  if (!st.ok()) {
    std::lock_guard<std::mutex> lock(pool_mu_);
    --open_readers_;
    return st;
  }
  return Lease(this, c.release(), false);
}

void SqliteMapStore::Release(Connection* c, bool writer) {
  if (writer) {
    writer_mu_.unlock();
    return;
  }
  std::lock_guard<std::mutex> lock(pool_mu_);
  if (static_cast<int>(idle_readers_.size()) < options_.max_readers) {
    idle_readers_.emplace_back(c);
  } else {
    --open_readers_;
    delete c;
  }
}

}  // namespace spheremap::mapstore::internal
