#pragma once
// Near-lossless coding of inverse depth: the noise-matched depth codec's layout 4 (internal to
// mapstore; the codec is chosen and framed by codec_depth.cc).
//
// The other layouts quantise every pixel's inverse depth to the nearest multiple of the step and
// then code the integers losslessly, so a slanted smooth surface becomes a staircase whose every
// tread edge costs a residual. This layout quantises the prediction residual instead (JPEG-LS's
// near-lossless mode): the reconstruction lives on a grid `substeps` times finer than the step,
// each pixel is predicted from its already reconstructed neighbours and only the number of whole
// steps between prediction and truth is coded, so that every reconstructed inverse depth is still
// within step/2 of the truth (the bound the blob states) but a smooth surface is reconstructed
// smooth and costs a zero per pixel. The prediction is the least-squares plane through the twelve
// causal neighbours within two pixels (exact integer weights), used where that plane passes within
// one step of the four nearest of them; elsewhere (edges, holes, borders) left + up - up-left,
// or the nearest known neighbour. That is the "plane" mode. Where the input's own quantisation is
// coarser than the step (millimetre depth nearer than 1 / sqrt(1000 step) m: 1 m at 1e-3 1/m) the
// staircase is in the data and a smooth prediction misses every tread; there the "lattice" mode
// codes the values rounded to the step grid, predicted by left + up - up-left rounded to it (the
// other layouts' rule). Each 32x32 block has its mode, in a map coded first; the encoder codes the
// whole image in each mode, gives every block the one that cost it fewer bits and keeps the
// smallest of the three codings. Residuals, unknown-pixel flags and the map are range-coded with
// the context models of residual_coder.h.

#include <cstdint>
#include <string>
#include <string_view>

#include "core/status.h"

namespace spheremap::mapstore {

// Reconstruction grid per step; 16 measured 5-7% larger on livingroom1_micro (PERFORMANCE.md).
constexpr int kNearLosslessSubsteps = 64;
// Side of the square blocks that each choose their mode (below).
constexpr int kNearLosslessBlock = 32;
// Accepted range of a stored substeps value.
constexpr int kNearLosslessMinSubsteps = 8;  // keeps every coded step count within int32
constexpr int kNearLosslessMaxSubsteps = 1024;

// The plane mode's causal window: offsets and the least-squares plane's weights times kPlaneDen.
// For values v_k at (dx_k, dy_k), the plane v = a + gx dx + gy dy fitted to them has
// a = sum(w0_k v_k) / kPlaneDen, gx = sum(wx_k v_k) / kPlaneDen, gy = sum(wy_k v_k) / kPlaneDen:
// exact rationals, so encoder and decoder agree on every machine (the unit test recomputes them
// from the normal equations).
struct PlaneTap {
  int dx, dy;
  int64_t w0, wx, wy;
};
constexpr int64_t kPlaneDen = 1650;
constexpr PlaneTap kPlaneWindow[12] = {
    {-2, -2, -275, -165, -297}, {-1, -2, -200, -90, -252}, {0, -2, -125, -15, -207}, {1, -2, -50, 60, -162},
    {2, -2, 25, 135, -117},     {-2, -1, 100, -120, -6},   {-1, -1, 175, -45, 39},   {0, -1, 250, 30, 84},
    {1, -1, 325, 105, 129},     {2, -1, 400, 180, 174},    {-2, 0, 475, -75, 285},   {-1, 0, 550, 0, 330},
};

// `depth` (w x h metres, row-major; 0, negative or non-finite = unknown), coded so that every known
// pixel decodes to d' with |1/d - 1/d'| <= step / 2, except, as in the other layouts, depth
// farther than 2 / step metres (within one step: codes start at step / substeps) and nearer than
// substeps / (2^32 step) metres (clamped to the nearest code). step > 0, substeps in
// [kNearLosslessMinSubsteps, kNearLosslessMaxSubsteps].
// *lattice_blocks (when not null): how many blocks took the lattice mode.
std::string EncodeNearLosslessInverse(const float* depth, int w, int h, double step, int substeps,
                                      int* lattice_blocks = nullptr);

// Decodes what EncodeNearLosslessInverse wrote for the same w, h, step and substeps into out
// (w * h); DataLoss on a corrupt or truncated stream.
Status DecodeNearLosslessInverse(std::string_view coded, int w, int h, double step, int substeps, float* out);

}  // namespace spheremap::mapstore
