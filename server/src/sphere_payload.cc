#include "sphere_payload.h"

#include <algorithm>

#include "mapstore/blob.h"
#include "mapstore/codec.h"
#include "proto/convert.h"

namespace spheremap::server {

int64_t SpherePayload::bytes() const {
  int64_t n = 0;
  for (const auto& b : blobs) n += static_cast<int64_t>(b.bytes.size());
  return n;
}

uint64_t VerifiedBlobs::Key(const void* store, SphereId id, Channel c, int level, Revision rev) {
  uint64_t h = 0x9e3779b97f4a7c15ull ^ reinterpret_cast<uintptr_t>(store);
  for (uint64_t v : {uint64_t(id), uint64_t(c), uint64_t(level), uint64_t(rev)}) {
    h ^= v + 0x9e3779b97f4a7c15ull + (h << 6) + (h >> 2);
    h *= 0xbf58476d1ce4e5b9ull;
  }
  return h;
}

bool VerifiedBlobs::Contains(const void* store, SphereId id, Channel c, int level, Revision rev) const {
  std::lock_guard<std::mutex> lock(mu_);
  return set_.count(Key(store, id, c, level, rev)) > 0;
}

void VerifiedBlobs::Insert(const void* store, SphereId id, Channel c, int level, Revision rev) {
  std::lock_guard<std::mutex> lock(mu_);
  if (set_.size() >= max_) set_.clear();
  set_.insert(Key(store, id, c, level, rev));
}

size_t BlobCache::KeyHash::operator()(const Key& k) const {
  uint64_t h = reinterpret_cast<uintptr_t>(k.store);
  for (uint64_t v : {uint64_t(k.id), uint64_t(k.channel), uint64_t(k.level), uint64_t(k.rev)}) {
    h ^= v + 0x9e3779b97f4a7c15ull + (h << 6) + (h >> 2);
  }
  return static_cast<size_t>(h * 0xbf58476d1ce4e5b9ull);
}

std::shared_ptr<const std::string> BlobCache::Get(const mapstore::MapStore* store, SphereId id, Channel c, int level,
                                                  Revision rev) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = entries_.find({store, id, static_cast<int>(c), level, rev});
  if (it == entries_.end()) return nullptr;
  if (it->second.owner.lock().get() != store) {  // a closed store's entry (its address reused)
    bytes_ -= static_cast<int64_t>(it->second.bytes->size());
    lru_.erase(it->second.lru);
    entries_.erase(it);
    return nullptr;
  }
  lru_.splice(lru_.begin(), lru_, it->second.lru);
  return it->second.bytes;
}

void BlobCache::Put(const std::shared_ptr<mapstore::MapStore>& store, SphereId id, Channel c, int level, Revision rev,
                    std::shared_ptr<const std::string> bytes) {
  const int64_t n = static_cast<int64_t>(bytes->size());
  if (n > max_ / 4) return;  // one blob never takes the cache
  std::lock_guard<std::mutex> lock(mu_);
  const Key key{store.get(), id, static_cast<int>(c), level, rev};
  if (entries_.count(key)) return;
  lru_.push_front(key);
  entries_.emplace(key, Entry{store, std::move(bytes), lru_.begin()});
  bytes_ += n;
  while (bytes_ > max_ && !lru_.empty()) {
    auto last = entries_.find(lru_.back());
    bytes_ -= static_cast<int64_t>(last->second.bytes->size());
    entries_.erase(last);
    lru_.pop_back();
  }
}

int64_t BlobCache::bytes() const {
  std::lock_guard<std::mutex> lock(mu_);
  return bytes_;
}

namespace {

Result<SpherePayload> LoadOnce(const std::shared_ptr<mapstore::MapStore>& store_ptr, SphereId id,
                               const BlobSelection& selection, VerifiedBlobs* verified, BlobCache* cache) {
  mapstore::MapStore& store = *store_ptr;
  SpherePayload out;
  SM_ASSIGN_OR_RETURN(out.header, store.GetSphereHeader(id));
  const Revision rev = out.header.revision;
  // What the cache holds is verified; the rest is read at once (one round trip on a database).
  std::vector<std::shared_ptr<const std::string>> cached;
  std::vector<std::pair<Channel, int>> wanted, missing;
  for (const BlobInfo& info : out.header.blobs) {
    if (!selection.Wants(info.channel, info.level)) continue;
    wanted.push_back({info.channel, info.level});
    cached.push_back(cache ? cache->Get(&store, id, info.channel, info.level, rev) : nullptr);
    if (!cached.back()) missing.push_back({info.channel, info.level});
  }
  // The blobs of this header's revision (Aborted if it was rewritten since: read again).
  SM_ASSIGN_OR_RETURN(std::vector<std::string> read, store.GetBlobs(id, missing, rev));
  size_t next = 0;
  for (size_t i = 0; i < wanted.size(); ++i) {
    const auto [channel, level] = wanted[i];
    std::string bytes;
    if (cached[i]) {
      bytes = *cached[i];
    } else {
      bytes = std::move(read[next++]);
      const bool known = verified && verified->Contains(&store, id, channel, level, rev);
      if (!known) {
        mapstore::BlobHeader bh;
        std::string_view payload;
        if (Status st = mapstore::ParseBlob(bytes, &bh, &payload); !st.ok()) {
          return absl::DataLossError("sphere " + std::to_string(id) + " " + ChannelName(channel) + " level " +
                                     std::to_string(level) + ": " + std::string(st.message()));
        }
        if (verified) verified->Insert(&store, id, channel, level, rev);
      }
      if (cache) cache->Put(store_ptr, id, channel, level, rev, std::make_shared<const std::string>(bytes));
    }
    if (channel == Channel::kSaliency && selection.saliency_budget > 0) {
      SM_ASSIGN_OR_RETURN(bytes, mapstore::TruncateSaliency(bytes, selection.saliency_budget));
    }
    out.blobs.push_back({channel, level, std::move(bytes)});
  }
  return out;
}

}  // namespace

Result<SpherePayload> LoadSphere(const std::shared_ptr<mapstore::MapStore>& store, SphereId id,
                                 const BlobSelection& selection, VerifiedBlobs* verified, BlobCache* cache) {
  // A sphere rewritten between its header and its blobs is read again (twice at most).
  Result<SpherePayload> out = absl::AbortedError("");
  for (int attempt = 0; attempt < 3; ++attempt) {
    out = LoadOnce(store, id, selection, verified, cache);
    if (out.ok() || out.status().code() != absl::StatusCode::kAborted) return out;
  }
  return out;
}

}  // namespace spheremap::server
