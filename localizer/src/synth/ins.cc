#include "localizer/synth/ins.h"

#include <cmath>
#include <random>
#include <string>

#include "core/se3.h"

namespace spheremap::localizer::synth {
namespace {

// One error axis along the stamps.
class ErrorProcess {
 public:
  ErrorProcess(const InsErrorModel& m, std::mt19937& rng) : m_(m), rng_(rng) {
    bias_ = m_.bias_sigma * unit_(rng_);
    markov_ = m_.markov_sigma * unit_(rng_);  // stationary from the start
  }
  double Next(double dt) {
    // Exact discretisation of dx = -x / tau dt + q dW with stationary sigma markov_sigma.
    const double phi = std::exp(-std::max(0.0, dt) / m_.markov_tau_s);
    markov_ = phi * markov_ + m_.markov_sigma * std::sqrt(1 - phi * phi) * unit_(rng_);
    return bias_ + markov_ + m_.white_sigma * unit_(rng_);
  }

 private:
  InsErrorModel m_;
  std::mt19937& rng_;
  std::normal_distribution<double> unit_{0.0, 1.0};
  double bias_ = 0, markov_ = 0;
};

Status Check(const InsErrorModel& m, const char* name) {
  if (!(m.bias_sigma >= 0) || !(m.markov_sigma >= 0) || !(m.white_sigma >= 0) || !(m.markov_tau_s > 0)) {
    return absl::InvalidArgumentError(std::string("ins: the ") + name +
                                      " error model needs sigmas >= 0 and a correlation time > 0");
  }
  return absl::OkStatus();
}

}  // namespace

double InsErrorModel::Rms() const {
  return std::sqrt(bias_sigma * bias_sigma + markov_sigma * markov_sigma + white_sigma * white_sigma);
}

Result<std::vector<TimedPose>> SimulateIns(const std::vector<TimedPose>& truth, const InsOptions& o) {
  SM_RETURN_IF_ERROR(Check(o.tilt, "tilt"));
  SM_RETURN_IF_ERROR(Check(o.heading, "heading"));
  SM_RETURN_IF_ERROR(Check(o.horizontal, "horizontal"));
  SM_RETURN_IF_ERROR(Check(o.vertical, "vertical"));
  for (size_t i = 1; i < truth.size(); ++i) {
    if (!(truth[i].stamp > truth[i - 1].stamp)) {
      return absl::InvalidArgumentError("ins: the trajectory's stamps must increase (at " + std::to_string(i) + ")");
    }
  }
  std::mt19937 rng(o.seed);
  ErrorProcess roll(o.tilt, rng), pitch(o.tilt, rng), yaw(o.heading, rng);
  ErrorProcess ex(o.horizontal, rng), ey(o.horizontal, rng), ez(o.vertical, rng);
  std::vector<TimedPose> out;
  out.reserve(truth.size());
  double last = truth.empty() ? 0 : truth[0].stamp;
  for (const TimedPose& t : truth) {
    const double dt = t.stamp - last;
    last = t.stamp;
    const Eigen::Vector3d dr(roll.Next(dt), pitch.Next(dt), yaw.Next(dt));
    const Eigen::Vector3d dp(ex.Next(dt), ey.Next(dt), ez.Next(dt));
    TimedPose p = t;
    p.pose.rotation = (SE3d::ExpSO3(dr) * t.pose.rotation).normalized();
    p.pose.translation = t.pose.translation + dp;
    out.push_back(p);
  }
  return out;
}

}  // namespace spheremap::localizer::synth
