#include "localizer/tracking/map_reference_source.h"

#include <chrono>
#include <limits>

namespace spheremap::localizer {

MapReferenceSource::MapReferenceSource(mapstore::MapStore& store, MapReferenceSourceOptions options)
    : store_(store), options_(options) {
  if (options_.decoded_spheres < 1) status_ = absl::InvalidArgumentError("MapReferenceSource: decoded_spheres must be >= 1");
}

void MapReferenceSource::UpdatePose(const Eigen::Vector3d&, const Eigen::Vector3d&) {
  // Nothing ahead of time: Nearest decodes what it returns (a local file answers in milliseconds).
}

std::shared_ptr<const ReadySphere> MapReferenceSource::Decoded(const SphereHeader& header) {
  const auto key = std::make_pair(header.id, header.revision);
  if (auto it = cache_.find(key); it != cache_.end()) {
    it->second.last_used = ++clock_;
    ++counters_.hits;
    return it->second.sphere;
  }
  if (bad_.count(key)) return nullptr;
  const auto t0 = std::chrono::steady_clock::now();
  // The channels a server streams to a localiser (client::StreamerOptions::channels).
  auto decode = [&]() -> Result<std::shared_ptr<const ReadySphere>> {
    SM_ASSIGN_OR_RETURN(SphereHeader full, store_.GetSphereHeader(header.id));
    std::vector<mapstore::EncodedBlob> blobs;
    for (const BlobInfo& b : full.blobs) {
      if (b.channel != Channel::kIntensity && b.channel != Channel::kDepth && b.channel != Channel::kSaliency) continue;
      SM_ASSIGN_OR_RETURN(std::string bytes, store_.GetBlob(header.id, b.channel, b.level));
      blobs.push_back({b.channel, b.level, std::move(bytes)});
    }
    SM_ASSIGN_OR_RETURN(PreparedSphere prepared, DecodePreparedSphere(full, blobs));
    SM_ASSIGN_OR_RETURN(RegistrationReference reference, RegistrationReference::FromPrepared(prepared));
    auto ready = std::make_shared<ReadySphere>();
    ready->header = std::move(full);
    ready->reference = std::move(reference);
    return std::shared_ptr<const ReadySphere>(std::move(ready));
  };
  auto ready = decode();
  counters_.decode_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  if (!ready.ok()) {
    const absl::StatusCode code = ready.status().code();
    if (code == absl::StatusCode::kDataLoss || code == absl::StatusCode::kNotFound ||
        code == absl::StatusCode::kInvalidArgument) {
      ++counters_.decode_errors;  // this sphere is damaged: skipped, the others still serve
      bad_.insert(key);
    } else {
      status_ = ready.status();  // the store itself failed
    }
    return nullptr;
  }
  ++counters_.decoded;
  while (cache_.size() >= static_cast<size_t>(options_.decoded_spheres)) {
    auto oldest = cache_.begin();
    for (auto it = cache_.begin(); it != cache_.end(); ++it) {
      if (it->second.last_used < oldest->second.last_used) oldest = it;
    }
    cache_.erase(oldest);
  }
  cache_[key] = {*ready, ++clock_};
  return *ready;
}

std::vector<std::shared_ptr<const ReadySphere>> MapReferenceSource::Nearest(const Eigen::Vector3d& position, int k,
                                                                            double max_distance) {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<std::shared_ptr<const ReadySphere>> out;
  if (!status_.ok() || k < 1) return out;
  // A damaged sphere among the nearest is skipped and the next one serves: ask for k more than
  // the spheres known damaged, and again while decoding finds new damaged ones (each round marks
  // at least one more, so this ends).
  for (;;) {
    const size_t known_bad = bad_.size();
    const int ask = k + static_cast<int>(known_bad);
    auto near = store_.Nearest(position, ask, max_distance);
    if (!near.ok()) {
      status_ = near.status();
      return {};
    }
    out.clear();
    for (const mapstore::Neighbor& n : *near) {
      if (static_cast<int>(out.size()) >= k) break;
      if (auto ready = Decoded(n.header)) out.push_back(std::move(ready));
      if (!status_.ok()) return {};
    }
    if (static_cast<int>(out.size()) >= k || static_cast<int>(near->size()) < ask || bad_.size() == known_bad) break;
  }
  return out;
}

bool MapReferenceSource::WaitUntilReady(const Eigen::Vector3d& position, double max_distance, double) {
  return !Nearest(position, 1, max_distance).empty();
}

bool MapReferenceSource::WaitForNearest(const Eigen::Vector3d&, double, double) { return true; }

Status MapReferenceSource::status() const {
  std::lock_guard<std::mutex> lock(mu_);
  return status_;
}

MapReferenceSourceCounters MapReferenceSource::counters() const {
  std::lock_guard<std::mutex> lock(mu_);
  return counters_;
}

}  // namespace spheremap::localizer
