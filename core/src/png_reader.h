#pragma once
// A PNG reader for the layouts that runs are made of (8- and 16-bit grey and RGB, not interlaced),
// with the zlib stream inflated by libdeflate: on the demo's 640x480 query frames 1.8 ms against
// 7.0 ms for OpenCV's imread (libpng over zlib), which was a quarter of the localiser's CPU when it
// replays a run. Other PNGs (palette, alpha, under 8 bits, interlaced) are left to OpenCV.
//
// Checks what libpng checks for these files: the signature, IHDR's fields, every IHDR and IDAT
// chunk's CRC, the zlib stream's Adler-32 and its exact length, filter types 0-4. A file that fails
// gives an error, never pixels.

#include <cstdint>
#include <optional>
#include <string_view>
#include <vector>

#include "core/status.h"

namespace spheremap::png {

struct Decoded {
  int width = 0;
  int height = 0;
  int channels = 0;   // 1 (grey) or 3 (RGB)
  int bit_depth = 0;  // 8 or 16
  // Rows packed without padding, samples as in the file (16-bit ones big-endian). The buffer may
  // be longer than height * row_bytes(); the rest is scratch.
  std::vector<uint8_t> pixels;
  size_t row_bytes() const { return size_t(width) * size_t(channels) * size_t(bit_depth / 8); }
};

// True when `bytes` start with the PNG signature.
bool IsPng(std::string_view bytes);

// nullopt: a valid-looking PNG of a layout this reader leaves to others (see above). An error: not
// a PNG, or a corrupt or truncated one.
Result<std::optional<Decoded>> Decode(std::string_view bytes);

}  // namespace spheremap::png
