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

Result<SpherePayload> LoadSphere(mapstore::MapStore& store, SphereId id, const BlobSelection& selection,
                                 VerifiedBlobs* verified) {
  SpherePayload out;
  SM_ASSIGN_OR_RETURN(out.header, store.GetSphereHeader(id));
  for (const BlobInfo& info : out.header.blobs) {
    if (!selection.Wants(info.channel, info.level)) continue;
    SM_ASSIGN_OR_RETURN(std::string bytes, store.GetBlob(id, info.channel, info.level));
    const bool known = verified && verified->Contains(&store, id, info.channel, info.level, out.header.revision);
    if (!known) {
      mapstore::BlobHeader bh;
      std::string_view payload;
      if (Status st = mapstore::ParseBlob(bytes, &bh, &payload); !st.ok()) {
        return absl::DataLossError("sphere " + std::to_string(id) + " " + ChannelName(info.channel) + " level " +
                                   std::to_string(info.level) + ": " + std::string(st.message()));
      }
      if (verified) verified->Insert(&store, id, info.channel, info.level, out.header.revision);
    }
    if (info.channel == Channel::kSaliency && selection.saliency_budget > 0) {
      SM_ASSIGN_OR_RETURN(bytes, mapstore::TruncateSaliency(bytes, selection.saliency_budget));
    }
    out.blobs.push_back({info.channel, info.level, std::move(bytes)});
  }
  return out;
}

}  // namespace spheremap::server
