// PlaceScorer and its helpers on hand-made rankings with known answers.

#include "localizer/places/place_scoring.h"

#include <cmath>

#include "matchers.h"

namespace spheremap::localizer::places {
namespace {

PlaceCandidate At(SphereId id, double x, bool by_signature = false) {
  PlaceCandidate c;
  c.sphere = id;
  c.position = Eigen::Vector3f(static_cast<float>(x), 0, 0);
  c.by_signature = by_signature;
  return c;
}

TEST(PlaceScoring, FirstRightRankIsTheFirstCandidateWithinPlaceM) {
  const std::vector<PlaceCandidate> ranked = {At(1, 100), At(2, 30), At(3, 4), At(4, 1)};
  EXPECT_EQ(FirstRightRank(ranked, Eigen::Vector3d::Zero(), 5.0), 2);
  EXPECT_EQ(FirstRightRank(ranked, Eigen::Vector3d::Zero(), 2.0), 3);
  EXPECT_EQ(FirstRightRank(ranked, Eigen::Vector3d(1000, 0, 0), 5.0), -1);
  EXPECT_EQ(FirstRightRank({}, Eigen::Vector3d::Zero(), 5.0), -1);
}

TEST(PlaceScoring, FiguresCountRanksRecallAndMedians) {
  PlaceScoringOptions o;
  o.recall_ranks = {1, 3};
  PlaceScorer s(o);
  const Eigen::Vector3d truth = Eigen::Vector3d::Zero();
  EXPECT_EQ(s.AddRanking({At(7, 1, true), At(8, 50)}, truth, 7, 10), 0);   // right first, the nearest sphere
  EXPECT_EQ(s.AddRanking({At(8, 50), At(9, 60), At(7, 2)}, truth, 7, 20), 2);  // right third
  EXPECT_EQ(s.AddRanking({At(8, 50)}, truth, 7, 30), -1);                   // none right
  EXPECT_EQ(s.AddRanking({}, truth, 7, 40), -1);                            // nothing ranked
  const PlaceFigures f = s.figures();
  EXPECT_EQ(f.queries, 4);
  EXPECT_DOUBLE_EQ(f.top1, 0.25);
  EXPECT_DOUBLE_EQ(f.top5, 0.5);
  EXPECT_DOUBLE_EQ(f.top1_nearest_sphere, 0.25);
  EXPECT_DOUBLE_EQ(f.ranked_by_signatures, 0.25);
  ASSERT_EQ(f.recall_at.size(), 2u);
  EXPECT_EQ(f.recall_at[0], std::make_pair(1, 0.25));
  EXPECT_EQ(f.recall_at[1], std::make_pair(3, 0.5));
  // First right ranks 1, 3, and 4 (deepest + 1) twice: median of {1, 3, 4, 4} as sorted()[2].
  EXPECT_DOUBLE_EQ(f.first_right_rank_median, 4);
  // Best candidates 1, 50, 50 m away (the empty ranking has none).
  EXPECT_DOUBLE_EQ(f.best_candidate_error_m_median, 50);
  EXPECT_DOUBLE_EQ(f.place_ms_median, 30);
}

TEST(PlaceScoring, RelocalisationsSucceedWithinTheBoundsAndWhenReported) {
  PlaceScorer s;  // 0.5 m, 2 deg
  const SE3d truth(Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitY())), Eigen::Vector3d(10, 0, 5));
  MapRelocaliseResult good;
  good.ok = true;
  good.best = 0;
  good.T_world_camera = truth * SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0.1, 0, 0));
  MapRelocaliseResult far = good;
  far.T_world_camera = truth * SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(3, 0, 0));
  MapRelocaliseResult refused = good;
  refused.ok = false;  // right pose, but not reported: no success
  EXPECT_NEAR(s.AddRelocalisation(good, truth, 100, 10).translation_m, 0.1, 1e-9);
  EXPECT_NEAR(s.AddRelocalisation(far, truth, 200, 20).translation_m, 3.0, 1e-9);
  s.AddRelocalisation(refused, truth, 300, 30);
  s.AddRanking({}, Eigen::Vector3d::Zero(), 1, 1);
  s.AddRanking({}, Eigen::Vector3d::Zero(), 1, 1);
  s.AddRanking({}, Eigen::Vector3d::Zero(), 1, 1);
  s.AddRanking({}, Eigen::Vector3d::Zero(), 1, 1);
  const PlaceFigures f = s.figures();
  EXPECT_EQ(f.relocalisations, 3);
  EXPECT_DOUBLE_EQ(f.reloc_success, 0.25);      // 1 of the 4 queries
  EXPECT_DOUBLE_EQ(f.reloc_reported_ok, 0.5);
  EXPECT_EQ(f.reloc_wrong_count, 1);              // `far`: reported, 3 m off
  EXPECT_DOUBLE_EQ(f.reloc_wrong, 0.25);
  EXPECT_DOUBLE_EQ(f.reloc_ms_median, 200);
  EXPECT_DOUBLE_EQ(f.reloc_ms_median_preranked, 20);
  EXPECT_NEAR(f.reloc_position_error_m_median, 3.0, 1e-9);  // of the reported: {0.1, 3}
}

TEST(PlaceScoring, TheOracleCandidateLooksWhereTheCameraLooks) {
  const SE3d T_world_sphere(Eigen::Quaterniond(Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitY())), Eigen::Vector3d(4, 0, 2));
  const SE3d T_world_camera(Eigen::Quaterniond(Eigen::AngleAxisd(1.25, Eigen::Vector3d::UnitY())), Eigen::Vector3d(5, 0.7, 3));
  const PlaceCandidate c = OracleCandidate(12, T_world_sphere, T_world_camera);
  EXPECT_EQ(c.sphere, 12);
  EXPECT_NEAR(c.yaw, 0.75, 1e-6);  // the camera's yaw in the sphere's frame (about y)
  EXPECT_EQ(c.position, Eigen::Vector3f(4, 0, 2));
  EXPECT_EQ(Median({}), 0);
  EXPECT_EQ(Median({3, 1, 2}), 2);
}

}  // namespace
}  // namespace spheremap::localizer::places
