// Depth codecs: quantise (1 mm range, or inverse depth at a stated step), predict each pixel from
// its neighbours, zig-zag the residuals and store them as 16-bit values split into a low and a
// high byte plane (residuals that do not fit, at depth edges, go to an exception list), then zstd.
//
// Payload: u8 predictor, u8 layout (1 = u16 planes + exceptions), u32 exception count,
//          zstd(low plane[n] | high plane[n] | exceptions[count] as u32 LE).
// The decoder is one pass over the planes, writing floats directly (measured in PERFORMANCE.md).

#include <cmath>
#include <limits>
#include <memory>

#include "bytes.h"
#include "mapstore/codec.h"
#include "predict.h"
#include "zstd_util.h"

namespace spheremap::mapstore {
namespace {

constexpr uint8_t kLayoutU16Exceptions = 1;  // residuals as 16 bits in two byte planes
constexpr uint8_t kLayoutU8Exceptions = 2;   // residuals as 8 bits in one byte plane
constexpr uint32_t kEscape = 0xFFFF;
constexpr uint32_t kEscape8 = 0xFF;
// The one-plane layout is used when at most this fraction of residuals needs an exception
// (smooth depth): it halves what zstd has to produce and the decoder has to read.
constexpr double kU8MaxExceptionFraction = 0.03;

inline uint32_t QuantiseMm(float d) {
  if (!(d > 0.f) || !std::isfinite(d)) return 0;
  const double q = std::round(double(d) * 1000.0);
  return q >= 4294967295.0 ? 4294967295u : static_cast<uint32_t>(q);
}

inline uint32_t QuantiseInverse(float d, double step) {
  if (!(d > 0.f) || !std::isfinite(d)) return 0;
  const double q = std::round(1.0 / (double(d) * step));
  if (q < 1.0) return 1;  // farther than 1/step metres: clamped to the farthest code
  return q >= 4294967295.0 ? 4294967295u : static_cast<uint32_t>(q);
}

// MED on quantised values, in 64-bit to avoid overflow.
inline uint32_t Med(uint32_t a, uint32_t b, uint32_t c) {
  return static_cast<uint32_t>(MedPredict<int64_t>(a, b, c));
}

}  // namespace

Result<std::string> EncodeDepth(const ImageF& depth, const DepthCodecOptions& options) {
  if (options.predictor == Predictor::kAuto) {
    DepthCodecOptions left = options, planar = options;
    left.predictor = Predictor::kLeft;
    planar.predictor = Predictor::kPlanar;
    SM_ASSIGN_OR_RETURN(std::string a, EncodeDepth(depth, left));
    SM_ASSIGN_OR_RETURN(std::string b, EncodeDepth(depth, planar));
    return a.size() <= b.size() ? a : b;
  }
  if (depth.channels != 1 || depth.width <= 0 || depth.height <= 0 || depth.data.size() != depth.pixels()) {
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
  const Predictor predictor = options.predictor;
  std::vector<uint32_t> res(n);
  size_t beyond8 = 0;
  std::vector<uint32_t> prev_row(w, 0), row(w, 0);
  for (int y = 0; y < h; ++y) {
    const float* src = &depth.data[size_t(y) * w];
    for (int x = 0; x < w; ++x) row[x] = inverse ? QuantiseInverse(src[x], options.inverse_step) : QuantiseMm(src[x]);
    for (int x = 0; x < w; ++x) {
      uint32_t pred;
      if (x == 0) pred = y == 0 ? 0 : prev_row[0];
      else if (predictor == Predictor::kLeft || y == 0) pred = row[x - 1];
      else if (predictor == Predictor::kMed) pred = Med(row[x - 1], prev_row[x], prev_row[x - 1]);
      else pred = row[x - 1] + prev_row[x] - prev_row[x - 1];
      const uint32_t r = ZigZag(static_cast<int32_t>(row[x] - pred));
      res[size_t(y) * w + x] = r;
      beyond8 += r >= kEscape8;
    }
    std::swap(row, prev_row);
  }
  const uint8_t layout = beyond8 <= kU8MaxExceptionFraction * n ? kLayoutU8Exceptions : kLayoutU16Exceptions;
  const uint32_t escape = layout == kLayoutU8Exceptions ? kEscape8 : kEscape;
  const int planes = layout == kLayoutU8Exceptions ? 1 : 2;
  std::string raw(planes * n, '\0');
  std::vector<uint32_t> exceptions;
  for (size_t i = 0; i < n; ++i) {
    uint32_t r = res[i];
    if (r >= escape) {
      exceptions.push_back(r);
      r = escape;
    }
    raw[i] = static_cast<char>(r & 0xff);
    if (planes == 2) raw[n + i] = static_cast<char>(r >> 8);
  }
  for (uint32_t e : exceptions) PutU32(&raw, e);
  std::string packed;
  const int level = options.zstd_level != 0 ? options.zstd_level : (n <= 400000 ? 19 : 9);
  SM_RETURN_IF_ERROR(ZstdCompress(raw, level, &packed));
  std::string payload;
  PutU8(&payload, static_cast<uint8_t>(options.predictor));
  PutU8(&payload, layout);
  PutU32(&payload, static_cast<uint32_t>(exceptions.size()));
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

namespace {

// The decoder's inner loop over residual planes, exceptions and predictors.
struct RowDecoder {
  const uint8_t* lo;
  const uint8_t* hi;
  const uint8_t* exc;
  uint32_t n_exc;
  uint32_t escape;
  int w, h;
  float scale, inv_step;
  float* out;
  uint32_t next_exc = 0;
  std::vector<uint32_t> rows;  // two rows of quantised values

  template <int Planes, int Predictor, bool Inverse>
  bool Run() {
    rows.assign(2 * size_t(w), 0);
    uint32_t* prev = rows.data();
    uint32_t* row = prev + w;
    bool ok = true;
    for (int y = 0; y < h; ++y) {
      const size_t base = size_t(y) * w;
      const uint8_t* l = lo + base;
      const uint8_t* hh = hi + base;
      float* dst = out + base;
      uint32_t v = 0;
      for (int x = 0; x < w; ++x) {
        uint32_t res = Planes == 1 ? uint32_t(l[x]) : (uint32_t(l[x]) | (uint32_t(hh[x]) << 8));
        if (__builtin_expect(res == escape, 0)) {
          if (next_exc >= n_exc) {
            ok = false;
            res = 0;
          } else {
            const uint8_t* e = exc + 4 * size_t(next_exc++);
            res = uint32_t(e[0]) | (uint32_t(e[1]) << 8) | (uint32_t(e[2]) << 16) | (uint32_t(e[3]) << 24);
          }
        }
        const uint32_t r = static_cast<uint32_t>(UnZigZag(res));
        if (x == 0) {
          v = (y == 0 ? 0 : prev[0]) + r;
        } else if (Predictor == 0 || y == 0) {
          v += r;
        } else if (Predictor == 1) {
          v = Med(v, prev[x], prev[x - 1]) + r;
        } else {
          v = v + prev[x] - prev[x - 1] + r;
        }
        row[x] = v;
        if (Inverse) {
          dst[x] = v == 0 ? 0.f : inv_step / static_cast<float>(v);
        } else {
          dst[x] = static_cast<float>(v) * scale;
        }
      }
      std::swap(row, prev);
    }
    return ok;
  }
};

}  // namespace

Result<ImageF> DecodeDepth(std::string_view blob) {
  ImageF out;
  SM_RETURN_IF_ERROR(DecodeDepthInto(blob, &out));
  return out;
}

Status DecodeDepthInto(std::string_view blob, ImageF* out_ptr) {
  ImageF& out = *out_ptr;
  BlobHeader h;
  std::string_view payload;
  SM_RETURN_IF_ERROR(ParseBlob(blob, &h, &payload));
  if (h.channel != Channel::kDepth) {
    return absl::InvalidArgumentError(std::string("DecodeDepth: blob holds channel ") + ChannelName(h.channel));
  }
  if (h.codec != Codec::kDepthLosslessMm && h.codec != Codec::kDepthInverse) {
    return absl::UnimplementedError(std::string("DecodeDepth: codec ") + CodecName(h.codec));
  }
  const size_t n = size_t(h.width) * h.height;
  if (h.width == 0 || h.height == 0 || h.raw_size != n * sizeof(float) || payload.size() < 6) {
    return absl::DataLossError("DecodeDepth: inconsistent header");
  }
  ByteReader r(payload);
  const uint8_t predictor = r.U8(), layout = r.U8();
  const uint32_t n_exc = r.U32();
  if (predictor > 2 || (layout != kLayoutU16Exceptions && layout != kLayoutU8Exceptions) || n_exc > n) {
    return absl::DataLossError("DecodeDepth: bad payload");
  }
  const int planes = layout == kLayoutU8Exceptions ? 1 : 2;
  const uint32_t escape = layout == kLayoutU8Exceptions ? kEscape8 : kEscape;
  const bool inverse = h.codec == Codec::kDepthInverse;
  if (inverse && !(h.param > 0)) return absl::DataLossError("DecodeDepth: bad inverse step");
  const size_t raw_size = planes * n + 4 * size_t(n_exc);
  // Scratch kept per thread: a decode thread reuses it instead of faulting in fresh pages.
  thread_local std::vector<uint8_t> scratch;
  if (scratch.size() < raw_size) scratch.resize(raw_size);
  SM_RETURN_IF_ERROR(ZstdDecompressInto(payload.substr(6), reinterpret_cast<char*>(scratch.data()), raw_size));
  const uint8_t* lo = scratch.data();
  const uint8_t* hi = lo + n;  // only read with two planes
  const uint8_t* exc = lo + planes * n;
  const int w = h.width, hh = h.height;
  out.width = w;
  out.height = hh;
  out.channels = 1;
  out.data.resize(n);  // keeps the capacity of a reused image: no fresh pages per frame
  const float scale = 0.001f;
  const float inv_step = static_cast<float>(1.0 / h.param);
  RowDecoder d{lo, hi, exc, n_exc, escape, w, hh, scale, inv_step, out.data.data()};
  bool exceptions_ok;
  // One specialised loop per (planes, predictor, codec): no per-pixel branch on them, and the
  // float conversion fused into the prediction pass.
  if (planes == 1) {
    exceptions_ok = predictor == 0   ? (inverse ? d.Run<1, 0, true>() : d.Run<1, 0, false>())
                    : predictor == 1 ? (inverse ? d.Run<1, 1, true>() : d.Run<1, 1, false>())
                                     : (inverse ? d.Run<1, 2, true>() : d.Run<1, 2, false>());
  } else {
    exceptions_ok = predictor == 0   ? (inverse ? d.Run<2, 0, true>() : d.Run<2, 0, false>())
                    : predictor == 1 ? (inverse ? d.Run<2, 1, true>() : d.Run<2, 1, false>())
                                     : (inverse ? d.Run<2, 2, true>() : d.Run<2, 2, false>());
  }
  const uint32_t next_exc = d.next_exc;
  if (!exceptions_ok) return absl::DataLossError("DecodeDepth: exception list too short (corrupt payload)");
  if (next_exc != n_exc) return absl::DataLossError("DecodeDepth: unused exceptions (corrupt payload)");
  return absl::OkStatus();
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
