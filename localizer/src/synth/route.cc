#include "localizer/synth/route.h"

#include <cmath>

namespace spheremap::localizer::synth {

Route Route::Loop(const std::vector<Eigen::Vector2d>& c, double R) {
  Route r;
  const size_t n = c.size();
  // For each corner: the tangent points of its fillet.
  std::vector<Eigen::Vector2d> in(n), out(n);
  std::vector<double> h_in(n), turn(n), angle(n);
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector2d p = c[(i + n - 1) % n], q = c[i], nx = c[(i + 1) % n];
    const Eigen::Vector2d d0 = (q - p).normalized(), d1 = (nx - q).normalized();
    const double cross = d0.x() * d1.y() - d0.y() * d1.x();
    const double a = std::acos(std::clamp(d0.dot(d1), -1.0, 1.0));  // turning angle
    const double cut = R * std::tan(a / 2);
    in[i] = q - d0 * cut;
    out[i] = q + d1 * cut;
    h_in[i] = std::atan2(d0.y(), d0.x());
    turn[i] = cross >= 0 ? 1.0 : -1.0;
    angle[i] = a;
  }
  double s = 0;
  for (size_t i = 0; i < n; ++i) {
    const size_t j = (i + 1) % n;
    // Arc of corner i, then the straight from out[i] to in[j].
    Piece arc;
    arc.s0 = s;
    arc.arc = true;
    arc.radius = R;
    arc.turn = turn[i];
    arc.heading0 = h_in[i];
    const Eigen::Vector2d left(-std::sin(h_in[i]), std::cos(h_in[i]));
    arc.a = in[i] + left * (R * turn[i]);
    arc.len = R * angle[i];
    r.pieces_.push_back(arc);
    s += arc.len;
    Piece line;
    line.s0 = s;
    line.arc = false;
    line.a = out[i];
    const Eigen::Vector2d d = in[j] - out[i];
    line.heading0 = std::atan2(d.y(), d.x());
    line.len = d.norm();
    line.radius = 0;
    line.turn = 0;
    r.pieces_.push_back(line);
    s += line.len;
  }
  r.length_ = s;
  return r;
}

RouteSample Route::At(double s) const {
  s = std::fmod(s, length_);
  if (s < 0) s += length_;
  size_t lo = 0, hi = pieces_.size() - 1;
  while (lo < hi) {
    const size_t mid = (lo + hi + 1) / 2;
    if (pieces_[mid].s0 <= s) lo = mid; else hi = mid - 1;
  }
  const Piece& p = pieces_[lo];
  const double u = s - p.s0;
  RouteSample out;
  if (!p.arc) {
    out.heading = p.heading0;
    out.position = p.a + u * Eigen::Vector2d(std::cos(p.heading0), std::sin(p.heading0));
  } else {
    out.heading = p.heading0 + p.turn * u / p.radius;
    // The centre is to the turning side; the vehicle is at centre - turn * radius * left(heading).
    const Eigen::Vector2d left(-std::sin(out.heading), std::cos(out.heading));
    out.position = p.a - left * (p.radius * p.turn);
  }
  return out;
}

Eigen::Vector2d Route::AtOffset(double s, double offset) const {
  const RouteSample r = At(s);
  return r.position + offset * r.right();
}

}  // namespace spheremap::localizer::synth
