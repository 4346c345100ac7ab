#pragma once
// The registration's inner loops, vectorised (AVX2 + FMA, 8 points at a time), beside the scalar
// loops of registration.cc that define them. Internal to the localizer.
//
// registration_kernels_avx2.cc compiles its own functions for AVX2 + FMA (#pragma GCC target
// after its includes); it includes nothing but <immintrin.h> and this header (plain C types), so
// that no inline function or template of another library is emitted there with AVX2
// instructions and then picked by the linker for a caller on a CPU without them. Callers test
// SimdAvailable() (cpu_features.h) first.

#include <cstddef>
#include <cstdint>

namespace spheremap::localizer::kernels {

// A current pinhole image level (size, intrinsics) and the pose reference -> camera (row-major R).
struct PinholePose {
  int width, height;
  float fx, fy, cx, cy;
  float R[9], t[3];
};

// Points [begin, end) of contiguous structure-of-arrays reference data warped into a pinhole
// image: every index is written (nothing compacted), valid[i] = 0 where the point falls outside
// the image or behind the camera, and then residual, Jacobian and sample are 0.
struct PinholeWarp {
  // Reference points (reference frame), intensity and reference-side Jacobian.
  const float *x, *y, *z, *intensity;
  const float* jref[6];
  // Current image level: grey bytes (row-major), sampled as SampleGrey3 in registration.cc does
  // (interior only).
  const uint8_t* grey;
  PinholePose cam;
  // The brightness model gain * I + bias.
  float gain, bias;
  bool esm;  // ESM mean of both Jacobians, else the reference-side one
  // Outputs.
  float* residual;
  float* jac[6];
  float* sample;
  uint8_t* valid;
};
// Returns the number of valid points.
size_t WarpPinholeAvx2(const PinholeWarp& w, size_t begin, size_t end);

// The geometric residual of points [begin, end) already warped by WarpPinholeAvx2 (its valid
// flags in `valid`): e = D(p') - z' with D the bilinear sample of the interleaved (D, dD/du,
// dD/dv) current depth, usable where all four taps hold depth (> 0), and its Jacobian in the
// reference's right perturbation (registration.cc's scalar loop). With occlusion_ratio > 0 a point
// with -e > max(occlusion_min_m, occlusion_ratio z') is hidden in the current image: its
// photometric outputs (valid, residual, Jacobian, sample) are cleared too. Every index is
// written. Returns how many photometrically valid points it cleared.
struct PinholeGeometric {
  const float *x, *y, *z;
  const float* dgg;  // interleaved (D, dD/du, dD/dv), row-major, cam.width x cam.height
  PinholePose cam;
  float occlusion_ratio, occlusion_min_m;
  // In / out: the photometric outputs of WarpPinholeAvx2.
  uint8_t* valid;
  float* residual;
  float* jac[6];
  float* sample;
  // Outputs.
  float* geo_residual;
  float* geo_jac[6];
  uint8_t* geo_valid;
};
size_t GeometricPinholeAvx2(const PinholeGeometric& g, size_t begin, size_t end);

// Robust normal equations of points [begin, end) with valid[i] != 0: H (upper triangle of the
// row-major 6x6, the lower left untouched), g, the summed robust cost and the number of points
// with weight > 0.5. Huber (k = 1.345 sigma) or Tukey (c = 4.685 sigma).
struct NormalSums {
  double H[36];
  double g[6];
  double cost;
  size_t inliers;
};
void AccumulateAvx2(const float* residual, const float* const jac[6], const uint8_t* valid, size_t begin, size_t end,
                    float sigma, bool tukey, NormalSums* out);

// The brightness model's robust moments over points [begin, end) with valid[i] != 0: with
// w = 1 for |e| <= k, else k / |e| (Huber), x = sample[i] and y = gain x + bias - e (the
// reference intensity), adds sum w, w x, w y, w x^2, w y^2 to out[0..4] (float lanes, flushed
// to double every 64 points per lane).
void BrightnessMomentsAvx2(const float* residual, const float* sample, const uint8_t* valid, size_t begin, size_t end,
                           float gain, float bias, float k, double out[5]);

// Indices i of points [0, n) whose projection (u, v) = (fx x/z + cx, fy y/z + cy) at pose (R, t)
// lies in [umin, umax] x [vmin, vmax] with z >= 1 mm, written to `out` in order; returns how many.
struct PinholeView {
  float R[9], t[3];
  float fx, fy, cx, cy;
  float umin, umax, vmin, vmax;
};
size_t VisiblePinholeAvx2(const PinholeView& v, const float* x, const float* y, const float* z, size_t n, uint32_t* out);

// Adds the values e[i] with valid[i] != 0 (all when valid is null) to a histogram of
// 2 half + 1 bins of width 1/bins_per_unit centred on 0: bin round(e bins_per_unit) + half,
// rounded half away from zero, clamped to the ends (NaN to the first). Returns how many it added.
size_t HistogramAvx2(const float* e, const uint8_t* valid, size_t n, int bins_per_unit, int half, uint32_t* counts);

// One row of the interleaved (I, dI/du, dI/dv) image for x in [1, 1 + 8 k) (the largest k with
// 1 + 8 k <= w - 1): I = row[x], dI/du = (row[x+1] - row[x-1]) / 2, dI/dv = vs (dn[x] - up[x]).
// Returns the first x not written.
int InterleaveGradientRowAvx2(const uint8_t* row, const uint8_t* up, const uint8_t* dn, int w, float vs, float* out);

}  // namespace spheremap::localizer::kernels
