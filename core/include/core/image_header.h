#pragma once
// The size an encoded image claims, read from its header without decoding it: what a server checks
// against its caps before it lets a decoder allocate (a 389 KB PNG can claim 20000 x 20000).
// PNG (IHDR), JPEG (libjpeg's header reader) and WebP (libwebp's WebPGetInfo); any other format is
// InvalidArgument, so a network request's image is one of these three or nothing.
// Thread-safety: reentrant.

#include <string_view>

#include "core/status.h"

namespace spheremap {

struct EncodedImageSize {
  enum class Format { kPng, kJpeg, kWebp };
  Format format = Format::kPng;
  int width = 0;
  int height = 0;
};

// InvalidArgument for bytes that are none of the three formats or whose header is cut or corrupt.
Result<EncodedImageSize> PeekImageSize(std::string_view bytes);

// PeekImageSize, then InvalidArgument unless both sides are in [1, max_side] and the pixels at most
// max_pixels.
Result<EncodedImageSize> CheckImageSize(std::string_view bytes, int max_side, int64_t max_pixels);

}  // namespace spheremap
