#pragma once
// Appearance signatures: a second global descriptor of a place view, beside the network's
// embedding. A signature is the view's grey image at 32x24, its gradient magnitude, normalised in
// 4x4-cell blocks (zero mean, unit length: gain, bias and shadows across the view do not count) and
// then as a whole; two views compare by the dot product of their signatures (a correlation in
// [-1, 1]). Stored as int8 with a scale per signature (768 bytes + 4).
//
// Measured on the synthetic city (docs/PERFORMANCE.md, session 13): ranking every sphere by its
// best signature over 36 yaws and three viewpoints (the centre and panoramas synthesised 1.2 m and
// 3 m towards the road's centre) found the right place (< 5 m) for 90-93% of the query frames where
// the network's embedding found 16-19%. The signature needs the views at one field of view: a
// query is cut to the index's (SignatureQueryView), so the query camera must be known.
// Thread-safety: free functions, reentrant.

#include <cstdint>
#include <vector>

#include "localizer/places/place_views.h"
#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::localizer::places {

inline constexpr int kSignatureWidth = 32;
inline constexpr int kSignatureHeight = 24;
inline constexpr int kSignatureSize = kSignatureWidth * kSignatureHeight;
inline constexpr int kSignatureBlock = 4;  // cells per block side

// The signature of a view in the network's format (kViewWidth x kViewHeight, RGB or grey) into
// `out` (kSignatureSize values) and its scale: value i of the unit-length signature is
// out[i] * scale. A flat view (no gradient) has scale 0 (it matches nothing).
void ComputeSignature(const ImageU8& view, int8_t* out, float* scale);

// The dot product of two stored signatures (an exact integer sum, scaled; AVX2 when the CPU has
// it and SPHEREMAP_NO_SIMD is unset: the same value either way).
float SignatureDot(const int8_t* a, float scale_a, const int8_t* b, float scale_b);

// Whether a pinhole camera sees the 4:3 window of horizontal field of view `hfov_deg` about its
// principal point (what SignatureQueryView cuts); false for any other model. A wide camera with
// too short an image (KITTI's 1241x376 at 60 deg) does not.
bool SeesSignatureView(const CameraModel& camera, double hfov_deg);

// A pinhole query image as a view of horizontal field of view `hfov_deg` looking along the
// camera's optical axis: the 4:3 window of that field of view about the principal point,
// area-reduced to kViewWidth x kViewHeight (the image is assumed undistorted, square pixels).
// InvalidArgument when the camera is not a pinhole matching the image or does not see that
// window (SeesSignatureView).
Result<ImageU8> SignatureQueryView(const ImageU8& image, const CameraModel& camera, double hfov_deg);

}  // namespace spheremap::localizer::places
