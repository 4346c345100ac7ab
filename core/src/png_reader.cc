#include "png_reader.h"

#include <libdeflate.h>

#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>

namespace spheremap::png {
namespace {

constexpr uint8_t kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
// Decoded images larger than this are refused (a forged header must not allocate gigabytes).
constexpr size_t kMaxRawBytes = size_t(1) << 30;

uint32_t BigEndian32(const uint8_t* p) {
  return (uint32_t(p[0]) << 24) | (uint32_t(p[1]) << 16) | (uint32_t(p[2]) << 8) | uint32_t(p[3]);
}

struct DecompressorDeleter {
  void operator()(libdeflate_decompressor* d) const { libdeflate_free_decompressor(d); }
};

libdeflate_decompressor* ThreadDecompressor() {
  thread_local std::unique_ptr<libdeflate_decompressor, DecompressorDeleter> d(libdeflate_alloc_decompressor());
  return d.get();
}

inline uint8_t Paeth(int a, int b, int c) {
  const int p = a + b - c;
  const int pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
  return uint8_t((pa <= pb && pa <= pc) ? a : (pb <= pc ? b : c));
}

// Unfilters one row from `in` to `out` (out <= in: the rows are compacted in place, each byte is
// read before anything at or after it is written); `prev` is the previous unfiltered row (zeros
// for the first). kBpp = bytes per complete pixel.
template <int kBpp>
void UnfilterRow(uint8_t filter, const uint8_t* in, const uint8_t* prev, uint8_t* out, size_t n) {
  switch (filter) {
    case 0:
      std::memmove(out, in, n);
      break;
    case 1:
      for (size_t i = 0; i < kBpp && i < n; ++i) out[i] = in[i];
      for (size_t i = kBpp; i < n; ++i) out[i] = uint8_t(in[i] + out[i - kBpp]);
      break;
    case 2:
      for (size_t i = 0; i < n; ++i) out[i] = uint8_t(in[i] + prev[i]);
      break;
    case 3:
      for (size_t i = 0; i < kBpp && i < n; ++i) out[i] = uint8_t(in[i] + (prev[i] >> 1));
      for (size_t i = kBpp; i < n; ++i) out[i] = uint8_t(in[i] + ((out[i - kBpp] + prev[i]) >> 1));
      break;
    default:  // 4, Paeth (checked by the caller)
      for (size_t i = 0; i < kBpp && i < n; ++i) out[i] = uint8_t(in[i] + prev[i]);
      for (size_t i = kBpp; i < n; ++i) out[i] = uint8_t(in[i] + Paeth(out[i - kBpp], prev[i], prev[i - kBpp]));
      break;
  }
}

template <int kBpp>
Status UnfilterAll(uint8_t* buf, int height, size_t row_bytes) {
  const std::vector<uint8_t> zeros(row_bytes, 0);
  for (int y = 0; y < height; ++y) {
    const uint8_t* in = buf + size_t(y) * (row_bytes + 1);
    const uint8_t filter = in[0];
    if (filter > 4) {
      return absl::DataLossError("corrupt PNG: row " + std::to_string(y) + " has filter type " + std::to_string(filter));
    }
    uint8_t* out = buf + size_t(y) * row_bytes;
    const uint8_t* prev = y == 0 ? zeros.data() : out - row_bytes;
    UnfilterRow<kBpp>(filter, in + 1, prev, out, row_bytes);
  }
  return absl::OkStatus();
}

}  // namespace

bool IsPng(std::string_view bytes) {
  return bytes.size() >= sizeof(kSignature) && std::memcmp(bytes.data(), kSignature, sizeof(kSignature)) == 0;
}

Result<std::optional<Decoded>> Decode(std::string_view bytes) {
  if (!IsPng(bytes)) return absl::InvalidArgumentError("not a PNG (no PNG signature)");
  const uint8_t* p = reinterpret_cast<const uint8_t*>(bytes.data()) + sizeof(kSignature);
  const uint8_t* const end = reinterpret_cast<const uint8_t*>(bytes.data()) + bytes.size();
  Decoded d;
  std::vector<uint8_t> z;  // the IDAT chunks' data, concatenated
  bool have_header = false, ended = false, supported = true;
  while (!ended) {
    if (end - p < 12) return absl::DataLossError("truncated PNG: a chunk is cut short");
    const uint32_t length = BigEndian32(p);
    if (length > uint32_t(INT32_MAX) || uint64_t(end - p) - 12 < length) {
      return absl::DataLossError("truncated PNG: a chunk is longer than the file");
    }
    const uint8_t* type = p + 4;
    const uint8_t* data = p + 8;
    const bool critical = !(type[0] & 0x20);
    const bool ihdr = std::memcmp(type, "IHDR", 4) == 0, idat = std::memcmp(type, "IDAT", 4) == 0;
    if (ihdr || idat) {
      const uint32_t crc = libdeflate_crc32(0, type, size_t(length) + 4);
      if (crc != BigEndian32(data + length)) {
        return absl::DataLossError(std::string("corrupt PNG: CRC mismatch in an ") + (ihdr ? "IHDR" : "IDAT") + " chunk");
      }
    }
    if (ihdr) {
      if (have_header || length != 13) return absl::DataLossError("corrupt PNG: a second or malformed IHDR chunk");
      const uint32_t w = BigEndian32(data), h = BigEndian32(data + 4);
      const uint8_t depth = data[8], colour = data[9], compression = data[10], filter = data[11], interlace = data[12];
      if (w == 0 || h == 0 || w > uint32_t(INT32_MAX) || h > uint32_t(INT32_MAX) || compression != 0 || filter != 0 ||
          interlace > 1) {
        return absl::DataLossError("corrupt PNG: invalid IHDR fields");
      }
      d.width = int(w);
      d.height = int(h);
      d.bit_depth = depth;
      d.channels = colour == 0 ? 1 : colour == 2 ? 3 : 0;
      supported = (depth == 8 || depth == 16) && d.channels != 0 && interlace == 0;
      have_header = true;
    } else if (!have_header) {
      return absl::DataLossError("corrupt PNG: the first chunk is not IHDR");
    } else if (idat) {
      z.insert(z.end(), data, data + length);
    } else if (std::memcmp(type, "IEND", 4) == 0) {
      ended = true;
    } else if (critical && std::memcmp(type, "PLTE", 4) != 0) {
      return absl::DataLossError("corrupt PNG: unknown critical chunk");
    }
    p = data + length + 4;
  }
  if (!supported) return std::optional<Decoded>();
  if (z.empty()) return absl::DataLossError("corrupt PNG: no image data (IDAT)");
  const size_t row_bytes = d.row_bytes();
  if (row_bytes > kMaxRawBytes || (row_bytes + 1) > kMaxRawBytes / size_t(d.height)) {
    return absl::InvalidArgumentError("PNG of " + std::to_string(d.width) + "x" + std::to_string(d.height) +
                                      " is too large to decode");
  }
  const size_t raw_bytes = (row_bytes + 1) * size_t(d.height);
  d.pixels.resize(raw_bytes);
  size_t got = 0;
  const libdeflate_result r =
      libdeflate_zlib_decompress(ThreadDecompressor(), z.data(), z.size(), d.pixels.data(), raw_bytes, &got);
  if (r == LIBDEFLATE_INSUFFICIENT_SPACE) return absl::DataLossError("corrupt PNG: more image data than IHDR says");
  if (r != LIBDEFLATE_SUCCESS) return absl::DataLossError("corrupt PNG: the image data does not inflate");
  if (got != raw_bytes) return absl::DataLossError("truncated PNG: less image data than IHDR says");
  const int bpp = d.channels * (d.bit_depth / 8);
  Status s = bpp == 1   ? UnfilterAll<1>(d.pixels.data(), d.height, row_bytes)
             : bpp == 2 ? UnfilterAll<2>(d.pixels.data(), d.height, row_bytes)
             : bpp == 3 ? UnfilterAll<3>(d.pixels.data(), d.height, row_bytes)
                        : UnfilterAll<6>(d.pixels.data(), d.height, row_bytes);
  if (!s.ok()) return s;
  return std::optional<Decoded>(std::move(d));
}

}  // namespace spheremap::png
