#include "range_coder.h"

#include <cmath>
#include <limits>
#include <random>

#include "matchers.h"
#include "residual_coder.h"

namespace spheremap::mapstore {
namespace {

TEST(RangeCoder, RoundTripsDecisionsUnderAdaptiveModels) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> U(0, 1);
  const double p_one[4] = {0.5, 0.02, 0.97, 0.3};
  std::vector<int> bits, which;
  for (int i = 0; i < 100000; ++i) {
    const int m = int(rng() % 4);
    which.push_back(m);
    bits.push_back(U(rng) < p_one[m] ? 1 : 0);
  }
  BitModel enc_models[4];
  RangeEncoder enc;
  for (size_t i = 0; i < bits.size(); ++i) enc.Encode(enc_models[which[i]], bits[i]);
  const std::string coded = enc.Finish();
  BitModel dec_models[4];
  RangeDecoder dec(coded);
  for (size_t i = 0; i < bits.size(); ++i) ASSERT_EQ(dec.Decode(dec_models[which[i]]), bits[i]) << i;
  EXPECT_TRUE(dec.ok());
  // Close to the entropy of the four sources (a quarter of the decisions each).
  double bits_needed = 0;
  for (double p : p_one) bits_needed += 25000 * -(p * std::log2(p) + (1 - p) * std::log2(1 - p));
  EXPECT_LT(double(coded.size()) * 8, 1.05 * bits_needed + 64);
}

TEST(RangeCoder, ConstantStreamsCostAlmostNothingAndStillRoundTrip) {
  for (int bit : {0, 1}) {
    BitModel m;
    RangeEncoder enc;
    for (int i = 0; i < 100000; ++i) enc.Encode(m, bit);
    const std::string coded = enc.Finish();
    EXPECT_LT(coded.size(), 400u) << bit;  // the model saturates at ~1/128 of a bit
    BitModel d;
    RangeDecoder dec(coded);
    for (int i = 0; i < 100000; ++i) ASSERT_EQ(dec.Decode(d), bit) << i;
    EXPECT_TRUE(dec.ok());
  }
}

TEST(RangeCoder, ReadingPastATruncatedStreamIsReported) {
  std::mt19937 rng(4);
  BitModel m;
  RangeEncoder enc;
  for (int i = 0; i < 20000; ++i) enc.Encode(m, int(rng() & 1));
  const std::string coded = enc.Finish();
  BitModel d;
  RangeDecoder dec(std::string_view(coded).substr(0, coded.size() / 2));
  for (int i = 0; i < 20000; ++i) dec.Decode(d);
  EXPECT_FALSE(dec.ok());
}

TEST(ResidualCoder, RoundTripsExtremeResidualsAndExtraValues) {
  const int w = 7, h = 5;
  std::vector<int32_t> res(w * h);
  std::mt19937 rng(5);
  for (auto& r : res) r = int32_t(rng() % 7) - 3;
  res[3] = std::numeric_limits<int32_t>::min();
  res[4] = std::numeric_limits<int32_t>::max();
  res[10] = 1 << 20;
  res[11] = -(1 << 20);
  const std::vector<uint32_t> extra = {0, 1, 2, 3, 1000, 0xFFFFFFFEu, 0xFFFFFFFFu};
  const std::string coded = EncodeResiduals(res.data(), w, h, extra);
  std::vector<int32_t> back(w * h, 99);
  std::vector<uint32_t> extra_back(extra.size(), 7);
  ASSERT_TRUE(DecodeResiduals(coded, w, h, back.data(), &extra_back));
  EXPECT_EQ(back, res);
  EXPECT_EQ(extra_back, extra);
  // Cut short: an error, not a result.
  EXPECT_FALSE(DecodeResiduals(std::string_view(coded).substr(0, coded.size() - 3), w, h, back.data(), &extra_back));
}

TEST(ResidualCoder, PixelCoderRoundTripsFlagsResidualsAndSideBits) {
  // A pixel at a time, as the near-lossless layout codes: side bits first, then per pixel a known
  // flag and (when known) a residual, extremes included; the bit estimate tracks the real size.
  const int w = 13, h = 11;
  std::mt19937 rng(9);
  std::vector<int> side(40);
  for (auto& b : side) b = int(rng() % 4 == 0);
  std::vector<uint8_t> known(w * h);
  std::vector<int32_t> res(w * h, 0);
  for (int i = 0; i < w * h; ++i) {
    known[i] = rng() % 5 != 0;
    if (known[i]) res[i] = rng() % 3 == 0 ? int32_t(rng() % 9) - 4 : 0;
  }
  res[5] = known[5] ? std::numeric_limits<int32_t>::min() : 0;
  res[20] = known[20] ? std::numeric_limits<int32_t>::max() : 0;
  PixelResidualEncoder enc(w);
  for (size_t i = 0; i < side.size(); ++i) enc.CodeSide(int(i % kSideContexts), side[i]);
  for (int i = 0; i < w * h; ++i) enc.Code(i % w, known[i] != 0, res[i]);
  const double estimate = enc.bits();
  const std::string coded = enc.Finish();
  EXPECT_NEAR(coded.size() * 8.0, estimate, 0.05 * estimate + 48);
  PixelResidualDecoder dec(coded, w);
  for (size_t i = 0; i < side.size(); ++i) ASSERT_EQ(dec.CodeSide(int(i % kSideContexts)), side[i]) << i;
  for (int i = 0; i < w * h; ++i) {
    bool k = false;
    int32_t r = 7;
    ASSERT_TRUE(dec.Code(i % w, &k, &r)) << i;
    ASSERT_EQ(k, known[i] != 0) << i;
    if (k) {
      ASSERT_EQ(r, res[i]) << i;
    }
  }
  EXPECT_TRUE(dec.ok());
  // Cut short: reported.
  PixelResidualDecoder cut(std::string_view(coded).substr(0, coded.size() / 2), w);
  for (size_t i = 0; i < side.size(); ++i) cut.CodeSide(int(i % kSideContexts));
  bool k;
  int32_t r;
  for (int i = 0; i < w * h; ++i) cut.Code(i % w, &k, &r);
  EXPECT_FALSE(cut.ok());
}

}  // namespace
}  // namespace spheremap::mapstore
