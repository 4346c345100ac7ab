// AVX2 + FMA versions of the registration's inner loops (see registration_kernels.h). They compute
// what the scalar loops of registration.cc compute, 8 points at a time; the last partial group of
// 8 is masked. Compiled for AVX2 + FMA by the pragma below (no per-file compiler flags: one SIMD
// style with reference.cc's target attributes); called only after SimdAvailable().

#include <immintrin.h>

#include <cstddef>
#include <cstring>

#include "registration_kernels.h"

// Every function below, and only those (the includes above are compiled for the baseline).
#pragma GCC push_options
#pragma GCC target("avx2,fma")

namespace spheremap::localizer::kernels {
namespace {

inline __m256 Load(const float* p, __m256i lanes, bool full) {
  return full ? _mm256_loadu_ps(p) : _mm256_maskload_ps(p, lanes);
}
inline void Store(float* p, __m256 v, __m256i lanes, bool full) {
  if (full) {
    _mm256_storeu_ps(p, v);
  } else {
    _mm256_maskstore_ps(p, lanes, v);
  }
}
// Lanes [0, n) set.
inline __m256i FirstLanes(size_t n) {
  const __m256i idx = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(n)), idx);
}
inline double HorizontalSum(__m256 v) {
  const __m128 lo = _mm256_castps256_ps128(v), hi = _mm256_extractf128_ps(v, 1);
  const __m256d d = _mm256_add_pd(_mm256_cvtps_pd(lo), _mm256_cvtps_pd(hi));
  const __m128d s = _mm_add_pd(_mm256_castpd256_pd128(d), _mm256_extractf128_pd(d, 1));
  return _mm_cvtsd_f64(_mm_add_sd(s, _mm_unpackhi_pd(s, s)));
}

// The lanes whose valid byte (of the first n <= 8 at p) is non-zero, as a float mask.
inline __m256 ValidLanes(const uint8_t* p, size_t n) {
  __m128i vb;
  if (n == 8) {
    vb = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(p));
  } else {
    alignas(16) uint8_t tmp[16] = {};
    for (size_t q = 0; q < n; ++q) tmp[q] = p[q];
    vb = _mm_load_si128(reinterpret_cast<const __m128i*>(tmp));
  }
  return _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_cvtepu8_epi32(vb), _mm256_setzero_si256()));
}

// Row r of lane j = the 4 bytes at img + base[j] + r * stride, r = 0..3 (a 4x4 neighbourhood per
// lane). Scalar loads: on this project's AMD EPYC machine the registration ran 3-8% faster with
// these than with four 8-lane AVX2 gathers (the gathers were its hottest instructions).
inline void Load4x4(const uint8_t* img, __m256i base, int stride, __m256i g[4]) {
  alignas(32) int32_t o[8];
  _mm256_store_si256(reinterpret_cast<__m256i*>(o), base);
  auto at = [&](int j, int r) {
    int32_t v;
    std::memcpy(&v, img + o[j] + ptrdiff_t(r) * stride, 4);
    return v;
  };
  for (int r = 0; r < 4; ++r) g[r] = _mm256_setr_epi32(at(0, r), at(1, r), at(2, r), at(3, r), at(4, r), at(5, r), at(6, r), at(7, r));
}

// A PinholePose in lanes: the transform into the camera, and a row vector times R.
struct PoseLanes {
  __m256 r[9], t[3], fx, fy, cx, cy;
  explicit PoseLanes(const PinholePose& p) {
    for (int k = 0; k < 9; ++k) r[k] = _mm256_set1_ps(p.R[k]);
    for (int k = 0; k < 3; ++k) t[k] = _mm256_set1_ps(p.t[k]);
    fx = _mm256_set1_ps(p.fx);
    fy = _mm256_set1_ps(p.fy);
    cx = _mm256_set1_ps(p.cx);
    cy = _mm256_set1_ps(p.cy);
  }
  // P' = R P + t, row q.
  __m256 Row(int q, __m256 X, __m256 Y, __m256 Z) const {
    return _mm256_fmadd_ps(r[3 * q], X, _mm256_fmadd_ps(r[3 * q + 1], Y, _mm256_fmadd_ps(r[3 * q + 2], Z, t[q])));
  }
  // (a R)_c: a row vector (of d(...)/dP') carried into the reference frame.
  __m256 TimesR(int c, __m256 a0, __m256 a1, __m256 a2) const {
    return _mm256_fmadd_ps(a0, r[c], _mm256_fmadd_ps(a1, r[3 + c], _mm256_mul_ps(a2, r[6 + c])));
  }
};
// The right perturbation's Jacobian [b, P x b] of a residual whose derivative in the reference
// frame is b.
inline void RightJacobian(__m256 X, __m256 Y, __m256 Z, __m256 b0, __m256 b1, __m256 b2, __m256 j[6]) {
  j[0] = b0;
  j[1] = b1;
  j[2] = b2;
  j[3] = _mm256_fmsub_ps(Y, b2, _mm256_mul_ps(Z, b1));
  j[4] = _mm256_fmsub_ps(Z, b0, _mm256_mul_ps(X, b2));
  j[5] = _mm256_fmsub_ps(X, b1, _mm256_mul_ps(Y, b0));
}

}  // namespace

size_t WarpPinholeAvx2(const PinholeWarp& w, size_t begin, size_t end) {
  const PoseLanes P(w.cam);
  const __m256 fx = P.fx, fy = P.fy;
  const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.f), half = _mm256_set1_ps(0.5f);
  const __m256 zmin = _mm256_set1_ps(1e-3f);
  // Interior taps only: 1 <= u < w - 2, 1 <= v < h - 2 (the 4x4 neighbourhood inside the image).
  const __m256 lo = one, umax = _mm256_set1_ps(float(w.cam.width - 2)), vmax = _mm256_set1_ps(float(w.cam.height - 2));
  const __m256 gain = _mm256_set1_ps(w.gain), bias = _mm256_set1_ps(w.bias);
  const __m256i stride = _mm256_set1_epi32(w.cam.width), bytemask = _mm256_set1_epi32(0xFF);
  const uint8_t* img = w.grey;
  size_t count = 0;
  for (size_t i = begin; i < end; i += 8) {
    const bool full = i + 8 <= end;
    const __m256i lanes = full ? _mm256_set1_epi32(-1) : FirstLanes(end - i);
    const __m256 X = Load(w.x + i, lanes, full), Y = Load(w.y + i, lanes, full), Z = Load(w.z + i, lanes, full);
    const __m256 px = P.Row(0, X, Y, Z), py = P.Row(1, X, Y, Z), pz = P.Row(2, X, Y, Z);
    const __m256 iz = _mm256_div_ps(one, pz);
    const __m256 xz = _mm256_mul_ps(px, iz), yz = _mm256_mul_ps(py, iz);
    const __m256 u = _mm256_fmadd_ps(fx, xz, P.cx), v = _mm256_fmadd_ps(fy, yz, P.cy);
    // NaN compares false.
    __m256 in = _mm256_and_ps(_mm256_cmp_ps(pz, zmin, _CMP_GT_OQ), _mm256_castsi256_ps(lanes));
    in = _mm256_and_ps(in, _mm256_and_ps(_mm256_cmp_ps(u, lo, _CMP_GE_OQ), _mm256_cmp_ps(u, umax, _CMP_LT_OQ)));
    in = _mm256_and_ps(in, _mm256_and_ps(_mm256_cmp_ps(v, lo, _CMP_GE_OQ), _mm256_cmp_ps(v, vmax, _CMP_LT_OQ)));
    const __m256 us = _mm256_blendv_ps(one, u, in), vs = _mm256_blendv_ps(one, v, in);  // (1, 1) outside: safe
    const __m256 x0f = _mm256_floor_ps(us), y0f = _mm256_floor_ps(vs);
    const __m256 ax = _mm256_sub_ps(us, x0f), ay = _mm256_sub_ps(vs, y0f);
    // Byte offset of (x0 - 1, y0 - 1); four rows of four bytes each.
    const __m256i base = _mm256_add_epi32(_mm256_mullo_epi32(_mm256_sub_epi32(_mm256_cvttps_epi32(y0f), _mm256_set1_epi32(1)), stride),
                                          _mm256_sub_epi32(_mm256_cvttps_epi32(x0f), _mm256_set1_epi32(1)));
    __m256i g[4];
    Load4x4(img, base, w.cam.width, g);
    const __m256i g0 = g[0], g1 = g[1], g2 = g[2], g3 = g[3];
    auto byte = [&](__m256i g, int k) {
      return _mm256_cvtepi32_ps(_mm256_and_si256(k == 0 ? g : _mm256_srli_epi32(g, 8 * k), bytemask));
    };
    // p_rc: row y0 - 1 + r, column x0 - 1 + c.
    const __m256 p01 = byte(g0, 1), p02 = byte(g0, 2);
    const __m256 p10 = byte(g1, 0), p11 = byte(g1, 1), p12 = byte(g1, 2), p13 = byte(g1, 3);
    const __m256 p20 = byte(g2, 0), p21 = byte(g2, 1), p22 = byte(g2, 2), p23 = byte(g2, 3);
    const __m256 p31 = byte(g3, 1), p32 = byte(g3, 2);
    const __m256 w11 = _mm256_mul_ps(ax, ay), w01 = _mm256_sub_ps(ax, w11), w10 = _mm256_sub_ps(ay, w11);
    const __m256 w00 = _mm256_sub_ps(_mm256_sub_ps(one, ax), w10);
    auto blend = [&](__m256 a, __m256 b, __m256 c, __m256 d) {
      return _mm256_fmadd_ps(w00, a, _mm256_fmadd_ps(w01, b, _mm256_fmadd_ps(w10, c, _mm256_mul_ps(w11, d))));
    };
    const __m256 s = _mm256_and_ps(in, blend(p11, p12, p21, p22));
    const __m256 Iref = Load(w.intensity + i, lanes, full);
    const __m256 e = _mm256_and_ps(in, _mm256_sub_ps(_mm256_fmadd_ps(gain, s, bias), Iref));
    Store(w.residual + i, e, lanes, full);
    Store(w.sample + i, s, lanes, full);
    if (w.esm) {
      const __m256 hg = _mm256_mul_ps(half, gain);
      const __m256 gu = _mm256_mul_ps(hg, blend(_mm256_sub_ps(p12, p10), _mm256_sub_ps(p13, p11), _mm256_sub_ps(p22, p20),
                                                _mm256_sub_ps(p23, p21)));
      const __m256 gv = _mm256_mul_ps(hg, blend(_mm256_sub_ps(p21, p01), _mm256_sub_ps(p22, p02), _mm256_sub_ps(p31, p11),
                                                _mm256_sub_ps(p32, p12)));
      // a = [gu gv] d(u,v)/dP' with du/dP' = fx/z (1, 0, -x/z), dv/dP' = fy/z (0, 1, -y/z).
      const __m256 fgu = _mm256_mul_ps(_mm256_mul_ps(fx, iz), gu), fgv = _mm256_mul_ps(_mm256_mul_ps(fy, iz), gv);
      const __m256 a0 = fgu, a1 = fgv;
      const __m256 a2 = _mm256_sub_ps(zero, _mm256_fmadd_ps(fgu, xz, _mm256_mul_ps(fgv, yz)));
      // b = a R (the current-side Jacobian in the reference frame), J_cur = [b, P x b].
      __m256 jc[6];
      RightJacobian(X, Y, Z, P.TimesR(0, a0, a1, a2), P.TimesR(1, a0, a1, a2), P.TimesR(2, a0, a1, a2), jc);
      for (int k = 0; k < 6; ++k) {
        const __m256 j = _mm256_mul_ps(half, _mm256_add_ps(jc[k], Load(w.jref[k] + i, lanes, full)));
        Store(w.jac[k] + i, _mm256_and_ps(in, j), lanes, full);
      }
    } else {
      for (int k = 0; k < 6; ++k) Store(w.jac[k] + i, _mm256_and_ps(in, Load(w.jref[k] + i, lanes, full)), lanes, full);
    }
    const int bits = _mm256_movemask_ps(in);
    count += static_cast<size_t>(__builtin_popcount(bits));
    const size_t n = full ? 8 : end - i;
    for (size_t k = 0; k < n; ++k) w.valid[i + k] = static_cast<uint8_t>((bits >> k) & 1);
  }
  return count;
}

size_t GeometricPinholeAvx2(const PinholeGeometric& g, size_t begin, size_t end) {
  const PoseLanes P(g.cam);
  const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.f);
  const __m256 ratio = _mm256_set1_ps(g.occlusion_ratio), min_m = _mm256_set1_ps(g.occlusion_min_m);
  const bool occlusion = g.occlusion_ratio > 0;
  const size_t row = size_t(g.cam.width) * 3;
  size_t cleared = 0;
  for (size_t i = begin; i < end; i += 8) {
    const bool full = i + 8 <= end;
    const size_t n = full ? 8 : end - i;
    const __m256i lanes = full ? _mm256_set1_epi32(-1) : FirstLanes(n);
    const __m256 ok = ValidLanes(g.valid + i, n);
    if (_mm256_movemask_ps(ok) == 0) {
      for (int k = 0; k < 6; ++k) Store(g.geo_jac[k] + i, zero, lanes, full);
      Store(g.geo_residual + i, zero, lanes, full);
      for (size_t k = 0; k < n; ++k) g.geo_valid[i + k] = 0;
      continue;
    }
    const __m256 X = Load(g.x + i, lanes, full), Y = Load(g.y + i, lanes, full), Z = Load(g.z + i, lanes, full);
    const __m256 px = P.Row(0, X, Y, Z), py = P.Row(1, X, Y, Z), pz = P.Row(2, X, Y, Z);
    const __m256 iz = _mm256_div_ps(one, _mm256_blendv_ps(one, pz, ok));
    const __m256 xz = _mm256_mul_ps(px, iz), yz = _mm256_mul_ps(py, iz);
    const __m256 u = _mm256_blendv_ps(one, _mm256_fmadd_ps(P.fx, xz, P.cx), ok);
    const __m256 v = _mm256_blendv_ps(one, _mm256_fmadd_ps(P.fy, yz, P.cy), ok);
    const __m256 x0f = _mm256_floor_ps(u), y0f = _mm256_floor_ps(v);
    const __m256 ax = _mm256_sub_ps(u, x0f), ay = _mm256_sub_ps(v, y0f);
    alignas(32) int32_t xi[8], yi[8];
    _mm256_store_si256(reinterpret_cast<__m256i*>(xi), _mm256_cvttps_epi32(x0f));
    _mm256_store_si256(reinterpret_cast<__m256i*>(yi), _mm256_cvttps_epi32(y0f));
    // tap[q][j]: value q of lane j; q = 3 * tap + channel, taps (x0, y0), (x0+1, y0), (x0, y0+1),
    // (x0+1, y0+1). A valid photometric lane is inside the image with a pixel to spare.
    alignas(32) float tap[12][8];
    for (int j = 0; j < 8; ++j) {
      const float* r0 = g.dgg + size_t(yi[j]) * row + size_t(xi[j]) * 3;
      const float* r1 = r0 + row;
      for (int q = 0; q < 6; ++q) {
        tap[q][j] = r0[q];
        tap[6 + q][j] = r1[q];
      }
    }
    const __m256 w11 = _mm256_mul_ps(ax, ay), w01 = _mm256_sub_ps(ax, w11), w10 = _mm256_sub_ps(ay, w11);
    const __m256 w00 = _mm256_sub_ps(_mm256_sub_ps(one, ax), w10);
    __m256 d[3];
    for (int c = 0; c < 3; ++c) {
      d[c] = _mm256_fmadd_ps(w00, _mm256_load_ps(tap[c]),
                             _mm256_fmadd_ps(w01, _mm256_load_ps(tap[3 + c]),
                                             _mm256_fmadd_ps(w10, _mm256_load_ps(tap[6 + c]), _mm256_mul_ps(w11, _mm256_load_ps(tap[9 + c])))));
    }
    __m256 has = ok;
    for (int q = 0; q < 4; ++q) has = _mm256_and_ps(has, _mm256_cmp_ps(_mm256_load_ps(tap[3 * q]), zero, _CMP_GT_OQ));
    const __m256 e = _mm256_sub_ps(d[0], pz);
    if (occlusion) {
      const __m256 limit = _mm256_max_ps(min_m, _mm256_mul_ps(ratio, pz));
      const __m256 hidden = _mm256_and_ps(has, _mm256_cmp_ps(_mm256_sub_ps(zero, e), limit, _CMP_GT_OQ));
      const int hb = _mm256_movemask_ps(hidden);
      if (hb) {
        cleared += static_cast<size_t>(__builtin_popcount(hb));
        const __m256 keep = _mm256_andnot_ps(hidden, _mm256_castsi256_ps(_mm256_set1_epi32(-1)));
        Store(g.residual + i, _mm256_and_ps(keep, Load(g.residual + i, lanes, full)), lanes, full);
        Store(g.sample + i, _mm256_and_ps(keep, Load(g.sample + i, lanes, full)), lanes, full);
        for (int k = 0; k < 6; ++k) Store(g.jac[k] + i, _mm256_and_ps(keep, Load(g.jac[k] + i, lanes, full)), lanes, full);
        for (size_t k = 0; k < n; ++k) {
          if ((hb >> k) & 1) g.valid[i + k] = 0;
        }
        has = _mm256_andnot_ps(hidden, has);
      }
    }
    // de/dP' = [dD/du dD/dv] d(u,v)/dP' - (0, 0, 1); du/dP' = fx/z (1, 0, -x/z), dv/dP' = fy/z (0, 1, -y/z).
    const __m256 fgu = _mm256_mul_ps(_mm256_mul_ps(P.fx, iz), d[1]), fgv = _mm256_mul_ps(_mm256_mul_ps(P.fy, iz), d[2]);
    const __m256 a0 = fgu, a1 = fgv;
    const __m256 a2 = _mm256_sub_ps(_mm256_sub_ps(zero, _mm256_fmadd_ps(fgu, xz, _mm256_mul_ps(fgv, yz))), one);
    __m256 jg[6];
    RightJacobian(X, Y, Z, P.TimesR(0, a0, a1, a2), P.TimesR(1, a0, a1, a2), P.TimesR(2, a0, a1, a2), jg);
    Store(g.geo_residual + i, _mm256_and_ps(has, e), lanes, full);
    for (int k = 0; k < 6; ++k) Store(g.geo_jac[k] + i, _mm256_and_ps(has, jg[k]), lanes, full);
    const int bits = _mm256_movemask_ps(has);
    for (size_t k = 0; k < n; ++k) g.geo_valid[i + k] = static_cast<uint8_t>((bits >> k) & 1);
  }
  return cleared;
}

void AccumulateAvx2(const float* residual, const float* const jac[6], const uint8_t* valid, size_t begin, size_t end,
                    float sigma, bool tukey, NormalSums* out) {
  for (double& h : out->H) h = 0;
  for (double& g : out->g) g = 0;
  out->cost = 0;
  out->inliers = 0;
  const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.f), halfv = _mm256_set1_ps(0.5f);
  const __m256 sign = _mm256_set1_ps(-0.f);
  const float k = 1.345f * sigma, c = 4.685f * sigma;
  const __m256 kv = _mm256_set1_ps(k), khalf = _mm256_set1_ps(0.5f * k), cv = _mm256_set1_ps(c), icv = _mm256_set1_ps(1.f / c);
  const __m256 c26 = _mm256_set1_ps(c * c / 6.f);
  // Float sums per lane, flushed to double every 1,024 points (precise over 60k points).
  __m256 H[21], g[6], cost;
  auto clear = [&] {
    for (auto& h : H) h = zero;
    for (auto& x : g) x = zero;
    cost = zero;
  };
  auto flush = [&] {
    int q = 0;
    for (int a = 0; a < 6; ++a)
      for (int b = a; b < 6; ++b) out->H[6 * a + b] += HorizontalSum(H[q++]);
    for (int a = 0; a < 6; ++a) out->g[a] += HorizontalSum(g[a]);
    out->cost += HorizontalSum(cost);
    clear();
  };
  clear();
  size_t since_flush = 0;
  for (size_t i = begin; i < end; i += 8) {
    const bool full = i + 8 <= end;
    const __m256i lanes = full ? _mm256_set1_epi32(-1) : FirstLanes(end - i);
    const __m256 ok = ValidLanes(valid + i, full ? 8 : end - i);
    const __m256 e = _mm256_and_ps(ok, Load(residual + i, lanes, full));
    const __m256 ae = _mm256_andnot_ps(sign, e);
    __m256 wgt, cst;
    if (!tukey) {
      const __m256 inner = _mm256_cmp_ps(ae, kv, _CMP_LE_OQ);
      wgt = _mm256_blendv_ps(_mm256_div_ps(kv, ae), one, inner);
      cst = _mm256_blendv_ps(_mm256_mul_ps(kv, _mm256_sub_ps(ae, khalf)), _mm256_mul_ps(halfv, _mm256_mul_ps(e, e)), inner);
    } else {
      const __m256 inner = _mm256_cmp_ps(ae, cv, _CMP_LT_OQ);
      const __m256 uu = _mm256_mul_ps(e, icv);
      const __m256 t = _mm256_fnmadd_ps(uu, uu, one);
      const __m256 t2 = _mm256_mul_ps(t, t);
      wgt = _mm256_and_ps(inner, t2);
      cst = _mm256_blendv_ps(c26, _mm256_mul_ps(c26, _mm256_fnmadd_ps(t2, t, one)), inner);
    }
    wgt = _mm256_and_ps(ok, wgt);
    cost = _mm256_add_ps(cost, _mm256_and_ps(ok, cst));
    out->inliers += static_cast<size_t>(__builtin_popcount(_mm256_movemask_ps(_mm256_cmp_ps(wgt, halfv, _CMP_GT_OQ))));
    __m256 J[6], wJ[6];
    for (int a = 0; a < 6; ++a) {
      J[a] = _mm256_and_ps(ok, Load(jac[a] + i, lanes, full));
      wJ[a] = _mm256_mul_ps(wgt, J[a]);
      g[a] = _mm256_fmadd_ps(wJ[a], e, g[a]);
    }
    int q = 0;
    for (int a = 0; a < 6; ++a)
      for (int b = a; b < 6; ++b, ++q) H[q] = _mm256_fmadd_ps(wJ[a], J[b], H[q]);
    since_flush += 8;
    if (since_flush >= 1024) {
      flush();
      since_flush = 0;
    }
  }
  flush();
}

void BrightnessMomentsAvx2(const float* residual, const float* sample, const uint8_t* valid, size_t begin, size_t end,
                           float gain, float bias, float k, double out[5]) {
  const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.f), sign = _mm256_set1_ps(-0.f);
  const __m256 kv = _mm256_set1_ps(k), gv = _mm256_set1_ps(gain), bv = _mm256_set1_ps(bias);
  __m256 s[5] = {zero, zero, zero, zero, zero};
  auto flush = [&] {
    for (int q = 0; q < 5; ++q) {
      out[q] += HorizontalSum(s[q]);
      s[q] = zero;
    }
  };
  int since_flush = 0;
  for (size_t i = begin; i < end; i += 8) {
    const bool full = i + 8 <= end;
    const __m256i lanes = full ? _mm256_set1_epi32(-1) : FirstLanes(end - i);
    const __m256 ok = ValidLanes(valid + i, full ? 8 : end - i);
    const __m256 e = _mm256_and_ps(ok, Load(residual + i, lanes, full));
    const __m256 x = _mm256_and_ps(ok, Load(sample + i, lanes, full));
    const __m256 ae = _mm256_andnot_ps(sign, e);
    const __m256 w = _mm256_and_ps(ok, _mm256_blendv_ps(_mm256_div_ps(kv, ae), one, _mm256_cmp_ps(ae, kv, _CMP_LE_OQ)));
    const __m256 y = _mm256_sub_ps(_mm256_fmadd_ps(gv, x, bv), e);
    const __m256 wx = _mm256_mul_ps(w, x), wy = _mm256_mul_ps(w, y);
    s[0] = _mm256_add_ps(s[0], w);
    s[1] = _mm256_add_ps(s[1], wx);
    s[2] = _mm256_add_ps(s[2], wy);
    s[3] = _mm256_fmadd_ps(wx, x, s[3]);
    s[4] = _mm256_fmadd_ps(wy, y, s[4]);
    if (++since_flush == 64) {
      flush();
      since_flush = 0;
    }
  }
  flush();
}

size_t VisiblePinholeAvx2(const PinholeView& v, const float* x, const float* y, const float* z, size_t n, uint32_t* out) {
  const __m256 r00 = _mm256_set1_ps(v.R[0]), r01 = _mm256_set1_ps(v.R[1]), r02 = _mm256_set1_ps(v.R[2]);
  const __m256 r10 = _mm256_set1_ps(v.R[3]), r11 = _mm256_set1_ps(v.R[4]), r12 = _mm256_set1_ps(v.R[5]);
  const __m256 r20 = _mm256_set1_ps(v.R[6]), r21 = _mm256_set1_ps(v.R[7]), r22 = _mm256_set1_ps(v.R[8]);
  const __m256 t0 = _mm256_set1_ps(v.t[0]), t1 = _mm256_set1_ps(v.t[1]), t2 = _mm256_set1_ps(v.t[2]);
  const __m256 fx = _mm256_set1_ps(v.fx), fy = _mm256_set1_ps(v.fy), cx = _mm256_set1_ps(v.cx), cy = _mm256_set1_ps(v.cy);
  const __m256 umin = _mm256_set1_ps(v.umin), umax = _mm256_set1_ps(v.umax);
  const __m256 vmin = _mm256_set1_ps(v.vmin), vmax = _mm256_set1_ps(v.vmax);
  const __m256 zmin = _mm256_set1_ps(1e-3f);
  size_t m = 0;
  for (size_t i = 0; i < n; i += 8) {
    const bool full = i + 8 <= n;
    const __m256i lanes = full ? _mm256_set1_epi32(-1) : FirstLanes(n - i);
    const __m256 X = Load(x + i, lanes, full), Y = Load(y + i, lanes, full), Z = Load(z + i, lanes, full);
    const __m256 px = _mm256_fmadd_ps(r00, X, _mm256_fmadd_ps(r01, Y, _mm256_fmadd_ps(r02, Z, t0)));
    const __m256 py = _mm256_fmadd_ps(r10, X, _mm256_fmadd_ps(r11, Y, _mm256_fmadd_ps(r12, Z, t1)));
    const __m256 pz = _mm256_fmadd_ps(r20, X, _mm256_fmadd_ps(r21, Y, _mm256_fmadd_ps(r22, Z, t2)));
    const __m256 u = _mm256_add_ps(_mm256_div_ps(_mm256_mul_ps(fx, px), pz), cx);
    const __m256 vv = _mm256_add_ps(_mm256_div_ps(_mm256_mul_ps(fy, py), pz), cy);
    __m256 in = _mm256_and_ps(_mm256_cmp_ps(pz, zmin, _CMP_GE_OQ), _mm256_castsi256_ps(lanes));
    in = _mm256_and_ps(in, _mm256_and_ps(_mm256_cmp_ps(u, umin, _CMP_GE_OQ), _mm256_cmp_ps(u, umax, _CMP_LE_OQ)));
    in = _mm256_and_ps(in, _mm256_and_ps(_mm256_cmp_ps(vv, vmin, _CMP_GE_OQ), _mm256_cmp_ps(vv, vmax, _CMP_LE_OQ)));
    int bits = _mm256_movemask_ps(in);
    while (bits) {
      const int k = __builtin_ctz(bits);
      out[m++] = static_cast<uint32_t>(i + k);
      bits &= bits - 1;
    }
  }
  return m;
}

size_t HistogramAvx2(const float* e, const uint8_t* valid, size_t n, int bins_per_unit, int half, uint32_t* counts) {
  const __m256 scale = _mm256_set1_ps(float(bins_per_unit));
  const __m256 lo = _mm256_set1_ps(float(-half)), hi = _mm256_set1_ps(float(half));
  const __m256 halfv = _mm256_set1_ps(0.5f), sign = _mm256_set1_ps(-0.f);
  const __m256i offset = _mm256_set1_epi32(half);
  size_t added = 0;
  alignas(32) int32_t bins[8];
  for (size_t i = 0; i < n; i += 8) {
    const bool full = i + 8 <= n;
    const size_t len = full ? 8 : n - i;
    const __m256i lanes = full ? _mm256_set1_epi32(-1) : FirstLanes(len);
    // max/min with the constant second return it for NaN: NaN goes to the first bin.
    const __m256 x = _mm256_min_ps(_mm256_max_ps(_mm256_mul_ps(Load(e + i, lanes, full), scale), lo), hi);
    // round half away from zero: trunc(x + copysign(0.5, x))
    const __m256 r = _mm256_add_ps(x, _mm256_or_ps(halfv, _mm256_and_ps(sign, x)));
    _mm256_store_si256(reinterpret_cast<__m256i*>(bins), _mm256_add_epi32(_mm256_cvttps_epi32(r), offset));
    for (size_t k = 0; k < len; ++k) {
      if (valid && !valid[i + k]) continue;
      ++counts[bins[k]];
      ++added;
    }
  }
  return added;
}

namespace {
// Eight bytes as floats (a function, not a lambda: the target pragma covers functions).
inline __m256 Load8(const uint8_t* p) {
  return _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(p))));
}
}  // namespace

int InterleaveGradientRowAvx2(const uint8_t* row, const uint8_t* up, const uint8_t* dn, int w, float vs, float* out) {
  const __m256 halfv = _mm256_set1_ps(0.5f), vsv = _mm256_set1_ps(vs);
  // (a, b, c) x 8 -> a0 b0 c0 a1 b1 c1 ... a7 b7 c7: three permutes and two blends per output.
  const __m256i pa0 = _mm256_setr_epi32(0, 0, 0, 1, 0, 0, 2, 0), pb0 = _mm256_setr_epi32(0, 0, 0, 0, 1, 0, 0, 2);
  const __m256i pc0 = _mm256_setr_epi32(0, 0, 0, 0, 0, 1, 0, 0);
  const __m256i pa1 = _mm256_setr_epi32(0, 3, 0, 0, 4, 0, 0, 5), pb1 = _mm256_setr_epi32(0, 0, 3, 0, 0, 4, 0, 0);
  const __m256i pc1 = _mm256_setr_epi32(2, 0, 0, 3, 0, 0, 4, 0);
  const __m256i pa2 = _mm256_setr_epi32(0, 0, 6, 0, 0, 7, 0, 0), pb2 = _mm256_setr_epi32(5, 0, 0, 6, 0, 0, 7, 0);
  const __m256i pc2 = _mm256_setr_epi32(0, 5, 0, 0, 6, 0, 0, 7);
  int x = 1;
  // The loads read row[x + 1 .. x + 8]: stop while x + 8 <= w - 1.
  for (; x + 8 <= w - 1; x += 8) {
    const __m256 a = Load8(row + x);
    const __m256 b = _mm256_mul_ps(halfv, _mm256_sub_ps(Load8(row + x + 1), Load8(row + x - 1)));
    const __m256 c = _mm256_mul_ps(vsv, _mm256_sub_ps(Load8(dn + x), Load8(up + x)));
    float* o = out + 3 * size_t(x);
    const __m256 o0 = _mm256_blend_ps(_mm256_blend_ps(_mm256_permutevar8x32_ps(a, pa0), _mm256_permutevar8x32_ps(b, pb0), 0x92),
                                      _mm256_permutevar8x32_ps(c, pc0), 0x24);
    const __m256 o1 = _mm256_blend_ps(_mm256_blend_ps(_mm256_permutevar8x32_ps(a, pa1), _mm256_permutevar8x32_ps(b, pb1), 0x24),
                                      _mm256_permutevar8x32_ps(c, pc1), 0x49);
    const __m256 o2 = _mm256_blend_ps(_mm256_blend_ps(_mm256_permutevar8x32_ps(a, pa2), _mm256_permutevar8x32_ps(b, pb2), 0x49),
                                      _mm256_permutevar8x32_ps(c, pc2), 0x92);
    _mm256_storeu_ps(o, o0);
    _mm256_storeu_ps(o + 8, o1);
    _mm256_storeu_ps(o + 16, o2);
  }
  return x;
}

}  // namespace spheremap::localizer::kernels

#pragma GCC pop_options
