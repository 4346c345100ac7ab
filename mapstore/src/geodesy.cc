#include "mapstore/geodesy.h"

#include <proj.h>

#include <cmath>
#include <cstdio>
#include <string>

namespace spheremap::mapstore {

struct GeoFrame::Proj {
  PJ_CONTEXT* ctx = nullptr;
  PJ* pipeline = nullptr;
  ~Proj() {
    if (pipeline) proj_destroy(pipeline);
    if (ctx) proj_context_destroy(ctx);
  }
};

Status CheckWgs84(const Wgs84& g) {
  if (!(std::isfinite(g.lat_deg) && std::isfinite(g.lon_deg) && std::isfinite(g.height_m)) || std::abs(g.lat_deg) > 90 ||
      std::abs(g.lon_deg) > 180 || std::abs(g.height_m) > 1e5) {
    return absl::InvalidArgumentError("WGS84 position must have |lat| <= 90 deg, |lon| <= 180 deg and |height| <= 1e5 m");
  }
  return absl::OkStatus();
}

Result<Wgs84> GeodeticOriginOf(const MapInfo& info) {
  if (!info.has_geodetic_origin) {
    return absl::FailedPreconditionError("map '" + info.name +
                                         "' has no geodetic origin (set one with `spheremap build --geodetic-origin`)");
  }
  return Wgs84{info.origin_lat_deg, info.origin_lon_deg, info.origin_alt_m};
}

Result<GeoFrame> GeoFrame::Create(const Wgs84& origin) {
  SM_RETURN_IF_ERROR(CheckWgs84(origin));
  GeoFrame f;
  f.origin_ = origin;
  f.proj_ = std::make_unique<Proj>();
  f.proj_->ctx = proj_context_create();
  if (!f.proj_->ctx) return absl::InternalError("PROJ: no context");
  proj_log_level(f.proj_->ctx, PJ_LOG_NONE);  // libraries never print
  char def[512];
  std::snprintf(def, sizeof(def),
                "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert +xy_in=deg +xy_out=rad "
                "+step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 +lat_0=%.12f +lon_0=%.12f +h_0=%.6f",
                origin.lat_deg, origin.lon_deg, origin.height_m);
  f.proj_->pipeline = proj_create(f.proj_->ctx, def);
  if (!f.proj_->pipeline) {
    return absl::InternalError(std::string("PROJ: cannot build the ENU pipeline: ") +
                               proj_context_errno_string(f.proj_->ctx, proj_context_errno(f.proj_->ctx)));
  }
  return f;
}

GeoFrame::GeoFrame(GeoFrame&&) noexcept = default;
GeoFrame& GeoFrame::operator=(GeoFrame&&) noexcept = default;
GeoFrame::~GeoFrame() = default;

Result<Eigen::Vector3d> GeoFrame::ToMap(const Wgs84& g) const {
  SM_RETURN_IF_ERROR(CheckWgs84(g));
  // Input order after the axis swap: latitude first, as EPSG:4979 has it.
  PJ_COORD c = proj_coord(g.lat_deg, g.lon_deg, g.height_m, 0);
  proj_errno_reset(proj_->pipeline);
  const PJ_COORD out = proj_trans(proj_->pipeline, PJ_FWD, c);
  if (proj_errno(proj_->pipeline) != 0 || !std::isfinite(out.xyz.x) || !std::isfinite(out.xyz.y) ||
      !std::isfinite(out.xyz.z)) {
    return absl::InvalidArgumentError("PROJ: the WGS84 position does not convert to the map frame");
  }
  return Eigen::Vector3d(out.xyz.x, out.xyz.y, out.xyz.z);
}

Result<Wgs84> GeoFrame::ToWgs84(const Eigen::Vector3d& p) const {
  if (!p.allFinite() || p.cwiseAbs().maxCoeff() > 1e7) {
    return absl::InvalidArgumentError("map position must be finite and within 1e7 m of the origin");
  }
  proj_errno_reset(proj_->pipeline);
  const PJ_COORD out = proj_trans(proj_->pipeline, PJ_INV, proj_coord(p.x(), p.y(), p.z(), 0));
  if (proj_errno(proj_->pipeline) != 0 || !std::isfinite(out.v[0]) || !std::isfinite(out.v[1]) ||
      !std::isfinite(out.v[2])) {
    return absl::InvalidArgumentError("PROJ: the map position does not convert to WGS84");
  }
  return Wgs84{out.v[0], out.v[1], out.v[2]};
}

}  // namespace spheremap::mapstore
