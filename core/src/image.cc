#include "core/image.h"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace spheremap {

ImageU8 ToGrey(const ImageU8& rgb) {
  if (rgb.channels == 1) return rgb;
  ImageU8 g(rgb.width, rgb.height, 1);
  // OpenCV's RGB -> grey (vectorised: 0.36 -> 0.05 ms at 800x600); within one grey level of the
  // fixed-point formula of the loop below, which stays for other channel counts.
  if (rgb.channels == 3 && rgb.width > 0 && rgb.height > 0) {
    const cv::Mat src(rgb.height, rgb.width, CV_8UC3, const_cast<uint8_t*>(rgb.data.data()));
    cv::Mat dst(g.height, g.width, CV_8UC1, g.data.data());
    cv::cvtColor(src, dst, cv::COLOR_RGB2GRAY);
    return g;
  }
  for (size_t i = 0; i < g.data.size(); ++i) {
    const uint8_t* p = &rgb.data[i * rgb.channels];
    g.data[i] = uint8_t((p[0] * 4899 + p[1] * 9617 + p[2] * 1868 + 8192) >> 14);
  }
  return g;
}

}  // namespace spheremap
