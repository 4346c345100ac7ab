#include "request_checks.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "matchers.h"
#include "proto/convert.h"

namespace spheremap::server {
namespace {

using ::spheremap::testing::StatusIs;
using Code = absl::StatusCode;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

void SetPose(v1::Pose* p, double x = 1, double y = 2, double z = 3) {
  p->mutable_translation()->set_x(x);
  p->mutable_translation()->set_y(y);
  p->mutable_translation()->set_z(z);
  p->mutable_rotation()->set_w(1);
}

TEST(RequestChecks, QueryNearestDefaultsAndBounds) {
  ServiceLimits limits;
  v1::QueryNearestRequest r;
  EXPECT_THAT(CheckQueryNearest(r, limits), StatusIs(Code::kInvalidArgument, "k must be positive"));
  r.set_k(limits.max_k + 1);
  EXPECT_THAT(CheckQueryNearest(r, limits), StatusIs(Code::kInvalidArgument, "over the server limit"));
  r.set_k(4);
  EXPECT_THAT(CheckQueryNearest(r, limits), StatusIs(Code::kInvalidArgument, "needs a position, a pose or a WGS84 point"));
  r.mutable_wgs84()->set_lat_deg(91);
  EXPECT_THAT(CheckQueryNearest(r, limits), StatusIs(Code::kInvalidArgument, "lat"));
  r.mutable_wgs84()->set_lat_deg(48.5);
  r.mutable_wgs84()->set_lon_deg(kNaN);
  EXPECT_THAT(CheckQueryNearest(r, limits), StatusIs(Code::kInvalidArgument, "lat"));
  r.mutable_wgs84()->set_lon_deg(2.5);
  {
    ASSERT_OK_AND_ASSIGN(NearestQuery g, CheckQueryNearest(r, limits));
    ASSERT_TRUE(g.wgs84.has_value());
    EXPECT_EQ(g.wgs84->lat_deg, 48.5);
  }
  r.mutable_position()->set_x(kNaN);
  EXPECT_FALSE(CheckQueryNearest(r, limits).ok());
  r.mutable_position()->set_x(5);
  ASSERT_OK_AND_ASSIGN(NearestQuery q, CheckQueryNearest(r, limits));
  EXPECT_EQ(q.k, 4);
  EXPECT_EQ(q.fetch, 4);
  EXPECT_EQ(q.radius, kInf);  // 0 = unlimited
  EXPECT_FALSE(q.heading.has_value());
  EXPECT_DOUBLE_EQ(q.position.x(), 5);
  for (double bad : {-1.0, kNaN, kInf}) {
    r.set_radius(bad);
    EXPECT_THAT(CheckQueryNearest(r, limits), StatusIs(Code::kInvalidArgument, "radius")) << bad;
  }
  r.set_radius(12);
  r.set_heading(kNaN);
  EXPECT_THAT(CheckQueryNearest(r, limits), StatusIs(Code::kInvalidArgument, "heading is not finite"));
  r.set_heading(0.5);
  r.set_max_heading_difference(-0.1);
  EXPECT_THAT(CheckQueryNearest(r, limits), StatusIs(Code::kInvalidArgument, "max_heading_difference"));
  r.set_max_heading_difference(0);
  r.set_k(limits.max_k);
  ASSERT_OK_AND_ASSIGN(q, CheckQueryNearest(r, limits));
  EXPECT_EQ(q.radius, 12);
  EXPECT_DOUBLE_EQ(*q.heading, 0.5);
  EXPECT_DOUBLE_EQ(q.max_heading_difference, M_PI / 2);
  EXPECT_EQ(q.fetch, 8 * limits.max_k);  // the heading filter reads further, boundedly
  // A pose instead of a position: its translation; a non-unit rotation is refused.
  v1::QueryNearestRequest p;
  p.set_k(1);
  SetPose(p.mutable_pose(), 7, 8, 9);
  ASSERT_OK_AND_ASSIGN(q, CheckQueryNearest(p, limits));
  EXPECT_DOUBLE_EQ(q.position.y(), 8);
  p.mutable_pose()->mutable_rotation()->set_w(2);
  EXPECT_FALSE(CheckQueryNearest(p, limits).ok());
}

TEST(RequestChecks, SelectionKnowsItsChannelsAndLevels) {
  google::protobuf::RepeatedField<int> ch;
  ch.Add(v1::DEPTH);
  ASSERT_OK_AND_ASSIGN(BlobSelection s, CheckSelection(ch, 2, 100));
  EXPECT_EQ(s.level, 2);
  EXPECT_TRUE(s.Wants(Channel::kDepth, 2));
  EXPECT_FALSE(s.Wants(Channel::kDepth, 1));
  EXPECT_FALSE(s.Wants(Channel::kIntensity, 2));
  EXPECT_THAT(CheckSelection(ch, 16, 0), StatusIs(Code::kInvalidArgument, "level must be"));
  EXPECT_THAT(CheckSelection(ch, -2, 0), StatusIs(Code::kInvalidArgument, "level must be"));
  ch.Add(9999);
  EXPECT_FALSE(CheckSelection(ch, -1, 0).ok());
  google::protobuf::RepeatedField<int> many;
  for (int i = 0; i < 65; ++i) many.Add(v1::DEPTH);
  EXPECT_THAT(CheckSelection(many, -1, 0), StatusIs(Code::kInvalidArgument, "at most 64 channels"));
}

TEST(RequestChecks, BoxesAreFiniteOrderedAndBounded) {
  ServiceLimits limits;
  v1::GetGraphRequest g;
  EXPECT_THAT(CheckGetGraph(g, limits), StatusIs(Code::kInvalidArgument, "needs a box"));
  g.mutable_box()->mutable_min()->set_x(0);
  g.mutable_box()->mutable_max()->set_x(3000);
  g.mutable_box()->mutable_max()->set_y(3000);
  EXPECT_THAT(CheckGetGraph(g, limits), StatusIs(Code::kInvalidArgument, "over the server limit"));
  g.mutable_box()->mutable_max()->set_y(100);
  ASSERT_OK_AND_ASSIGN(Box3 b, CheckGetGraph(g, limits));
  EXPECT_EQ(b.max.x(), 3000);
  g.mutable_box()->mutable_max()->set_y(kNaN);
  EXPECT_FALSE(CheckGetGraph(g, limits).ok());
  g.mutable_box()->mutable_max()->set_y(-5);  // min > max
  EXPECT_FALSE(CheckGetGraph(g, limits).ok());
  v1::ListTilesRequest t;
  ASSERT_OK_AND_ASSIGN(Box3 all, CheckListTiles(t));
  EXPECT_TRUE(all.Contains(Eigen::Vector3d(1e9, -1e9, 0)));
  t.mutable_box()->mutable_min()->set_z(kInf);
  EXPECT_FALSE(CheckListTiles(t).ok());
}

TEST(RequestChecks, TileCloudRenderAndChanges) {
  v1::GetTileCloudRequest c;
  ASSERT_OK_AND_ASSIGN(TileCloudQuery q, CheckGetTileCloud(c));
  EXPECT_EQ(q.cloud.stride, 4);
  EXPECT_EQ(q.cloud.level, 0);
  c.set_stride(65);
  EXPECT_THAT(CheckGetTileCloud(c), StatusIs(Code::kInvalidArgument, "stride 0..64"));
  c.set_stride(1);
  c.set_level(-1);
  EXPECT_THAT(CheckGetTileCloud(c), StatusIs(Code::kInvalidArgument, "level must be 0..15"));

  v1::RenderViewRequest r;
  EXPECT_THAT(CheckRenderView(r), StatusIs(Code::kInvalidArgument, "needs a pose and a camera"));
  SetPose(r.mutable_pose());
  auto* cam = r.mutable_camera();
  cam->set_kind(v1::CameraModel::PINHOLE);
  cam->set_width(640);
  cam->set_height(480);
  cam->set_fx(500);
  cam->set_fy(500);
  cam->set_cx(320);
  cam->set_cy(240);
  ASSERT_OK_AND_ASSIGN(RenderQuery rq, CheckRenderView(r));
  EXPECT_EQ(rq.spheres, 2);
  EXPECT_EQ(rq.max_distance, 20);
  cam->set_width(4097);
  cam->set_cx(2048);
  EXPECT_THAT(CheckRenderView(r), StatusIs(Code::kInvalidArgument, "larger than 4096"));
  cam->set_width(640);
  cam->set_cx(320);
  r.set_spheres(9);
  EXPECT_THAT(CheckRenderView(r), StatusIs(Code::kInvalidArgument, "spheres must be in 0..8"));
  r.set_spheres(3);
  r.set_max_distance(kNaN);
  EXPECT_THAT(CheckRenderView(r), StatusIs(Code::kInvalidArgument, "max_distance"));

  v1::GetChangesRequest g;
  g.set_since_revision(-1);
  EXPECT_THAT(CheckGetChanges(g), StatusIs(Code::kInvalidArgument, "since_revision"));
  g.set_since_revision(7);
  ASSERT_OK_AND_ASSIGN(Revision since, CheckGetChanges(g));
  EXPECT_EQ(since, 7);
}

TEST(RequestChecks, RankPlacesReadsTheClaimedImageSizeFirst) {
  v1::RankPlacesRequest r;
  r.set_map("m");
  EXPECT_THAT(CheckRankPlaces(r), StatusIs(Code::kInvalidArgument, "needs an image or a descriptor"));
  r.set_image("not an image");
  EXPECT_THAT(CheckRankPlaces(r), StatusIs(Code::kInvalidArgument, "cannot decode the image"));
  // A PNG header claiming 20000 x 20000 pixels: refused from its 33 bytes.
  std::string png("\x89PNG\r\n\x1a\n\0\0\0\x0dIHDR", 16);
  for (uint32_t v : {20000u, 20000u}) {
    for (int s = 24; s >= 0; s -= 8) png.push_back(static_cast<char>((v >> s) & 0xff));
  }
  png += std::string("\x08\x02\0\0\0\0\0\0\0", 9);
  r.set_image(png);
  EXPECT_THAT(CheckRankPlaces(r), StatusIs(Code::kInvalidArgument, "cannot decode the image"));
  v1::RankPlacesRequest d;
  d.mutable_place_descriptor()->set_group("g");
  ASSERT_OK_AND_ASSIGN(PlacesQuery q, CheckRankPlaces(d));
  EXPECT_EQ(q.kind, PlacesQuery::Kind::kDescriptor);
  EXPECT_EQ(q.k, 10);
  EXPECT_FALSE(q.prior.has_value());
  d.set_k(101);
  EXPECT_THAT(CheckRankPlaces(d), StatusIs(Code::kInvalidArgument, "k must be in 0..100"));
  d.set_k(5);
  d.mutable_prior()->set_x(1);
  d.set_prior_radius(-3);
  EXPECT_THAT(CheckRankPlaces(d), StatusIs(Code::kInvalidArgument, "prior_radius"));
  d.set_prior_radius(40);
  ASSERT_OK_AND_ASSIGN(q, CheckRankPlaces(d));
  EXPECT_EQ(q.prior_radius, 40);
  EXPECT_DOUBLE_EQ(q.prior->x(), 1);
}

TEST(RequestChecks, StreamUpdatesAreBoundedAndDefaulted) {
  v1::StreamSpheresRequest r;
  SetPose(r.mutable_pose());
  ASSERT_OK_AND_ASSIGN(StreamClientState s, CheckStreamUpdate(r));
  EXPECT_EQ(s.budget_bytes, int64_t(64) << 20);
  EXPECT_EQ(s.horizon_s, 3.0);
  EXPECT_EQ(s.radius, 30.0);
  EXPECT_DOUBLE_EQ(s.position.z(), 3);
  auto* h = r.add_held();
  h->set_id(5);
  h->set_revision(2);
  h->set_lod(static_cast<v1::Lod>(77));  // unknown: clamped to a known level
  ASSERT_OK_AND_ASSIGN(s, CheckStreamUpdate(r));
  ASSERT_EQ(s.held.count(5), 1u);
  EXPECT_EQ(s.held[5].lod, Lod::kFull);
  EXPECT_EQ(s.held[5].revision, 2);
  r.mutable_velocity()->set_x(proto::kMaxStreamSpeed + 1);
  EXPECT_THAT(CheckStreamUpdate(r), StatusIs(Code::kInvalidArgument, "velocity over"));
  r.mutable_velocity()->set_x(10);
  r.set_budget_bytes(-1);
  EXPECT_THAT(CheckStreamUpdate(r), StatusIs(Code::kInvalidArgument, "budget_bytes"));
  r.set_budget_bytes(0);
  r.set_horizon_s(61);
  EXPECT_THAT(CheckStreamUpdate(r), StatusIs(Code::kInvalidArgument, "horizon_s"));
  r.set_horizon_s(kNaN);
  EXPECT_THAT(CheckStreamUpdate(r), StatusIs(Code::kInvalidArgument, "horizon_s"));
  r.set_horizon_s(2);
  r.set_radius(1001);
  EXPECT_THAT(CheckStreamUpdate(r), StatusIs(Code::kInvalidArgument, "radius"));
  r.set_radius(0);
  EXPECT_EQ(s.sphere_spacing, 0);  // unset: every sphere
  for (double bad : {-1.0, 1001.0, kNaN, kInf}) {
    r.set_sphere_spacing(bad);
    EXPECT_THAT(CheckStreamUpdate(r), StatusIs(Code::kInvalidArgument, "sphere_spacing")) << bad;
  }
  r.set_sphere_spacing(5);
  ASSERT_OK_AND_ASSIGN(s, CheckStreamUpdate(r));
  EXPECT_EQ(s.sphere_spacing, 5);
  EXPECT_EQ(s.max_sphere_spacing, 0);  // unset: never thinned for the link
  for (double bad : {-1.0, 1001.0, kNaN, kInf}) {
    r.set_max_sphere_spacing(bad);
    EXPECT_THAT(CheckStreamUpdate(r), StatusIs(Code::kInvalidArgument, "max_sphere_spacing")) << bad;
  }
  r.set_max_sphere_spacing(5);
  ASSERT_OK_AND_ASSIGN(s, CheckStreamUpdate(r));
  EXPECT_EQ(s.max_sphere_spacing, 5);
  EXPECT_EQ(s.nearest_spheres, 0);  // unset: every sphere near the path
  r.set_nearest_spheres(17);
  EXPECT_THAT(CheckStreamUpdate(r), StatusIs(Code::kInvalidArgument, "nearest_spheres"));
  r.set_nearest_spheres(3);
  ASSERT_OK_AND_ASSIGN(s, CheckStreamUpdate(r));
  EXPECT_EQ(s.nearest_spheres, 3);
  r.mutable_pose()->mutable_translation()->set_x(kInf);
  EXPECT_FALSE(CheckStreamUpdate(r).ok());
  r.add_channels(static_cast<v1::Channel>(9999));
  EXPECT_FALSE(CheckStreamChannels(r).ok());
}

TEST(RequestChecks, StreamLevelOfDetailAndViewDefaultToTheLeanWholeSphere) {
  v1::StreamSpheresRequest r;
  SetPose(r.mutable_pose());
  ASSERT_OK_AND_ASSIGN(StreamClientState s, CheckStreamUpdate(r));
  EXPECT_EQ(s.max_lod, Lod::kSalient);
  EXPECT_EQ(s.view_half_angle, 0);
  EXPECT_LT((s.forward - Eigen::Vector3d::UnitZ()).norm(), 1e-12);  // the pose's +z
  r.set_max_lod(v1::LOD_FULL);
  r.set_view_half_angle(0.7);
  r.mutable_pose()->mutable_rotation()->set_w(std::cos(M_PI / 4));  // 90 degrees about y
  r.mutable_pose()->mutable_rotation()->set_y(std::sin(M_PI / 4));
  auto* h = r.add_held();
  h->set_id(3);
  h->set_sectors(0b110);
  ASSERT_OK_AND_ASSIGN(s, CheckStreamUpdate(r));
  EXPECT_EQ(s.max_lod, Lod::kFull);
  EXPECT_DOUBLE_EQ(s.view_half_angle, 0.7);
  EXPECT_LT((s.forward - Eigen::Vector3d::UnitX()).norm(), 1e-9);
  EXPECT_EQ(s.held[3].sectors, 0b110u);
  r.set_view_half_angle(4);  // past pi: the whole sphere
  ASSERT_OK_AND_ASSIGN(s, CheckStreamUpdate(r));
  EXPECT_EQ(s.view_half_angle, 0);
  for (double bad : {-0.1, kNaN, kInf}) {
    r.set_view_half_angle(bad);
    EXPECT_THAT(CheckStreamUpdate(r), StatusIs(Code::kInvalidArgument, "view_half_angle"));
  }
  r.set_view_half_angle(0);
  r.set_max_lod(static_cast<v1::Lod>(7));
  EXPECT_THAT(CheckStreamUpdate(r), StatusIs(Code::kInvalidArgument, "max_lod"));
}

}  // namespace
}  // namespace spheremap::server
