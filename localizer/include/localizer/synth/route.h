#pragma once
// A drivable path in the synthetic city: straight segments joined by circular fillets, sampled by
// arc length. Headings are in the world x-y plane (0 = +x, pi/2 = +y).

#include <vector>

#include <Eigen/Core>

namespace spheremap::localizer::synth {

struct RouteSample {
  Eigen::Vector2d position = Eigen::Vector2d::Zero();  // on the centreline
  double heading = 0;                                   // radians
  Eigen::Vector2d right() const { return {std::sin(heading), -std::cos(heading)}; }
  Eigen::Vector2d forward() const { return {std::cos(heading), std::sin(heading)}; }
};

class Route {
 public:
  // A closed loop through `corners` (in order), corners rounded with radius `fillet_radius`.
  static Route Loop(const std::vector<Eigen::Vector2d>& corners, double fillet_radius);

  double loop_length() const { return length_; }
  // Sample at arc length s; s wraps around the loop (any real s is valid).
  RouteSample At(double s) const;
  // Point at lateral offset `offset` to the right of the centreline.
  Eigen::Vector2d AtOffset(double s, double offset) const;

 private:
  struct Piece {
    double s0, len;
    bool arc;
    Eigen::Vector2d a;   // start point (line) or centre (arc)
    double heading0;     // line heading, or arc start heading
    double radius;       // arc
    double turn;         // +1 left, -1 right (arc)
  };
  std::vector<Piece> pieces_;
  double length_ = 0;
};

}  // namespace spheremap::localizer::synth
