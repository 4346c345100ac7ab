#include "server/stream_planner.h"

#include <gtest/gtest.h>

#include "link_rate.h"

namespace spheremap::server {
namespace {

// Spheres every 2 m along +x from x = -40 to 200, each 100 KB salient and 4 MB full.
std::vector<StreamCandidate> Road() {
  std::vector<StreamCandidate> c;
  SphereId id = 1;
  for (double x = -40; x <= 200; x += 2) {
    StreamCandidate s;
    s.header.id = id++;
    s.header.revision = 1;
    s.header.pose.translation = Eigen::Vector3d(x, 0, 0);
    s.salient_bytes = 100000;
    s.full_bytes = 4000000;
    c.push_back(s);
  }
  return c;
}

SphereId IdAt(double x) { return static_cast<SphereId>((x + 40) / 2) + 1; }

TEST(StreamPlanner, MovingClientGetsTheRouteAheadInOrderSalientFirst) {
  StreamClientState s;
  s.max_lod = Lod::kFull;
  s.position = Eigen::Vector3d(0, 1, 0);
  s.velocity = Eigen::Vector3d(20, 0, 0);
  s.horizon_s = 3;
  s.radius = 10;
  s.budget_bytes = int64_t(64) << 20;
  const StreamPlan plan = PlanStream(s, Road());
  ASSERT_FALSE(plan.pushes.empty());
  // Everything within 10 m of the path to x = 60 is needed; nothing behind beyond 10 m.
  for (const PlannedPush& p : plan.pushes) {
    EXPECT_GE(p.id, IdAt(-10));
    EXPECT_LE(p.id, IdAt(70));
  }
  // Times of need never decrease, the first push is a salient level of a sphere needed now.
  for (size_t i = 1; i < plan.pushes.size(); ++i) EXPECT_LE(plan.pushes[i - 1].need_s, plan.pushes[i].need_s);
  EXPECT_EQ(plan.pushes.front().lod, Lod::kSalient);
  EXPECT_EQ(plan.pushes.front().need_s, 0);
  // A sphere 40 m ahead is needed about (40 - 10) / 20 = 1.5 s from now; its full level is due
  // 1.5 s before the closest approach at 2 s.
  for (const PlannedPush& p : plan.pushes) {
    if (p.id == IdAt(40) && p.lod == Lod::kSalient) {
      EXPECT_NEAR(p.need_s, 1.5, 0.05);
    }
    if (p.id == IdAt(40) && p.lod == Lod::kFull) {
      EXPECT_NEAR(p.need_s, 1.5, 0.05);
    }
    // 20 m ahead: needed at ~0.5 s, closest at 1 s: both levels are due at 0.5 s.
    if (p.id == IdAt(20) && p.lod == Lod::kFull) {
      EXPECT_NEAR(p.need_s, 0.5, 0.05);
    }
  }
  // The budget holds: 64 MiB allows 16 full spheres at most.
  int64_t bytes = 0;
  for (const PlannedPush& p : plan.pushes) bytes += p.bytes;
  EXPECT_LE(bytes, s.budget_bytes + 16 * 100000);
}

TEST(StreamPlanner, HeldSpheresAreKeptOrDroppedAndStaleOnesResent) {
  StreamClientState s;
  s.max_lod = Lod::kFull;
  s.position = Eigen::Vector3d(100, 0, 0);
  s.velocity = Eigen::Vector3d(10, 0, 0);
  s.radius = 10;
  s.held[IdAt(100)] = {1, Lod::kFull};   // needed, fresh: kept, not pushed
  s.held[IdAt(102)] = {0, Lod::kFull};   // needed, stale revision: dropped and pushed again
  s.held[IdAt(20)] = {1, Lod::kFull};    // far behind: dropped
  const StreamPlan plan = PlanStream(s, Road());
  auto dropped = [&](SphereId id) { return std::count(plan.drops.begin(), plan.drops.end(), id) > 0; };
  auto pushed = [&](SphereId id) {
    return std::any_of(plan.pushes.begin(), plan.pushes.end(), [&](const PlannedPush& p) { return p.id == id; });
  };
  EXPECT_FALSE(dropped(IdAt(100)));
  EXPECT_FALSE(pushed(IdAt(100)));
  EXPECT_TRUE(dropped(IdAt(102)));
  EXPECT_TRUE(pushed(IdAt(102)));
  EXPECT_TRUE(dropped(IdAt(20)));
  EXPECT_EQ(plan.kept_bytes, 4000000);
}

TEST(StreamPlanner, StationaryClientGetsItsSurroundingsNearestFirst) {
  StreamClientState s;
  s.max_lod = Lod::kFull;
  s.position = Eigen::Vector3d(50.5, 0, 0);
  s.radius = 5;
  const StreamPlan plan = PlanStream(s, Road());
  ASSERT_FALSE(plan.pushes.empty());
  EXPECT_EQ(plan.pushes[0].id, IdAt(50));  // 0.5 m away: its salient level, then its full level
  EXPECT_EQ(plan.pushes[0].lod, Lod::kSalient);
  EXPECT_EQ(plan.pushes[1].id, IdAt(50));
  EXPECT_EQ(plan.pushes[1].lod, Lod::kFull);
  EXPECT_EQ(plan.pushes[2].id, IdAt(52));
  for (const PlannedPush& p : plan.pushes) EXPECT_LE(std::abs(p.id - IdAt(50)), 3);
}

TEST(StreamPlanner, TinyBudgetStillSendsTheMostUrgentSalientLevels) {
  StreamClientState s;
  s.velocity = Eigen::Vector3d(20, 0, 0);
  s.radius = 10;
  s.budget_bytes = 350000;
  const StreamPlan plan = PlanStream(s, Road());
  ASSERT_EQ(plan.pushes.size(), 3u);  // no full level fits; the three most urgent salient ones do
  for (const PlannedPush& p : plan.pushes) EXPECT_EQ(p.lod, Lod::kSalient);
}

TEST(StreamPlanner, TheLeanStreamSendsOnlySalientLevels) {
  StreamClientState s;  // max_lod defaults to the salient level
  s.velocity = Eigen::Vector3d(20, 0, 0);
  s.radius = 10;
  const StreamPlan plan = PlanStream(s, Road());
  ASSERT_FALSE(plan.pushes.empty());
  for (const PlannedPush& p : plan.pushes) EXPECT_EQ(p.lod, Lod::kSalient);
  // One push per needed sphere, within 10 m of the path to x = 60.
  EXPECT_EQ(plan.pushes.size(), size_t((70 - (-10)) / 2 + 1));
}

TEST(StreamPlanner, SectorsTheViewTurnsToArePushedAgain) {
  StreamClientState s;
  s.position = Eigen::Vector3d(100, 0, 0);
  s.radius = 5;
  std::vector<StreamCandidate> road = Road();
  for (auto& c : road) c.wanted_sectors = 0b00011000;
  s.held[IdAt(100)] = {1, Lod::kSalient, 0b00011000};  // holds what the view wants: kept
  s.held[IdAt(102)] = {1, Lod::kSalient, 0b00001000};  // lacks sector 4: sent it, to merge
  s.held[IdAt(98)] = {1, Lod::kSalient, 0};            // holds every sector: kept
  const StreamPlan plan = PlanStream(s, road);
  auto push_of = [&](SphereId id) -> const PlannedPush* {
    for (const PlannedPush& p : plan.pushes) {
      if (p.id == id) return &p;
    }
    return nullptr;
  };
  EXPECT_EQ(push_of(IdAt(100)), nullptr);
  EXPECT_EQ(push_of(IdAt(98)), nullptr);
  ASSERT_NE(push_of(IdAt(102)), nullptr);
  EXPECT_EQ(push_of(IdAt(102))->sectors, 0b00010000u);
  EXPECT_TRUE(push_of(IdAt(102))->adds);
  EXPECT_EQ(push_of(IdAt(102))->held_after, 0b00011000u);
  EXPECT_EQ(push_of(IdAt(102))->bytes, 50000);  // one of the two wanted sectors' 100 KB
  ASSERT_NE(push_of(IdAt(104)), nullptr);  // not held: the wanted sectors
  EXPECT_EQ(push_of(IdAt(104))->sectors, 0b00011000u);
  EXPECT_FALSE(push_of(IdAt(104))->adds);
  EXPECT_TRUE(plan.drops.empty());
  // A client that now wants the whole sphere gets it again for a sphere held in part.
  for (auto& c : road) c.wanted_sectors = 0;
  const StreamPlan all = PlanStream(s, road);
  bool repushed = false;
  for (const PlannedPush& p : all.pushes) repushed |= p.id == IdAt(100) && p.sectors == 0;
  EXPECT_TRUE(repushed);
}

TEST(StreamPlanner, ThinningSendsOneSpherePerSpacingAndKeepsWhatIsHeld) {
  // The road has a sphere every 2 m; with 5 m of spacing every third one is sent (6 m apart), in
  // order of need, and the plan is stable: the spheres held are taken first, the rest thinned
  // around them, and a held sphere within the spacing of another held one is kept (its bytes are
  // paid; the client may be registered on it).
  StreamClientState s;
  s.velocity = Eigen::Vector3d(20, 0, 0);
  s.radius = 10;
  s.sphere_spacing = 5;
  const StreamPlan plan = PlanStream(s, Road());
  ASSERT_FALSE(plan.pushes.empty());
  std::vector<double> xs;
  for (const PlannedPush& p : plan.pushes) xs.push_back(2.0 * (p.id - 1) - 40);
  std::sort(xs.begin(), xs.end());
  for (size_t i = 1; i < xs.size(); ++i) EXPECT_GE(xs[i] - xs[i - 1], 5.0) << xs[i];
  EXPECT_LE(xs.size(), size_t((70 - (-10)) / 6 + 1));
  EXPECT_GE(xs.size(), size_t((70 - (-10)) / 6));
  // Held: x = 0 and x = 2 (too close to each other) and x = 20.
  s.held[IdAt(0)] = {1, Lod::kSalient, 0};
  s.held[IdAt(2)] = {1, Lod::kSalient, 0};
  s.held[IdAt(20)] = {1, Lod::kSalient, 0};
  const StreamPlan again = PlanStream(s, Road());
  EXPECT_TRUE(again.drops.empty());
  for (const PlannedPush& p : again.pushes) {
    const double x = 2.0 * (p.id - 1) - 40;
    EXPECT_GE(std::abs(x - 0), 5.0) << x;
    EXPECT_GE(std::abs(x - 2), 5.0) << x;
    EXPECT_GE(std::abs(x - 20), 5.0) << x;
  }
  s.sphere_spacing = 0;  // every sphere again
  EXPECT_TRUE(PlanStream(s, Road()).drops.empty());
}

TEST(StreamPlanner, ALateLinkIsThinnedStepByStepAndAFastOneNever) {
  // 20 m/s along the road (a sphere every 2 m, 100 KB each), 10 m radius, 3 s horizon: ~40
  // spheres due within 3 s, 4 MB, ~1.33 MB/s.
  StreamClientState s;
  s.velocity = Eigen::Vector3d(20, 0, 0);
  s.radius = 10;
  s.max_sphere_spacing = 5;
  const std::vector<StreamCandidate> road = Road();
  const size_t all = PlanStream(s, road).pushes.size();
  ASSERT_GE(all, 35u);
  // The link unknown, or fast (10 MB/s): the client's spacing, every sphere.
  int level = 0;
  double spacing = -1;
  EXPECT_EQ(PlanStreamOnLink(s, road, LinkEstimate{}, &level, &spacing).pushes.size(), all);
  EXPECT_EQ(level, 0);
  EXPECT_EQ(spacing, 0);
  EXPECT_EQ(PlanStreamOnLink(s, road, LinkEstimate{10e6, 0}, &level, &spacing).pushes.size(), all);
  EXPECT_EQ(level, 0);
  // A late link (400 KB/s): thinned to 2.5 m, then 5 m (the most allowed), never further.
  const LinkEstimate slow{400e3, 0};
  EXPECT_GT(LatePushes(PlanStream(s, road), slow, 0), 0);
  const StreamPlan thin = PlanStreamOnLink(s, road, slow, &level, &spacing);
  EXPECT_EQ(level, 2);
  EXPECT_EQ(spacing, 5);
  EXPECT_LT(thin.pushes.size(), all / 2);
  std::vector<double> xs;
  for (const PlannedPush& p : thin.pushes) xs.push_back(2.0 * (p.id - 1) - 40);
  std::sort(xs.begin(), xs.end());
  for (size_t i = 1; i < xs.size(); ++i) EXPECT_GE(xs[i] - xs[i - 1], 5.0);
  // Once the link keeps up again (the thinned spheres held, a fast link), one step down per plan.
  for (const PlannedPush& p : thin.pushes) s.held[p.id] = {1, Lod::kSalient, 0};
  PlanStreamOnLink(s, road, LinkEstimate{10e6, 0}, &level, &spacing);
  EXPECT_EQ(level, 1);
  EXPECT_EQ(spacing, 2.5);
  const StreamPlan back = PlanStreamOnLink(s, road, LinkEstimate{10e6, 0}, &level, &spacing);
  EXPECT_EQ(level, 0);
  EXPECT_TRUE(back.drops.empty());  // what was held stays held
  // Without max_sphere_spacing the plan is never thinned.
  s.max_sphere_spacing = 0;
  s.held.clear();
  level = 2;
  EXPECT_EQ(PlanStreamOnLink(s, road, slow, &level, &spacing).pushes.size(), all);
  EXPECT_EQ(level, 0);
  // Lateness: 100 KB at 1 MB/s arrives 0.1 s after what is queued before it.
  StreamPlan one;
  one.pushes.push_back(PlannedPush{});
  one.pushes.back().bytes = 100000;
  one.pushes.back().closest_s = 0.3;
  EXPECT_EQ(LatePushes(one, LinkEstimate{1e6, 150000}, 0), 0);  // at 0.25 s
  EXPECT_EQ(LatePushes(one, LinkEstimate{1e6, 250000}, 0), 1);  // 0.35 s
  EXPECT_EQ(LatePushes(one, LinkEstimate{1e6, 250000}, 0.1), 0);
  EXPECT_EQ(LatePushes(one, LinkEstimate{0, 1 << 30}, 0), 0);  // rate unknown: never late
}

TEST(LinkRate, IsTheRateWhileWritesWaitOverTheLastWindow) {
  LinkRate r(2.0, 1000);
  EXPECT_EQ(r.BytesPerSecond(0), 0);  // nothing written
  r.Written(0.0, 0.0001, 500);
  EXPECT_EQ(r.BytesPerSecond(0.1), 0);  // under min_bytes
  // Writes that wait on a 1 MB/s link: 10 KB in 10 ms each.
  for (int i = 0; i < 10; ++i) r.Written(0.1 + 0.01 * i, 0.11 + 0.01 * i, 10000);
  EXPECT_NEAR(r.BytesPerSecond(0.2), 100500 / 0.1001, 1);
  // Writes taken at once add bytes and almost no time: a link with room reads fast.
  r.Written(0.3, 0.300001, 1000000);
  EXPECT_GT(r.BytesPerSecond(0.3), 5e6);
  // After the window, only what is recent counts.
  r.Written(3.0, 3.1, 50000);
  EXPECT_NEAR(r.BytesPerSecond(3.1), 500000, 1);
  EXPECT_EQ(r.BytesPerSecond(10), 0);
}

TEST(StreamPlanner, AMissingSectorIsSentOnlyOnceTheClientIsDueAtTheSphere) {
  // Driving at 10 m/s along the road: a held sphere 5 m ahead (closest approach in 0.5 s) lacking
  // a sector the view wants is pushed again with it; one 25 m ahead (2.5 s) is not yet (the view
  // may turn back before the client gets there), and is kept.
  StreamClientState s;
  s.velocity = Eigen::Vector3d(10, 0, 0);
  s.radius = 10;
  std::vector<StreamCandidate> road = Road();
  for (auto& c : road) c.wanted_sectors = 0b00011000;
  s.held[IdAt(4)] = {1, Lod::kSalient, 0b00001000};
  s.held[IdAt(24)] = {1, Lod::kSalient, 0b00001000};
  const StreamPlan plan = PlanStream(s, road);
  bool near_pushed = false, far_pushed = false;
  for (const PlannedPush& p : plan.pushes) {
    near_pushed |= p.id == IdAt(4);
    far_pushed |= p.id == IdAt(24);
  }
  EXPECT_TRUE(near_pushed);
  EXPECT_FALSE(far_pushed);
  EXPECT_TRUE(plan.drops.empty());
  PlannerOptions eager;
  eager.sector_lead_s = 10;
  far_pushed = false;
  for (const PlannedPush& p : PlanStream(s, road, eager).pushes) far_pushed |= p.id == IdAt(24);
  EXPECT_TRUE(far_pushed);
  // With the narrower cone of needed_sectors holding only the sector held, the sphere 5 m ahead
  // is not pushed again (the view's margin over a sector boundary); once the needed cone takes
  // the other sector too, it is, with every wanted sector it lacks.
  for (auto& c : road) c.needed_sectors = 0b00001000;
  bool again = false;
  for (const PlannedPush& p : PlanStream(s, road).pushes) again |= p.id == IdAt(4);
  EXPECT_FALSE(again);
  for (auto& c : road) c.wanted_sectors = 0b00111000, c.needed_sectors = 0b00011000;
  uint32_t sent = 0;
  for (const PlannedPush& p : PlanStream(s, road).pushes) {
    if (p.id == IdAt(4)) sent = p.sectors;
  }
  EXPECT_EQ(sent, 0b00110000u);
}

TEST(StreamPlanner, NearestSelectionSendsOnlyTheSpheresTheLocaliserWillUse) {
  // The road has a sphere every 2 m on y = 0, the street beside it one every 2 m on y = 8 (within
  // the 10 m radius). Driving along the road at 10 m/s for 3 s, the three nearest spheres of any
  // point of the path are on the road, from x = -2 (now) to x = 32 (past the path's end at 30):
  // only those are pushed, each due when the path enters its disc, and a held sphere of the
  // street beside is dropped.
  std::vector<StreamCandidate> c = Road();
  std::vector<StreamCandidate> beside = Road();
  for (auto& b : beside) {
    b.header.id += 1000;
    b.header.pose.translation.y() = 8;
  }
  c.insert(c.end(), beside.begin(), beside.end());
  StreamClientState s;
  s.velocity = Eigen::Vector3d(10, 0, 0);
  s.radius = 10;
  s.nearest_spheres = 3;
  s.held[IdAt(10) + 1000] = {1, Lod::kSalient, 0};
  const StreamPlan plan = PlanStream(s, c);
  std::vector<double> xs;
  for (const PlannedPush& p : plan.pushes) {
    ASSERT_LT(p.id, 1000) << "a sphere of the street beside was pushed";
    const double x = 2.0 * (p.id - 1) - 40;
    xs.push_back(x);
    if (x == 20) {
      EXPECT_NEAR(p.need_s, 1.0, 0.05);  // due when the path enters its disc (x = 10)
    }
    if (x == 0) {
      EXPECT_EQ(p.need_s, 0);
    }
  }
  std::sort(xs.begin(), xs.end());
  ASSERT_FALSE(xs.empty());
  EXPECT_EQ(xs.front(), -2);
  EXPECT_EQ(xs.back(), 32);
  EXPECT_EQ(xs.size(), size_t((32 - (-2)) / 2 + 1));
  for (size_t i = 1; i < plan.pushes.size(); ++i) EXPECT_LE(plan.pushes[i - 1].need_s, plan.pushes[i].need_s);
  EXPECT_EQ(plan.drops, std::vector<SphereId>{IdAt(10) + 1000});
  // Standing still: the three nearest only.
  s.velocity = Eigen::Vector3d::Zero();
  s.held.clear();
  EXPECT_EQ(PlanStream(s, c).pushes.size(), 3u);
  // 0: every sphere within the radius, both streets.
  s.nearest_spheres = 0;
  EXPECT_EQ(PlanStream(s, c).pushes.size(), size_t(11 + 7));  // x in [-10, 10] on the road, [-6, 6] beside
}

}  // namespace
}  // namespace spheremap::server
