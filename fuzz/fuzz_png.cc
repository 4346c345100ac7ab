// Any bytes as an image file or a network request's image: the libdeflate PNG reader of runs and
// the header reader every decode starts with (core/image_header.h).
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "core/image_header.h"
#include "png_reader.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  (void)spheremap::PeekImageSize(bytes);
  // The reader decodes what the header claims: bound it as DecodeRgb's callers do.
  auto claimed = spheremap::CheckImageSize(bytes, 4096, 4096 * 4096);
  if (claimed.ok() && claimed->format == spheremap::EncodedImageSize::Format::kPng) {
    (void)spheremap::png::Decode(bytes);
  }
  return 0;
}
