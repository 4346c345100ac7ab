// spheremap eval --gt GT.txt --est EST.txt [--json]

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <cstdio>

#include "cli_util.h"
#include "commands.h"
#include "localizer/eval.h"

namespace spheremap::cli {

nlohmann::json ErrorsJson(const localizer::TrajectoryErrors& e) {
  return {{"matched", e.matched},
          {"ate_rmse_m", e.ate_m.rmse},
          {"ate_median_m", e.ate_m.median},
          {"ate_max_m", e.ate_m.max},
          {"ate_rot_rmse_deg", e.ate_rot_deg.rmse},
          {"rpe_trans_rmse_m", e.rpe_trans_m.rmse},
          {"rpe_trans_median_m", e.rpe_trans_m.median},
          {"rpe_trans_max_m", e.rpe_trans_m.max},
          {"rpe_rot_rmse_deg", e.rpe_rot_deg.rmse},
          {"rpe_rot_median_deg", e.rpe_rot_deg.median},
          {"rpe_pairs", e.rpe_trans_m.count}};
}

int RunEval(int argc, char** argv) {
  CLI::App app{"ATE and RPE of a trajectory against ground truth, as the TUM RGB-D benchmark defines them\n"
               "(time stamps associated within --max-dt, ATE after rigid alignment, RPE over --delta frames)."};
  app.name("spheremap eval");
  std::string gt_path, est_path;
  localizer::EvalOptions o;
  bool no_align = false;
  CommonFlags flags;
  app.add_option("--gt", gt_path, "ground-truth TUM trajectory")->required();
  app.add_option("--est", est_path, "estimated TUM trajectory")->required();
  app.add_option("--delta", o.delta, "RPE delta in associated frames")->capture_default_str();
  app.add_option("--max-dt", o.max_time_difference, "association window (s)")->capture_default_str();
  app.add_flag("--no-align", no_align, "ATE without the rigid alignment");
  AddCommonFlags(app, &flags, "print JSON on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  o.align = !no_align;
  auto gt = localizer::ReadTumTrajectory(gt_path);
  if (!gt.ok()) return Fail(gt.status(), "eval");
  auto est = localizer::ReadTumTrajectory(est_path);
  if (!est.ok()) return Fail(est.status(), "eval");
  auto e = localizer::EvaluateTrajectory(*gt, *est, o);
  if (!e.ok()) return Fail(e.status(), "eval");
  // Which ATE this is: after a rigid alignment (the TUM benchmark's) by default, or in the ground
  // truth's own frame (--no-align: what `localize` reports, its map frame being that frame).
  const char* alignment = o.align ? "rigid" : "none";
  if (flags.json) {
    nlohmann::json j = ErrorsJson(*e);
    j["ate_alignment"] = alignment;
    PrintJson(j);
  } else {
    std::printf("matched      %zu poses\n", e->matched);
    std::printf("ATE          rmse %.4f m  median %.4f m  max %.4f m  (rotation rmse %.3f deg; %s)\n", e->ate_m.rmse,
                e->ate_m.median, e->ate_m.max, e->ate_rot_deg.rmse,
                o.align ? "after rigid alignment; --no-align for localize's figure" : "no alignment, as localize");
    std::printf("RPE (d=%d)    trans rmse %.4f m  median %.4f m   rot rmse %.3f deg  median %.3f deg\n", o.delta,
                e->rpe_trans_m.rmse, e->rpe_trans_m.median, e->rpe_rot_deg.rmse, e->rpe_rot_deg.median);
  }
  return 0;
}

}  // namespace spheremap::cli
