#pragma once
// Place recognition at query time: the map's per-group models and indices (place_index.h), a
// query image embedded by each group's model and ranked against every sphere of the group by
// cosine similarity; candidates of all groups (or of those near a coarse prior) merged by score.
// When the query camera is known and every group's index has appearance signatures
// (view_signature.h), spheres are ranked by those instead: on the synthetic city they find the
// right place 5x as often as the embedding (docs/PERFORMANCE.md, session 13).
// Each candidate carries the yaw at which its sphere looked most like the query, the start of the
// dense registration that verifies it (localizer/relocalise.h).
// Thread-safety: const methods may be called from several threads at once.

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "localizer/places/candidate.h"
#include "localizer/places/place_index.h"
#include "localizer/places/place_model.h"
#include "mapstore/map_store.h"

namespace spheremap::localizer::places {

class PlaceRecognizer {
 public:
  // NotFound when the map has no place models ("run spheremap train-places").
  static Result<PlaceRecognizer> Load(mapstore::MapStore& store);

  // A pinhole (or any perspective) query image, RGB or grey.
  Result<std::vector<PlaceCandidate>> Query(const ImageU8& image, const PlaceQueryOptions& options = {}) const;
  // An equirectangular query: views at the index's yaws, compared at every cyclic shift.
  Result<std::vector<PlaceCandidate>> QueryPanorama(const ImageU8& equirect, const PlaceQueryOptions& options = {}) const;

  // A client that embeds by itself: the model of a group, and ranking a descriptor of that model
  // (the network's output as Describe gives it; the index's centring is applied here).
  std::vector<std::string> group_names() const;
  Result<std::vector<float>> Describe(const std::string& group, const ImageU8& image) const;
  Result<std::vector<PlaceCandidate>> QueryDescriptor(const std::string& group, const std::vector<float>& descriptor,
                                                      const PlaceQueryOptions& options = {}) const;
  size_t spheres() const;

  PlaceRecognizer();
  ~PlaceRecognizer();
  PlaceRecognizer(PlaceRecognizer&&) noexcept;
  PlaceRecognizer& operator=(PlaceRecognizer&&) noexcept;

 private:
  struct Group {
    PlaceModel model;
    PlaceIndex index;
    std::string name;
  };
  const Group* Find(const std::string& name) const;
  // Candidates of one group from one embedding; appends to `out`.
  void Rank(const Group& g, const float* q, const PlaceQueryOptions& o, std::vector<PlaceCandidate>* out) const;
  // Candidates of one group by the query's appearance signature; appends to `out`.
  void RankSignatures(const Group& g, const int8_t* q, float q_scale, const PlaceQueryOptions& o,
                      std::vector<PlaceCandidate>* out) const;
  std::vector<Group> groups_;
};

}  // namespace spheremap::localizer::places
