#pragma once
// Context coding of a depth image's prediction residuals with the adaptive binary range coder:
// each residual is coded as "zero?", sign, "one?", "two?", then an Exp-Golomb tail, every decision
// with a probability chosen by the residuals already coded beside it (left, above, above-left),
// so that the structure zstd's byte matching does not see is used: a sensor's one-step noise
// flips come in +1/-1 pairs along a row and next to other flips. Slower to decode than the zstd
// layouts (~2 decisions per pixel), so the codec uses it where size matters most (noise-matched
// depth). Measured in docs/PERFORMANCE.md.

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace spheremap::mapstore {

// Codes `res` (w x h, row-major) and then `extra` (values coded without spatial context: the
// palette's deltas).
std::string EncodeResiduals(const int32_t* res, int w, int h, const std::vector<uint32_t>& extra);

// Decodes what EncodeResiduals wrote for the same w, h and extra.size() into res (w * h) and
// extra; false on a corrupt or truncated stream.
bool DecodeResiduals(std::string_view coded, int w, int h, int32_t* res, std::vector<uint32_t>* extra);


}  // namespace spheremap::mapstore
