#include "mapstore/map_store.h"

#include <cmath>

#include "mapstore/codec.h"

namespace spheremap::mapstore {

void WriteBatch::PutSphere(SphereHeader header, std::vector<EncodedBlob> blobs) {
  puts_.push_back({std::move(header), std::move(blobs)});
}
void WriteBatch::DeleteSphere(SphereId id) { deletes_.push_back(id); }
void WriteBatch::PutEdge(const Edge& edge) { edges_.push_back(edge); }
void WriteBatch::Clear() {
  puts_.clear();
  deletes_.clear();
  edges_.clear();
}
size_t WriteBatch::ApproximateBytes() const {
  size_t n = 0;
  for (const auto& p : puts_) {
    n += 256;
    for (const auto& b : p.blobs) n += b.bytes.size();
  }
  return n + edges_.size() * 400;
}

TileKey TileOfPosition(const Eigen::Vector3d& p, double tile_size) {
  return {static_cast<int32_t>(std::floor(p.x() / tile_size)), static_cast<int32_t>(std::floor(p.y() / tile_size))};
}

Result<std::vector<std::string>> MapStore::GetBlobs(SphereId id, const std::vector<std::pair<Channel, int>>& which,
                                                   Revision revision) {
  if (which.empty()) return std::vector<std::string>{};
  std::vector<std::string> out;
  out.reserve(which.size());
  for (const auto& [channel, level] : which) {
    SM_ASSIGN_OR_RETURN(std::string b, GetBlob(id, channel, level));
    out.push_back(std::move(b));
  }
  if (revision > 0) {
    // Revisions only grow: the sphere at `revision` after the reads was at it during them.
    SM_ASSIGN_OR_RETURN(SphereHeader now, GetSphereHeader(id));
    if (now.revision != revision) {
      return absl::AbortedError("sphere " + std::to_string(id) + " was rewritten while it was read");
    }
  }
  return out;
}

TileKey MapStore::TileOf(const Eigen::Vector3d& p) const { return TileOfPosition(p, tile_size()); }

Result<ImageU8> ReadImage(MapStore& store, SphereId id, Channel channel, int level) {
  SM_ASSIGN_OR_RETURN(std::string blob, store.GetBlob(id, channel, level));
  return DecodeImage(blob);
}
Result<ImageF> ReadDepth(MapStore& store, SphereId id, int level) {
  SM_ASSIGN_OR_RETURN(std::string blob, store.GetBlob(id, Channel::kDepth, level));
  return DecodeDepth(blob);
}
Result<std::vector<uint32_t>> ReadSaliency(MapStore& store, SphereId id, int level, size_t max_count) {
  SM_ASSIGN_OR_RETURN(std::string blob, store.GetBlob(id, Channel::kSaliency, level));
  return DecodeSaliency(blob, max_count);
}
Result<SalientPoints> ReadSalientPoints(MapStore& store, SphereId id, int level) {
  SM_ASSIGN_OR_RETURN(std::string blob, store.GetBlob(id, Channel::kSalientPoints, level));
  return DecodeSalientPoints(blob);
}

}  // namespace spheremap::mapstore
