#include "request_checks.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "core/image_header.h"
#include "proto/convert.h"

namespace spheremap::server {

bool BlobSelection::Wants(Channel c, int l) const {
  if (level >= 0 && l != level) return false;
  return channels.empty() || std::find(channels.begin(), channels.end(), c) != channels.end();
}

int64_t SelectedBytes(const SphereHeader& header, const BlobSelection& selection) {
  int64_t n = 0;
  for (const BlobInfo& b : header.blobs) {
    if (selection.Wants(b.channel, b.level)) n += b.bytes;
  }
  return n;
}

Result<BlobSelection> CheckSelection(const google::protobuf::RepeatedField<int>& channels, int level,
                                     uint32_t saliency_budget) {
  BlobSelection sel;
  if (channels.size() > 64) return absl::InvalidArgumentError("at most 64 channels may be asked for");
  for (int c : channels) {
    SM_ASSIGN_OR_RETURN(Channel ch, proto::FromProto(static_cast<v1::Channel>(c)));
    sel.channels.push_back(ch);
  }
  if (level < -1 || level > 15) return absl::InvalidArgumentError("level must be -1 (all) or 0..15");
  sel.level = level;
  sel.saliency_budget = saliency_budget;
  return sel;
}

Status CheckBoxArea(const Box3& box, const ServiceLimits& limits) {
  const double area = (box.max.x() - box.min.x()) * (box.max.y() - box.min.y());
  if (!(area <= limits.max_box_area_m2)) {
    return absl::InvalidArgumentError("box area " + std::to_string(area) + " m^2 is over the server limit " +
                                      std::to_string(limits.max_box_area_m2) + " m^2");
  }
  return absl::OkStatus();
}

Result<NearestQuery> CheckQueryNearest(const v1::QueryNearestRequest& r, const ServiceLimits& limits) {
  NearestQuery q;
  if (r.k() <= 0) return absl::InvalidArgumentError("k must be positive");
  if (r.k() > limits.max_k) {
    return absl::InvalidArgumentError("k " + std::to_string(r.k()) + " is over the server limit " +
                                      std::to_string(limits.max_k));
  }
  q.k = r.k();
  if (!std::isfinite(r.radius()) || r.radius() < 0) {
    return absl::InvalidArgumentError("radius must be finite and >= 0 (0 = unlimited)");
  }
  q.radius = r.radius() > 0 ? r.radius() : std::numeric_limits<double>::infinity();
  if (r.has_position()) {
    SM_ASSIGN_OR_RETURN(q.position, proto::FromProto(r.position()));
  } else if (r.has_pose()) {
    SM_ASSIGN_OR_RETURN(Pose pose, proto::FromProto(r.pose()));
    q.position = pose.translation;
  } else if (r.has_wgs84()) {
    const mapstore::Wgs84 g{r.wgs84().lat_deg(), r.wgs84().lon_deg(), r.wgs84().height_m()};
    SM_RETURN_IF_ERROR(mapstore::CheckWgs84(g));
    q.wgs84 = g;
  } else {
    return absl::InvalidArgumentError("QueryNearest needs a position, a pose or a WGS84 point");
  }
  if (r.has_heading()) {
    if (!std::isfinite(r.heading())) return absl::InvalidArgumentError("heading is not finite");
    q.heading = r.heading();
  }
  if (!std::isfinite(r.max_heading_difference()) || r.max_heading_difference() < 0) {
    return absl::InvalidArgumentError("max_heading_difference must be finite and >= 0 (0 = pi/2)");
  }
  q.max_heading_difference = r.max_heading_difference() > 0 ? r.max_heading_difference() : M_PI / 2;
  // With a heading filter, look further down the list (up to 8x) for k matching spheres.
  q.fetch = q.heading ? std::min(q.k * 8, limits.max_k * 8) : q.k;
  return q;
}

Result<Box3> CheckListTiles(const v1::ListTilesRequest& r) {
  if (!r.has_box()) return Box3();
  return proto::FromProto(r.box());
}

Result<Box3> CheckGetGraph(const v1::GetGraphRequest& r, const ServiceLimits& limits) {
  if (!r.has_box()) return absl::InvalidArgumentError("GetGraph needs a box");
  SM_ASSIGN_OR_RETURN(Box3 box, proto::FromProto(r.box()));
  SM_RETURN_IF_ERROR(CheckBoxArea(box, limits));
  return box;
}

Result<TileCloudQuery> CheckGetTileCloud(const v1::GetTileCloudRequest& r) {
  if (r.level() < 0 || r.level() > 15 || r.stride() < 0 || r.stride() > 64) {
    return absl::InvalidArgumentError("level must be 0..15 and stride 0..64");
  }
  TileCloudQuery q;
  q.key = proto::FromProto(r.key());
  q.cloud.level = r.level();
  q.cloud.stride = r.stride() > 0 ? r.stride() : mapstore::CloudOptions().stride;
  return q;
}

Result<RenderQuery> CheckRenderView(const v1::RenderViewRequest& r) {
  if (!r.has_pose() || !r.has_camera()) return absl::InvalidArgumentError("RenderView needs a pose and a camera");
  RenderQuery q;
  SM_ASSIGN_OR_RETURN(q.pose, proto::FromProto(r.pose()));
  SM_ASSIGN_OR_RETURN(q.camera, proto::FromProto(r.camera()));
  if (q.camera.width > 4096 || q.camera.height > 4096) {
    return absl::InvalidArgumentError("RenderView: the camera is larger than 4096 x 4096");
  }
  if (r.spheres() < 0 || r.spheres() > 8) return absl::InvalidArgumentError("RenderView: spheres must be in 0..8");
  q.spheres = r.spheres() == 0 ? 2 : r.spheres();
  if (!(r.max_distance() >= 0) || !std::isfinite(r.max_distance())) {
    return absl::InvalidArgumentError("RenderView: max_distance must be a finite value >= 0");
  }
  q.max_distance = r.max_distance() == 0 ? 20.0 : r.max_distance();
  return q;
}

Result<PlacesQuery> CheckRankPlaces(const v1::RankPlacesRequest& r) {
  PlacesQuery q;
  if (r.k() < 0 || r.k() > 100) return absl::InvalidArgumentError("RankPlaces: k must be in 0..100");
  q.k = r.k() == 0 ? 10 : r.k();
  if (r.query_case() == v1::RankPlacesRequest::kImage) {
    q.kind = PlacesQuery::Kind::kImage;
    // The size the image claims, before anything loads or decodes (a small PNG can claim 20000^2).
    if (auto claimed = CheckImageSize(r.image(), 4096, int64_t(4096) * 4096); !claimed.ok()) {
      return absl::InvalidArgumentError("RankPlaces: cannot decode the image: " + std::string(claimed.status().message()));
    }
    if (r.has_camera()) {
      SM_ASSIGN_OR_RETURN(CameraModel camera, proto::FromProto(r.camera()));
      if (camera.kind != CameraKind::kPinhole) return absl::InvalidArgumentError("RankPlaces: the camera must be a pinhole");
      q.camera = camera;
    }
  } else if (r.query_case() == v1::RankPlacesRequest::kPlaceDescriptor) {
    q.kind = PlacesQuery::Kind::kDescriptor;
  } else {
    return absl::InvalidArgumentError("RankPlaces needs an image or a descriptor");
  }
  if (r.has_prior()) {
    SM_ASSIGN_OR_RETURN(Eigen::Vector3d prior, proto::FromProto(r.prior()));
    q.prior = prior;
    if (!(r.prior_radius() >= 0) || !std::isfinite(r.prior_radius())) {
      return absl::InvalidArgumentError("RankPlaces: prior_radius must be a finite value >= 0");
    }
    q.prior_radius = r.prior_radius();
  }
  return q;
}

Result<Revision> CheckGetChanges(const v1::GetChangesRequest& r) {
  if (r.since_revision() < 0) return absl::InvalidArgumentError("since_revision must be >= 0");
  return r.since_revision();
}

Result<std::vector<Channel>> CheckStreamChannels(const v1::StreamSpheresRequest& r) {
  SM_ASSIGN_OR_RETURN(BlobSelection sel, CheckSelection(r.channels(), -1, 0));
  return sel.channels;
}

Result<StreamClientState> CheckStreamUpdate(const v1::StreamSpheresRequest& r) {
  StreamClientState s;
  SM_ASSIGN_OR_RETURN(Pose pose, proto::FromProto(r.pose()));
  SM_ASSIGN_OR_RETURN(Eigen::Vector3d v, proto::FromProto(r.velocity()));
  if (v.norm() > proto::kMaxStreamSpeed) {
    return absl::InvalidArgumentError("velocity over " + std::to_string(static_cast<int>(proto::kMaxStreamSpeed)) + " m/s");
  }
  if (r.budget_bytes() < 0) return absl::InvalidArgumentError("budget_bytes must be >= 0");
  if (!std::isfinite(r.horizon_s()) || r.horizon_s() < 0 || r.horizon_s() > 60) {
    return absl::InvalidArgumentError("horizon_s must be in [0, 60] (0 = 3 s)");
  }
  if (!std::isfinite(r.radius()) || r.radius() < 0 || r.radius() > 1000) {
    return absl::InvalidArgumentError("radius must be in [0, 1000] m (0 = 30 m)");
  }
  if (!std::isfinite(r.view_half_angle()) || r.view_half_angle() < 0) {
    return absl::InvalidArgumentError("view_half_angle must be finite and >= 0 (0 = the whole sphere)");
  }
  if (!std::isfinite(r.sphere_spacing()) || r.sphere_spacing() < 0 || r.sphere_spacing() > 1000) {
    return absl::InvalidArgumentError("sphere_spacing must be in [0, 1000] m (0 = every sphere)");
  }
  if (!std::isfinite(r.max_sphere_spacing()) || r.max_sphere_spacing() < 0 || r.max_sphere_spacing() > 1000) {
    return absl::InvalidArgumentError("max_sphere_spacing must be in [0, 1000] m (0 = never thin)");
  }
  if (r.nearest_spheres() > kMaxNearestSpheres) {
    return absl::InvalidArgumentError("nearest_spheres must be at most " + std::to_string(kMaxNearestSpheres) +
                                      " (0 = every sphere near the path)");
  }
  if (r.salient_tiers() > kMaxSalientTiers) {
    return absl::InvalidArgumentError("salient_tiers must be at most " + std::to_string(kMaxSalientTiers) + " (0 = all)");
  }
  if (r.max_lod() != v1::LOD_UNSPECIFIED && r.max_lod() != v1::LOD_SALIENT && r.max_lod() != v1::LOD_FULL) {
    return absl::InvalidArgumentError("max_lod must be LOD_SALIENT or LOD_FULL");
  }
  s.max_lod = r.max_lod() == v1::LOD_FULL ? Lod::kFull : Lod::kSalient;
  s.forward = pose.rotation * Eigen::Vector3d::UnitZ();
  s.view_half_angle = r.view_half_angle() >= M_PI ? 0 : r.view_half_angle();
  s.position = pose.translation;
  s.velocity = v;
  s.budget_bytes = r.budget_bytes() > 0 ? r.budget_bytes() : int64_t(64) << 20;
  s.horizon_s = r.horizon_s() > 0 ? r.horizon_s() : 3.0;
  s.radius = r.radius() > 0 ? r.radius() : 30.0;
  s.sphere_spacing = r.sphere_spacing();
  s.max_sphere_spacing = r.max_sphere_spacing();
  s.nearest_spheres = static_cast<int>(r.nearest_spheres());
  s.salient_tiers = static_cast<int>(r.salient_tiers());
  s.held.reserve(static_cast<size_t>(r.held_size()));
  for (const v1::HeldSphere& h : r.held()) {
    s.held[h.id()] = HeldState{h.revision(), static_cast<Lod>(std::clamp(static_cast<int>(h.lod()), 0, 2)), h.sectors()};
  }
  return s;
}

}  // namespace spheremap::server
