#pragma once
// Conversions between the spheremap.v1 wire messages and mapstore types (and place candidates),
// and between absl and gRPC status codes. One place for both directions, shared by server and client.
//
// FromProto functions validate: NaN/Inf numbers, non-unit quaternions (a norm off by more than
// 1e-3; smaller errors are normalised away), unknown enum values and malformed sizes are
// InvalidArgument. An unset rotation is the identity.
// Thread-safety: free functions, reentrant.

#include <grpcpp/support/status.h>

#include "localizer/places/candidate.h"
#include "mapstore/map_store.h"
#include "core/status.h"
#include "mapstore/types.h"
#include "spheremap/v1/map_service.pb.h"

namespace spheremap::proto {

namespace v1 = ::spheremap::v1;

// The fastest client a StreamSpheres state message may describe (m/s); a faster velocity ends the
// stream with InvalidArgument. Clients clamp to it (a pose jump, e.g. a relocalisation, is not a
// speed).
inline constexpr double kMaxStreamSpeed = 200;

void ToProto(const Eigen::Vector3d& p, v1::Vec3* out);
Result<Eigen::Vector3d> FromProto(const v1::Vec3& p);

void ToProto(const Pose& p, v1::Pose* out);
Result<Pose> FromProto(const v1::Pose& p);

void ToProto(const Box3& b, v1::Box* out);
// An empty or inverted box is InvalidArgument.
Result<Box3> FromProto(const v1::Box& b);

void ToProto(const CameraModel& c, v1::CameraModel* out);
Result<CameraModel> FromProto(const v1::CameraModel& c);

v1::Channel ToProto(Channel c);
Result<Channel> FromProto(v1::Channel c);

void ToProto(const TileKey& k, v1::TileKey* out);
TileKey FromProto(const v1::TileKey& k);

void ToProto(const SphereHeader& h, v1::SphereHeader* out);
// Reads what a client may set (id, pose, stamp, camera, levels, provenance); tile, revision and
// blob list are the store's and are ignored.
Result<SphereHeader> FromProto(const v1::SphereHeader& h);

void ToProto(const Edge& e, v1::Edge* out);
Result<Edge> FromProto(const v1::Edge& e);

void ToProto(const TileInfo& t, v1::TileInfo* out);
TileInfo FromProto(const v1::TileInfo& t);

void ToProto(const MapInfo& m, v1::MapInfo* out);
MapInfo FromProto(const v1::MapInfo& m);

// A place candidate of the RankPlaces RPC. FromProto: an unset viewpoint is the sphere's centre;
// non-finite numbers are InvalidArgument.
void ToProto(const localizer::places::PlaceCandidate& c, v1::PlaceCandidate* out);
Result<localizer::places::PlaceCandidate> FromProto(const v1::PlaceCandidate& c);

// Status mapping (absl and gRPC share code numbers; messages are kept).
grpc::Status ToGrpc(const Status& s);
Status FromGrpc(const grpc::Status& s);

}  // namespace spheremap::proto
