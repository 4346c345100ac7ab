#include "localizer/tracking/tracker.h"

#include <algorithm>
#include <cstdio>
#include <chrono>
#include <thread>
#include <deque>

#include "core/image_io.h"
#include "core/image.h"
#include "localizer/reference.h"
#include "look_ahead_thread.h"

namespace spheremap::localizer {

namespace {
using Clock = std::chrono::steady_clock;
double MsSince(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

Status Where(const Status& st, const std::string& what, size_t frame) {
  return Status(st.code(), what + " of frame " + std::to_string(frame) + ": " + std::string(st.message()));
}
}  // namespace

struct Tracker::State {
  State(const Run& r, ReferenceSource& s, const Pose& init, const TrackerOptions& options)
      : run(r), source(s), o(options), cam(r.intrinsics.camera), use_vo(options.vo),
        odometry(!options.vo && options.odometry && !r.frames[0].depth.empty()), T_world_cam(SE3d::FromPose(init)),
        last_sure(init.translation), init_pose(init) {}

  // Images of one frame, loaded (and their pyramids built) ahead of its registration.
  struct Loaded {
    Status status;
    FrameImage image;
    ImageF depth;
    ImageU8 grey, grey_right;
    std::optional<CurrentFrame> frame, right;
    double decode_ms = 0;  // image decoding (+ pyramids without VO)
  };
  // A frame as a relocaliser takes it: its image and encoded bytes, and its depth when loaded
  // (RGB-D runs: the verification registers the depth too, MapRelocaliseOptions::depth_weight).
  static FrameView QueryOf(const Loaded& cur) {
    FrameView v(cur.image);
    if (!cur.depth.empty()) v.depth = &cur.depth;
    return v;
  }
  // The second core's share of a frame, run while the first registers it: preparing the frame as
  // the next frame's odometry reference (pyramid, saliency order, reference Jacobians), then
  // loading the next frame.
  struct Ahead {
    std::optional<RegistrationReference> reference;
    Loaded next;
    double odometry_ms = 0, load_ms = 0;
  };
  // One frame on its way through the steps.
  struct Step {
    size_t i = 0;
    double dt = 0;
    SE3d predicted;
    bool have_prior = false;
    std::optional<SE3d> vo_pose;  // this frame's, when VO tracked it
    bool correct = false;         // registered against the map this frame
    SE3d estimate;
    bool accepted = false;
    bool counted_agreement = false;  // this frame's correction counted towards re-anchoring
    TrackedFrame fr;
  };

  Status Validate() const;
  Status WaitForFirstReferences();
  // The first frame failed on fewer spheres than TrackerOptions::spheres: waits up to
  // first_spheres_wait_s for another; true when one came (the frame is registered again).
  bool WaitForMoreFirstSpheres();
  Status BuildPyramids(Loaded* l) const;
  Status LoadInto(size_t i, Loaded* l) const;
  Loaded Load(size_t i) const;
  Ahead LookAhead(size_t i, const Loaded& current, size_t frames) const;
  Status Predict(const Loaded& cur, Step* s);
  Status FuseVo(const Loaded& cur, Step* s);
  Status Correct(Loaded& cur, Step* s);
  RegistrationResult Register(const Loaded& cur, const Step& s,
                              const std::vector<std::shared_ptr<const ReadySphere>>& refs, TrackedFrame* fr,
                              SE3d* pose) const;
  bool Implausible(const RegistrationResult& r) const;
  void Gate(const RegistrationResult& r, const SE3d& candidate, Step* s);
  bool Reanchor(const SE3d& candidate, Step* s);
  void CountLoss(Step* s);
  void Relocalise(const Loaded& cur, Step* s);
  void Observe(const Loaded& cur, const Step& s) const;
  void Advance(Ahead a, Step* s, double stamp);

  const Run& run;
  ReferenceSource& source;
  const TrackerOptions o;
  const CameraModel& cam;
  const bool use_vo;
  const bool odometry;  // the previous RGB-D frame is a reference (no VO, runs with depth)
  std::optional<StereoVo> vo;
  SE3d T_world_cam;
  bool had_sphere = true;  // the last correction found a sphere (TrackerOptions::stream_wait_s)
  SE3d velocity_delta;     // T_prev^-1 T_cur of the last step, the motion prior
  double velocity_dt = 0;  // that step's duration (s)
  bool have_velocity = false, last_localised = false;
  int failures_in_a_row = 0;  // map registrations (or frames without VO) that gave no pose
  bool retry_correction = false;
  double driven_since_fix = 0;  // metres predicted since the last map (or relocalised) pose
  // With VO: the pose is anchored to the map until VO loses its tracks or drives farther than
  // max_unanchored_m without a map pose; VO poses that are not anchored are reported lost.
  bool anchored = true;
  bool coarse_fix = false;  // the last fix was a relocalisation: the next correction may move far
  // Not anchored: the corrections in a row that agree so far, and their offset of the VO
  // trajectory (T_world_map-pose * T_world_vo-pose^-1).
  int agreeing = 0;
  SE3d reanchor_offset;
  std::optional<Eigen::Vector3d> last_sure;  // the last map-registered position
  // The typical residual MAD: the median over the last converged frames (0 before any). Not a
  // running mean: the first frame, registered without a motion prior, had twice the tracked
  // frames' MAD on the demo and kept the gate that loose for several frames, long enough to let a
  // wrong minimum through (MAD 22 against a typical 8) at the first change of spheres.
  std::deque<double> recent_mads;
  double typical_mad = 0;
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();  // for the source's prefetching
  std::optional<RegistrationReference> last_frame;
  SE3d T_world_last;
  ReferenceOptions last_options;
  TrackSummary summary;
  double prev_stamp = 0;
  Pose init_pose;
  bool tracked = false;  // Track() ran
};

Status Tracker::State::Validate() const {
  if (run.frames.empty()) return absl::InvalidArgumentError("the run has no frames");
  if (o.stereo && (run.stereo_baseline <= 0 || run.frames[0].right.empty())) {
    return absl::InvalidArgumentError("stereo: the run has no right images or no baseline");
  }
  if (!init_pose.IsValid()) return absl::InvalidArgumentError("the initial pose is not a valid pose");
  if (use_vo) {
    if (run.stereo_baseline <= 0 || run.frames[0].right.empty()) {
      return absl::InvalidArgumentError("vo: stereo visual odometry needs a run with right images and a baseline");
    }
    if (cam.kind != CameraKind::kPinhole) return absl::InvalidArgumentError("vo: the run's camera is not a pinhole");
    if (o.correct_every < 0) return absl::InvalidArgumentError("vo: correct_every must be >= 0");
  }
  if (o.lost_after < 1) return absl::InvalidArgumentError("lost_after must be >= 1");
  if (o.observe_every < 1) return absl::InvalidArgumentError("observe_every must be >= 1");
  if (o.reanchor_agree < 1) return absl::InvalidArgumentError("reanchor_agree must be >= 1");
  if (!(o.max_extrapolation_s >= 0)) return absl::InvalidArgumentError("max_extrapolation_s must be >= 0");
  return absl::OkStatus();
}

Status Tracker::State::WaitForFirstReferences() {
  source.UpdateView(init_pose.rotation);  // first: a source may send its state on the pose
  source.UpdatePose(init_pose.translation, velocity);
  if (!source.WaitUntilReady(init_pose.translation, o.max_distance, o.wait_s)) {
    const Status st = source.status();
    char what[160];
    std::snprintf(what, sizeof what, "no sphere within %g m of the first pose arrived in %g s: is the first pose in the map's frame?",
                  o.max_distance, o.wait_s);
    return st.ok() ? absl::DeadlineExceededError(what) : st;
  }
  return absl::OkStatus();
}

bool Tracker::State::WaitForMoreFirstSpheres() {
  if (o.spheres < 2 || !(o.first_spheres_wait_s > 0)) return false;
  const size_t had = source.Nearest(init_pose.translation, o.spheres, o.max_distance).size();
  if (had >= size_t(o.spheres)) return false;  // it had them all: waiting brings nothing
  const auto until = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                        std::chrono::duration<double>(o.first_spheres_wait_s));
  while (Clock::now() < until && source.status().ok()) {
    if (source.Nearest(init_pose.translation, o.spheres, o.max_distance).size() > had) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

// The registration's pyramids of a loaded frame. Built while loading without VO; with VO only
// for the frames that are registered against the map (on the first core, when needed).
Status Tracker::State::BuildPyramids(Loaded* l) const {
  if (l->frame) return absl::OkStatus();
  SM_ASSIGN_OR_RETURN(CurrentFrame frame, CurrentFrame::Build(l->grey, cam, o.levels));
  l->frame = std::move(frame);
  if (o.stereo) {
    SM_ASSIGN_OR_RETURN(CurrentFrame right, CurrentFrame::Build(l->grey_right, cam, o.levels));
    l->right = std::move(right);
  }
  return absl::OkStatus();
}

Status Tracker::State::LoadInto(size_t i, Loaded* l) const {
  const RunFrame& f = run.frames[i];
  const auto t_decode = Clock::now();
  auto image = LoadFrameImage(f.rgb);
  if (!image.ok()) return Where(image.status(), "image", i);
  l->grey = ToGrey(image->rgb);
  if (o.stereo || use_vo) {
    if (f.right.empty()) return Where(absl::InvalidArgumentError("no right image"), "right image", i);
    auto r = LoadRgb(f.right);
    if (!r.ok()) return Where(r.status(), "right image", i);
    l->grey_right = ToGrey(*r);
  }
  if (!use_vo) {
    if (Status st = BuildPyramids(l); !st.ok()) return Where(st, "pyramid", i);
  }
  l->decode_ms = MsSince(t_decode);
  if (odometry) {
    auto depth = LoadDepth(f.depth, run.intrinsics.depth_scale);
    if (!depth.ok()) return Where(depth.status(), "depth", i);
    l->depth = std::move(*depth);
  }
  l->image = std::move(*image);
  return absl::OkStatus();
}

Tracker::State::Loaded Tracker::State::Load(size_t i) const {
  Loaded l;
  l.status = LoadInto(i, &l);
  return l;
}

Tracker::State::Ahead Tracker::State::LookAhead(size_t i, const Loaded& current, size_t frames) const {
  Ahead a;
  const auto t_prepare = Clock::now();
  if (odometry) {
    auto prepared = PrepareReference(current.image.rgb, current.depth, cam, last_options);
    if (prepared.ok()) {
      auto ref = RegistrationReference::FromPrepared(*prepared);
      if (ref.ok()) a.reference = std::move(*ref);
    }
  }
  a.odometry_ms = MsSince(t_prepare);
  const auto t_load = Clock::now();
  if (i + 1 < frames) a.next = Load(i + 1);
  a.load_ms = MsSince(t_load);
  return a;
}

// Predict: constant velocity in time, not per frame (a frame that comes after a gap in the stream,
// a sensor dropout, is predicted as far as the vehicle drove meanwhile); VO's motion when it
// tracked the frame.
Status Tracker::State::Predict(const Loaded& cur, Step* s) {
  const RunFrame& f = run.frames[s->i];
  s->dt = std::max(1e-3, f.stamp - prev_stamp);
  s->predicted = T_world_cam;
  if (s->i > 0 && have_velocity) {
    const double scale = velocity_dt > 0 ? std::min(s->dt, o.max_extrapolation_s) / velocity_dt : 1.0;
    s->predicted = T_world_cam * SE3d::exp(scale * velocity_delta.log());
  }
  s->have_prior = have_velocity;
  s->fr.decode_ms = cur.decode_ms;
  if (use_vo) SM_RETURN_IF_ERROR(FuseVo(cur, s));
  s->fr.predicted = s->predicted;
  driven_since_fix += (s->predicted.translation() - T_world_cam.translation()).norm();
  source.UpdateView(s->predicted.unit_quaternion());
  source.UpdatePose(s->predicted.translation(), velocity);
  return absl::OkStatus();
}

// FuseVo: VO on this core (frames in order), while the other decodes the next pair. Its motion
// is the prior when it tracked.
Status Tracker::State::FuseVo(const Loaded& cur, Step* s) {
  const auto t_vo = Clock::now();
  auto tracked_step = vo->Track(cur.grey, cur.grey_right);
  if (!tracked_step.ok()) {
    return Status(tracked_step.status().code(),
                  "stereo VO of frame " + std::to_string(s->i) + ": " + std::string(tracked_step.status().message()));
  }
  const StereoVoStep& step = *tracked_step;
  s->fr.vo_ms = MsSince(t_vo);
  s->fr.vo_inliers = step.inliers;
  s->fr.vo_ok = s->i == 0 || step.ok;
  if (s->fr.vo_ok) s->vo_pose = step.T_world_cur;
  if (s->i > 0 && step.ok) {
    s->predicted = T_world_cam * step.T_prev_cur;
    s->have_prior = true;
  }
  return absl::OkStatus();
}

// A converged registration whose residual MAD is far above the recent frames' is a wrong
// minimum more often than not (5.4's divergence test).
bool Tracker::State::Implausible(const RegistrationResult& x) const {
  return !x.converged() || (typical_mad > 0 && x.residual_mad > o.mad_gate * typical_mad);
}

// Register: the frame against the nearest spheres from the prediction (and the previous frame's
// reference, when there is one). Fills the frame's statistics; returns the registration and its
// pose in the world (T_world_camera) through `pose`.
RegistrationResult Tracker::State::Register(const Loaded& cur, const Step& s,
                                            const std::vector<std::shared_ptr<const ReadySphere>>& refs,
                                            TrackedFrame* fr, SE3d* pose) const {
  const SE3d& predicted = s.predicted;
  const bool vo_prior = use_vo && s.i > 0 && fr->vo_ok;
  const SE3d T_world_first = SE3d::FromPose(refs[0]->header.pose);
  std::vector<ReferenceInput> inputs;
  for (const auto& r : refs) {
    inputs.push_back({&r->reference, T_world_first.inverse() * SE3d::FromPose(r->header.pose)});
    fr->spheres.push_back(r->header.id);
  }
  if (last_frame) inputs.push_back({&*last_frame, T_world_first.inverse() * T_world_last, o.odometry_weight});
  std::vector<CameraInput> cams = {{&*cur.frame, SE3d()}};
  if (cur.right) {
    cams.push_back({&*cur.right, SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(-run.stereo_baseline, 0, 0))});
  }
  // Without a motion prior (the first step, or after a failure) the camera may have moved up
  // to `max_step` metres: try forward offsets and yaws (a turning vehicle; yaw is about the
  // camera's y axis, which points down); every one is registered (below).
  std::vector<SE3d> hypotheses = {predicted};
  bool cold = false;
  if (vo_prior) {
    // VO measured the motion: other guesses only find other minima (a converged wrong one
    // was seen from the previous pose).
  } else if (s.have_prior) {
    // The constant-velocity prior overshoots when a turn ends: then the translation alone
    // (previous orientation), then the previous pose.
    hypotheses.push_back(SE3d(T_world_cam.unit_quaternion(), predicted.translation()));
    hypotheses.push_back(T_world_cam);
  } else {
    cold = true;
    for (double d = 0; d <= o.max_step + 1e-9; d += o.cold_step) {
      for (double yaw : {0.0, -o.cold_yaw, o.cold_yaw}) {
        if (d > 0 || yaw != 0) {
          hypotheses.push_back(predicted * SE3d(Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY())),
                                                Eigen::Vector3d(0, 0, d)));
        }
      }
    }
  }
  // With a prior the first plausible converged result wins (in the order above). Otherwise, and
  // cold (no prior: every hypothesis is tried), the lowest MAD of any result, converged or not,
  // registered again from where it ended when it had not converged: a start 1 m short of the
  // truth can run out of iterations still moving towards it (MAD 9.8) while the start at the
  // previous pose converges on a wrong minimum (MAD 24.8; seed 2's small city, frame 1), and in a
  // turn the prediction runs out of iterations 2 cm from the truth (MAD 8.0) while the previous
  // pose converges 0.65 m short (MAD 15.5).
  RegistrationResult r;
  int tried = 0;
  bool chosen = false;
  for (const SE3d& hypothesis : hypotheses) {
    auto h = RegisterMulti(inputs, cams, hypothesis.inverse() * T_world_first, o.registration);
    ++tried;
    if (h.status == RegistrationStatus::kFailed) continue;
    if (!cold && !Implausible(h)) {
      r = std::move(h);
      chosen = true;
      break;
    }
    if (r.status == RegistrationStatus::kFailed || h.residual_mad < r.residual_mad) r = std::move(h);
  }
  if (!chosen && r.status == RegistrationStatus::kNotConverged) {
    auto h = RegisterMulti(inputs, cams, r.T_cur_ref, o.registration);
    ++tried;
    if (h.status != RegistrationStatus::kFailed && (h.converged() || h.residual_mad <= r.residual_mad)) r = std::move(h);
  }
  // Still no plausible result with two spheres: the map's two spheres may disagree there (a
  // map error of a few centimetres tears the stacked residuals apart). Each sphere alone, from
  // the prediction (cold: from the best result).
  if (refs.size() > 1 && Implausible(r)) {
    // Cold, the prediction is the previous pose: the best result so far is the better start.
    const SE3d start = cold && r.status != RegistrationStatus::kFailed ? r.T_cur_ref : predicted.inverse() * T_world_first;
    for (size_t k = 0; k < refs.size(); ++k) {
      std::vector<ReferenceInput> one = {inputs[k]};
      if (last_frame) one.push_back(inputs.back());
      auto h = RegisterMulti(one, cams, start, o.registration);
      ++tried;
      // A plausible converged result wins, else the lowest MAD (a converged wrong minimum of one
      // sphere, MAD 21, must not beat the pair's not-converged pose, MAD 4.3, 8 cm off).
      const bool better = h.status != RegistrationStatus::kFailed &&
                          (r.status == RegistrationStatus::kFailed ||
                           (Implausible(h) == Implausible(r) ? h.residual_mad < r.residual_mad : !Implausible(h)));
      if (better) {
        r = std::move(h);
        fr->fallback = "sphere " + std::to_string(refs[k]->header.id) + " alone";
      }
    }
  }
  fr->hypotheses = tried;
  fr->residual_mad = r.residual_mad;
  fr->inlier_ratio = r.inlier_ratio;
  fr->points = r.num_valid;
  fr->iterations = r.iterations;
  if (r.converged() && Implausible(r)) fr->rejected = "residual MAD " + std::to_string(r.residual_mad) + " over the gate";
  *pose = T_world_first * r.T_cur_ref.inverse();
  return r;
}

// Correct: waits for the nearest sphere, registers against the nearest ones and gates the result.
Status Tracker::State::Correct(Loaded& cur, Step* s) {
  TrackedFrame& fr = s->fr;
  fr.correction = true;
  if (o.nearest_wait_s > 0) {
    const auto t_sphere = Clock::now();
    source.WaitForNearest(s->predicted.translation(), o.max_distance, o.nearest_wait_s);
    fr.sphere_wait_ms = MsSince(t_sphere);
  }
  auto refs = source.Nearest(s->predicted.translation(), o.spheres, o.max_distance);
  if (refs.empty() && !o.realtime && o.stream_wait_s > 0 && had_sphere && source.status().ok()) {
    const auto t_sphere = Clock::now();
    if (source.WaitUntilReady(s->predicted.translation(), o.max_distance, o.stream_wait_s)) {
      refs = source.Nearest(s->predicted.translation(), o.spheres, o.max_distance);
    }
    fr.sphere_wait_ms += MsSince(t_sphere);
  }
  had_sphere = !refs.empty();
  if (Status st = BuildPyramids(&cur); !st.ok()) return Where(st, "pyramid", s->i);
  if (refs.empty() && !source.status().ok()) {
    const Status st = source.status();
    return Status(st.code(), "the map's references failed at frame " + std::to_string(s->i) + ": " +
                                 std::string(st.message()));
  }
  if (refs.empty()) {
    ++summary.no_sphere;
    fr.status = "no_sphere";
  } else {
    SE3d candidate;
    const RegistrationResult r = Register(cur, *s, refs, &fr, &candidate);
    fr.status = RegistrationStatusName(r.status);
    Gate(r, candidate, s);
    if (s->accepted) {
      s->estimate = candidate;
      if (r.converged()) ++summary.converged;
    }
  }
  if (!s->accepted && use_vo) fr.status = fr.vo_ok ? "vo" : "lost";
  return absl::OkStatus();
}

// Gate: whether the registration's pose replaces the prediction.
void Tracker::State::Gate(const RegistrationResult& r, const SE3d& candidate, Step* s) {
  TrackedFrame& fr = s->fr;
  const double jump = (candidate.translation() - s->predicted.translation()).norm();
  if (use_vo) {
    // The VO pose is already a pose: a correction must be a sound one, within what VO can have
    // drifted since the last map pose. Not anchored (VO lost its tracks: the pose is a coasting
    // prediction) the agreement of consecutive corrections replaces the tight gate.
    const double gate = coarse_fix || !anchored
                            ? o.max_correction
                            : std::min(o.max_correction, o.correction_gate_m + o.correction_gate_per_m * driven_since_fix);
    if (r.converged() && fr.rejected.empty() && jump < gate) {
      s->accepted = anchored || coarse_fix || o.reanchor_agree <= 1 || Reanchor(candidate, s);
    } else if (fr.rejected.empty()) {
      fr.rejected = r.converged() ? "correction of " + std::to_string(jump) + " m over the gate of " +
                                        std::to_string(gate) + " m"
                                  : fr.status;
    }
  } else if (r.status != RegistrationStatus::kFailed && jump < o.max_step + 1.0) {
    s->accepted = true;  // a not-converged registration still beats the bare prediction
    fr.rejected.clear();
  } else {
    ++summary.failed;
    if (r.status != RegistrationStatus::kFailed) {
      fr.rejected = "jump " + std::to_string(jump) + " m";
      fr.status = "rejected";
    }
  }
}

// Reanchor: a correction of a VO trajectory that lost the map counts once `reanchor_agree`
// corrections in a row put it at the same place.
bool Tracker::State::Reanchor(const SE3d& candidate, Step* s) {
  // Where the last agreeing corrections' offset puts this frame's VO pose.
  const bool agrees =
      agreeing > 0 && ((reanchor_offset * s->predicted).translation() - candidate.translation()).norm() < o.correction_gate_m;
  agreeing = agrees ? agreeing + 1 : 1;
  s->counted_agreement = true;
  reanchor_offset = candidate * s->predicted.inverse();
  if (agreeing >= o.reanchor_agree) return true;
  s->fr.rejected =
      "re-anchoring: " + std::to_string(agreeing) + " of " + std::to_string(o.reanchor_agree) + " agreeing corrections";
  return false;
}

// Loss bookkeeping: a frame that was to be registered and was not.
void Tracker::State::CountLoss(Step* s) {
  const TrackedFrame& fr = s->fr;
  const bool got_pose = s->accepted && fr.status == "converged";
  if (use_vo && !fr.vo_ok) anchored = false;
  // Agreeing corrections are consecutive ones along one VO track.
  if (got_pose || !fr.vo_ok || (s->correct && !s->counted_agreement)) agreeing = 0;
  if (got_pose) {
    anchored = true;
    coarse_fix = false;
    failures_in_a_row = 0;
    driven_since_fix = 0;
  } else if (s->correct || !fr.vo_ok) {
    ++failures_in_a_row;  // a registration that gave no pose, or VO lost without one
  }
  retry_correction = s->correct && !got_pose;
  if (driven_since_fix > o.max_unanchored_m) anchored = false;
}

// Relocalise when tracking is lost: without VO after lost_after failed registrations in a row;
// with VO once it is not anchored any more (VO lost its tracks, or drove too far without the map)
// and lost_after registrations failed (while VO tracks, failed corrections only mean that this
// stretch of the map is hard to register).
void Tracker::State::Relocalise(const Loaded& cur, Step* s) {
  if (!o.relocalise || (use_vo && anchored) || failures_in_a_row < o.lost_after ||
      (failures_in_a_row - o.lost_after) % o.lost_after != 0) {
    return;
  }
  TrackedFrame& fr = s->fr;
  ++summary.relocalise_attempts;
  const RelocaliseAttempt attempt = o.relocalise(QueryOf(cur), s->i, last_sure, s->vo_pose);
  if (!attempt.ok) {
    fr.relocalisation = attempt.message.empty() ? "no pose" : attempt.message;
    return;
  }
  s->estimate = attempt.T_world_camera;
  fr.status = "relocalised";
  fr.relocalisation = "ok";
  fr.rejected.clear();
  ++summary.relocalised;
  failures_in_a_row = 0;
  // A relocalised pose is coarser than a map pose (metres, not centimetres): the next frame is
  // registered against the nearest spheres at once, its correction allowed up to max_correction.
  driven_since_fix = 0;
  coarse_fix = true;
  retry_correction = true;
  anchored = true;
}

// The run of frames a sequence relocaliser ranks: every observe_every-th frame VO tracked, after
// this frame's own relocalisation (the latest frame is not among them).
void Tracker::State::Observe(const Loaded& cur, const Step& s) const {
  if (!use_vo) return;
  if (!s.fr.vo_ok && o.forget) o.forget();
  if (s.vo_pose && s.i % o.observe_every == 0 && o.observe) o.observe(QueryOf(cur), s.i, *s.vo_pose);
}

// Advance: this frame becomes the odometry reference of the next one; the velocity, the typical
// MAD and the statistics follow the frame's pose.
void Tracker::State::Advance(Ahead a, Step* s, double stamp) {
  TrackedFrame& fr = s->fr;
  const SE3d& estimate = s->estimate;
  fr.odometry_ms = a.odometry_ms;
  fr.load_next_ms = a.load_ms;
  last_frame = std::move(a.reference);
  if (last_frame) T_world_last = estimate;
  if (fr.tracked()) last_sure = estimate.translation();
  if (fr.status == "converged") {
    recent_mads.push_back(fr.residual_mad);
    if (recent_mads.size() > 9) recent_mads.pop_front();
    std::vector<double> sorted(recent_mads.begin(), recent_mads.end());
    std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
    typical_mad = sorted[sorted.size() / 2];
  }
  const bool localised = fr.localised();
  // A relocalised pose has no motion behind it: no velocity until the next frame tracks.
  // With VO, a frame it could not track (its pose is the prediction) coasts: the velocity stays.
  const bool coasting = use_vo && have_velocity && !localised && fr.status != "relocalised";
  if (!coasting) {
    have_velocity = s->i > 0 && localised && last_localised && fr.status != "relocalised";
    velocity_delta = have_velocity ? T_world_cam.inverse() * estimate : SE3d();
    velocity_dt = s->dt;
  }
  last_localised = localised || coasting;
  // (A relocalisation's jump is not a speed: the source prefetches along this velocity.)
  velocity = s->i > 0 && fr.status != "relocalised"
                 ? Eigen::Vector3d((estimate.translation() - T_world_cam.translation()) / s->dt)
                 : Eigen::Vector3d::Zero();
  T_world_cam = estimate;
  prev_stamp = stamp;
  fr.estimate = estimate;
}

Result<std::unique_ptr<Tracker>> Tracker::Create(const Run& run, ReferenceSource& source, const Pose& init,
                                                 const TrackerOptions& options) {
  if (run.frames.empty()) return absl::InvalidArgumentError("the run has no frames");
  auto state = std::make_unique<State>(run, source, init, options);
  SM_RETURN_IF_ERROR(state->Validate());
  if (state->use_vo) {
    const CameraModel& cam = run.intrinsics.camera;
    StereoCamera sc{cam.fx, cam.fy, cam.cx, cam.cy, run.stereo_baseline, cam.width, cam.height};
    state->vo.emplace(sc, options.vo_options, SE3d::FromPose(init));
  }
  ReferenceOptions& lo = state->last_options;
  lo.levels = options.levels;
  lo.salient_points = 0;
  // Per level, no longer than the registration takes from a reference there (the previous frame
  // sees what this one sees: its most salient points are visible), nor than odometry_points.
  lo.max_salient.clear();
  for (int l = 0; l < options.levels; ++l) {
    lo.max_salient.push_back(std::min(options.odometry_points, options.registration.MaxPointsAt(l)));
  }
  lo.keep_rgb = false;
  state->prev_stamp = run.frames[0].stamp;
  std::unique_ptr<Tracker> tracker(new Tracker());
  tracker->state_ = std::move(state);
  return tracker;
}

Tracker::~Tracker() = default;

Result<TrackSummary> Tracker::Track(const std::function<void(const TrackedFrame&)>& on_frame) {
  State& st = *state_;
  if (st.tracked) return absl::FailedPreconditionError("Tracker::Track: the run was tracked already");
  st.tracked = true;
  SM_RETURN_IF_ERROR(st.WaitForFirstReferences());
  const Run& run = st.run;
  const auto t_start = Clock::now();
  const size_t frames =
      st.o.max_frames > 0 ? std::min<size_t>(st.o.max_frames, run.frames.size()) : run.frames.size();
  State::Loaded current = st.Load(0);
  LookAheadThread<State::Ahead> look_ahead;  // after `current`: its jobs read it
  for (size_t i = 0; i < frames; ++i) {
    const RunFrame& f = run.frames[i];
    const auto due = t_start + std::chrono::duration_cast<Clock::duration>(
                                   std::chrono::duration<double>(std::max(0.0, f.stamp - run.frames[0].stamp)));
    if (st.o.realtime) std::this_thread::sleep_until(due);
    const auto t0 = Clock::now();
    if (!current.status.ok()) return current.status;
    std::future<State::Ahead> ahead = look_ahead.Submit([&st, &current, i, frames] { return st.LookAhead(i, current, frames); });
    State::Step s;
    s.i = i;
    TrackedFrame& fr = s.fr;
    const auto t_register = Clock::now();
    fr.index = i;
    fr.stamp = f.stamp;
    SM_RETURN_IF_ERROR(st.Predict(current, &s));
    // Register against the map this frame? Always without VO; with it, every correct_every
    // frames, and at once after a VO loss or a failed correction.
    s.correct = !st.use_vo ||
                (st.o.correct_every > 0 && (i % st.o.correct_every == 0 || !fr.vo_ok || st.retry_correction));
    s.estimate = s.predicted;
    if (s.correct) {
      SM_RETURN_IF_ERROR(st.Correct(current, &s));
      if (i == 0 && !fr.localised() && st.WaitForMoreFirstSpheres()) {
        // Registered again on the spheres there now (a stream delivers them one after another).
        s = State::Step();
        s.i = i;
        fr.index = i;
        fr.stamp = f.stamp;
        SM_RETURN_IF_ERROR(st.Predict(current, &s));
        s.correct = true;
        s.estimate = s.predicted;
        SM_RETURN_IF_ERROR(st.Correct(current, &s));
      }
    } else {
      fr.status = fr.vo_ok ? "vo" : "lost";
    }
    st.CountLoss(&s);
    st.Relocalise(current, &s);
    st.Observe(current, s);
    if (fr.status == "vo" && !st.anchored) fr.status = "lost";
    if (fr.status == "vo") ++st.summary.vo;
    if (!fr.localised()) ++st.summary.lost;
    fr.odometry = st.last_frame.has_value();
    fr.register_ms = MsSince(t_register) - fr.sphere_wait_ms;
    const auto t_wait = Clock::now();
    State::Ahead a = ahead.get();
    fr.wait_ms = MsSince(t_wait);
    current = std::move(a.next);
    st.Advance(std::move(a), &s, f.stamp);
    fr.ms = MsSince(t0);
    TrackSummary& sum = st.summary;
    sum.total_ms += fr.ms;
    sum.register_ms += fr.register_ms;
    sum.sphere_wait_ms += fr.sphere_wait_ms;
    sum.wait_ms += fr.wait_ms;
    sum.odometry_ms += fr.odometry_ms;
    sum.load_next_ms += fr.load_next_ms;
    sum.trajectory.push_back({f.stamp, s.estimate.ToPose()});
    if (st.o.realtime) {
      const double lag = std::chrono::duration<double>(Clock::now() - due).count();
      const double interval = i + 1 < frames ? run.frames[i + 1].stamp - f.stamp : 0;
      sum.max_lag_s = std::max(sum.max_lag_s, lag);
      if (interval > 0 && lag > interval) ++sum.late_frames;
    }
    if (on_frame) on_frame(fr);
  }
  st.summary.wall_s = std::chrono::duration<double>(Clock::now() - t_start).count();
  return st.summary;
}

Result<TrackSummary> TrackRun(const Run& run, ReferenceSource& source, const Pose& init, const TrackerOptions& options,
                              const std::function<void(const TrackedFrame&)>& on_frame) {
  SM_ASSIGN_OR_RETURN(std::unique_ptr<Tracker> tracker, Tracker::Create(run, source, init, options));
  return tracker->Track(on_frame);
}

}  // namespace spheremap::localizer
