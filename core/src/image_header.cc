#include "core/image_header.h"

#include <csetjmp>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>

#include <jpeglib.h>
#include <webp/decode.h>

namespace spheremap {
namespace {

constexpr unsigned char kPngSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};

uint32_t BigEndian32(const unsigned char* p) {
  return uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | uint32_t(p[3]);
}

Result<EncodedImageSize> PngSize(std::string_view bytes) {
  // Signature, then the IHDR chunk first: length 13, "IHDR", width, height (big endian).
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  if (bytes.size() < 8 + 8 + 8 || BigEndian32(p + 8) != 13 || std::memcmp(p + 12, "IHDR", 4) != 0) {
    return absl::InvalidArgumentError("PNG without an IHDR chunk first");
  }
  const uint32_t w = BigEndian32(p + 16), h = BigEndian32(p + 20);
  if (w == 0 || h == 0 || w > 0x7fffffffu || h > 0x7fffffffu) return absl::InvalidArgumentError("PNG with a bad size");
  return EncodedImageSize{EncodedImageSize::Format::kPng, int(w), int(h)};
}

struct JpegError {
  jpeg_error_mgr mgr;
  std::jmp_buf jump;
};

void JpegErrorExit(j_common_ptr cinfo) {
  auto* err = reinterpret_cast<JpegError*>(cinfo->err);
  std::longjmp(err->jump, 1);
}

void JpegSilent(j_common_ptr, int) {}
void JpegNoOutput(j_common_ptr) {}

Result<EncodedImageSize> JpegSize(std::string_view bytes) {
  // libjpeg reports errors through error_exit, which must not return: jump back out of it. Nothing
  // with a destructor lives between setjmp and the jump.
  jpeg_decompress_struct cinfo;
  JpegError err;
  cinfo.err = jpeg_std_error(&err.mgr);
  err.mgr.error_exit = JpegErrorExit;
  err.mgr.emit_message = JpegSilent;
  err.mgr.output_message = JpegNoOutput;
  if (setjmp(err.jump)) {
    jpeg_destroy_decompress(&cinfo);
    return absl::InvalidArgumentError("JPEG with a corrupt header");
  }
  jpeg_create_decompress(&cinfo);
  jpeg_mem_src(&cinfo, reinterpret_cast<const unsigned char*>(bytes.data()), static_cast<unsigned long>(bytes.size()));
  jpeg_read_header(&cinfo, TRUE);
  const EncodedImageSize out{EncodedImageSize::Format::kJpeg, int(cinfo.image_width), int(cinfo.image_height)};
  jpeg_destroy_decompress(&cinfo);
  if (out.width <= 0 || out.height <= 0) return absl::InvalidArgumentError("JPEG with a bad size");
  return out;
}

Result<EncodedImageSize> WebpSize(std::string_view bytes) {
  int w = 0, h = 0;
  if (!WebPGetInfo(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), &w, &h) || w <= 0 || h <= 0) {
    return absl::InvalidArgumentError("WebP with a corrupt header");
  }
  return EncodedImageSize{EncodedImageSize::Format::kWebp, w, h};
}

}  // namespace

Result<EncodedImageSize> PeekImageSize(std::string_view bytes) {
  if (bytes.size() >= 8 && std::memcmp(bytes.data(), kPngSignature, 8) == 0) return PngSize(bytes);
  if (bytes.size() >= 3 && static_cast<unsigned char>(bytes[0]) == 0xff &&
      static_cast<unsigned char>(bytes[1]) == 0xd8 && static_cast<unsigned char>(bytes[2]) == 0xff) {
    return JpegSize(bytes);
  }
  if (bytes.size() >= 12 && std::memcmp(bytes.data(), "RIFF", 4) == 0 && std::memcmp(bytes.data() + 8, "WEBP", 4) == 0) {
    return WebpSize(bytes);
  }
  return absl::InvalidArgumentError("not a PNG, JPEG or WebP image");
}

Result<EncodedImageSize> CheckImageSize(std::string_view bytes, int max_side, int64_t max_pixels) {
  SM_ASSIGN_OR_RETURN(EncodedImageSize s, PeekImageSize(bytes));
  if (s.width > max_side || s.height > max_side || int64_t(s.width) * s.height > max_pixels) {
    return absl::InvalidArgumentError("image of " + std::to_string(s.width) + "x" + std::to_string(s.height) +
                                      " is over the limit (" + std::to_string(max_side) + " a side, " +
                                      std::to_string(max_pixels) + " pixels)");
  }
  return s;
}

}  // namespace spheremap
