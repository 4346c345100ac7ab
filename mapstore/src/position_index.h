#pragma once
// An in-memory index of sphere positions (exact doubles) on a uniform x-y grid, for Nearest
// without the R*Tree (MapStore Options::memory_index). 32 bytes per sphere plus the grid.
// Thread-safety: every method may be called from any thread (a reader-writer lock inside).

#include <cstdint>
#include <shared_mutex>
#include <unordered_map>
#include <utility>
#include <vector>

#include "mapstore/types.h"

namespace spheremap::mapstore {

class PositionIndex {
 public:
  explicit PositionIndex(double cell_size) : cell_(cell_size) {}

  void Clear();
  void Upsert(SphereId id, const Eigen::Vector3d& p);
  void Erase(SphereId id);
  size_t size() const;
  // The k nearest within `radius` (exact distances), nearest first, ties by id.
  std::vector<std::pair<double, SphereId>> Nearest(const Eigen::Vector3d& p, int k, double radius) const;
  // Ids of the spheres inside `box` (inclusive), in no order, appended to `out`. Costs the cells the
  // box overlaps or the cells that exist, whichever is fewer.
  void InBox(const Box3& box, std::vector<SphereId>* out) const;

 private:
  struct Entry {
    SphereId id;
    Eigen::Vector3d p;
  };
  int64_t CellX(double x) const { return static_cast<int64_t>(std::floor(x / cell_)); }
  static uint64_t Key(int64_t cx, int64_t cy) { return (uint64_t(cx) << 32) ^ (uint64_t(cy) & 0xffffffffu); }
  void UpsertLocked(SphereId id, const Eigen::Vector3d& p);
  void EraseLocked(SphereId id);

  const double cell_;
  mutable std::shared_mutex mu_;
  std::unordered_map<uint64_t, std::vector<Entry>> cells_;
  std::unordered_map<SphereId, Eigen::Vector3d> where_;
  int64_t min_cx_ = 0, max_cx_ = -1, min_cy_ = 0, max_cy_ = -1;  // cell range ever used
};

}  // namespace spheremap::mapstore
