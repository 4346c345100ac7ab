#pragma once
// Test helper (tests/testing): geometric consistency of two depth maps with their poses: every pixel of A with depth is moved
// into B's frame (T_B^-1 T_A) and projected; where B has depth there too, the ranges must agree.
// This is the check that a dataset's (or our renderer's) conventions are ours: a wrong pixel
// mapping, pose direction or depth meaning makes the agreement collapse.

#include "mapstore/types.h"

namespace spheremap::localizer {

struct RangeAgreement {
  int64_t both = 0;    // pixels of A that land on a pixel of B with depth
  int64_t agree = 0;   // ... whose predicted and stored depth agree within the tolerance
  double fraction() const { return both > 0 ? double(agree) / both : 0.0; }
};

// `relative_tolerance`: |d_B - d_pred| <= tol * d_pred. `step` subsamples A's pixels.
RangeAgreement CheckRangeAgreement(const ImageF& depth_a, const Pose& T_world_a, const CameraModel& camera_a,
                                   const ImageF& depth_b, const Pose& T_world_b, const CameraModel& camera_b,
                                   double relative_tolerance = 0.05, int step = 1);

}  // namespace spheremap::localizer
