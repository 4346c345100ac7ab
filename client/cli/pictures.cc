#include "pictures.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

#include "core/image_io.h"
#include "localizer/view_synthesis.h"

namespace spheremap::cli {

namespace fs = std::filesystem;

// Top view of the map, for a person: a metre grid with labelled axes and a scale bar; graph edges
// (grey; loop-closure edges, as the map stores them, orange); spheres; the query's ground truth
// (thin, black) under its estimate, coloured by the estimate's position error (colour bar).
Status DrawMapPicture(mapstore::MapStore& store, const std::vector<localizer::TimedPose>& gt,
                      const std::vector<localizer::TimedPose>& est, const fs::path& out) {
  SM_ASSIGN_OR_RETURN(mapstore::Graph g, store.GraphInBox(Box3()));
  Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
  auto grow = [&](const Eigen::Vector3d& p) {
    lo = lo.cwiseMin(p.head<2>());
    hi = hi.cwiseMax(p.head<2>());
  };
  for (const auto& s : g.spheres) grow(s.pose.translation);
  for (const auto& p : gt) grow(p.pose.translation);
  for (const auto& p : est) grow(p.pose.translation);
  const double margin = 10, size = 1400;
  const int left = 70, bottom = 50, right = 140, top = 40;  // room for labels and the colour bar
  const double scale = size / std::max(hi.x() - lo.x() + 2 * margin, hi.y() - lo.y() + 2 * margin);
  const int w = static_cast<int>((hi.x() - lo.x() + 2 * margin) * scale), h = static_cast<int>((hi.y() - lo.y() + 2 * margin) * scale);
  const int W = left + w + right, H = top + h + bottom;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  auto px = [&](const Eigen::Vector3d& p) {
    return cv::Point(left + static_cast<int>((p.x() - lo.x() + margin) * scale),
                     top + h - static_cast<int>((p.y() - lo.y() + margin) * scale));
  };
  const cv::Scalar black(0, 0, 0), grid(225, 225, 225);
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  // Grid and axes: a step of 1, 2 or 5 x 10^k metres giving ~8 lines across.
  const double span = std::max(hi.x() - lo.x(), hi.y() - lo.y()) + 2 * margin;
  double step = std::pow(10.0, std::floor(std::log10(span / 8)));
  for (double m : {2.0, 5.0, 10.0}) {
    if (span / step > 10) step = std::pow(10.0, std::floor(std::log10(span / 8))) * m;
  }
  const double x0 = lo.x() - margin, y0 = lo.y() - margin;
  for (double x = std::ceil(x0 / step) * step; x <= x0 + w / scale; x += step) {
    const int u = px({x, 0, 0}).x;
    cv::line(img, {u, top}, {u, top + h}, grid, 1);
    cv::putText(img, std::to_string(static_cast<long long>(std::llround(x))), {u - 12, top + h + 18}, font, 0.45, black, 1, cv::LINE_AA);
  }
  for (double y = std::ceil(y0 / step) * step; y <= y0 + h / scale; y += step) {
    const int v = px({0, y, 0}).y;
    cv::line(img, {left, v}, {left + w, v}, grid, 1);
    cv::putText(img, std::to_string(static_cast<long long>(std::llround(y))), {8, v + 5}, font, 0.45, black, 1, cv::LINE_AA);
  }
  cv::rectangle(img, {left, top}, {left + w, top + h}, black, 1);
  cv::putText(img, "x (m, map frame)", {left + w / 2 - 60, top + h + 40}, font, 0.5, black, 1, cv::LINE_AA);
  cv::putText(img, "y (m)", {8, top - 10}, font, 0.5, black, 1, cv::LINE_AA);
  // Scale bar (one grid step) in the bottom-left corner of the plot.
  const int bar = static_cast<int>(step * scale);
  cv::line(img, {left + 15, top + h - 15}, {left + 15 + bar, top + h - 15}, black, 3);
  cv::putText(img, std::to_string(static_cast<long long>(std::llround(step))) + " m", {left + 20 + bar, top + h - 10}, font,
              0.5, black, 1, cv::LINE_AA);
  // Graph and spheres.
  std::map<SphereId, Eigen::Vector3d> where;
  for (const auto& s : g.spheres) where[s.id] = s.pose.translation;
  int loops = 0;
  for (const auto& e : g.edges) {
    if (!where.count(e.from) || !where.count(e.to)) continue;
    const bool loop = e.kind == EdgeKind::kLoopClosure;
    loops += loop;
    cv::line(img, px(where[e.from]), px(where[e.to]), loop ? cv::Scalar(0, 140, 255) : cv::Scalar(150, 150, 150), loop ? 2 : 1,
             cv::LINE_AA);
  }
  for (const auto& s : g.spheres) cv::circle(img, px(s.pose.translation), 3, cv::Scalar(90, 90, 90), -1, cv::LINE_AA);
  // Ground truth thin, the estimate over it coloured by its error (the ground truth at the nearest stamp).
  for (size_t i = 1; i < gt.size(); ++i) cv::line(img, px(gt[i - 1].pose.translation), px(gt[i].pose.translation), black, 1, cv::LINE_AA);
  auto error_at = [&](const localizer::TimedPose& p) {
    auto it = std::lower_bound(gt.begin(), gt.end(), p.stamp,
                               [](const localizer::TimedPose& a, double t) { return a.stamp < t; });
    if (it == gt.end() || (it != gt.begin() && std::abs((it - 1)->stamp - p.stamp) < std::abs(it->stamp - p.stamp))) --it;
    return it == gt.end() ? 0.0 : (it->pose.translation - p.pose.translation).norm();
  };
  std::vector<double> err(est.size());
  double max_err = 0;
  for (size_t i = 0; i < est.size(); ++i) max_err = std::max(max_err, err[i] = gt.empty() ? 0.0 : error_at(est[i]));
  const double top_err = std::max(max_err, 0.01);
  cv::Mat ramp(256, 1, CV_8UC1);
  for (int i = 0; i < 256; ++i) ramp.at<uint8_t>(i) = static_cast<uint8_t>(i);
  cv::Mat colours;
  cv::applyColorMap(ramp, colours, cv::COLORMAP_TURBO);
  auto colour_of = [&](double e) {
    const cv::Vec3b c = colours.at<cv::Vec3b>(std::clamp(static_cast<int>(255 * e / top_err), 0, 255));
    return cv::Scalar(c[0], c[1], c[2]);
  };
  for (size_t i = 1; i < est.size(); ++i) {
    cv::line(img, px(est[i - 1].pose.translation), px(est[i].pose.translation), colour_of(err[i]), 3, cv::LINE_AA);
  }
  // Colour bar of the estimate's error.
  const int cb_x = left + w + 30, cb_h = std::min(h, 300);
  for (int v = 0; v < cb_h; ++v) {
    cv::line(img, {cb_x, top + cb_h - v}, {cb_x + 20, top + cb_h - v}, colour_of(top_err * v / cb_h), 1);
  }
  cv::rectangle(img, {cb_x, top}, {cb_x + 20, top + cb_h}, black, 1);
  char label[160];
  std::snprintf(label, sizeof label, "%.1f cm", 100 * top_err);
  cv::putText(img, label, {cb_x + 25, top + 10}, font, 0.45, black, 1, cv::LINE_AA);
  cv::putText(img, "0", {cb_x + 25, top + cb_h}, font, 0.45, black, 1, cv::LINE_AA);
  cv::putText(img, "error", {cb_x - 5, top + cb_h + 20}, font, 0.45, black, 1, cv::LINE_AA);
  std::snprintf(label, sizeof label, "%zu spheres, %d loop-closure edges (orange), ground truth (black), estimate by error",
                g.spheres.size(), loops);
  cv::putText(img, label, {left, 25}, font, 0.55, black, 1, cv::LINE_AA);
  if (!cv::imwrite(out.string(), img)) return absl::UnavailableError("cannot write " + out.string());
  return absl::OkStatus();
}

// Real query images (top, labelled with their frame) and the views synthesised from the two
// nearest map spheres at the estimated poses (bottom, labelled with their mean grey difference).
Status DrawViews(mapstore::MapStore& store, const localizer::Run& query, const std::vector<localizer::TimedPose>& est,
                 const fs::path& out, double* mean_error) {
  std::vector<cv::Mat> columns;
  double err_sum = 0;
  int err_n = 0;
  if (est.empty()) return absl::FailedPreconditionError("views: no estimated pose to draw");
  for (double q : {0.15, 0.5, 0.85}) {
    const size_t e = std::min(est.size() - 1, static_cast<size_t>(q * est.size()));
    // The run's frame of this estimate (by stamp: a trajectory may leave frames out).
    size_t i = 0;
    for (size_t k = 1; k < query.frames.size(); ++k) {
      if (std::abs(query.frames[k].stamp - est[e].stamp) < std::abs(query.frames[i].stamp - est[e].stamp)) i = k;
    }
    if (query.frames.empty() || std::abs(query.frames[i].stamp - est[e].stamp) > 0.02) {
      return absl::InvalidArgumentError("views: no frame of the run at the estimate's stamp");
    }
    const SE3d T = SE3d::FromPose(est[e].pose);
    SM_ASSIGN_OR_RETURN(localizer::RenderedView v, localizer::RenderViewFromMap(store, query.intrinsics.camera, T));
    SM_ASSIGN_OR_RETURN(ImageU8 real, LoadRgb(query.frames[i].rgb));
    // Mean absolute difference where the view has content: this column's, and the total's.
    double sum = 0;
    int n = 0;
    for (size_t p = 0; p < v.depth.data.size(); ++p) {
      if (v.depth.data[p] <= 0) continue;
      for (int c = 0; c < 3; ++c) sum += std::abs(int(v.rgb.data[p * 3 + c]) - int(real.data[p * 3 + c]));
      n += 3;
    }
    err_sum += sum;
    err_n += n;
    const double err_here = n ? sum / n : 0.0;
    cv::Mat a(real.height, real.width, CV_8UC3, real.data.data()), b(v.rgb.height, v.rgb.width, CV_8UC3, v.rgb.data.data());
    cv::Mat col;
    cv::vconcat(a, b, col);
    cv::cvtColor(col, col, cv::COLOR_RGB2BGR);
    // Which row is which, and of which frame.
    char label[96];
    std::snprintf(label, sizeof label, "real, frame %zu", i);
    auto put = [&](const char* text, int y) {
      cv::putText(col, text, {8, y}, cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
      cv::putText(col, text, {8, y}, cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    };
    put(label, 22);
    std::snprintf(label, sizeof label, "synthesised at the estimate, |diff| %.1f", err_here);
    put(label, real.height + 22);
    columns.push_back(col.clone());
  }
  cv::Mat all;
  cv::hconcat(columns, all);
  *mean_error = err_n ? err_sum / err_n : 0;
  if (!cv::imwrite(out.string(), all)) return absl::UnavailableError("cannot write " + out.string());
  return absl::OkStatus();
}

}  // namespace spheremap::cli
