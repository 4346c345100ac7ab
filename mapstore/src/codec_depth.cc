// Depth codecs: quantise (1 mm range, or inverse depth at a stated step), predict each pixel from
// its neighbours, zig-zag the residuals and store them as 8- or 16-bit values in byte planes
// (residuals that do not fit, at depth edges, go to an exception list), then zstd.
//
// Payload: u8 predictor, u8 layout, u32 exception count, [u32 palette size],
//          zstd(low plane[n] | high plane[n] (16-bit layout) | exceptions[count] as u32 LE |
//               palette deltas[size] as u32 LE).
// layout: 1 = 16-bit residuals in two planes, 2 = 8-bit residuals in one plane; | 0x80 = palette.
// Layout 3 (context-coded, residual_coder.h) instead: u8 predictor, u8 layout, u32 0, [u32 palette
// size], the range-coded residuals (signed, modulo 2^32) followed by the palette deltas.
// Layout 4 (near-lossless, inverse depth only, depth_near_lossless.h): u8 0, u8 4, u32 0,
// u16 substeps, the range-coded stream.
// Palette: depth from a disparity-based sensor takes few distinct values (one per disparity step:
// 192 in an open3d_rgbd frame), so a jump of one step is a residual of one in the index of the
// sorted distinct values and a large one in millimetres. The encoder tries it when a sample of the
// image has few distinct values and keeps whichever is smaller.
// The decoder works a row at a time in vectorised passes (measured in PERFORMANCE.md).

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "bytes.h"
#include "depth_near_lossless.h"
#include "mapstore/codec.h"
#include "predict.h"
#include "residual_coder.h"
#include "zstd_util.h"

namespace spheremap::mapstore {
namespace {

constexpr uint8_t kLayoutU16Exceptions = 1;  // residuals as 16 bits in two byte planes
constexpr uint8_t kLayoutU8Exceptions = 2;   // residuals as 8 bits in one byte plane
constexpr uint8_t kLayoutContext = 3;        // residuals range-coded with neighbour contexts
constexpr uint8_t kLayoutNearLossless = 4;   // residuals quantised, not values (inverse depth)
constexpr uint8_t kLayoutPalette = 0x80;     // flag: the values are indices into a palette
constexpr uint32_t kEscape = 0xFFFF;
constexpr uint32_t kEscape8 = 0xFF;
// The one-plane layout is used when at most this fraction of residuals needs an exception
// (smooth depth): it halves what zstd has to produce and the decoder has to read.
constexpr double kU8MaxExceptionFraction = 0.03;

inline uint32_t QuantiseMm(float d) {
  if (!(d > 0.f) || !std::isfinite(d)) return 0;
  const double q = std::round(double(d) * 1000.0);
  return q >= 4294967295.0 ? 4294967295u : static_cast<uint32_t>(q);
}

inline uint32_t QuantiseInverse(float d, double step) {
  if (!(d > 0.f) || !std::isfinite(d)) return 0;
  const double q = std::round(1.0 / (double(d) * step));
  if (q < 1.0) return 1;  // farther than 1/step metres: clamped to the farthest code
  return q >= 4294967295.0 ? 4294967295u : static_cast<uint32_t>(q);
}

// MED on quantised values, in 64-bit to avoid overflow.
inline uint32_t Med(uint32_t a, uint32_t b, uint32_t c) {
  return static_cast<uint32_t>(MedPredict<int64_t>(a, b, c));
}

// The prediction of pixel x of row `row` (y > 0: `up` is the row above) with the stored predictor
// (Predictor's values: 0 left, 1 MED, 2 planar); the first column predicts from above, the first
// row from the left. The encoder and the context-coded decoder share it (the zstd layouts'
// decoder has its own vectorised passes of the same rule).
inline uint32_t PredictAt(int predictor, const uint32_t* row, const uint32_t* up, int x, int y) {
  if (x == 0) return y == 0 ? 0 : up[0];
  if (predictor == 0 || y == 0) return row[x - 1];
  if (predictor == 1) return Med(row[x - 1], up[x], up[x - 1]);
  return row[x - 1] + up[x] - up[x - 1];
}

// The palette as stored: its first value and then the differences of the sorted values.
std::vector<uint32_t> PaletteDeltas(const std::vector<uint32_t>& palette) {
  std::vector<uint32_t> deltas;
  deltas.reserve(palette.size());
  uint32_t last = 0;
  for (uint32_t p : palette) {
    deltas.push_back(p - last);
    last = p;
  }
  return deltas;
}

// The distinct values of `q` when they are few enough for a palette to pay, sorted; empty
// otherwise. A sample of 4,096 pixels decides first (at most 256 values in it: a disparity-based
// sensor's 640x480 frame has ~200 in all, smooth rendered depth thousands), so that dense depth
// costs no sort of the whole image.
std::vector<uint32_t> FewDistinctValues(const std::vector<uint32_t>& q) {
  const size_t stride = std::max<size_t>(1, q.size() / 4096);
  std::vector<uint32_t> v;
  for (size_t i = 0; i < q.size(); i += stride) v.push_back(q[i]);
  std::sort(v.begin(), v.end());
  if (std::unique(v.begin(), v.end()) - v.begin() > 256) return {};
  v = q;
  std::sort(v.begin(), v.end());
  v.erase(std::unique(v.begin(), v.end()), v.end());
  if (v.size() > 65536) return {};
  return v;
}

// Payload of quantised values `q` (w x h) with one predictor, as indices into `palette` when it
// is not empty.
Status EncodePayload(const std::vector<uint32_t>& q, int w, int h, Predictor predictor,
                     const std::vector<uint32_t>& palette, int level, bool context, std::string* payload) {
  const size_t n = size_t(w) * h;
  std::vector<uint32_t> idx;
  const uint32_t* v = q.data();
  if (!palette.empty()) {
    idx.resize(n);
    for (size_t i = 0; i < n; ++i) {
      idx[i] = static_cast<uint32_t>(std::lower_bound(palette.begin(), palette.end(), q[i]) - palette.begin());
    }
    v = idx.data();
  }
  std::vector<uint32_t> res(n);
  size_t beyond8 = 0;
  for (int y = 0; y < h; ++y) {
    const uint32_t* row = v + size_t(y) * w;
    const uint32_t* prev_row = row - w;  // read only for y > 0
    for (int x = 0; x < w; ++x) {
      const uint32_t pred = PredictAt(int(predictor), row, prev_row, x, y);
      const uint32_t r = context ? row[x] - pred : ZigZag(static_cast<int32_t>(row[x] - pred));
      res[size_t(y) * w + x] = r;
      beyond8 += r >= kEscape8;
    }
  }
  if (context) {
    payload->clear();
    PutU8(payload, static_cast<uint8_t>(predictor));
    PutU8(payload, static_cast<uint8_t>(kLayoutContext | (palette.empty() ? 0 : kLayoutPalette)));
    PutU32(payload, 0);
    if (!palette.empty()) PutU32(payload, static_cast<uint32_t>(palette.size()));
    *payload += EncodeResiduals(reinterpret_cast<const int32_t*>(res.data()), w, h, PaletteDeltas(palette));
    return absl::OkStatus();
  }
  uint8_t layout = beyond8 <= kU8MaxExceptionFraction * n ? kLayoutU8Exceptions : kLayoutU16Exceptions;
  const uint32_t escape = layout == kLayoutU8Exceptions ? kEscape8 : kEscape;
  const int planes = layout == kLayoutU8Exceptions ? 1 : 2;
  std::string raw(planes * n, '\0');
  std::vector<uint32_t> exceptions;
  for (size_t i = 0; i < n; ++i) {
    uint32_t r = res[i];
    if (r >= escape) {
      exceptions.push_back(r);
      r = escape;
    }
    raw[i] = static_cast<char>(r & 0xff);
    if (planes == 2) raw[n + i] = static_cast<char>(r >> 8);
  }
  for (uint32_t e : exceptions) PutU32(&raw, e);
  for (uint32_t d : PaletteDeltas(palette)) PutU32(&raw, d);
  if (!palette.empty()) layout |= kLayoutPalette;
  std::string packed;
  SM_RETURN_IF_ERROR(ZstdCompress(raw, level, &packed));
  payload->clear();
  PutU8(payload, static_cast<uint8_t>(predictor));
  PutU8(payload, layout);
  PutU32(payload, static_cast<uint32_t>(exceptions.size()));
  if (!palette.empty()) PutU32(payload, static_cast<uint32_t>(palette.size()));
  *payload += packed;
  return absl::OkStatus();
}

}  // namespace

Result<std::string> EncodeDepth(const ImageF& depth, const DepthCodecOptions& options) {
  if (depth.channels != 1 || depth.width <= 0 || depth.height <= 0 || depth.data.size() != depth.pixels()) {
    return absl::InvalidArgumentError("EncodeDepth: need a non-empty single-channel image");
  }
  const bool inverse = options.codec == Codec::kDepthInverse;
  if (!inverse && options.codec != Codec::kDepthLosslessMm) {
    return absl::InvalidArgumentError(std::string("EncodeDepth: codec ") + CodecName(options.codec) +
                                      " is not a depth codec");
  }
  if (inverse && !(options.inverse_step > 0 && std::isfinite(options.inverse_step))) {
    return absl::InvalidArgumentError("EncodeDepth: inverse_step must be positive");
  }
  const int w = depth.width, h = depth.height;
  const size_t n = depth.pixels();
  std::vector<uint32_t> q(n);
  for (size_t i = 0; i < n; ++i) {
    q[i] = inverse ? QuantiseInverse(depth.data[i], options.inverse_step) : QuantiseMm(depth.data[i]);
  }
  const int level = options.zstd_level != 0 ? options.zstd_level : (n <= 400000 ? 19 : 9);
  std::vector<Predictor> predictors = {options.predictor};
  if (options.predictor == Predictor::kAuto) predictors = {Predictor::kLeft, Predictor::kPlanar};
  std::vector<std::vector<uint32_t>> palettes = {{}};
  if (options.palette) {
    std::vector<uint32_t> p = FewDistinctValues(q);
    if (!p.empty()) palettes.push_back(std::move(p));
  }
  std::vector<bool> coders;  // false: byte planes + zstd, true: context-coded
  if (options.entropy != DepthEntropy::kContext) coders.push_back(false);
  if (options.entropy == DepthEntropy::kContext || (options.entropy == DepthEntropy::kAuto && inverse)) coders.push_back(true);
  // Every combination tried; the smallest payload kept (the first on a tie: zstd, no palette, left).
  std::string payload, candidate;
  for (bool context : coders) {
    for (const auto& palette : palettes) {
      for (Predictor predictor : predictors) {
        SM_RETURN_IF_ERROR(EncodePayload(q, w, h, predictor, palette, level, context, &candidate));
        if (payload.empty() || candidate.size() < payload.size()) std::swap(payload, candidate);
      }
    }
  }
  if (inverse && options.entropy == DepthEntropy::kAuto) {
    candidate.clear();
    PutU8(&candidate, 0);
    PutU8(&candidate, kLayoutNearLossless);
    PutU32(&candidate, 0);
    PutU16(&candidate, uint16_t(kNearLosslessSubsteps));
    candidate += EncodeNearLosslessInverse(depth.data.data(), w, h, options.inverse_step, kNearLosslessSubsteps);
    if (payload.empty() || candidate.size() < payload.size()) std::swap(payload, candidate);
  }
  BlobHeader header;
  header.codec = options.codec;
  header.channel = Channel::kDepth;
  header.elements = 1;
  header.width = w;
  header.height = h;
  header.raw_size = n * sizeof(float);
  header.param = inverse ? options.inverse_step : 0.001;
  return AssembleBlob(header, payload);
}

namespace {

// The decoder's loops over residual planes, exceptions and predictors, a row at a time in passes
// of four or sixteen pixels (SSE2, which every x86-64 has; scalar loops elsewhere and for the
// tails): residuals widened and un-zig-zagged; escapes (found with memchr) patched from the
// exception list; the prediction, which for left and planar is a prefix sum of the row's residuals
// (planar: v[x] - up[x] = v[x-1] - up[x-1] + r[x]) plus the row above or its first value; then
// the conversion to metres (or a palette lookup). MED keeps its per-pixel loop.

// res[x] = UnZigZag(l[x] | hh[x] << 8) (hh only read with two planes).
template <int Planes>
void WidenResiduals(const uint8_t* l, const uint8_t* hh, int w, uint32_t* res) {
  int x = 0;
#if defined(__SSE2__)
  const __m128i zero = _mm_setzero_si128(), one = _mm_set1_epi32(1);
  for (; x + 16 <= w; x += 16) {
    const __m128i b = _mm_loadu_si128(reinterpret_cast<const __m128i*>(l + x));
    const __m128i c = Planes == 2 ? _mm_loadu_si128(reinterpret_cast<const __m128i*>(hh + x)) : zero;
    const __m128i lo16 = _mm_unpacklo_epi8(b, c), hi16 = _mm_unpackhi_epi8(b, c);
    const __m128i z[4] = {_mm_unpacklo_epi16(lo16, zero), _mm_unpackhi_epi16(lo16, zero),
                          _mm_unpacklo_epi16(hi16, zero), _mm_unpackhi_epi16(hi16, zero)};
    for (int k = 0; k < 4; ++k) {
      const __m128i r = _mm_xor_si128(_mm_srli_epi32(z[k], 1), _mm_sub_epi32(zero, _mm_and_si128(z[k], one)));
      _mm_storeu_si128(reinterpret_cast<__m128i*>(res + x + 4 * k), r);
    }
  }
#endif
  for (; x < w; ++x) {
    const uint32_t z = Planes == 1 ? uint32_t(l[x]) : (uint32_t(l[x]) | (uint32_t(hh[x]) << 8));
    res[x] = (z >> 1) ^ (0u - (z & 1u));
  }
}

// row[x] = (Planar ? up[x] : start) + res[0] + ... + res[x]. Sixteen pixels per step: four
// in-register prefix sums chained inside the step, so that only one add and one shuffle per
// sixteen pixels wait on the previous step (4 at a time: ~1 cycle per pixel, as slow as scalar).
template <bool Planar>
void PrefixRow(const uint32_t* res, const uint32_t* up, uint32_t start, int w, uint32_t* row) {
  int x = 0;
  uint32_t acc = Planar ? 0 : start;
#if defined(__SSE2__)
  __m128i carry = _mm_set1_epi32(static_cast<int>(acc));
  for (; x + 16 <= w; x += 16) {
    __m128i v[4];
    for (int k = 0; k < 4; ++k) {
      v[k] = _mm_loadu_si128(reinterpret_cast<const __m128i*>(res + x + 4 * k));
      v[k] = _mm_add_epi32(v[k], _mm_slli_si128(v[k], 4));
      v[k] = _mm_add_epi32(v[k], _mm_slli_si128(v[k], 8));
    }
    for (int k = 1; k < 4; ++k) v[k] = _mm_add_epi32(v[k], _mm_shuffle_epi32(v[k - 1], _MM_SHUFFLE(3, 3, 3, 3)));
    for (int k = 0; k < 4; ++k) {
      v[k] = _mm_add_epi32(v[k], carry);
      const __m128i r = Planar ? _mm_add_epi32(v[k], _mm_loadu_si128(reinterpret_cast<const __m128i*>(up + x + 4 * k))) : v[k];
      _mm_storeu_si128(reinterpret_cast<__m128i*>(row + x + 4 * k), r);
    }
    carry = _mm_shuffle_epi32(v[3], _MM_SHUFFLE(3, 3, 3, 3));
  }
  acc = static_cast<uint32_t>(_mm_cvtsi128_si32(carry));
#endif
  for (; x < w; ++x) {
    acc += res[x];
    row[x] = Planar ? up[x] + acc : acc;
  }
}

// True when every q[x] < limit.
inline bool AllBelow(const uint32_t* q, int w, uint32_t limit) {
  int x = 0;
  bool bad = false;
#if defined(__SSE2__)
  // Unsigned compare as signed after flipping the sign bits.
  const __m128i flip = _mm_set1_epi32(static_cast<int>(0x80000000u));
  const __m128i last = _mm_set1_epi32(static_cast<int>((limit - 1) ^ 0x80000000u));
  __m128i any = _mm_setzero_si128();
  for (; x + 4 <= w; x += 4) {
    const __m128i v = _mm_xor_si128(_mm_loadu_si128(reinterpret_cast<const __m128i*>(q + x)), flip);
    any = _mm_or_si128(any, _mm_cmpgt_epi32(v, last));
  }
  bad = _mm_movemask_epi8(any) != 0;
#endif
  for (; x < w; ++x) bad |= q[x] >= limit;
  return !bad;
}

// uint32 -> float through int32 (SSE2 has no unsigned conversion): exact below 2^31.
inline float U32ToFloat(uint32_t v) {
  return static_cast<float>(static_cast<int32_t>(v & 0x7FFFFFFFu)) + static_cast<float>(static_cast<int32_t>(v >> 31)) * 2147483648.f;
}

// dst[x] = metres of quantised value q[x]: q * scale, or inv_step / q (0 = unknown).
template <bool Inverse>
void ToMetres(const uint32_t* q, int w, float scale, float inv_step, float* dst) {
  int x = 0;
#if defined(__SSE2__)
  const __m128i low31 = _mm_set1_epi32(0x7FFFFFFF), zero = _mm_setzero_si128();
  const __m128 two31 = _mm_set1_ps(2147483648.f), s = _mm_set1_ps(scale), is = _mm_set1_ps(inv_step);
  for (; x + 4 <= w; x += 4) {
    const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(q + x));
    const __m128 f = _mm_add_ps(_mm_cvtepi32_ps(_mm_and_si128(v, low31)), _mm_mul_ps(_mm_cvtepi32_ps(_mm_srli_epi32(v, 31)), two31));
    __m128 m;
    if (Inverse) {
      m = _mm_andnot_ps(_mm_castsi128_ps(_mm_cmpeq_epi32(v, zero)), _mm_div_ps(is, f));
    } else {
      m = _mm_mul_ps(f, s);
    }
    _mm_storeu_ps(dst + x, m);
  }
#endif
  for (; x < w; ++x) dst[x] = Inverse ? (q[x] == 0 ? 0.f : inv_step / U32ToFloat(q[x])) : U32ToFloat(q[x]) * scale;
}

// The palette's values from their stored deltas (in place), then their metres through the same
// conversion as the plain layout's, so that both layouts decode to the same floats.
void PaletteMetres(bool inverse, float scale, float inv_step, std::vector<uint32_t>* palette, std::vector<float>* lut) {
  uint32_t v = 0;
  for (uint32_t& p : *palette) p = v += p;
  lut->resize(palette->size());
  if (inverse) {
    ToMetres<true>(palette->data(), int(palette->size()), scale, inv_step, lut->data());
  } else {
    ToMetres<false>(palette->data(), int(palette->size()), scale, inv_step, lut->data());
  }
}

// One row of quantised values (or palette indices when lut is not null) to metres; false (and the
// row zeroed) when an index is outside the palette.
template <bool Inverse>
bool QuantisedRowToMetres(const uint32_t* q, int w, float scale, float inv_step, const float* lut, uint32_t lut_size,
                          float* dst) {
  if (lut == nullptr) {
    ToMetres<Inverse>(q, w, scale, inv_step, dst);
    return true;
  }
  if (!AllBelow(q, w, lut_size)) {
    std::fill(dst, dst + w, 0.f);
    return false;
  }
  int x = 0;
#if defined(__SSE2__)
  // Four pixels per store: the scalar loop's one store per pixel was the decode's bottleneck.
  for (; x + 4 <= w; x += 4) _mm_storeu_ps(dst + x, _mm_setr_ps(lut[q[x]], lut[q[x + 1]], lut[q[x + 2]], lut[q[x + 3]]));
#endif
  for (; x < w; ++x) dst[x] = lut[q[x]];
  return true;
}

// The palette layout with left prediction (a disparity sensor's depth), pixels [x0, x1) of a row
// free of escapes: residuals to metres in one pass of sixteen pixels (widen, un-zig-zag, prefix
// sum from *acc, palette lookup) instead of four passes over row buffers; *acc ends as the last
// index. False when an index falls outside the palette (checked before any lookup).
template <int Planes>
bool FusedLeftPaletteSegment(const uint8_t* l, const uint8_t* hh, int x0, int x1, uint32_t* acc_io, const float* lut,
                             uint32_t lut_size, float* dst) {
  uint32_t acc = *acc_io;
  int x = x0;
#if defined(__SSE2__)
  const __m128i zero = _mm_setzero_si128(), one = _mm_set1_epi32(1);
  const __m128i flip = _mm_set1_epi32(static_cast<int>(0x80000000u));
  const __m128i last = _mm_set1_epi32(static_cast<int>((lut_size - 1) ^ 0x80000000u));
  __m128i carry = _mm_set1_epi32(static_cast<int>(acc));
  alignas(16) uint32_t idx[16];
  for (; x + 16 <= x1; x += 16) {
    const __m128i b = _mm_loadu_si128(reinterpret_cast<const __m128i*>(l + x));
    const __m128i c = Planes == 2 ? _mm_loadu_si128(reinterpret_cast<const __m128i*>(hh + x)) : zero;
    const __m128i lo16 = _mm_unpacklo_epi8(b, c), hi16 = _mm_unpackhi_epi8(b, c);
    __m128i v[4] = {_mm_unpacklo_epi16(lo16, zero), _mm_unpackhi_epi16(lo16, zero), _mm_unpacklo_epi16(hi16, zero),
                    _mm_unpackhi_epi16(hi16, zero)};
    for (int k = 0; k < 4; ++k) {
      v[k] = _mm_xor_si128(_mm_srli_epi32(v[k], 1), _mm_sub_epi32(zero, _mm_and_si128(v[k], one)));
      v[k] = _mm_add_epi32(v[k], _mm_slli_si128(v[k], 4));
      v[k] = _mm_add_epi32(v[k], _mm_slli_si128(v[k], 8));
    }
    for (int k = 1; k < 4; ++k) v[k] = _mm_add_epi32(v[k], _mm_shuffle_epi32(v[k - 1], _MM_SHUFFLE(3, 3, 3, 3)));
    __m128i beyond = zero;
    for (int k = 0; k < 4; ++k) {
      v[k] = _mm_add_epi32(v[k], carry);
      beyond = _mm_or_si128(beyond, _mm_cmpgt_epi32(_mm_xor_si128(v[k], flip), last));
      _mm_store_si128(reinterpret_cast<__m128i*>(idx + 4 * k), v[k]);
    }
    if (_mm_movemask_epi8(beyond) != 0) return false;
    carry = _mm_shuffle_epi32(v[3], _MM_SHUFFLE(3, 3, 3, 3));
    for (int i = 0; i < 16; i += 4) {
      _mm_storeu_ps(dst + x + i, _mm_setr_ps(lut[idx[i]], lut[idx[i + 1]], lut[idx[i + 2]], lut[idx[i + 3]]));
    }
  }
  acc = static_cast<uint32_t>(_mm_cvtsi128_si32(carry));
#endif
  for (; x < x1; ++x) {
    const uint32_t z = Planes == 1 ? uint32_t(l[x]) : (uint32_t(l[x]) | (uint32_t(hh[x]) << 8));
    acc += (z >> 1) ^ (0u - (z & 1u));
    if (acc >= lut_size) return false;
    dst[x] = lut[acc];
  }
  *acc_io = acc;
  return true;
}

struct RowDecoder {
  const uint8_t* lo;
  const uint8_t* hi;
  const uint8_t* exc;
  uint32_t n_exc;
  int w, h;
  float scale, inv_step;
  float* out;
  const float* lut;   // metres of each palette index (palette layout), else null
  uint32_t lut_size;  // indices at or beyond it are corrupt
  uint32_t next_exc = 0;
  bool index_ok = true;
  std::vector<uint32_t> rows;  // the row above, this row (quantised), this row's residuals

  // Residuals of one row, escapes replaced by their exceptions; false when the list runs out.
  template <int Planes>
  bool Residuals(const uint8_t* l, const uint8_t* hh, uint32_t* res) {
    WidenResiduals<Planes>(l, hh, w, res);
    // An escape has every byte 0xFF: look for its low byte, then check the high one.
    static_assert(kEscape8 == 0xFF && kEscape == 0xFFFF, "the escape scan looks for 0xFF bytes");
    bool ok = true;
    const uint8_t* p = l;
    const uint8_t* const end = l + w;
    while (p < end && (p = static_cast<const uint8_t*>(std::memchr(p, 0xFF, size_t(end - p)))) != nullptr) {
      const int x = int(p - l);
      ++p;
      if (Planes == 2 && hh[x] != 0xFF) continue;
      if (next_exc >= n_exc) {
        ok = false;
        res[x] = 0;
        continue;
      }
      res[x] = uint32_t(UnZigZag(LoadU32(exc + 4 * size_t(next_exc++))));
    }
    return ok;
  }

  // One row of the palette layout with left prediction: fused segments between the escapes, each
  // escape from the exception list; *first = the row's first index. False when the exception list
  // runs out; an index outside the palette clears index_ok and zeroes the row.
  template <int Planes>
  bool LeftPaletteRow(const uint8_t* l, const uint8_t* hh, uint32_t start, float* dst, uint32_t* first) {
    auto is_escape = [&](int x) { return l[x] == 0xFF && (Planes == 1 || hh[x] == 0xFF); };
    // The first index, read before the row is decoded (its residual or its exception).
    if (w > 0) {
      const uint32_t z = Planes == 1 ? uint32_t(l[0]) : (uint32_t(l[0]) | (uint32_t(hh[0]) << 8));
      *first = start + (is_escape(0) ? (next_exc < n_exc ? uint32_t(UnZigZag(LoadU32(exc + 4 * size_t(next_exc)))) : 0u)
                                     : ((z >> 1) ^ (0u - (z & 1u))));
    }
    uint32_t acc = start;
    bool ok = true, in_range = true;
    for (int x = 0; x < w && in_range;) {
      int e = x;  // the next escape
      while (e < w) {
        const void* p = std::memchr(l + e, 0xFF, size_t(w - e));
        e = p ? int(static_cast<const uint8_t*>(p) - l) : w;
        if (e == w || is_escape(e)) break;
        ++e;
      }
      in_range = FusedLeftPaletteSegment<Planes>(l, hh, x, e, &acc, lut, lut_size, dst);
      if (e == w || !in_range) break;
      if (next_exc < n_exc) {
        acc += uint32_t(UnZigZag(LoadU32(exc + 4 * size_t(next_exc++))));
      } else {
        ok = false;
      }
      in_range = acc < lut_size;
      if (in_range) dst[e] = lut[acc];
      x = e + 1;
    }
    if (!in_range) {
      std::fill(dst, dst + w, 0.f);
      index_ok = false;
    }
    return ok;
  }

  template <bool Inverse>
  void RowToMetres(const uint32_t* q, float* dst) {
    index_ok &= QuantisedRowToMetres<Inverse>(q, w, scale, inv_step, lut, lut_size, dst);
  }

  template <int Planes, int Predictor, bool Inverse>
  bool Run() {
    rows.assign(3 * size_t(w), 0);
    uint32_t* prev = rows.data();
    uint32_t* row = prev + w;
    uint32_t* res = row + w;
    bool ok = true;
    for (int y = 0; y < h; ++y) {
      const size_t base = size_t(y) * w;
      if (Predictor == 0 && lut != nullptr) {
        ok &= LeftPaletteRow<Planes>(lo + base, hi + base, y == 0 ? 0 : prev[0], out + base, &prev[0]);
        continue;  // left prediction reads only the first value of the row above: kept in prev[0]
      }
      ok &= Residuals<Planes>(lo + base, hi + base, res);
      if (Predictor == 1 && y > 0) {
        uint32_t v = prev[0] + res[0];
        row[0] = v;
        for (int x = 1; x < w; ++x) row[x] = v = Med(v, prev[x], prev[x - 1]) + res[x];
      } else if (Predictor == 2 && y > 0) {
        PrefixRow<true>(res, prev, 0, w, row);
      } else {
        PrefixRow<false>(res, nullptr, y == 0 ? 0 : prev[0], w, row);
      }
      RowToMetres<Inverse>(row, out + base);
      std::swap(row, prev);
    }
    return ok;
  }
};

// The context-coded layout: residuals and palette deltas from the range coder, then the same
// prediction as the encoder's and the same conversion to metres as the other layouts.
Status DecodeContextLayout(std::string_view coded, int w, int h, int predictor, bool inverse, double step,
                           uint32_t palette_size, ImageF* out) {
  const size_t n = size_t(w) * h;
  thread_local std::vector<int32_t> res;
  thread_local std::vector<uint32_t> rows, palette;
  thread_local std::vector<float> lut;
  res.resize(n);
  palette.assign(palette_size, 0);
  if (!DecodeResiduals(coded, w, h, res.data(), &palette)) {
    return absl::DataLossError("DecodeDepth: corrupt or truncated context-coded residuals");
  }
  const float scale = 0.001f, inv_step = static_cast<float>(1.0 / step);
  if (palette_size > 0) PaletteMetres(inverse, scale, inv_step, &palette, &lut);
  out->width = w;
  out->height = h;
  out->channels = 1;
  out->data.resize(n);
  rows.assign(2 * size_t(w), 0);
  uint32_t* prev = rows.data();
  uint32_t* row = prev + w;
  const float* table = palette_size > 0 ? lut.data() : nullptr;
  for (int y = 0; y < h; ++y) {
    const int32_t* r = res.data() + size_t(y) * w;
    for (int x = 0; x < w; ++x) row[x] = PredictAt(predictor, row, prev, x, y) + uint32_t(r[x]);
    float* dst = out->data.data() + size_t(y) * w;
    const bool ok = inverse ? QuantisedRowToMetres<true>(row, w, scale, inv_step, table, palette_size, dst)
                            : QuantisedRowToMetres<false>(row, w, scale, inv_step, table, palette_size, dst);
    if (!ok) return absl::DataLossError("DecodeDepth: palette index out of range (corrupt payload)");
    std::swap(row, prev);
  }
  return absl::OkStatus();
}

}  // namespace

Result<ImageF> DecodeDepth(std::string_view blob) {
  ImageF out;
  SM_RETURN_IF_ERROR(DecodeDepthInto(blob, &out));
  return out;
}

Status DecodeDepthInto(std::string_view blob, ImageF* out_ptr) {
  ImageF& out = *out_ptr;
  BlobHeader h;
  std::string_view payload;
  SM_RETURN_IF_ERROR(ParseBlob(blob, &h, &payload));
  if (h.channel != Channel::kDepth) {
    return absl::InvalidArgumentError(std::string("DecodeDepth: blob holds channel ") + ChannelName(h.channel));
  }
  if (h.codec != Codec::kDepthLosslessMm && h.codec != Codec::kDepthInverse) {
    return absl::UnimplementedError(std::string("DecodeDepth: codec ") + CodecName(h.codec));
  }
  const size_t n = size_t(h.width) * h.height;
  if (h.width == 0 || h.height == 0 || h.raw_size != n * sizeof(float) || payload.size() < 6) {
    return absl::DataLossError("DecodeDepth: inconsistent header");
  }
  ByteReader r(payload);
  const uint8_t predictor = r.U8(), layout_byte = r.U8();
  const uint32_t n_exc = r.U32();
  const bool has_palette = (layout_byte & kLayoutPalette) != 0;
  const uint8_t layout = layout_byte & ~kLayoutPalette;
  const uint32_t palette_size = has_palette ? r.U32() : 0;
  const bool inverse = h.codec == Codec::kDepthInverse;
  if (layout == kLayoutNearLossless) {
    const uint16_t substeps = r.U16();
    if (!r.ok() || !inverse || has_palette || predictor != 0 || n_exc != 0) return absl::DataLossError("DecodeDepth: bad payload");
    if (!(h.param > 0)) return absl::DataLossError("DecodeDepth: bad inverse step");
    out.width = h.width;
    out.height = h.height;
    out.channels = 1;
    out.data.resize(n);
    return DecodeNearLosslessInverse(payload.substr(8), h.width, h.height, h.param, substeps, out.data.data());
  }
  if (!r.ok() || predictor > 2 || (layout != kLayoutU16Exceptions && layout != kLayoutU8Exceptions && layout != kLayoutContext) ||
      n_exc > n || (layout == kLayoutContext && n_exc != 0) || (has_palette && (palette_size == 0 || palette_size > n))) {
    return absl::DataLossError("DecodeDepth: bad payload");
  }
  if (inverse && !(h.param > 0)) return absl::DataLossError("DecodeDepth: bad inverse step");
  if (layout == kLayoutContext) {
    return DecodeContextLayout(payload.substr(has_palette ? 10 : 6), h.width, h.height, predictor, inverse, h.param,
                               palette_size, out_ptr);
  }
  const int planes = layout == kLayoutU8Exceptions ? 1 : 2;
  const size_t raw_size = planes * n + 4 * size_t(n_exc) + 4 * size_t(palette_size);
  // Scratch kept per thread: a decode thread reuses it instead of faulting in fresh pages.
  thread_local std::vector<uint8_t> scratch;
  thread_local std::vector<uint32_t> palette;
  thread_local std::vector<float> lut;
  if (scratch.size() < raw_size) scratch.resize(raw_size);
  SM_RETURN_IF_ERROR(ZstdDecompressInto(payload.substr(has_palette ? 10 : 6), reinterpret_cast<char*>(scratch.data()), raw_size));
  const uint8_t* lo = scratch.data();
  const uint8_t* hi = lo + n;  // only read with two planes
  const uint8_t* exc = lo + planes * n;
  const float scale = 0.001f;
  const float inv_step = static_cast<float>(1.0 / h.param);
  if (has_palette) {
    palette.resize(palette_size);
    const uint8_t* p = exc + 4 * size_t(n_exc);
    for (uint32_t i = 0; i < palette_size; ++i, p += 4) palette[i] = LoadU32(p);
    PaletteMetres(inverse, scale, inv_step, &palette, &lut);
  }
  const int w = h.width, hh = h.height;
  out.width = w;
  out.height = hh;
  out.channels = 1;
  out.data.resize(n);  // keeps the capacity of a reused image: no fresh pages per frame
  RowDecoder d{lo, hi, exc, n_exc, w, hh, scale, inv_step, out.data.data(), has_palette ? lut.data() : nullptr,
               palette_size, 0, true, {}};
  bool exceptions_ok;
  // One specialised loop per (planes, predictor, codec): no per-row branch on them.
  if (planes == 1) {
    exceptions_ok = predictor == 0   ? (inverse ? d.Run<1, 0, true>() : d.Run<1, 0, false>())
                    : predictor == 1 ? (inverse ? d.Run<1, 1, true>() : d.Run<1, 1, false>())
                                     : (inverse ? d.Run<1, 2, true>() : d.Run<1, 2, false>());
  } else {
    exceptions_ok = predictor == 0   ? (inverse ? d.Run<2, 0, true>() : d.Run<2, 0, false>())
                    : predictor == 1 ? (inverse ? d.Run<2, 1, true>() : d.Run<2, 1, false>())
                                     : (inverse ? d.Run<2, 2, true>() : d.Run<2, 2, false>());
  }
  const uint32_t next_exc = d.next_exc;
  if (!d.index_ok) return absl::DataLossError("DecodeDepth: palette index out of range (corrupt payload)");
  if (!exceptions_ok) return absl::DataLossError("DecodeDepth: exception list too short (corrupt payload)");
  if (next_exc != n_exc) return absl::DataLossError("DecodeDepth: unused exceptions (corrupt payload)");
  return absl::OkStatus();
}

double DepthErrorBound(const BlobHeader& header, double d) {
  if (header.codec == Codec::kDepthInverse) {
    // |1/d - 1/d'| <= s/2  =>  d' in [d / (1 + d s/2), d / (1 - d s/2)].
    const double s = header.param, a = d * s / 2.0;
    if (a >= 1.0) return std::numeric_limits<double>::infinity();
    return d / (1.0 - a) - d;
  }
  return 0.0005;  // mm rounding of the input
}

Result<BlobHeader> InspectBlob(std::string_view blob) {
  BlobHeader h;
  std::string_view payload;
  SM_RETURN_IF_ERROR(ParseBlob(blob, &h, &payload));
  return h;
}

}  // namespace spheremap::mapstore
