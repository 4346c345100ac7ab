#pragma once
// Maps anchored to the earth (issue 24): a map with a geodetic origin (MapInfo::has_geodetic_origin:
// WGS84 latitude, longitude and ellipsoidal height) has the local east-north-up frame at that
// origin as its map frame — x east, y north, z up, metres (docs/CONVENTIONS.md). GeoFrame converts
// between WGS84 and that frame through PROJ (a pipeline geographic -> geocentric (cart) ->
// topocentric, on the WGS84 ellipsoid: exact, not a flat-earth approximation).
//
//   auto frame = GeoFrame::Create({48.85, 2.35, 35});   // Result<GeoFrame>
//   auto p = frame->ToMap({48.8501, 2.3502, 36});        // metres east, north, up of the origin
//   auto g = frame->ToWgs84(*p);                        // back, within 1e-9 deg
//
// Thread-safety: a GeoFrame is not shared between threads (each owns its PROJ context); create one
// per thread. Copying is not allowed; moving is.

#include <memory>

#include <Eigen/Core>

#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::mapstore {

struct Wgs84 {
  double lat_deg = 0;
  double lon_deg = 0;
  double height_m = 0;  // ellipsoidal
};

// InvalidArgument unless |lat| <= 90, |lon| <= 180 and the height is within +-1e5 m, all finite.
Status CheckWgs84(const Wgs84& g);

// The map's geodetic origin, or FailedPrecondition ("map 'NAME' has no geodetic origin").
Result<Wgs84> GeodeticOriginOf(const MapInfo& info);

class GeoFrame {
 public:
  // The ENU frame at `origin`; InvalidArgument for a bad origin, Internal when PROJ cannot build
  // the pipeline.
  static Result<GeoFrame> Create(const Wgs84& origin);
  GeoFrame(GeoFrame&&) noexcept;
  GeoFrame& operator=(GeoFrame&&) noexcept;
  ~GeoFrame();

  const Wgs84& origin() const { return origin_; }
  // WGS84 -> map frame (InvalidArgument for a bad point).
  Result<Eigen::Vector3d> ToMap(const Wgs84& g) const;
  // Map frame -> WGS84 (InvalidArgument for a non-finite point or one beyond 1e7 m).
  Result<Wgs84> ToWgs84(const Eigen::Vector3d& p) const;

 private:
  struct Proj;
  GeoFrame() = default;
  Wgs84 origin_;
  std::unique_ptr<Proj> proj_;
};

}  // namespace spheremap::mapstore
