#include "sqlite_store.h"

#include <atomic>
#include <fstream>
#include <shared_mutex>
#include <unordered_map>
#include <mutex>
#include <random>

namespace spheremap::mapstore::internal {

SphereHeader ReadSphereRow(sqlite3_stmt* s, int c0) {
  SphereHeader h;
  h.id = sqlite3_column_int64(s, c0 + 0);
  h.pose.translation = {sqlite3_column_double(s, c0 + 1), sqlite3_column_double(s, c0 + 2),
                        sqlite3_column_double(s, c0 + 3)};
  h.pose.rotation = Eigen::Quaterniond(sqlite3_column_double(s, c0 + 7), sqlite3_column_double(s, c0 + 4),
                                       sqlite3_column_double(s, c0 + 5), sqlite3_column_double(s, c0 + 6));
  h.stamp = sqlite3_column_double(s, c0 + 8);
  h.camera.kind = static_cast<CameraKind>(sqlite3_column_int(s, c0 + 9));
  h.camera.width = sqlite3_column_int(s, c0 + 10);
  h.camera.height = sqlite3_column_int(s, c0 + 11);
  h.camera.fx = sqlite3_column_double(s, c0 + 12);
  h.camera.fy = sqlite3_column_double(s, c0 + 13);
  h.camera.cx = sqlite3_column_double(s, c0 + 14);
  h.camera.cy = sqlite3_column_double(s, c0 + 15);
  h.num_levels = sqlite3_column_int(s, c0 + 16);
  const auto* prov = sqlite3_column_text(s, c0 + 17);
  h.provenance = prov ? reinterpret_cast<const char*>(prov) : "";
  h.revision = sqlite3_column_int64(s, c0 + 18);
  h.tile = {sqlite3_column_int(s, c0 + 19), sqlite3_column_int(s, c0 + 20)};
  return h;
}

Edge ReadEdgeRow(sqlite3_stmt* s) {
  Edge e;
  e.id = sqlite3_column_int64(s, 0);
  e.from = sqlite3_column_int64(s, 1);
  e.to = sqlite3_column_int64(s, 2);
  e.kind = static_cast<EdgeKind>(sqlite3_column_int(s, 3));
  e.from_T_to.translation = {sqlite3_column_double(s, 4), sqlite3_column_double(s, 5), sqlite3_column_double(s, 6)};
  e.from_T_to.rotation = Eigen::Quaterniond(sqlite3_column_double(s, 10), sqlite3_column_double(s, 7),
                                            sqlite3_column_double(s, 8), sqlite3_column_double(s, 9));
  const void* info = sqlite3_column_blob(s, 11);
  if (info && sqlite3_column_bytes(s, 11) == 36 * 8) std::memcpy(e.information.data(), info, 36 * 8);
  return e;
}

}  // namespace spheremap::mapstore::internal
