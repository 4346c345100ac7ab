#include "residual_coder.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <memory>

#include "range_coder.h"

namespace spheremap::mapstore {
namespace {

// The encoder and the decoder run the same binarisation: Bit() codes `bit` (encoder) or returns
// the decoded one (decoder, which ignores the argument).
struct Encoding {
  static constexpr bool kEncoding = true;
  RangeEncoder rc;
  double bits = 0;  // -log2 of the probabilities of the bits coded
  int Bit(BitModel& m, int bit) {
    static const std::array<float, (1 << BitModel::kBits) + 1> kCost = [] {
      std::array<float, (1 << BitModel::kBits) + 1> t{};
      for (int p = 1; p <= (1 << BitModel::kBits); ++p) t[p] = float(-std::log2(double(p) / (1 << BitModel::kBits)));
      t[0] = t[1];
      return t;
    }();
    bits += kCost[bit ? (1 << BitModel::kBits) - m.p : m.p];
    rc.Encode(m, bit);
    return bit;
  }
};
struct Decoding {
  static constexpr bool kEncoding = false;
  explicit Decoding(std::string_view in) : rc(in) {}
  RangeDecoder rc;
  int Bit(BitModel& m, int) { return rc.Decode(m); }
};

// Contexts: the magnitudes of the left and upper residuals (0, 1, 2, 3+) and whether the
// upper-right one is zero; the sign by the signs of the left and upper residuals.
constexpr int kContexts = 4 * 4 * 4;
constexpr int kSignContexts = 9;
constexpr int kMaxPrefix = 32;

struct Models {
  BitModel zero[kContexts], one[kContexts], two[kContexts], sign[kSignContexts];
  BitModel prefix[4][kMaxPrefix + 1], mantissa[kMaxPrefix];
  BitModel extra_prefix[kMaxPrefix + 1], extra_mantissa[kMaxPrefix];
};

inline int Mag3(int32_t r) { return r == 0 ? 0 : r == 1 || r == -1 ? 1 : r == 2 || r == -2 ? 2 : 3; }
inline int Sign3(int32_t r) { return r > 0 ? 2 : r < 0 ? 0 : 1; }
// Context of a residual from its coded neighbours (0 where there is none).
inline int ResidualContext(int32_t l, int32_t u, int32_t ur, int32_t ul) {
  return (Mag3(l) * 4 + Mag3(u)) * 4 + (ur != 0) + 2 * (ul != 0);
}
inline int SignContext(int32_t l, int32_t u) { return Sign3(l) * 3 + Sign3(u); }


// Exp-Golomb of v >= 0 with adaptive bits: the length of v + 1 in unary, then its bits below
// the leading one. Returns v; sets *bad when a decoded value does not fit 32 bits.
template <class C>
uint32_t CodeExpGolomb(C& c, BitModel* prefix, BitModel* mantissa, uint32_t v, bool* bad) {
  const uint64_t u = uint64_t(v) + 1;
  const int len = C::kEncoding ? 63 - __builtin_clzll(u) : 0;
  int k = 0;
  while (k < kMaxPrefix && c.Bit(prefix[k], k < len)) ++k;
  uint64_t value = 1;
  for (int i = k - 1; i >= 0; --i) value = (value << 1) | uint64_t(c.Bit(mantissa[i], int((u >> i) & 1)));
  if (value - 1 > 0xFFFFFFFFull) {
    *bad = true;
    return 0;
  }
  return uint32_t(value - 1);
}

template <class C>
int32_t CodeResidual(C& c, Models& m, int ctx, int sctx, int32_t r, bool* bad) {
  if (!c.Bit(m.zero[ctx], r != 0)) return 0;
  const int negative = c.Bit(m.sign[sctx], r < 0);
  const uint32_t mag = r < 0 ? uint32_t(-int64_t(r)) : uint32_t(r);
  uint32_t out;
  if (!c.Bit(m.one[ctx], mag > 1)) {
    out = 1;
  } else if (!c.Bit(m.two[ctx], mag > 2)) {
    out = 2;
  } else {
    out = 3 + CodeExpGolomb(c, m.prefix[ctx / 16], m.mantissa, mag - 3, bad);
  }
  // Residuals are differences modulo 2^32 of 32-bit codes: -2^31 has magnitude 2^31.
  return negative ? int32_t(uint32_t(0) - out) : int32_t(out);
}

// The whole image then the extra values; `res` is read (encoding) or written (decoding).
template <class C>
bool CodeAll(C& c, int32_t* res, int w, int h, std::vector<uint32_t>* extra) {
  auto m = std::make_unique<Models>();
  bool bad = false;
  for (int y = 0; y < h; ++y) {
    int32_t* row = res + size_t(y) * w;
    const int32_t* up = y > 0 ? row - w : nullptr;
    for (int x = 0; x < w; ++x) {
      const int32_t l = x > 0 ? row[x - 1] : 0;
      const int32_t u = up ? up[x] : 0;
      const int32_t ur = up && x + 1 < w ? up[x + 1] : 0;
      const int32_t ul = up && x > 0 ? up[x - 1] : 0;
      const int32_t r = CodeResidual(c, *m, ResidualContext(l, u, ur, ul), SignContext(l, u), C::kEncoding ? row[x] : 0, &bad);
      if (!C::kEncoding) row[x] = r;
    }
    if (bad) return false;
  }
  for (uint32_t& e : *extra) {
    const uint32_t v = CodeExpGolomb(c, m->extra_prefix, m->extra_mantissa, C::kEncoding ? e : 0, &bad);
    if (!C::kEncoding) e = v;
  }
  return !bad;
}

}  // namespace

// The per-pixel coders' state: the models, the residuals and known flags of this row and the one
// above.
struct PixelCoderState {
  PixelCoderState(int width, std::string_view coded) : w(width), dec(coded), res(2 * size_t(w), 0), known(2 * size_t(w), 0) {}
  int w;
  Encoding enc;
  Decoding dec;
  Models m;
  BitModel known_model[4];
  BitModel side[kSideContexts];
  std::vector<int32_t> res;  // [0, w): the row above, [w, 2w): this row
  std::vector<uint8_t> known;
  int rows = 0;
  bool bad = false;

  template <class C>
  void Pixel(C& c, int x, bool* is_known, int32_t* r) {
    if (x == 0) {
      std::copy(res.begin() + w, res.end(), res.begin());
      std::copy(known.begin() + w, known.end(), known.begin());
      if (rows++ == 0) {
        std::fill(res.begin(), res.begin() + w, 0);
        std::fill(known.begin(), known.begin() + w, 0);
      }
    }
    int32_t* row = res.data() + w;
    const int32_t* up = res.data();
    const uint8_t* krow = known.data() + w;
    const int kctx = (x > 0 ? krow[x - 1] : 1) + 2 * (rows > 1 ? known[x] : 1);
    *is_known = c.Bit(known_model[kctx], *is_known) != 0;
    known[w + x] = *is_known;
    if (!*is_known) {
      row[x] = 0;
      return;
    }
    const int32_t l = x > 0 ? row[x - 1] : 0;
    const int32_t ur = x + 1 < w ? up[x + 1] : 0;
    const int32_t ul = x > 0 ? up[x - 1] : 0;
    *r = CodeResidual(c, m, ResidualContext(l, up[x], ur, ul), SignContext(l, up[x]), *r, &bad);
    row[x] = *r;
  }
};

PixelResidualEncoder::PixelResidualEncoder(int w) : s_(std::make_unique<PixelCoderState>(w, std::string_view())) {}
PixelResidualEncoder::~PixelResidualEncoder() = default;
void PixelResidualEncoder::CodeSide(int context, int bit) { s_->enc.Bit(s_->side[context], bit); }
void PixelResidualEncoder::Code(int x, bool known, int32_t r) { s_->Pixel(s_->enc, x, &known, &r); }
double PixelResidualEncoder::bits() const { return s_->enc.bits; }
std::string PixelResidualEncoder::Finish() { return s_->enc.rc.Finish(); }

PixelResidualDecoder::PixelResidualDecoder(std::string_view coded, int w) : s_(std::make_unique<PixelCoderState>(w, coded)) {}
PixelResidualDecoder::~PixelResidualDecoder() = default;
int PixelResidualDecoder::CodeSide(int context) { return s_->dec.Bit(s_->side[context], 0); }
bool PixelResidualDecoder::Code(int x, bool* known, int32_t* r) {
  *r = 0;
  s_->Pixel(s_->dec, x, known, r);
  return !s_->bad;
}
bool PixelResidualDecoder::ok() const { return s_->dec.rc.ok(); }

std::string EncodeResiduals(const int32_t* res, int w, int h, const std::vector<uint32_t>& extra) {
  Encoding c;
  std::vector<uint32_t> e = extra;
  CodeAll(c, const_cast<int32_t*>(res), w, h, &e);  // encoding only reads res
  return c.rc.Finish();
}

bool DecodeResiduals(std::string_view coded, int w, int h, int32_t* res, std::vector<uint32_t>* extra) {
  Decoding c(coded);
  return CodeAll(c, res, w, h, extra) && c.rc.ok();
}

}  // namespace spheremap::mapstore
