#include "mapstore/blob.h"

#include <zlib.h>

#include <cstring>

#include "bytes.h"

namespace spheremap::mapstore {

const char* CodecName(Codec c) {
  switch (c) {
    case Codec::kRaw: return "raw";
    case Codec::kZstd: return "zstd";
    case Codec::kDepthLosslessMm: return "depth-lossless-mm";
    case Codec::kDepthInverse: return "depth-inverse";
    case Codec::kImagePng: return "png";
    case Codec::kImageWebpLossless: return "webp-lossless";
    case Codec::kImageZstdFiltered: return "zstd-filtered";
    case Codec::kImageJpeg: return "jpeg";
    case Codec::kImageWebp: return "webp";
    case Codec::kSaliencyChunked: return "saliency-chunked";
    case Codec::kSalientPoints: return "salient-points";
    case Codec::kSalientPointsGrad: return "salient-points-grad";
    case Codec::kSalientPointsSectors: return "salient-points-sectors";
    case Codec::kDracoPointCloud: return "draco";
  }
  return "unknown";
}

bool IsKnownCodec(uint8_t v) {
  switch (static_cast<Codec>(v)) {
    case Codec::kRaw: case Codec::kZstd: case Codec::kDepthLosslessMm: case Codec::kDepthInverse:
    case Codec::kImagePng: case Codec::kImageWebpLossless: case Codec::kImageZstdFiltered:
    case Codec::kImageJpeg: case Codec::kImageWebp: case Codec::kSaliencyChunked:
    case Codec::kSalientPoints: case Codec::kSalientPointsGrad: case Codec::kSalientPointsSectors:
    case Codec::kDracoPointCloud:
      return true;
  }
  return false;
}

uint32_t Crc32(std::string_view data, uint32_t crc) {
  // zlib's crc32 takes uInt lengths; feed large inputs in pieces.
  uLong c = crc;
  const auto* p = reinterpret_cast<const Bytef*>(data.data());
  size_t n = data.size();
  while (n > 0) {
    const uInt step = n > (1u << 30) ? (1u << 30) : static_cast<uInt>(n);
    c = crc32(c, p, step);
    p += step;
    n -= step;
  }
  return static_cast<uint32_t>(c);
}

std::string AssembleBlob(BlobHeader h, std::string_view payload) {
  std::string out;
  out.reserve(kBlobHeaderSize + payload.size());
  out.append(kBlobMagic, 4);
  PutU8(&out, h.version);
  PutU8(&out, static_cast<uint8_t>(h.codec));
  PutU8(&out, static_cast<uint8_t>(h.channel));
  PutU8(&out, h.elements);
  PutU32(&out, h.width);
  PutU32(&out, h.height);
  PutU64(&out, h.raw_size);
  PutF64(&out, h.param);
  PutU32(&out, static_cast<uint32_t>(payload.size()));
  const uint32_t crc = Crc32(payload, Crc32(out));
  PutU32(&out, crc);
  out.append(payload.data(), payload.size());
  return out;
}

Status ParseBlob(std::string_view blob, BlobHeader* h, std::string_view* payload) {
  if (blob.size() < kBlobHeaderSize) {
    return absl::DataLossError("blob truncated: " + std::to_string(blob.size()) +
                               " bytes, the header alone is " + std::to_string(kBlobHeaderSize));
  }
  if (std::memcmp(blob.data(), kBlobMagic, 4) != 0) return absl::DataLossError("blob has a bad magic");
  ByteReader r(blob.substr(4));
  h->version = r.U8();
  const uint8_t codec = r.U8();
  const uint8_t channel = r.U8();
  h->elements = r.U8();
  h->width = r.U32();
  h->height = r.U32();
  h->raw_size = r.U64();
  h->param = r.F64();
  h->payload_size = r.U32();
  h->checksum = r.U32();
  if (h->version > kBlobFormatVersion) {
    return absl::UnimplementedError("blob format version " + std::to_string(h->version) +
                                    " is newer than this build reads (" +
                                    std::to_string(kBlobFormatVersion) + ")");
  }
  if (blob.size() - kBlobHeaderSize != h->payload_size) {
    return absl::DataLossError("blob truncated or padded: header says " +
                               std::to_string(h->payload_size) + " payload bytes, found " +
                               std::to_string(blob.size() - kBlobHeaderSize));
  }
  const std::string_view body = blob.substr(kBlobHeaderSize);
  const uint32_t crc = Crc32(body, Crc32(blob.substr(0, kBlobHeaderSize - 4)));
  if (crc != h->checksum) return absl::DataLossError("blob checksum mismatch (corrupt data)");
  if (!IsKnownCodec(codec)) {
    return absl::UnimplementedError("blob uses unknown codec id " + std::to_string(codec));
  }
  if (h->width > kMaxBlobSide || h->height > kMaxBlobSide || uint64_t(h->width) * h->height > kMaxBlobPixels ||
      h->raw_size > kMaxBlobRawBytes) {
    return absl::DataLossError("blob header claims " + std::to_string(h->width) + " x " + std::to_string(h->height) +
                               " pixels and " + std::to_string(h->raw_size) + " bytes, over the caps (" +
                               std::to_string(kMaxBlobSide) + " a side, " + std::to_string(kMaxBlobPixels) +
                               " pixels, " + std::to_string(kMaxBlobRawBytes) + " bytes)");
  }
  h->codec = static_cast<Codec>(codec);
  h->channel = static_cast<Channel>(channel);
  *payload = body;
  return absl::OkStatus();
}

}  // namespace spheremap::mapstore
