#include "localizer/synth/ins.h"

#include <cmath>

#include "core/se3.h"
#include "matchers.h"

namespace spheremap::localizer::synth {
namespace {

using ::spheremap::testing::StatusIs;

// A drive along x at 10 m/s, 10 Hz, turning slowly.
std::vector<TimedPose> Drive(double seconds) {
  std::vector<TimedPose> out;
  for (int i = 0; i < int(seconds * 10); ++i) {
    TimedPose p;
    p.stamp = 100 + 0.1 * i;
    p.pose.translation = Eigen::Vector3d(1.0 * i, 0, 2.2);
    p.pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.001 * i, Eigen::Vector3d::UnitZ()));
    out.push_back(p);
  }
  return out;
}

// Per sample: the attitude error (map frame, radians) and the position error.
struct Errors {
  std::vector<Eigen::Vector3d> rot, pos;
};
Errors ErrorsOf(const std::vector<TimedPose>& truth, const std::vector<TimedPose>& ins) {
  Errors e;
  for (size_t i = 0; i < truth.size(); ++i) {
    e.rot.push_back(SE3d::LogSO3(ins[i].pose.rotation * truth[i].pose.rotation.inverse()));
    e.pos.push_back(ins[i].pose.translation - truth[i].pose.translation);
  }
  return e;
}

TEST(SimulateIns, IsDeterministicForASeedAndKeepsTheStamps) {
  const auto truth = Drive(60);
  ASSERT_OK_AND_ASSIGN(auto a, SimulateIns(truth));
  ASSERT_OK_AND_ASSIGN(auto b, SimulateIns(truth));
  InsOptions other;
  other.seed = 8;
  ASSERT_OK_AND_ASSIGN(auto c, SimulateIns(truth, other));
  ASSERT_EQ(a.size(), truth.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].stamp, truth[i].stamp);
    EXPECT_TRUE(a[i].pose.translation == b[i].pose.translation);
  }
  EXPECT_FALSE(a[10].pose.translation == c[10].pose.translation);
}

TEST(SimulateIns, ErrorsHaveTheStatedRmsAndDriftSlowly) {
  const InsOptions o;
  // Over 20 runs of 20 min: the mean square error per axis is the model's RMS squared (the bias
  // is one draw per run, hence several runs).
  const auto truth = Drive(1200);
  double tilt2 = 0, head2 = 0, hor2 = 0, ver2 = 0, step2 = 0;
  size_t n = 0, steps = 0;
  for (uint32_t seed = 1; seed <= 20; ++seed) {
    InsOptions s = o;
    s.seed = seed;
    ASSERT_OK_AND_ASSIGN(auto ins, SimulateIns(truth, s));
    const Errors e = ErrorsOf(truth, ins);
    for (size_t i = 0; i < e.rot.size(); ++i, ++n) {
      tilt2 += 0.5 * (e.rot[i].x() * e.rot[i].x() + e.rot[i].y() * e.rot[i].y());
      head2 += e.rot[i].z() * e.rot[i].z();
      hor2 += 0.5 * e.pos[i].head<2>().squaredNorm();
      ver2 += e.pos[i].z() * e.pos[i].z();
      if (i > 0) {
        step2 += 0.5 * (e.pos[i] - e.pos[i - 1]).head<2>().squaredNorm();
        ++steps;
      }
    }
  }
  const double tilt = std::sqrt(tilt2 / n), head = std::sqrt(head2 / n);
  const double hor = std::sqrt(hor2 / n), ver = std::sqrt(ver2 / n), step = std::sqrt(step2 / steps);
  std::printf("INS errors: tilt %.4f deg (model %.4f), heading %.4f deg (%.4f), horizontal %.3f m (%.3f), vertical "
              "%.3f m (%.3f), horizontal step %.3f m\n",
              tilt * 180 / M_PI, o.tilt.Rms() * 180 / M_PI, head * 180 / M_PI, o.heading.Rms() * 180 / M_PI, hor,
              o.horizontal.Rms(), ver, o.vertical.Rms(), step);
  EXPECT_NEAR(tilt, o.tilt.Rms(), 0.2 * o.tilt.Rms());
  EXPECT_NEAR(head, o.heading.Rms(), 0.2 * o.heading.Rms());
  EXPECT_NEAR(hor, o.horizontal.Rms(), 0.2 * o.horizontal.Rms());
  EXPECT_NEAR(ver, o.vertical.Rms(), 0.2 * o.vertical.Rms());
  // From one sample to the next only the white noise and a little of the drift change:
  // sqrt(2) x 0.2 m = 0.28 m (and 0.8 m x sqrt(2 x 0.1 s / 60 s) = 0.05 m of the drift).
  EXPECT_NEAR(step, std::sqrt(2.0) * o.horizontal.white_sigma, 0.05);
  EXPECT_LT(step, 0.5 * hor);
}

TEST(SimulateIns, RefusesBadModelsAndStamps) {
  InsOptions bad;
  bad.tilt.markov_tau_s = 0;
  EXPECT_THAT(SimulateIns(Drive(1), bad), StatusIs(absl::StatusCode::kInvalidArgument, "correlation time"));
  bad = InsOptions();
  bad.vertical.white_sigma = -1;
  EXPECT_THAT(SimulateIns(Drive(1), bad), StatusIs(absl::StatusCode::kInvalidArgument, "vertical"));
  auto t = Drive(1);
  t[3].stamp = t[2].stamp;
  EXPECT_THAT(SimulateIns(t), StatusIs(absl::StatusCode::kInvalidArgument, "increase"));
  ASSERT_OK_AND_ASSIGN(auto none, SimulateIns({}));
  EXPECT_TRUE(none.empty());
}

}  // namespace
}  // namespace spheremap::localizer::synth
