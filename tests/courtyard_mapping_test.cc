// The map builder on spheres rendered by someone else: ../shared/data/courtyard_equirect_rgbd9, a
// 3 x 3 grid 4 units apart walked in a serpentine that turns 90 deg twice without the camera
// turning. The constant-velocity hypotheses converge to wrong minima at the turns (MAD 17 and
// 13.75 against 6-8 before; the map was 3.8 m off); the appearance hypothesis (SIFT + RANSAC/Horn
// between frame and key, then dense registration) tracks every frame. Measured with lambda = 7:
// 9 key spheres, ATE 1.2 cm before loop closure, 1.6 cm after.

#include "localizer/mapping/builder.h"
#include "localizer/run_io.h"
#include "mapstore/map_store.h"
#include "matchers.h"

namespace spheremap {
namespace {

TEST(CourtyardMapping, EveryFrameOfTheSerpentineIsTracked) {
  SKIP_WITHOUT_SHARED_DATA(dir, "courtyard_equirect_rgbd9");
  ASSERT_OK_AND_ASSIGN(localizer::Run run, localizer::OpenRun(dir));
  ASSERT_OK_AND_ASSIGN(auto store, mapstore::MapStore::Open(mapstore::Options(), mapstore::kInMemoryPath));
  localizer::BuildOptions o;
  o.keysphere_mad = 7;  // a key sphere per grid point or so (the default 10 keeps the first only)
  ASSERT_OK_AND_ASSIGN(localizer::BuildSummary s, localizer::BuildMap(run, *store, o));
  EXPECT_EQ(s.tracked, static_cast<int>(run.frames.size()));
  EXPECT_TRUE(s.skipped.empty());
  EXPECT_GE(s.key_spheres, 5);
  for (const auto& f : s.frame_reports) EXPECT_LT(f.error_m, 0.1) << "frame " << f.index;
  ASSERT_TRUE(s.has_ground_truth);
  EXPECT_LT(s.ate_rmse_m, 0.05);
  // Without the appearance hypothesis the first sideways step is a wrong minimum.
  o.appearance_hypothesis = false;
  ASSERT_OK_AND_ASSIGN(auto store2, mapstore::MapStore::Open(mapstore::Options(), mapstore::kInMemoryPath));
  ASSERT_OK_AND_ASSIGN(localizer::BuildSummary without, localizer::BuildMap(run, *store2, o));
  EXPECT_GT(without.ate_rmse_m, 0.5);
}

}  // namespace
}  // namespace spheremap
