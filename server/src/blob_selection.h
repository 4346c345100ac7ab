#pragma once
// Which blobs of a sphere a request asks for (channels, level, saliency budget), and what they
// weigh from the header's blob list. Shared by the request checks, the payload loader and the
// stream planner's costs.
// Thread-safety: plain values and pure functions.

#include <cstdint>
#include <vector>

#include "mapstore/types.h"

namespace spheremap::server {

struct BlobSelection {
  std::vector<Channel> channels;  // empty = all
  int level = -1;                 // -1 = every level
  uint32_t saliency_budget = 0;   // 0 = as stored
  bool Wants(Channel c, int level) const;
};

// Bytes the selection would send of a sphere, from its header's blob list (no blob read).
int64_t SelectedBytes(const SphereHeader& header, const BlobSelection& selection);

}  // namespace spheremap::server
