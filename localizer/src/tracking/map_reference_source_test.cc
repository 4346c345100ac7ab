// MapReferenceSource: the nearest spheres of a map file decoded for registration, cached, a
// damaged sphere skipped. (The tracker over it against the tracker over a server's stream:
// client/src/streamed_tracking_test.cc.)

#include "localizer/tracking/map_reference_source.h"

#include <chrono>
#include <cmath>
#include <thread>

#include "localizer/reference.h"
#include "localizer/synth/world.h"
#include "matchers.h"

namespace spheremap::localizer {
namespace {

class MapReferenceSourceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(store_, mapstore::MapStore::Open(mapstore::Options(), mapstore::kInMemoryPath));
    auto world = synth::World::Generate({});
    const CameraModel cam = CameraModel::Equirectangular(256, 128);
    mapstore::WriteBatch batch;
    // Three spheres 4 m apart along the route.
    for (int i = 0; i < 3; ++i) {
      const Pose pose = world->VehiclePose(10 + 4 * i, 0, 1.6);
      const synth::Rendered r = world->Render(pose, cam, synth::RenderOptions());
      ReferenceOptions o;
      o.levels = 2;
      ASSERT_OK_AND_ASSIGN(PreparedSphere p, PrepareReference(r.rgb, r.depth, cam, o));
      ASSERT_OK_AND_ASSIGN(std::vector<mapstore::EncodedBlob> blobs, EncodeReference(p));
      SphereHeader h;
      h.pose = pose;
      h.camera = cam;
      h.num_levels = 2;
      batch.PutSphere(h, std::move(blobs));
      positions_.push_back(pose.translation);
    }
    // A fourth, far away, with its intensity alone: it does not decode into a reference.
    {
      const Pose pose = world->VehiclePose(60, 0, 1.6);
      const synth::Rendered r = world->Render(pose, cam, synth::RenderOptions());
      ReferenceOptions o;
      o.levels = 1;
      ASSERT_OK_AND_ASSIGN(PreparedSphere p, PrepareReference(r.rgb, r.depth, cam, o));
      ASSERT_OK_AND_ASSIGN(std::vector<mapstore::EncodedBlob> blobs, EncodeReference(p));
      std::vector<mapstore::EncodedBlob> intensity;
      for (auto& b : blobs) {
        if (b.channel == Channel::kIntensity) intensity.push_back(std::move(b));
      }
      SphereHeader h;
      h.pose = pose;
      h.camera = cam;
      h.num_levels = 1;
      batch.PutSphere(h, std::move(intensity));
      damaged_ = pose.translation;
    }
    ASSERT_OK(store_->Write(batch).status());
  }

  std::unique_ptr<mapstore::MapStore> store_;
  std::vector<Eigen::Vector3d> positions_;
  Eigen::Vector3d damaged_;
};

// No decoding ahead where the test counts decodes.
MapReferenceSourceOptions OnTheCallersThread() {
  MapReferenceSourceOptions o;
  o.spheres_ahead = 0;
  return o;
}

TEST_F(MapReferenceSourceTest, NearestSpheresComeDecodedNearestFirstWithinTheDistance) {
  MapReferenceSource source(*store_, OnTheCallersThread());
  const Eigen::Vector3d at = positions_[1] + Eigen::Vector3d(0.5, 0, 0);
  source.UpdatePose(at, Eigen::Vector3d::Zero());
  EXPECT_TRUE(source.WaitForNearest(at, 10, 0.1));
  auto two = source.Nearest(at, 2, 10);
  ASSERT_EQ(two.size(), 2u);
  EXPECT_LT((two[0]->header.pose.translation - positions_[1]).norm(), 1e-9);
  EXPECT_LE((two[0]->header.pose.translation - at).norm(), (two[1]->header.pose.translation - at).norm());
  EXPECT_EQ(two[0]->reference.levels().size(), 2u);
  EXPECT_FALSE(two[0]->header.blobs.empty());
  // Within 1 m: one sphere; far from every sphere: none, and the source is still fine.
  EXPECT_EQ(source.Nearest(at, 3, 1.0).size(), 1u);
  EXPECT_TRUE(source.Nearest(Eigen::Vector3d(1e4, 1e4, 0), 2, 10).empty());
  EXPECT_FALSE(source.WaitUntilReady(Eigen::Vector3d(1e4, 1e4, 0), 10, 0.1));
  EXPECT_TRUE(source.WaitUntilReady(at, 10, 0.1));
  EXPECT_OK(source.status());
  // Asked again: served from the cache, decoded once.
  const int64_t decoded = source.counters().decoded;
  auto again = source.Nearest(at, 2, 10);
  ASSERT_EQ(again.size(), 2u);
  EXPECT_EQ(again[0].get(), two[0].get());
  EXPECT_EQ(source.counters().decoded, decoded);
  EXPECT_GT(source.counters().hits, 0);
}

TEST_F(MapReferenceSourceTest, TheCacheKeepsTheLastDecodedSpheres) {
  MapReferenceSourceOptions o = OnTheCallersThread();
  o.decoded_spheres = 1;
  MapReferenceSource source(*store_, o);
  ASSERT_EQ(source.Nearest(positions_[0], 1, 5).size(), 1u);
  ASSERT_EQ(source.Nearest(positions_[2], 1, 5).size(), 1u);
  ASSERT_EQ(source.Nearest(positions_[0], 1, 5).size(), 1u);  // evicted by the second: decoded again
  EXPECT_EQ(source.counters().decoded, 3);
  EXPECT_EQ(source.counters().hits, 0);
  MapReferenceSourceOptions bad;
  bad.decoded_spheres = 0;
  MapReferenceSource refused(*store_, bad);
  EXPECT_THAT(refused.status(), testing::StatusIs(absl::StatusCode::kInvalidArgument, "decoded_spheres"));
  EXPECT_TRUE(refused.Nearest(positions_[0], 1, 5).empty());
  MapReferenceSourceOptions negative;
  negative.spheres_ahead = -1;
  EXPECT_THAT(MapReferenceSource(*store_, negative).status(),
              testing::StatusIs(absl::StatusCode::kInvalidArgument, "spheres_ahead"));
}

TEST_F(MapReferenceSourceTest, SpheresAheadOfTheCameraAreDecodedOffTheCallersThread) {
  MapReferenceSourceOptions o;
  o.spheres_ahead = 2;  // 0.5 s ahead
  MapReferenceSource source(*store_, o);
  // At the first sphere, driving towards the second in 0.5 s: the two nearest the second decode.
  source.UpdatePose(positions_[0], (positions_[1] - positions_[0]) / 0.5);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (source.counters().decoded_ahead < 2 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_EQ(source.counters().decoded_ahead, 2);
  EXPECT_TRUE(source.WaitForNearest(positions_[1], 10, 1.0));
  // The tracker's two nearest there are ready: hits, no decode on this thread.
  auto two = source.Nearest(positions_[1], 2, 10);
  ASSERT_EQ(two.size(), 2u);
  EXPECT_LT((two[0]->header.pose.translation - positions_[1]).norm(), 1e-9);
  const MapReferenceSourceCounters c = source.counters();
  EXPECT_EQ(c.hits, 2);
  EXPECT_EQ(c.decoded, 2);
  EXPECT_OK(source.status());
  // A pose that is not finite is ignored; the source keeps serving.
  source.UpdatePose(Eigen::Vector3d::Constant(std::nan("")), Eigen::Vector3d::Zero());
  EXPECT_EQ(source.Nearest(positions_[2], 1, 10).size(), 1u);
}

TEST_F(MapReferenceSourceTest, ASphereThatDoesNotDecodeIsSkippedAndTheNextServes) {
  MapReferenceSource source(*store_);
  // Nearest the damaged sphere: it is skipped (counted once, not read again), the next serves.
  auto near = source.Nearest(damaged_, 1, 1e3);
  ASSERT_EQ(near.size(), 1u);
  EXPECT_LT((near[0]->header.pose.translation - positions_[2]).norm(), 1e-9);
  EXPECT_EQ(source.counters().decode_errors, 1);
  near = source.Nearest(damaged_, 1, 1e3);
  ASSERT_EQ(near.size(), 1u);
  EXPECT_EQ(source.counters().decode_errors, 1);
  EXPECT_OK(source.status());
  // Within a radius holding the damaged sphere alone: nothing.
  EXPECT_TRUE(source.Nearest(damaged_, 1, 1.0).empty());
}

}  // namespace
}  // namespace spheremap::localizer
