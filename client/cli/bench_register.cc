// spheremap bench-register: the online loop's speed in the paper's configuration (6.1, 6.3.3): an
// 800x600 pinhole current image against a 2048x1024 sphere, 60,000 salient pixels, 3 levels,
// 3/5/8 iterations from coarse to fine (the library defaults: 60,000 / 15,000 / 3,750 points per
// level, early stop on a small update). Reported per registration including the current image's
// pyramid, with the time split.

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <chrono>

#include "cli_util.h"
#include "commands.h"
#include "localizer/registration.h"
#include "localizer/synth/world.h"

namespace spheremap::cli {

int RunBenchRegister(int argc, char** argv) {
  CLI::App app{"Speed of one registration in the paper's configuration: 800x600 pinhole against a 2048x1024\n"
               "sphere, 60,000 salient pixels, 3 levels, 3/5/8 iterations from coarse to fine."};
  app.name("spheremap bench-register");
  int reps = 30, sphere_width = 2048, points = 60000;
  std::vector<size_t> per_level;
  std::vector<int> iterations;
  size_t candidates = 0;
  CommonFlags flags;
  app.add_option("--reps", reps, "registrations measured")->capture_default_str();
  app.add_option("--sphere-width", sphere_width, "reference sphere width")->capture_default_str();
  app.add_option("--points", points, "salient pixels at full resolution")->capture_default_str();
  app.add_option("--candidates", candidates, "length of the sphere's saliency order (default 8 x --points)");
  app.add_option("--points-per-level", per_level, "salient pixels per level, finest first (default: the library's)");
  app.add_option("--iterations", iterations, "iterations per level, finest first (default: the library's, the paper's 3/5/8 coarse to fine)");
  AddCommonFlags(app, &flags, "print JSON on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  using Clock = std::chrono::steady_clock;
  const auto world = localizer::synth::World::Generate({});
  const Pose sphere_pose = world->VehiclePose(60, 3, 2.2);
  const Pose cam_pose = world->VehiclePose(60.5, 2.5, 1.5, 0.02);
  const CameraModel sphere = CameraModel::Equirectangular(sphere_width, sphere_width / 2);
  const CameraModel pin = CameraModel::Pinhole(800, 600, 600, 600, 399.5, 299.5);
  const auto rs = world->Render(sphere_pose, sphere, {});
  const auto rc = world->Render(cam_pose, pin, {});
  localizer::ReferenceOptions ro;
  // The sphere keeps a long saliency order, so that the pinhole's view (a sixth of the sphere)
  // still holds `points` salient pixels to choose from.
  ro.max_salient = {candidates > 0 ? candidates : size_t(points) * 8};
  ro.salient_points = 0;
  auto prepared = localizer::PrepareReference(rs.rgb, rs.depth, sphere, ro);
  if (!prepared.ok()) return Fail(prepared.status(), "bench-register");
  localizer::RegistrationOptions o;
  if (!per_level.empty()) {
    o.max_points = per_level;
  } else {
    // The library's per-level budget, scaled so that level 0 holds --points.
    const double f = double(points) / double(o.max_points[0]);
    for (size_t& m : o.max_points) m = size_t(std::lround(m * f));
  }
  if (!iterations.empty()) o.iterations = iterations;
  auto ref = localizer::RegistrationReference::FromPrepared(*prepared);
  if (!ref.ok()) return Fail(ref.status(), "bench-register");
  const SE3d truth = SE3d::FromPose(cam_pose).inverse() * SE3d::FromPose(sphere_pose);
  const SE3d init = truth * SE3d::exp((SE3d::Tangent() << 0.03, -0.02, 0.04, 0.01, -0.008, 0.01).finished());
  struct Run {
    double ms = 0, pyramid = 0, warp = 0, robust = 0, acc = 0, solve = 0, err_t = 0, iterations = 0;
    size_t used = 0;
    int converged = 0;
  };
  auto measure = [&](int threads) {
    Run out;
    o.threads = threads;
    for (int i = 0; i < reps; ++i) {
      const auto t0 = Clock::now();
      auto cur = localizer::CurrentFrame::Build(rc.rgb, pin, 3);
      const auto t1 = Clock::now();
      const auto r = localizer::Register(*ref, *cur, init, o);
      const auto t2 = Clock::now();
      out.pyramid += std::chrono::duration<double, std::milli>(t1 - t0).count() / reps;
      out.ms += std::chrono::duration<double, std::milli>(t2 - t0).count() / reps;
      out.warp += r.warp_ms / reps;
      out.robust += r.robust_ms / reps;
      out.acc += r.accumulate_ms / reps;
      out.solve += r.solve_ms / reps;
      for (int n : r.iterations) out.iterations += double(n) / reps;
      out.converged += r.converged();
      out.err_t = (r.T_cur_ref.inverse() * truth).translation().norm();
      out.used = r.num_valid;
    }
    return out;
  };
  const Run one = measure(1), two = measure(2);
  auto split = [](const Run& r) {
    return nlohmann::json{{"pyramid_and_gradients", r.pyramid}, {"warp", r.warp}, {"median_mad", r.robust},
                          {"accumulate", r.acc}, {"solve", r.solve}};
  };
  nlohmann::json j = {{"pixels", one.used},
                      {"salient_candidates_per_level", {ref->levels()[0].size(), ref->levels()[1].size(), ref->levels()[2].size()}},
                      {"levels", 3},
                      {"reps", reps},
                      {"ms_1thread", one.ms},
                      {"hz_1thread", 1000.0 / one.ms},
                      {"ms_2threads", two.ms},
                      {"hz_2threads", 1000.0 / two.ms},
                      {"split_ms_1thread", split(one)},
                      {"split_ms_2threads", split(two)},
                      {"iterations", one.iterations},
                      {"converged", one.converged + two.converged},
                      {"final_translation_error_m", one.err_t}};
  const double ms = one.ms;
  spdlog::info("bench-register: {:.2f} ms per registration ({:.0f} Hz, 1 thread), {} points used at full resolution",
               ms, 1000.0 / ms, one.used);
  if (flags.json) PrintJson(j);
  return 0;
}

}  // namespace spheremap::cli
