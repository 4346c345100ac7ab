// Depth codecs: quantise (1 mm range, or inverse depth at a stated step), predict each pixel
// from its neighbours, zig-zag the residuals, split them into byte planes and zstd them.

#include <cmath>
#include <limits>

#include "bytes.h"
#include "mapstore/codec.h"
#include "predict.h"
#include "zstd_util.h"

namespace spheremap::mapstore {
namespace {

int BytesFor(uint32_t max_value) {
  if (max_value < (1u << 8)) return 1;
  if (max_value < (1u << 16)) return 2;
  if (max_value < (1u << 24)) return 3;
  return 4;
}

uint32_t QuantiseMm(float d) {
  if (!(d > 0.f) || !std::isfinite(d)) return 0;
  const double q = std::round(double(d) * 1000.0);
  return q >= 4294967295.0 ? 4294967295u : static_cast<uint32_t>(q);
}

uint32_t QuantiseInverse(float d, double step) {
  if (!(d > 0.f) || !std::isfinite(d)) return 0;
  const double q = std::round(1.0 / (double(d) * step));
  if (q < 1.0) return 1;  // farther than 1/step metres: clamped to the farthest code
  return q >= 4294967295.0 ? 4294967295u : static_cast<uint32_t>(q);
}

}  // namespace

Result<std::string> EncodeDepth(const ImageF& depth, const DepthCodecOptions& options) {
  if (depth.channels != 1 || depth.width <= 0 || depth.height <= 0 ||
      depth.data.size() != depth.pixels()) {
    return absl::InvalidArgumentError("EncodeDepth: need a non-empty single-channel image");
  }
  const bool inverse = options.codec == Codec::kDepthInverse;
  if (!inverse && options.codec != Codec::kDepthLosslessMm) {
    return absl::InvalidArgumentError(std::string("EncodeDepth: codec ") + CodecName(options.codec) +
                                      " is not a depth codec");
  }
  if (inverse && !(options.inverse_step > 0 && std::isfinite(options.inverse_step))) {
    return absl::InvalidArgumentError("EncodeDepth: inverse_step must be positive");
  }
  const int w = depth.width, h = depth.height;
  const size_t n = depth.pixels();
  std::vector<uint32_t> q(n);
  for (size_t i = 0; i < n; ++i) {
    q[i] = inverse ? QuantiseInverse(depth.data[i], options.inverse_step) : QuantiseMm(depth.data[i]);
  }
  const bool med = options.predictor == Predictor::kMed;
  std::vector<uint32_t> res(n);
  uint32_t max_res = 0;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const size_t i = size_t(y) * w + x;
      const int64_t pred = Predict<uint32_t, int64_t>(q.data(), w, x, y, med);
      const uint32_t r = ZigZag(static_cast<int32_t>(static_cast<uint32_t>(int64_t(q[i]) - pred)));
      res[i] = r;
      max_res = std::max(max_res, r);
    }
  }
  const int bytes_per = BytesFor(max_res);
  std::string packed;
  SM_RETURN_IF_ERROR(CompressU32(res, bytes_per, options.zstd_level, &packed));
  std::string payload;
  PutU8(&payload, static_cast<uint8_t>(options.predictor));
  PutU8(&payload, static_cast<uint8_t>(bytes_per));
  payload += packed;
  BlobHeader header;
  header.codec = options.codec;
  header.channel = Channel::kDepth;
  header.elements = 1;
  header.width = w;
  header.height = h;
  header.raw_size = n * sizeof(float);
  header.param = inverse ? options.inverse_step : 0.001;
  return AssembleBlob(header, payload);
}

Result<ImageF> DecodeDepth(std::string_view blob) {
  BlobHeader h;
  std::string_view payload;
  SM_RETURN_IF_ERROR(ParseBlob(blob, &h, &payload));
  if (h.channel != Channel::kDepth) {
    return absl::InvalidArgumentError(std::string("DecodeDepth: blob holds channel ") +
                                      ChannelName(h.channel));
  }
  if (h.codec != Codec::kDepthLosslessMm && h.codec != Codec::kDepthInverse) {
    return absl::UnimplementedError(std::string("DecodeDepth: codec ") + CodecName(h.codec));
  }
  const size_t n = size_t(h.width) * h.height;
  if (h.width == 0 || h.height == 0 || h.raw_size != n * sizeof(float) || payload.size() < 2) {
    return absl::DataLossError("DecodeDepth: inconsistent header");
  }
  const auto predictor = static_cast<uint8_t>(payload[0]);
  const int bytes_per = static_cast<uint8_t>(payload[1]);
  if (predictor > 1 || bytes_per < 1 || bytes_per > 4) return absl::DataLossError("DecodeDepth: bad payload");
  const bool inverse = h.codec == Codec::kDepthInverse;
  if (inverse && !(h.param > 0)) return absl::DataLossError("DecodeDepth: bad inverse step");
  std::vector<uint32_t> q;
  SM_RETURN_IF_ERROR(DecompressU32(payload.substr(2), n, bytes_per, &q));
  const int w = h.width, hh = h.height;
  const bool med = predictor == 1;
  for (int y = 0; y < hh; ++y) {
    for (int x = 0; x < w; ++x) {
      const size_t i = size_t(y) * w + x;
      const int64_t pred = Predict<uint32_t, int64_t>(q.data(), w, x, y, med);
      q[i] = static_cast<uint32_t>(pred + UnZigZag(q[i]));
    }
  }
  ImageF out(w, hh, 1);
  if (inverse) {
    const double step = h.param;
    for (size_t i = 0; i < n; ++i) out.data[i] = q[i] == 0 ? 0.f : static_cast<float>(1.0 / (q[i] * step));
  } else {
    for (size_t i = 0; i < n; ++i) out.data[i] = static_cast<float>(q[i] * 0.001);
  }
  return out;
}

double DepthErrorBound(const BlobHeader& header, double d) {
  if (header.codec == Codec::kDepthInverse) {
    // |1/d - 1/d'| <= s/2  =>  d' in [d / (1 + d s/2), d / (1 - d s/2)].
    const double s = header.param, a = d * s / 2.0;
    if (a >= 1.0) return std::numeric_limits<double>::infinity();
    return d / (1.0 - a) - d;
  }
  return 0.0005;  // mm rounding of the input
}

Result<BlobHeader> InspectBlob(std::string_view blob) {
  BlobHeader h;
  std::string_view payload;
  SM_RETURN_IF_ERROR(ParseBlob(blob, &h, &payload));
  return h;
}

}  // namespace spheremap::mapstore
