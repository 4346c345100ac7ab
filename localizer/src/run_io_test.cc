#include "localizer/run_io.h"

#include <fstream>
#include <random>

#include "core/image_io.h"
#include "core/image.h"
#include "matchers.h"

namespace spheremap::localizer {
namespace {

using ::spheremap::testing::StatusIs;
using ::spheremap::testing::TempDir;

// ToGrey is OpenCV's RGB2GRAY: BT.601 weights in fixed point, within one grey level of
// (4899 R + 9617 G + 1868 B + 8192) >> 14 (OpenCV's vector path rounds its own way).
TEST(RunIo, ToGreyIsTheFixedPointFormula) {
  ImageU8 rgb(67, 31, 3);
  uint32_t state = 12345;
  for (auto& b : rgb.data) {
    state = state * 1664525u + 1013904223u;
    b = uint8_t(state >> 24);
  }
  const ImageU8 g = ToGrey(rgb);
  ASSERT_EQ(g.channels, 1);
  for (size_t i = 0; i < g.data.size(); ++i) {
    const uint8_t* p = &rgb.data[3 * i];
    ASSERT_NEAR(int(g.data[i]), (p[0] * 4899 + p[1] * 9617 + p[2] * 1868 + 8192) >> 14, 1) << i;
  }
}

TEST(Tum, TrajectoryRoundTrips) {
  TempDir dir;
  std::vector<TimedPose> poses;
  for (int i = 0; i < 5; ++i) {
    TimedPose p;
    p.stamp = 1.5 + i * 0.1;
    p.pose.translation = {i * 1.25, -2.0 * i, 0.125};
    p.pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.1 * i, Eigen::Vector3d(1, 2, 3).normalized()));
    poses.push_back(p);
  }
  ASSERT_OK(WriteTumTrajectory(dir.path() / "t.txt", poses));
  ASSERT_OK_AND_ASSIGN(auto back, ReadTumTrajectory(dir.path() / "t.txt"));
  ASSERT_EQ(back.size(), poses.size());
  for (size_t i = 0; i < poses.size(); ++i) {
    EXPECT_NEAR(back[i].stamp, poses[i].stamp, 1e-6);
    EXPECT_LT((back[i].pose.translation - poses[i].pose.translation).norm(), 1e-8);
    EXPECT_LT(back[i].pose.rotation.angularDistance(poses[i].pose.rotation), 1e-8);
  }
}

TEST(Tum, MalformedAndNanLinesAreErrorsWithLineNumbers) {
  TempDir dir;
  std::ofstream(dir.path() / "a.txt") << "# comment\n1 2 3\n";
  EXPECT_THAT(ReadTumTrajectory(dir.path() / "a.txt"), StatusIs(absl::StatusCode::kInvalidArgument, "a.txt:2"));
  std::ofstream(dir.path() / "b.txt") << "1 nan 0 0 0 0 0 1\n";
  EXPECT_THAT(ReadTumTrajectory(dir.path() / "b.txt"), StatusIs(absl::StatusCode::kInvalidArgument, "not finite"));
  std::ofstream(dir.path() / "c.txt") << "1 0 0 0 0 0 0 3\n";
  EXPECT_THAT(ReadTumTrajectory(dir.path() / "c.txt"), StatusIs(absl::StatusCode::kInvalidArgument, "unit"));
  EXPECT_THAT(ReadTumTrajectory(dir.path() / "none.txt"), StatusIs(absl::StatusCode::kNotFound, "cannot open"));
}

TEST(Intrinsics, BothFormsParse) {
  TempDir dir;
  std::ofstream(dir.path() / "p.txt") << "# fx fy cx cy w h scale\n525 525 319.5 239.5 640 480 5000\n";
  ASSERT_OK_AND_ASSIGN(RunIntrinsics p, ReadIntrinsics(dir.path() / "p.txt"));
  EXPECT_EQ(p.camera.kind, CameraKind::kPinhole);
  EXPECT_EQ(p.camera.cx, 319.5);
  EXPECT_EQ(p.depth_scale, 5000);
  std::ofstream(dir.path() / "e.txt") << "equirectangular 1024 512 1 # comment\n";
  ASSERT_OK_AND_ASSIGN(RunIntrinsics e, ReadIntrinsics(dir.path() / "e.txt"));
  EXPECT_EQ(e.camera.kind, CameraKind::kEquirectangular);
  EXPECT_EQ(e.camera.width, 1024);
  std::ofstream(dir.path() / "bad.txt") << "equirectangular 1024\n";
  EXPECT_THAT(ReadIntrinsics(dir.path() / "bad.txt"), StatusIs(absl::StatusCode::kInvalidArgument, "expected"));
  // Writing and reading back.
  ASSERT_OK(WriteIntrinsics(dir.path() / "w.txt", p));
  ASSERT_OK_AND_ASSIGN(RunIntrinsics w, ReadIntrinsics(dir.path() / "w.txt"));
  EXPECT_TRUE(w.camera == p.camera);
}

TEST(RunIo, AssociatesFramesAndLoadsDepth) {
  TempDir dir;
  const auto& d = dir.path();
  std::filesystem::create_directories(d / "rgb");
  std::filesystem::create_directories(d / "depth");
  ImageU8 rgb(8, 6, 3, 100);
  rgb.at(1, 1, 0) = 200;
  ImageF depth(8, 6, 1, 1.5f);
  depth.at(2, 2) = 0;
  ASSERT_OK(SaveRgbPng(d / "rgb/0.png", rgb));
  ASSERT_OK(SaveDepthPng(d / "depth/0.png", depth, 5000));
  std::ofstream(d / "rgb.txt") << "# ts file\n0.000 rgb/0.png\n";
  std::ofstream(d / "depth.txt") << "0.010 depth/0.png\n";
  std::ofstream(d / "groundtruth.txt") << "0.005 1 2 3 0 0 0 1\n";
  std::ofstream(d / "intrinsics.txt") << "10 10 3.5 2.5 8 6 5000\n";
  ASSERT_OK_AND_ASSIGN(localizer::Run run, OpenRun(d));
  ASSERT_EQ(run.frames.size(), 1u);
  EXPECT_TRUE(run.has_ground_truth);
  ASSERT_TRUE(run.frames[0].ground_truth.has_value());
  EXPECT_EQ(run.frames[0].ground_truth->translation.y(), 2);
  ASSERT_OK_AND_ASSIGN(ImageU8 back, LoadRgb(run.frames[0].rgb));
  EXPECT_TRUE(back == rgb);
  ASSERT_OK_AND_ASSIGN(ImageF dback, LoadDepth(run.frames[0].depth, run.intrinsics.depth_scale));
  EXPECT_FLOAT_EQ(dback.at(0, 0), 1.5f);
  EXPECT_EQ(dback.at(2, 2), 0.f);
  EXPECT_THAT(OpenRun(d / "nope"), StatusIs(absl::StatusCode::kNotFound, "no run"));
  EXPECT_THAT(LoadRgb(d / "missing.png"), StatusIs(absl::StatusCode::kNotFound, "cannot read"));
}

// The libpng writer (Up filter): noisy RGB and grey images and 16-bit depth of every magnitude
// come back exactly through OpenCV's reader; bad input and unwritable paths are clear errors that
// leave no file behind.
TEST(RunIo, PngWriterRoundTripsAndRefusesBadInput) {
  TempDir dir;
  const auto& d = dir.path();
  std::mt19937 rng(7);
  for (int channels : {1, 3}) {
    ImageU8 img(37, 23, channels);
    for (auto& v : img.data) v = uint8_t(rng() & 0xFF);
    const auto path = d / ("img" + std::to_string(channels) + ".png");
    ASSERT_OK(SaveRgbPng(path, img));
    ASSERT_OK_AND_ASSIGN(ImageU8 back, LoadRgb(path));  // as RGB (grey in all three channels)
    ASSERT_EQ(back.width, img.width);
    ASSERT_EQ(back.height, img.height);
    for (int y = 0; y < img.height; ++y)
      for (int x = 0; x < img.width; ++x)
        for (int c = 0; c < 3; ++c) ASSERT_EQ(back.at(x, y, c), img.at(x, y, channels == 3 ? c : 0)) << x << "," << y;
  }
  ImageF depth(29, 17, 1);
  for (size_t i = 0; i < depth.data.size(); ++i) depth.data[i] = float((rng() % 65535 + 1)) / 5000.f;
  depth.data[3] = 0.f;
  depth.data[4] = 20.f;  // beyond 65535 / 5000: unknown
  ASSERT_OK(SaveDepthPng(d / "depth.png", depth, 5000));
  ASSERT_OK_AND_ASSIGN(ImageF back, LoadDepth(d / "depth.png", 5000));
  for (size_t i = 0; i < depth.data.size(); ++i) {
    const float want = i == 4 ? 0.f : float(std::round(double(depth.data[i]) * 5000) / 5000.0);
    ASSERT_EQ(back.data[i], want) << i;
  }
  EXPECT_THAT(SaveRgbPng(d / "no" / "such" / "dir.png", ImageU8(4, 4, 3)),
              StatusIs(absl::StatusCode::kUnavailable, "cannot write"));
  EXPECT_FALSE(std::filesystem::exists(d / "no"));
  EXPECT_THAT(SaveRgbPng(d / "empty.png", ImageU8()), StatusIs(absl::StatusCode::kInvalidArgument, "Save"));
  EXPECT_THAT(SaveRgbPng(d / "two.png", ImageU8(4, 4, 2)), StatusIs(absl::StatusCode::kInvalidArgument, "Save"));
  EXPECT_THAT(SaveDepthPng(d / "empty_depth.png", ImageF(), 5000), StatusIs(absl::StatusCode::kInvalidArgument, "Save"));
  EXPECT_FALSE(std::filesystem::exists(d / "empty.png"));
}

}  // namespace
}  // namespace spheremap::localizer
