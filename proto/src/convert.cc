#include "proto/convert.h"

#include <cmath>

namespace spheremap::proto {
namespace {

Status Finite(double v, const char* what) {
  if (!std::isfinite(v)) return absl::InvalidArgumentError(std::string(what) + " is not finite");
  return absl::OkStatus();
}

}  // namespace

void ToProto(const Eigen::Vector3d& p, v1::Vec3* out) {
  out->set_x(p.x());
  out->set_y(p.y());
  out->set_z(p.z());
}

Result<Eigen::Vector3d> FromProto(const v1::Vec3& p) {
  const Eigen::Vector3d v(p.x(), p.y(), p.z());
  if (!v.allFinite()) return absl::InvalidArgumentError("position is not finite (NaN or Inf)");
  return v;
}

void ToProto(const Pose& p, v1::Pose* out) {
  ToProto(p.translation, out->mutable_translation());
  auto* q = out->mutable_rotation();
  q->set_x(p.rotation.x());
  q->set_y(p.rotation.y());
  q->set_z(p.rotation.z());
  q->set_w(p.rotation.w());
}

Result<Pose> FromProto(const v1::Pose& p) {
  Pose out;
  auto t = FromProto(p.translation());
  if (!t.ok()) return absl::InvalidArgumentError("pose translation is not finite (NaN or Inf)");
  out.translation = *t;
  if (p.has_rotation()) {
    const auto& q = p.rotation();
    Eigen::Quaterniond r(q.w(), q.x(), q.y(), q.z());
    if (!r.coeffs().allFinite()) return absl::InvalidArgumentError("pose rotation is not finite (NaN or Inf)");
    if (std::abs(r.norm() - 1.0) > 1e-3) {
      return absl::InvalidArgumentError("pose rotation is not a unit quaternion (norm " + std::to_string(r.norm()) +
                                        ")");
    }
    out.rotation = CanonicalRotation(r);  // a stored pose sent on arrives as it was
  }
  return out;
}

void ToProto(const Box3& b, v1::Box* out) {
  ToProto(b.min, out->mutable_min());
  ToProto(b.max, out->mutable_max());
}

Result<Box3> FromProto(const v1::Box& b) {
  Box3 out;
  out.min = Eigen::Vector3d(b.min().x(), b.min().y(), b.min().z());
  out.max = Eigen::Vector3d(b.max().x(), b.max().y(), b.max().z());
  if (!out.min.allFinite() || !out.max.allFinite()) return absl::InvalidArgumentError("box is not finite");
  if (!(out.min.array() < out.max.array()).head<2>().all() || out.min.z() > out.max.z()) {
    return absl::InvalidArgumentError("box is empty or inverted (min must be below max in x and y)");
  }
  return out;
}

void ToProto(const CameraModel& c, v1::CameraModel* out) {
  out->set_kind(c.kind == CameraKind::kPinhole ? v1::CameraModel::PINHOLE : v1::CameraModel::EQUIRECTANGULAR);
  out->set_width(c.width);
  out->set_height(c.height);
  if (c.kind == CameraKind::kPinhole) {
    out->set_fx(c.fx);
    out->set_fy(c.fy);
    out->set_cx(c.cx);
    out->set_cy(c.cy);
  }
}

Result<CameraModel> FromProto(const v1::CameraModel& c) {
  CameraModel out;
  switch (c.kind()) {
    case v1::CameraModel::EQUIRECTANGULAR:
      out = CameraModel::Equirectangular(c.width(), c.height());
      break;
    case v1::CameraModel::PINHOLE:
      out = CameraModel::Pinhole(c.width(), c.height(), c.fx(), c.fy(), c.cx(), c.cy());
      break;
    default:
      return absl::InvalidArgumentError("camera model kind unset or unknown");
  }
  if (!out.IsValid()) return absl::InvalidArgumentError("camera model is invalid (size or intrinsics)");
  return out;
}

v1::Channel ToProto(Channel c) { return static_cast<v1::Channel>(static_cast<int>(c)); }

Result<Channel> FromProto(v1::Channel c) {
  switch (c) {
    case v1::INTENSITY:
    case v1::RGB:
    case v1::DEPTH:
    case v1::SALIENCY:
    case v1::SALIENT_POINTS:
      return static_cast<Channel>(static_cast<int>(c));
    default:
      return absl::InvalidArgumentError("unknown channel " + std::to_string(static_cast<int>(c)));
  }
}

void ToProto(const TileKey& k, v1::TileKey* out) {
  out->set_tx(k.tx);
  out->set_ty(k.ty);
}

TileKey FromProto(const v1::TileKey& k) { return TileKey{k.tx(), k.ty()}; }

void ToProto(const SphereHeader& h, v1::SphereHeader* out) {
  out->set_id(h.id);
  ToProto(h.pose, out->mutable_pose());
  out->set_stamp(h.stamp);
  ToProto(h.camera, out->mutable_camera());
  out->set_num_levels(h.num_levels);
  out->set_provenance(h.provenance);
  ToProto(h.tile, out->mutable_tile());
  out->set_revision(h.revision);
  for (const BlobInfo& b : h.blobs) {
    auto* bi = out->add_blobs();
    bi->set_channel(ToProto(b.channel));
    bi->set_level(b.level);
    bi->set_codec(b.codec);
    bi->set_bytes(b.bytes);
  }
}

Result<SphereHeader> FromProto(const v1::SphereHeader& h) {
  SphereHeader out;
  if (h.id() < 0) return absl::InvalidArgumentError("sphere id is negative");
  out.id = h.id();
  auto pose = FromProto(h.pose());
  if (!pose.ok()) {
    return absl::InvalidArgumentError("sphere " + std::to_string(h.id()) + ": " + std::string(pose.status().message()));
  }
  out.pose = *pose;
  SM_RETURN_IF_ERROR(Finite(h.stamp(), "sphere stamp"));
  out.stamp = h.stamp();
  SM_ASSIGN_OR_RETURN(out.camera, FromProto(h.camera()));
  if (h.num_levels() < 1 || h.num_levels() > 16) return absl::InvalidArgumentError("num_levels must be in [1, 16]");
  out.num_levels = h.num_levels();
  out.provenance = h.provenance();
  out.tile = FromProto(h.tile());
  out.revision = h.revision();
  for (const auto& b : h.blobs()) {
    BlobInfo bi;
    auto ch = FromProto(b.channel());
    if (!ch.ok()) continue;  // informational on read; never trusted on write
    bi.channel = *ch;
    bi.level = b.level();
    bi.codec = static_cast<uint8_t>(b.codec());
    bi.bytes = b.bytes();
    out.blobs.push_back(bi);
  }
  return out;
}

void ToProto(const Edge& e, v1::Edge* out) {
  out->set_id(e.id);
  out->set_from(e.from);
  out->set_to(e.to);
  out->set_kind(static_cast<v1::Edge::Kind>(static_cast<int>(e.kind)));
  ToProto(e.from_T_to, out->mutable_from_t_to());
  out->clear_information();
  for (int r = 0; r < 6; ++r) {
    for (int c = 0; c < 6; ++c) out->add_information(e.information(r, c));
  }
}

Result<Edge> FromProto(const v1::Edge& e) {
  Edge out;
  out.id = e.id();
  out.from = e.from();
  out.to = e.to();
  switch (e.kind()) {
    case v1::Edge::ODOMETRY: out.kind = EdgeKind::kOdometry; break;
    case v1::Edge::LOOP_CLOSURE: out.kind = EdgeKind::kLoopClosure; break;
    case v1::Edge::EXTERNAL: out.kind = EdgeKind::kExternal; break;
    default: return absl::InvalidArgumentError("edge kind unset or unknown");
  }
  SM_ASSIGN_OR_RETURN(out.from_T_to, FromProto(e.from_t_to()));
  if (e.information_size() != 0 && e.information_size() != 36) {
    return absl::InvalidArgumentError("edge information must have 36 values (6x6 row-major)");
  }
  if (e.information_size() == 36) {
    for (int r = 0; r < 6; ++r) {
      for (int c = 0; c < 6; ++c) {
        const double v = e.information(r * 6 + c);
        SM_RETURN_IF_ERROR(Finite(v, "edge information"));
        out.information(r, c) = v;
      }
    }
  }
  return out;
}

void ToProto(const TileInfo& t, v1::TileInfo* out) {
  ToProto(t.key, out->mutable_key());
  out->set_origin_x(t.origin.x());
  out->set_origin_y(t.origin.y());
  out->set_revision(t.revision);
  out->set_content_hash(t.content_hash);
  out->set_sphere_count(t.sphere_count);
}

TileInfo FromProto(const v1::TileInfo& t) {
  TileInfo out;
  out.key = FromProto(t.key());
  out.origin = Eigen::Vector2d(t.origin_x(), t.origin_y());
  out.revision = t.revision();
  out.content_hash = t.content_hash();
  out.sphere_count = t.sphere_count();
  return out;
}

void ToProto(const MapInfo& m, v1::MapInfo* out) {
  out->set_name(m.name);
  out->set_uuid(m.uuid);
  out->set_revision(m.revision);
  out->set_tile_size(m.tile_size);
  out->set_has_geodetic_origin(m.has_geodetic_origin);
  out->set_origin_lat_deg(m.origin_lat_deg);
  out->set_origin_lon_deg(m.origin_lon_deg);
  out->set_origin_alt_m(m.origin_alt_m);
  out->set_created_unix(m.created_unix);
  out->set_creator(m.creator);
  out->set_sphere_count(m.sphere_count);
  out->set_edge_count(m.edge_count);
  out->set_tile_count(m.tile_count);
  if (m.bounds.IsValid()) ToProto(m.bounds, out->mutable_bounds());
  out->set_frame(m.has_geodetic_origin ? "local metric frame anchored at the geodetic origin (docs/CONVENTIONS.md)"
                                       : "local metric frame (docs/CONVENTIONS.md)");
}

MapInfo FromProto(const v1::MapInfo& m) {
  MapInfo out;
  out.name = m.name();
  out.uuid = m.uuid();
  out.revision = m.revision();
  out.tile_size = m.tile_size();
  out.has_geodetic_origin = m.has_geodetic_origin();
  out.origin_lat_deg = m.origin_lat_deg();
  out.origin_lon_deg = m.origin_lon_deg();
  out.origin_alt_m = m.origin_alt_m();
  out.created_unix = m.created_unix();
  out.creator = m.creator();
  out.sphere_count = m.sphere_count();
  out.edge_count = m.edge_count();
  out.tile_count = m.tile_count();
  if (m.has_bounds()) {
    out.bounds.min = Eigen::Vector3d(m.bounds().min().x(), m.bounds().min().y(), m.bounds().min().z());
    out.bounds.max = Eigen::Vector3d(m.bounds().max().x(), m.bounds().max().y(), m.bounds().max().z());
  } else {
    out.bounds.min = Eigen::Vector3d::Constant(1);
    out.bounds.max = Eigen::Vector3d::Constant(-1);
  }
  return out;
}

void ToProto(const localizer::places::PlaceCandidate& c, v1::PlaceCandidate* out) {
  out->set_sphere_id(c.sphere);
  out->set_score(c.score);
  out->set_yaw(c.yaw);
  out->set_by_signature(c.by_signature);
  ToProto(c.position.cast<double>(), out->mutable_position());
  ToProto(c.viewpoint.cast<double>(), out->mutable_viewpoint());
  out->set_group(c.group);
}

Result<localizer::places::PlaceCandidate> FromProto(const v1::PlaceCandidate& c) {
  localizer::places::PlaceCandidate out;
  if (!std::isfinite(c.score()) || !std::isfinite(c.yaw())) {
    return absl::InvalidArgumentError("place candidate: score and yaw must be finite");
  }
  out.sphere = c.sphere_id();
  out.score = c.score();
  out.yaw = c.yaw();
  out.by_signature = c.by_signature();
  SM_ASSIGN_OR_RETURN(Eigen::Vector3d position, FromProto(c.position()));
  out.position = position.cast<float>();
  if (c.has_viewpoint()) {
    SM_ASSIGN_OR_RETURN(Eigen::Vector3d viewpoint, FromProto(c.viewpoint()));
    out.viewpoint = viewpoint.cast<float>();
  }
  out.group = c.group();
  return out;
}

grpc::Status ToGrpc(const Status& s) {
  if (s.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(static_cast<int>(s.code())), std::string(s.message()));
}

Status FromGrpc(const grpc::Status& s) {
  if (s.ok()) return absl::OkStatus();
  return Status(static_cast<absl::StatusCode>(static_cast<int>(s.error_code())), s.error_message());
}

}  // namespace spheremap::proto
