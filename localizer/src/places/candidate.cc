#include "localizer/places/candidate.h"

#include <algorithm>

namespace spheremap::localizer::places {

void KeepBest(std::vector<PlaceCandidate>* c, int k) {
  const size_t n = std::min(c->size(), static_cast<size_t>(std::max(0, k)));
  std::partial_sort(c->begin(), c->begin() + n, c->end(),
                    [](const PlaceCandidate& a, const PlaceCandidate& b) { return a.score > b.score; });
  c->resize(n);
}

}  // namespace spheremap::localizer::places
