#include "depth_near_lossless.h"

#include <cmath>
#include <random>

#include <Eigen/Dense>

#include "bytes.h"
#include "mapstore/codec.h"
#include "matchers.h"

namespace spheremap::mapstore {
namespace {

using ::spheremap::testing::StatusIs;

// Every known pixel within step / 2 in inverse depth, every unknown one unknown.
void ExpectWithinStep(const std::vector<float>& d, const std::vector<float>& back, double step) {
  ASSERT_EQ(back.size(), d.size());
  for (size_t i = 0; i < d.size(); ++i) {
    if (!(d[i] > 0.f) || !std::isfinite(d[i])) {
      ASSERT_EQ(back[i], 0.f) << i;
      continue;
    }
    ASSERT_GT(back[i], 0.f) << i;
    // Plus the rounding of the decoded depth to float (2^-24 relative).
    ASSERT_LE(std::abs(1.0 / back[i] - 1.0 / d[i]), step / 2 * 1.0001 + 1.2e-7 / d[i]) << i << " depth " << d[i];
  }
}

std::vector<float> RoundTrip(const std::vector<float>& d, int w, int h, double step, std::string* coded = nullptr) {
  const std::string s = EncodeNearLosslessInverse(d.data(), w, h, step, kNearLosslessSubsteps);
  std::vector<float> back(d.size(), -1.f);
  const Status st = DecodeNearLosslessInverse(s, w, h, step, kNearLosslessSubsteps, back.data());
  EXPECT_TRUE(st.ok()) << st;
  if (coded) *coded = s;
  return back;
}

// Depth of a slanted plane seen by a 525 px pinhole, in millimetres (as a PNG stores it).
std::vector<float> SlantedPlaneMm(int w, int h, double near_m, double far_m) {
  std::vector<float> d(size_t(w) * h);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      // Inverse z-depth of a plane is affine in the pixel coordinates.
      const double inv = 1.0 / near_m + (1.0 / far_m - 1.0 / near_m) * (0.7 * x / w + 0.3 * y / h);
      d[size_t(y) * w + x] = float(std::round(1000.0 / inv) / 1000.0);
    }
  }
  return d;
}

TEST(NearLosslessDepth, PlaneWeightsAreTheLeastSquaresPlane) {
  Eigen::Matrix<double, 12, 3> f;
  for (int k = 0; k < 12; ++k) f.row(k) << 1.0, kPlaneWindow[k].dx, kPlaneWindow[k].dy;
  const Eigen::Matrix<double, 3, 12> w = (f.transpose() * f).inverse() * f.transpose();
  for (int k = 0; k < 12; ++k) {
    // Causal: above, or left of the pixel on its row.
    EXPECT_TRUE(kPlaneWindow[k].dy < 0 || (kPlaneWindow[k].dy == 0 && kPlaneWindow[k].dx < 0)) << k;
    EXPECT_NEAR(w(0, k) * kPlaneDen, double(kPlaneWindow[k].w0), 1e-9) << k;
    EXPECT_NEAR(w(1, k) * kPlaneDen, double(kPlaneWindow[k].wx), 1e-9) << k;
    EXPECT_NEAR(w(2, k) * kPlaneDen, double(kPlaneWindow[k].wy), 1e-9) << k;
  }
}

TEST(NearLosslessDepth, SmoothSlantedSurfaceIsWithinTheStepAndCostsLittle) {
  const int w = 320, h = 240;
  const std::vector<float> d = SlantedPlaneMm(w, h, 1.5, 4.0);
  std::string coded;
  ExpectWithinStep(d, RoundTrip(d, w, h, 1e-3, &coded), 1e-3);
  // The value-quantising layouts code the staircase of the plane's rounded inverse depth, one
  // residual per tread edge; this one codes the plane.
  ImageF img(w, h);
  img.data = d;
  DepthCodecOptions o;
  o.codec = Codec::kDepthInverse;
  o.inverse_step = 1e-3;
  o.entropy = DepthEntropy::kContext;
  ASSERT_OK_AND_ASSIGN(std::string staircase, EncodeDepth(img, o));
  EXPECT_LT(coded.size() * 8.0, 0.1 * w * h);  // measured 0.06 bit per pixel
  EXPECT_LT(coded.size() * 5, staircase.size());  // measured 8x
  // The codec's default takes this layout (payload byte 1 = 4) and decodes it within the bound.
  o.entropy = DepthEntropy::kAuto;
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeDepth(img, o));
  BlobHeader header;
  std::string_view payload;
  ASSERT_OK(ParseBlob(blob, &header, &payload));
  EXPECT_EQ(payload[1], 4);
  EXPECT_LE(blob.size(), coded.size() + 64);
  ImageF back;
  ASSERT_OK(DecodeDepthInto(blob, &back));
  ExpectWithinStep(d, back.data, 1e-3);
}

TEST(NearLosslessDepth, MixedSceneHolesEdgesAndBordersRoundTrip) {
  // Left: a near slanted surface whose millimetres are coarser than the step (the lattice mode's
  // case); right: a far smooth one (the plane mode's); with depth edges below, holes, NaN, negative
  // and infinite samples, and the near/far clamps. Odd sizes: partial blocks on both axes.
  const int w = 133, h = 101;
  std::vector<float> d = SlantedPlaneMm(w, h, 2.0, 6.0);
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> U(0, 1);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      float& v = d[size_t(y) * w + x];
      if (x < 64) v = std::round((0.4f + 0.00021f * x + 0.00013f * y) * 1000.f) / 1000.f;
      if (y >= 80 && (x / 9 + y / 7) % 3 == 0) v = 30.f + 0.1f * y;  // edges against a far wall
      const float u = U(rng);
      if (u < 0.03f) v = 0.f;
      else if (u < 0.035f) v = std::nanf("");
      else if (u < 0.04f) v = -1.f;
      else if (u < 0.045f) v = INFINITY;
    }
  }
  d[7] = 1e9f;   // farther than 2 / step: within one step (as the other layouts), not half
  d[8] = 1e-7f;  // nearer than the nearest code: clamped to it
  for (double step : {1e-3, 1e-4}) {
    // Both modes in one image: blocks of the near surface (the left 64 columns) in the lattice mode.
    int lattice_blocks = -1;
    EncodeNearLosslessInverse(d.data(), w, h, step, kNearLosslessSubsteps, &lattice_blocks);
    EXPECT_GT(lattice_blocks, 0) << step;
    EXPECT_LT(lattice_blocks, 20) << step;  // of 5 x 4
    std::vector<float> back = RoundTrip(d, w, h, step);
    EXPECT_LE(1.0 / back[7], step * 1.0001);
    ASSERT_TRUE(back[8] > 0.f && std::isfinite(back[8]));
    std::vector<float> expect = d;
    expect[7] = back[7] = expect[8] = back[8] = 0.f;
    ExpectWithinStep(expect, back, step);
  }
  // Degenerate shapes take the border paths only.
  for (auto [sw, sh] : {std::pair{1, 1}, {1, 9}, {9, 1}, {2, 3}, {5, 2}}) {
    std::vector<float> s(size_t(sw) * sh);
    for (size_t i = 0; i < s.size(); ++i) s[i] = i % 3 == 1 ? 0.f : 1.0f + 0.37f * float(i);
    ExpectWithinStep(s, RoundTrip(s, sw, sh, 1e-3), 1e-3);
  }
}

TEST(NearLosslessDepth, CorruptStreamsAreDataLossNeverACrash) {
  const int w = 96, h = 64;
  const std::vector<float> d = SlantedPlaneMm(w, h, 1.5, 4.0);
  ImageF img(w, h);
  img.data = d;
  DepthCodecOptions o;
  o.codec = Codec::kDepthInverse;
  o.inverse_step = 1e-3;
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeDepth(img, o));
  BlobHeader header;
  std::string_view payload;
  ASSERT_OK(ParseBlob(blob, &header, &payload));
  ASSERT_EQ(payload[1], 4);
  // Right checksum, wrong content (what a buggy or hostile encoder could write).
  for (size_t keep : {size_t(6), size_t(8), size_t(9), payload.size() / 2, payload.size() - 6}) {
    EXPECT_THAT(DecodeDepth(AssembleBlob(header, std::string(payload.substr(0, keep)))),
                StatusIs(absl::StatusCode::kDataLoss, "DecodeDepth"))
        << keep;
  }
  for (uint16_t substeps : {uint16_t(0), uint16_t(7), uint16_t(2000)}) {
    std::string bad(payload);
    bad[6] = char(substeps & 0xff);
    bad[7] = char(substeps >> 8);
    EXPECT_THAT(DecodeDepth(AssembleBlob(header, bad)), StatusIs(absl::StatusCode::kDataLoss, "near-lossless")) << substeps;
  }
  std::string with_palette(payload);
  with_palette[1] = char(0x84);
  EXPECT_THAT(DecodeDepth(AssembleBlob(header, with_palette)), StatusIs(absl::StatusCode::kDataLoss, "bad payload"));
  // Flipped bytes in the stream: an error or some image within range, never a crash or NaN.
  for (size_t i = 8; i < payload.size(); i += 3) {
    std::string flipped(payload);
    flipped[i] = char(flipped[i] ^ 0x5a);
    Result<ImageF> r = DecodeDepth(AssembleBlob(header, flipped));
    if (!r.ok()) {
      EXPECT_EQ(r.status().code(), absl::StatusCode::kDataLoss) << i;
      continue;
    }
    for (float v : r->data) ASSERT_TRUE(v == 0.f || (v > 0.f && std::isfinite(v))) << i;
  }
}

}  // namespace
}  // namespace spheremap::mapstore
