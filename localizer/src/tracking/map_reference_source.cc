#include "localizer/tracking/map_reference_source.h"

#include <algorithm>
#include <chrono>
#include <limits>

namespace spheremap::localizer {

MapReferenceSource::MapReferenceSource(mapstore::MapStore& store, MapReferenceSourceOptions options)
    : store_(store), options_(options) {
  if (options_.decoded_spheres < 1) {
    status_ = absl::InvalidArgumentError("MapReferenceSource: decoded_spheres must be >= 1");
    return;
  }
  if (options_.spheres_ahead < 0 || !(options_.decode_lookahead_s >= 0) || !(options_.ahead_radius >= 0)) {
    status_ = absl::InvalidArgumentError(
        "MapReferenceSource: spheres_ahead, decode_lookahead_s and ahead_radius must be >= 0");
    return;
  }
  if (options_.spheres_ahead > 0) thread_ = std::thread([this] { DecodeAheadLoop(); });
}

MapReferenceSource::~MapReferenceSource() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void MapReferenceSource::UpdatePose(const Eigen::Vector3d& position, const Eigen::Vector3d& velocity) {
  if (!thread_.joinable()) return;  // no decoding ahead: Nearest decodes what it returns
  {
    std::lock_guard<std::mutex> lock(mu_);
    const Eigen::Vector3d v = velocity.allFinite() ? velocity : Eigen::Vector3d::Zero();
    if (!position.allFinite()) return;
    ahead_ = position + v * options_.decode_lookahead_s;
    have_pose_ = pose_dirty_ = true;
  }
  cv_.notify_all();
}

Result<std::shared_ptr<const ReadySphere>> MapReferenceSource::Decode(SphereId id) {
  // The channels a server streams to a localiser (client::StreamerOptions::channels).
  SM_ASSIGN_OR_RETURN(SphereHeader full, store_.GetSphereHeader(id));
  std::vector<mapstore::EncodedBlob> blobs;
  for (const BlobInfo& b : full.blobs) {
    const bool wanted = options_.salient_level ? b.channel == Channel::kSalientPoints
                                               : (b.channel == Channel::kIntensity || b.channel == Channel::kDepth ||
                                                  b.channel == Channel::kSaliency);
    if (!wanted) continue;
    SM_ASSIGN_OR_RETURN(std::string bytes, store_.GetBlob(id, b.channel, b.level));
    blobs.push_back({b.channel, b.level, std::move(bytes)});
  }
  RegistrationReference reference;
  if (options_.salient_level) {
    SM_ASSIGN_OR_RETURN(std::vector<SalientPoints> levels, DecodeSalientLevels(full, blobs));
    SM_ASSIGN_OR_RETURN(reference, RegistrationReference::FromSalient(full.camera, levels));
  } else {
    SM_ASSIGN_OR_RETURN(PreparedSphere prepared, DecodePreparedSphere(full, blobs));
    SM_ASSIGN_OR_RETURN(reference, RegistrationReference::FromPrepared(prepared));
  }
  auto ready = std::make_shared<ReadySphere>();
  ready->header = std::move(full);
  ready->reference = std::move(reference);
  return std::shared_ptr<const ReadySphere>(std::move(ready));
}

std::shared_ptr<const ReadySphere> MapReferenceSource::Acquire(const SphereHeader& header, bool ahead) {
  const Key key(header.id, header.revision);
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    if (auto it = cache_.find(key); it != cache_.end()) {
      it->second.last_used = ++clock_;
      if (!ahead) ++counters_.hits;
      return it->second.sphere;
    }
    if (bad_.count(key) || !status_.ok()) return nullptr;
    if (!decoding_.count(key)) break;
    cv_.wait(lock);  // the other thread is decoding it
  }
  decoding_.insert(key);
  lock.unlock();
  const auto t0 = std::chrono::steady_clock::now();
  auto ready = Decode(header.id);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  lock.lock();
  decoding_.erase(key);
  counters_.decode_ms += ms;
  std::shared_ptr<const ReadySphere> out;
  if (!ready.ok()) {
    const absl::StatusCode code = ready.status().code();
    if (code == absl::StatusCode::kDataLoss || code == absl::StatusCode::kNotFound ||
        code == absl::StatusCode::kInvalidArgument) {
      ++counters_.decode_errors;  // this sphere is damaged: skipped, the others still serve
      bad_.insert(key);
    } else {
      status_ = ready.status();  // the store itself failed
    }
  } else {
    ++counters_.decoded;
    if (ahead) ++counters_.decoded_ahead;
    while (cache_.size() >= static_cast<size_t>(options_.decoded_spheres)) {
      auto oldest = cache_.begin();
      for (auto it = cache_.begin(); it != cache_.end(); ++it) {
        if (it->second.last_used < oldest->second.last_used) oldest = it;
      }
      cache_.erase(oldest);
    }
    cache_[key] = {*ready, ++clock_};
    out = *ready;
  }
  lock.unlock();
  cv_.notify_all();
  return out;
}

void MapReferenceSource::DecodeAheadLoop() {
  for (;;) {
    Eigen::Vector3d ahead;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [&] { return stop_ || pose_dirty_; });
      if (stop_) return;
      pose_dirty_ = false;
      if (!status_.ok()) continue;
      ahead = ahead_;
    }
    auto near = store_.Nearest(ahead, options_.spheres_ahead, options_.ahead_radius);
    if (!near.ok()) {
      {
        std::lock_guard<std::mutex> lock(mu_);
        status_ = near.status();
      }
      cv_.notify_all();
      continue;
    }
    for (const mapstore::Neighbor& n : *near) {
      {
        std::lock_guard<std::mutex> lock(mu_);
        if (stop_) return;
      }
      Acquire(n.header, /*ahead=*/true);
    }
  }
}

std::vector<std::shared_ptr<const ReadySphere>> MapReferenceSource::Nearest(const Eigen::Vector3d& position, int k,
                                                                            double max_distance) {
  std::vector<std::shared_ptr<const ReadySphere>> out;
  if (k < 1 || !status().ok()) return out;
  // A damaged sphere among the nearest is skipped and the next one serves: ask for k more than
  // the spheres known damaged, and again while decoding finds new damaged ones (each round marks
  // at least one more, so this ends).
  for (;;) {
    size_t known_bad;
    {
      std::lock_guard<std::mutex> lock(mu_);
      known_bad = bad_.size();
    }
    const int ask = k + static_cast<int>(known_bad);
    auto near = store_.Nearest(position, ask, max_distance);
    if (!near.ok()) {
      std::lock_guard<std::mutex> lock(mu_);
      status_ = near.status();
      return {};
    }
    out.clear();
    for (const mapstore::Neighbor& n : *near) {
      if (static_cast<int>(out.size()) >= k) break;
      if (auto ready = Acquire(n.header, /*ahead=*/false)) out.push_back(std::move(ready));
      if (!status().ok()) return {};
    }
    size_t bad_now;
    {
      std::lock_guard<std::mutex> lock(mu_);
      bad_now = bad_.size();
    }
    if (static_cast<int>(out.size()) >= k || static_cast<int>(near->size()) < ask || bad_now == known_bad) break;
  }
  return out;
}

bool MapReferenceSource::WaitUntilReady(const Eigen::Vector3d& position, double max_distance, double) {
  return !Nearest(position, 1, max_distance).empty();
}

bool MapReferenceSource::WaitForNearest(const Eigen::Vector3d& position, double max_distance, double timeout_s) {
  // Without decoding ahead nothing is ever being decoded while the caller waits: no store query
  // on every registered frame.
  if (!thread_.joinable()) return true;
  auto near = store_.Nearest(position, 1, max_distance);
  if (!near.ok() || near->empty()) return true;
  const Key key(near->front().header.id, near->front().header.revision);
  std::unique_lock<std::mutex> lock(mu_);
  return cv_.wait_for(lock, std::chrono::microseconds(static_cast<int64_t>(std::max(0.0, timeout_s) * 1e6)),
                      [&] { return stop_ || !decoding_.count(key); });
}

Status MapReferenceSource::status() const {
  std::lock_guard<std::mutex> lock(mu_);
  return status_;
}

MapReferenceSourceCounters MapReferenceSource::counters() const {
  std::lock_guard<std::mutex> lock(mu_);
  return counters_;
}

}  // namespace spheremap::localizer
