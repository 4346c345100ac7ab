// Intensity / RGB codecs: PNG, WebP (lossless and lossy) and JPEG through OpenCV, and our own
// filtered zstd (reversible colour transform G, R-G, B-G; MED prediction per plane; zstd).

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <memory>

#include "bytes.h"
#include "core/image_header.h"
#include "mapstore/codec.h"
#include "predict.h"
#include "zstd_util.h"

namespace spheremap::mapstore {
namespace {

Result<std::string> EncodeWithOpenCv(const ImageU8& img, Codec codec, int quality) {
  try {
    cv::Mat m(img.height, img.width, img.channels == 3 ? CV_8UC3 : CV_8UC1,
              const_cast<uint8_t*>(img.data.data()));
    cv::Mat bgr;
    if (img.channels == 3) cv::cvtColor(m, bgr, cv::COLOR_RGB2BGR); else bgr = m;
    std::vector<int> params;
    const char* ext = ".png";
    switch (codec) {
      case Codec::kImagePng: params = {cv::IMWRITE_PNG_COMPRESSION, 6}; break;
      case Codec::kImageWebpLossless: ext = ".webp"; params = {cv::IMWRITE_WEBP_QUALITY, 101}; break;
      case Codec::kImageWebp: ext = ".webp"; params = {cv::IMWRITE_WEBP_QUALITY, quality}; break;
      case Codec::kImageJpeg: ext = ".jpg"; params = {cv::IMWRITE_JPEG_QUALITY, quality}; break;
      default: return absl::InvalidArgumentError("not an OpenCV codec");
    }
    std::vector<uint8_t> buf;
    if (!cv::imencode(ext, bgr, buf, params)) {
      return absl::InternalError(std::string("OpenCV could not encode ") + CodecName(codec));
    }
    return std::string(buf.begin(), buf.end());
  } catch (const cv::Exception& e) {
    return absl::InternalError(std::string("OpenCV encode: ") + e.what());
  }
}

Status DecodeWithOpenCv(std::string_view payload, ImageU8* img) {
  // The payload's own header must claim the blob header's size before OpenCV allocates for it.
  auto claimed = PeekImageSize(payload);
  if (!claimed.ok()) return absl::DataLossError("image payload: " + std::string(claimed.status().message()));
  if (claimed->width != img->width || claimed->height != img->height) {
    return absl::DataLossError("image payload has another size than its header");
  }
  try {
    cv::Mat buf(1, static_cast<int>(payload.size()), CV_8UC1, const_cast<char*>(payload.data()));
    cv::Mat m = cv::imdecode(buf, img->channels == 3 ? cv::IMREAD_COLOR : cv::IMREAD_GRAYSCALE);
    if (m.empty()) return absl::DataLossError("image payload does not decode");
    if (m.cols != img->width || m.rows != img->height) {
      return absl::DataLossError("image payload has another size than its header");
    }
    if (img->channels == 3) cv::cvtColor(m, m, cv::COLOR_BGR2RGB);
    cv::Mat dst(img->height, img->width, img->channels == 3 ? CV_8UC3 : CV_8UC1, img->data.data());
    m.copyTo(dst);
    return absl::OkStatus();
  } catch (const cv::Exception& e) {
    return absl::DataLossError(std::string("OpenCV decode: ") + e.what());
  }
}

inline int Med8(int a, int b, int c) {
  const int mx = a > b ? a : b, mn = a > b ? b : a;
  return c >= mx ? mn : (c <= mn ? mx : a + b - c);
}

// Plane k of the reversible colour transform: G, R - G, B - G (mod 256); grey is its own plane.
inline uint8_t PlaneValue(const uint8_t* p, int c, int k) {
  if (c == 1) return p[0];
  return k == 0 ? p[1] : static_cast<uint8_t>(p[k == 1 ? 0 : 2] - p[1]);
}

// Planar residuals of the colour transform and MED prediction (mod 256), plane after plane.
std::string FilterPlanes(const ImageU8& img) {
  const int w = img.width, h = img.height, c = img.channels;
  const size_t n = img.pixels();
  std::string out(n * c, '\0');
  std::vector<uint8_t> up(w), cur(w);
  for (int k = 0; k < c; ++k) {
    auto* dst = reinterpret_cast<uint8_t*>(out.data()) + size_t(k) * n;
    for (int y = 0; y < h; ++y) {
      const uint8_t* src = &img.data[size_t(y) * w * c];
      for (int x = 0; x < w; ++x) cur[x] = PlaneValue(src + size_t(x) * c, c, k);
      uint8_t* d = dst + size_t(y) * w;
      d[0] = static_cast<uint8_t>(cur[0] - (y == 0 ? 0 : up[0]));
      if (y == 0) {
        for (int x = 1; x < w; ++x) d[x] = static_cast<uint8_t>(cur[x] - cur[x - 1]);
      } else {
        for (int x = 1; x < w; ++x) d[x] = static_cast<uint8_t>(cur[x] - Med8(cur[x - 1], up[x], up[x - 1]));
      }
      std::swap(up, cur);
    }
  }
  return out;
}

// Inverse of FilterPlanes, writing the interleaved image.
void UnfilterPlanes(const uint8_t* res, ImageU8* img) {
  const int w = img->width, h = img->height, c = img->channels;
  const size_t n = img->pixels();
  std::vector<uint8_t> planes(n * c);
  for (int k = 0; k < c; ++k) {
    const uint8_t* src = res + size_t(k) * n;
    uint8_t* pl = planes.data() + size_t(k) * n;
    for (int y = 0; y < h; ++y) {
      const uint8_t* r = src + size_t(y) * w;
      uint8_t* cur = pl + size_t(y) * w;
      const uint8_t* up = cur - w;
      if (y == 0) {
        int v = r[0];
        cur[0] = static_cast<uint8_t>(v);
        for (int x = 1; x < w; ++x) cur[x] = static_cast<uint8_t>(v = (v + r[x]) & 0xff);
      } else {
        int left = static_cast<uint8_t>(r[0] + up[0]);
        cur[0] = static_cast<uint8_t>(left);
        for (int x = 1; x < w; ++x) {
          left = (r[x] + Med8(left, up[x], up[x - 1])) & 0xff;
          cur[x] = static_cast<uint8_t>(left);
        }
      }
    }
  }
  uint8_t* out = img->data.data();
  if (c == 1) {
    std::copy(planes.begin(), planes.end(), out);
    return;
  }
  const uint8_t *g = planes.data(), *rg = g + n, *bg = g + 2 * n;
  for (size_t i = 0; i < n; ++i) {
    out[3 * i] = static_cast<uint8_t>(rg[i] + g[i]);
    out[3 * i + 1] = g[i];
    out[3 * i + 2] = static_cast<uint8_t>(bg[i] + g[i]);
  }
}

}  // namespace

Result<std::string> EncodeImage(const ImageU8& img, const ImageCodecOptions& options) {
  if ((img.channels != 1 && img.channels != 3) || img.width <= 0 || img.height <= 0 ||
      img.data.size() != img.pixels() * img.channels) {
    return absl::InvalidArgumentError("EncodeImage: need a non-empty 1- or 3-channel image");
  }
  if ((options.codec == Codec::kImageJpeg || options.codec == Codec::kImageWebp) &&
      (options.quality < 1 || options.quality > 100)) {
    return absl::InvalidArgumentError("EncodeImage: quality must be in 1..100");
  }
  std::string payload;
  if (options.codec == Codec::kImageZstdFiltered) {
    SM_RETURN_IF_ERROR(ZstdCompress(FilterPlanes(img), options.zstd_level, &payload));
  } else if (options.codec == Codec::kImagePng || options.codec == Codec::kImageWebpLossless ||
             options.codec == Codec::kImageJpeg || options.codec == Codec::kImageWebp) {
    SM_ASSIGN_OR_RETURN(payload, EncodeWithOpenCv(img, options.codec, options.quality));
  } else {
    return absl::InvalidArgumentError(std::string("EncodeImage: codec ") + CodecName(options.codec) +
                                      " is not an image codec");
  }
  BlobHeader header;
  header.codec = options.codec;
  header.channel = img.channels == 3 ? Channel::kRgb : Channel::kIntensity;
  header.elements = static_cast<uint8_t>(img.channels);
  header.width = img.width;
  header.height = img.height;
  header.raw_size = img.data.size();
  header.param = (options.codec == Codec::kImageJpeg || options.codec == Codec::kImageWebp) ? options.quality : 0;
  return AssembleBlob(header, payload);
}

Result<ImageU8> DecodeImage(std::string_view blob) {
  BlobHeader h;
  std::string_view payload;
  SM_RETURN_IF_ERROR(ParseBlob(blob, &h, &payload));
  if (h.channel != Channel::kRgb && h.channel != Channel::kIntensity) {
    return absl::InvalidArgumentError(std::string("DecodeImage: blob holds channel ") + ChannelName(h.channel));
  }
  const int c = h.channel == Channel::kRgb ? 3 : 1;
  if (h.elements != c || h.width == 0 || h.height == 0 || h.raw_size != uint64_t(h.width) * h.height * c) {
    return absl::DataLossError("DecodeImage: inconsistent header");
  }
  ImageU8 img(h.width, h.height, c);
  switch (h.codec) {
    case Codec::kImageZstdFiltered: {
      std::unique_ptr<uint8_t[]> res(new uint8_t[img.data.size()]);
      SM_RETURN_IF_ERROR(ZstdDecompressInto(payload, reinterpret_cast<char*>(res.get()), img.data.size()));
      UnfilterPlanes(res.get(), &img);
      break;
    }
    case Codec::kImagePng: case Codec::kImageWebpLossless: case Codec::kImageJpeg: case Codec::kImageWebp:
      SM_RETURN_IF_ERROR(DecodeWithOpenCv(payload, &img));
      break;
    default:
      return absl::UnimplementedError(std::string("DecodeImage: codec ") + CodecName(h.codec));
  }
  return img;
}

}  // namespace spheremap::mapstore
