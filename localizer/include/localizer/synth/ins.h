#pragma once
// A simulated GNSS-aided INS: what a vehicle's navigation unit reports of its pose along a
// ground-truth trajectory, for the map builder's priors (roll and pitch: gravity; position: GNSS)
// in place of the ground truth itself. Each error axis is the sum of
//   - a bias, drawn once per run (mounting and calibration residuals),
//   - a first-order Gauss-Markov process of stationary sigma `markov_sigma` and correlation time
//     `markov_tau_s` (the aided filter's drift: slow, bounded),
//   - white noise of sigma `white_sigma` per sample.
// Attitude errors are small rotations about the map frame's axes (z up: x and y tilt the unit,
// z turns its heading), applied before the true rotation; position errors are along x, y
// (horizontal) and z (vertical). The defaults are a mid-grade automotive unit (a MEMS IMU with
// single-antenna dual-frequency GNSS, no RTK): roll/pitch 0.04 deg RMS, heading 0.14 deg,
// horizontal 0.9 m per axis, vertical 1.6 m (docs/MAPPING.md).
// Thread-safety: a free function, deterministic for a seed.

#include <cstdint>
#include <vector>

#include "core/status.h"
#include "localizer/run_io.h"

namespace spheremap::localizer::synth {

struct InsErrorModel {
  double bias_sigma = 0;
  double markov_sigma = 0;
  double markov_tau_s = 100;
  double white_sigma = 0;
  // The RMS of the sum (what a datasheet's accuracy line states).
  double Rms() const;
};

struct InsOptions {
  InsErrorModel tilt = {0.02 * 0.0174532925, 0.03 * 0.0174532925, 100, 0.01 * 0.0174532925};     // radians, per axis
  InsErrorModel heading = {0.10 * 0.0174532925, 0.10 * 0.0174532925, 100, 0.02 * 0.0174532925};  // radians
  InsErrorModel horizontal = {0.3, 0.8, 60, 0.2};  // metres, per axis
  InsErrorModel vertical = {0.5, 1.5, 60, 0.4};    // metres
  uint32_t seed = 7;
};

// The INS poses at the truth's stamps (increasing; InvalidArgument otherwise, or for an invalid
// model: a negative sigma, a correlation time <= 0).
Result<std::vector<TimedPose>> SimulateIns(const std::vector<TimedPose>& truth, const InsOptions& options = {});

}  // namespace spheremap::localizer::synth
