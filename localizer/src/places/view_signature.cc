#include "localizer/places/view_signature.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "../cpu_features.h"

namespace spheremap::localizer::places {

void ComputeSignature(const ImageU8& view, int8_t* out, float* scale) {
  constexpr int W = kSignatureWidth, H = kSignatureHeight, B = kSignatureBlock;
  static_assert(kViewWidth == 2 * W && kViewHeight == 2 * H, "signatures are half the view size");
  float grey[kSignatureSize], v[kSignatureSize];
  const int C = view.channels;
  // 2x2 area reduction of the grey view (BT.601 weights, as ToGrey).
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      float acc = 0;
      for (int dy = 0; dy < 2; ++dy) {
        for (int dx = 0; dx < 2; ++dx) {
          const uint8_t* p = &view.data[((2 * y + dy) * size_t(view.width) + 2 * x + dx) * C];
          acc += C == 1 ? p[0] : 0.299f * p[0] + 0.587f * p[1] + 0.114f * p[2];
        }
      }
      grey[y * W + x] = acc;
    }
  }
  // Gradient magnitude (central differences, one-sided at the border).
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      const float gx = grey[y * W + std::min(x + 1, W - 1)] - grey[y * W + std::max(x - 1, 0)];
      const float gy = grey[std::min(y + 1, H - 1) * W + x] - grey[std::max(y - 1, 0) * W + x];
      v[y * W + x] = std::sqrt(gx * gx + gy * gy);
    }
  }
  // Block normalisation, then the whole.
  for (int by = 0; by < H; by += B) {
    for (int bx = 0; bx < W; bx += B) {
      double mean = 0, norm = 0;
      for (int y = by; y < by + B; ++y) {
        for (int x = bx; x < bx + B; ++x) mean += v[y * W + x];
      }
      mean /= B * B;
      for (int y = by; y < by + B; ++y) {
        for (int x = bx; x < bx + B; ++x) {
          v[y * W + x] -= static_cast<float>(mean);
          norm += double(v[y * W + x]) * v[y * W + x];
        }
      }
      const float inv = static_cast<float>(1.0 / std::sqrt(norm + 1e-6));
      for (int y = by; y < by + B; ++y) {
        for (int x = bx; x < bx + B; ++x) v[y * W + x] *= inv;
      }
    }
  }
  double mean = 0, norm = 0;
  for (float f : v) mean += f;
  mean /= kSignatureSize;
  float peak = 0;
  for (float& f : v) {
    f -= static_cast<float>(mean);
    norm += double(f) * f;
    peak = std::max(peak, std::abs(f));
  }
  if (!(norm > 1e-12) || !(peak > 0)) {
    std::fill(out, out + kSignatureSize, int8_t{0});
    *scale = 0;
    return;
  }
  const float inv_norm = static_cast<float>(1.0 / std::sqrt(norm));
  const float q = 127.0f / peak;
  for (int i = 0; i < kSignatureSize; ++i) out[i] = static_cast<int8_t>(std::lround(v[i] * q));
  *scale = inv_norm / q;
}

namespace {

int32_t DotBaseline(const int8_t* a, const int8_t* b) {
  int32_t acc = 0;
  for (int i = 0; i < kSignatureSize; ++i) acc += int16_t(a[i]) * int16_t(b[i]);
  return acc;
}

#if defined(__x86_64__)
// 16 values a step: sign-extended to 16 bits, multiplied and added in pairs into 32-bit sums
// (|a b| <= 2^14, a pair <= 2^15: no overflow). The same integer as DotBaseline. The baseline
// build's auto-vectorised loop widened every product separately (~30 instructions per 16 values,
// most of a pinhole place query's time: docs/PERFORMANCE.md, session 27).
static_assert(kSignatureSize % 16 == 0, "whole steps of 16");
__attribute__((target("avx2"))) int32_t DotAvx2(const int8_t* a, const int8_t* b) {
  __m256i acc = _mm256_setzero_si256();
  for (int i = 0; i < kSignatureSize; i += 16) {
    const __m256i x = _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(a + i)));
    const __m256i y = _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(b + i)));
    acc = _mm256_add_epi32(acc, _mm256_madd_epi16(x, y));
  }
  __m128i sum = _mm_add_epi32(_mm256_castsi256_si128(acc), _mm256_extracti128_si256(acc, 1));
  sum = _mm_add_epi32(sum, _mm_shuffle_epi32(sum, 0x4E));
  sum = _mm_add_epi32(sum, _mm_shuffle_epi32(sum, 0xB1));
  return _mm_cvtsi128_si32(sum);
}
#endif

}  // namespace

float SignatureDot(const int8_t* a, float scale_a, const int8_t* b, float scale_b) {
#if defined(__x86_64__)
  static const bool avx2 = SimdAvailable();
  const int32_t acc = avx2 ? DotAvx2(a, b) : DotBaseline(a, b);
#else
  const int32_t acc = DotBaseline(a, b);
#endif
  return static_cast<float>(acc) * scale_a * scale_b;
}

namespace {

// The window SignatureQueryView cuts: x0, x1, y0, y1 in pixels.
struct Window {
  double x0, x1, y0, y1;
};
Window SignatureWindow(const CameraModel& camera, double hfov_deg) {
  const double half_w = camera.fx * std::tan(hfov_deg * M_PI / 360);
  const double half_h = half_w * 3.0 / 4.0 * camera.fy / camera.fx;
  return {camera.cx - half_w, camera.cx + half_w, camera.cy - half_h, camera.cy + half_h};
}

}  // namespace

bool SeesSignatureView(const CameraModel& camera, double hfov_deg) {
  if (camera.kind != CameraKind::kPinhole || !camera.IsValid() || !(hfov_deg > 1 && hfov_deg < 170)) return false;
  const Window w = SignatureWindow(camera, hfov_deg);
  return w.x0 >= -0.5 && w.y0 >= -0.5 && w.x1 <= camera.width + 0.5 && w.y1 <= camera.height + 0.5;
}

Result<ImageU8> SignatureQueryView(const ImageU8& image, const CameraModel& camera, double hfov_deg) {
  if (camera.kind != CameraKind::kPinhole || !camera.IsValid()) {
    return absl::InvalidArgumentError("signature view: a pinhole camera is needed");
  }
  if (image.width != camera.width || image.height != camera.height || (image.channels != 1 && image.channels != 3)) {
    return absl::InvalidArgumentError("signature view: the image is not the camera's (size or channels)");
  }
  if (!(hfov_deg > 1 && hfov_deg < 170)) return absl::InvalidArgumentError("signature view: field of view out of range");
  if (!SeesSignatureView(camera, hfov_deg)) {
    return absl::InvalidArgumentError("signature view: the camera sees less than " + std::to_string(int(hfov_deg)) +
                                      " degrees (4:3) about its principal point");
  }
  const auto [x0, x1, y0, y1] = SignatureWindow(camera, hfov_deg);
  // Area reduction of the window to the view size: an affine resample with INTER_AREA is not
  // available, so the window is cut at whole pixels (at most half a pixel off) and resized.
  const int ix0 = std::clamp(int(std::lround(x0)), 0, camera.width - 1);
  const int iy0 = std::clamp(int(std::lround(y0)), 0, camera.height - 1);
  const int ix1 = std::clamp(int(std::lround(x1)), ix0 + 1, camera.width);
  const int iy1 = std::clamp(int(std::lround(y1)), iy0 + 1, camera.height);
  ImageU8 out(kViewWidth, kViewHeight, image.channels);
  const int type = image.channels == 1 ? CV_8UC1 : CV_8UC3;
  const cv::Mat src(image.height, image.width, type, const_cast<uint8_t*>(image.data.data()));
  cv::Mat dst(out.height, out.width, type, out.data.data());
  cv::resize(src(cv::Rect(ix0, iy0, ix1 - ix0, iy1 - iy0)), dst, dst.size(), 0, 0, cv::INTER_AREA);
  return out;
}

}  // namespace spheremap::localizer::places
