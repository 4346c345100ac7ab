// Stereo VO on real images: ../shared/data/kitti_odom00_stereo11 (11 rectified pairs of KITTI
// odometry sequence 00, 1241x376). Its README doubts that the shipped poses belong to these
// frames: two independent checks measured the car accelerating from 0.665 m to 0.808 m per frame
// (PnP-RANSAC on SGBM depth) while the poses say a constant 0.86 m. The VO is checked against
// those self-consistent figures, and against the poses only with the README's loose tolerance.
// Skipped without ../shared/data.

#include <cmath>

#include "core/image_io.h"
#include "core/image.h"
#include "localizer/run_io.h"
#include "localizer/vo/stereo_sequence.h"
#include "localizer/vo/stereo_vo.h"
#include "matchers.h"

namespace spheremap::localizer {
namespace {

TEST(KittiStereo, VoReproducesTheAcceleratingForwardMotionOfTheRealPairs) {
  SKIP_WITHOUT_SHARED_DATA(dir, "kitti_odom00_stereo11");
  ASSERT_OK_AND_ASSIGN(StereoSequence seq, OpenStereoSequence(dir));
  ASSERT_EQ(seq.left.size(), 11u);
  ASSERT_EQ(seq.ground_truth.size(), 11u);
  EXPECT_NEAR(seq.camera.baseline, 0.5372, 1e-3);
  std::vector<ImageU8> left, right;
  for (size_t i = 0; i < seq.left.size(); ++i) {
    ASSERT_OK_AND_ASSIGN(ImageU8 l, LoadRgb(seq.left[i]));
    ASSERT_OK_AND_ASSIGN(ImageU8 r, LoadRgb(seq.right[i]));
    left.push_back(ToGrey(l));
    right.push_back(ToGrey(r));
  }
  seq.camera.width = left[0].width;
  seq.camera.height = left[0].height;
  StereoVo vo(seq.camera);
  std::vector<SE3d> poses;
  for (size_t i = 0; i < left.size(); ++i) {
    ASSERT_OK_AND_ASSIGN(StereoVoStep st, vo.Track(left[i], right[i]));
    EXPECT_TRUE(st.ok) << "pair " << i;
    if (i > 0) EXPECT_GT(st.inliers, 50) << "pair " << i;
    poses.push_back(st.T_world_cur);
  }
  std::vector<double> steps;
  for (size_t i = 1; i < poses.size(); ++i) {
    const SE3d d = poses[i - 1].inverse() * poses[i];
    steps.push_back(d.translation().norm());
    // Straight ahead: forward (+z) motion, little sideways or vertical, little rotation.
    EXPECT_GT(d.translation().z(), 0.95 * d.translation().norm()) << "pair " << i;
    EXPECT_LT(SE3d::LogSO3(d.unit_quaternion()).norm() * 180 / M_PI, 1.0) << "pair " << i;
  }
  std::printf("per-pair motion (m):");
  for (double s : steps) std::printf(" %.3f", s);
  std::printf("\n");
  // The independent PnP check: 0.665 m for 0 -> 1, 0.808 m for 9 -> 10, rising steadily.
  EXPECT_NEAR(steps.front(), 0.665, 0.04);
  EXPECT_NEAR(steps.back(), 0.808, 0.04);
  for (size_t i = 1; i < steps.size(); ++i) EXPECT_GT(steps[i], steps[i - 1] - 0.01) << "pair " << i;
  // The shipped poses: the same direction, the length within the README's 25%.
  const Eigen::Vector3d est = poses.back().translation() - poses.front().translation();
  const Eigen::Vector3d gt_step = (SE3d::FromPose(seq.ground_truth.front().pose).inverse() *
                                   SE3d::FromPose(seq.ground_truth.back().pose))
                                      .translation();
  EXPECT_NEAR(est.norm() / gt_step.norm(), 1.0, 0.25);
  EXPECT_LT(std::acos(std::clamp(est.normalized().dot(gt_step.normalized()), -1.0, 1.0)) * 180 / M_PI, 5.0);
}

TEST(KittiStereo, MissingOrBrokenSequencesAreErrors) {
  EXPECT_THAT(OpenStereoSequence("/nonexistent/kitti").status(), testing::StatusIs(absl::StatusCode::kNotFound, "no such"));
}

}  // namespace
}  // namespace spheremap::localizer
