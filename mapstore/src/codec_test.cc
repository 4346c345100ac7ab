#include "mapstore/codec.h"

#include <algorithm>
#include <array>
#include <map>
#include <set>
#include <numeric>
#include <random>
#include <tuple>

#include "bytes.h"
#include "forged_blob.h"
#include "matchers.h"
#include "zstd_util.h"

namespace spheremap::mapstore {
namespace {

using ::spheremap::testing::StatusIs;

ImageF SmoothDepth(int w, int h, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> U(0, 1);
  ImageF d(w, h);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      float v = 2.0f + 10.0f * (0.5f + 0.5f * std::sin(x * 0.02f)) + 0.01f * y;
      if (U(rng) < 0.05f) v = 0.f;  // holes
      d.at(x, y) = std::round(v * 1000.f) / 1000.f;
    }
  }
  return d;
}

ImageU8 Texture(int w, int h, int c, uint32_t seed) {
  std::mt19937 rng(seed);
  ImageU8 img(w, h, c);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int k = 0; k < c; ++k) img.at(x, y, k) = uint8_t((x * (k + 1) + y * 3 + (rng() % 7)) & 0xff);
  return img;
}

// A noise-matched decode: unknown depth stays unknown, every other pixel within the blob's stated
// bound, i.e. |1/d - 1/d'| <= step / 2.
void ExpectWithinInverseBound(const ImageF& d, const ImageF& back, const BlobHeader& h) {
  ASSERT_EQ(back.data.size(), d.data.size());
  for (size_t i = 0; i < d.data.size(); ++i) {
    if (d.data[i] == 0) {
      ASSERT_EQ(back.data[i], 0) << i;
      continue;
    }
    ASSERT_LE(std::abs(back.data[i] - d.data[i]), DepthErrorBound(h, d.data[i]) * 1.0001 + 1e-6) << d.data[i];
    ASSERT_LE(std::abs(1.0 / back.data[i] - 1.0 / d.data[i]), h.param / 2 * 1.0001) << d.data[i];
  }
}

class DepthLossless : public ::testing::TestWithParam<Predictor> {};

TEST_P(DepthLossless, RoundTripIsExactAtMillimetres) {
  const ImageF d = SmoothDepth(257, 131, 1);
  DepthCodecOptions o;
  o.predictor = GetParam();
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeDepth(d, o));
  ASSERT_OK_AND_ASSIGN(ImageF back, DecodeDepth(blob));
  ASSERT_EQ(back.width, d.width);
  ASSERT_EQ(back.height, d.height);
  for (size_t i = 0; i < d.data.size(); ++i) ASSERT_NEAR(back.data[i], d.data[i], 1e-6) << i;
}
INSTANTIATE_TEST_SUITE_P(Predictors, DepthLossless, ::testing::Values(Predictor::kLeft, Predictor::kMed, Predictor::kPlanar));

TEST(DepthCodec, DepthEdgesBeyond32MetresRoundTrip) {
  // Residuals that do not fit 16 bits (a facade at 2 m beside the sky at 300 m) take the
  // exception path.
  ImageF d(64, 16);
  for (int y = 0; y < 16; ++y)
    for (int x = 0; x < 64; ++x) d.at(x, y) = ((x / 3 + y) % 2) ? 2.0f + 0.001f * x : 300.0f + 0.5f * y;
  for (Predictor p : {Predictor::kLeft, Predictor::kMed, Predictor::kPlanar}) {
    DepthCodecOptions o;
    o.predictor = p;
    ASSERT_OK_AND_ASSIGN(std::string blob, EncodeDepth(d, o));
    ASSERT_OK_AND_ASSIGN(ImageF back, DecodeDepth(blob));
    for (size_t i = 0; i < d.data.size(); ++i) ASSERT_NEAR(back.data[i], d.data[i], 6e-4) << i;
  }
}

TEST(DepthCodec, InverseDepthStaysWithinItsStatedBound) {
  const ImageF d = SmoothDepth(300, 100, 2);
  DepthCodecOptions o;
  o.codec = Codec::kDepthInverse;
  o.inverse_step = 2e-4;
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeDepth(d, o));
  ASSERT_OK_AND_ASSIGN(BlobHeader h, InspectBlob(blob));
  EXPECT_EQ(h.param, 2e-4);
  ASSERT_OK_AND_ASSIGN(ImageF back, DecodeDepth(blob));
  ExpectWithinInverseBound(d, back, h);
}

// Depth of a disparity-based sensor (stereo or structured light, like open3d_rgbd): range
// f*b / (k * step) for whole disparity steps k, so it takes few distinct values, with noise of
// one step and holes. Width 37: every SIMD loop of the decoder has a tail.
ImageF DisparityDepth(int w, int h, uint32_t seed, float holes = 0.1f) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> U(0, 1);
  ImageF d(w, h);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const int k = 40 + x / 2 + y / 3 + (U(rng) < 0.3f ? 1 : 0);  // disparity in 1/8 px
      float v = 525.f * 0.075f * 8.f / float(k);
      if (U(rng) < holes) v = 0.f;
      d.at(x, y) = std::round(v * 1000.f) / 1000.f;
    }
  }
  return d;
}

TEST(DepthCodec, PaletteRowsWithEscapesDecodeAsThePlainLayout) {
  // ~220 distinct values and 1% holes: the jumps into and out of a hole are residuals beyond
  // 8 bits (escapes, from the exception list) in the one-plane palette layout, which the decoder
  // runs in fused segments between them. Width 53: segments with and without SIMD tails.
  const ImageF d = DisparityDepth(53, 600, 9, 0.01f);
  DepthCodecOptions with, without;
  with.predictor = without.predictor = Predictor::kLeft;
  without.palette = false;
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeDepth(d, with));
  BlobHeader h;
  std::string_view payload;
  ASSERT_OK(ParseBlob(blob, &h, &payload));
  ASSERT_EQ(uint8_t(payload[1]), 0x82) << "not the one-plane palette layout";
  ByteReader r(payload.substr(2));
  EXPECT_GT(r.U32(), 100u) << "too few escapes";
  ASSERT_OK_AND_ASSIGN(std::string plain, EncodeDepth(d, without));
  ASSERT_OK_AND_ASSIGN(ImageF reference, DecodeDepth(plain));
  ASSERT_OK_AND_ASSIGN(ImageF back, DecodeDepth(blob));
  EXPECT_TRUE(back.data == reference.data);
  for (size_t i = 0; i < d.data.size(); ++i) ASSERT_NEAR(back.data[i], d.data[i], 1e-6) << i;
  // The exception list one short (right checksum, as a buggy encoder could write): an error.
  ByteReader counts(payload.substr(2));
  const uint32_t n_exc = counts.U32(), palette_size = counts.U32();
  const size_t n = d.data.size();
  std::string raw;
  ASSERT_OK(ZstdDecompress(payload.substr(10), n + 4 * size_t(n_exc + palette_size), &raw));
  raw.erase(n + 4 * size_t(n_exc - 1), 4);
  std::string packed;
  ASSERT_OK(ZstdCompress(raw, 3, &packed));
  std::string head(payload.substr(0, 10));
  for (int k = 0; k < 4; ++k) head[2 + k] = char(((n_exc - 1) >> (8 * k)) & 0xff);
  EXPECT_THAT(DecodeDepth(AssembleBlob(h, head + packed)), StatusIs(absl::StatusCode::kDataLoss, "DecodeDepth"));
}

TEST(DepthCodec, PaletteOfFewDistinctValuesIsExactAndSmaller) {
  const ImageF d = DisparityDepth(37, 300, 4);
  for (Predictor p : {Predictor::kAuto, Predictor::kLeft, Predictor::kMed, Predictor::kPlanar}) {
    DepthCodecOptions with, without;
    with.predictor = without.predictor = p;
    without.palette = false;
    ASSERT_OK_AND_ASSIGN(std::string blob, EncodeDepth(d, with));
    ASSERT_OK_AND_ASSIGN(std::string plain, EncodeDepth(d, without));
    EXPECT_LT(blob.size(), plain.size() * 0.9) << int(p);
    ASSERT_OK_AND_ASSIGN(ImageF back, DecodeDepth(blob));
    for (size_t i = 0; i < d.data.size(); ++i) ASSERT_NEAR(back.data[i], d.data[i], 1e-6) << i;
    // Bit for bit what the plain layout decodes, also into a reused image.
    ASSERT_OK_AND_ASSIGN(ImageF reference, DecodeDepth(plain));
    ASSERT_OK(DecodeDepthInto(blob, &back));
    EXPECT_TRUE(back.data == reference.data);
  }
  // The noise-matched codec codes its quantised inverse depths the same way.
  DepthCodecOptions o;
  o.codec = Codec::kDepthInverse;
  o.inverse_step = 1e-3;
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeDepth(d, o));
  ASSERT_OK_AND_ASSIGN(BlobHeader h, InspectBlob(blob));
  ASSERT_OK_AND_ASSIGN(ImageF back, DecodeDepth(blob));
  ExpectWithinInverseBound(d, back, h);
}

// The context-coded layout (adaptive range coding of the residuals): exact where lossless,
// within the bound where noise-matched, the same floats as the zstd layouts, with and without
// a palette, for every predictor; and smaller on a disparity sensor's noisy depth.
TEST(DepthCodec, ContextCodedResidualsRoundTripAndAreSmallerOnSensorNoise) {
  const ImageF noisy = DisparityDepth(37, 300, 6), smooth = SmoothDepth(257, 131, 7);
  for (const ImageF* d : {&noisy, &smooth}) {
    for (Codec codec : {Codec::kDepthLosslessMm, Codec::kDepthInverse}) {
      for (Predictor p : {Predictor::kLeft, Predictor::kMed, Predictor::kPlanar}) {
        for (bool palette : {false, true}) {
          DepthCodecOptions ctx, plain;
          ctx.codec = plain.codec = codec;
          ctx.inverse_step = plain.inverse_step = 1e-3;
          ctx.predictor = plain.predictor = p;
          ctx.palette = plain.palette = palette;
          ctx.entropy = DepthEntropy::kContext;
          plain.entropy = DepthEntropy::kZstd;
          ASSERT_OK_AND_ASSIGN(std::string blob, EncodeDepth(*d, ctx));
          ASSERT_OK_AND_ASSIGN(std::string reference, EncodeDepth(*d, plain));
          BlobHeader h;
          std::string_view payload;
          ASSERT_OK(ParseBlob(blob, &h, &payload));
          ASSERT_EQ(payload[1] & 0x7f, 3) << "not the context-coded layout";
          ASSERT_OK_AND_ASSIGN(ImageF back, DecodeDepth(blob));
          ASSERT_OK_AND_ASSIGN(ImageF expected, DecodeDepth(reference));
          ASSERT_TRUE(back.data == expected.data) << int(codec) << " " << int(p) << " " << palette;
          if (codec == Codec::kDepthLosslessMm) {
            for (size_t i = 0; i < d->data.size(); ++i) {
              ASSERT_NEAR(back.data[i], d->data[i], 1e-6) << i;
            }
          } else {
            ExpectWithinInverseBound(*d, back, h);
          }
          if (d == &noisy && palette) {
            EXPECT_LT(blob.size(), reference.size()) << int(codec) << " " << int(p);
          }
        }
      }
    }
  }
  // By default the lossless codec keeps the fast layouts; the noise-matched one takes the smallest
  // (here a range-coded one: this layout or the near-lossless one).
  ASSERT_OK_AND_ASSIGN(std::string lossless, EncodeDepth(noisy));
  BlobHeader h;
  std::string_view payload;
  ASSERT_OK(ParseBlob(lossless, &h, &payload));
  EXPECT_NE(payload[1] & 0x7f, 3);
  DepthCodecOptions o;
  o.codec = Codec::kDepthInverse;
  o.inverse_step = 1e-3;
  ASSERT_OK_AND_ASSIGN(std::string inverse, EncodeDepth(noisy, o));
  ASSERT_OK(ParseBlob(inverse, &h, &payload));
  EXPECT_TRUE((payload[1] & 0x7f) == 3 || payload[1] == 4) << int(payload[1]);
  o.entropy = DepthEntropy::kContext;
  ASSERT_OK_AND_ASSIGN(std::string context, EncodeDepth(noisy, o));
  EXPECT_LE(inverse.size(), context.size());
}

TEST(DepthCodec, TruncatedOrWrongContextCodedResidualsAreDataLoss) {
  // Payloads with a right checksum (what a buggy or hostile encoder could write): a truncated
  // range-coded stream and one that walks past the palette are errors, never garbage or a crash.
  const ImageF d = DisparityDepth(64, 40, 8);
  DepthCodecOptions o;
  o.entropy = DepthEntropy::kContext;
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeDepth(d, o));
  BlobHeader h;
  std::string_view payload;
  ASSERT_OK(ParseBlob(blob, &h, &payload));
  ASSERT_EQ(uint8_t(payload[1]), 0x83) << "context-coded with a palette";
  for (size_t keep : {size_t(10), size_t(11), payload.size() / 2, payload.size() - 6}) {
    const std::string cut = AssembleBlob(h, std::string(payload.substr(0, keep)));
    EXPECT_THAT(DecodeDepth(cut), StatusIs(absl::StatusCode::kDataLoss, "DecodeDepth")) << keep;
  }
  // A palette of one value: every index the stream codes beyond 0 is out of range.
  std::string small(payload);
  small[6] = 1;
  small[7] = small[8] = small[9] = 0;
  EXPECT_THAT(DecodeDepth(AssembleBlob(h, small)), StatusIs(absl::StatusCode::kDataLoss, "palette index"));
}

TEST(DepthCodec, PaletteIndexBeyondThePaletteIsDataLoss) {
  // A payload whose checksum is right but whose residuals walk past the palette (what a buggy
  // or hostile encoder could write): an error, never a read outside the palette.
  const ImageF d = DisparityDepth(64, 8, 5);
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeDepth(d));
  BlobHeader h;
  std::string_view payload;
  ASSERT_OK(ParseBlob(blob, &h, &payload));
  ASSERT_TRUE(payload[1] & 0x80) << "the encoder did not choose the palette";
  ByteReader r(payload.substr(2));
  const uint32_t n_exc = r.U32(), palette_size = r.U32();
  const size_t n = 64 * 8, raw_size = ((payload[1] & 0x7f) == 2 ? 1 : 2) * n + 4 * (n_exc + palette_size);
  std::string raw;
  ASSERT_OK(ZstdDecompress(payload.substr(10), raw_size, &raw));
  raw[5] = char(254);  // residual +127 at pixel 5: every later index of the row is out of range
  std::string packed;
  ASSERT_OK(ZstdCompress(raw, 3, &packed));
  const std::string bad = AssembleBlob(h, std::string(payload.substr(0, 10)) + packed);
  EXPECT_THAT(DecodeDepth(bad), StatusIs(absl::StatusCode::kDataLoss, "palette index"));
}

TEST(DepthCodec, RejectsBadInput) {
  EXPECT_THAT(EncodeDepth(ImageF()), StatusIs(absl::StatusCode::kInvalidArgument, "non-empty"));
  DepthCodecOptions o;
  o.codec = Codec::kImagePng;
  EXPECT_THAT(EncodeDepth(SmoothDepth(4, 4, 1), o), StatusIs(absl::StatusCode::kInvalidArgument, "not a depth"));
}

class ImageLossless : public ::testing::TestWithParam<std::tuple<Codec, int>> {};

TEST_P(ImageLossless, RoundTripIsBitExact) {
  const auto [codec, channels] = GetParam();
  const ImageU8 img = Texture(123, 77, channels, 5);
  ImageCodecOptions o;
  o.codec = codec;
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeImage(img, o));
  ASSERT_OK_AND_ASSIGN(ImageU8 back, DecodeImage(blob));
  EXPECT_TRUE(back == img);
}
INSTANTIATE_TEST_SUITE_P(Codecs, ImageLossless,
                         ::testing::Combine(::testing::Values(Codec::kImageZstdFiltered, Codec::kImagePng,
                                                              Codec::kImageWebpLossless),
                                            ::testing::Values(1, 3)));

TEST(ImageCodec, LossyJpegIsClose) {
  ImageU8 img(64, 64, 3);
  for (int y = 0; y < 64; ++y)
    for (int x = 0; x < 64; ++x)
      for (int k = 0; k < 3; ++k) img.at(x, y, k) = uint8_t(100 + 50 * std::sin(x * 0.1 + k) + 30 * std::cos(y * 0.07));
  ImageCodecOptions o;
  o.codec = Codec::kImageJpeg;
  o.quality = 95;
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeImage(img, o));
  ASSERT_OK_AND_ASSIGN(ImageU8 back, DecodeImage(blob));
  double err = 0;
  for (size_t i = 0; i < img.data.size(); ++i) err += std::abs(int(back.data[i]) - int(img.data[i]));
  EXPECT_LT(err / img.data.size(), 3.0);
}

TEST(Saliency, RoundTripKeepsTheChunkedOrder) {
  std::mt19937 rng(9);
  std::vector<uint32_t> order(100000);
  std::iota(order.begin(), order.end(), 0u);
  std::shuffle(order.begin(), order.end(), rng);
  order.resize(30000);
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeSaliency(order, 1000, 100));
  ASSERT_OK_AND_ASSIGN(std::vector<uint32_t> back, DecodeSaliency(blob));
  EXPECT_EQ(back, CanonicalSaliencyOrder(order));
  // The first whole chunk holds exactly the most salient pixels.
  std::vector<uint32_t> head(order.begin(), order.begin() + kSaliencyChunk), got(back.begin(), back.begin() + kSaliencyChunk);
  std::sort(head.begin(), head.end());
  EXPECT_EQ(head, got);
  ASSERT_OK_AND_ASSIGN(std::vector<uint32_t> prefix, DecodeSaliency(blob, 10));
  EXPECT_EQ(prefix.size(), 10u);
}

TEST(Saliency, TruncateKeepsWholeChunksOfThePrefix) {
  std::mt19937 rng(4);
  std::vector<uint32_t> order(100000);
  std::iota(order.begin(), order.end(), 0u);
  std::shuffle(order.begin(), order.end(), rng);
  order.resize(40000);
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeSaliency(order, 1000, 100));
  ASSERT_OK_AND_ASSIGN(std::string cut, TruncateSaliency(blob, 10000));  // -> 2 chunks
  EXPECT_LT(cut.size(), blob.size());
  ASSERT_OK_AND_ASSIGN(std::vector<uint32_t> back, DecodeSaliency(cut));
  ASSERT_EQ(back.size(), 2 * kSaliencyChunk);
  ASSERT_OK_AND_ASSIGN(std::vector<uint32_t> full, DecodeSaliency(blob));
  EXPECT_TRUE(std::equal(back.begin(), back.end(), full.begin()));
  ASSERT_OK_AND_ASSIGN(std::string same, TruncateSaliency(blob, 50000));
  EXPECT_EQ(same, blob);
  std::string bad = blob;
  bad[bad.size() / 2] ^= 0x55;
  EXPECT_THAT(TruncateSaliency(bad, 10).status(), StatusIs(absl::StatusCode::kDataLoss, ""));
}

TEST(Saliency, RejectsDuplicatesAndOutOfRange) {
  EXPECT_THAT(EncodeSaliency({1, 2, 2}, 10, 10), StatusIs(absl::StatusCode::kInvalidArgument, "twice"));
  EXPECT_THAT(EncodeSaliency({1, 200}, 10, 10), StatusIs(absl::StatusCode::kInvalidArgument, "out of"));
}

TEST(SalientPoints, RoundTripWithinTheDepthBound) {
  std::mt19937 rng(4);
  SalientPoints p;
  p.level = 0;
  p.width = 512;
  p.height = 256;
  std::vector<uint32_t> idx(p.width * p.height);
  std::iota(idx.begin(), idx.end(), 0u);
  std::shuffle(idx.begin(), idx.end(), rng);
  for (int i = 0; i < 20000; ++i) {
    p.index.push_back(idx[i]);
    p.intensity.push_back(uint8_t(rng()));
    p.depth.push_back(i % 50 == 0 ? 0.f : 1.f + float(rng() % 40000) / 1000.f);
  }
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeSalientPoints(p, 5e-5));
  ASSERT_OK_AND_ASSIGN(SalientPoints back, DecodeSalientPoints(blob));
  const SalientPoints c = CanonicalSalientPoints(p);
  EXPECT_EQ(back.index, c.index);
  EXPECT_EQ(back.intensity, c.intensity);
  for (size_t i = 0; i < c.size(); ++i) {
    if (c.depth[i] == 0) {
      EXPECT_EQ(back.depth[i], 0);
    } else {
      EXPECT_LE(std::abs(1.0 / back.depth[i] - 1.0 / c.depth[i]), 2.5e-5 * 1.001 + 1e-9);
    }
  }
}

TEST(SalientPoints, GradientsRoundTripExactlyAndDamageIsDetected) {
  std::mt19937 rng(9);
  SalientPoints p;
  p.level = 2;
  p.width = 256;
  p.height = 128;
  std::vector<uint32_t> idx(p.width * p.height);
  std::iota(idx.begin(), idx.end(), 0u);
  std::shuffle(idx.begin(), idx.end(), rng);
  for (int i = 0; i < 9000; ++i) {
    p.index.push_back(idx[i]);
    p.intensity.push_back(uint8_t(rng()));
    p.depth.push_back(0.5f + float(rng() % 40000) / 1000.f);
    p.grad2_u.push_back(int16_t(int(rng() % 1021) - 510));
    p.grad2_v.push_back(int16_t(i % 7 == 0 ? 510 : -int(rng() % 60)));
  }
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeSalientPoints(p, 5e-5));
  ASSERT_OK_AND_ASSIGN(BlobHeader h, InspectBlob(blob));
  EXPECT_EQ(h.codec, Codec::kSalientPointsGrad);
  ASSERT_OK_AND_ASSIGN(SalientPoints back, DecodeSalientPoints(blob));
  const SalientPoints c = CanonicalSalientPoints(p);
  EXPECT_EQ(back.level, 2);
  EXPECT_EQ(back.index, c.index);
  EXPECT_EQ(back.intensity, c.intensity);
  EXPECT_EQ(back.grad2_u, c.grad2_u);  // exact: the gradient of 8-bit pixels is a small integer
  EXPECT_EQ(back.grad2_v, c.grad2_v);
  EXPECT_TRUE(back.has_gradients());
  // Without gradients: the older codec, still read.
  SalientPoints plain = p;
  plain.grad2_u.clear();
  plain.grad2_v.clear();
  ASSERT_OK_AND_ASSIGN(std::string old_blob, EncodeSalientPoints(plain, 5e-5));
  ASSERT_OK_AND_ASSIGN(BlobHeader oh, InspectBlob(old_blob));
  EXPECT_EQ(oh.codec, Codec::kSalientPoints);
  ASSERT_OK_AND_ASSIGN(SalientPoints old_back, DecodeSalientPoints(old_blob));
  EXPECT_FALSE(old_back.has_gradients());
  EXPECT_EQ(old_back.index, c.index);
  // Damage and truncation are DataLoss; a gradient the decoder would refuse is not encoded.
  std::string flipped = blob;
  flipped[blob.size() / 2] ^= 0x10;
  EXPECT_THAT(DecodeSalientPoints(flipped), StatusIs(absl::StatusCode::kDataLoss, "checksum"));
  EXPECT_THAT(DecodeSalientPoints(blob.substr(0, blob.size() - 5)), StatusIs(absl::StatusCode::kDataLoss, "truncated"));
  SalientPoints wild = p;
  wild.grad2_u[3] = 511;
  EXPECT_THAT(EncodeSalientPoints(wild), StatusIs(absl::StatusCode::kInvalidArgument, "outside +-510"));
  SalientPoints half = p;
  half.grad2_v.pop_back();
  EXPECT_THAT(EncodeSalientPoints(half), StatusIs(absl::StatusCode::kInvalidArgument, "one gradient per point"));
}

// `n` salient points with gradients at distinct random pixels of a level (seeded), depths in
// [0.5, 40.5) m, gradients u in +-510 and v in +-100 (the codec's range and a narrower one).
SalientPoints RandomSalientPoints(uint32_t seed, int level, int width, int height, int n) {
  std::mt19937 rng(seed);
  SalientPoints p;
  p.level = level;
  p.width = width;
  p.height = height;
  std::vector<uint32_t> idx(size_t(width) * size_t(height));
  std::iota(idx.begin(), idx.end(), 0u);
  std::shuffle(idx.begin(), idx.end(), rng);
  for (int i = 0; i < n; ++i) {
    p.index.push_back(idx[size_t(i)]);
    p.intensity.push_back(uint8_t(rng()));
    p.depth.push_back(0.5f + float(rng() % 40000) / 1000.f);
    p.grad2_u.push_back(int16_t(int(rng() % 1021) - 510));
    p.grad2_v.push_back(int16_t(int(rng() % 201) - 100));
  }
  return p;
}

TEST(SalientPoints, SectorsRoundTripCutAndRefuseDamage) {
  const SalientPoints p = RandomSalientPoints(11, 1, 512, 256, 12000);
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeSalientSectors(p, 8));
  ASSERT_OK_AND_ASSIGN(BlobHeader h, InspectBlob(blob));
  EXPECT_EQ(h.codec, Codec::kSalientPointsSectors);
  // Every point comes back (sector after sector, raster order within), with its data exactly.
  auto as_map = [](const SalientPoints& s) {
    std::map<uint32_t, std::tuple<int, int, int>> m;
    for (size_t i = 0; i < s.size(); ++i) m[s.index[i]] = {s.intensity[i], s.grad2_u[i], s.grad2_v[i]};
    return m;
  };
  ASSERT_OK_AND_ASSIGN(SalientPoints back, DecodeSalientPoints(blob));  // dispatches on the codec
  EXPECT_EQ(back.level, 1);
  EXPECT_EQ(back.sectors, 8);
  EXPECT_EQ(back.sector_mask, 0xffu);
  EXPECT_EQ(as_map(back), as_map(p));
  for (size_t i = 1; i < back.size(); ++i) {
    const uint32_t sa = back.index[i - 1] % 512 * 8 / 512, sb = back.index[i] % 512 * 8 / 512;
    EXPECT_TRUE(sa < sb || (sa == sb && back.index[i - 1] < back.index[i]));
  }
  // A cut keeps exactly the points of its sectors, without re-compressing them.
  ASSERT_OK_AND_ASSIGN(std::string cut, CutSalientSectors(blob, 0b00011000));
  EXPECT_LT(cut.size(), blob.size() / 3);
  ASSERT_OK_AND_ASSIGN(SalientPoints part, DecodeSalientSectors(cut));
  EXPECT_EQ(part.sector_mask, 0b00011000u);
  size_t want = 0;
  for (uint32_t i : p.index) want += (i % 512) * 8 / 512 == 3 || (i % 512) * 8 / 512 == 4;
  EXPECT_EQ(part.size(), want);
  for (uint32_t i : part.index) EXPECT_TRUE((i % 512) * 8 / 512 == 3 || (i % 512) * 8 / 512 == 4);
  ASSERT_OK_AND_ASSIGN(SalientSectorsInfo info, InspectSalientSectors(cut));
  EXPECT_EQ(info.present, 0b00011000u);
  EXPECT_EQ(info.points[3] + info.points[4], want);
  ASSERT_OK_AND_ASSIGN(std::string all, CutSalientSectors(blob, 0xffffffffu));
  EXPECT_EQ(all, blob);
  // Merging cuts: the union of their sectors, the same bytes as cutting the union at once.
  ASSERT_OK_AND_ASSIGN(std::string other, CutSalientSectors(blob, 0b01110000));
  ASSERT_OK_AND_ASSIGN(std::string merged, MergeSalientSectors(cut, other));
  ASSERT_OK_AND_ASSIGN(std::string union_cut, CutSalientSectors(blob, 0b01111000));
  EXPECT_EQ(merged, union_cut);
  ASSERT_OK_AND_ASSIGN(std::string same, MergeSalientSectors(union_cut, cut));  // nothing new
  EXPECT_EQ(same, union_cut);
  {
    SalientPoints coarser = p;
    coarser.level = 2;
    ASSERT_OK_AND_ASSIGN(std::string other_level, EncodeSalientSectors(coarser, 8));
    EXPECT_THAT(MergeSalientSectors(cut, other_level), StatusIs(absl::StatusCode::kInvalidArgument, "one level"));
    std::string bad = other;
    bad[bad.size() - 3] ^= 0x10;
    EXPECT_THAT(MergeSalientSectors(cut, bad), StatusIs(absl::StatusCode::kDataLoss, "checksum"));
  }
  ASSERT_OK_AND_ASSIGN(std::string none, CutSalientSectors(blob, 0));
  ASSERT_OK_AND_ASSIGN(SalientPoints empty, DecodeSalientSectors(none));
  EXPECT_EQ(empty.size(), 0u);
  // Damage, truncation and inputs the format cannot hold.
  std::string flipped = blob;
  flipped[blob.size() / 2] ^= 0x04;
  EXPECT_THAT(DecodeSalientSectors(flipped), StatusIs(absl::StatusCode::kDataLoss, "checksum"));
  EXPECT_THAT(CutSalientSectors(blob.substr(0, blob.size() - 7), 1), StatusIs(absl::StatusCode::kDataLoss, "truncated"));
  SalientPoints plain = p;
  plain.grad2_u.clear();
  plain.grad2_v.clear();
  EXPECT_THAT(EncodeSalientSectors(plain, 8), StatusIs(absl::StatusCode::kInvalidArgument, "need gradients"));
  EXPECT_THAT(EncodeSalientSectors(p, 33), StatusIs(absl::StatusCode::kInvalidArgument, "1..32 sectors"));
  ASSERT_OK_AND_ASSIGN(std::string whole, EncodeSalientPoints(p));
  EXPECT_THAT(CutSalientSectors(whole, 1), StatusIs(absl::StatusCode::kInvalidArgument, "not a sectored"));
}

TEST(SalientPoints, TiersSplitEachSectorInSaliencyOrder) {
  // 8 sectors x 2 tiers: tier 0 of a sector holds the first half of its points in the order given
  // (the saliency order), tier 1 the rest; frame t x 8 + s. A cut of tier 0 of two sectors has
  // exactly their first halves; merged with tier 1 it is the whole of both.
  const SalientPoints p = RandomSalientPoints(5, 0, 256, 128, 4000);
  auto sector = [&](uint32_t i) { return int(i % 256 * 8 / 256); };
  std::set<uint32_t> first_half;  // per sector, the first half of its points in the given order
  {
    std::array<std::vector<uint32_t>, 8> of;
    for (uint32_t i : p.index) of[size_t(sector(i))].push_back(i);
    for (const auto& v : of) first_half.insert(v.begin(), v.begin() + long(v.size() / 2 + v.size() % 2));
  }
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeSalientSectors(p, 8, 5e-5, 9, 2));
  ASSERT_OK_AND_ASSIGN(SalientSectorsInfo info, InspectSalientSectors(blob));
  EXPECT_EQ(info.sectors, 8);
  EXPECT_EQ(info.tiers, 2);
  EXPECT_EQ(info.present, 0xffffu);
  EXPECT_EQ(info.all(), 0xffffu);
  ASSERT_OK_AND_ASSIGN(SalientPoints back, DecodeSalientSectors(blob));
  EXPECT_EQ(back.size(), p.size());
  EXPECT_EQ(back.tiers, 2);
  const uint32_t az = 0b00011000;
  EXPECT_EQ(SalientTierMask(az, 8, 1), az);
  EXPECT_EQ(SalientTierMask(az, 8, 2), az | (az << 8));
  EXPECT_EQ(SalientTierMask(0xff, 8, 4), 0xffffffffu);
  EXPECT_EQ(SalientTierMask(0xff, 16, 4), 0xffffffffu & 0x00ff00ffu);  // two tiers of 16 fit in 32 bits
  ASSERT_OK_AND_ASSIGN(std::string tier0, CutSalientSectors(blob, SalientTierMask(az, 8, 1)));
  ASSERT_OK_AND_ASSIGN(SalientPoints part, DecodeSalientSectors(tier0));
  size_t want = 0;
  for (uint32_t i : first_half) want += sector(i) == 3 || sector(i) == 4;
  EXPECT_EQ(part.size(), want);
  for (uint32_t i : part.index) {
    EXPECT_TRUE(sector(i) == 3 || sector(i) == 4);
    EXPECT_TRUE(first_half.count(i)) << i << " is not among its sector's most salient half";
  }
  ASSERT_OK_AND_ASSIGN(std::string tier1, CutSalientSectors(blob, az << 8));
  ASSERT_OK_AND_ASSIGN(std::string both, MergeSalientSectors(tier0, tier1));
  ASSERT_OK_AND_ASSIGN(std::string cut_both, CutSalientSectors(blob, SalientTierMask(az, 8, 2)));
  EXPECT_EQ(both, cut_both);
  // One tier is the format before tiers, byte for byte; a blob of another tier count does not merge.
  ASSERT_OK_AND_ASSIGN(std::string one, EncodeSalientSectors(p, 8, 5e-5, 9, 1));
  ASSERT_OK_AND_ASSIGN(SalientSectorsInfo one_info, InspectSalientSectors(one));
  EXPECT_EQ(one_info.tiers, 1);
  EXPECT_EQ(one_info.present, 0xffu);
  ASSERT_OK_AND_ASSIGN(std::string one_cut, CutSalientSectors(one, az));
  EXPECT_THAT(MergeSalientSectors(tier0, one_cut), StatusIs(absl::StatusCode::kInvalidArgument, "one level"));
  EXPECT_THAT(EncodeSalientSectors(p, 16, 5e-5, 9, 3), StatusIs(absl::StatusCode::kInvalidArgument, "tiers"));
  EXPECT_THAT(EncodeSalientSectors(p, 8, 5e-5, 9, 0), StatusIs(absl::StatusCode::kInvalidArgument, "tiers"));
}

// Gradients in steps: each comes back the nearest multiple of the step, clamped to +-510 (so
// within half a step; 508 for 510 at step 4), everything else exactly; the blob is smaller (the random
// gradients here are incompressible: each step halving them saves about one bit of each); a step
// that is not a power of two up to 16 is refused, and a sector claiming a step over 16 is damage.
TEST(SalientPoints, GradientStepsRoundWithinHalfAStep) {
  SalientPoints p = RandomSalientPoints(17, 0, 512, 256, 8000);
  p.grad2_u[0] = 510;
  p.grad2_u[1] = -510;
  p.grad2_v[2] = 4;  // a tie: half away from zero at step 8
  p.grad2_v[3] = -4;
  auto by_index = [](const SalientPoints& s) {
    std::map<uint32_t, size_t> m;
    for (size_t i = 0; i < s.size(); ++i) m[s.index[i]] = i;
    return m;
  };
  ASSERT_OK_AND_ASSIGN(std::string exact, EncodeSalientSectors(p, 8, 5e-5, 9, 2, 1));
  size_t previous = exact.size();
  for (int step : {2, 4, 8, 16}) {
    SCOPED_TRACE(step);
    ASSERT_OK_AND_ASSIGN(std::string blob, EncodeSalientSectors(p, 8, 5e-5, 9, 2, step));
    EXPECT_LT(blob.size(), previous);
    previous = blob.size();
    ASSERT_OK_AND_ASSIGN(SalientPoints back, DecodeSalientSectors(blob));
    ASSERT_EQ(back.size(), p.size());
    const auto at = by_index(back);
    int worst = 0;
    for (size_t i = 0; i < p.size(); ++i) {
      const size_t k = at.at(p.index[i]);
      EXPECT_EQ(back.intensity[k], p.intensity[i]);
      for (auto [got, want] : {std::pair{back.grad2_u[k], p.grad2_u[i]}, std::pair{back.grad2_v[k], p.grad2_v[i]}}) {
        EXPECT_TRUE(got % step == 0 || std::abs(got) == 510) << got;
        const int err = std::abs(int(got) - int(want));
        const bool clamped = step == 4 && std::abs(int(want)) > 508;
        EXPECT_LE(err, clamped ? 2 : step / 2) << want << " -> " << got;
        worst = std::max(worst, err);
      }
    }
    EXPECT_EQ(worst, step / 2);
    if (step == 8) {
      EXPECT_EQ(back.grad2_v[at.at(p.index[2])], 8);
      EXPECT_EQ(back.grad2_v[at.at(p.index[3])], -8);
    }
    EXPECT_EQ(back.grad2_u[at.at(p.index[0])], step == 4 ? 508 : 510);
    EXPECT_EQ(back.grad2_u[at.at(p.index[1])], step == 4 ? -508 : -510);
    // Cuts and merges carry the step with each frame.
    ASSERT_OK_AND_ASSIGN(std::string cut, CutSalientSectors(blob, 0b1100));
    ASSERT_OK_AND_ASSIGN(std::string rest, CutSalientSectors(blob, ~0b1100u));
    ASSERT_OK_AND_ASSIGN(std::string merged, MergeSalientSectors(cut, rest));
    EXPECT_EQ(merged, blob);
  }
  EXPECT_LT(previous + p.size() * 2 * 3 / 8, exact.size());  // 16 = 2^4: at least 3 bits of each saved
  for (int bad : {0, 3, 32, -8}) {
    EXPECT_THAT(EncodeSalientSectors(p, 8, 5e-5, 9, 2, bad), StatusIs(absl::StatusCode::kInvalidArgument, "gradient step"));
  }
  // A sector whose code byte claims step 2^5: the format's limit, refused as damage (the header
  // re-assembled around the changed payload so that the checksum holds).
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeSalientSectors(p, 8, 5e-5, 9, 1, 8));
  BlobHeader h;
  std::string_view payload;
  ASSERT_OK(ParseBlob(blob, &h, &payload));
  std::string changed(payload);
  const size_t code_at = 4 + 1 + 4 + 4 + 4 + 1;  // level, layout, mask, n, size, bi
  ASSERT_EQ(uint8_t(changed[code_at]) >> 4, 3);
  changed[code_at] = char((uint8_t(changed[code_at]) & 15) | (5 << 4));
  EXPECT_THAT(DecodeSalientSectors(AssembleBlob(h, changed)), StatusIs(absl::StatusCode::kDataLoss, "inconsistent sector"));
}

TEST(SalientPoints, SectorMaskFollowsTheViewInTheSpheresFrame) {
  // Sector s of 8 covers longitudes [-pi + s pi/4, -pi + (s + 1) pi/4); +z is longitude 0.
  const Eigen::Quaterniond id = Eigen::Quaterniond::Identity();
  EXPECT_EQ(SalientSectorMask(id, Eigen::Vector3d::UnitZ(), 0.1, 8), 0b00011000u);
  EXPECT_EQ(SalientSectorMask(id, Eigen::Vector3d::UnitX(), 0.1, 8), 0b01100000u);  // lon +pi/2
  EXPECT_EQ(SalientSectorMask(id, -Eigen::Vector3d::UnitZ(), 0.1, 8), 0b10000001u);  // wraps at +-pi
  EXPECT_EQ(SalientSectorMask(id, Eigen::Vector3d::UnitZ(), M_PI, 8), 0xffu);
  EXPECT_EQ(SalientSectorMask(id, Eigen::Vector3d::Zero(), 0.1, 8), 0xffu);
  // The sphere turned 90 degrees about y (its +z looks along world +x): world +x is its lon 0.
  const Eigen::Quaterniond turned(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitY()));
  EXPECT_EQ(SalientSectorMask(turned, Eigen::Vector3d::UnitX(), 0.1, 8), 0b00011000u);
  // A wider view takes the neighbours.
  EXPECT_EQ(SalientSectorMask(id, Eigen::Vector3d::UnitZ(), M_PI / 4 + 0.01, 8), 0b00111100u);
}

TEST(Blob, CorruptTruncatedAndUnknownCodecAreClearErrors) {
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeDepth(SmoothDepth(64, 32, 3)));
  std::string flipped = blob;
  flipped[blob.size() / 2] ^= 0x40;
  EXPECT_THAT(DecodeDepth(flipped), StatusIs(absl::StatusCode::kDataLoss, "checksum"));
  EXPECT_THAT(DecodeDepth(blob.substr(0, blob.size() - 3)), StatusIs(absl::StatusCode::kDataLoss, "truncated"));
  EXPECT_THAT(DecodeDepth(blob.substr(0, 10)), StatusIs(absl::StatusCode::kDataLoss, "truncated"));
  std::string magic = blob;
  magic[0] = 'X';
  EXPECT_THAT(DecodeDepth(magic), StatusIs(absl::StatusCode::kDataLoss, "magic"));
  // A valid blob with an unknown codec id: rebuild the checksum so only the codec is wrong.
  BlobHeader h;
  std::string_view payload;
  ASSERT_OK(ParseBlob(blob, &h, &payload));
  std::string unknown = AssembleBlob(h, payload);
  unknown[5] = char(200);
  const uint32_t crc = Crc32(std::string_view(unknown).substr(kBlobHeaderSize),
                             Crc32(std::string_view(unknown).substr(0, kBlobHeaderSize - 4)));
  for (int i = 0; i < 4; ++i) unknown[36 + i] = char((crc >> (8 * i)) & 0xff);
  EXPECT_THAT(DecodeDepth(unknown), StatusIs(absl::StatusCode::kUnimplemented, "unknown codec"));
  // A blob of another channel.
  ASSERT_OK_AND_ASSIGN(std::string rgb, EncodeImage(Texture(8, 8, 3, 1)));
  EXPECT_THAT(DecodeDepth(rgb), StatusIs(absl::StatusCode::kInvalidArgument, "channel"));
}

using ::spheremap::testing::ForgedBlob;

TEST(Blob, HeadersOverTheCapsAreDataLossBeforeAnyAllocation) {
  // The probes of issue 22: saliency of 2^31-1 x 2^31-1 (bad_alloc before), RGB of 4294967295 x 1
  // (length_error before).
  std::string n_all(4, '\xff');
  n_all += char(4);
  const std::string sal = ForgedBlob(Channel::kSaliency, Codec::kSaliencyChunked, 0, 0x7fffffff, 0x7fffffff,
                                     uint64_t(0xffffffff) * 4, kSaliencyChunk, n_all);
  EXPECT_THAT(DecodeSaliency(sal), StatusIs(absl::StatusCode::kDataLoss, "caps"));
  const std::string rgb = ForgedBlob(Channel::kRgb, Codec::kImageZstdFiltered, 3, 0xffffffffu, 1,
                                     uint64_t(0xffffffffu) * 3, 0, "x");
  EXPECT_THAT(DecodeImage(rgb), StatusIs(absl::StatusCode::kDataLoss, "caps"));
  // Within the caps but more indices than the image has pixels.
  const std::string many = ForgedBlob(Channel::kSaliency, Codec::kSaliencyChunked, 0, 16, 16, uint64_t(1000) * 4,
                                      kSaliencyChunk, std::string("\xe8\x03\x00\x00\x02", 5) + "zz");
  EXPECT_THAT(DecodeSaliency(many), StatusIs(absl::StatusCode::kDataLoss, "inconsistent"));
  // A PNG payload that claims 20000 x 20000 inside a blob whose header says 16 x 16: refused from
  // the PNG's header, before OpenCV allocates.
  ASSERT_OK_AND_ASSIGN(std::string png, EncodeImage(Texture(16, 16, 1, 3), {Codec::kImagePng}));
  BlobHeader h;
  std::string_view payload;
  ASSERT_OK(ParseBlob(png, &h, &payload));
  std::string big(payload);
  for (int off : {16, 20}) {
    big[off] = 0;
    big[off + 1] = 0;
    big[off + 2] = char(0x4e);
    big[off + 3] = char(0x20);
  }
  EXPECT_THAT(DecodeImage(AssembleBlob(h, big)), StatusIs(absl::StatusCode::kDataLoss, "another size"));
}

TEST(Blob, EveryFlippedByteIsDetected) {
  ASSERT_OK_AND_ASSIGN(std::string blob, EncodeImage(Texture(16, 16, 1, 2)));
  for (size_t i = 0; i < blob.size(); ++i) {
    std::string b = blob;
    b[i] ^= 0x01;
    EXPECT_FALSE(DecodeImage(b).ok()) << "byte " << i;
  }
}

}  // namespace
}  // namespace spheremap::mapstore
