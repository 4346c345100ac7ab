// The map builder on a small synthetic city: one block, a ~185 m loop driven once plus 30 m past
// the start, 512x256 spheres every 2 m.

#include "localizer/mapping/builder.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <set>

#include "core/se3.h"
#include "localizer/run_io.h"
#include "localizer/synth/runs.h"
#include "matchers.h"

namespace spheremap::localizer {
namespace {

class BuilderTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    synth::SynthOptions o;
    o.world.route_blocks_x = 1;
    o.world.route_blocks_y = 1;
    o.world.block_pitch = 50;
    o.mapping.width = 512;
    o.mapping.height = 256;
    o.mapping.overlap = 30;
    o.query.length = 1;  // a token query run: this test maps only
    auto s = synth::WriteSynthRuns(o, dir_->path());
    ASSERT_TRUE(s.ok()) << s.status();
    route_length_ = s->route_length_m;
  }
  static void TearDownTestSuite() { delete dir_; }

  static localizer::Run OpenMapping() {
    auto run = OpenRun(dir_->path() / "mapping");
    EXPECT_TRUE(run.ok()) << run.status();
    return *run;
  }
  static std::unique_ptr<mapstore::MapStore> NewStore() {
    mapstore::Options so;
    auto store = mapstore::MapStore::Open(so, mapstore::kInMemoryPath);
    EXPECT_TRUE(store.ok()) << store.status();
    return std::move(*store);
  }

  static testing::TempDir* dir_;
  static double route_length_;
};
testing::TempDir* BuilderTest::dir_ = nullptr;
double BuilderTest::route_length_ = 0;

TEST_F(BuilderTest, TrueLoopClosesDriftFallsAndRedundantSpheresGo) {
  const localizer::Run run = OpenMapping();
  auto store = NewStore();
  // As the demo: the first pose surveyed, an INS's roll and pitch (the ground truth's, 0.1 deg).
  BuildOptions o;
  o.origin = *run.frames[0].ground_truth;
  for (const auto& f : run.frames) o.priors.push_back({f.stamp, *f.ground_truth});
  o.prior_tilt_sigma = 0.1 * M_PI / 180;
  auto s = BuildMap(run, *store, o);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ(s->tracked, static_cast<int>(run.frames.size()));
  EXPECT_TRUE(s->skipped.empty());
  ASSERT_TRUE(s->has_ground_truth);
  EXPECT_GE(s->loop_closures, 1);
  EXPECT_LT(s->drift_before_pct, 1.0);  // the paper: about 1%
  EXPECT_LT(s->drift_after_pct, s->drift_before_pct);
  // The issue's < 0.2% is measured on the demo's 1024x512 city (docs/PERFORMANCE.md: 0.036%); these
  // 512x256 spheres register less precisely.
  EXPECT_LT(s->drift_after_pct, 0.3) << "before " << s->drift_before_pct;
  EXPECT_LT(s->ate_rmse_m, s->ate_before_rmse_m);
  // The 30 m driven past the start map the same street again: those key spheres merge.
  EXPECT_GT(s->redundant_dropped, 0);
  EXPECT_EQ(s->priors_used, s->key_spheres);
  EXPECT_EQ(s->spheres, s->key_spheres - s->redundant_dropped);
  auto info = store->GetMapInfo();
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->sphere_count, s->spheres);
  EXPECT_EQ(info->edge_count, s->edges);
  // The graph is connected through loop-closure edges, and the stored poses are the optimised ones.
  auto graph = store->GraphInBox(Box3());
  ASSERT_TRUE(graph.ok());
  int loops = 0;
  for (const Edge& e : graph->edges) loops += e.kind == EdgeKind::kLoopClosure;
  EXPECT_GE(loops, 1);
  EXPECT_EQ(loops, s->loop_closure_edges);  // the summary counts what the map stores
  EXPECT_GE(s->loop_closures, s->loop_closure_edges);
  auto first = store->GetSphereHeader(1);
  ASSERT_TRUE(first.ok());
  EXPECT_LT((first->pose.translation - run.frames[0].ground_truth->translation).norm(), 1e-6)
      << "the map frame is the origin's";
  // Every stored sphere carries what the localiser reads.
  auto prepared = ReadPreparedSphere(*store, 1);
  ASSERT_TRUE(prepared.ok()) << prepared.status();
  EXPECT_EQ(prepared->levels.size(), 4u);
  EXPECT_GT(prepared->levels[0].saliency.size(), 1000u);
}

TEST_F(BuilderTest, KeySpheresAreDenserWhereTheSceneChangesFaster) {
  const localizer::Run run = OpenMapping();
  BuildOptions o;
  o.close_loops = false;
  auto store = NewStore();
  auto s = BuildMap(run, *store, o);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ(s->loop_closures, 0);
  EXPECT_EQ(s->spheres, s->key_spheres);
  auto first = store->GetSphereHeader(1);
  ASSERT_TRUE(first.ok());
  // No origin: the first key sphere at the map's origin, the rig level (docs/CONVENTIONS.md),
  // looking along +x: the map frame is z up.
  EXPECT_LT(first->pose.translation.norm(), 1e-9) << "the first key sphere is the map's origin";
  EXPECT_LT(first->pose.rotation.angularDistance(LevelCameraPose(Eigen::Vector3d::Zero(), 0).rotation), 1e-9);
  EXPECT_NEAR((first->pose.rotation * Eigen::Vector3d(0, -1, 0)).z(), 1.0, 1e-9) << "camera up is the map's z";
  EXPECT_LT(s->key_spheres, static_cast<int>(run.frames.size()));
  // Turns (the view sweeps past the corner buildings) against straights.
  const std::set<int> keys(s->key_frames.begin(), s->key_frames.end());
  auto heading = [&](size_t i) {
    const auto& a = run.frames[i - 1].ground_truth->translation;
    const auto& b = run.frames[i + 1].ground_truth->translation;
    return std::atan2(b.y() - a.y(), b.x() - a.x());
  };
  int turn = 0, turn_keys = 0, straight = 0, straight_keys = 0;
  for (size_t i = 2; i + 1 < run.frames.size(); ++i) {
    const double d = std::abs(std::remainder(heading(i) - heading(i - 1), 2 * M_PI));
    const bool key = keys.count(static_cast<int>(i)) > 0;
    if (d > 0.05) {
      ++turn;
      turn_keys += key;
    } else {
      ++straight;
      straight_keys += key;
    }
  }
  ASSERT_GT(turn, 5);
  ASSERT_GT(straight, 5);
  EXPECT_GT(static_cast<double>(turn_keys) / turn, static_cast<double>(straight_keys) / straight + 0.1)
      << turn_keys << "/" << turn << " turn frames are keys, " << straight_keys << "/" << straight << " straight ones";
  // A larger lambda places fewer key spheres (over the first 40 frames).
  localizer::Run head = run;
  head.frames.resize(40);
  int dense_keys = 0;
  for (int f : s->key_frames) dense_keys += f < 40;
  o.keysphere_mad = 14;
  auto sparse_store = NewStore();
  auto sparse = BuildMap(head, *sparse_store, o);
  ASSERT_TRUE(sparse.ok());
  EXPECT_LT(sparse->key_spheres, dense_keys);
}

TEST_F(BuilderTest, DroppedAndCorruptFramesAreReportedAndSkipped) {
  localizer::Run run = OpenMapping();
  run.frames.resize(20);
  // Frame 5: its image is not a PNG; frame 9: no depth; frame 12: its depth file is missing.
  testing::TempDir tmp;
  const auto bad = tmp.path() / "corrupt.png";
  std::ofstream(bad) << "not a png";
  run.frames[5].rgb = bad;
  run.frames[9].depth.clear();
  run.frames[12].depth = tmp.path() / "missing.png";
  auto store = NewStore();
  auto s = BuildMap(run, *store, BuildOptions());
  ASSERT_TRUE(s.ok()) << s.status();
  ASSERT_EQ(s->skipped.size(), 3u);
  EXPECT_EQ(s->skipped[0].index, 5);
  EXPECT_EQ(s->skipped[1].index, 9);
  EXPECT_EQ(s->skipped[2].index, 12);
  for (const auto& k : s->skipped) EXPECT_FALSE(k.reason.empty());
  EXPECT_EQ(s->tracked, 17);  // the rest is mapped across the gaps
  EXPECT_LT(s->ate_rmse_m, 0.15);
}

// Without --origin the map frame is the priors' when tilt priors are given (the INS's attitude
// at the first frame; synth writes what its simulated unit reported), else a level rig's.
TEST_F(BuilderTest, TheMapFrameComesFromTheInsPriorsWhenGivenElseALevelRig) {
  localizer::Run run = OpenMapping();
  run.frames.resize(12);
  ASSERT_OK_AND_ASSIGN(std::vector<TimedPose> ins, ReadTumTrajectory(dir_->path() / "mapping" / "ins.txt"));
  ASSERT_FALSE(ins.empty());
  auto first_sphere = [](mapstore::MapStore& store) -> Result<Pose> {
    SM_ASSIGN_OR_RETURN(mapstore::Graph g, store.GraphInBox(Box3()));
    if (g.spheres.empty()) return absl::NotFoundError("no sphere");
    const SphereHeader* first = &g.spheres[0];
    for (const SphereHeader& h : g.spheres) {
      if (h.stamp < first->stamp) first = &h;
    }
    return first->pose;
  };
  {
    BuildOptions o;
    o.close_loops = false;
    o.priors = ins;
    o.prior_tilt_sigma = 0.075 * M_PI / 180;
    auto store = NewStore();
    ASSERT_OK(BuildMap(run, *store, o).status());
    ASSERT_OK_AND_ASSIGN(Pose p, first_sphere(*store));
    // The first key sphere has the INS's attitude at the first frame, at the origin.
    const double deg = SE3d::LogSO3(p.rotation * ins[0].pose.rotation.inverse()).norm() * 180 / M_PI;
    std::printf("first sphere against the INS: %.4f deg, at %.3f m from the origin\n", deg, p.translation.norm());
    EXPECT_LT(deg, 1e-6);
    EXPECT_LT(p.translation.norm(), 1e-9);
    // ... which is the truth's within the unit's error (0.04 deg tilt, 0.14 deg heading RMS).
    const double vs_truth = SE3d::LogSO3(p.rotation * run.frames[0].ground_truth->rotation.inverse()).norm() * 180 / M_PI;
    EXPECT_GT(vs_truth, 0.0);
    EXPECT_LT(vs_truth, 0.6);
  }
  {
    auto store = NewStore();
    BuildOptions o;
    o.close_loops = false;
    ASSERT_OK(BuildMap(run, *store, o).status());
    ASSERT_OK_AND_ASSIGN(Pose p, first_sphere(*store));
    EXPECT_LT(SE3d::LogSO3(p.rotation * LevelCameraPose(Eigen::Vector3d::Zero(), 0.0).rotation.inverse()).norm(), 1e-9);
  }
  {
    // Tilt priors none of which is at the first frame, and no origin: which frame is meant?
    BuildOptions o;
    o.priors = ins;
    for (TimedPose& p : o.priors) p.stamp += 1000;
    o.prior_tilt_sigma = 0.075 * M_PI / 180;
    auto store = NewStore();
    EXPECT_THAT(BuildMap(run, *store, o).status(),
                testing::StatusIs(absl::StatusCode::kInvalidArgument, "a prior at the first frame"));
  }
}

TEST_F(BuilderTest, BadInputsAreErrors) {
  localizer::Run run = OpenMapping();
  auto store = NewStore();
  BuildOptions o;
  o.keysphere_mad = -1;
  EXPECT_EQ(BuildMap(run, *store, o).status().code(), absl::StatusCode::kInvalidArgument);
  localizer::Run empty = run;
  empty.frames.clear();
  EXPECT_EQ(BuildMap(empty, *store, BuildOptions()).status().code(), absl::StatusCode::kInvalidArgument);
  // No frame readable at all.
  localizer::Run unreadable = run;
  unreadable.frames.resize(3);
  for (auto& f : unreadable.frames) f.depth.clear();
  EXPECT_EQ(BuildMap(unreadable, *store, BuildOptions()).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace spheremap::localizer
