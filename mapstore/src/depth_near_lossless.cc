#include "depth_near_lossless.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <vector>

#include "residual_coder.h"

namespace spheremap::mapstore {
namespace {

// The four nearest taps (up-left, up, up-right, left): the plane must pass within one step of each.
constexpr int kNearest[4] = {6, 7, 8, 11};

// a / b rounded to nearest (halves away from zero), b > 0.
inline int64_t RoundDiv(int64_t a, int64_t b) { return a >= 0 ? (a + b / 2) / b : -((-a + b / 2) / b); }

// Where no plane is used: left + up - up-left when all three are known, else the nearest known
// neighbour, else the last known pixel.
inline int64_t Fallback(const uint32_t* row, int w, int x, int y, uint32_t last) {
  const uint32_t* up = y > 0 ? row - w : nullptr;
  const uint32_t left = x > 0 ? row[x - 1] : 0;
  const uint32_t above = up ? up[x] : 0;
  const uint32_t above_left = up && x > 0 ? up[x - 1] : 0;
  if (left && above && above_left) return int64_t(left) + above - above_left;
  if (left) return left;
  if (above) return above;
  if (above_left) return above_left;
  if (up && x + 1 < w && up[x + 1]) return up[x + 1];
  return last;
}

// The plane through the known pixels of the window when some are missing (borders, holes): the
// normal equations in integers, solved by the adjugate, so that it is exact like the full window's
// weights. False when fewer than five are known, they are collinear, or the plane misses a known
// nearest one by more than the guard.
inline bool PartialPlane(const uint32_t* row, int w, int x, int y, int64_t guard, int64_t* prediction) {
  int64_t d[12], dx[12], dy[12];
  uint8_t nearest[12];
  int n = 0;
  int64_t base = 0;
  for (int k = 11; k >= 0; --k) {  // the nearest first: the left pixel, when known, is the base
    const PlaneTap& t = kPlaneWindow[k];
    if (y + t.dy < 0 || x + t.dx < 0 || x + t.dx >= w) continue;
    const uint32_t v = row[t.dy * w + x + t.dx];
    if (v == 0) continue;
    if (n == 0) base = v;
    d[n] = int64_t(v) - base;
    dx[n] = t.dx;
    dy[n] = t.dy;
    nearest[n] = k == 6 || k == 7 || k == 8 || k == 11;
    ++n;
  }
  if (n < 5) return false;
  int64_t m01 = 0, m02 = 0, m11 = 0, m12 = 0, m22 = 0, r0 = 0, r1 = 0, r2 = 0;
  for (int i = 0; i < n; ++i) {
    m01 += dx[i];
    m02 += dy[i];
    m11 += dx[i] * dx[i];
    m12 += dx[i] * dy[i];
    m22 += dy[i] * dy[i];
    r0 += d[i];
    r1 += dx[i] * d[i];
    r2 += dy[i] * d[i];
  }
  const int64_t m00 = n;
  const int64_t a00 = m11 * m22 - m12 * m12, a01 = m02 * m12 - m01 * m22, a02 = m01 * m12 - m02 * m11;
  const int64_t a11 = m00 * m22 - m02 * m02, a12 = m01 * m02 - m00 * m12, a22 = m00 * m11 - m01 * m01;
  const int64_t det = m00 * a00 + m01 * a01 + m02 * a02;
  if (det <= 0) return false;
  // The plane's value at the pixel and its slopes, times det.
  const int64_t a = a00 * r0 + a01 * r1 + a02 * r2;
  const int64_t gx = a01 * r0 + a11 * r1 + a12 * r2;
  const int64_t gy = a02 * r0 + a12 * r1 + a22 * r2;
  const int64_t limit = guard / kPlaneDen * det;  // guard is in kPlaneDen units
  bool any = false;
  for (int i = 0; i < n; ++i) {
    if (!nearest[i]) continue;
    any = true;
    if (std::llabs(det * d[i] - a - gx * dx[i] - gy * dy[i]) > limit) return false;
  }
  if (!any) return false;
  *prediction = base + RoundDiv(a, det);
  return true;
}

// Prediction of pixel (x, y) from the reconstructed codes `c` (0 = unknown) of the pixels before
// it; `last` is the last known pixel's code. Encoder and decoder call it with the same state. A
// negative guard skips the plane (the lattice mode's prediction).
inline int64_t Predict(const uint32_t* c, int w, int x, int y, int64_t guard, uint32_t last) {
  const uint32_t* row = c + size_t(y) * w;
  if (guard >= 0 && y >= 2 && x >= 2 && x + 2 < w) {
    const int64_t base = row[x - 1];
    int64_t d[12];
    bool all = base != 0;
    for (int k = 0; k < 12; ++k) {
      const uint32_t v = row[kPlaneWindow[k].dy * w + x + kPlaneWindow[k].dx];
      all &= v != 0;
      d[k] = int64_t(v) - base;
    }
    if (all) {
      // Differences from the left pixel: the sums stay small on smooth surfaces; the weights of
      // a sum to kPlaneDen and those of the slopes to 0, so the plane is unchanged by the offset.
      int64_t a = 0, gx = 0, gy = 0;
      for (int k = 0; k < 12; ++k) {
        a += kPlaneWindow[k].w0 * d[k];
        gx += kPlaneWindow[k].wx * d[k];
        gy += kPlaneWindow[k].wy * d[k];
      }
      bool smooth = true;
      for (int k : kNearest) {
        const int64_t e = kPlaneDen * d[k] - a - gx * kPlaneWindow[k].dx - gy * kPlaneWindow[k].dy;
        smooth &= std::llabs(e) <= guard;
      }
      if (smooth) return base + RoundDiv(a, kPlaneDen);
      return Fallback(row, w, x, y, last);
    }
  }
  int64_t p;
  if (guard >= 0 && y > 0 && PartialPlane(row, w, x, y, guard, &p)) return p;
  return Fallback(row, w, x, y, last);
}

constexpr int64_t kMaxCode = 0xFFFFFFFFll;

// The mode map: one bit per block, in raster order, with the modes of the blocks to the left and
// above as context.
inline int ModeContext(const std::vector<uint8_t>& modes, int bw, int bx, int by) {
  return (bx > 0 ? modes[size_t(by) * bw + bx - 1] : 0) + 2 * (by > 0 ? modes[size_t(by - 1) * bw + bx] : 0);
}

// The shared per-pixel rule of both modes: the prediction, and in the lattice mode its nearest
// multiple of k.
inline int64_t ModePrediction(const uint32_t* c, int w, int x, int y, int64_t guard, uint32_t last, bool lattice, int64_t k) {
  if (!lattice) return Predict(c, w, x, y, guard, last);
  return k * RoundDiv(Predict(c, w, x, y, std::numeric_limits<int64_t>::min(), last), k);
}

// One encoding pass with the given block modes; the bits of each block in *block_bits when not
// null.
std::string EncodePass(const float* depth, int w, int h, double step, int substeps, const std::vector<uint8_t>& modes,
                       std::vector<double>* block_bits) {
  const size_t n = size_t(w) * h;
  const int bw = (w + kNearLosslessBlock - 1) / kNearLosslessBlock;
  const int bh = (h + kNearLosslessBlock - 1) / kNearLosslessBlock;
  thread_local std::vector<uint32_t> c;
  c.assign(n, 0);
  PixelResidualEncoder coder(w);
  for (int by = 0; by < bh; ++by) {
    for (int bx = 0; bx < bw; ++bx) coder.CodeSide(ModeContext(modes, bw, bx, by), modes[size_t(by) * bw + bx]);
  }
  if (block_bits) block_bits->assign(modes.size(), 0.0);
  const int64_t k = substeps;
  const int64_t guard = k * kPlaneDen;
  const double scale = double(substeps) / step;
  uint32_t last = 0;
  for (int y = 0; y < h; ++y) {
    const uint8_t* row_modes = modes.data() + size_t(y / kNearLosslessBlock) * bw;
    for (int x = 0; x < w; ++x) {
      const size_t i = size_t(y) * w + x;
      const double before = block_bits ? coder.bits() : 0.0;
      const float d = depth[i];
      if (!(d > 0.f) || !std::isfinite(d)) {
        coder.Code(x, false, 0);
      } else {
        const bool lattice = row_modes[x / kNearLosslessBlock] != 0;
        const double target = scale / double(d);  // inverse depth in sub-steps
        const int64_t p = ModePrediction(c.data(), w, x, y, guard, last, lattice, k);
        // Whole steps from the prediction to the truth: |target - (p + q k)| <= k / 2 (in the
        // lattice mode, p is a multiple of k and so is the code: the nearest one to the truth).
        const double steps = std::round((target - double(p)) / double(k));
        int64_t q = steps > 4e9 ? int64_t(4e9) : steps < -4e9 ? int64_t(-4e9) : int64_t(steps);
        int64_t code = p + q * k;
        // Codes are 1 .. 2^32 - 1 (0 marks unknown): the farthest and nearest depths are clamped.
        if (code < 1) q += (1 - code + k - 1) / k;
        if (code > kMaxCode) q -= (code - kMaxCode + k - 1) / k;
        code = p + q * k;
        c[i] = last = uint32_t(code);
        coder.Code(x, true, int32_t(q));
      }
      if (block_bits) (*block_bits)[size_t(y / kNearLosslessBlock) * bw + x / kNearLosslessBlock] += coder.bits() - before;
    }
  }
  return coder.Finish();
}

}  // namespace

std::string EncodeNearLosslessInverse(const float* depth, int w, int h, double step, int substeps, int* lattice_blocks) {
  const int bw = (w + kNearLosslessBlock - 1) / kNearLosslessBlock;
  const int bh = (h + kNearLosslessBlock - 1) / kNearLosslessBlock;
  // Each mode over the whole image, then each block in the mode that cost it fewer bits (an
  // estimate: a block's cost depends on its neighbours' reconstruction); the smallest of the three.
  std::vector<double> plane_bits, lattice_bits;
  std::string best = EncodePass(depth, w, h, step, substeps, std::vector<uint8_t>(size_t(bw) * bh, 0), &plane_bits);
  std::string lattice = EncodePass(depth, w, h, step, substeps, std::vector<uint8_t>(size_t(bw) * bh, 1), &lattice_bits);
  std::vector<uint8_t> modes(size_t(bw) * bh);
  for (size_t b = 0; b < modes.size(); ++b) modes[b] = lattice_bits[b] < plane_bits[b];
  std::string mixed = EncodePass(depth, w, h, step, substeps, modes, nullptr);
  int chosen = 0;
  if (lattice.size() < best.size()) {
    best.swap(lattice);
    chosen = int(modes.size());
  }
  if (mixed.size() < best.size()) {
    best.swap(mixed);
    chosen = int(std::count(modes.begin(), modes.end(), 1));
  }
  if (lattice_blocks) *lattice_blocks = chosen;
  return best;
}

Status DecodeNearLosslessInverse(std::string_view coded, int w, int h, double step, int substeps, float* out) {
  if (substeps < kNearLosslessMinSubsteps || substeps > kNearLosslessMaxSubsteps || !(step > 0)) {
    return absl::DataLossError("DecodeDepth: bad near-lossless parameters");
  }
  const size_t n = size_t(w) * h;
  const int bw = (w + kNearLosslessBlock - 1) / kNearLosslessBlock;
  const int bh = (h + kNearLosslessBlock - 1) / kNearLosslessBlock;
  thread_local std::vector<uint32_t> c;
  thread_local std::vector<uint8_t> modes;
  c.assign(n, 0);
  modes.assign(size_t(bw) * bh, 0);
  PixelResidualDecoder coder(coded, w);
  for (int by = 0; by < bh; ++by) {
    for (int bx = 0; bx < bw; ++bx) modes[size_t(by) * bw + bx] = uint8_t(coder.CodeSide(ModeContext(modes, bw, bx, by)));
  }
  const int64_t k = substeps;
  const int64_t guard = k * kPlaneDen;
  const double scale = double(substeps) / step;
  uint32_t last = 0;
  for (int y = 0; y < h; ++y) {
    const uint8_t* row_modes = modes.data() + size_t(y / kNearLosslessBlock) * bw;
    for (int x = 0; x < w; ++x) {
      const size_t i = size_t(y) * w + x;
      bool known = false;
      int32_t q = 0;
      if (!coder.Code(x, &known, &q)) return absl::DataLossError("DecodeDepth: corrupt near-lossless residuals");
      if (!known) {
        out[i] = 0.f;
        continue;
      }
      const bool lattice = row_modes[x / kNearLosslessBlock] != 0;
      const int64_t code = ModePrediction(c.data(), w, x, y, guard, last, lattice, k) + int64_t(q) * k;
      if (code < 1 || code > kMaxCode) return absl::DataLossError("DecodeDepth: near-lossless code out of range (corrupt payload)");
      c[i] = last = uint32_t(code);
      out[i] = static_cast<float>(scale / double(code));
    }
    if (!coder.ok()) return absl::DataLossError("DecodeDepth: truncated near-lossless residuals");
  }
  return absl::OkStatus();
}

}  // namespace spheremap::mapstore
