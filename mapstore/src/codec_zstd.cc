#include <zstd.h>

#include "zstd_util.h"

namespace spheremap::mapstore {
namespace {

// One compression and one decompression context per thread, reused across calls (creating a
// context per call costs its workspace allocation and initialisation every time).
struct Contexts {
  ZSTD_CCtx* c = ZSTD_createCCtx();
  ZSTD_DCtx* d = ZSTD_createDCtx();
  ~Contexts() {
    ZSTD_freeCCtx(c);
    ZSTD_freeDCtx(d);
  }
};
Contexts& ThreadContexts() {
  thread_local Contexts contexts;
  return contexts;
}

}  // namespace

Status ZstdCompress(std::string_view in, int level, std::string* out) {
  out->resize(ZSTD_compressBound(in.size()));
  const size_t n = ZSTD_compressCCtx(ThreadContexts().c, out->data(), out->size(), in.data(), in.size(), level);
  if (ZSTD_isError(n)) return absl::InternalError(std::string("zstd compress: ") + ZSTD_getErrorName(n));
  out->resize(n);
  return absl::OkStatus();
}

Status ZstdDecompress(std::string_view in, size_t expected_size, std::string* out) {
  const unsigned long long frame = ZSTD_getFrameContentSize(in.data(), in.size());
  if (frame == ZSTD_CONTENTSIZE_ERROR) return absl::DataLossError("zstd: not a zstd frame");
  if (frame != ZSTD_CONTENTSIZE_UNKNOWN && frame != expected_size) {
    return absl::DataLossError("zstd: frame holds " + std::to_string(frame) + " bytes, expected " +
                               std::to_string(expected_size));
  }
  out->resize(expected_size);
  const size_t n = ZSTD_decompressDCtx(ThreadContexts().d, out->data(), out->size(), in.data(), in.size());
  if (ZSTD_isError(n)) return absl::DataLossError(std::string("zstd decompress: ") + ZSTD_getErrorName(n));
  if (n != expected_size) return absl::DataLossError("zstd: short decompressed payload");
  return absl::OkStatus();
}

Status ZstdDecompressInto(std::string_view in, char* dst, size_t size) {
  const unsigned long long frame = ZSTD_getFrameContentSize(in.data(), in.size());
  if (frame == ZSTD_CONTENTSIZE_ERROR) return absl::DataLossError("zstd: not a zstd frame");
  if (frame != ZSTD_CONTENTSIZE_UNKNOWN && frame != size) {
    return absl::DataLossError("zstd: frame holds " + std::to_string(frame) + " bytes, expected " + std::to_string(size));
  }
  const size_t n = ZSTD_decompressDCtx(ThreadContexts().d, dst, size, in.data(), in.size());
  if (ZSTD_isError(n)) return absl::DataLossError(std::string("zstd decompress: ") + ZSTD_getErrorName(n));
  if (n != size) return absl::DataLossError("zstd: short decompressed payload");
  return absl::OkStatus();
}

void SplitBytePlanes(const uint32_t* values, size_t n, int bytes_per, std::string* out) {
  out->resize(n * bytes_per);
  char* dst = out->data();
  for (int b = 0; b < bytes_per; ++b) {
    const int shift = 8 * b;
    char* plane = dst + size_t(b) * n;
    for (size_t i = 0; i < n; ++i) plane[i] = static_cast<char>((values[i] >> shift) & 0xff);
  }
}

void JoinBytePlanes(std::string_view planes, size_t n, int bytes_per, uint32_t* values) {
  for (size_t i = 0; i < n; ++i) values[i] = 0;
  for (int b = 0; b < bytes_per; ++b) {
    const int shift = 8 * b;
    const auto* plane = reinterpret_cast<const uint8_t*>(planes.data()) + size_t(b) * n;
    for (size_t i = 0; i < n; ++i) values[i] |= uint32_t(plane[i]) << shift;
  }
}

Status CompressU32(const std::vector<uint32_t>& values, int bytes_per, int level, std::string* out) {
  std::string planes;
  SplitBytePlanes(values.data(), values.size(), bytes_per, &planes);
  return ZstdCompress(planes, level, out);
}

Status DecompressU32(std::string_view in, size_t n, int bytes_per, std::vector<uint32_t>* values) {
  std::string planes;
  SM_RETURN_IF_ERROR(ZstdDecompress(in, n * bytes_per, &planes));
  values->resize(n);
  JoinBytePlanes(planes, n, bytes_per, values->data());
  return absl::OkStatus();
}

}  // namespace spheremap::mapstore
