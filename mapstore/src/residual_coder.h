#pragma once
// Context coding of a depth image's prediction residuals with the adaptive binary range coder:
// each residual is coded as "zero?", sign, "one?", "two?", then an Exp-Golomb tail, every decision
// with a probability chosen by the residuals already coded beside it (left, above, above-left),
// so that the structure zstd's byte matching does not see is used: a sensor's one-step noise
// flips come in +1/-1 pairs along a row and next to other flips. Slower to decode than the zstd
// layouts (~2 decisions per pixel), so the codec uses it where size matters most (noise-matched
// depth). Measured in docs/PERFORMANCE.md.

#include <cstdint>
#include <memory>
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

// The same binarisation and contexts a pixel at a time, for a coder whose residuals depend on the
// pixels already reconstructed (the near-lossless depth layout, depth_near_lossless.h), plus a
// "known" flag before each pixel (context: the flags of its left and upper neighbours); an unknown
// pixel has no residual (0 in the neighbours' contexts). Pixels in row-major order, x = 0 first.
struct PixelCoderState;
// Side information (a mode map) goes first through CodeSide, a bit with one of kSideContexts
// adaptive models.
constexpr int kSideContexts = 8;
class PixelResidualEncoder {
 public:
  explicit PixelResidualEncoder(int w);
  ~PixelResidualEncoder();
  void CodeSide(int context, int bit);
  void Code(int x, bool known, int32_t r);
  // The information coded so far, in bits (from the models' probabilities; for the encoder's
  // choices).
  double bits() const;
  std::string Finish();

 private:
  std::unique_ptr<PixelCoderState> s_;
};
class PixelResidualDecoder {
 public:
  PixelResidualDecoder(std::string_view coded, int w);
  ~PixelResidualDecoder();
  int CodeSide(int context);
  // The pixel's flag, and its residual in *r when known; false once the stream is found corrupt.
  bool Code(int x, bool* known, int32_t* r);
  // False when the decoder read past the end of its input.
  bool ok() const;

 private:
  std::unique_ptr<PixelCoderState> s_;
};


}  // namespace spheremap::mapstore
