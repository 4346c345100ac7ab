#pragma once
// The on-disk format of one channel blob: a 40-byte versioned header followed by the payload.
//
//   offset size field
//   0      4    magic "SMB1"
//   4      1    format version (kBlobFormatVersion)
//   5      1    codec (Codec, frozen enum below)
//   6      1    channel (spheremap::Channel)
//   7      1    elements per pixel (1 grey/depth, 3 RGB, 0 for lists)
//   8      4    width   (u32, little endian)
//   12     4    height  (u32)
//   16     8    raw size in bytes of the decoded data (u64)
//   24     8    codec parameter (f64): quantisation step of lossy depth, quality of lossy images
//   32     4    payload size (u32)
//   36     4    CRC-32 (zlib polynomial) of bytes [0, 36) and of the payload
//
// A blob is self-describing: a server can send it exactly as stored and a client can verify it.

#include <cstdint>
#include <string>
#include <string_view>

#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::mapstore {

// Codec ids. These values are part of the persistent format: add new ones, never renumber or
// reuse a value.
enum class Codec : uint8_t {
  kRaw = 1,                // payload is the raw data
  kZstd = 2,               // zstd of the raw data
  kDepthLosslessMm = 10,   // range quantised to 1 mm, horizontal delta, byte planes, zstd
  kDepthInverse = 11,      // inverse depth quantised at step `param` (1/m), delta, byte planes, zstd
  kImagePng = 20,          // PNG (OpenCV/libpng)
  kImageWebpLossless = 21, // WebP lossless
  kImageZstdFiltered = 22, // per-row left/up prediction, colour decorrelation, byte planes, zstd
  kImageJpeg = 23,         // lossy JPEG, quality `param`
  kImageWebp = 24,         // lossy WebP, quality `param`
  kSaliencyChunked = 30,   // ordered pixel indices, raster-sorted within chunks, delta + zstd
  kSalientPoints = 31,     // SalientPoints: chunked indices + intensity + inverse depth, zstd
  kSalientPointsGrad = 32, // the same plus the doubled intensity gradient (zigzag byte planes)
  kSalientPointsSectors = 33,  // the same in azimuth sectors, one zstd frame each (cut per sector)
  kDracoPointCloud = 40,   // Draco-compressed point cloud (viewers)
};
const char* CodecName(Codec c);
bool IsKnownCodec(uint8_t value);

constexpr char kBlobMagic[4] = {'S', 'M', 'B', '1'};
constexpr uint8_t kBlobFormatVersion = 1;
constexpr size_t kBlobHeaderSize = 40;

struct BlobHeader {
  uint8_t version = kBlobFormatVersion;
  Codec codec = Codec::kRaw;
  Channel channel = Channel::kIntensity;
  uint8_t elements = 1;
  uint32_t width = 0;
  uint32_t height = 0;
  uint64_t raw_size = 0;
  double param = 0;
  uint32_t payload_size = 0;  // filled by AssembleBlob
  uint32_t checksum = 0;      // filled by AssembleBlob
};

// Hard caps every decoder relies on: ParseBlob refuses (DataLoss) a header over any of them, so no
// decoder allocates more than kMaxBlobRawBytes for one blob whatever the bytes claim. Sides up to
// 32768 and 2^26 pixels (an 8192 x 4096 sphere is 2^25); 256 MiB of decoded data.
constexpr uint32_t kMaxBlobSide = 32768;
constexpr uint64_t kMaxBlobPixels = uint64_t(1) << 26;
constexpr uint64_t kMaxBlobRawBytes = uint64_t(1) << 28;

// Builds header + payload, computing payload_size and checksum.
std::string AssembleBlob(BlobHeader header, std::string_view payload);

// Validates and splits a blob. Errors: DataLoss for a short blob, bad magic, size mismatch,
// checksum mismatch or sizes over the caps above; Unimplemented for a newer format version or an unknown codec.
Status ParseBlob(std::string_view blob, BlobHeader* header, std::string_view* payload);

// CRC-32 (zlib) of `data`, continuing from `crc` (start with 0).
uint32_t Crc32(std::string_view data, uint32_t crc = 0);

}  // namespace spheremap::mapstore
