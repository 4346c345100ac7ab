#pragma once
// Which SIMD paths this CPU may run, checked once per process: the localizer's AVX2 code (the
// registration's kernels, registration_kernels_avx2.cc, and the saliency order's row loops in
// reference.cc) is compiled for AVX2 in the source itself (GCC target attributes and pragmas, no
// per-file compiler flags) and runs only when this says so. Internal to the localizer.
// Thread-safety: reentrant.

namespace spheremap::localizer {

// True when the CPU runs AVX2 and FMA and the environment variable SPHEREMAP_NO_SIMD is unset or
// "0" (the tests run the baseline paths with it set).
bool SimdAvailable();

}  // namespace spheremap::localizer
