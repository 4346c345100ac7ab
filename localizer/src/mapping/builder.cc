#include "localizer/mapping/builder.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <map>
#include <thread>

#include "core/image_io.h"
#include "core/image.h"
#include "localizer/eval.h"

namespace spheremap::localizer {
namespace {

using Mat6 = Eigen::Matrix<double, 6, 6>;

// A frame being tracked: its images and pyramid, kept until the next frame is registered (it may
// still become a key sphere).
struct FrameData {
  int index = 0;
  double stamp = 0;
  std::optional<Pose> ground_truth;
  ImageU8 rgb, grey;
  ImageF depth;
  std::optional<CurrentFrame> current;
  SE3d T_world;                 // estimated pose
  RegistrationResult against_key;  // registration against the key it was tracked on
};

struct Key {
  int frame = 0;
  double stamp = 0;
  std::optional<Pose> ground_truth;
  std::optional<Pose> prior;  // GNSS / INS prior at this key's time
  SE3d T_world;  // odometry estimate
  double path = 0;  // metres driven from the first key (estimated)
  PreparedSphere prepared;
  std::optional<RegistrationReference> reference;  // kept for the current key only
  SphereFeatures features;
  bool features_done = false;  // features computed (at key creation with loops on, else when needed)
};

struct GraphEdge {
  PoseGraphEdge edge;
  EdgeKind kind = EdgeKind::kOdometry;
};

// Covariance of T_ref_cur (the edge key -> frame) from that of the right increment of T_cur_ref:
// T_cur_ref exp(d) = (T_ref_cur exp(-Ad(T_cur_ref) d))^-1.
Mat6 EdgeCovariance(const RegistrationResult& r) {
  const Mat6 ad = r.T_cur_ref.Adj();
  return ad * r.covariance * ad.transpose();
}

Mat6 EdgeInformation(Mat6 cov, double length, double sigma_t_per_m, double sigma_r_per_m) {
  cov = 0.5 * (cov + cov.transpose());
  // Drift model plus a floor (registration covariances are optimistic: 1 mm, 0.01 deg).
  const double st = std::max(1e-3, sigma_t_per_m * length), sr = std::max(2e-4, sigma_r_per_m * length);
  cov.diagonal().head<3>().array() += st * st;
  cov.diagonal().tail<3>().array() += sr * sr;
  return cov.ldlt().solve(Mat6::Identity());
}

bool Better(const RegistrationResult& h, const RegistrationResult& best) {
  if (best.status == RegistrationStatus::kFailed) return h.status != RegistrationStatus::kFailed;
  if (h.status == RegistrationStatus::kFailed) return false;
  if (h.converged() != best.converged()) return h.converged();
  return h.residual_mad < best.residual_mad;
}

std::vector<TimedPose> ToTimed(const std::vector<Key>& keys, const std::vector<SE3d>& poses) {
  std::vector<TimedPose> out;
  for (size_t i = 0; i < keys.size(); ++i) out.push_back({keys[i].stamp, poses[i].ToPose()});
  return out;
}

class Builder {
 public:
  Builder(const Run& run, const BuildOptions& o, const Progress& progress) : run_(run), o_(o), progress_(progress) {}

  Result<BuildSummary> Build(mapstore::MapStore& store);

 private:
  Result<std::optional<FrameData>> Load(int index);
  // `appearance`: the appearance hypothesis may be tried (not while a nearer key can still be made).
  RegistrationResult RegisterToKey(Key& key, const FrameData& f, const SE3d& T_world_pred, const SE3d& T_world_prev,
                                   bool cold, bool appearance);
  // The key's SIFT features (computed once, when first needed).
  const SphereFeatures& KeyFeatures(Key& key) const;
  // Converged with a residual MAD a correct registration has (a wrong local minimum converges too).
  bool Tracked(const RegistrationResult& r) const { return r.converged() && r.residual_mad <= o_.max_tracking_mad; }
  Status MakeKey(FrameData& f, const std::optional<GraphEdge>& edge);
  // The prior matched to a frame by its stamp (the first within 0.02 s), null when none is.
  const TimedPose* PriorAt(double stamp) const {
    for (const TimedPose& p : o_.priors) {
      if (std::abs(p.stamp - stamp) < 0.02) return &p;
    }
    return nullptr;
  }
  void DetectLoops(int k, const CurrentFrame& cur);
  Status Write(mapstore::MapStore& store, const std::vector<SE3d>& poses, const std::vector<int>& root,
               const std::vector<GraphEdge>& edges, const std::vector<bool>& rejected);
  void Score(const std::vector<SE3d>& before, const std::vector<SE3d>& after);

  const Run& run_;
  const BuildOptions& o_;
  const Progress& progress_;
  BuildSummary s_;
  std::vector<Key> keys_;
  std::vector<GraphEdge> edges_;
  double lambda_ = 10;  // the MAD threshold in force
  double typical_mad_ = 0;  // running mean of the tracked frames' residual MAD
};

Result<std::optional<FrameData>> Builder::Load(int index) {
  const RunFrame& rf = run_.frames[index];
  const CameraModel& cam = run_.intrinsics.camera;
  auto skip = [&](const std::string& why) -> Result<std::optional<FrameData>> {
    s_.skipped.push_back({index, why});
    return std::optional<FrameData>();
  };
  if (rf.depth.empty()) return skip("no depth associated with " + rf.rgb.filename().string());
  auto rgb = LoadRgb(rf.rgb);
  if (!rgb.ok()) return skip(std::string(rgb.status().message()));
  auto depth = LoadDepth(rf.depth, run_.intrinsics.depth_scale);
  if (!depth.ok()) return skip(std::string(depth.status().message()));
  if (rgb->width != cam.width || rgb->height != cam.height || depth->width != cam.width || depth->height != cam.height) {
    return skip("image size " + std::to_string(rgb->width) + "x" + std::to_string(rgb->height) + " / depth " +
                std::to_string(depth->width) + "x" + std::to_string(depth->height) + " is not the camera's " +
                std::to_string(cam.width) + "x" + std::to_string(cam.height));
  }
  FrameData f;
  f.index = index;
  f.stamp = rf.stamp;
  f.ground_truth = rf.ground_truth;
  f.rgb = std::move(*rgb);
  f.depth = std::move(*depth);
  f.grey = ToGrey(f.rgb);
  auto cur = CurrentFrame::Build(f.grey, cam, o_.reference.levels);
  if (!cur.ok()) return skip(std::string(cur.status().message()));
  f.current = std::move(*cur);
  return std::optional<FrameData>(std::move(f));
}

const SphereFeatures& Builder::KeyFeatures(Key& key) const {
  if (!key.features_done) {
    const ReferenceLevel& l0 = key.prepared.levels.at(0);
    auto feats = ExtractFeatures(l0.intensity, l0.depth, run_.intrinsics.camera, o_.features);
    if (feats.ok()) key.features = std::move(*feats);
    key.features_done = true;
  }
  return key.features;
}

RegistrationResult Builder::RegisterToKey(Key& key, const FrameData& f, const SE3d& T_world_pred,
                                          const SE3d& T_world_prev, bool cold, bool appearance) {
  const CurrentFrame& cur = *f.current;
  std::vector<SE3d> hypotheses;
  if (cold) {
    // No motion prior: the vehicle moved forward (the sphere's z) by up to cold_start_max_step.
    for (double d = 0; d <= o_.cold_start_max_step + 1e-9; d += 0.5) {
      hypotheses.push_back(key.T_world * SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, d)));
    }
  } else {
    // The constant-velocity prediction overshoots when a turn ends: then its translation with the
    // previous orientation, then the previous pose.
    hypotheses = {T_world_pred, SE3d(T_world_prev.unit_quaternion(), T_world_pred.translation()), T_world_prev};
    // A turn that starts between two frames: yaw about the vertical (the frame's y axis, down;
    // positive turns right) at the predicted position.
    for (double yaw : {0.1, -0.1, 0.2, -0.2, 0.3, -0.3}) {
      hypotheses.push_back(T_world_pred * SE3d(Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY())),
                                               Eigen::Vector3d::Zero()));
    }
  }
  RegistrationResult best;
  for (const SE3d& T_world_h : hypotheses) {
    RegistrationResult h = Register(*key.reference, cur, T_world_h.inverse() * key.T_world, o_.odometry);
    if (Better(h, best)) best = std::move(h);
    if (!cold && Tracked(best)) break;
  }
  // No motion hypothesis gave a plausible registration (lost, or a MAD far above the recent
  // frames': a wrong minimum converges too), and no nearer key is left to try: the appearance
  // gives a hypothesis that assumes no motion model. SIFT of the frame against the key's,
  // RANSAC + Horn on their 3-D points (as the loop candidates), then dense registration from
  // there. A run that steps sideways without turning (courtyard_equirect_rgbd9's serpentine)
  // needs it.
  const bool implausible = !Tracked(best) || (typical_mad_ > 0 && best.residual_mad > o_.mad_gate * typical_mad_);
  if (implausible && appearance && o_.appearance_hypothesis) {
    auto frame_features = ExtractFeatures(f.grey, f.depth, run_.intrinsics.camera, o_.features);
    if (frame_features.ok()) {
      auto m = MatchFeatures(*frame_features, KeyFeatures(key), o_.loop_match);
      if (m.ok()) {
        // T_dst_src = T_key_frame; the registration wants T_frame_key.
        RegistrationResult h = Register(*key.reference, cur, m->ransac.T_dst_src.inverse(), o_.odometry);
        if (Better(h, best)) best = std::move(h);
      }
    }
  }
  return best;
}

Status Builder::MakeKey(FrameData& f, const std::optional<GraphEdge>& edge) {
  Key key;
  key.frame = f.index;
  key.stamp = f.stamp;
  key.ground_truth = f.ground_truth;
  key.T_world = f.T_world;
  if (!keys_.empty()) key.path = keys_.back().path + (f.T_world.translation() - keys_.back().T_world.translation()).norm();
  if (const TimedPose* p = PriorAt(f.stamp)) key.prior = p->pose;
  SM_ASSIGN_OR_RETURN(key.prepared, PrepareReference(f.rgb, f.depth, run_.intrinsics.camera, o_.reference));
  SM_ASSIGN_OR_RETURN(RegistrationReference ref, RegistrationReference::FromPrepared(key.prepared));
  key.reference = std::move(ref);
  if (o_.close_loops) {
    auto feats = ExtractFeatures(f.grey, f.depth, run_.intrinsics.camera, o_.features);
    if (feats.ok()) key.features = std::move(*feats);
    key.features_done = true;
  }
  if (!keys_.empty()) keys_.back().reference.reset();  // only the current key is registered against
  keys_.push_back(std::move(key));
  if (edge) edges_.push_back(*edge);
  if (o_.close_loops) DetectLoops(static_cast<int>(keys_.size()) - 1, *f.current);
  return absl::OkStatus();
}

void Builder::DetectLoops(int k, const CurrentFrame& cur) {
  const Key& key = keys_[k];
  struct Candidate {
    int j;
    LoopMatch match;
  };
  std::vector<Candidate> candidates;
  for (int j = 0; j < k; ++j) {
    const double driven = key.path - keys_[j].path;
    if (driven < o_.loop_min_path) continue;
    const double gate = o_.loop_gate_m + o_.loop_gate_fraction * driven;
    if ((key.T_world.translation() - keys_[j].T_world.translation()).norm() > gate) continue;
    auto m = MatchFeatures(key.features, keys_[j].features, o_.loop_match);
    if (m.ok()) candidates.push_back({j, std::move(*m)});
  }
  std::sort(candidates.begin(), candidates.end(),
            [](const Candidate& a, const Candidate& b) { return a.match.ransac.inliers > b.match.ransac.inliers; });
  if (candidates.size() > static_cast<size_t>(o_.loop_candidates)) candidates.resize(o_.loop_candidates);
  for (const Candidate& c : candidates) {
    ++s_.loop_candidates_verified;
    auto ref = RegistrationReference::FromPrepared(keys_[c.j].prepared);
    if (!ref.ok()) continue;
    const SE3d T_j_k = c.match.ransac.T_dst_src;
    const RegistrationResult r = Register(*ref, cur, T_j_k.inverse(), o_.odometry);
    if (!r.converged() || r.residual_mad > o_.loop_max_mad_factor * lambda_ ||
        r.inlier_ratio < o_.loop_min_inlier_ratio) {
      continue;
    }
    const SE3d dense_T_j_k = r.T_cur_ref.inverse();
    if ((dense_T_j_k.translation() - T_j_k.translation()).norm() > o_.loop_max_disagreement) continue;
    GraphEdge e;
    e.kind = EdgeKind::kLoopClosure;
    e.edge.from = c.j;
    e.edge.to = k;
    e.edge.T_from_to = dense_T_j_k;
    e.edge.robust = true;
    // A loop measurement is as good as one registration (no drift accumulated).
    e.edge.information = EdgeInformation(EdgeCovariance(r), 0.0, 0, 0);
    edges_.push_back(e);
  }
}

void Builder::Score(const std::vector<SE3d>& before, const std::vector<SE3d>& after) {
  for (const Key& k : keys_) {
    if (!k.ground_truth) return;
  }
  if (keys_.size() < 2) return;
  s_.has_ground_truth = true;
  // Anchor the first key at its ground truth (the map's frame is the first key's, or the origin).
  const SE3d anchor = SE3d::FromPose(*keys_[0].ground_truth) * before[0].inverse();
  double gt_path = 0;
  for (size_t i = 1; i < keys_.size(); ++i) {
    gt_path += (keys_[i].ground_truth->translation - keys_[i - 1].ground_truth->translation).norm();
  }
  // Drift: the largest position error of any key sphere (first key anchored, no alignment) as a
  // percentage of the distance driven. Before loop closure it is the end-point error of dead
  // reckoning; after, what the optimised graph still has wrong anywhere.
  auto worst = [&](const std::vector<SE3d>& poses) {
    double m = 0;
    for (size_t i = 0; i < keys_.size(); ++i) {
      m = std::max(m, ((anchor * poses[i]).translation() - keys_[i].ground_truth->translation).norm());
    }
    return 100.0 * m / std::max(1e-9, gt_path);
  };
  s_.drift_before_pct = worst(before);
  s_.drift_after_pct = worst(after);
  std::vector<TimedPose> gt;
  for (const Key& k : keys_) gt.push_back({k.stamp, *k.ground_truth});
  EvalOptions eo;
  eo.max_time_difference = 1e-6;
  if (auto e = EvaluateTrajectory(gt, ToTimed(keys_, before), eo); e.ok()) s_.ate_before_rmse_m = e->ate_m.rmse;
  if (auto e = EvaluateTrajectory(gt, ToTimed(keys_, after), eo); e.ok()) s_.ate_rmse_m = e->ate_m.rmse;
}

Status Builder::Write(mapstore::MapStore& store, const std::vector<SE3d>& poses, const std::vector<int>& root,
                      const std::vector<GraphEdge>& edges, const std::vector<bool>& rejected) {
  std::vector<int> kept;
  std::vector<SphereId> id(keys_.size(), kInvalidSphereId);
  for (size_t i = 0; i < keys_.size(); ++i) {
    if (root[i] == static_cast<int>(i)) {
      id[i] = static_cast<SphereId>(kept.size() + 1);
      kept.push_back(static_cast<int>(i));
    }
  }
  // Encode the kept spheres (two threads).
  std::vector<Result<std::vector<mapstore::EncodedBlob>>> blobs(kept.size(), absl::UnknownError("not encoded"));
  std::atomic<size_t> next{0};
  auto work = [&] {
    for (size_t i = next++; i < kept.size(); i = next++) blobs[i] = EncodeReference(keys_[kept[i]].prepared, o_.encode);
  };
  std::thread helper(work);
  work();
  helper.join();
  if (progress_) progress_("encode", static_cast<int>(kept.size()), static_cast<int>(kept.size()));
  mapstore::WriteBatch batch;
  for (size_t i = 0; i < kept.size(); ++i) {
    if (!blobs[i].ok()) return blobs[i].status();
    const Key& k = keys_[kept[i]];
    SphereHeader h;
    h.id = id[kept[i]];
    h.pose = poses[kept[i]].ToPose();
    h.stamp = k.stamp;
    h.camera = run_.intrinsics.camera;
    h.num_levels = o_.reference.levels;
    h.provenance = o_.provenance + " " + run_.frames[k.frame].rgb.lexically_relative(run_.dir).string();
    for (const auto& b : *blobs[i]) s_.bytes += static_cast<int64_t>(b.bytes.size());
    batch.PutSphere(std::move(h), std::move(*blobs[i]));
  }
  // Edges between kept spheres; an edge of a dropped sphere moves to the sphere it merged into,
  // with the relative pose of the optimised graph.
  std::map<std::pair<int, int>, bool> seen;
  for (size_t i = 0; i < edges.size(); ++i) {
    if (rejected[i]) continue;
    const auto& e = edges[i].edge;
    const int a = root[e.from], b = root[e.to];
    if (a == b) continue;
    if (seen.count({std::min(a, b), std::max(a, b)})) continue;
    seen[{std::min(a, b), std::max(a, b)}] = true;
    Edge out;
    out.from = id[a];
    out.to = id[b];
    const bool moved = a != e.from || b != e.to;
    out.kind = moved ? EdgeKind::kLoopClosure : edges[i].kind;
    out.from_T_to = moved ? (poses[a].inverse() * poses[b]).ToPose() : e.T_from_to.ToPose();
    out.information = e.information;
    if (out.kind == EdgeKind::kLoopClosure) ++s_.loop_closure_edges;
    batch.PutEdge(out);
    ++s_.edges;
  }
  SM_RETURN_IF_ERROR(store.Write(batch).status());
  s_.spheres = static_cast<int>(kept.size());
  return absl::OkStatus();
}

Result<BuildSummary> Builder::Build(mapstore::MapStore& store) {
  const auto t0 = std::chrono::steady_clock::now();
  const int n = static_cast<int>(run_.frames.size());
  if (n == 0) return absl::InvalidArgumentError(run_.dir.string() + ": the run has no frames");
  const bool use_priors = !o_.priors.empty() && (o_.prior_position_sigma > 0 || o_.prior_tilt_sigma > 0);
  // The map frame: the origin when given; else the priors' frame when they are used and one is
  // at the first key's frame (the INS's attitude with tilt priors, the GNSS position with
  // position priors); else a level rig at the map's origin.
  auto first_pose = [&](double stamp) -> Result<Pose> {
    if (o_.origin) return *o_.origin;
    Pose first = LevelCameraPose(Eigen::Vector3d::Zero(), 0.0);
    if (!use_priors) return first;
    const TimedPose* at_first = PriorAt(stamp);
    if (!at_first && o_.prior_position_sigma <= 0) {
      return absl::InvalidArgumentError(
          "tilt priors are in the priors' frame: give the origin in that frame, or a prior at the first frame's stamp");
    }
    if (at_first && o_.prior_tilt_sigma > 0) first.rotation = at_first->pose.rotation;
    if (at_first && o_.prior_position_sigma > 0) first.translation = at_first->pose.translation;
    return first;
  };
  if (o_.prior_position_sigma < 0 || o_.prior_tilt_sigma < 0) return absl::InvalidArgumentError("prior sigmas must be >= 0");
  if (!(o_.keysphere_mad >= 0)) return absl::InvalidArgumentError("keysphere_mad must be >= 0 (0 = the camera's default)");
  lambda_ = o_.keysphere_mad > 0 ? o_.keysphere_mad : DefaultKeysphereMad(run_.intrinsics.camera);
  std::optional<FrameData> prev;
  SE3d velocity;  // per-frame motion T_prev^-1 T_cur
  bool have_velocity = false;
  for (int i = 0; i < n; ++i) {
    if (progress_) progress_("track", i + 1, n);
    SM_ASSIGN_OR_RETURN(std::optional<FrameData> loaded, Load(i));
    if (!loaded) continue;
    FrameData f = std::move(*loaded);
    ++s_.frames;
    if (keys_.empty()) {
      SM_ASSIGN_OR_RETURN(const Pose first, first_pose(f.stamp));
      f.T_world = SE3d::FromPose(first);
      SM_RETURN_IF_ERROR(MakeKey(f, std::nullopt));
      ++s_.tracked;
      prev = std::move(f);
      continue;
    }
    const int gap = f.index - prev->index;
    const SE3d step = SE3d::exp(velocity.log() * static_cast<double>(gap));
    const SE3d predicted = prev->T_world * step;
    RegistrationResult r =
        RegisterToKey(keys_.back(), f, predicted, prev->T_world, !have_velocity, prev->index == keys_.back().frame);
    if ((!Tracked(r) || r.residual_mad > lambda_) && prev->index != keys_.back().frame) {
      // The MAD passed lambda (eq. 12), or the key is too far to register against: the previous
      // frame, the last one within lambda, becomes the new key sphere and this frame is
      // registered against it (a frame that passes lambda may also be a wrong minimum, as where a
      // cross street opens up).
      GraphEdge e;
      e.edge.from = static_cast<int>(keys_.size()) - 1;
      e.edge.to = e.edge.from + 1;
      e.edge.T_from_to = prev->against_key.T_cur_ref.inverse();
      e.edge.information = EdgeInformation(EdgeCovariance(prev->against_key), e.edge.T_from_to.translation().norm(),
                                           o_.drift_translation, o_.drift_rotation);
      SM_RETURN_IF_ERROR(MakeKey(*prev, e));
      r = RegisterToKey(keys_.back(), f, predicted, prev->T_world, false, true);
    }
    auto report = [&](const RegistrationResult& rr, const SE3d& T, bool key) {
      FrameReport fr;
      fr.index = i;
      fr.key = static_cast<int>(keys_.size()) - 1;
      fr.status = RegistrationStatusName(rr.status);
      fr.residual_mad = rr.residual_mad;
      fr.inlier_ratio = rr.inlier_ratio;
      fr.became_key = key;
      fr.pose = T.ToPose();
      if (f.ground_truth && keys_[0].ground_truth) {
        const SE3d anchor = SE3d::FromPose(*keys_[0].ground_truth) * keys_[0].T_world.inverse();
        fr.error_m = ((anchor * T).translation() - f.ground_truth->translation).norm();
      }
      s_.frame_reports.push_back(fr);
    };
    if (!Tracked(r)) {
      report(r, keys_.back().T_world * r.T_cur_ref.inverse(), false);
      s_.skipped.push_back({i, std::string("lost: ") + RegistrationStatusName(r.status) + " against key sphere " +
                                   std::to_string(keys_.size() - 1) + (r.message.empty() ? "" : ": " + r.message)});
      continue;
    }
    f.T_world = keys_.back().T_world * r.T_cur_ref.inverse();
    f.against_key = r;
    typical_mad_ = typical_mad_ <= 0 ? r.residual_mad : 0.8 * typical_mad_ + 0.2 * r.residual_mad;
    velocity = SE3d::exp((prev->T_world.inverse() * f.T_world).log() / static_cast<double>(gap));
    have_velocity = true;
    ++s_.tracked;
    const double from_key = (f.T_world.translation() - keys_.back().T_world.translation()).norm();
    if (r.residual_mad > lambda_ || (o_.max_key_distance > 0 && from_key > o_.max_key_distance)) {
      GraphEdge e;
      e.edge.from = static_cast<int>(keys_.size()) - 1;
      e.edge.to = e.edge.from + 1;
      e.edge.T_from_to = r.T_cur_ref.inverse();
      e.edge.information = EdgeInformation(EdgeCovariance(r), from_key, o_.drift_translation, o_.drift_rotation);
      report(r, f.T_world, true);
      SM_RETURN_IF_ERROR(MakeKey(f, e));
    } else {
      report(r, f.T_world, false);
    }
    prev = std::move(f);
  }
  if (keys_.empty()) return absl::InvalidArgumentError(run_.dir.string() + ": no frame could be read");
  s_.key_spheres = static_cast<int>(keys_.size());
  for (const Key& k : keys_) s_.key_frames.push_back(k.frame);
  s_.path_length_m = keys_.back().path;
  keys_.back().reference.reset();

  std::vector<SE3d> before;
  for (const Key& k : keys_) before.push_back(k.T_world);
  std::vector<SE3d> after = before;
  std::vector<bool> rejected(edges_.size(), false);
  bool any_loop = false;
  for (const auto& e : edges_) any_loop = any_loop || e.edge.robust;
  std::vector<PoseGraphPrior> priors;
  if (use_priors) {
    for (size_t i = 0; i < keys_.size(); ++i) {
      if (!keys_[i].prior) continue;
      PoseGraphPrior p;
      p.node = static_cast<int>(i);
      p.T_world_node = SE3d::FromPose(*keys_[i].prior);
      p.information.setZero();
      if (o_.prior_position_sigma > 0) {
        // Position in the world frame, expressed in the node frame of the residual.
        const Eigen::Matrix3d R = p.T_world_node.unit_quaternion().toRotationMatrix();
        p.information.topLeftCorner<3, 3>() = R.transpose() * R / (o_.prior_position_sigma * o_.prior_position_sigma);
      }
      if (o_.prior_tilt_sigma > 0) {
        const Eigen::Vector3d up = p.T_world_node.unit_quaternion().conjugate() * Eigen::Vector3d::UnitZ();
        p.information += TiltPriorInformation(up, o_.prior_tilt_sigma);
      }
      priors.push_back(p);
    }
    s_.priors_used = static_cast<int>(priors.size());
  }
  if (any_loop || !priors.empty()) {
    if (progress_) progress_("optimise", 0, 1);
    std::vector<PoseGraphEdge> pg;
    for (const auto& e : edges_) pg.push_back(e.edge);
    const int fixed = o_.prior_position_sigma > 0 && !priors.empty() ? -1 : 0;
    SM_ASSIGN_OR_RETURN(PoseGraphResult g, OptimizePoseGraph(before, pg, fixed, o_.graph, priors));
    after = g.poses;
    rejected = g.rejected;
    if (progress_) progress_("optimise", 1, 1);
  }
  for (size_t i = 0; i < edges_.size(); ++i) {
    if (!edges_[i].edge.robust) continue;
    if (rejected[i]) {
      ++s_.loops_rejected_by_graph;
    } else {
      ++s_.loop_closures;
    }
  }
  // Redundant key spheres: a later key within redundant_distance of the older key it closed a
  // loop with merges into it.
  std::vector<int> root(keys_.size());
  for (size_t i = 0; i < root.size(); ++i) root[i] = static_cast<int>(i);
  if (o_.redundant_distance > 0) {
    for (size_t i = 0; i < edges_.size(); ++i) {
      const auto& e = edges_[i].edge;
      if (!e.robust || rejected[i]) continue;
      const int j = root[e.from];
      if (root[e.to] != e.to || j == e.to) continue;
      if ((after[j].translation() - after[e.to].translation()).norm() < o_.redundant_distance) {
        root[e.to] = j;
        ++s_.redundant_dropped;
      }
    }
  }
  Score(before, after);
  s_.keys_before = ToTimed(keys_, before);
  s_.keys_after = ToTimed(keys_, after);
  SM_RETURN_IF_ERROR(Write(store, after, root, edges_, rejected));
  s_.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  s_.ms_per_key = 1000.0 * s_.seconds / std::max(1, s_.key_spheres);
  return s_;
}

}  // namespace

double DefaultKeysphereMad(const CameraModel& camera) {
  if (camera.kind == CameraKind::kPinhole) return 5.0;
  return camera.width >= 1024 ? 10.0 : 8.0;
}

Result<BuildSummary> BuildMap(const Run& run, mapstore::MapStore& store, const BuildOptions& options,
                              const Progress& progress) {
  Builder b(run, options, progress);
  return b.Build(store);
}

}  // namespace spheremap::localizer
