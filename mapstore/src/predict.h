#pragma once
// Pixel predictors shared by the depth and filtered-image codecs (internal to mapstore).

#include <algorithm>
#include <cstdint>

namespace spheremap::mapstore {

// LOCO-I / JPEG-LS median edge detector: a = left, b = up, c = up-left.
template <typename T>
inline T MedPredict(T a, T b, T c) {
  const T mx = std::max(a, b), mn = std::min(a, b);
  if (c >= mx) return mn;
  if (c <= mn) return mx;
  return static_cast<T>(a + b - c);
}

// Prediction of pixel (x, y) of a w-wide single-channel row-major array `q`; uses the same
// neighbours on encode and decode. `med` selects MED, else left (first column: up).
template <typename T, typename S>
inline S Predict(const T* q, int w, int x, int y, bool med) {
  const size_t i = size_t(y) * w + x;
  if (x == 0) return y == 0 ? S(0) : S(q[i - w]);
  if (!med || y == 0) return S(q[i - 1]);
  return MedPredict<S>(S(q[i - 1]), S(q[i - w]), S(q[i - w - 1]));
}

}  // namespace spheremap::mapstore
