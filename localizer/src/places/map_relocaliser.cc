#include "localizer/places/map_relocaliser.h"

#include <chrono>
#include "core/image_io.h"

namespace spheremap::localizer::places {

Result<MapRelocaliseResult> MapRelocaliser::Relocalise(FrameView image, const CameraModel& camera,
                                                       const MapRelocaliseOptions& o) {
  SM_RETURN_IF_ERROR(CheckPinholeQuery(image.rgb, camera, image.depth));  // before the place query, not after
  MapRelocaliseResult out;
  const auto t0 = std::chrono::steady_clock::now();
  PlaceQueryOptions q = o.query;
  if (!q.camera) q.camera = camera;  // the query's own camera: appearance signatures can rank
  SM_ASSIGN_OR_RETURN(out.candidates, places_.Query(image.rgb, q));
  SM_RETURN_IF_ERROR(PutCandidatesAhead(StoreSpherePose(store_), StoreNearest(store_), o, &out.candidates));
  out.place_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  SM_RETURN_IF_ERROR(verifier_.Verify(image, camera, o, &out));
  return out;
}

SequenceMapAccess LocalSequenceMap(mapstore::MapStore& store, const PlaceRecognizer& places) {
  SequenceMapAccess m;
  m.rank = [&places](FrameView image, const PlaceQueryOptions& q) { return places.Query(image.rgb, q); };
  m.sphere_pose = StoreSpherePose(store);
  m.nearest = StoreNearest(store);
  m.load = StoreLoader(store);
  return m;
}

}  // namespace spheremap::localizer::places
