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

}  // namespace
}  // namespace spheremap::mapstore
