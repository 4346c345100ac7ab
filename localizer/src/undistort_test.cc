#include "localizer/undistort.h"

#include "localizer/synth/world.h"
#include "matchers.h"

namespace spheremap::localizer {
namespace {

TEST(Undistort, RecoversTheIdealImageOfADistortedCamera) {
  // Render an ideal pinhole, then make the image a distorted camera would see: its pixel (u, v)
  // looks along the ideal ray whose distortion lands on (u, v). Undistorting must give the ideal
  // image back (away from the borders the distorted camera does not cover).
  const auto world = synth::World::Generate({});
  const CameraModel cam = CameraModel::Pinhole(320, 240, 250, 250, 159.5, 119.5);
  const Distortion d{-0.28, 0.07, 0.001, -0.0005, 0};
  const synth::Rendered ideal = world->Render(world->VehiclePose(30, 2.5, 1.5), cam, {});
  // Distorted image by inverse mapping: for each distorted pixel, find the ideal point by fixed-point
  // iteration of the distortion, then sample the ideal render.
  ImageU8 distorted(cam.width, cam.height, 3, 0);
  for (int v = 0; v < cam.height; ++v) {
    for (int u = 0; u < cam.width; ++u) {
      const Eigen::Vector2d target((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy);
      Eigen::Vector2d x = target;
      for (int it = 0; it < 20; ++it) x += target - Distort(d, x);
      const int iu = int(std::lround(x.x() * cam.fx + cam.cx)), iv = int(std::lround(x.y() * cam.fy + cam.cy));
      if (iu < 0 || iv < 0 || iu >= cam.width || iv >= cam.height) continue;
      for (int k = 0; k < 3; ++k) distorted.at(u, v, k) = ideal.rgb.at(iu, iv, k);
    }
  }
  ASSERT_OK_AND_ASSIGN(Undistorter und, Undistorter::Create(cam, d));
  ASSERT_OK_AND_ASSIGN(ImageU8 back, und.Apply(distorted));
  double err = 0, err_distorted = 0;
  int n = 0;
  for (int v = 40; v < cam.height - 40; ++v) {
    for (int u = 40; u < cam.width - 40; ++u) {
      err += std::abs(int(back.at(u, v, 1)) - int(ideal.rgb.at(u, v, 1)));
      err_distorted += std::abs(int(distorted.at(u, v, 1)) - int(ideal.rgb.at(u, v, 1)));
      ++n;
    }
  }
  EXPECT_LT(err / n, 6.0);                 // resampling twice, nearest then bilinear
  EXPECT_GT(err_distorted / n, 2 * err / n);  // the distortion was real
  ASSERT_OK_AND_ASSIGN(ImageF depth, und.ApplyDepth(ideal.depth));
  EXPECT_EQ(depth.width, cam.width);
  EXPECT_THAT(Undistorter::Create(CameraModel::Equirectangular(64, 32), d),
              ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "pinhole"));
}

}  // namespace
}  // namespace spheremap::localizer
