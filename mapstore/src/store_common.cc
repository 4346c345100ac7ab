#include "store_common.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <string_view>

#include "mapstore/blob.h"
#include "mapstore/blob_check.h"

namespace spheremap::mapstore::internal {

uint64_t Fnv1a(const void* data, size_t n, uint64_t h) {
  const auto* p = static_cast<const uint8_t*>(data);
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  return h;
}

Status ValidatePut(const WriteBatch::Put& put, const Options& options) {
  const SphereHeader& h = put.header;
  const std::string who = "sphere " + std::to_string(h.id) + ": ";
  if (h.id < 0) return absl::InvalidArgumentError(who + "negative id");
  if (!h.pose.IsValid()) return absl::InvalidArgumentError(who + "pose is not finite or its quaternion is not unit");
  if (h.pose.translation.cwiseAbs().maxCoeff() > options.world_extent_m) {
    return absl::InvalidArgumentError(who + "position is outside the world extent (+-" +
                                      std::to_string(options.world_extent_m) + " m)");
  }
  if (!std::isfinite(h.stamp)) return absl::InvalidArgumentError(who + "stamp is not finite");
  if (h.provenance.size() > kMaxProvenanceBytes) {
    // Headers travel in every nearest-query reply: a large one would push replies past the
    // message limit for every client.
    return absl::InvalidArgumentError(who + "provenance of " + std::to_string(h.provenance.size()) +
                                      " bytes is over the limit of " + std::to_string(kMaxProvenanceBytes));
  }
  Status camera = CheckSphereCamera(h);
  if (!camera.ok()) return absl::InvalidArgumentError(who + std::string(camera.message()));
  for (size_t i = 0; i < put.blobs.size(); ++i) {
    const EncodedBlob& b = put.blobs[i];
    if (options.validate_blobs) {
      Status st = CheckSphereBlob(h, b);
      if (!st.ok()) return absl::InvalidArgumentError(who + std::string(st.message()));
    } else {
      BlobHeader bh;
      std::string_view payload;
      Status st = ParseBlob(b.bytes, &bh, &payload);
      if (!st.ok()) return absl::InvalidArgumentError(who + "blob " + std::to_string(i) + ": " + std::string(st.message()));
      if (bh.channel != b.channel) return absl::InvalidArgumentError(who + "blob channel differs from its header");
      if (b.level < 0 || b.level >= h.num_levels) return absl::InvalidArgumentError(who + "blob level out of range");
    }
    for (size_t j = 0; j < i; ++j) {
      if (put.blobs[j].channel == b.channel && put.blobs[j].level == b.level) {
        return absl::InvalidArgumentError(who + "two blobs for one channel and level");
      }
    }
  }
  return absl::OkStatus();
}

uint64_t SphereHash(const WriteBatch::Put& put) {
  const SphereHeader& h = put.header;
  const Eigen::Quaterniond q = CanonicalRotation(h.pose.rotation);
  // + 0.0 makes -0.0 the +0.0 it equals: SQLite reads a stored -0.0 back as 0.0 (and PostgreSQL
  // keeps the sign), so hashing the sign would make a copy's hash differ from its source's.
  double v[16] = {h.pose.translation.x(), h.pose.translation.y(), h.pose.translation.z(), q.x(), q.y(), q.z(),
                  q.w(), h.stamp, double(h.num_levels), double(static_cast<int>(h.camera.kind)),
                  double(h.camera.width), double(h.camera.height), h.camera.fx, h.camera.fy, h.camera.cx,
                  h.camera.cy};
  for (double& x : v) x += 0.0;
  uint64_t hash = Fnv1a(v, 15 * sizeof(double));
  hash = Fnv1a(&v[15], sizeof(double), hash);
  hash = Fnv1a(h.provenance.data(), h.provenance.size(), hash);
  uint64_t blobs = 0;
  for (const EncodedBlob& b : put.blobs) {
    const uint8_t key[2] = {static_cast<uint8_t>(b.channel), static_cast<uint8_t>(b.level)};
    uint64_t one = Fnv1a(key, 2);
    const uint64_t size = b.bytes.size();
    one = Fnv1a(&size, sizeof(size), one);
    if (b.bytes.size() >= kBlobHeaderSize) one = Fnv1a(b.bytes.data() + kBlobHeaderSize - 4, 4, one);  // its CRC
    blobs ^= one;
  }
  return Fnv1a(&blobs, sizeof(blobs), hash);
}

Status ValidateEdge(const Edge& e) {
  if (!e.from_T_to.IsValid()) return absl::InvalidArgumentError("edge pose is not finite or not unit");
  if (!e.information.allFinite()) return absl::InvalidArgumentError("edge information is not finite");
  if (e.from <= 0 || e.to <= 0) return absl::InvalidArgumentError("edge ends must be sphere ids > 0");
  return absl::OkStatus();
}

std::array<double, 7> EdgePoseValues(const Edge& e) {
  const Eigen::Quaterniond q = CanonicalRotation(e.from_T_to.rotation);
  return {e.from_T_to.translation.x(), e.from_T_to.translation.y(), e.from_T_to.translation.z(),
          q.x(), q.y(), q.z(), q.w()};
}

Status CheckNearestQuery(const Eigen::Vector3d& p, int k, double radius, double world_extent_m) {
  if (!p.allFinite()) return absl::InvalidArgumentError("query position is not finite");
  if (p.cwiseAbs().maxCoeff() > world_extent_m) {
    return absl::InvalidArgumentError("query position is outside the world extent (+-" +
                                      std::to_string(world_extent_m) + " m)");
  }
  if (k <= 0) return absl::InvalidArgumentError("k must be positive");
  if (!(radius > 0)) return absl::InvalidArgumentError("radius must be positive");
  return absl::OkStatus();
}

Status CheckMapInfoUpdate(const std::string& name, bool has_origin, double lat, double lon, double alt) {
  if (name.empty()) return absl::InvalidArgumentError("map name must not be empty");
  if (has_origin && !(std::isfinite(lat) && std::isfinite(lon) && std::isfinite(alt) && std::abs(lat) <= 90 &&
                      std::abs(lon) <= 180)) {
    return absl::InvalidArgumentError("geodetic origin out of range");
  }
  return absl::OkStatus();
}

std::string NewUuid() {
  std::random_device rd;
  std::mt19937_64 gen((uint64_t(rd()) << 32) ^ rd());
  char buf[40];
  const uint64_t a = gen(), b = gen();
  std::snprintf(buf, sizeof(buf), "%08x-%04x-4%03x-%04x-%012llx", uint32_t(a >> 32), uint32_t(a >> 16) & 0xffff,
                uint32_t(a) & 0xfff, (uint32_t(b >> 48) & 0x3fff) | 0x8000,
                static_cast<unsigned long long>(b & 0xffffffffffffull));
  return buf;
}

namespace {

class PagedIterator final : public SphereIterator {
 public:
  explicit PagedIterator(ScanFn scan) : scan_(std::move(scan)) {}
  bool Valid() const override { return status_.ok() && pos_ < page_.size(); }
  void SeekToFirst() override { Seek(std::numeric_limits<SphereId>::min()); }
  void Seek(SphereId id) override { Load(id); }
  void Next() override {
    if (++pos_ >= page_.size() && !page_.empty() && page_.size() == kPage) Load(page_.back().id + 1);
  }
  const SphereHeader& header() const override { return page_[pos_]; }
  Status status() const override { return status_; }

 private:
  static constexpr size_t kPage = 256;
  void Load(SphereId from) {
    pos_ = 0;
    auto r = scan_(from, static_cast<int>(kPage));
    if (!r.ok()) {
      status_ = r.status();
      page_.clear();
      return;
    }
    page_ = std::move(*r);
  }
  ScanFn scan_;
  std::vector<SphereHeader> page_;
  size_t pos_ = 0;
  Status status_;
};

}  // namespace

std::unique_ptr<SphereIterator> NewPagedSphereIterator(ScanFn scan) {
  return std::make_unique<PagedIterator>(std::move(scan));
}

std::vector<Neighbor> NeighborsOf(const std::vector<std::pair<double, SphereId>>& candidates, const HeaderCache& headers) {
  std::vector<Neighbor> hits;
  hits.reserve(candidates.size());
  for (const auto& [d, id] : candidates) {
    auto it = headers.find(id);
    if (it != headers.end()) hits.push_back({it->second, d});
  }
  return hits;
}

std::vector<SphereHeader> HeadersOf(std::vector<SphereId> ids, const HeaderCache& headers, const BlobListCache& blobs) {
  std::sort(ids.begin(), ids.end());
  std::vector<SphereHeader> out;
  out.reserve(ids.size());
  for (SphereId id : ids) {
    auto it = headers.find(id);
    if (it == headers.end()) continue;
    out.push_back(it->second);
    auto b = blobs.find(id);
    if (b != blobs.end()) out.back().blobs = b->second;
  }
  return out;
}

std::pair<TileKey, TileKey> TileRange(const Box3& box, double tile_size) {
  const double lim = 2e9 * tile_size;
  const Eigen::Vector3d lo = box.min.cwiseMax(Eigen::Vector3d::Constant(-lim));
  const Eigen::Vector3d hi = box.max.cwiseMin(Eigen::Vector3d::Constant(lim));
  return {TileOfPosition(lo, tile_size), TileOfPosition(hi, tile_size)};
}

}  // namespace spheremap::mapstore::internal
