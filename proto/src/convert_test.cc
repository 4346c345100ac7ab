#include "proto/convert.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "matchers.h"

namespace spheremap::proto {
namespace {

using ::spheremap::testing::StatusIs;

TEST(ConvertTest, SphereHeaderRoundTrips) {
  SphereHeader h;
  h.id = 42;
  h.pose.translation = Eigen::Vector3d(1.5, -2.25, 3);
  h.pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d(0, 0, 1)));
  h.stamp = 12.5;
  h.camera = CameraModel::Equirectangular(2048, 1024);
  h.num_levels = 3;
  h.provenance = "run/7";
  h.tile = TileKey{-1, 2};
  h.revision = 9;
  h.blobs.push_back({Channel::kDepth, 1, 10, 1234});
  v1::SphereHeader wire;
  ToProto(h, &wire);
  ASSERT_OK_AND_ASSIGN(SphereHeader back, FromProto(wire));
  EXPECT_EQ(back.id, 42);
  EXPECT_TRUE(back.pose.translation.isApprox(h.pose.translation));
  EXPECT_NEAR(back.pose.rotation.angularDistance(h.pose.rotation), 0, 1e-12);
  EXPECT_EQ(back.camera, h.camera);
  EXPECT_EQ(back.num_levels, 3);
  EXPECT_EQ(back.provenance, "run/7");
  EXPECT_EQ(back.tile, (TileKey{-1, 2}));
  ASSERT_EQ(back.blobs.size(), 1u);
  EXPECT_EQ(back.blobs[0].channel, Channel::kDepth);
  EXPECT_EQ(back.blobs[0].bytes, 1234);
}

TEST(ConvertTest, NanAndNonUnitPosesAreInvalid) {
  v1::Pose p;
  p.mutable_translation()->set_x(std::numeric_limits<double>::quiet_NaN());
  EXPECT_THAT(FromProto(p).status(), StatusIs(absl::StatusCode::kInvalidArgument, ""));
  v1::Pose q;
  q.mutable_rotation()->set_w(2.0);
  EXPECT_THAT(FromProto(q).status(), StatusIs(absl::StatusCode::kInvalidArgument, ""));
  v1::Pose unset;  // no rotation: identity
  ASSERT_OK_AND_ASSIGN(Pose id, FromProto(unset));
  EXPECT_NEAR(id.rotation.w(), 1.0, 1e-15);
}

TEST(ConvertTest, EmptyOrInvertedBoxesAreInvalid) {
  v1::Box b;
  EXPECT_THAT(FromProto(b).status(), StatusIs(absl::StatusCode::kInvalidArgument, ""));  // zero area
  b.mutable_min()->set_x(10);
  b.mutable_max()->set_x(0);
  b.mutable_max()->set_y(5);
  EXPECT_THAT(FromProto(b).status(), StatusIs(absl::StatusCode::kInvalidArgument, ""));
  b.mutable_max()->set_x(20);
  EXPECT_OK(FromProto(b).status());
}

TEST(ConvertTest, EdgeInformationRoundTripsAndIsChecked) {
  Edge e;
  e.id = 3;
  e.from = 1;
  e.to = 2;
  e.kind = EdgeKind::kLoopClosure;
  e.information(0, 5) = 7;
  v1::Edge wire;
  ToProto(e, &wire);
  ASSERT_OK_AND_ASSIGN(Edge back, FromProto(wire));
  EXPECT_EQ(back.kind, EdgeKind::kLoopClosure);
  EXPECT_EQ(back.information(0, 5), 7);
  wire.mutable_information()->RemoveLast();
  EXPECT_THAT(FromProto(wire).status(), StatusIs(absl::StatusCode::kInvalidArgument, ""));
  wire.set_kind(v1::Edge::KIND_UNSPECIFIED);
  EXPECT_THAT(FromProto(wire).status(), StatusIs(absl::StatusCode::kInvalidArgument, ""));
}

TEST(ConvertTest, PlaceCandidatesRoundTripAndAreChecked) {
  localizer::places::PlaceCandidate c;
  c.sphere = 17;
  c.score = 0.75f;
  c.by_signature = true;
  c.yaw = -1.25f;
  c.viewpoint = Eigen::Vector3f(3, 0.7f, 0);
  c.position = Eigen::Vector3f(100.5f, -20.25f, 1.5f);
  c.group = "g0_-1";
  v1::PlaceCandidate wire;
  ToProto(c, &wire);
  ASSERT_OK_AND_ASSIGN(localizer::places::PlaceCandidate back, FromProto(wire));
  EXPECT_EQ(back.sphere, c.sphere);
  EXPECT_EQ(back.score, c.score);
  EXPECT_EQ(back.by_signature, c.by_signature);
  EXPECT_EQ(back.yaw, c.yaw);
  EXPECT_EQ(back.viewpoint, c.viewpoint);
  EXPECT_EQ(back.position, c.position);
  EXPECT_EQ(back.group, c.group);
  wire.clear_viewpoint();  // a server of an older release: the sphere's centre
  ASSERT_OK_AND_ASSIGN(back, FromProto(wire));
  EXPECT_EQ(back.viewpoint, Eigen::Vector3f::Zero());
  wire.set_score(std::nanf(""));
  EXPECT_THAT(FromProto(wire).status(), StatusIs(absl::StatusCode::kInvalidArgument, "finite"));
  ToProto(c, &wire);
  wire.mutable_position()->set_x(std::numeric_limits<double>::infinity());
  EXPECT_EQ(FromProto(wire).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ConvertTest, StatusCodesMapBothWays) {
  const Status s = absl::DataLossError("blob 3 corrupt");
  const grpc::Status g = ToGrpc(s);
  EXPECT_EQ(g.error_code(), grpc::StatusCode::DATA_LOSS);
  EXPECT_EQ(g.error_message(), "blob 3 corrupt");
  EXPECT_THAT(FromGrpc(g), StatusIs(absl::StatusCode::kDataLoss, "blob 3"));
  EXPECT_TRUE(ToGrpc(absl::OkStatus()).ok());
  EXPECT_EQ(FromProto(v1::CHANNEL_UNSPECIFIED).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace spheremap::proto
