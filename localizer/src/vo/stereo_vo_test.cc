#include "localizer/vo/stereo_vo.h"

#include <gtest/gtest.h>

#include "core/image.h"
#include "localizer/run_io.h"
#include "localizer/synth/world.h"
#include "matchers.h"

namespace spheremap::localizer {
namespace {

const CameraModel kCam = CameraModel::Pinhole(640, 480, 500, 500, 319.5, 239.5);
constexpr double kBaseline = 0.5;

StereoCamera Stereo() { return {500, 500, 319.5, 239.5, kBaseline, 640, 480}; }

struct Pair {
  ImageU8 left, right;
  ImageF depth;
};

Pair RenderPair(const synth::World& world, const Pose& T_world_left) {
  synth::RenderOptions ro;
  const SE3d left = SE3d::FromPose(T_world_left);
  const SE3d right = left * SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(kBaseline, 0, 0));
  auto l = world.Render(left.ToPose(), kCam, ro);
  auto r = world.Render(right.ToPose(), kCam, ro);
  return {ToGrey(l.rgb), ToGrey(r.rgb), l.depth};
}

TEST(StereoVo, BucketingKeepsTheWindowCountSteadyUnderABrightnessRamp) {
  auto world = synth::World::Generate({});
  const Pair p = RenderPair(*world, world->VehiclePose(30, 2, 1.5));
  BucketingOptions o;
  std::vector<int> adaptive, fixed;
  auto count = [&](const ImageU8& img, std::vector<int>* th, bool adapt) {
    if (!adapt) th->assign(o.cols * o.rows, o.initial_threshold);
    return DetectBucketed(img, o, th).size();
  };
  const size_t bright = count(p.left, &adaptive, true);
  size_t adaptive_dark = 0, fixed_dark = 0;
  for (int step = 1; step <= 10; ++step) {  // the image fades to 30% contrast over 10 frames
    const double gain = 1.0 - 0.07 * step;
    ImageU8 dim = p.left;
    for (auto& v : dim.data) v = static_cast<uint8_t>(std::lround(v * gain));
    adaptive_dark = count(dim, &adaptive, true);
    fixed_dark = count(dim, &fixed, false);
  }
  EXPECT_GT(bright, 0.5 * o.cols * o.rows * o.per_window);
  EXPECT_GT(adaptive_dark, 0.7 * bright) << "adaptive thresholds keep the count; fixed: " << fixed_dark;
  EXPECT_LT(fixed_dark, 0.5 * bright) << "a fixed threshold loses the features; adaptive: " << adaptive_dark;
  for (int th : adaptive) {
    EXPECT_GE(th, o.min_threshold);
    EXPECT_LE(th, o.max_threshold);
  }
}

TEST(StereoVo, TriangulatedDepthMatchesTheRenderedDepth) {
  auto world = synth::World::Generate({});
  const Pair p = RenderPair(*world, world->VehiclePose(30, 2, 1.5));
  std::vector<int> th;
  const auto corners = DetectBucketed(p.left, BucketingOptions(), &th);
  std::vector<double> rel;
  for (const auto& c : corners) {
    const StereoMatch m = MatchAndTriangulate(p.left, p.right, Stereo(), c.x(), c.y(), StereoVoOptions());
    if (!m.ok) continue;
    const float z = p.depth.at(static_cast<int>(std::lround(c.x())), static_cast<int>(std::lround(c.y())));
    if (!(z > 0) || z > 30) continue;
    rel.push_back(std::abs(m.point.z() - z) / z);
  }
  ASSERT_GT(rel.size(), 50u);
  std::nth_element(rel.begin(), rel.begin() + rel.size() / 2, rel.end());
  EXPECT_LT(rel[rel.size() / 2], 0.02) << "median relative depth error";
}

// End-point drift (percent of the distance) over 50 m of a street with weaving and yaw swings.
double StreetDrift(const StereoVoOptions& options) {
  auto world = synth::World::Generate({});
  StereoVo vo(Stereo(), options);
  const double s0 = 20, step = 1.0;
  const int frames = 50;
  SE3d T_first;
  double path = 0, drift = -1;
  Eigen::Vector3d prev;
  int ok = 0;
  for (int i = 0; i < frames; ++i) {
    const double s = s0 + step * i;
    const Pose T = world->VehiclePose(s, 2 + 0.5 * std::sin(0.1 * i), 1.5, 0.05 * std::sin(0.15 * i));
    if (i == 0) T_first = SE3d::FromPose(T);
    if (i > 0) path += (T.translation - prev).norm();
    prev = T.translation;
    const Pair p = RenderPair(*world, T);
    auto st = vo.Track(p.left, p.right);
    EXPECT_TRUE(st.ok()) << st.status();
    if (!st.ok()) return 100;
    ok += st->ok;
    if (i == frames - 1) {
      const SE3d est = T_first * st->T_world_cur;
      drift = 100 * (est.translation() - T.translation).norm() / path;
      EXPECT_GT(st->inliers, 50);
      EXPECT_GT(st->features, 150);
      EXPECT_TRUE(st->covariance.allFinite());
      EXPECT_GT(st->covariance.diagonal().minCoeff(), 0);
    }
  }
  EXPECT_EQ(ok, frames);
  return drift;
}

TEST(StereoVo, DriftOnASyntheticStreetIsUnderOnePercentRefinedAndTwoWithHornAlone) {
  const double refined = StreetDrift({});
  StereoVoOptions horn_only;
  horn_only.refine_iterations = 0;
  const double horn = StreetDrift(horn_only);
  std::printf("drift: %.2f%% refined, %.2f%% Horn + RANSAC alone\n", refined, horn);
  EXPECT_LT(refined, 1.0);
  EXPECT_LT(horn, 2.0);
}

// The previous frame's motion checks the estimate (Bag et al. step 10): a camera driving at 1 m
// per frame whose next pair is the same as the last (a frozen camera, or a car ahead at our speed
// filling the view) reads as a sudden stop, which a vehicle cannot do in one frame: the frame is
// not tracked. Without the check it is taken as a stop.
TEST(StereoVo, AMotionThePreviousFrameCannotLeadToIsNotTracked) {
  auto world = synth::World::Generate({});
  std::vector<Pair> pairs;
  for (int i = 0; i < 4; ++i) pairs.push_back(RenderPair(*world, world->VehiclePose(20.0 + i, 2, 1.5)));
  pairs.push_back(pairs.back());  // frozen
  auto run = [&](const StereoVoOptions& options) {
    StereoVo vo(Stereo(), options);
    StereoVoStep last;
    for (size_t i = 0; i < pairs.size(); ++i) {
      auto st = vo.Track(pairs[i].left, pairs[i].right);
      EXPECT_TRUE(st.ok()) << st.status();
      if (!st.ok()) break;
      if (i > 0 && i + 1 < pairs.size()) {
        EXPECT_TRUE(st->ok) << "pair " << i;
        EXPECT_FALSE(st->prior_check) << "pair " << i;
        EXPECT_NEAR(st->T_prev_cur.translation().norm(), 1.0, 0.05) << "pair " << i;
      }
      last = *st;
    }
    return last;
  };
  const StereoVoStep checked = run({});
  EXPECT_TRUE(checked.prior_check);
  EXPECT_FALSE(checked.ok);
  StereoVoOptions unchecked;
  unchecked.max_motion_change_m = 1e3;
  const StereoVoStep stop = run(unchecked);
  EXPECT_FALSE(stop.prior_check);
  EXPECT_TRUE(stop.ok);
  EXPECT_LT(stop.T_prev_cur.translation().norm(), 0.05);
}

TEST(StereoVo, BadPairsAreErrors) {
  StereoVo vo(Stereo());
  ImageU8 small(10, 10, 1);
  EXPECT_EQ(vo.Track(small, small).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace spheremap::localizer
