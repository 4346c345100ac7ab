#include "localizer/registration.h"

#include <Eigen/Cholesky>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <string>

#include "core/image.h"
#include "core/camera.h"
#include "cpu_features.h"
#include "registration_kernels.h"

namespace spheremap::localizer {
namespace {

constexpr float kHuberK = 1.345f;
constexpr float kTukeyC = 4.685f;
constexpr double kMadToSigma = 1.4826;

// Projection of a point in the current camera with the Jacobian d(u, v)/dP (float, inlined).
struct Projection {
  float u, v;
  float du[3], dv[3];
};

inline bool ProjectEquirect(const CameraModel& c, float x, float y, float z, Projection* p) {
  const float rho2 = x * x + z * z;
  if (rho2 < 1e-12f) return false;
  const float rho = std::sqrt(rho2), r2 = rho2 + y * y;
  const float su = float(c.width / (2 * M_PI)), sv = float(c.height / M_PI);
  p->u = (std::atan2(x, z) + float(M_PI)) * su - 0.5f;
  p->v = (float(M_PI / 2) - std::atan2(-y, rho)) * sv - 0.5f;
  p->du[0] = su * z / rho2;
  p->du[1] = 0.f;
  p->du[2] = -su * x / rho2;
  p->dv[0] = -sv * y * x / (r2 * rho);
  p->dv[1] = sv * rho / r2;
  p->dv[2] = -sv * y * z / (r2 * rho);
  return true;
}

inline bool ProjectPinhole(const CameraModel& c, float x, float y, float z, Projection* p) {
  if (z < 1e-3f) return false;
  const float iz = 1.f / z, fx = float(c.fx), fy = float(c.fy);
  p->u = fx * x * iz + float(c.cx);
  p->v = fy * y * iz + float(c.cy);
  p->du[0] = fx * iz;
  p->du[1] = 0.f;
  p->du[2] = -fx * x * iz * iz;
  p->dv[0] = 0.f;
  p->dv[1] = fy * iz;
  p->dv[2] = -fy * y * iz * iz;
  return true;
}

// Bilinear sample of the interleaved (I, gu, gv) image; horizontal wrap for spheres.
inline bool Sample3(const float* igg, int w, int h, bool wrap, float u, float v, float out[3]) {
  if (!(v >= 0.f) || v > float(h - 1)) return false;
  int x0 = static_cast<int>(std::floor(u));
  const float fx = u - float(x0);
  int x1 = x0 + 1;
  if (wrap) {
    if (x0 < 0) x0 += w;
    if (x1 >= w) x1 -= w;
    if (x0 < 0 || x0 >= w || x1 < 0 || x1 >= w) return false;
  } else if (x0 < 0 || x1 > w - 1) {
    return false;
  }
  const int y0 = std::min(static_cast<int>(v), h - 2);
  const float fy = v - float(y0);
  const float* r0 = igg + size_t(y0) * w * 3;
  const float* r1 = r0 + size_t(w) * 3;
  const float w00 = (1 - fx) * (1 - fy), w01 = fx * (1 - fy), w10 = (1 - fx) * fy, w11 = fx * fy;
  for (int k = 0; k < 3; ++k) out[k] = w00 * r0[3 * x0 + k] + w01 * r0[3 * x1 + k] + w10 * r1[3 * x0 + k] + w11 * r1[3 * x1 + k];
  return true;
}

// (I, dI/du, dI/dv) at (u, v) of a grey image: central differences at the four bilinear taps,
// then bilinear weights (the same values as Sample3 on InterleavedWithGradient's interior), read
// from the 4x4 neighbourhood. Interior only: 1 <= floor(u) <= w - 3 and 1 <= floor(v) <= h - 3.
// A pinhole level of 800x600 is 480 KB of bytes instead of 5.8 MB of floats: it stays in cache.
inline bool SampleGrey3(const uint8_t* img, int w, int h, float u, float v, float out[3]) {
  if (!(u >= 1.f) || !(u < float(w - 2)) || !(v >= 1.f) || !(v < float(h - 2))) return false;
  const int x0 = static_cast<int>(u), y0 = static_cast<int>(v);
  const float ax = u - float(x0), ay = v - float(y0);
  const uint8_t* r0 = img + size_t(y0 - 1) * w + x0;  // row y0 - 1, column x0
  const uint8_t* r1 = r0 + w;
  const uint8_t* r2 = r1 + w;
  const uint8_t* r3 = r2 + w;
  const float w11 = ax * ay, w01 = ax - w11, w10 = ay - w11, w00 = 1.f - ax - w10;
  auto f = [](uint8_t b) { return float(b); };
  out[0] = w00 * f(r1[0]) + w01 * f(r1[1]) + w10 * f(r2[0]) + w11 * f(r2[1]);
  out[1] = 0.5f * (w00 * (f(r1[1]) - f(r1[-1])) + w01 * (f(r1[2]) - f(r1[0])) + w10 * (f(r2[1]) - f(r2[-1])) +
                   w11 * (f(r2[2]) - f(r2[0])));
  out[2] = 0.5f * (w00 * (f(r2[0]) - f(r0[0])) + w01 * (f(r2[1]) - f(r0[1])) + w10 * (f(r3[0]) - f(r1[0])) +
                   w11 * (f(r3[1]) - f(r1[1])));
  return true;
}

// (dI/du, dI/dv) at one pixel: central differences, one-sided at the borders (wrapping
// horizontally for spheres). InterleavedWithGradient gives the same values for every pixel.
Eigen::RowVector2d PixelGradient(const ImageU8& I, int x, int y, bool wrap) {
  const int w = I.width, h = I.height;
  const uint8_t* row = &I.data[size_t(y) * w];
  const uint8_t* up = &I.data[size_t(std::max(y - 1, 0)) * w];
  const uint8_t* dn = &I.data[size_t(std::min(y + 1, h - 1)) * w];
  const float vs = (y == 0 || y == h - 1) ? 1.f : 0.5f;
  float gu;
  if (x > 0 && x < w - 1) gu = 0.5f * (float(row[x + 1]) - float(row[x - 1]));
  else if (wrap) gu = 0.5f * (float(row[(x + 1) % w]) - float(row[(x + w - 1) % w]));
  else gu = x == 0 ? float(row[1]) - float(row[0]) : float(row[w - 1]) - float(row[w - 2]);
  return Eigen::RowVector2d(gu, vs * (float(dn[x]) - float(up[x])));
}

// (I, dI/du, dI/dv) per pixel in one pass: central differences, one-sided at the borders
// (wrapping horizontally for spheres). The interior of each row has no branch.
std::vector<float> InterleavedWithGradient(const ImageU8& I, bool wrap) {
  const int w = I.width, h = I.height;
  std::vector<float> out(size_t(w) * h * 3);
  for (int y = 0; y < h; ++y) {
    const uint8_t* row = &I.data[size_t(y) * w];
    const uint8_t* up = &I.data[size_t(std::max(y - 1, 0)) * w];
    const uint8_t* dn = &I.data[size_t(std::min(y + 1, h - 1)) * w];
    const float vs = (y == 0 || y == h - 1) ? 1.f : 0.5f;
    float* o = &out[size_t(y) * w * 3];
    const int x_simd = SimdAvailable() ? kernels::InterleaveGradientRowAvx2(row, up, dn, w, vs, o) : 1;
    for (int x = x_simd; x < w - 1; ++x) {
      o[3 * x] = float(row[x]);
      o[3 * x + 1] = 0.5f * (float(row[x + 1]) - float(row[x - 1]));
      o[3 * x + 2] = vs * (float(dn[x]) - float(up[x]));
    }
    for (int x : {0, w - 1}) {
      const Eigen::RowVector2d g = PixelGradient(I, x, y, wrap);
      o[3 * x] = float(row[x]);
      o[3 * x + 1] = float(g[0]);
      o[3 * x + 2] = float(g[1]);
    }
  }
  return out;
}

// (D, dD/du, dD/dv) per pixel; pixels next to unknown depth or a depth edge (> 5%) get D = 0, so
// that sampling never blends two surfaces.
std::vector<float> DepthWithGradient(const ImageF& D, bool wrap) {
  const int w = D.width, h = D.height;
  std::vector<float> out(size_t(w) * h * 3, 0.f);
  for (int y = 1; y < h - 1; ++y) {
    for (int x = 0; x < w; ++x) {
      if (!wrap && (x == 0 || x == w - 1)) continue;
      const int xl = (x + w - 1) % w, xr = (x + 1) % w;
      const float c = D.at(x, y), l = D.at(xl, y), r = D.at(xr, y), u = D.at(x, y - 1), dn = D.at(x, y + 1);
      if (!(c > 0 && l > 0 && r > 0 && u > 0 && dn > 0)) continue;
      const float lim = 0.05f * c;
      if (std::abs(r - l) > 2 * lim || std::abs(dn - u) > 2 * lim) continue;
      float* o = &out[(size_t(y) * w + x) * 3];
      o[0] = c;
      o[1] = 0.5f * (r - l);
      o[2] = 0.5f * (dn - u);
    }
  }
  return out;
}



// The points a level registers, all pairs' selections one after the other (structure of arrays,
// contiguous: the warp reads them in order).
struct LevelPoints {
  std::vector<float> x, y, z, intensity;
  std::array<std::vector<float>, 6> j;
  void resize(size_t n) {
    for (auto* v : {&x, &y, &z, &intensity}) v->resize(n);
    for (auto& v : j) v.resize(n);
  }
  // Copies reference points `sel` of `ref` to [offset, offset + sel.size()).
  void CopyFrom(const RegistrationReference::Level& ref, const std::vector<uint32_t>& sel, size_t offset) {
    for (size_t k = 0; k < sel.size(); ++k) {
      const uint32_t i = sel[k];
      x[offset + k] = ref.x[i];
      y[offset + k] = ref.y[i];
      z[offset + k] = ref.z[i];
      intensity[offset + k] = ref.intensity[i];
      for (int c = 0; c < 6; ++c) j[c][offset + k] = ref.j[c][i];
    }
  }
};

// The arrays the warp reads: a LevelPoints copy, or the reference level's own arrays when one
// pair uses all of them in order (the usual odometry case: no copy).
struct PointView {
  const float *x, *y, *z, *intensity;
  const float* j[6];
  template <typename Points>
  static PointView Of(const Points& p) {
    PointView v{p.x.data(), p.y.data(), p.z.data(), p.intensity.data(), {}};
    for (int c = 0; c < 6; ++c) v.j[c] = p.j[c].data();
    return v;
  }
};

// Everything the warp of one block of points reads and writes. Every index of a block is written;
// valid[i] = 0 (and residual, Jacobian 0) where point i could not be used.
struct WarpContext {
  PointView pts;
  const CurrentFrame::Level& cur;
  Eigen::Matrix3f R;
  Eigen::Vector3f t;
  bool esm;
  float* residual;
  float* jac[6];
  float* sample;  // the sampled current intensity of each usable point
  uint8_t* valid;
  float gain = 1, bias = 0;  // affine brightness model: residual = gain * I + bias - I*
  bool simd = false;         // the AVX2 kernels for pinhole cameras
  // Geometric residual (when the current frame has depth and it is enabled): written at the same
  // index as the photometric one; geo_valid[i] = 0 where the depth could not be sampled.
  bool geometric = false;
  float* geo_residual = nullptr;
  float* geo_jac[6] = {};
  uint8_t* geo_valid = nullptr;
  float occlusion_ratio = 0;  // RegistrationOptions::occlusion_ratio
  float occlusion_min_m = 0;
};

// Warps point i into the current image: its residual, Jacobian (ESM or reference-side) and the
// projection; false when it falls outside the image.
inline bool WarpPoint(const WarpContext& c, size_t i, bool sphere, int w, int h, float* residual, float J[6],
                      float* sampled, Projection* p, float pc[3]) {
  const auto& ref = c.pts;
  const Eigen::Matrix3f& R = c.R;
  const Eigen::Vector3f& t = c.t;
  const float X = ref.x[i], Y = ref.y[i], Z = ref.z[i];
  pc[0] = R(0, 0) * X + R(0, 1) * Y + R(0, 2) * Z + t.x();
  pc[1] = R(1, 0) * X + R(1, 1) * Y + R(1, 2) * Z + t.y();
  pc[2] = R(2, 0) * X + R(2, 1) * Y + R(2, 2) * Z + t.z();
  if (!(sphere ? ProjectEquirect(c.cur.camera, pc[0], pc[1], pc[2], p) : ProjectPinhole(c.cur.camera, pc[0], pc[1], pc[2], p))) {
    return false;
  }
  float s3[3];
  if (!(sphere ? Sample3(c.cur.igg.data(), w, h, true, p->u, p->v, s3)
               : SampleGrey3(c.cur.grey.data.data(), w, h, p->u, p->v, s3))) {
    return false;
  }
  *sampled = s3[0];
  *residual = c.gain * s3[0] + c.bias - ref.intensity[i];
  if (c.esm) {
    const float gu = c.gain * s3[1], gv = c.gain * s3[2];
    // a = [gu gv] d(u,v)/dP' R ; J_cur = [a, P x a] (right perturbation in the reference frame).
    const float a0 = gu * p->du[0] + gv * p->dv[0], a1 = gu * p->du[1] + gv * p->dv[1], a2 = gu * p->du[2] + gv * p->dv[2];
    const float b0 = a0 * R(0, 0) + a1 * R(1, 0) + a2 * R(2, 0);
    const float b1 = a0 * R(0, 1) + a1 * R(1, 1) + a2 * R(2, 1);
    const float b2 = a0 * R(0, 2) + a1 * R(1, 2) + a2 * R(2, 2);
    const float jc[6] = {b0, b1, b2, Y * b2 - Z * b1, Z * b0 - X * b2, X * b1 - Y * b0};
    for (int k = 0; k < 6; ++k) J[k] = 0.5f * (jc[k] + ref.j[k][i]);
  } else {
    for (int k = 0; k < 6; ++k) J[k] = ref.j[k][i];
  }
  return true;
}

// Warps points [begin, end) into the current image and returns how many are usable.
size_t WarpBlock(const WarpContext& c, size_t begin, size_t end) {
  const CameraModel& cam = c.cur.camera;
  const bool sphere = cam.kind == CameraKind::kEquirectangular;
  const int w = cam.width, h = cam.height;
  if (c.simd && !sphere) {
    kernels::PinholePose pose{w, h, float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy), {}, {}};
    for (int r = 0; r < 3; ++r) {
      for (int q = 0; q < 3; ++q) pose.R[3 * r + q] = c.R(r, q);
      pose.t[r] = c.t[r];
    }
    kernels::PinholeWarp k;
    k.x = c.pts.x;
    k.y = c.pts.y;
    k.z = c.pts.z;
    k.intensity = c.pts.intensity;
    for (int q = 0; q < 6; ++q) k.jref[q] = c.pts.j[q];
    k.grey = c.cur.grey.data.data();
    k.cam = pose;
    k.gain = c.gain;
    k.bias = c.bias;
    k.esm = c.esm;
    k.residual = c.residual;
    for (int q = 0; q < 6; ++q) k.jac[q] = c.jac[q];
    k.sample = c.sample;
    k.valid = c.valid;
    const size_t count = kernels::WarpPinholeAvx2(k, begin, end);
    if (!c.geometric) return count;
    // The depth residual of the same points, clearing those hidden in the current image.
    kernels::PinholeGeometric g{c.pts.x, c.pts.y, c.pts.z, c.cur.dgg.data(), pose, c.occlusion_ratio, c.occlusion_min_m,
                                c.valid, c.residual, {}, c.sample, c.geo_residual, {}, c.geo_valid};
    for (int q = 0; q < 6; ++q) {
      g.jac[q] = c.jac[q];
      g.geo_jac[q] = c.geo_jac[q];
    }
    return count - kernels::GeometricPinholeAvx2(g, begin, end);
  }
  const auto& ref = c.pts;
  const Eigen::Matrix3f& R = c.R;
  size_t m = 0;
  for (size_t i = begin; i < end; ++i) {
    float J[6], pc[3];
    Projection p;
    c.valid[i] = 0;
    if (c.geometric) c.geo_valid[i] = 0;
    if (!WarpPoint(c, i, sphere, w, h, &c.residual[i], J, &c.sample[i], &p, pc)) {
      c.residual[i] = 0.f;
      c.sample[i] = 0.f;
      for (int k = 0; k < 6; ++k) c.jac[k][i] = 0.f;
      continue;
    }
    c.valid[i] = 1;
    ++m;
    for (int k = 0; k < 6; ++k) c.jac[k][i] = J[k];
    if (c.geometric) {
      const float X = ref.x[i], Y = ref.y[i], Z = ref.z[i];
      const float px = pc[0], py = pc[1], pz = pc[2];
      // e_d = D(p') - depth(P');  de/dP' = [dD/du dD/dv] d(u,v)/dP' - d depth/dP' (z, or the range).
      float d3[3];
      if (Sample3(c.cur.dgg.data(), w, h, sphere, p.u, p.v, d3)) {
        // All four taps must hold depth: a zero among them pulls the bilinear value down.
        const int x0 = static_cast<int>(std::floor(p.u)), y0 = std::min(static_cast<int>(p.v), h - 2);
        const float* dg = c.cur.dgg.data();
        auto at = [&](int x, int y) { return dg[(size_t(y) * w + ((x % w + w) % w)) * 3]; };
        if (at(x0, y0) > 0 && at(x0 + 1, y0) > 0 && at(x0, y0 + 1) > 0 && at(x0 + 1, y0 + 1) > 0) {
          const float range = std::sqrt(px * px + py * py + pz * pz);
          const float pred = sphere ? range : pz;
          const float e = d3[0] - pred;
          if (c.occlusion_ratio > 0 && -e > std::max(c.occlusion_min_m, c.occlusion_ratio * pred)) {
            // Something nearer than the point stands in front of it in the current image (a car
            // the map never saw): neither residual is of the point.
            c.valid[i] = 0;
            --m;
            c.residual[i] = 0.f;
            c.sample[i] = 0.f;
            for (int k = 0; k < 6; ++k) c.jac[k][i] = 0.f;
            continue;
          }
          const float dd0 = sphere ? px / range : 0.f, dd1 = sphere ? py / range : 0.f, dd2 = sphere ? pz / range : 1.f;
          const float a0 = d3[1] * p.du[0] + d3[2] * p.dv[0] - dd0;
          const float a1 = d3[1] * p.du[1] + d3[2] * p.dv[1] - dd1;
          const float a2 = d3[1] * p.du[2] + d3[2] * p.dv[2] - dd2;
          const float b0 = a0 * R(0, 0) + a1 * R(1, 0) + a2 * R(2, 0);
          const float b1 = a0 * R(0, 1) + a1 * R(1, 1) + a2 * R(2, 1);
          const float b2 = a0 * R(0, 2) + a1 * R(1, 2) + a2 * R(2, 2);
          const float jg[6] = {b0, b1, b2, Y * b2 - Z * b1, Z * b0 - X * b2, X * b1 - Y * b0};
          c.geo_residual[i] = e;
          for (int k = 0; k < 6; ++k) c.geo_jac[k][i] = jg[k];
          c.geo_valid[i] = 1;
        }
      }
    }
  }
  return m;
}

// Weighted normal equations of points [begin, end).
struct Normal {
  Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
  double cost = 0;
  size_t inliers = 0;
};

// Points with valid[i] != 0 only.
Normal Accumulate(const float* residual, float* const jac[6], const uint8_t* valid, size_t begin, size_t end,
                  float sigma, RobustLoss loss, bool simd) {
  Normal out;
  if (simd) {
    kernels::NormalSums sums;
    kernels::AccumulateAvx2(residual, jac, valid, begin, end, sigma, loss == RobustLoss::kTukey, &sums);
    for (int a = 0; a < 6; ++a) {
      for (int b = a; b < 6; ++b) out.H(a, b) = out.H(b, a) = sums.H[6 * a + b];
      out.g[a] = sums.g[a];
    }
    out.cost = sums.cost;
    out.inliers = sums.inliers;
    return out;
  }
  // Accumulate in float blocks, flushed to double (keeps the sums precise over 60k points).
  Eigen::Matrix<float, 6, 6> Hf = Eigen::Matrix<float, 6, 6>::Zero();
  Eigen::Matrix<float, 6, 1> gf = Eigen::Matrix<float, 6, 1>::Zero();
  size_t used = 0;
  for (size_t i = begin; i < end; ++i) {
    if (!valid[i]) continue;
    const float e = residual[i], ae = std::abs(e);
    float wgt;
    if (loss == RobustLoss::kHuber) {
      const float k = kHuberK * sigma;
      wgt = ae <= k ? 1.f : k / ae;
      out.cost += ae <= k ? 0.5 * e * e : k * (ae - 0.5 * k);
    } else {
      const float c = kTukeyC * sigma;
      const float u = e / c;
      const float t = 1.f - u * u;  // (std::pow here was 10% of a localiser's time)
      wgt = ae < c ? t * t : 0.f;
      out.cost += ae < c ? c * c / 6.0f * (1.f - t * t * t) : c * c / 6.0f;
    }
    out.inliers += wgt > 0.5f;
    Eigen::Matrix<float, 6, 1> J;
    for (int k = 0; k < 6; ++k) J[k] = jac[k][i];
    Hf.noalias() += (wgt * J) * J.transpose();
    gf.noalias() += (wgt * e) * J;
    if ((used++ & 1023) == 1023) {
      out.H += Hf.cast<double>();
      out.g += gf.cast<double>();
      Hf.setZero();
      gf.setZero();
    }
  }
  out.H += Hf.cast<double>();
  out.g += gf.cast<double>();
  return out;
}

// The at most `budget` most salient points of `ref` that project into `cam` at pose T (with a
// margin of 10% of the image), in raster order. Over budget, the rank threshold that keeps
// `budget` of them is found by marking the visible ranks (linear; no sort).
void SelectVisible(const RegistrationReference::Level& ref, const CameraModel& cam, const SE3d& T, size_t budget,
                   bool simd, std::vector<uint32_t>* out) {
  out->clear();
  const size_t n = ref.size();
  const Eigen::Matrix3f R = T.rotationMatrix().cast<float>();
  const Eigen::Vector3f t = T.translation().cast<float>();
  const bool sphere = cam.kind == CameraKind::kEquirectangular;
  const float mu = 0.1f * cam.width, mv = 0.1f * cam.height;
  if (!sphere && simd) {
    kernels::PinholeView v;
    for (int r = 0; r < 3; ++r) {
      for (int q = 0; q < 3; ++q) v.R[3 * r + q] = R(r, q);
      v.t[r] = t[r];
    }
    v.fx = float(cam.fx);
    v.fy = float(cam.fy);
    v.cx = float(cam.cx);
    v.cy = float(cam.cy);
    v.umin = -mu;
    v.umax = cam.width - 1 + mu;
    v.vmin = -mv;
    v.vmax = cam.height - 1 + mv;
    out->resize(n);
    out->resize(kernels::VisiblePinholeAvx2(v, ref.x.data(), ref.y.data(), ref.z.data(), n, out->data()));
  } else {
    for (size_t i = 0; i < n; ++i) {
      const Eigen::Vector3f p = R * Eigen::Vector3f(ref.x[i], ref.y[i], ref.z[i]) + t;
      if (sphere) {
        if (p.squaredNorm() > 1e-12f) out->push_back(uint32_t(i));
        continue;
      }
      if (p.z() < 1e-3f) continue;
      const float u = float(cam.fx) * p.x() / p.z() + float(cam.cx), v = float(cam.fy) * p.y() / p.z() + float(cam.cy);
      if (u >= -mu && u <= cam.width - 1 + mu && v >= -mv && v <= cam.height - 1 + mv) out->push_back(uint32_t(i));
    }
  }
  if (out->size() > budget) {
    // Ranks are the positions in the level's saliency order: distinct, but not below n (the
    // order's pixels without depth are not among the points).
    // One bit per rank; the threshold is where the count of set bits reaches the budget.
    uint32_t max_rank = 0;
    for (uint32_t i : *out) max_rank = std::max(max_rank, ref.rank[i]);
    thread_local std::vector<uint64_t> seen;
    seen.assign(size_t(max_rank) / 64 + 1, 0);
    for (uint32_t i : *out) seen[ref.rank[i] >> 6] |= uint64_t(1) << (ref.rank[i] & 63);
    size_t kept = 0, word = 0;
    while (word < seen.size() && kept + size_t(__builtin_popcountll(seen[word])) < budget) kept += __builtin_popcountll(seen[word++]);
    size_t threshold = 64 * word;  // ranks below: `kept` points
    for (uint64_t bits = word < seen.size() ? seen[word] : 0; bits && kept < budget; bits &= bits - 1) {
      threshold = 64 * word + size_t(__builtin_ctzll(bits)) + 1;
      ++kept;
    }
    size_t m = 0;
    for (uint32_t i : *out) {
      if (ref.rank[i] < threshold) (*out)[m++] = i;
    }
    out->resize(m);
  }
}

// Median and MAD from histograms of 1/8 bins over [-256, 256] (6.1). One pass over the values:
// the median is a bin centre, so the histogram of |e - median| is the first one folded about the
// median's bin (exact but for values at a bin's rounding tie, and for values beyond +-256, which
// count at the clamped distance: right for intensity residuals, whose MAD is far inside the range;
// HistogramMedianMad makes a second pass for residuals of any range).
class ResidualHistogram {
 public:
  static constexpr int kBinsPerUnit = 8;
  static constexpr int kHalf = 256 * kBinsPerUnit;
  ResidualHistogram() : counts_(2 * kHalf + 1, 0) {}
  // Values with valid[i] != 0 (all when valid is null).
  void Add(const float* e, const uint8_t* valid, size_t len, bool simd = false) {
    if (simd) {
      n_ += kernels::HistogramAvx2(e, valid, len, kBinsPerUnit, kHalf, counts_.data());
      return;
    }
    uint32_t* c = counts_.data();
    for (size_t i = 0; i < len; ++i) {
      if (valid && !valid[i]) continue;
      // Round half away from zero (as lround), clamped first (NaN goes to the lowest bin).
      const float x = std::fmin(std::fmax(e[i] * kBinsPerUnit, float(-kHalf)), float(kHalf));
      ++c[static_cast<int>(x + (x >= 0.f ? 0.5f : -0.5f)) + kHalf];
      ++n_;
    }
  }
  void Merge(const ResidualHistogram& o) {
    for (size_t b = 0; b < counts_.size(); ++b) counts_[b] += o.counts_[b];
    n_ += o.n_;
  }
  size_t size() const { return n_; }
  double Median() const { return n_ == 0 ? 0.0 : double(MedianBin(counts_) - kHalf) / kBinsPerUnit; }
  MedianMad Get() const {
    MedianMad out;
    if (n_ == 0) return out;
    const int bm = MedianBin(counts_);
    out.median = double(bm - kHalf) / kBinsPerUnit;
    // The median of |bin - bm|: the histogram folded about the median's bin, walked outwards from
    // it (distance d holds bins bm - d and bm + d) until half the values are within d; the same
    // bin as folding the whole histogram first, without its 4,097 adds per iteration.
    const size_t half = (n_ + 1) / 2;
    const int nb = int(counts_.size());
    size_t acc = counts_[size_t(bm)];
    int d = 0;
    while (acc < half && d < nb) {
      ++d;
      if (bm - d >= 0) acc += counts_[size_t(bm - d)];
      if (bm + d < nb) acc += counts_[size_t(bm + d)];
    }
    out.mad = double(acc >= half ? d : 0) / kBinsPerUnit;
    return out;
  }

 private:
  int MedianBin(const std::vector<uint32_t>& h) const {
    const size_t half = (n_ + 1) / 2;
    size_t acc = 0;
    for (size_t b = 0; b < h.size(); ++b) {
      acc += h[b];
      if (acc >= half) return int(b);
    }
    return 0;
  }
  std::vector<uint32_t> counts_;
  size_t n_ = 0;
};

}  // namespace

const char* RegistrationStatusName(RegistrationStatus s) {
  switch (s) {
    case RegistrationStatus::kConverged: return "converged";
    case RegistrationStatus::kNotConverged: return "not_converged";
    case RegistrationStatus::kFailed: return "failed";
  }
  return "unknown";
}

MedianMad HistogramMedianMad(const float* e, size_t n) { return HistogramMedianMad({{e, n}}); }

MedianMad HistogramMedianMad(const std::vector<std::pair<const float*, size_t>>& spans) {
  // Two passes: the second histogram is of |e - median| itself (up to 512), so that values beyond
  // the first histogram's range count at their distance (depth residuals in mm far from the
  // solution). The registration's photometric statistics fold the first histogram instead.
  ResidualHistogram h;
  for (const auto& [e, len] : spans) h.Add(e, nullptr, len);
  MedianMad out;
  if (h.size() == 0) return out;
  out.median = h.Median();
  constexpr int kBins = ResidualHistogram::kBinsPerUnit, kHalf = ResidualHistogram::kHalf;
  thread_local std::vector<uint32_t> dev;
  dev.assign(2 * kHalf + 1, 0);
  for (const auto& [e, len] : spans) {
    for (size_t i = 0; i < len; ++i) {
      const float d = std::fmin(std::abs(e[i] - float(out.median)) * kBins, float(2 * kHalf));
      ++dev[static_cast<int>(d + 0.5f)];
    }
  }
  const size_t half = (h.size() + 1) / 2;
  size_t acc = 0;
  for (size_t b = 0; b < dev.size(); ++b) {
    acc += dev[b];
    if (acc >= half) {
      out.mad = double(b) / kBins;
      break;
    }
  }
  return out;
}

namespace {

// Writes reference points with their reference-side Jacobian into a level's arrays (raw pointers:
// the loop then keeps them in registers, not reloaded after every store). One definition for the
// full level (FromPrepared) and the salient level (FromSalient), so that both give the same
// numbers for the same pixel.
class PointWriter {
 public:
  PointWriter(const CameraModel& cam, RegistrationReference::Level* out, size_t n)
      : wrap_(cam.kind == CameraKind::kEquirectangular) {
    for (auto* v : {&out->x, &out->y, &out->z, &out->intensity}) v->resize(n);
    for (auto& v : out->j) v.resize(n);
    out->rank.resize(n);
    ox_ = out->x.data();
    oy_ = out->y.data();
    oz_ = out->z.data();
    oi_ = out->intensity.data();
    orank_ = out->rank.data();
    for (int c = 0; c < 6; ++c) oj_[c] = out->j[c].data();
    // Spheres: the rays' sines and cosines per column and row.
    thread_local EquirectAngles<double> angles;
    if (wrap_) angles.Build(cam.width, cam.height);
    angles_ = &angles;
    fx_ = float(cam.fx), fy_ = float(cam.fy), cx_ = float(cam.cx), cy_ = float(cam.cy);
    su_ = cam.width / (2 * M_PI), sv_ = cam.height / M_PI;
  }
  // Point k: pixel (x, y) at depth d (> 0) with intensity i and gradient (gu, gv) per pixel.
  inline void Put(size_t k, int x, int y, float d, float i, float gu, float gv, uint32_t rank) {
    float P[3], a[3];
    if (wrap_) {
      // ProjectionJacobian of the equirectangular camera at P = d (cos(lat) sin(lon),
      // -sin(lat), cos(lat) cos(lon)), written with the ray's angles (the same matrix, no
      // call: it was half of this function's time): du/dP = su / (d cos(lat)) (cos(lon), 0,
      // -sin(lon)), dv/dP = sv / d (sin(lat) sin(lon), cos(lat), sin(lat) cos(lon)).
      const double cl = angles_->cos_lat[y], sl = angles_->sin_lat[y], so = angles_->sin_lon[x], co = angles_->cos_lon[x];
      const double dd = double(d), id = 1.0 / dd;
      const double du = double(gu) * su_ * id / cl, dv = double(gv) * sv_ * id;
      P[0] = float(cl * so * dd);
      P[1] = float(-sl * dd);
      P[2] = float(cl * co * dd);
      a[0] = float(du * co + dv * sl * so);
      a[1] = float(dv * cl);
      a[2] = float(-du * so + dv * sl * co);
    } else {
      // Pinhole, in float: P = d ((x - cx) / fx, (y - cy) / fy, 1), the gradient through
      // du/dP = fx / z (1, 0, -X / z) and dv/dP = fy / z (0, 1, -Y / z).
      const float iz = 1.f / d;
      P[0] = (float(x) - cx_) / fx_ * d;
      P[1] = (float(y) - cy_) / fy_ * d;
      P[2] = d;
      a[0] = gu * fx_ * iz;
      a[1] = gv * fy_ * iz;
      a[2] = -(a[0] * P[0] + a[1] * P[1]) * iz;
    }
    ox_[k] = P[0];
    oy_[k] = P[1];
    oz_[k] = P[2];
    oi_[k] = i;
    orank_[k] = rank;
    for (int c = 0; c < 3; ++c) oj_[c][k] = a[c];
    // P x a
    oj_[3][k] = P[1] * a[2] - P[2] * a[1];
    oj_[4][k] = P[2] * a[0] - P[0] * a[2];
    oj_[5][k] = P[0] * a[1] - P[1] * a[0];
  }
  static void Shrink(RegistrationReference::Level* out, size_t kept) {
    for (auto* v : {&out->x, &out->y, &out->z, &out->intensity}) v->resize(kept);
    for (auto& v : out->j) v.resize(kept);
    out->rank.resize(kept);
  }

 private:
  const bool wrap_;
  const EquirectAngles<double>* angles_ = nullptr;
  float fx_, fy_, cx_, cy_;
  double su_, sv_;
  float* __restrict ox_;
  float* __restrict oy_;
  float* __restrict oz_;
  float* __restrict oi_;
  uint32_t* __restrict orank_;
  float* oj_[6];
};

}  // namespace

Result<RegistrationReference> RegistrationReference::FromPrepared(const PreparedSphere& sphere) {
  if (sphere.levels.empty()) return absl::InvalidArgumentError("registration: the reference has no levels");
  RegistrationReference ref;
  for (size_t l = 0; l < sphere.levels.size(); ++l) {
    const ReferenceLevel& lv = sphere.levels[l];
    const CameraModel& cam = lv.camera;
    const bool wrap = cam.kind == CameraKind::kEquirectangular;
    const size_t n = lv.saliency.size();
    Level out;
    out.camera = cam;
    // In raster order: the sum does not care about the order, and warped neighbours then read
    // neighbouring memory of the current image (measured: warp 13.8 -> 5.8 ms).
    // Raster order from a bitmap of the chosen pixels (linear; no sort), ranks kept per pixel.
    const size_t npix = size_t(cam.width) * cam.height;
    thread_local std::vector<uint64_t> bits;
    thread_local std::vector<uint32_t> rank_of;
    bits.assign(npix / 64 + 1, 0);
    rank_of.resize(npix);
    for (size_t k = 0; k < n; ++k) {
      const uint32_t p = lv.saliency[k];
      if (p >= npix) return absl::InvalidArgumentError("registration: a saliency index is outside its level");
      bits[p >> 6] |= uint64_t(1) << (p & 63);
      rank_of[p] = uint32_t(k);
    }
    PointWriter writer(cam, &out, n);
    const int w = cam.width, h = cam.height;
    const uint8_t* grey = lv.intensity.data.data();
    const float* depth = lv.depth.data.data();
    const uint32_t* rank = rank_of.data();
    size_t kept = 0;
    int y = 0;
    size_t row_start = 0;  // y * w, following the raster order of the bits
    for (size_t wd = 0; wd < bits.size(); ++wd) {
      for (uint64_t b = bits[wd]; b; b &= b - 1) {
        const size_t idx = 64 * wd + size_t(__builtin_ctzll(b));
        while (idx >= row_start + size_t(w)) {
          ++y;
          row_start += size_t(w);
        }
        const int x = int(idx - row_start);
        const float d = depth[idx];
        if (!(d > 0)) continue;
        // The gradient at the pixel alone, as InterleavedWithGradient defines it (computing the
        // whole level's gradient image cost more than the salient points: 25 MB at 2048x1024);
        // central differences inline away from the borders.
        float gu, gv;
        if (x > 0 && x < w - 1 && y > 0 && y < h - 1) {
          const uint8_t* row = grey + idx;
          gu = 0.5f * (float(row[1]) - float(row[-1]));
          gv = 0.5f * (float(row[w]) - float(row[-w]));
        } else {
          const Eigen::RowVector2d g = PixelGradient(lv.intensity, x, y, wrap);
          gu = float(g[0]);
          gv = float(g[1]);
        }
        writer.Put(kept++, x, y, d, float(grey[idx]), gu, gv, rank[idx]);
      }
    }
    PointWriter::Shrink(&out, kept);
    ref.levels_.push_back(std::move(out));
  }
  return ref;
}

Result<RegistrationReference> RegistrationReference::FromSalient(const CameraModel& camera,
                                                                 const std::vector<SalientPoints>& levels) {
  if (levels.empty()) return absl::InvalidArgumentError("registration: no salient levels");
  if (!camera.IsValid()) return absl::InvalidArgumentError("registration: invalid camera model");
  RegistrationReference ref;
  for (size_t l = 0; l < levels.size(); ++l) {
    const SalientPoints& sp = levels[l];
    const CameraModel cam = camera.AtLevel(int(l));
    if (sp.level != int(l) || sp.width != cam.width || sp.height != cam.height) {
      return absl::InvalidArgumentError("registration: salient level " + std::to_string(l) + " is " +
                                        std::to_string(sp.width) + "x" + std::to_string(sp.height) + " of level " +
                                        std::to_string(sp.level) + ", the camera's level is " +
                                        std::to_string(cam.width) + "x" + std::to_string(cam.height));
    }
    if (!sp.has_gradients()) {
      return absl::FailedPreconditionError("registration: salient level " + std::to_string(l) +
                                           " has no gradients (stored before they were; use the full level)");
    }
    const size_t n = sp.size();
    if (sp.intensity.size() != n || sp.depth.size() != n) {
      return absl::InvalidArgumentError("registration: inconsistent salient point arrays");
    }
    // Raster order (see FromPrepared); the rank is the point's place in the stored order, which
    // keeps the saliency order exactly between chunks (mapstore/codec.h).
    thread_local std::vector<uint32_t> order;
    order.resize(n);
    for (size_t k = 0; k < n; ++k) order[k] = uint32_t(k);
    std::sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return sp.index[a] < sp.index[b]; });
    Level out;
    out.camera = cam;
    PointWriter writer(out.camera, &out, n);
    const uint64_t npix = uint64_t(cam.width) * cam.height;
    size_t kept = 0;
    for (uint32_t k : order) {
      const uint32_t idx = sp.index[k];
      if (idx >= npix) return absl::InvalidArgumentError("registration: a salient index is outside its level");
      const float d = sp.depth[k];
      if (!(d > 0) || !std::isfinite(d)) continue;
      const int x = int(idx % uint32_t(cam.width)), y = int(idx / uint32_t(cam.width));
      writer.Put(kept++, x, y, d, float(sp.intensity[k]), 0.5f * float(sp.grad2_u[k]), 0.5f * float(sp.grad2_v[k]),
                 uint32_t(k));
    }
    PointWriter::Shrink(&out, kept);
    ref.levels_.push_back(std::move(out));
  }
  return ref;
}

Result<CurrentFrame> CurrentFrame::Build(const ImageU8& image, const CameraModel& camera, int levels,
                                         const ImageF* depth) {
  if (!camera.IsValid() || image.width != camera.width || image.height != camera.height) {
    return absl::InvalidArgumentError("registration: current image and camera sizes differ");
  }
  if (depth && (depth->width != camera.width || depth->height != camera.height)) {
    return absl::InvalidArgumentError("registration: current depth and camera sizes differ");
  }
  if (levels < 1 || (camera.width >> (levels - 1)) < 8 || (camera.height >> (levels - 1)) < 4) {
    return absl::InvalidArgumentError("registration: bad number of levels for the image size");
  }
  CurrentFrame f;
  const bool wrap = camera.kind == CameraKind::kEquirectangular;
  ImageU8 grey = ToGrey(image);
  ImageF d = depth ? *depth : ImageF();
  for (int l = 0; l < levels; ++l) {
    Level lv;
    lv.camera = camera.AtLevel(l);
    // Spheres sample a float (I, dI/du, dI/dv) image (wrapping); pinholes the grey level itself.
    lv.grey = l == 0 ? std::move(grey) : Downsample(f.levels_.back().grey, wrap);
    if (wrap) lv.igg = InterleavedWithGradient(lv.grey, wrap);
    if (depth) {
      if (l > 0) d = DownsampleDepth(d);
      lv.dgg = DepthWithGradient(d, wrap);
    }
    f.levels_.push_back(std::move(lv));
  }
  return f;
}

RegistrationResult Register(const RegistrationReference& reference, const CurrentFrame& current,
                            const SE3d& T_init, const RegistrationOptions& o) {
  return RegisterMulti({{&reference, SE3d()}}, {{&current, SE3d()}}, T_init, o);
}

RegistrationResult RegisterMulti(const std::vector<ReferenceInput>& references, const std::vector<CameraInput>& cameras,
                                 const SE3d& T_init, const RegistrationOptions& o) {
  RegistrationResult result;
  result.T_cur_ref = T_init;
  if (references.empty() || cameras.empty()) {
    result.message = "no reference or no camera";
    return result;
  }
  size_t levels_sz = SIZE_MAX;
  for (const auto& r : references) levels_sz = std::min(levels_sz, r.reference->levels().size());
  for (const auto& c : cameras) levels_sz = std::min(levels_sz, c.frame->levels().size());
  const int levels = static_cast<int>(levels_sz);
  if (levels == 0) {
    result.message = "no pyramid levels";
    return result;
  }
  result.iterations.assign(levels, 0);
  // Pairs (reference k, camera c): the reference's points are warped by T_c_rig * T * T_first_k.
  struct Pair {
    const RegistrationReference::Level* ref;
    const CurrentFrame::Level* cur;
    SE3d T_cam_rig, T_first_ref;
    Eigen::Matrix<double, 6, 6> adj;  // maps the update on T into the reference's own parameters
    size_t offset = 0;
    std::vector<uint32_t> active;     // selected reference points, raster order
    size_t ref_index = 0;             // which of `references`
  };
  // Scratch kept per thread across calls (no allocation per registration once warm).
  struct Scratch {
    std::vector<float> residual, sample, jac[6], geo_residual, geo_jac[6];
    std::vector<uint8_t> valid, geo_valid;
    LevelPoints points;
  };
  thread_local Scratch scratch;
  auto& [residual, sample, jac, geo_residual, geo_jac, valid, geo_valid, points] = scratch;
  const bool simd = o.simd && SimdAvailable();
  bool geometric = o.geometric_weight > 0;
  for (const auto& c : cameras) geometric = geometric && !c.frame->levels().empty() && !c.frame->levels()[0].dgg.empty();
  if (o.geometric_weight > 0 && !geometric) {
    result.message = "geometric_weight needs current frames built with depth";
    return result;
  }
  SE3d T = T_init;
  // Brightness model and robust scale per reference (a previous frame shares the camera's light,
  // a sphere of the map does not), or one for all (per_reference_statistics = false).
  const size_t nrefs = references.size();
  const bool per_ref = o.per_reference_statistics && nrefs > 1;
  std::vector<float> gains(nrefs, 1.f), biases(nrefs, 0.f), sigmas(nrefs, 1.f);
  for (const auto& r : references) {
    if (!(r.weight >= 0) || !std::isfinite(r.weight)) {
      result.message = "reference weights must be finite and >= 0";
      return result;
    }
  }
  Eigen::Vector3d last_t_step = Eigen::Vector3d::Constant(1e9), last_r_step = Eigen::Vector3d::Constant(1e9);
  for (int l = levels - 1; l >= 0; --l) {
    if ((l < static_cast<int>(o.iterations.size()) ? o.iterations[l] : o.iterations.back()) == 0 &&
        !(l == levels - 1 && o.rotation_iterations > 0)) {
      continue;  // a level without iterations (e.g. a coarse-only registration)
    }
    std::vector<Pair> pairs;
    size_t n = 0;
    const size_t budget = o.MaxPointsAt(l);
    for (size_t ri = 0; ri < references.size(); ++ri) {
      const auto& r = references[ri];
      for (const auto& c : cameras) {
        Pair p{&r.reference->levels()[l], &c.frame->levels()[l], c.T_cam_rig, r.T_first_ref,
               r.T_first_ref.inverse().Adj(), n, {}, ri};
        SelectVisible(*p.ref, p.cur->camera, p.T_cam_rig * T * p.T_first_ref, budget, simd, &p.active);
        n += p.active.size();
        pairs.push_back(std::move(p));
      }
    }
    // One pair using all its reference's points (in order, as SelectVisible lists them): read
    // them where they are; else copy the selections one after the other.
    const bool in_place = pairs.size() == 1 && pairs[0].active.size() == pairs[0].ref->size();
    PointView view;
    if (in_place) {
      view = PointView::Of(*pairs[0].ref);
    } else {
      points.resize(n);
      for (const Pair& p : pairs) points.CopyFrom(*p.ref, p.active, p.offset);
      view = PointView::Of(points);
    }
    const int full_iters = l < static_cast<int>(o.iterations.size()) ? o.iterations[l] : o.iterations.back();
    const int rot_iters = l == levels - 1 ? std::max(0, o.rotation_iterations) : 0;
    const int iters = full_iters + rot_iters;
    residual.resize(n);
    sample.resize(n);
    valid.resize(n);
    for (auto& j : jac) j.resize(n);
    if (geometric) {
      geo_residual.resize(n);
      geo_valid.assign(n, 0);
      for (auto& j : geo_jac) j.resize(n);
    }
    for (int it = 0; it < iters; ++it) {
      using Clock = std::chrono::steady_clock;
      auto ms_since = [](Clock::time_point a) { return std::chrono::duration<double, std::milli>(Clock::now() - a).count(); };
      auto t_phase = Clock::now();
      // Blocks of points: per pair, split among the threads. Block b writes its usable points
      // at [begin_b, begin_b + count_b).
      struct Block {
        size_t pair, begin, end, count = 0;
      };
      std::vector<Block> blocks;
      const int per_pair = std::max(1, o.threads);
      for (size_t pi = 0; pi < pairs.size(); ++pi) {
        const size_t np = pairs[pi].active.size();
        const int nb = std::max(1, std::min<int>(per_pair, int(np / 4096) + 1));
        for (int b = 0; b < nb; ++b) {
          blocks.push_back({pi, pairs[pi].offset + np * size_t(b) / size_t(nb), pairs[pi].offset + np * size_t(b + 1) / size_t(nb)});
        }
      }
      std::vector<WarpContext> contexts;
      contexts.reserve(pairs.size());
      for (const Pair& p : pairs) {
        const SE3d Tp = p.T_cam_rig * T * p.T_first_ref;
        WarpContext wc{view, *p.cur, Tp.rotationMatrix().cast<float>(), Tp.translation().cast<float>(),
                       o.jacobian == JacobianMode::kEsm, residual.data(), {}, sample.data(), valid.data(),
                       gains[per_ref ? p.ref_index : 0], biases[per_ref ? p.ref_index : 0], simd};
        for (int k = 0; k < 6; ++k) wc.jac[k] = jac[k].data();
        if (geometric) {
          wc.geometric = true;
          wc.geo_residual = geo_residual.data();
          wc.geo_valid = geo_valid.data();
          wc.occlusion_ratio = float(o.occlusion_ratio);
          wc.occlusion_min_m = float(o.occlusion_min_m);
          for (int k = 0; k < 6; ++k) wc.geo_jac[k] = geo_jac[k].data();
        }
        contexts.push_back(wc);
      }
      const int nblocks = static_cast<int>(blocks.size());
      const int threads = std::max(1, std::min(o.threads, nblocks));
#pragma omp parallel for num_threads(threads) schedule(static, 1) if (threads > 1)
      for (int b = 0; b < nblocks; ++b) {
        blocks[b].count = WarpBlock(contexts[blocks[b].pair], blocks[b].begin, blocks[b].end);
      }
      size_t m = 0;
      for (const Block& b : blocks) m += b.count;
      if (m < o.min_valid_points || double(m) < o.min_valid_fraction * double(n)) {
        result.status = RegistrationStatus::kFailed;
        result.message = "level " + std::to_string(l) + ": " + std::to_string(m) + " of " + std::to_string(n) +
                         " points usable (the pose left the reference's view)";
        result.T_cur_ref = T;
        return result;
      }
      result.warp_ms += ms_since(t_phase);
      t_phase = Clock::now();
      // One histogram per reference (per-reference statistics), merged for the shared scale.
      std::vector<ResidualHistogram> hists(per_ref ? nrefs : 1);
      for (const Block& b : blocks) {
        hists[per_ref ? pairs[b.pair].ref_index : 0].Add(residual.data() + b.begin, valid.data() + b.begin, b.end - b.begin,
                                                         simd);
      }
      ResidualHistogram all = hists[0];
      for (size_t ri = 1; ri < hists.size(); ++ri) all.Merge(hists[ri]);
      const MedianMad mm = all.Get();
      std::vector<MedianMad> mms(nrefs, mm);
      if (per_ref) {
        for (size_t ri = 0; ri < nrefs; ++ri) {
          if (hists[ri].size() > 0) mms[ri] = hists[ri].Get();
        }
      }
      result.robust_ms += ms_since(t_phase);
      t_phase = Clock::now();
      const float sigma = float(std::max(0.1, kMadToSigma * mm.mad));
      for (size_t ri = 0; ri < nrefs; ++ri) sigmas[ri] = per_ref ? float(std::max(0.1, kMadToSigma * mms[ri].mad)) : sigma;
      if (o.affine_brightness) {
        // Gain and bias by matching the (Huber-weighted) mean and spread of I* and of the sampled I,
        // for the next iteration. Not the regression slope of I* on I: far from alignment the two
        // decorrelate and the slope shrinks towards 0 (measured: it then locks onto a flat image).
        // I* is recovered from the stored residual: I* = gain I + bias - e.
        for (size_t ri = 0; ri < (per_ref ? nrefs : 1); ++ri) {
          double sw = 0, sx = 0, sy = 0, sxx = 0, syy = 0;
          const float k = kHuberK * sigmas[ri];
          for (const Block& b : blocks) {
            if (per_ref && pairs[b.pair].ref_index != ri) continue;
            if (simd) {
              double m5[5] = {0, 0, 0, 0, 0};
              kernels::BrightnessMomentsAvx2(residual.data(), sample.data(), valid.data(), b.begin, b.end, gains[ri],
                                             biases[ri], k, m5);
              sw += m5[0];
              sx += m5[1];
              sy += m5[2];
              sxx += m5[3];
              syy += m5[4];
              continue;
            }
            for (size_t i = b.begin; i < b.end; ++i) {
              if (!valid[i]) continue;
              const float e = residual[i], ae = std::abs(e);
              const double wgt = ae <= k ? 1.0 : k / ae;
              const double x = sample[i], y = double(gains[ri]) * x + biases[ri] - e;
              sw += wgt;
              sx += wgt * x;
              sy += wgt * y;
              sxx += wgt * x * x;
              syy += wgt * y * y;
            }
          }
          if (sw <= 0) continue;
          const double mx = sx / sw, my = sy / sw;
          const double vx = sxx / sw - mx * mx, vy = syy / sw - my * my;
          if (vx > 1e-6 && vy > 1e-6) {
            const double a = std::sqrt(vy / vx);
            if (a > 0.2 && a < 5.0) {  // a plausible exposure change; else keep the last model
              gains[ri] = float(a);
              biases[ri] = float(my - a * mx);
            }
          }
        }
      }
      // The geometric residuals' own robust scale (MAD in millimetres).
      float sigma_g = 1.f;
      if (geometric) {
        thread_local std::vector<float> mm_values;
        mm_values.clear();
        for (const Block& b : blocks)
          for (size_t i = b.begin; i < b.end; ++i)
            if (geo_valid[i]) mm_values.push_back(1000.f * geo_residual[i]);
        const MedianMad gm = HistogramMedianMad(mm_values.data(), mm_values.size());
        sigma_g = float(std::max(1e-4, kMadToSigma * gm.mad / 1000.0));
      }
      std::vector<Normal> normals(blocks.size()), geo_normals(geometric ? blocks.size() : 0);
#pragma omp parallel for num_threads(threads) schedule(static, 1) if (threads > 1)
      for (int b = 0; b < nblocks; ++b) {
        normals[b] = Accumulate(residual.data(), contexts[0].jac, valid.data(), blocks[b].begin, blocks[b].end,
                                sigmas[pairs[blocks[b].pair].ref_index], o.loss, simd);
        if (geometric) {
          geo_normals[b] = Accumulate(geo_residual.data(), contexts[0].geo_jac, geo_valid.data(), blocks[b].begin,
                                      blocks[b].end, sigma_g, o.loss, simd);
        }
      }
      // Joint cost: each kind of residual normalised by its own variance (photometric alone
      // needs no normalisation: the solution does not depend on the scale).
      // With per-reference statistics each reference's residuals are normalised by their own
      // variance, then weighted by the reference's weight.
      const bool normalise = geometric || per_ref;
      const double wg = geometric ? o.geometric_weight / (double(sigma_g) * sigma_g) : 0.0;
      Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
      Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
      double cost = 0;
      size_t inliers = 0;
      for (size_t b = 0; b < blocks.size(); ++b) {
        // The Jacobians are with respect to each reference's own right perturbation x_k; the
        // update is on T: T exp(d) T_first_k = T T_first_k exp(Adj(T_first_k^-1) d).
        const Pair& p = pairs[blocks[b].pair];
        const Normal& nb = normals[b];
        const double sr = sigmas[p.ref_index];
        const double wp = references[p.ref_index].weight * (normalise ? o.photometric_weight / (sr * sr) : 1.0);
        H += wp * (p.adj.transpose() * nb.H * p.adj);
        g += wp * (p.adj.transpose() * nb.g);
        if (geometric) {
          H += wg * (p.adj.transpose() * geo_normals[b].H * p.adj);
          g += wg * (p.adj.transpose() * geo_normals[b].g);
        }
        cost += nb.cost;
        inliers += nb.inliers;
      }
      result.accumulate_ms += ms_since(t_phase);
      t_phase = Clock::now();
      if (it < rot_iters) {
        // Rotation only, about the current camera's centre: the left perturbation
        // T <- exp([0, w]) T, whose normal equations are those of the right one mapped by
        // Adj(T^-1), restricted to the rotation block.
        const Eigen::Matrix<double, 6, 6> A = T.inverse().Adj();
        const Eigen::Matrix3d Hr = (A.transpose() * H * A).bottomRightCorner<3, 3>();
        const Eigen::Vector3d gr = (A.transpose() * g).tail<3>();
        const Eigen::LDLT<Eigen::Matrix3d> lr(Hr);
        if (lr.info() == Eigen::Success && lr.vectorD().minCoeff() > 0) {
          SE3d::Tangent d = SE3d::Tangent::Zero();
          d.tail<3>() = -lr.solve(gr);
          if (d.allFinite()) T = SE3d::exp(d) * T;
        }
        result.solve_ms += ms_since(t_phase);
        continue;
      }
      const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt(H);
      if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 1e-12 * ldlt.vectorD().maxCoeff())) {
        result.status = RegistrationStatus::kFailed;
        result.message = "level " + std::to_string(l) + ": singular normal equations (no texture or depth)";
        result.T_cur_ref = T;
        return result;
      }
      const Eigen::Matrix<double, 6, 1> delta = -ldlt.solve(g);
      if (!delta.allFinite()) {
        result.status = RegistrationStatus::kFailed;
        result.message = "non-finite update";
        result.T_cur_ref = T;
        return result;
      }
      T = T * SE3d::exp(delta);
      result.solve_ms += ms_since(t_phase);
      ++result.iterations[l];
      last_t_step = delta.head<3>();
      last_r_step = delta.tail<3>();
      {  // statistics of the last iteration run (the finest level registered)
        result.num_valid = m;
        result.residual_mad = mm.mad;
        result.final_cost = cost / double(m);
        result.inlier_ratio = double(inliers) / double(m);
        // Photometric only: H is unnormalised, the covariance is sigma^2 H^-1; joint: H^-1.
        result.covariance = normalise ? Eigen::Matrix<double, 6, 6>(H.inverse())
                                      : Eigen::Matrix<double, 6, 6>(double(sigma) * sigma * H.inverse());
        result.gain = gains[0];
        result.bias = biases[0];
      }
      if (last_t_step.norm() < o.min_translation_step && last_r_step.norm() < o.min_rotation_step) break;
    }
  }
  result.T_cur_ref = T;
  if (last_t_step.norm() < o.converged_translation && last_r_step.norm() < o.converged_rotation) {
    result.status = RegistrationStatus::kConverged;
  } else {
    result.status = RegistrationStatus::kNotConverged;
    result.message = "iterations ran out with an update of " + std::to_string(last_t_step.norm()) + " m / " +
                     std::to_string(last_r_step.norm()) + " rad";
  }
  return result;
}

}  // namespace spheremap::localizer
