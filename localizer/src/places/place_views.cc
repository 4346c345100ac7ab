#include "localizer/places/place_views.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

namespace spheremap::localizer::places {
namespace {

cv::Mat Wrap(const ImageU8& img) {
  return cv::Mat(img.height, img.width, img.channels == 3 ? CV_8UC3 : CV_8UC1, const_cast<uint8_t*>(img.data.data()));
}

uint8_t Clamp8(double v) { return static_cast<uint8_t>(std::clamp(v + 0.5, 0.0, 255.0)); }

}  // namespace

Eigen::Matrix3d ViewRotation(const ViewDirection& d) {
  return (Eigen::AngleAxisd(d.yaw, Eigen::Vector3d::UnitY()) * Eigen::AngleAxisd(-d.pitch, Eigen::Vector3d::UnitX()) *
          Eigen::AngleAxisd(d.roll, Eigen::Vector3d::UnitZ()))
      .toRotationMatrix();
}

Result<ImageU8> ViewSource(const ImageU8& equirect, int width) {
  if (equirect.empty() || equirect.width < 2 || equirect.height < 1) {
    return absl::InvalidArgumentError("view source: empty panorama");
  }
  if (equirect.channels != 1 && equirect.channels != 3) {
    return absl::InvalidArgumentError("view source: panorama must have 1 or 3 channels");
  }
  if (width < 64) return absl::InvalidArgumentError("view source: width must be >= 64");
  width = std::min(width, equirect.width);
  const int height = std::max(1, static_cast<int>(std::lround(double(width) * equirect.height / equirect.width)));
  ImageU8 out(width, height, equirect.channels);
  cv::Mat dst = Wrap(out);
  cv::resize(Wrap(equirect), dst, dst.size(), 0, 0, cv::INTER_AREA);
  return out;
}

namespace {

constexpr int kSs = 2;  // 2x2 supersampling
constexpr int kSubW = kViewWidth * kSs, kSubH = kViewHeight * kSs;

// The bilinear taps of one sub-sample (x, y) of a view into a `width` x `height` source.
struct Tap {
  int u0, u1, v0, v1;
  double au, av;
};
struct ViewGeometry {
  Eigen::Matrix3d R;
  double f, su, sv;
  int width, height;
  ViewGeometry(const ViewDirection& d, int w, int h)
      : R(ViewRotation(d)),
        f(0.5 * kSubW / std::tan(0.5 * std::clamp(d.hfov_deg, 5.0, 170.0) * M_PI / 180.0)),
        su(w / (2.0 * M_PI)),
        sv(h / M_PI),
        width(w),
        height(h) {}
  Tap At(int x, int y) const {
    const Eigen::Vector3d r = R * Eigen::Vector3d((x + 0.5 - 0.5 * kSubW) / f, (y + 0.5 - 0.5 * kSubH) / f, 1.0);
    const double lon = std::atan2(r.x(), r.z());
    const double lat = std::atan2(-r.y(), std::hypot(r.x(), r.z()));
    // docs/CONVENTIONS.md: u = (lon + pi) W / 2pi - 0.5, v = (pi/2 - lat) H / pi - 0.5.
    const double u = (lon + M_PI) * su - 0.5;
    const double v = std::clamp((M_PI / 2 - lat) * sv - 0.5, 0.0, height - 1.0);
    const double fu = std::floor(u), fv = std::floor(v);
    Tap t;
    t.au = u - fu;
    t.av = v - fv;
    t.u0 = static_cast<int>(fu) % width;
    if (t.u0 < 0) t.u0 += width;
    t.u1 = (t.u0 + 1) % width;
    t.v0 = static_cast<int>(fv);
    t.v1 = std::min(t.v0 + 1, height - 1);
    return t;
  }
};

// Adds a tap's bilinear sample (x4, rounded) to the view pixel's accumulator.
inline void Accumulate(const ImageU8& source, const Tap& t, int* a) {
  for (int c = 0; c < source.channels; ++c) {
    const double top = (1 - t.au) * source.at(t.u0, t.v0, c) + t.au * source.at(t.u1, t.v0, c);
    const double bot = (1 - t.au) * source.at(t.u0, t.v1, c) + t.au * source.at(t.u1, t.v1, c);
    a[c] += static_cast<int>(std::lround(4.0 * ((1 - t.av) * top + t.av * bot)));
  }
}

void Finish(const std::vector<int>& acc, ImageU8* out) {
  for (size_t i = 0; i < acc.size(); ++i) out->data[i] = static_cast<uint8_t>(std::min(255, (acc[i] + 8) / 16));
}

}  // namespace

ImageU8 RenderSphereView(const ImageU8& source, const ViewDirection& d) {
  const ViewGeometry g(d, source.width, source.height);
  const int C = source.channels;
  ImageU8 out(kViewWidth, kViewHeight, C);
  std::vector<int> acc(size_t(kViewWidth) * kViewHeight * C, 0);
  for (int y = 0; y < kSubH; ++y) {
    for (int x = 0; x < kSubW; ++x) Accumulate(source, g.At(x, y), &acc[(size_t(y / kSs) * kViewWidth + x / kSs) * C]);
  }
  Finish(acc, &out);
  return out;
}

struct ViewSampler::Taps {
  std::vector<Tap> taps;  // kSubW x kSubH, row-major
};

ViewSampler::ViewSampler(const ViewDirection& d, int source_width, int source_height)
    : direction_(d), width_(source_width), height_(source_height) {
  const ViewGeometry g(d, source_width, source_height);
  auto taps = std::make_shared<Taps>();
  taps->taps.reserve(size_t(kSubW) * kSubH);
  for (int y = 0; y < kSubH; ++y) {
    for (int x = 0; x < kSubW; ++x) taps->taps.push_back(g.At(x, y));
  }
  taps_ = std::move(taps);
}

ImageU8 ViewSampler::Render(const ImageU8& source) const {
  if (!fits(source)) return RenderSphereView(source, direction_);
  const int C = source.channels;
  ImageU8 out(kViewWidth, kViewHeight, C);
  std::vector<int> acc(size_t(kViewWidth) * kViewHeight * C, 0);
  const Tap* t = taps_->taps.data();
  for (int y = 0; y < kSubH; ++y) {
    for (int x = 0; x < kSubW; ++x, ++t) Accumulate(source, *t, &acc[(size_t(y / kSs) * kViewWidth + x / kSs) * C]);
  }
  Finish(acc, &out);
  return out;
}

Result<ImageU8> QueryView(const ImageU8& image) {
  if (image.empty() || image.width < 8 || image.height < 6) return absl::InvalidArgumentError("query view: image too small");
  if (image.channels != 1 && image.channels != 3) return absl::InvalidArgumentError("query view: 1 or 3 channels");
  int w = image.width, h = image.height;
  if (w * 3 > h * 4) {
    w = h * 4 / 3;
  } else {
    h = w * 3 / 4;
  }
  const cv::Rect crop((image.width - w) / 2, (image.height - h) / 2, w, h);
  ImageU8 out(kViewWidth, kViewHeight, image.channels);
  cv::Mat dst = Wrap(out);
  cv::resize(Wrap(image)(crop), dst, dst.size(), 0, 0, cv::INTER_AREA);
  return out;
}

ViewDirection SampleDirection(std::mt19937* rng, const DirectionSampling& s) {
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  ViewDirection d;
  d.yaw = 2 * M_PI * u01(*rng);
  d.pitch = s.max_pitch * (2 * u01(*rng) - 1);
  d.roll = s.max_roll * (2 * u01(*rng) - 1);
  d.hfov_deg = s.min_fov_deg + (s.max_fov_deg - s.min_fov_deg) * u01(*rng);
  return d;
}

void Augment(ImageU8* view, std::mt19937* rng, const AugmentOptions& o) {
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  auto sym = [&](double a) { return a * o.photometric * (2 * u01(*rng) - 1); };
  const int W = view->width, H = view->height, C = view->channels;
  const double gain = std::exp(sym(0.4)), bias = sym(25.0), gamma = std::exp(sym(0.35));
  const double cast[3] = {1 + sym(0.1), 1 + sym(0.1), 1 + sym(0.1)};
  // Gamma through a table (the per-pixel work is a lookup and a multiply-add).
  float lut[256];
  for (int i = 0; i < 256; ++i) lut[i] = static_cast<float>(255.0 * std::pow(i / 255.0, gamma));
  // A soft shadow or light ramp across the view (clouds, the sun's side).
  const double ramp_angle = 2 * M_PI * u01(*rng), ramp = sym(0.35);
  const float ca = static_cast<float>(std::cos(ramp_angle) * ramp / W), sa = static_cast<float>(std::sin(ramp_angle) * ramp / W);
  float scale[3];
  for (int c = 0; c < 3; ++c) scale[c] = static_cast<float>(gain * cast[c]);
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      const float shade = 1.0f + (x - 0.5f * W) * ca + (y - 0.5f * H) * sa;
      uint8_t* p = &view->data[(size_t(y) * W + x) * C];
      for (int c = 0; c < C; ++c) {
        const float v = (lut[p[c]] * scale[c] + static_cast<float>(bias)) * shade;
        p[c] = static_cast<uint8_t>(std::clamp(v + 0.5f, 0.0f, 255.0f));
      }
    }
  }
  cv::Mat m = Wrap(*view);
  const double noise_sigma = 4.0 * o.photometric * u01(*rng);
  if (noise_sigma > 0.5) {
    cv::Mat noise(m.size(), CV_16SC(C));
    cv::setRNGSeed(static_cast<int>((*rng)()));
    cv::randn(noise, 0.0, noise_sigma);
    cv::Mat sum;
    m.convertTo(sum, CV_16SC(C));
    sum += noise;
    sum.convertTo(m, m.type());
  }
  if (u01(*rng) < 0.3 * o.photometric) {
    cv::GaussianBlur(m, m, cv::Size(3, 3), 0.4 + 0.6 * u01(*rng));
  }
  const double w = u01(*rng);
  if (w >= o.weather) return;
  if (w < 0.5 * o.weather) {
    // Rain: lost contrast towards a grey sky, then bright slanted streaks, slightly blurred.
    const double haze = 0.1 + 0.25 * u01(*rng);
    m.convertTo(m, -1, 1 - haze, 150 * haze);
    const int streaks = 10 + static_cast<int>(30 * u01(*rng));
    const double slant = 0.4 * (2 * u01(*rng) - 1);
    for (int i = 0; i < streaks; ++i) {
      const int x = static_cast<int>(W * u01(*rng)), y = static_cast<int>(H * u01(*rng));
      const int len = 3 + static_cast<int>(5 * u01(*rng));
      const double b = 130 + 60 * u01(*rng);
      cv::line(m, cv::Point(x, y), cv::Point(x + static_cast<int>(slant * len), y + len), cv::Scalar(b, b, b), 1,
               cv::LINE_AA);
    }
    cv::GaussianBlur(m, m, cv::Size(3, 3), 0.6);
  } else {
    // Snow: a white haze and flakes of one to two pixels.
    const double haze = 0.05 + 0.2 * u01(*rng);
    m.convertTo(m, -1, 1 - haze, 235 * haze);
    const int flakes = 15 + static_cast<int>(45 * u01(*rng));
    for (int i = 0; i < flakes; ++i) {
      const int x = static_cast<int>(W * u01(*rng)), y = static_cast<int>(H * u01(*rng));
      const double b = 200 + 55 * u01(*rng);
      if (u01(*rng) < 0.8) {
        uint8_t* q = &view->data[(size_t(y) * W + x) * C];
        for (int c = 0; c < C; ++c) q[c] = static_cast<uint8_t>(b);
      } else {
        cv::circle(m, cv::Point(x, y), 1, cv::Scalar(b, b, b), -1, cv::LINE_AA);
      }
    }
  }
}

}  // namespace spheremap::localizer::places
