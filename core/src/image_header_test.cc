#include "core/image_header.h"

#include <opencv2/imgcodecs.hpp>

#include <string>
#include <vector>

#include "core/image_io.h"
#include "matchers.h"

namespace spheremap {
namespace {

using ::spheremap::testing::StatusIs;

std::string Encode(const char* ext, int w, int h) {
  cv::Mat m(h, w, CV_8UC3, cv::Scalar(10, 200, 30));
  std::vector<uchar> buf;
  EXPECT_TRUE(cv::imencode(ext, m, buf));
  return std::string(buf.begin(), buf.end());
}

TEST(ImageHeader, ReadsTheSizeOfEachFormatWithoutDecoding) {
  for (const auto& [ext, format] : {std::pair{".png", EncodedImageSize::Format::kPng},
                                    std::pair{".jpg", EncodedImageSize::Format::kJpeg},
                                    std::pair{".webp", EncodedImageSize::Format::kWebp}}) {
    ASSERT_OK_AND_ASSIGN(EncodedImageSize s, PeekImageSize(Encode(ext, 37, 21)));
    EXPECT_EQ(s.format, format) << ext;
    EXPECT_EQ(s.width, 37) << ext;
    EXPECT_EQ(s.height, 21) << ext;
  }
}

TEST(ImageHeader, OtherFormatsCutAndCorruptHeadersAreInvalidArgument) {
  EXPECT_THAT(PeekImageSize(Encode(".bmp", 8, 8)), StatusIs(absl::StatusCode::kInvalidArgument, "not a PNG"));
  EXPECT_THAT(PeekImageSize(""), StatusIs(absl::StatusCode::kInvalidArgument, ""));
  for (const char* ext : {".png", ".jpg", ".webp"}) {
    const std::string full = Encode(ext, 16, 16);
    for (size_t n : {size_t(3), size_t(9), size_t(14), size_t(20)}) {
      EXPECT_FALSE(PeekImageSize(full.substr(0, n)).ok()) << ext << " cut to " << n;
    }
  }
  std::string jpeg = Encode(".jpg", 16, 16);
  for (size_t i = 3; i < 40 && i < jpeg.size(); ++i) jpeg[i] = char(0xff);
  EXPECT_FALSE(PeekImageSize(jpeg).ok());
}

TEST(ImageHeader, AHugeClaimIsRefusedBeforeDecoding) {
  // A small PNG whose IHDR claims 20000 x 20000 (the RankPlaces probe of issue 22: +1.1 GB a call).
  std::string png = Encode(".png", 16, 16);
  for (int off : {16, 20}) {
    png[off] = 0;
    png[off + 1] = 0;
    png[off + 2] = char(0x4e);
    png[off + 3] = char(0x20);
  }
  EXPECT_THAT(CheckImageSize(png, 4096, 4096 * 4096), StatusIs(absl::StatusCode::kInvalidArgument, "20000x20000"));
  EXPECT_THAT(DecodeRgb(png), StatusIs(absl::StatusCode::kInvalidArgument, "over the limit"));
  ASSERT_OK_AND_ASSIGN(ImageU8 ok, DecodeRgb(Encode(".png", 16, 16)));
  EXPECT_EQ(ok.width, 16);
}

}  // namespace
}  // namespace spheremap
