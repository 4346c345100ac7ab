#include "localizer/reference.h"

#include <algorithm>
#include <array>
#include <cstring>
#include <cmath>
#include <limits>
#include <numeric>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if defined(__x86_64__)
#include <immintrin.h>  // the AVX2 functions (target attribute) below
#endif

#include "core/image.h"
#include "core/camera.h"
#include "core/se3.h"
#include "cpu_features.h"
#include "registration_kernels.h"

namespace spheremap::localizer {

ImageU8 Downsample(const ImageU8& img, bool wrap) {
  const int w = img.width, h = img.height, c = img.channels;
  const int w2 = w / 2, h2 = h / 2;
  ImageU8 out(w2, h2, c);
  // Kernel [1 3 3 1] / 8 on each axis, taps at 2x-1 .. 2x+2: vertical pass into 16-bit sums of
  // whole rows (contiguous, vectorised), then horizontal. The sums are exact integers, so the
  // order of the passes does not change the result.
  const size_t stride = size_t(w) * c;
  auto col = [&](int x) { return wrap ? (x % w + w) % w : std::clamp(x, 0, w - 1); };
  std::vector<uint16_t> tmp(stride);
  for (int y = 0; y < h2; ++y) {
    const uint8_t* r0 = &img.data[size_t(std::max(2 * y - 1, 0)) * stride];
    const uint8_t* r1 = &img.data[size_t(2 * y) * stride];
    const uint8_t* r2 = &img.data[size_t(std::min(2 * y + 1, h - 1)) * stride];
    const uint8_t* r3 = &img.data[size_t(std::min(2 * y + 2, h - 1)) * stride];
    uint16_t* t = tmp.data();
    for (size_t i = 0; i < stride; ++i) t[i] = uint16_t(r0[i] + 3 * r1[i] + 3 * r2[i] + r3[i]);
    uint8_t* dst = &out.data[size_t(y) * w2 * c];
    auto put = [&](int x, int ch, int a, int b, int cc, int d) {
      dst[size_t(x) * c + ch] = uint8_t((t[size_t(a) * c + ch] + 3 * t[size_t(b) * c + ch] + 3 * t[size_t(cc) * c + ch] +
                                         t[size_t(d) * c + ch] + 32) / 64);
    };
    if (c == 1) {
      for (int x = 1; 2 * x + 2 < w; ++x) {
        dst[x] = uint8_t((t[2 * x - 1] + 3 * t[2 * x] + 3 * t[2 * x + 1] + t[2 * x + 2] + 32) / 64);
      }
    } else {
      for (int x = 1; 2 * x + 2 < w; ++x)
        for (int ch = 0; ch < c; ++ch) put(x, ch, 2 * x - 1, 2 * x, 2 * x + 1, 2 * x + 2);
    }
    for (int x = 0; x < w2; ++x) {
      if (x >= 1 && 2 * x + 2 < w) continue;  // interior, done above
      for (int ch = 0; ch < c; ++ch) put(x, ch, col(2 * x - 1), col(2 * x), col(2 * x + 1), col(2 * x + 2));
    }
  }
  return out;
}

ImageF DownsampleDepth(const ImageF& d) {
  const int w2 = d.width / 2, h2 = d.height / 2;
  ImageF out(w2, h2, 1);
  constexpr float kInf = std::numeric_limits<float>::infinity();
  for (int y = 0; y < h2; ++y) {
    const float* r0 = &d.data[size_t(2 * y) * d.width];
    const float* r1 = r0 + d.width;
    float* o = &out.data[size_t(y) * w2];
    for (int x = 0; x < w2; ++x) {
      // The lower median of the block's valid values: unknown depth sorts last (as +inf), a
      // sorting network orders the four, and the median of n valid ones is at (n - 1) / 2.
      float v[4] = {r0[2 * x], r0[2 * x + 1], r1[2 * x], r1[2 * x + 1]};
      int n = 0;
      for (float& z : v) {
        const bool ok = z > 0;
        n += ok;
        z = ok ? z : kInf;
      }
      auto cas = [](float& a, float& b) {
        const float lo = std::min(a, b), hi = std::max(a, b);
        a = lo;
        b = hi;
      };
      cas(v[0], v[1]);
      cas(v[2], v[3]);
      cas(v[0], v[2]);
      cas(v[1], v[3]);
      cas(v[1], v[2]);
      o[x] = n == 0 ? 0.f : n >= 3 ? v[1] : v[0];
    }
  }
  return out;
}

namespace {

// The ranking key of |J| >= 0: the top 16 bits of the float (sign, exponent and 7 mantissa bits),
// which order like the values, within buckets of under 1% of the value; at least 1, since 0 marks
// a pixel that is not a candidate. Keys are below 0x8000 (positive floats), so signed 16-bit
// comparisons order them.
inline uint16_t Key(float v) {
  uint32_t bits;
  std::memcpy(&bits, &v, 4);
  const uint16_t k = static_cast<uint16_t>(bits >> 16);
  return k | uint16_t(k == 0);
}

// One row's keys, k0..k5 = Key(|J_0..5|) or 0 where the pixel is not a candidate (no depth or no
// gradient); returns the candidates. dI/dxi for the right-perturbed reference point
// P -> exp(xi) P, dP/dxi = [I | -hat(P)]: J = [gP, P x gP] with gP = [gu gv] d(u, v)/dP, where
// `model(x, z, gu, gv, P, gP)` gives P and gP (and whether the pixel can be a candidate).
// Branch-free, so that the loop vectorises.
// RowKeysBody is the loop; RowKeys runs it as compiled for the baseline, RowKeysAvx2 as compiled
// for AVX2 (8 pixels per instruction instead of 4; no FMA, so that the keys are the same bit for
// bit), for CPUs with it (SimdAvailable, which SPHEREMAP_NO_SIMD turns off).
template <typename Model>
__attribute__((always_inline)) inline int RowKeysBody(int w, const float* __restrict depth, const float* __restrict gu,
                                                      const float* __restrict gv, const Model& model, uint16_t* __restrict k0,
                                                      uint16_t* __restrict k1, uint16_t* __restrict k2,
                                                      uint16_t* __restrict k3, uint16_t* __restrict k4,
                                                      uint16_t* __restrict k5) {
  int count = 0;
  for (int x = 0; x < w; ++x) {
    float P[3], g[3];
    const int valid = model(x, depth[x], gu[x], gv[x], P, g);
    const uint16_t on = uint16_t(-valid);
    k0[x] = Key(std::abs(g[0])) & on;
    k1[x] = Key(std::abs(g[1])) & on;
    k2[x] = Key(std::abs(g[2])) & on;
    k3[x] = Key(std::abs(P[1] * g[2] - P[2] * g[1])) & on;
    k4[x] = Key(std::abs(P[2] * g[0] - P[0] * g[2])) & on;
    k5[x] = Key(std::abs(P[0] * g[1] - P[1] * g[0])) & on;
    count += valid;
  }
  return count;
}
template <typename Model>
int RowKeys(int w, const float* depth, const float* gu, const float* gv, const Model& model, uint16_t* k0, uint16_t* k1,
            uint16_t* k2, uint16_t* k3, uint16_t* k4, uint16_t* k5) {
  return RowKeysBody(w, depth, gu, gv, model, k0, k1, k2, k3, k4, k5);
}
#if defined(__x86_64__)
template <typename Model>
__attribute__((target("avx2"))) int RowKeysAvx2(int w, const float* depth, const float* gu, const float* gv, const Model& model,
                                                uint16_t* k0, uint16_t* k1, uint16_t* k2, uint16_t* k3, uint16_t* k4,
                                                uint16_t* k5) {
  return RowKeysBody(w, depth, gu, gv, model, k0, k1, k2, k3, k4, k5);
}
#endif

// Pinhole: P = z ((x - cx) / fx, (y - cy) / fy, 1), du/dP = fx / z (1, 0, -X / z),
// dv/dP = fy / z (0, 1, -Y / z); ny = (y - cy) / fy.
struct PinholeRow {
  float ny, fx, fy, cx, ifx;
  int operator()(int x, float z, float gu, float gv, float* P, float* g) const {
    const int valid = int(z > 0) & (int(gu != 0) | int(gv != 0));
    const float zz = valid ? z : 1.f, iz = 1.f / zz;
    P[0] = (float(x) - cx) * ifx * zz;
    P[1] = ny * zz;
    P[2] = zz;
    g[0] = gu * fx * iz;
    g[1] = gv * fy * iz;
    g[2] = -(g[0] * P[0] + g[1] * P[1]) * iz;
    return valid;
  }
};

// Sphere: P = d (cos(lat) sin(lon), -sin(lat), cos(lat) cos(lon)) (d = the range), the
// equirectangular ProjectionJacobian at P written in the ray's angles; sl, cl: the row's
// latitude; sn, cs: the columns' longitudes.
struct SphereRow {
  float sl, cl, icl, su, sv;
  const float* sn;
  const float* cs;
  int operator()(int x, float z, float gu, float gv, float* P, float* g) const {
    const int valid = int(z * cl >= 1e-6f) & (int(gu != 0) | int(gv != 0));
    const float zz = valid ? z : 1.f, iz = 1.f / zz;
    P[0] = zz * cl * sn[x];
    P[1] = -zz * sl;
    P[2] = zz * cl * cs[x];
    const float a0 = gu * su * icl, b0 = gv * sv;
    g[0] = (a0 * cs[x] + b0 * sl * sn[x]) * iz;
    g[1] = b0 * cl * iz;
    g[2] = (b0 * sl * cs[x] - a0 * sn[x]) * iz;
    return valid;
  }
};

// A counting sort over 4,096 buckets below the DoF's largest key (32 octaves; smaller values tie).
constexpr uint32_t kBuckets = 4096;
// The rows that estimate each DoF's key threshold: every 16th, from the 8th.
constexpr int kSampleRowStride = 16, kSampleRowOffset = 8;
// Their keys' histogram: key >> 3 (1/16 octave), 4,096 bins per DoF (keys are below 0x8000).
constexpr int kSampleShift = 3;
constexpr uint32_t kSampleBins = 0x8000 >> kSampleShift;

// Per-thread scratch of SaliencyOrder, grown to the largest level seen and then reused: fresh
// buffers of a 640x480 level cost more in page faults than the ranking itself.
struct SaliencyScratch {
  std::array<std::vector<uint16_t>, 6> row_key;  // one row: x -> Key(|J_k|), 0 if not a candidate
  std::array<std::vector<uint32_t>, 6> pixel;    // per DoF the candidates at or above its threshold, in pixel order
  std::array<std::vector<uint16_t>, 6> key;      // ... and their keys
  std::array<std::vector<uint32_t>, 6> ranked;
  std::vector<uint32_t> sample_hist;  // 6 x kSampleBins
  std::vector<uint32_t> start;        // bucket offsets
  std::vector<uint64_t> taken;        // bitmap of the pixels in the order
  EquirectAngles<float> angles;       // spheres: the rays' sines and cosines per column and row
  std::vector<float> gu, gv;          // one row's gradients
};

SaliencyScratch& Scratch() {
  thread_local SaliencyScratch s;
  return s;
}

template <typename V>
void Grow(V& v, size_t n) {
  if (v.size() < n) v.resize(n);
}

// For each byte of a mask, the positions of its set bits (then padding) and how many there are:
// SelectAtLeast writes all eight and advances by the count, with no branch per bit (and no
// popcount call: the baseline x86-64 has no POPCNT instruction).
struct BitPositions {
  uint8_t pos[256][8];
  uint8_t count[256];
  BitPositions() {
    for (int m = 0; m < 256; ++m) {
      int k = 0;
      for (int b = 0; b < 8; ++b)
        if (m & (1 << b)) pos[m][k++] = uint8_t(b);
      count[m] = uint8_t(k);
      for (; k < 8; ++k) pos[m][k] = 0;
    }
  }
};
const BitPositions kBitPositions;

// Appends to `out` (room for n + 8) the indices i < n with key[i] >= threshold (>= 1), in
// increasing order; returns how many. Most keys are below the threshold: 16 at a time are tested,
// and blocks with none are skipped.
size_t SelectAtLeast(const uint16_t* key, size_t n, uint16_t threshold, uint32_t* out) {
  size_t m = 0, i = 0;
#if defined(__SSE2__)
  const __m128i t = _mm_set1_epi16(int16_t(threshold - 1));
  const __m128i zero = _mm_setzero_si128();
  for (; i + 16 <= n; i += 16) {
    const __m128i a = _mm_cmpgt_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(key + i)), t);
    const __m128i b = _mm_cmpgt_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(key + i + 8)), t);
    const uint32_t mask = uint32_t(_mm_movemask_epi8(_mm_packs_epi16(a, b)));
    if (mask == 0) continue;
    for (int half = 0; half < 2; ++half) {
      const uint32_t byte = (mask >> (8 * half)) & 0xFF;
      // The eight positions, widened to 32 bits, plus the block's first index.
      const __m128i p8 = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(kBitPositions.pos[byte]));
      const __m128i p16 = _mm_unpacklo_epi8(p8, zero);
      const __m128i base = _mm_set1_epi32(int(i) + 8 * half);
      _mm_storeu_si128(reinterpret_cast<__m128i*>(out + m), _mm_add_epi32(_mm_unpacklo_epi16(p16, zero), base));
      _mm_storeu_si128(reinterpret_cast<__m128i*>(out + m + 4), _mm_add_epi32(_mm_unpackhi_epi16(p16, zero), base));
      m += kBitPositions.count[byte];
    }
  }
#endif
  for (; i < n; ++i) {
    out[m] = uint32_t(i);
    m += key[i] >= threshold;
  }
  return m;
}

#if defined(__x86_64__)
// SelectAtLeast and the gathering of the keys, for one row of n <= 65,536 keys, in AVX2: appends
// row_start + i to pix and key[i] to keys for the i < n with key[i] >= threshold (>= 1), in
// increasing order, and raises *top to the row's largest key; returns how many. Eight keys at a
// time: each is packed with its column (key << 16 | i), the selected ones moved to the front by a
// permutation from the bit-position table, and all eight stored (no branch on the selection;
// pix has room for n + 8).
__attribute__((target("avx2"))) size_t SelectRowAvx2(const uint16_t* key, size_t n, uint16_t threshold, uint32_t row_start,
                                                     uint32_t* pix, uint16_t* keys, uint16_t* top) {
  const __m256i t = _mm256_set1_epi32(int(threshold) - 1);
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  __m256i vmax = _mm256_setzero_si256();
  size_t m = 0, i = 0;
  for (; i + 8 <= n; i += 8) {
    const __m256i k = _mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(key + i)));
    vmax = _mm256_max_epi32(vmax, k);
    const uint32_t mask = uint32_t(_mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpgt_epi32(k, t))));
    const __m256i perm = _mm256_cvtepu8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(kBitPositions.pos[mask])));
    const __m256i v = _mm256_or_si256(_mm256_slli_epi32(k, 16), _mm256_add_epi32(lane, _mm256_set1_epi32(int(i))));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(pix + m), _mm256_permutevar8x32_epi32(v, perm));
    m += kBitPositions.count[mask];
  }
  alignas(32) int32_t lanes[8];
  _mm256_store_si256(reinterpret_cast<__m256i*>(lanes), vmax);
  uint16_t tk = *top;
  for (int j = 0; j < 8; ++j) tk = std::max(tk, uint16_t(lanes[j]));
  for (; i < n; ++i) {
    tk = std::max(tk, key[i]);
    pix[m] = uint32_t(key[i]) << 16 | uint32_t(i);
    m += key[i] >= threshold;
  }
  *top = tk;
  for (size_t j = 0; j < m; ++j) {
    const uint32_t v = pix[j];
    keys[j] = uint16_t(v >> 16);
    pix[j] = row_start + (v & 0xFFFFu);
  }
  return m;
}
#endif

}  // namespace

std::vector<uint32_t> SaliencyOrder(const ImageU8& I, const ImageF& D, const CameraModel& cam, size_t max_count,
                                    double depth_edge_tolerance) {
  const int w = I.width, h = I.height;
  // No pixel has the central differences the keys need (and the row passes read columns 0..2).
  if (w < 3 || h < 3 || D.width != w || D.height != h || I.channels != 1) return {};
  const float edge_tol = float(depth_edge_tolerance);
  const bool wrap = cam.kind == CameraKind::kEquirectangular;
  SaliencyScratch& s = Scratch();
  const size_t npix = I.pixels();
  uint16_t* rk[6];
  for (int k = 0; k < 6; ++k) {
    Grow(s.row_key[k], size_t(w));
    rk[k] = s.row_key[k].data();
  }
  if (wrap) s.angles.Build(w, h);
  Grow(s.gu, size_t(w));
  Grow(s.gv, size_t(w));
  float* gu = s.gu.data();
  float* gv = s.gv.data();
  const float fx = float(cam.fx), fy = float(cam.fy), ifx = 1.f / fx, ify = 1.f / fy;
  const float cx = float(cam.cx), cy = float(cam.cy);
  const float su = float(w / (2 * M_PI)), sv = float(h / M_PI);
  const bool avx2 = SimdAvailable();
  // Row y's |J_k| (k = 0..5) as ranking keys into rk (0: not a candidate; 1 <= y < h - 1, the
  // first and last rows have no vertical gradient): gradients, then every pixel's keys. Returns
  // the row's candidates.
  auto row_keys = [&](int y) {
    const uint8_t* row = &I.data[size_t(y) * w];
    const uint8_t* up = row - w;
    const uint8_t* dn = row + w;
    const float* drow = &D.data[size_t(y) * w];
    for (int x = 1; x < w - 1; ++x) {
      gu[x] = 0.5f * float(int(row[x + 1]) - int(row[x - 1]));
      gv[x] = 0.5f * float(int(dn[x]) - int(up[x]));
    }
    // The first and last columns: wrapped on a sphere, none on a pinhole (no gradient: skipped).
    gu[0] = wrap ? 0.5f * float(int(row[1]) - int(row[w - 1])) : 0.f;
    gv[0] = wrap ? 0.5f * float(int(dn[0]) - int(up[0])) : 0.f;
    gu[w - 1] = wrap ? 0.5f * float(int(row[0]) - int(row[w - 2])) : 0.f;
    gv[w - 1] = wrap ? 0.5f * float(int(dn[w - 1]) - int(up[w - 1])) : 0.f;
    if (edge_tol > 0) {
      // An occlusion boundary: the gradient mixes two surfaces and changes with the viewpoint.
      // A slanted plane has a near-zero second difference of depth; a depth step does not.
      for (int x = 0; x < w; ++x) {
        const int xl = x == 0 ? w - 1 : x - 1, xr = x == w - 1 ? 0 : x + 1;
        const float z = drow[x], zl = drow[xl], zr = drow[xr], zu = drow[x - w], zd = drow[x + w], tol = edge_tol * z;
        if (!(zl > 0 && zr > 0 && zu > 0 && zd > 0) || std::abs(zl + zr - 2 * z) > tol || std::abs(zu + zd - 2 * z) > tol) {
          gu[x] = gv[x] = 0.f;
        }
      }
    }
    if (wrap) {
      const SphereRow model{s.angles.sin_lat[y], s.angles.cos_lat[y], 1.f / s.angles.cos_lat[y], su, sv,
                            s.angles.sin_lon.data(), s.angles.cos_lon.data()};
#if defined(__x86_64__)
      if (avx2) return RowKeysAvx2(w, drow, gu, gv, model, rk[0], rk[1], rk[2], rk[3], rk[4], rk[5]);
#endif
      return RowKeys(w, drow, gu, gv, model, rk[0], rk[1], rk[2], rk[3], rk[4], rk[5]);
    }
    const PinholeRow model{(float(y) - cy) * ify, fx, fy, cx, ifx};
#if defined(__x86_64__)
    if (avx2) return RowKeysAvx2(w, drow, gu, gv, model, rk[0], rk[1], rk[2], rk[3], rk[4], rk[5]);
#endif
    return RowKeys(w, drow, gu, gv, model, rk[0], rk[1], rk[2], rk[3], rk[4], rk[5]);
  };
  // The depth to which each DoF's list is ranked first: the round robin below takes `want` in
  // all, ~60% as deep into each list when it is much shorter than the candidates, so each list is
  // ranked to 2/3 of `want` first and to all of it only if the round robin runs out (it did not
  // on the 208 frames of livingroom1_micro).
  auto first_depth_of = [&](size_t candidates) {
    const size_t want = std::min(max_count, candidates);
    return 2 * want > candidates ? want : want * 2 / 3;
  };
  // Per DoF a key threshold from every 16th row, so that ~1.1x the first depth of candidates are
  // at or above it; 1 (every candidate) when that is most of them.
  Grow(s.sample_hist, size_t(6) * kSampleBins);
  uint32_t* hist = s.sample_hist.data();
  std::fill(hist, hist + size_t(6) * kSampleBins, 0u);
  size_t sampled = 0, sampled_candidates = 0;
  for (int y = kSampleRowOffset; y < h - 1; y += kSampleRowStride) {
    sampled_candidates += size_t(row_keys(y));
    sampled += size_t(w);
    // (The width as a local: the counts' stores could alias `w`, whose address the lambdas take.)
    const size_t wn = size_t(w);
    for (int k = 0; k < 6; ++k) {
      uint32_t* __restrict hk = hist + size_t(k) * kSampleBins;
      const uint16_t* __restrict r = rk[k];
      for (size_t x = 0; x < wn; ++x) hk[r[x] >> kSampleShift] += r[x] != 0;
    }
  }
  uint16_t threshold[6] = {1, 1, 1, 1, 1, 1};
  if (sampled_candidates > 0) {
    const double scale = double(npix) / double(sampled);
    const size_t estimate = size_t(double(sampled_candidates) * scale);
    const size_t want = std::min(max_count, estimate);
    if (10 * want < 9 * (estimate / 2)) {  // well under half of them: a threshold pays
      const uint32_t sample_want = uint32_t(double(first_depth_of(estimate) * 9 / 8) / scale) + 64;
      for (int k = 0; k < 6; ++k) {
        const uint32_t* hk = hist + size_t(k) * kSampleBins;
        uint32_t sum = 0;
        for (uint32_t b = kSampleBins; b-- > 1;) {
          sum += hk[b];
          if (sum >= sample_want) {
            threshold[k] = uint16_t(b << kSampleShift);
            break;
          }
        }
      }
    }
  }
  // Per DoF the candidates at or above its threshold (pixel order) with their keys, and the
  // largest key: one pass over the rows for the DoFs in `which`. Returns all the candidates.
  uint32_t* pix[6];
  uint16_t* keys[6];
  size_t m[6] = {0, 0, 0, 0, 0, 0};
  uint16_t top[6] = {0, 0, 0, 0, 0, 0};
  for (int k = 0; k < 6; ++k) {
    Grow(s.pixel[k], npix + 8);
    Grow(s.key[k], npix + 8);
    pix[k] = s.pixel[k].data();
    keys[k] = s.key[k].data();
  }
  auto collect = [&](const bool which[6]) {
    size_t candidates = 0;
    for (int k = 0; k < 6; ++k)
      if (which[k]) m[k] = top[k] = 0;
    for (int y = 1; y < h - 1; ++y) {
      const int count = row_keys(y);
      candidates += size_t(count);
      if (count == 0) continue;
      const uint32_t row_start = uint32_t(size_t(y) * w);
      for (int k = 0; k < 6; ++k) {
        if (!which[k]) continue;
        uint32_t* p = pix[k] + m[k];
        uint16_t* kk = keys[k] + m[k];
        const uint16_t* r = rk[k];
#if defined(__x86_64__)
        if (avx2 && w <= 65536) {
          m[k] += SelectRowAvx2(r, size_t(w), threshold[k], row_start, p, kk, &top[k]);
          continue;
        }
#endif
        const size_t got = SelectAtLeast(r, size_t(w), threshold[k], p);
        uint16_t t = top[k];
        for (size_t j = 0; j < got; ++j) {
          const uint16_t v = r[p[j]];
          kk[j] = v;
          t = std::max(t, v);
          p[j] += row_start;
        }
        top[k] = t;
        m[k] += got;
      }
    }
    return candidates;
  };
  const bool all[6] = {true, true, true, true, true, true};
  const size_t n = collect(all);
  const size_t want = std::min(max_count, n);
  if (want == 0) return {};
  const size_t first_depth = first_depth_of(n);
  // A DoF with too few at or above its estimated threshold (rare): all its candidates.
  auto widen = [&](const bool which[6]) {
    bool any = false;
    for (int k = 0; k < 6; ++k) {
      if (which[k]) threshold[k] = 1;
      any |= which[k];
    }
    if (any) collect(which);
  };
  bool short_of[6];
  for (int k = 0; k < 6; ++k) short_of[k] = m[k] < first_depth && threshold[k] > 1;
  widen(short_of);
  // Per DoF, its candidates ranked by key (descending; ties by position) with a counting sort, to
  // depth d. (Measured on 640x480 RGB-D frames: nth_element + sort of 64-bit keys took most of
  // the frame's 58 ms; a counting sort of every candidate per DoF 4 of its 6 ms.)
  Grow(s.start, size_t(kBuckets) + 1);
  uint32_t* start = s.start.data();
  size_t depth[6];
  auto rank = [&](int k, size_t d) {
    const uint16_t tk = top[k];
    const uint16_t lo = tk >= kBuckets ? uint16_t(tk - (kBuckets - 1)) : 1;
    // Bucket 0 holds the largest key; keys below `lo` share the last bucket.
    auto bucket = [&](uint16_t v) { return uint32_t(tk - std::max(v, lo)); };
    const uint16_t* kk = keys[k];
    const uint32_t* pk = pix[k];
    const size_t mk = m[k];
    std::fill(start, start + kBuckets + 1, 0u);
    for (size_t i = 0; i < mk; ++i) ++start[bucket(kk[i]) + 1];
    for (uint32_t b = 1; b <= kBuckets; ++b) start[b] += start[b - 1];
    // Positions from d on all go to one spare slot at d: no branch on the depth. Then 8 entries
    // of pixel 0 (never a candidate) after the end, for the round robin's reads 8 at a time.
    Grow(s.ranked[k], d + 8);
    uint32_t* ranked = s.ranked[k].data();
    const uint32_t last = uint32_t(d);
    for (size_t i = 0; i < mk; ++i) {
      const uint32_t pos = start[bucket(kk[i])]++;
      ranked[std::min(pos, last)] = pk[i];
    }
    std::fill(ranked + d, ranked + d + 8, 0u);
    depth[k] = d;
  };
  for (int k = 0; k < 6; ++k) rank(k, first_depth);
  s.taken.assign(npix / 64 + 1, 0);  // a bitmap: 38 KB for 640x480 stays in L1/L2
  uint64_t* taken_bits = s.taken.data();
  // The first position at or after p of a pixel not taken yet (dk if none before dk): the taken
  // bits of 8 entries at a time, so that the search branches once per 8 rather than per entry.
  auto first_free = [taken_bits](const uint32_t* ranked, size_t p, size_t dk) {
    for (; p < dk; p += 8) {
      uint32_t free = 0;
      for (int j = 0; j < 8; ++j) {
        const uint32_t c = ranked[p + size_t(j)];
        free |= uint32_t(~(taken_bits[c >> 6] >> (c & 63)) & 1) << j;
      }
      if (dk - p < 8) free &= (1u << (dk - p)) - 1;
      if (free) return p + size_t(__builtin_ctz(free));
    }
    return dk;
  };
  std::vector<uint32_t> order(want);
  uint32_t* out = order.data();
  size_t taken_count = 0;
  size_t pos[6] = {0, 0, 0, 0, 0, 0};
  while (taken_count < want) {
    bool progressed = false;
    for (int k = 0; k < 6 && taken_count < want; ++k) {
      const uint32_t* ranked = s.ranked[k].data();
      size_t p = first_free(ranked, pos[k], depth[k]);
      const size_t dk = depth[k];
      if (p == dk) {
        pos[k] = p;
        if (dk == want) continue;
        if (m[k] < want && threshold[k] > 1) {
          bool one[6] = {false, false, false, false, false, false};
          one[k] = true;
          widen(one);
        }
        rank(k, want);  // the same order, deeper
        ranked = s.ranked[k].data();
        p = first_free(ranked, p, depth[k]);
        if (p == depth[k]) {
          pos[k] = p;
          continue;
        }
      }
      const uint32_t c = ranked[p];
      pos[k] = p + 1;
      taken_bits[c >> 6] |= uint64_t(1) << (c & 63);
      out[taken_count++] = c;
      progressed = true;
    }
    if (!progressed) break;
  }
  order.resize(taken_count);
  return order;
}

Result<PreparedSphere> PrepareReference(const ImageU8& image, const ImageF& depth, const CameraModel& camera,
                                        const ReferenceOptions& o) {
  if (!camera.IsValid()) return absl::InvalidArgumentError("PrepareReference: invalid camera model");
  if (image.width != camera.width || image.height != camera.height || depth.width != camera.width ||
      depth.height != camera.height) {
    return absl::InvalidArgumentError("PrepareReference: image, depth and camera sizes differ (" +
                                      std::to_string(image.width) + "x" + std::to_string(image.height) + ", " +
                                      std::to_string(depth.width) + "x" + std::to_string(depth.height) + ", " +
                                      std::to_string(camera.width) + "x" + std::to_string(camera.height) + ")");
  }
  if (o.levels < 1 || o.levels > 8) return absl::InvalidArgumentError("PrepareReference: levels must be in 1..8");
  if (o.max_salient.empty()) return absl::InvalidArgumentError("PrepareReference: max_salient is empty (one length per level)");
  if (!(o.depth_edge_tolerance >= 0) || !std::isfinite(o.depth_edge_tolerance)) {
    return absl::InvalidArgumentError("PrepareReference: depth_edge_tolerance must be a finite value >= 0");
  }
  if ((camera.width >> (o.levels - 1)) < 8 || (camera.height >> (o.levels - 1)) < 4) {
    return absl::InvalidArgumentError("PrepareReference: too many levels for the image size");
  }
  PreparedSphere out;
  if (o.keep_rgb && image.channels == 3) out.rgb = image;
  const bool wrap = camera.kind == CameraKind::kEquirectangular;
  ReferenceLevel l0;
  l0.camera = camera;
  l0.intensity = ToGrey(image);
  l0.depth = depth;
  {
    // z >= min_depth (a double) as a float compare: against the smallest float at or above it.
    // Branch-free, so that the loop vectorises (NaN fails both compares).
    float lo = float(o.min_depth);
    if (double(lo) < o.min_depth) lo = std::nextafter(lo, std::numeric_limits<float>::infinity());
    const float hi = std::numeric_limits<float>::max();
    float* z = l0.depth.data.data();
    const size_t nz = l0.depth.data.size();
    for (size_t i = 0; i < nz; ++i) z[i] = (z[i] >= lo && z[i] <= hi) ? z[i] : 0.f;
  }
  out.levels.push_back(std::move(l0));
  for (int l = 1; l < o.levels; ++l) {
    const ReferenceLevel& prev = out.levels.back();
    ReferenceLevel next;
    next.camera = camera.AtLevel(l);
    next.intensity = Downsample(prev.intensity, wrap);
    next.depth = DownsampleDepth(prev.depth);
    out.levels.push_back(std::move(next));
  }
  for (size_t l = 0; l < out.levels.size(); ++l) {
    ReferenceLevel& lv = out.levels[l];
    lv.saliency = SaliencyOrder(lv.intensity, lv.depth, lv.camera, o.MaxSalientAt(int(l)), l == 0 ? o.depth_edge_tolerance : 0.0);
  }
  if ((o.salient_sectors != 1 && o.salient_sectors != mapstore::kSalientSectors) || !(o.salient_sector_density > 0) ||
      !std::isfinite(o.salient_sector_density) || o.salient_tiers < 1 || o.salient_tiers > mapstore::kSalientTiers) {
    return absl::InvalidArgumentError("PrepareReference: salient_sectors must be 1 or " +
                                      std::to_string(mapstore::kSalientSectors) + ", salient_sector_density > 0 and " +
                                      "salient_tiers 1.." + std::to_string(mapstore::kSalientTiers));
  }
  const int sectors = wrap ? o.salient_sectors : 1;
  for (size_t l = 0; l < out.levels.size() && o.SalientPointsAt(int(l)) > 0; ++l) {
    const ReferenceLevel& lv = out.levels[l];
    SalientPoints sp;
    sp.level = int(l);
    sp.width = lv.camera.width;
    sp.height = lv.camera.height;
    if (sectors > 1 && sectors <= lv.camera.width) {
      // The first points of the saliency order in each sector's columns, up to its quota.
      sp.sectors = sectors;
      const size_t quota = size_t(std::ceil(double(o.SalientPointsAt(int(l))) * o.salient_sector_density / sectors));
      std::vector<size_t> taken(size_t(sectors), 0);
      const uint64_t w = uint64_t(lv.camera.width);
      for (uint32_t i : lv.saliency) {
        const size_t s = size_t((i % w) * uint64_t(sectors) / w);
        if (taken[s] >= quota) continue;
        ++taken[s];
        sp.index.push_back(i);
      }
      // Tiers (mapstore EncodeSalientSectors): equal parts of each sector's points in saliency order.
      sp.tiers = o.salient_tiers;
      for (int s = 0; s < sectors; ++s) {
        for (int t = 0; t < sp.tiers && size_t(t) < taken[size_t(s)]; ++t) sp.sector_mask |= 1u << (t * sectors + s);
      }
    } else {
      const size_t n = std::min(o.SalientPointsAt(int(l)), lv.saliency.size());
      sp.index.assign(lv.saliency.begin(), lv.saliency.begin() + n);
    }
    const size_t n = sp.index.size();
    sp.intensity.reserve(n);
    sp.depth.reserve(n);
    sp.grad2_u.reserve(n);
    sp.grad2_v.reserve(n);
    const int w = lv.camera.width, h = lv.camera.height;
    const uint8_t* g = lv.intensity.data.data();
    for (uint32_t i : sp.index) {
      sp.intensity.push_back(g[i]);
      sp.depth.push_back(lv.depth.data[i]);
      // Twice the registration's gradient (localizer/registration.cc PixelGradient): central
      // differences, one-sided at the borders, the horizontal wrap for spheres.
      const int x = int(i % uint32_t(w)), y = int(i / uint32_t(w));
      const uint8_t* row = g + size_t(y) * w;
      int du;
      if (x > 0 && x < w - 1) du = int(row[x + 1]) - int(row[x - 1]);
      else if (wrap) du = int(row[(x + 1) % w]) - int(row[(x + w - 1) % w]);
      else du = 2 * (x == 0 ? int(row[1]) - int(row[0]) : int(row[w - 1]) - int(row[w - 2]));
      const int up = int(g[size_t(std::max(y - 1, 0)) * w + x]), dn = int(g[size_t(std::min(y + 1, h - 1)) * w + x]);
      const int dv = (y == 0 || y == h - 1) ? 2 * (dn - up) : dn - up;
      sp.grad2_u.push_back(int16_t(du));
      sp.grad2_v.push_back(int16_t(dv));
    }
    out.salient.push_back(std::move(sp));
  }
  return out;
}

Result<PreparedSphere> ReadPreparedSphere(mapstore::MapStore& store, SphereId id) {
  SM_ASSIGN_OR_RETURN(SphereHeader h, store.GetSphereHeader(id));
  std::vector<mapstore::EncodedBlob> blobs;
  for (const BlobInfo& b : h.blobs) {
    if (b.channel == Channel::kSalientPoints) continue;
    SM_ASSIGN_OR_RETURN(std::string bytes, store.GetBlob(id, b.channel, b.level));
    blobs.push_back({b.channel, b.level, std::move(bytes)});
  }
  return DecodePreparedSphere(h, blobs);
}

Result<PreparedSphere> DecodePreparedSphere(const SphereHeader& h, const std::vector<mapstore::EncodedBlob>& blobs) {
  auto find = [&](Channel c, int level) -> const mapstore::EncodedBlob* {
    for (const auto& b : blobs) {
      if (b.channel == c && b.level == level) return &b;
    }
    return nullptr;
  };
  auto need = [&](Channel c, int level) -> Result<const mapstore::EncodedBlob*> {
    const mapstore::EncodedBlob* b = find(c, level);
    if (!b) {
      return absl::NotFoundError("sphere " + std::to_string(h.id) + ": no " + ChannelName(c) + " blob at level " +
                                 std::to_string(level));
    }
    return b;
  };
  PreparedSphere out;
  if (const auto* rgb = find(Channel::kRgb, 0)) {
    SM_ASSIGN_OR_RETURN(out.rgb, mapstore::DecodeImage(rgb->bytes));
  }
  for (int l = 0; l < h.num_levels; ++l) {
    ReferenceLevel lv;
    lv.camera = h.camera.AtLevel(l);
    SM_ASSIGN_OR_RETURN(const mapstore::EncodedBlob* gi, need(Channel::kIntensity, l));
    SM_ASSIGN_OR_RETURN(const mapstore::EncodedBlob* gd, need(Channel::kDepth, l));
    SM_ASSIGN_OR_RETURN(const mapstore::EncodedBlob* gs, need(Channel::kSaliency, l));
    SM_ASSIGN_OR_RETURN(lv.intensity, mapstore::DecodeImage(gi->bytes));
    SM_ASSIGN_OR_RETURN(lv.depth, mapstore::DecodeDepth(gd->bytes));
    SM_ASSIGN_OR_RETURN(lv.saliency, mapstore::DecodeSaliency(gs->bytes));
    if (lv.intensity.width != lv.camera.width || lv.depth.width != lv.camera.width ||
        lv.intensity.height != lv.camera.height || lv.depth.height != lv.camera.height) {
      return absl::DataLossError("sphere " + std::to_string(h.id) + " level " + std::to_string(l) +
                                 ": stored images do not match the camera model");
    }
    out.levels.push_back(std::move(lv));
  }
  return out;
}

Result<std::vector<mapstore::EncodedBlob>> EncodeReference(const PreparedSphere& s, const EncodeOptions& o) {
  std::vector<mapstore::EncodedBlob> blobs;
  if (!s.rgb.empty()) {
    SM_ASSIGN_OR_RETURN(std::string b, mapstore::EncodeImage(s.rgb, o.image));
    blobs.push_back({Channel::kRgb, 0, std::move(b)});
  }
  for (size_t l = 0; l < s.levels.size(); ++l) {
    const ReferenceLevel& lv = s.levels[l];
    const int level = static_cast<int>(l);
    SM_ASSIGN_OR_RETURN(std::string gi, mapstore::EncodeImage(lv.intensity, o.image));
    blobs.push_back({Channel::kIntensity, level, std::move(gi)});
    SM_ASSIGN_OR_RETURN(std::string gd, mapstore::EncodeDepth(lv.depth, o.depth));
    blobs.push_back({Channel::kDepth, level, std::move(gd)});
    SM_ASSIGN_OR_RETURN(std::string gs, mapstore::EncodeSaliency(lv.saliency, lv.camera.width, lv.camera.height));
    blobs.push_back({Channel::kSaliency, level, std::move(gs)});
  }
  for (const SalientPoints& sp : s.salient) {
    if (sp.size() == 0) continue;
    SM_ASSIGN_OR_RETURN(std::string b, sp.sectors > 1 ? mapstore::EncodeSalientSectors(sp, sp.sectors, o.salient_inverse_step, 9,
                                                                                      sp.tiers, o.salient_gradient_step)
                                                      : mapstore::EncodeSalientPoints(sp, o.salient_inverse_step));
    blobs.push_back({Channel::kSalientPoints, sp.level, std::move(b)});
  }
  return blobs;
}

Result<std::vector<SalientPoints>> DecodeSalientLevels(const SphereHeader& h, const std::vector<mapstore::EncodedBlob>& blobs) {
  std::vector<SalientPoints> out;
  for (int l = 0; l < h.num_levels; ++l) {
    const mapstore::EncodedBlob* found = nullptr;
    for (const auto& b : blobs) {
      if (b.channel == Channel::kSalientPoints && b.level == l) found = &b;
    }
    if (!found) break;
    SM_ASSIGN_OR_RETURN(SalientPoints sp, mapstore::DecodeSalientPoints(found->bytes));
    if (sp.level != l) {
      return absl::DataLossError("sphere " + std::to_string(h.id) + ": salient points of level " +
                                 std::to_string(sp.level) + " stored as level " + std::to_string(l));
    }
    out.push_back(std::move(sp));
  }
  if (out.empty()) return absl::NotFoundError("sphere " + std::to_string(h.id) + " has no salient level");
  return out;
}

}  // namespace spheremap::localizer
