#include "localizer/mapping/rig_stitch.h"

#include <gtest/gtest.h>

#include <fstream>

#include "core/image_io.h"
#include "localizer/run_io.h"
#include "localizer/synth/world.h"
#include "matchers.h"

namespace spheremap::localizer {
namespace {

// Four 90-degree cameras looking forward, right, back and left, 10 cm off the rig centre.
std::vector<RigCamera> Rig() {
  std::vector<RigCamera> rig;
  const char* names[] = {"front", "right", "back", "left"};
  for (int k = 0; k < 4; ++k) {
    RigCamera c;
    c.name = names[k];
    c.camera = CameraModel::Pinhole(256, 256, 128, 128, 127.5, 127.5);
    const Eigen::Quaterniond q(Eigen::AngleAxisd(k * M_PI / 2, Eigen::Vector3d::UnitY()));  // y down: +yaw turns right
    c.T_rig_camera = SE3d(q, q * Eigen::Vector3d(0, 0, 0.1));
    rig.push_back(c);
  }
  return rig;
}

struct RigFrame {
  std::vector<synth::Rendered> images;
  std::vector<RigView> views;
};

RigFrame Render(const synth::World& world, const std::vector<RigCamera>& rig, const Pose& T_world_rig) {
  RigFrame f;
  synth::RenderOptions ro;
  for (const RigCamera& c : rig) {
    f.images.push_back(world.Render((SE3d::FromPose(T_world_rig) * c.T_rig_camera).ToPose(), c.camera, ro));
  }
  for (const auto& im : f.images) f.views.push_back({&im.rgb, &im.depth});
  return f;
}

TEST(RigStitch, AKnownPointLandsAtItsSpherePixel) {
  auto world = synth::World::Generate({});
  const auto rig = Rig();
  const Pose T_world_rig = world->VehiclePose(30, 3, 2.2);
  RigFrame f = Render(*world, rig, T_world_rig);
  const CameraModel sphere = CameraModel::Equirectangular(1024, 512);
  ASSERT_OK_AND_ASSIGN(Stitched s, StitchRig(rig, f.views, sphere));
  EXPECT_GT(s.coverage, 0.3);  // four 90x90-degree views: the horizon band +-45 deg, less the sky
  int checked = 0;
  for (int k = 0; k < 4; ++k) {
    for (auto [x, y] : {std::pair{40, 200}, std::pair{128, 128}, std::pair{220, 60}}) {
      const float d = f.images[k].depth.at(x, y);
      if (!(d > 0)) continue;
      const Eigen::Vector3d P = rig[k].T_rig_camera * rig[k].camera.Unproject(x, y, d);
      double u, v;
      ASSERT_TRUE(sphere.Project(P, &u, &v));
      const int pu = static_cast<int>(std::lround(u)), pv = static_cast<int>(std::lround(v));
      EXPECT_NEAR(s.depth.at(pu, pv), P.norm(), 0.03 * P.norm()) << k << " " << x << "," << y;
      ++checked;
    }
  }
  EXPECT_GE(checked, 8);
}

TEST(RigStitch, MatchesTheSphereRenderedAtTheRigCentre) {
  auto world = synth::World::Generate({});
  const auto rig = Rig();
  const Pose T_world_rig = world->VehiclePose(30, 3, 2.2);
  RigFrame f = Render(*world, rig, T_world_rig);
  const CameraModel sphere = CameraModel::Equirectangular(512, 256);
  ASSERT_OK_AND_ASSIGN(Stitched s, StitchRig(rig, f.views, sphere));
  synth::RenderOptions ro;
  const synth::Rendered truth = world->Render(T_world_rig, sphere, ro);
  double err = 0, range_err = 0;
  int n = 0;
  for (size_t i = 0; i < s.depth.data.size(); ++i) {
    if (!(s.depth.data[i] > 0) || !(truth.depth.data[i] > 0)) continue;
    for (int c = 0; c < 3; ++c) err += std::abs(int(s.rgb.data[i * 3 + c]) - int(truth.rgb.data[i * 3 + c]));
    range_err += std::abs(s.depth.data[i] - truth.depth.data[i]) / truth.depth.data[i];
    ++n;
  }
  ASSERT_GT(n, 40000);
  EXPECT_LT(err / (3 * n), 12.0);
  EXPECT_LT(range_err / n, 0.02);
}

TEST(RigStitch, BadInputsAndARigRunOnDisk) {
  const auto rig = Rig();
  ImageU8 small(10, 10, 3);
  ImageF small_depth(10, 10, 1);
  std::vector<RigView> views(4, RigView{&small, &small_depth});
  EXPECT_EQ(StitchRig(rig, views, CameraModel::Equirectangular(64, 32)).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(StitchRig(rig, {}, CameraModel::Equirectangular(64, 32)).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(StitchRig(rig, views, rig[0].camera).status().code(), absl::StatusCode::kInvalidArgument);

  // Two frames of the rig written in the documented layout, stitched into an equirectangular run.
  testing::TempDir tmp;
  auto world = synth::World::Generate({});
  std::ofstream rigtxt(tmp.path() / "rig.txt");
  rigtxt << "# a test rig\nsphere 256 128\n";
  for (const RigCamera& c : rig) {
    const auto q = c.T_rig_camera.unit_quaternion();
    const auto t = c.T_rig_camera.translation();
    rigtxt << "camera " << c.name << " 128 128 127.5 127.5 256 256 1000 " << t.x() << " " << t.y() << " " << t.z() << " "
           << q.x() << " " << q.y() << " " << q.z() << " " << q.w() << "\n";
  }
  rigtxt.close();
  std::vector<TimedPose> gt;
  for (int i = 0; i < 2; ++i) {
    const Pose T = world->VehiclePose(30 + 2 * i, 3, 2.2);
    gt.push_back({0.5 * i, T});
    RigFrame f = Render(*world, rig, T);
    for (size_t k = 0; k < rig.size(); ++k) {
      const auto dir = tmp.path() / rig[k].name;
      std::filesystem::create_directories(dir);
      const std::string name = std::to_string(i) + ".png";
      ASSERT_TRUE(SaveRgbPng(dir / ("c" + name), f.images[k].rgb).ok());
      ASSERT_TRUE(SaveDepthPng(dir / ("d" + name), f.images[k].depth, 1000).ok());
      std::ofstream(dir / "rgb.txt", std::ios::app) << 0.5 * i << " c" << name << "\n";
      std::ofstream(dir / "depth.txt", std::ios::app) << 0.5 * i << " d" << name << "\n";
    }
  }
  ASSERT_TRUE(WriteTumTrajectory(tmp.path() / "groundtruth.txt", gt).ok());
  ASSERT_OK_AND_ASSIGN(int written, StitchRigRun(tmp.path(), tmp.path() / "stitched"));
  EXPECT_EQ(written, 2);
  ASSERT_OK_AND_ASSIGN(localizer::Run run, OpenRun(tmp.path() / "stitched"));
  EXPECT_EQ(run.frames.size(), 2u);
  EXPECT_TRUE(run.has_ground_truth);
  EXPECT_EQ(run.intrinsics.camera.kind, CameraKind::kEquirectangular);
  // A malformed rig file says where.
  std::ofstream(tmp.path() / "rig.txt") << "sphere 256 128\ncamera front 128 128\n";
  EXPECT_THAT(StitchRigRun(tmp.path(), tmp.path() / "x").status(), testing::StatusIs(absl::StatusCode::kInvalidArgument, "rig.txt:2"));
}

}  // namespace
}  // namespace spheremap::localizer
