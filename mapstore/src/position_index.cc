#include "position_index.h"

#include <algorithm>
#include <cmath>
#include <mutex>

namespace spheremap::mapstore {

void PositionIndex::Clear() {
  std::unique_lock<std::shared_mutex> lock(mu_);
  cells_.clear();
  where_.clear();
  min_cx_ = min_cy_ = 0;
  max_cx_ = max_cy_ = -1;
}

void PositionIndex::Upsert(SphereId id, const Eigen::Vector3d& p) {
  std::unique_lock<std::shared_mutex> lock(mu_);
  UpsertLocked(id, p);
}

void PositionIndex::Erase(SphereId id) {
  std::unique_lock<std::shared_mutex> lock(mu_);
  EraseLocked(id);
}

size_t PositionIndex::size() const {
  std::shared_lock<std::shared_mutex> lock(mu_);
  return where_.size();
}

void PositionIndex::UpsertLocked(SphereId id, const Eigen::Vector3d& p) {
  EraseLocked(id);
  const int64_t cx = CellX(p.x()), cy = CellX(p.y());
  cells_[Key(cx, cy)].push_back({id, p});
  where_[id] = p;
  if (max_cx_ < min_cx_) {
    min_cx_ = max_cx_ = cx;
    min_cy_ = max_cy_ = cy;
  } else {
    min_cx_ = std::min(min_cx_, cx);
    max_cx_ = std::max(max_cx_, cx);
    min_cy_ = std::min(min_cy_, cy);
    max_cy_ = std::max(max_cy_, cy);
  }
}

void PositionIndex::EraseLocked(SphereId id) {
  auto w = where_.find(id);
  if (w == where_.end()) return;
  auto c = cells_.find(Key(CellX(w->second.x()), CellX(w->second.y())));
  if (c != cells_.end()) {
    auto& v = c->second;
    v.erase(std::remove_if(v.begin(), v.end(), [&](const Entry& e) { return e.id == id; }), v.end());
    if (v.empty()) cells_.erase(c);
  }
  where_.erase(w);
}

std::vector<std::pair<double, SphereId>> PositionIndex::Nearest(const Eigen::Vector3d& p, int k, double radius) const {
  std::shared_lock<std::shared_mutex> lock(mu_);
  std::vector<std::pair<double, SphereId>> best;  // max-heap on (distance, id)
  if (k <= 0 || max_cx_ < min_cx_) return best;
  best.reserve(k + 1);
  const int64_t qx = CellX(p.x()), qy = CellX(p.y());
  // Cells at ring r (Chebyshev distance r from the query's cell) hold no point nearer than
  // (r - 1) * cell in x-y; stop once the k-th best is nearer than that, or past the radius, or
  // once the rings cover every cell ever used.
  const int64_t span = std::max({qx - min_cx_, max_cx_ - qx, qy - min_cy_, max_cy_ - qy, int64_t(0)});
  auto visit = [&](int64_t cx, int64_t cy) {
    auto it = cells_.find(Key(cx, cy));
    if (it == cells_.end()) return;
    for (const Entry& e : it->second) {
      const double d = (e.p - p).norm();
      if (d > radius) continue;
      const std::pair<double, SphereId> c{d, e.id};
      if (static_cast<int>(best.size()) < k) {
        best.push_back(c);
        std::push_heap(best.begin(), best.end());
      } else if (c < best.front()) {
        std::pop_heap(best.begin(), best.end());
        best.back() = c;
        std::push_heap(best.begin(), best.end());
      }
    }
  };
  // Rings nearer than the used cell range are empty: start at the range.
  const int64_t r0 = std::max({int64_t(0), min_cx_ - qx, qx - max_cx_, min_cy_ - qy, qy - max_cy_});
  // The rings' cost is bounded by the cells that exist, not by the area they span: once the next
  // ring would visit more grid positions than there are occupied cells, the occupied cells left
  // (those at ring >= r) are scanned directly. A map of two spheres 1e9 m apart costs two cells.
  const uint64_t budget = 4 * cells_.size() + 64;
  uint64_t spent = 0;
  for (int64_t r = r0; r <= span; ++r) {
    const double ring_min = (r - 1) * cell_;
    if (ring_min > radius) break;
    if (static_cast<int>(best.size()) == k && ring_min > best.front().first) break;
    if (r == 0) {
      visit(qx, qy);
      continue;
    }
    spent += 8 * uint64_t(r);
    if (spent > budget) {
      for (const auto& [key, entries] : cells_) {
        if (entries.empty()) continue;
        const int64_t cx = CellX(entries.front().p.x()), cy = CellX(entries.front().p.y());
        if (std::max(std::abs(cx - qx), std::abs(cy - qy)) >= r) visit(cx, cy);
      }
      break;
    }
    for (int64_t dx = -r; dx <= r; ++dx) {
      visit(qx + dx, qy - r);
      visit(qx + dx, qy + r);
    }
    for (int64_t dy = -r + 1; dy <= r - 1; ++dy) {
      visit(qx - r, qy + dy);
      visit(qx + r, qy + dy);
    }
  }
  std::sort_heap(best.begin(), best.end());
  return best;
}

void PositionIndex::InBox(const Box3& box, std::vector<SphereId>* out) const {
  std::shared_lock<std::shared_mutex> lock(mu_);
  if (max_cx_ < min_cx_ || !box.IsValid()) return;
  auto visit = [&](const std::vector<Entry>& entries) {
    for (const Entry& e : entries) {
      if (box.Contains(e.p)) out->push_back(e.id);
    }
  };
  // Cell range of the box clamped to the cells ever used (a huge box costs the map, not its area).
  auto cell_of = [&](double v, int64_t lo, int64_t hi) {
    const double c = std::floor(v / cell_);
    if (!(c > double(lo))) return lo;
    if (!(c < double(hi))) return hi;
    return static_cast<int64_t>(c);
  };
  const int64_t x0 = cell_of(box.min.x(), min_cx_, max_cx_), x1 = cell_of(box.max.x(), min_cx_, max_cx_);
  const int64_t y0 = cell_of(box.min.y(), min_cy_, max_cy_), y1 = cell_of(box.max.y(), min_cy_, max_cy_);
  const uint64_t area = uint64_t(x1 - x0 + 1) * uint64_t(y1 - y0 + 1);
  if (area > cells_.size()) {
    for (const auto& [key, entries] : cells_) visit(entries);
    return;
  }
  for (int64_t cx = x0; cx <= x1; ++cx) {
    for (int64_t cy = y0; cy <= y1; ++cy) {
      auto it = cells_.find(Key(cx, cy));
      if (it != cells_.end()) visit(it->second);
    }
  }
}

}  // namespace spheremap::mapstore
