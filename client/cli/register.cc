// spheremap register --ref A --cur B [--init POSE | --init-gt] [--json]
// A and B name a frame of a run (RUN_DIR:INDEX) or a sphere of a map (MAP.db:ID).

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <sstream>

#include "core/image_io.h"
#include "cli_util.h"
#include "commands.h"
#include "localizer/registration.h"
#include "localizer/eval.h"
#include "localizer/run_io.h"
#include "mapstore/map_store.h"

namespace spheremap::cli {
namespace {

struct Source {
  localizer::PreparedSphere prepared;  // the reference side (built or read)
  ImageU8 image;                       // the current side
  CameraModel camera;
  std::optional<Pose> pose;            // T_world_frame when known
};

Result<Source> LoadSource(const std::string& spec, int levels) {
  const auto colon = spec.rfind(':');
  if (colon == std::string::npos) return absl::InvalidArgumentError("'" + spec + "': expected RUN_DIR:INDEX or MAP.db:ID");
  const std::string path = spec.substr(0, colon);
  long index = -1;
  try {
    index = std::stol(spec.substr(colon + 1));
  } catch (...) {
    return absl::InvalidArgumentError("'" + spec + "': the part after ':' must be a number");
  }
  Source s;
  if (std::filesystem::is_regular_file(path)) {
    SM_ASSIGN_OR_RETURN(auto store, OpenExistingMap(path));
    SM_ASSIGN_OR_RETURN(SphereHeader h, store->GetSphereHeader(index));
    SM_ASSIGN_OR_RETURN(s.prepared, localizer::ReadPreparedSphere(*store, index));
    s.image = s.prepared.levels[0].intensity;
    s.camera = h.camera;
    s.pose = h.pose;
    return s;
  }
  SM_ASSIGN_OR_RETURN(localizer::Run run, localizer::OpenRun(path));
  if (index < 0 || index >= static_cast<long>(run.frames.size())) {
    return absl::InvalidArgumentError("'" + spec + "': the run has " + std::to_string(run.frames.size()) + " frames");
  }
  const auto& f = run.frames[index];
  SM_ASSIGN_OR_RETURN(s.image, LoadRgb(f.rgb));
  s.camera = run.intrinsics.camera;
  s.pose = f.ground_truth;
  if (!f.depth.empty()) {
    SM_ASSIGN_OR_RETURN(ImageF depth, LoadDepth(f.depth, run.intrinsics.depth_scale));
    localizer::ReferenceOptions ro;
    ro.levels = levels;
    ro.salient_points = 0;
    SM_ASSIGN_OR_RETURN(s.prepared, localizer::PrepareReference(s.image, depth, s.camera, ro));
  }
  return s;
}

}  // namespace

int RunRegister(int argc, char** argv) {
  CLI::App app{"One registration of a current image or sphere (--cur) against a reference sphere or key-frame\n"
               "(--ref), each given as RUN_DIR:INDEX (a frame of a run) or MAP.db:ID (a sphere of a map).\n"
               "Prints the status, T_cur_ref and the residual statistics; with both poses known, the error."};
  app.name("spheremap register");
  std::string ref_spec, ref2_spec, cur_spec, init_str;
  int levels = 3;
  bool init_gt = false;
  CommonFlags flags;
  localizer::RegistrationOptions o;
  app.add_option("--ref", ref_spec, "reference: RUN_DIR:INDEX or MAP.db:ID")->required();
  app.add_option("--cur", cur_spec, "current: RUN_DIR:INDEX or MAP.db:ID")->required();
  app.add_option("--ref2", ref2_spec, "a second reference with a known pose (two-sphere mode, 5.1.3)");
  bool shared_statistics = false;
  app.add_flag("--shared-statistics", shared_statistics, "one robust scale and brightness model for all references");
  app.add_option("--init", init_str, "initial T_cur_ref as 'tx ty tz qx qy qz qw' (default: identity)");
  app.add_flag("--init-gt", init_gt, "start from the known poses (for debugging a map)");
  app.add_option("--levels", levels, "pyramid levels of a reference built from a run frame")->capture_default_str();
  app.add_flag("--affine", o.affine_brightness, "fit a brightness gain and bias");
  app.add_option("--iterations", o.iterations, "iterations per level, finest first")->capture_default_str();
  app.add_option("--rotation-iterations", o.rotation_iterations, "rotation-only iterations at the coarsest level")
      ->capture_default_str();
  bool tukey = false;
  app.add_flag("--tukey", tukey, "Tukey loss (default Huber)");
  app.add_option("--threads", o.threads, "threads")->capture_default_str();
  AddCommonFlags(app, &flags, "print JSON on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  if (tukey) o.loss = localizer::RobustLoss::kTukey;
  SetupLogging(flags);
  o.per_reference_statistics = !shared_statistics;
  auto ref = LoadSource(ref_spec, levels);
  if (!ref.ok()) return Fail(ref.status(), "register --ref");
  if (ref->prepared.levels.empty()) return Fail(absl::InvalidArgumentError("the reference has no depth"), "register");
  auto cur = LoadSource(cur_spec, levels);
  if (!cur.ok()) return Fail(cur.status(), "register --cur");
  std::optional<SE3d> truth;
  if (ref->pose && cur->pose) truth = SE3d::FromPose(*cur->pose).inverse() * SE3d::FromPose(*ref->pose);
  SE3d init;
  if (!init_str.empty()) {
    auto p = ParsePoseArg(init_str, "--init");
    if (!p.ok()) return Fail(p.status(), "register");
    init = SE3d::FromPose(*p);
  } else if (init_gt) {
    if (!truth) return Fail(absl::InvalidArgumentError("--init-gt: a pose of --ref or --cur is unknown"), "register");
    init = *truth;
  }
  const int nlev = static_cast<int>(ref->prepared.levels.size());
  auto ref_reg = localizer::RegistrationReference::FromPrepared(ref->prepared);
  if (!ref_reg.ok()) return Fail(ref_reg.status(), "register");
  auto frame = localizer::CurrentFrame::Build(cur->image, cur->camera, nlev);
  if (!frame.ok()) return Fail(frame.status(), "register");
  std::optional<Source> ref2;
  std::optional<localizer::RegistrationReference> ref2_reg;
  if (!ref2_spec.empty()) {
    auto r2 = LoadSource(ref2_spec, levels);
    if (!r2.ok()) return Fail(r2.status(), "register --ref2");
    if (!r2->pose || !ref->pose) return Fail(absl::InvalidArgumentError("--ref2 needs both references' poses"), "register");
    auto reg2 = localizer::RegistrationReference::FromPrepared(r2->prepared);
    if (!reg2.ok()) return Fail(reg2.status(), "register --ref2");
    ref2 = std::move(*r2);
    ref2_reg = std::move(*reg2);
  }
  const auto r = ref2_reg ? localizer::RegisterMulti({{&*ref_reg, SE3d()},
                                                      {&*ref2_reg, SE3d::FromPose(*ref->pose).inverse() * SE3d::FromPose(*ref2->pose)}},
                                                     {{&*frame, SE3d()}}, init, o)
                          : localizer::Register(*ref_reg, *frame, init, o);
  const Pose T = r.T_cur_ref.ToPose();
  nlohmann::json j = {{"status", localizer::RegistrationStatusName(r.status)},
                      {"message", r.message},
                      {"T_cur_ref", {T.translation.x(), T.translation.y(), T.translation.z(), T.rotation.x(),
                                     T.rotation.y(), T.rotation.z(), T.rotation.w()}},
                      {"iterations", r.iterations},
                      {"num_valid", r.num_valid},
                      {"residual_mad", r.residual_mad},
                      {"inlier_ratio", r.inlier_ratio},
                      {"sigma_translation_m", std::sqrt(r.covariance.diagonal().head<3>().sum())},
                      {"gain", r.gain},
                      {"bias", r.bias}};
  if (truth) {
    const localizer::PoseError err = localizer::PoseErrorOf(*truth, r.T_cur_ref);
    j["error_translation_m"] = err.translation_m;
    j["error_rotation_deg"] = err.rotation_deg;
  }
  if (flags.json) {
    PrintJson(j);
  } else {
    std::printf("status       %s%s%s\n", j["status"].get<std::string>().c_str(), r.message.empty() ? "" : ": ",
                r.message.c_str());
    std::printf("T_cur_ref    %.6f %.6f %.6f  %.6f %.6f %.6f %.6f\n", T.translation.x(), T.translation.y(),
                T.translation.z(), T.rotation.x(), T.rotation.y(), T.rotation.z(), T.rotation.w());
    std::printf("points       %zu usable, inliers %.1f%%, residual MAD %.2f\n", r.num_valid, 100 * r.inlier_ratio,
                r.residual_mad);
    if (truth) {
      std::printf("error        %.4f m, %.4f deg (against the known poses)\n", j["error_translation_m"].get<double>(),
                  j["error_rotation_deg"].get<double>());
    }
  }
  return r.status == localizer::RegistrationStatus::kFailed ? 1 : 0;
}

}  // namespace spheremap::cli
