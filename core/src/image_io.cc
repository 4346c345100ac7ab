#include "core/image_io.h"

#include "core/file_io.h"
#include "core/image_header.h"

#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfInputFile.h>

#include <png.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <cstring>

#include "png_reader.h"

namespace spheremap {
namespace fs = std::filesystem;

namespace {
// OpenCV's BGR image as our RGB image.
ImageU8 FromBgr(const cv::Mat& bgr) {
  ImageU8 out(bgr.cols, bgr.rows, 3);
  cv::Mat dst(bgr.rows, bgr.cols, CV_8UC3, out.data.data());
  cv::cvtColor(bgr, dst, cv::COLOR_BGR2RGB);
  return out;
}
}  // namespace

namespace {
Result<std::optional<png::Decoded>> DecodePng(const std::string& bytes, const fs::path& path) {
  auto decoded = png::Decode(bytes);
  if (!decoded.ok()) return Status(decoded.status().code(), path.string() + ": " + std::string(decoded.status().message()));
  return decoded;
}
}  // namespace

namespace {
// An image file's bytes decoded as LoadRgb decodes them; `path` names the file in errors.
Result<ImageU8> DecodeRgbFile(std::string& bytes, const fs::path& path) {
  // 8-bit RGB and grey PNGs (every run spheremap writes, TUM's, KITTI's and most datasets'
  // frames) through the libdeflate reader; anything else through OpenCV.
  if (png::IsPng(bytes)) {
    SM_ASSIGN_OR_RETURN(auto decoded, DecodePng(bytes, path));
    if (decoded && decoded->bit_depth == 8) {
      png::Decoded& d = *decoded;
      ImageU8 out;
      out.width = d.width;
      out.height = d.height;
      out.channels = 3;
      const size_t n = size_t(d.width) * size_t(d.height);
      if (d.channels == 3) {
        d.pixels.resize(3 * n);
        out.data = std::move(d.pixels);
      } else {
        // Grey in all three channels, as OpenCV's IMREAD_COLOR gives it.
        out.data.resize(3 * n);
        for (size_t i = 0; i < n; ++i) out.data[3 * i] = out.data[3 * i + 1] = out.data[3 * i + 2] = d.pixels[i];
      }
      return out;
    }
  }
  try {
    const cv::Mat buf(1, static_cast<int>(bytes.size()), CV_8UC1, bytes.data());
    cv::Mat m = cv::imdecode(buf, cv::IMREAD_COLOR);
    if (m.empty()) return absl::NotFoundError("cannot read image " + path.string());
    return FromBgr(m);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError("cannot decode " + path.string() + ": " + e.what());
  }
}
}  // namespace

Result<ImageU8> LoadRgb(const fs::path& path) {
  SM_ASSIGN_OR_RETURN(std::string bytes, ReadWholeFile(path, "image"));
  return DecodeRgbFile(bytes, path);
}

Result<FrameImage> LoadFrameImage(const fs::path& path) {
  FrameImage out;
  SM_ASSIGN_OR_RETURN(out.encoded, ReadWholeFile(path, "image"));
  SM_ASSIGN_OR_RETURN(out.rgb, DecodeRgbFile(out.encoded, path));
  return out;
}

Result<ImageU8> DecodeRgb(std::string_view bytes, int max_side) {
  if (bytes.empty()) return absl::InvalidArgumentError("empty image");
  // The size the header claims is checked before any decoder allocates for it.
  if (auto claimed = CheckImageSize(bytes, max_side, int64_t(max_side) * max_side); !claimed.ok()) {
    return absl::InvalidArgumentError("cannot decode the image: " + std::string(claimed.status().message()));
  }
  try {
    const cv::Mat buf(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<char*>(bytes.data()));
    cv::Mat m = cv::imdecode(buf, cv::IMREAD_COLOR);
    if (m.empty()) return absl::InvalidArgumentError("the bytes are not an image OpenCV can decode");
    if (m.cols > max_side || m.rows > max_side) {
      return absl::InvalidArgumentError("image of " + std::to_string(m.cols) + "x" + std::to_string(m.rows) +
                                        " is larger than " + std::to_string(max_side) + " on a side");
    }
    return FromBgr(m);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(std::string("cannot decode the image: ") + e.what());
  }
}

namespace {
// A float depth as loaded: values in (0, 1e9) are known, anything else (0, negative, +-inf, NaN,
// the >= 1e9 "no return" of some renderers) is unknown, 0. Branch-free, so that loops vectorise.
inline float KnownDepth(float v) { return (v > 0.f && v < 1e9f) ? v : 0.f; }

// A 16-bit depth sample in metres: value / depth_scale in double, then float; 0 (and a NaN scale)
// unknown. Branch-free.
inline float DepthFromU16(uint32_t value, double depth_scale) {
  const double v = double(value) / depth_scale;
  return (v > 0 && v < 1e9) ? float(v) : 0.f;  // NaN fails both
}

Result<ImageF> LoadExrDepth(const fs::path& path) {
  try {
    Imf::InputFile file(path.c_str());
    const Imath::Box2i dw = file.header().dataWindow();
    const int w = dw.max.x - dw.min.x + 1, h = dw.max.y - dw.min.y + 1;
    const Imf::ChannelList& channels = file.header().channels();
    const char* name = channels.findChannel("R") ? "R" : channels.findChannel("Y") ? "Y"
                       : channels.findChannel("Z") ? "Z" : nullptr;
    if (!name) return absl::InvalidArgumentError(path.string() + ": EXR without an R, Y or Z channel");
    ImageF out(w, h, 1);
    Imf::FrameBuffer fb;
    char* base = reinterpret_cast<char*>(out.data.data()) - (size_t(dw.min.x) + size_t(dw.min.y) * w) * sizeof(float);
    fb.insert(name, Imf::Slice(Imf::FLOAT, base, sizeof(float), sizeof(float) * w));
    file.setFrameBuffer(fb);
    file.readPixels(dw.min.y, dw.max.y);
    for (float& v : out.data) v = KnownDepth(v);
    return out;
  } catch (const std::exception& e) {
    return absl::InvalidArgumentError("cannot read EXR " + path.string() + ": " + e.what());
  }
}
}  // namespace

Result<ImageF> LoadDepth(const fs::path& path, double depth_scale) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
  if (ext == ".exr") return LoadExrDepth(path);
  // 16-bit grey PNGs (TUM's layout, every run spheremap writes) through the libdeflate reader.
  SM_ASSIGN_OR_RETURN(std::string bytes, ReadWholeFile(path, "depth"));
  if (png::IsPng(bytes)) {
    SM_ASSIGN_OR_RETURN(auto decoded, DecodePng(bytes, path));
    if (decoded && decoded->channels == 1 && decoded->bit_depth == 16) {
      const png::Decoded& d = *decoded;
      ImageF out(d.width, d.height, 1);
      const size_t n = size_t(d.width) * size_t(d.height);
      const uint8_t* be = d.pixels.data();
      float* o = out.data.data();
      for (size_t i = 0; i < n; ++i) o[i] = DepthFromU16((uint32_t(be[2 * i]) << 8) | be[2 * i + 1], depth_scale);
      return out;
    }
  }
  try {
    cv::Mat m = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
    if (m.empty()) return absl::NotFoundError("cannot read depth " + path.string());
    if (m.channels() != 1 || (m.depth() != CV_16U && m.depth() != CV_32F)) {
      return absl::InvalidArgumentError(path.string() + ": depth must be a single-channel 16-bit or float image");
    }
    ImageF out(m.cols, m.rows, 1);
    // Row by row over contiguous arrays, branch-free (the loops vectorise; the same values as the
    // per-pixel `value / depth_scale` in double, then float).
    for (int y = 0; y < m.rows; ++y) {
      float* o = &out.data[size_t(y) * m.cols];
      const size_t n = size_t(m.cols);
      if (m.depth() == CV_16U) {
        const uint16_t* r = m.ptr<uint16_t>(y);
        for (size_t x = 0; x < n; ++x) o[x] = DepthFromU16(r[x], depth_scale);
      } else {
        const float* r = m.ptr<float>(y);
        for (size_t x = 0; x < n; ++x) o[x] = KnownDepth(r[x]);
      }
    }
    return out;
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError("cannot decode " + path.string() + ": " + e.what());
  }
}

namespace {
// libpng's output callback: appends to the std::string behind the io pointer (an allocation
// failure is reported through png_error, outside the handler).
void AppendPngBytes(png_structp png, png_bytep data, png_size_t n) {
  bool appended = true;
  try {
    static_cast<std::string*>(png_get_io_ptr(png))->append(reinterpret_cast<const char*>(data), n);
  } catch (...) {
    appended = false;
  }
  if (!appended) png_error(png, "out of memory");
}
void FlushNothing(png_structp) {}

// Encodes rows of 8-bit (channels 1 or 3) or 16-bit (1 channel, native byte order) pixels as a PNG
// with zlib level 1, every row filtered with Up. Runs are written once and read many times (the
// map builder, the localiser's replay), so the reader's time decides: with the libdeflate reader
// (png_reader.h) Up unfilters as a vector add while Sub and Paeth carry a chain from pixel to
// pixel. Frame 100 of the demo's query, alternating 100 decodes each: RGB (640x480, noisy) Up
// 451.8 KB in 1.71-1.81 ms, Sub 466.1 KB in 2.21-2.41 ms, libpng's adaptive choice (mostly Paeth)
// 438.5 KB in 5.3-9.5 ms; 16-bit depth Up 26.5 KB in 0.28 ms, Sub 29.5 KB in 0.75 ms, adaptive
// 27.1 KB in 1.06 ms.
// libpng reports errors by longjmp: nothing here between setjmp and the calls has a destructor.
bool EncodePngRows(std::string* out, const uint8_t* const* rows, int width, int height, int channels, int bit_depth,
                   std::string* error) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  if (!png) return false;
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_write_struct(&png, nullptr);
    return false;
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    *error = "libpng could not write the image";
    return false;
  }
  png_set_write_fn(png, out, AppendPngBytes, FlushNothing);
  png_set_IHDR(png, info, png_uint_32(width), png_uint_32(height), bit_depth,
               channels == 3 ? PNG_COLOR_TYPE_RGB : PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_BASE,
               PNG_FILTER_TYPE_BASE);
  png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_FILTER_UP);
  png_set_compression_level(png, 1);
  png_write_info(png, info);
  if (bit_depth == 16) {
    const uint16_t probe = 1;
    uint8_t first;
    std::memcpy(&first, &probe, 1);
    if (first == 1) png_set_swap(png);  // PNG stores 16-bit samples big-endian
  }
  png_write_image(png, const_cast<png_bytepp>(rows));
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return true;
}

Result<std::string> EncodePng(const uint8_t* data, int width, int height, int channels, int bit_depth) {
  const size_t row_bytes = size_t(width) * size_t(channels) * size_t(bit_depth / 8);
  std::vector<const uint8_t*> rows(size_t(std::max(height, 0)));
  for (int y = 0; y < height; ++y) rows[size_t(y)] = data + size_t(y) * row_bytes;
  std::string out, error;
  if (!EncodePngRows(&out, rows.data(), width, height, channels, bit_depth, &error)) {
    return absl::InternalError("PNG encoding failed" + (error.empty() ? std::string() : ": " + error));
  }
  return out;
}

Status WritePng(const fs::path& path, const uint8_t* data, int width, int height, int channels, int bit_depth) {
  SM_ASSIGN_OR_RETURN(const std::string bytes, EncodePng(data, width, height, channels, bit_depth));
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) return absl::UnavailableError("cannot write " + path.string());
  const bool ok = std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size();
  const bool closed = std::fclose(f) == 0;
  if (!ok || !closed) {
    std::error_code ec;
    fs::remove(path, ec);  // no truncated file left behind
    return absl::UnavailableError("cannot write " + path.string());
  }
  return absl::OkStatus();
}

Status CheckRgb(const ImageU8& rgb, const char* who) {
  if (rgb.width <= 0 || rgb.height <= 0 || (rgb.channels != 1 && rgb.channels != 3) ||
      rgb.data.size() != size_t(rgb.width) * rgb.height * rgb.channels) {
    return absl::InvalidArgumentError(std::string(who) + ": an empty image, or not 1 or 3 channels of the image's size");
  }
  return absl::OkStatus();
}
}  // namespace

Status SaveRgbPng(const fs::path& path, const ImageU8& rgb) {
  SM_RETURN_IF_ERROR(CheckRgb(rgb, "SaveRgbPng"));
  return WritePng(path, rgb.data.data(), rgb.width, rgb.height, rgb.channels, 8);
}

Result<std::string> EncodeRgbPng(const ImageU8& rgb) {
  SM_RETURN_IF_ERROR(CheckRgb(rgb, "EncodeRgbPng"));
  return EncodePng(rgb.data.data(), rgb.width, rgb.height, rgb.channels, 8);
}

Status SaveDepthPng(const fs::path& path, const ImageF& depth, double depth_scale) {
  if (depth.width <= 0 || depth.height <= 0 || depth.data.size() != size_t(depth.width) * depth.height) {
    return absl::InvalidArgumentError("SaveDepthPng: an empty depth map, or not one channel of its size");
  }
  std::vector<uint16_t> q(depth.data.size());
  for (size_t i = 0; i < q.size(); ++i) {
    const double v = std::round(depth.data[i] * depth_scale);
    q[i] = (v > 0 && v <= 65535) ? uint16_t(v) : 0;
  }
  return WritePng(path, reinterpret_cast<const uint8_t*>(q.data()), depth.width, depth.height, 1, 16);
}

}  // namespace spheremap
