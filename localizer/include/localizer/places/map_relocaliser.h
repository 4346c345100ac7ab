#pragma once
// Global relocalisation against a map without a prior (Meilland et al. 5.4, shortened by learned
// place recognition): the query image's place candidates (PlaceRecognizer), each verified by dense
// registration at the coarsest pyramid levels from the candidate's yaw and its neighbours, the
// best refined at full resolution (localizer/relocalise.h). Candidate spheres are decoded from the
// map once and kept (a bounded cache).
// The verification is its own class (candidate_verifier.h, torch-free) so that candidates from a
// server (the RankPlaces RPC) and spheres fetched over the wire are verified the same way.
// Thread-safety: one Relocalise at a time per object.

#include "localizer/places/candidate_verifier.h"
#include "localizer/places/place_recognizer.h"
#include "localizer/places/sequence_relocaliser.h"
#include "mapstore/map_store.h"

namespace spheremap::localizer::places {

class MapRelocaliser {
 public:
  // `store` and `places` must outlive this object.
  MapRelocaliser(mapstore::MapStore& store, const PlaceRecognizer& places)
      : store_(store), places_(places), verifier_(StoreLoader(store)) {}

  // A pinhole query image (RGB or grey, with its depth when the camera has one) and its camera.
  // InvalidArgument for an image or depth that does not match the camera; a query that finds no
  // place is !ok with a message, not an error.
  Result<MapRelocaliseResult> Relocalise(FrameView image, const CameraModel& camera,
                                         const MapRelocaliseOptions& options = {});

 private:
  mapstore::MapStore& store_;
  const PlaceRecognizer& places_;
  CandidateVerifier verifier_;
};

// A map file and its place models as a sequence relocaliser's map (`store` and `places` must
// outlive what this returns).
SequenceMapAccess LocalSequenceMap(mapstore::MapStore& store, const PlaceRecognizer& places);

}  // namespace spheremap::localizer::places
