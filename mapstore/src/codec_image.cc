// Intensity / RGB codecs: PNG, WebP (lossless and lossy) and JPEG through OpenCV, and our own
// filtered zstd (reversible colour transform G, R-G, B-G; MED prediction per plane; zstd).

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "bytes.h"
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

// Planar residuals of the reversible colour transform and MED prediction (mod 256).
std::string FilterPlanes(const ImageU8& img) {
  const int w = img.width, h = img.height, c = img.channels;
  const size_t n = img.pixels();
  std::vector<uint8_t> plane(n);
  std::string out(n * c, '\0');
  for (int k = 0; k < c; ++k) {
    for (size_t i = 0; i < n; ++i) {
      const uint8_t* p = &img.data[i * c];
      plane[i] = c == 3 ? (k == 0 ? p[1] : static_cast<uint8_t>(p[k == 1 ? 0 : 2] - p[1])) : p[0];
    }
    char* dst = out.data() + size_t(k) * n;
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        const size_t i = size_t(y) * w + x;
        const int pred = Predict<uint8_t, int>(plane.data(), w, x, y, true);
        dst[i] = static_cast<char>(static_cast<uint8_t>(plane[i] - pred));
      }
    }
  }
  return out;
}

void UnfilterPlanes(std::string_view res, ImageU8* img) {
  const int w = img->width, h = img->height, c = img->channels;
  const size_t n = img->pixels();
  std::vector<uint8_t> plane(n);
  for (int k = 0; k < c; ++k) {
    const auto* src = reinterpret_cast<const uint8_t*>(res.data()) + size_t(k) * n;
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        const size_t i = size_t(y) * w + x;
        const int pred = Predict<uint8_t, int>(plane.data(), w, x, y, true);
        plane[i] = static_cast<uint8_t>(src[i] + pred);
      }
    }
    for (size_t i = 0; i < n; ++i) img->data[i * c + (c == 3 ? (k == 0 ? 1 : (k == 1 ? 0 : 2)) : 0)] = plane[i];
  }
  if (c == 3) {
    for (size_t i = 0; i < n; ++i) {
      uint8_t* p = &img->data[i * 3];
      p[0] = static_cast<uint8_t>(p[0] + p[1]);
      p[2] = static_cast<uint8_t>(p[2] + p[1]);
    }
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
      std::string res;
      SM_RETURN_IF_ERROR(ZstdDecompress(payload, img.data.size(), &res));
      UnfilterPlanes(res, &img);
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
