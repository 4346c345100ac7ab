#include "mapstore/cloud.h"

#include <fstream>

#include "mapstore/codec.h"
#include "matchers.h"

namespace spheremap::mapstore {
namespace {

TEST(Cloud, SpherePointsLandWhereTheDepthSays) {
  ASSERT_OK_AND_ASSIGN(auto store, MapStore::Open({}, kInMemoryPath));
  SphereHeader h;
  h.camera = CameraModel::Equirectangular(64, 32);
  h.num_levels = 1;
  h.pose.translation = {100, 200, 2};
  h.pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitY()));
  ImageF depth(64, 32, 1, 5.0f);
  depth.at(3, 3) = 0;
  ImageU8 grey(64, 32, 1, 77);
  WriteBatch b;
  b.PutSphere(h, {{Channel::kDepth, 0, *EncodeDepth(depth)}, {Channel::kIntensity, 0, *EncodeImage(grey)}});
  ASSERT_OK_AND_ASSIGN(auto w, store->Write(b));
  PointCloud cloud;
  CloudOptions o;
  o.level = 0;
  o.stride = 1;
  const Eigen::Vector3d origin(100, 200, 0);
  ASSERT_OK(AppendSpherePoints(*store, w.sphere_ids[0], o, origin, &cloud));
  ASSERT_EQ(cloud.size(), 64u * 32 - 1);
  for (const auto& p : cloud.points) EXPECT_NEAR((p.cast<double>() + origin - h.pose.translation).norm(), 5.0, 1e-4);
  EXPECT_EQ(cloud.colours[0][1], 77);
  o.level = 2;
  EXPECT_THAT(AppendSpherePoints(*store, w.sphere_ids[0], o, origin, &cloud),
              ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "levels"));
}

TEST(Cloud, DracoRoundTripWithinTheStatedBound) {
  PointCloud c;
  for (int i = 0; i < 5000; ++i) {
    c.points.emplace_back(float(i % 100) * 0.37f, float(i / 100) * 0.21f, std::sin(i * 0.01f) * 3.f);
    c.colours.push_back({uint8_t(i), uint8_t(i * 3), uint8_t(i * 7)});
  }
  DracoOptions o;
  o.position_bits = 14;
  ASSERT_OK_AND_ASSIGN(DracoResult r, EncodeDraco(c, o));
  EXPECT_GT(r.max_position_error, 0);
  ASSERT_OK_AND_ASSIGN(PointCloud back, DecodeDraco(r.bytes));
  ASSERT_EQ(back.size(), c.size());
  // Draco may reorder points: compare as multisets by matching each decoded point to its nearest.
  double worst = 0;
  for (size_t i = 0; i < back.size(); i += 97) {
    double best = 1e9;
    for (const auto& p : c.points) best = std::min(best, double((p - back.points[i]).cwiseAbs().maxCoeff()));
    worst = std::max(worst, best);
  }
  EXPECT_LE(worst, r.max_position_error * 1.01 + 1e-6);
  EXPECT_THAT(DecodeDraco("garbage"), ::spheremap::testing::StatusIs(absl::StatusCode::kDataLoss, "draco"));
}

TEST(Cloud, DracoHeaderIsCheckedBeforeDracoAllocates) {
  using ::spheremap::testing::StatusIs;
  PointCloud c;
  for (int i = 0; i < 3000; ++i) {
    c.points.emplace_back(float(i % 50), float(i / 50), 1.f);
    c.colours.push_back({1, 2, 3});
  }
  for (int speed : {0, 5, 10}) {  // KD-tree and sequential encodings both start with the count
    DracoOptions o;
    o.speed = speed;
    ASSERT_OK_AND_ASSIGN(DracoResult r, EncodeDraco(c, o));
    SCOPED_TRACE("speed " + std::to_string(speed));
    ASSERT_OK_AND_ASSIGN(PointCloud back, DecodeDraco(r.bytes));
    EXPECT_EQ(back.size(), c.size());
    EXPECT_THAT(DecodeDraco(r.bytes, 2999), StatusIs(absl::StatusCode::kResourceExhausted, "3000 points, over the cap"));
    ASSERT_OK(DecodeDraco(r.bytes, 3000).status());
    std::string mesh = r.bytes;
    mesh[7] = 1;
    EXPECT_THAT(DecodeDraco(mesh), StatusIs(absl::StatusCode::kDataLoss, "not a point cloud"));
    std::string meta = r.bytes;
    meta[10] = static_cast<char>(static_cast<uint8_t>(meta[10]) | 0x80);
    EXPECT_THAT(DecodeDraco(meta), StatusIs(absl::StatusCode::kDataLoss, "metadata"));
    EXPECT_THAT(DecodeDraco(r.bytes.substr(0, 14)), StatusIs(absl::StatusCode::kDataLoss, "not a Draco stream"));
  }
  // The fuzzer's find (52 bytes whose header claims 819 million points: Draco asked for 1.6 GB).
  const unsigned char oom[] = {0x44, 0x52, 0x41, 0x43, 0x4f, 0x02, 0x03, 0x00, 0x01, 0x40, 0x00, 0xcd, 0x3a,
                               0xdc, 0x30, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02,
                               0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02,
                               0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x02, 0x3a, 0x00, 0x00};
  EXPECT_THAT(DecodeDraco(std::string_view(reinterpret_cast<const char*>(oom), sizeof(oom))),
              StatusIs(absl::StatusCode::kResourceExhausted, "819739341 points"));
}

TEST(Cloud, PlyHasHeaderAndBinaryBody) {
  ::spheremap::testing::TempDir dir;
  PointCloud c;
  c.points = {{1, 2, 3}, {4, 5, 6}};
  c.colours = {{{1, 2, 3}}, {{4, 5, 6}}};
  ASSERT_OK(WritePly(dir.path() / "c.ply", c));
  std::ifstream in(dir.path() / "c.ply", std::ios::binary);
  std::string content((std::istreambuf_iterator<char>(in)), {});
  const auto end = content.find("end_header\n");
  ASSERT_NE(end, std::string::npos);
  EXPECT_NE(content.find("element vertex 2"), std::string::npos);
  EXPECT_EQ(content.size() - end - 11, 2u * 15);
}

}  // namespace
}  // namespace spheremap::mapstore
