#include "images.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "core/image_io.h"
#include "mapstore/codec.h"

namespace spheremap::web {
namespace {

const mapstore::EncodedBlob* Find(const std::vector<mapstore::EncodedBlob>& blobs, Channel c, int level) {
  for (const auto& b : blobs) {
    if (b.channel == c && b.level == level) return &b;
  }
  return nullptr;
}

Status Missing(Channel c, int level) {
  return absl::NotFoundError(std::string("the sphere has no ") + ChannelName(c) + " blob at level " +
                             std::to_string(level));
}

// The turbo colour (R G B) of t in [0, 1].
std::array<uint8_t, 3> Turbo(double t) {
  static const cv::Mat lut = [] {
    cv::Mat ramp(1, 256, CV_8UC1);
    for (int i = 0; i < 256; ++i) ramp.at<uint8_t>(0, i) = static_cast<uint8_t>(i);
    cv::Mat colours;
    cv::applyColorMap(ramp, colours, cv::COLORMAP_TURBO);  // BGR
    return colours;
  }();
  const int i = std::clamp(static_cast<int>(std::lround(t * 255)), 0, 255);
  const cv::Vec3b bgr = lut.at<cv::Vec3b>(0, i);
  return {bgr[2], bgr[1], bgr[0]};
}

Result<ChannelPng> Encode(const ImageU8& img) {
  ChannelPng out;
  out.width = img.width;
  out.height = img.height;
  SM_ASSIGN_OR_RETURN(out.png, EncodeRgbPng(img));
  return out;
}

Result<ChannelPng> DrawDepth(const ImageF& depth) {
  // The colours span the 2nd..98th percentile of the known depths (a few far points or the
  // sky's unknowns do not wash the picture out).
  std::vector<float> known;
  known.reserve(depth.data.size());
  for (float d : depth.data) {
    if (d > 0 && std::isfinite(d)) known.push_back(d);
  }
  double lo = 0, hi = 1;
  if (!known.empty()) {
    auto at = [&](double f) {
      const size_t k = std::min(known.size() - 1, static_cast<size_t>(f * (known.size() - 1)));
      std::nth_element(known.begin(), known.begin() + k, known.end());
      return static_cast<double>(known[k]);
    };
    lo = at(0.02);
    hi = std::max(at(0.98), lo + 1e-3);
  }
  ImageU8 rgb(depth.width, depth.height, 3, 0);
  for (int y = 0; y < depth.height; ++y) {
    for (int x = 0; x < depth.width; ++x) {
      const float d = depth.at(x, y);
      if (!(d > 0) || !std::isfinite(d)) continue;  // unknown: black
      // Near red, far blue: turbo reversed, on the inverse depth (near structure gets the colours).
      const double t = std::clamp((1.0 / d - 1.0 / hi) / (1.0 / lo - 1.0 / hi), 0.0, 1.0);
      const auto c = Turbo(t);
      for (int k = 0; k < 3; ++k) rgb.at(x, y, k) = c[k];
    }
  }
  SM_ASSIGN_OR_RETURN(ChannelPng out, Encode(rgb));
  out.depth_min_m = lo;
  out.depth_max_m = hi;
  return out;
}

Result<ChannelPng> DrawSaliency(const ImageU8& intensity, const std::vector<uint32_t>& order) {
  ImageU8 rgb(intensity.width, intensity.height, 3, 0);
  for (size_t i = 0; i < intensity.pixels(); ++i) {
    const uint8_t g = static_cast<uint8_t>(intensity.data[i * intensity.channels] / 3);
    for (int k = 0; k < 3; ++k) rgb.data[i * 3 + k] = g;
  }
  const size_t n = order.size();
  // The order is exact between chunks only (codec.h): the colour is the chunk's, the first chunk
  // (the most salient pixels) red, the last blue.
  const size_t chunks = (n + mapstore::kSaliencyChunk - 1) / mapstore::kSaliencyChunk;
  for (size_t r = 0; r < n; ++r) {
    const uint32_t idx = order[r];
    if (idx >= rgb.pixels()) return absl::DataLossError("saliency index beyond the level's image");
    const size_t chunk = r / mapstore::kSaliencyChunk;
    const auto c = Turbo(1.0 - 0.85 * static_cast<double>(chunk) / std::max<size_t>(1, chunks - 1));
    for (int k = 0; k < 3; ++k) rgb.data[size_t(idx) * 3 + k] = c[k];
  }
  SM_ASSIGN_OR_RETURN(ChannelPng out, Encode(rgb));
  out.points = static_cast<int64_t>(n);
  return out;
}

}  // namespace

Result<std::vector<Channel>> ChannelsDrawn(const std::string& channel) {
  if (channel == "rgb") return std::vector<Channel>{Channel::kRgb};
  if (channel == "intensity") return std::vector<Channel>{Channel::kIntensity};
  if (channel == "depth") return std::vector<Channel>{Channel::kDepth};
  if (channel == "saliency") return std::vector<Channel>{Channel::kSaliency, Channel::kIntensity};
  return absl::InvalidArgumentError("unknown channel '" + channel + "' (rgb, intensity, depth, saliency)");
}

Result<ChannelPng> DrawChannel(const std::string& channel, int level, const std::vector<mapstore::EncodedBlob>& blobs,
                               int64_t saliency_points) {
  if (channel == "rgb") {
    const auto* b = Find(blobs, Channel::kRgb, 0);
    if (!b) return Missing(Channel::kRgb, 0);
    SM_ASSIGN_OR_RETURN(ImageU8 img, mapstore::DecodeImage(b->bytes));
    return Encode(img);
  }
  if (channel == "intensity") {
    const auto* b = Find(blobs, Channel::kIntensity, level);
    if (!b) return Missing(Channel::kIntensity, level);
    SM_ASSIGN_OR_RETURN(ImageU8 img, mapstore::DecodeImage(b->bytes));
    return Encode(img);
  }
  if (channel == "depth") {
    const auto* b = Find(blobs, Channel::kDepth, level);
    if (!b) return Missing(Channel::kDepth, level);
    SM_ASSIGN_OR_RETURN(ImageF depth, mapstore::DecodeDepth(b->bytes));
    return DrawDepth(depth);
  }
  if (channel == "saliency") {
    const auto* s = Find(blobs, Channel::kSaliency, level);
    if (!s) return Missing(Channel::kSaliency, level);
    const auto* i = Find(blobs, Channel::kIntensity, level);
    if (!i) return Missing(Channel::kIntensity, level);
    SM_ASSIGN_OR_RETURN(ImageU8 img, mapstore::DecodeImage(i->bytes));
    SM_ASSIGN_OR_RETURN(std::vector<uint32_t> order,
                        mapstore::DecodeSaliency(s->bytes, static_cast<size_t>(std::max<int64_t>(0, saliency_points))));
    return DrawSaliency(img, order);
  }
  return absl::InvalidArgumentError("unknown channel '" + channel + "' (rgb, intensity, depth, saliency)");
}

}  // namespace spheremap::web
