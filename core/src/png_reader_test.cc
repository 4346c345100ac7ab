#include "png_reader.h"

#include <png.h>

#include <opencv2/imgcodecs.hpp>

#include <csetjmp>
#include <cstdio>
#include <fstream>
#include <random>
#include <string>

#include "core/image_io.h"
#include "core/image_io.h"
#include "matchers.h"

namespace spheremap::png {
namespace {

using ::spheremap::testing::StatusIs;
using ::spheremap::testing::TempDir;

std::string ReadAll(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

void WriteAll(const std::filesystem::path& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary).write(bytes.data(), std::streamsize(bytes.size()));
}

// Writes `rows` (big-endian samples for 16 bits) with libpng, every row with the one `filter`
// (PNG_FILTER_NONE ... PNG_FILTER_PAETH, or PNG_ALL_FILTERS for libpng's adaptive choice).
bool WriteWithLibpng(const std::filesystem::path& path, const std::vector<uint8_t>& pixels, int w, int h,
                     int colour_type, int bit_depth, int filter, bool interlace) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) return false;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png_create_info_struct(png);
  const int channels = colour_type == PNG_COLOR_TYPE_RGB ? 3 : colour_type == PNG_COLOR_TYPE_GRAY_ALPHA ? 2 : 1;
  const size_t row_bytes = size_t(w) * channels * (bit_depth / 8);
  std::vector<png_bytep> rows(static_cast<size_t>(h));
  for (int y = 0; y < h; ++y) rows[size_t(y)] = const_cast<png_bytep>(pixels.data() + size_t(y) * row_bytes);
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    std::fclose(f);
    return false;
  }
  png_init_io(png, f);
  png_set_IHDR(png, info, png_uint_32(w), png_uint_32(h), bit_depth, colour_type,
               interlace ? PNG_INTERLACE_ADAM7 : PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_BASE, PNG_FILTER_TYPE_BASE);
  png_set_filter(png, PNG_FILTER_TYPE_BASE, filter);
  png_write_info(png, info);
  png_write_image(png, rows.data());
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return std::fclose(f) == 0;
}

// Noise on a ramp: every filter type has work to do, and libpng's adaptive choice picks several.
std::vector<uint8_t> TestPixels(size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::vector<uint8_t> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = uint8_t((i / 7) + (rng() % 23));
  return v;
}

// Every filter type, alone and mixed, at every pixel size the reader unfilters (grey 8, grey 16,
// RGB 8, RGB 16): the samples come back exactly as written, and as libpng reads them.
TEST(PngReader, EveryFilterAndLayoutDecodesExactly) {
  TempDir dir;
  struct Layout {
    int colour_type, bit_depth, channels;
  };
  const int filters[] = {PNG_FILTER_NONE, PNG_FILTER_SUB, PNG_FILTER_UP, PNG_FILTER_AVG, PNG_FILTER_PAETH,
                         PNG_ALL_FILTERS};
  for (const Layout l : {Layout{PNG_COLOR_TYPE_GRAY, 8, 1}, Layout{PNG_COLOR_TYPE_GRAY, 16, 1},
                         Layout{PNG_COLOR_TYPE_RGB, 8, 3}, Layout{PNG_COLOR_TYPE_RGB, 16, 3}}) {
    for (const int filter : filters) {
      const int w = 53, h = 19;
      const size_t row_bytes = size_t(w) * l.channels * (l.bit_depth / 8);
      const auto pixels = TestPixels(row_bytes * h, uint32_t(filter * 31 + l.bit_depth + l.channels));
      const auto path = dir.path() / "f.png";
      ASSERT_TRUE(WriteWithLibpng(path, pixels, w, h, l.colour_type, l.bit_depth, filter, false));
      ASSERT_OK_AND_ASSIGN(auto decoded, Decode(ReadAll(path)));
      ASSERT_TRUE(decoded.has_value());
      EXPECT_EQ(decoded->width, w);
      EXPECT_EQ(decoded->height, h);
      EXPECT_EQ(decoded->channels, l.channels);
      EXPECT_EQ(decoded->bit_depth, l.bit_depth);
      ASSERT_GE(decoded->pixels.size(), pixels.size());
      for (size_t i = 0; i < pixels.size(); ++i) {
        ASSERT_EQ(decoded->pixels[i], pixels[i]) << "filter " << filter << " depth " << l.bit_depth << " byte " << i;
      }
    }
  }
}

// LoadRgb and LoadDepth (which use this reader for 8-bit RGB / grey and 16-bit grey PNGs) give what
// OpenCV's imread gives for files OpenCV wrote with its own (adaptive) filters.
TEST(PngReader, LoadersAgreeWithOpenCv) {
  TempDir dir;
  const int w = 97, h = 41;
  cv::Mat bgr(h, w, CV_8UC3);
  const auto noise = TestPixels(size_t(w) * h * 3, 5);
  std::copy(noise.begin(), noise.end(), bgr.data);
  const auto rgb_path = dir.path() / "rgb.png";
  ASSERT_TRUE(cv::imwrite(rgb_path.string(), bgr));
  ASSERT_OK_AND_ASSIGN(ImageU8 rgb, LoadRgb(rgb_path));
  ASSERT_EQ(rgb.channels, 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) ASSERT_EQ(rgb.at(x, y, c), bgr.at<cv::Vec3b>(y, x)[2 - c]) << x << "," << y;

  // 8-bit grey (KITTI's frames): grey in all three channels, as IMREAD_COLOR gives it.
  cv::Mat grey(h, w, CV_8UC1);
  std::copy(noise.begin(), noise.begin() + w * h, grey.data);
  const auto grey_path = dir.path() / "grey.png";
  ASSERT_TRUE(cv::imwrite(grey_path.string(), grey));
  const cv::Mat grey_cv = cv::imread(grey_path.string(), cv::IMREAD_COLOR);
  ASSERT_OK_AND_ASSIGN(ImageU8 grey_rgb, LoadRgb(grey_path));
  ASSERT_EQ(grey_rgb.channels, 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) ASSERT_EQ(grey_rgb.at(x, y, c), grey_cv.at<cv::Vec3b>(y, x)[2 - c]) << x << "," << y;

  cv::Mat d16(h, w, CV_16UC1);
  std::mt19937 rng(3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) d16.at<uint16_t>(y, x) = uint16_t(x * 600 + (rng() % 900));
  d16.at<uint16_t>(0, 0) = 0;
  d16.at<uint16_t>(1, 0) = 65535;
  const auto depth_path = dir.path() / "depth.png";
  ASSERT_TRUE(cv::imwrite(depth_path.string(), d16));
  ASSERT_OK_AND_ASSIGN(ImageF depth, LoadDepth(depth_path, 5000));
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const double v = double(d16.at<uint16_t>(y, x)) / 5000.0;
      ASSERT_EQ(depth.at(x, y), v > 0 ? float(v) : 0.f) << x << "," << y;
    }
}

// Layouts the reader leaves to OpenCV: it says so (nullopt), and the loaders still read them.
TEST(PngReader, OtherLayoutsAreLeftToOpenCv) {
  TempDir dir;
  const int w = 16, h = 9;
  const auto path = dir.path() / "o.png";
  // Interlaced RGB.
  const auto rgb = TestPixels(size_t(w) * h * 3, 1);
  ASSERT_TRUE(WriteWithLibpng(path, rgb, w, h, PNG_COLOR_TYPE_RGB, 8, PNG_ALL_FILTERS, true));
  ASSERT_OK_AND_ASSIGN(auto decoded, Decode(ReadAll(path)));
  EXPECT_FALSE(decoded.has_value());
  ASSERT_OK_AND_ASSIGN(ImageU8 back, LoadRgb(path));
  EXPECT_EQ(back.data, rgb);
  // Grey with alpha.
  ASSERT_TRUE(WriteWithLibpng(path, TestPixels(size_t(w) * h * 2, 2), w, h, PNG_COLOR_TYPE_GRAY_ALPHA, 8,
                              PNG_ALL_FILTERS, false));
  ASSERT_OK_AND_ASSIGN(decoded, Decode(ReadAll(path)));
  EXPECT_FALSE(decoded.has_value());
  ASSERT_OK_AND_ASSIGN(back, LoadRgb(path));
  EXPECT_EQ(back.channels, 3);
  // Not a PNG at all: a JPEG still loads through OpenCV.
  cv::Mat jpeg(h, w, CV_8UC3, cv::Scalar(10, 20, 30));
  ASSERT_TRUE(cv::imwrite((dir.path() / "j.jpg").string(), jpeg));
  EXPECT_THAT(Decode(ReadAll(dir.path() / "j.jpg")), StatusIs(absl::StatusCode::kInvalidArgument, "signature"));
  ASSERT_OK_AND_ASSIGN(back, LoadRgb(dir.path() / "j.jpg"));
  EXPECT_EQ(back.width, w);
}

// A flipped bit anywhere in the header or the image data, and a file cut at any length, is an
// error naming the damage: never pixels, never a crash.
TEST(PngReader, CorruptAndTruncatedFilesAreErrors) {
  TempDir dir;
  const int w = 40, h = 30;
  const auto path = dir.path() / "c.png";
  ASSERT_TRUE(WriteWithLibpng(path, TestPixels(size_t(w) * h * 3, 9), w, h, PNG_COLOR_TYPE_RGB, 8,
                              PNG_ALL_FILTERS, false));
  const std::string good = ReadAll(path);
  ASSERT_OK(Decode(good).status());
  int corrupt = 0;
  for (size_t at = 8; at < good.size(); ++at) {
    std::string bad = good;
    bad[at] = char(bad[at] ^ 0x10);
    auto r = Decode(bad);
    if (!r.ok()) ++corrupt;
  }
  // Every byte of IHDR and IDAT (length, type, data, CRC) and of IEND's length and type is
  // checked; only IEND's CRC is not (libpng's writer adds no ancillary chunks here).
  EXPECT_EQ(corrupt, int(good.size()) - 8 - 4);
  for (size_t len = 0; len < good.size(); len += 7) {
    auto r = Decode(good.substr(0, len));
    ASSERT_FALSE(r.ok()) << len;
  }
  WriteAll(path, good.substr(0, good.size() / 2));
  EXPECT_THAT(LoadRgb(path), StatusIs(absl::StatusCode::kDataLoss, "truncated PNG"));
  std::string bad = good;
  bad[good.size() / 2] = char(bad[good.size() / 2] ^ 1);
  WriteAll(path, bad);
  EXPECT_THAT(LoadRgb(path), StatusIs(absl::StatusCode::kDataLoss, "CRC mismatch"));
  EXPECT_THAT(LoadDepth(path, 5000), StatusIs(absl::StatusCode::kDataLoss, "CRC mismatch"));
}

}  // namespace
}  // namespace spheremap::png

namespace spheremap {
namespace {

TEST(EncodeRgbPng, IsThePngFileSaveRgbPngWritesAndDecodesToThePixels) {
  ImageU8 rgb(37, 11, 3);
  for (size_t i = 0; i < rgb.data.size(); ++i) rgb.data[i] = static_cast<uint8_t>(i * 7 + i / 5);
  ASSERT_OK_AND_ASSIGN(const std::string bytes, EncodeRgbPng(rgb));
  EXPECT_EQ(bytes.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  ASSERT_OK_AND_ASSIGN(const ImageU8 back, DecodeRgb(bytes));
  EXPECT_TRUE(back == rgb);
  testing::TempDir dir;
  ASSERT_OK(SaveRgbPng(dir.path() / "a.png", rgb));
  std::ifstream f(dir.path() / "a.png", std::ios::binary);
  EXPECT_EQ(std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>()), bytes);
  EXPECT_THAT(EncodeRgbPng(ImageU8()).status(), testing::StatusIs(absl::StatusCode::kInvalidArgument, "empty image"));
}

}  // namespace
}  // namespace spheremap
