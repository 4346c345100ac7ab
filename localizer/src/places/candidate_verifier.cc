#include "localizer/places/candidate_verifier.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <set>

#include "core/image.h"
#include "localizer/places/place_views.h"
#include "localizer/reference.h"

namespace spheremap::localizer::places {
namespace {

double MsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

double IntensityCorrelation(const RegistrationReference& reference, const CurrentFrame& current, const SE3d& T_cur_ref,
                            int level, const CorrelationOptions& o, CorrelationStats* stats) {
  CorrelationStats local;
  CorrelationStats& st = stats ? *stats : local;
  st = CorrelationStats();
  if (level < 0 || level >= static_cast<int>(reference.levels().size()) ||
      level >= static_cast<int>(current.levels().size()) || o.cells_x < 1 || o.cells_y < 1) {
    return 0;
  }
  const RegistrationReference::Level& ref = reference.levels()[level];
  const CurrentFrame::Level& cur = current.levels()[level];
  const ImageU8& g = cur.grey;
  const Eigen::Matrix3f R = T_cur_ref.rotationMatrix().cast<float>();
  const Eigen::Vector3f t = T_cur_ref.translation().cast<float>();
  // Sums per cell (n, a, b, aa, bb, ab) and of the whole image (the last).
  const int cells = o.cells_x * o.cells_y;
  std::vector<std::array<double, 6>> sum(cells + 1, std::array<double, 6>{});
  for (size_t i = 0; i < ref.size(); ++i) {
    const Eigen::Vector3f p = R * Eigen::Vector3f(ref.x[i], ref.y[i], ref.z[i]) + t;
    double u, v;
    if (!cur.camera.Project(p.cast<double>(), &u, &v) || u < 0 || v < 0 || u > g.width - 2 || v > g.height - 2) continue;
    const int x0 = static_cast<int>(u), y0 = static_cast<int>(v);
    const double fx = u - x0, fy = v - y0;
    auto at = [&](int x, int y) { return double(g.data[size_t(y) * g.width + x]); };
    const double b = (1 - fy) * ((1 - fx) * at(x0, y0) + fx * at(x0 + 1, y0)) +
                     fy * ((1 - fx) * at(x0, y0 + 1) + fx * at(x0 + 1, y0 + 1));
    const double a = ref.intensity[i];
    const int cell = std::min(o.cells_y - 1, int(v * o.cells_y / g.height)) * o.cells_x +
                     std::min(o.cells_x - 1, int(u * o.cells_x / g.width));
    for (int c : {cell, cells}) {
      std::array<double, 6>& s = sum[c];
      s[0] += 1;
      s[1] += a;
      s[2] += b;
      s[3] += a * a;
      s[4] += b * b;
      s[5] += a * b;
    }
  }
  auto pearson = [](const std::array<double, 6>& s) {
    const double n = s[0];
    if (n < 2) return 0.0;
    const double va = s[3] - s[1] * s[1] / n, vb = s[4] - s[2] * s[2] / n;
    return va > 0 && vb > 0 ? (s[5] - s[1] * s[2] / n) / std::sqrt(va * vb) : 0.0;
  };
  st.points = static_cast<size_t>(sum[cells][0]);
  st.whole = pearson(sum[cells]);
  std::vector<double> per_cell;
  for (int c = 0; c < cells; ++c) {
    if (sum[c][0] >= o.min_cell_points) per_cell.push_back(pearson(sum[c]));
  }
  st.cells = static_cast<int>(per_cell.size());
  if (per_cell.empty()) return 0;
  std::sort(per_cell.begin(), per_cell.end());
  const size_t q = std::min(per_cell.size() - 1, static_cast<size_t>(std::floor(o.quantile * per_cell.size())));
  st.cell_quantile = per_cell[q];
  return st.cell_quantile;
}

Status CheckPinholeQuery(const ImageU8& image, const CameraModel& camera, const ImageF* depth) {
  if (!camera.IsValid() || camera.kind != CameraKind::kPinhole) {
    return absl::InvalidArgumentError("relocalise: a valid pinhole camera is needed");
  }
  if (image.width != camera.width || image.height != camera.height) {
    return absl::InvalidArgumentError("relocalise: the image is " + std::to_string(image.width) + "x" +
                                      std::to_string(image.height) + ", the camera " + std::to_string(camera.width) +
                                      "x" + std::to_string(camera.height));
  }
  if (depth && (depth->width != image.width || depth->height != image.height || depth->channels != 1)) {
    return absl::InvalidArgumentError("relocalise: the depth is " + std::to_string(depth->width) + "x" +
                                      std::to_string(depth->height) + ", the image " + std::to_string(image.width) +
                                      "x" + std::to_string(image.height));
  }
  return absl::OkStatus();
}

std::vector<Eigen::Vector3d> SearchOffsets(double step, double drop) {
  std::vector<Eigen::Vector3d> out;
  for (double y : {0.0, drop}) {
    for (int a = -1; a <= 1; ++a) {
      for (int b = -1; b <= 1; ++b) {
        if (a != 0 || b != 0 || y != 0) out.emplace_back(a * step, y, b * step);
      }
    }
    if (drop == 0) break;
  }
  return out;
}

CandidateVerifier::Loader StoreLoader(mapstore::MapStore& store) {
  return [&store](SphereId id) -> Result<CandidateVerifier::LoadedSphere> {
    SM_ASSIGN_OR_RETURN(SphereHeader h, store.GetSphereHeader(id));
    CandidateVerifier::LoadedSphere s;
    SM_ASSIGN_OR_RETURN(s.prepared, ReadPreparedSphere(store, id));
    s.T_world_sphere = SE3d::FromPose(h.pose);
    return s;
  };
}

std::function<Result<SE3d>(SphereId)> StoreSpherePose(mapstore::MapStore& store) {
  return [&store](SphereId id) -> Result<SE3d> {
    SM_ASSIGN_OR_RETURN(SphereHeader h, store.GetSphereHeader(id));
    return SE3d::FromPose(h.pose);
  };
}

std::vector<NearestSphere> ToNearestSpheres(const std::vector<mapstore::Neighbor>& neighbours) {
  std::vector<NearestSphere> out;
  for (const mapstore::Neighbor& x : neighbours) out.push_back({x.header.id, SE3d::FromPose(x.header.pose)});
  return out;
}

NearestSpheres StoreNearest(mapstore::MapStore& store) {
  return [&store](const Eigen::Vector3d& p, int k) -> Result<std::vector<NearestSphere>> {
    SM_ASSIGN_OR_RETURN(std::vector<mapstore::Neighbor> n, store.Nearest(p, k));
    return ToNearestSpheres(n);
  };
}

Status PutCandidatesAhead(const std::function<Result<SE3d>(SphereId)>& sphere_pose, const NearestSpheres& nearest,
                          const MapRelocaliseOptions& o, std::vector<PlaceCandidate>* candidates) {
  std::vector<PlaceCandidate> ahead;
  for (size_t i = 0; i < candidates->size() && i < size_t(std::max(0, o.ahead_candidates)); ++i) {
    SM_ASSIGN_OR_RETURN(SE3d T, sphere_pose((*candidates)[i].sphere));
    SM_ASSIGN_OR_RETURN(std::vector<PlaceCandidate> a, CandidatesAhead((*candidates)[i], CandidateCameraPose((*candidates)[i], T),
                                                                       o.ahead_m, 1, nearest));
    ahead.insert(ahead.end(), a.begin(), a.end());
  }
  candidates->insert(candidates->begin(), ahead.begin(), ahead.end());
  candidates->resize(std::min(candidates->size(), size_t(std::max(1, o.query.k))));
  return absl::OkStatus();
}

Result<const CandidateVerifier::Cached*> CandidateVerifier::Load(SphereId id) {
  auto it = cache_.find(id);
  if (it != cache_.end()) return it->second.get();
  SM_ASSIGN_OR_RETURN(LoadedSphere loaded, loader_(id));
  auto c = std::make_unique<Cached>();
  SM_ASSIGN_OR_RETURN(c->reference, RegistrationReference::FromPrepared(loaded.prepared));
  c->T_world_sphere = loaded.T_world_sphere;
  c->levels = static_cast<int>(loaded.prepared.levels.size());
  return cache_.emplace(id, std::move(c)).first->second.get();
}

Status CandidateVerifier::Verify(FrameView query, const CameraModel& camera, const MapRelocaliseOptions& o,
                                 MapRelocaliseResult* out) {
  const ImageU8& image = query.rgb;
  SM_RETURN_IF_ERROR(CheckPinholeQuery(image, camera, query.depth));
  const ImageF* depth = o.depth_weight > 0 ? query.depth : nullptr;
  if (out->candidates.empty()) {
    out->message = "place recognition found no candidate";
    return absl::OkStatus();
  }
  auto t0 = std::chrono::steady_clock::now();
  // Make room first, never evicting a sphere of this query (its pointer is used below).
  std::set<SphereId> wanted;
  size_t missing = 0;
  for (const PlaceCandidate& c : out->candidates) {
    if (wanted.insert(c.sphere).second && !cache_.count(c.sphere)) ++missing;
  }
  for (auto it = cache_.begin(); it != cache_.end() && cache_.size() + missing > o.max_cached_spheres;) {
    it = wanted.count(it->first) ? std::next(it) : cache_.erase(it);
  }
  std::vector<const Cached*> refs;
  int levels = 0;
  for (const PlaceCandidate& c : out->candidates) {
    SM_ASSIGN_OR_RETURN(const Cached* r, Load(c.sphere));
    refs.push_back(r);
    levels = levels == 0 ? r->levels : std::min(levels, r->levels);
  }
  out->load_ms = MsSince(t0);
  t0 = std::chrono::steady_clock::now();
  const ImageU8 grey = image.channels == 1 ? image : ToGrey(image);
  SM_ASSIGN_OR_RETURN(CurrentFrame frame, CurrentFrame::Build(grey, camera, levels, depth));
  std::vector<RelocaliseCandidate> candidates;
  for (size_t k = 0; k < refs.size(); ++k) {
    RelocaliseCandidate rc{&refs[k]->reference, refs[k]->T_world_sphere, {}, out->candidates[k].viewpoint.cast<double>()};
    for (double d : out->candidates[k].by_signature ? o.signature_yaw_offsets : o.yaw_offsets) {
      rc.yaws.push_back(out->candidates[k].yaw + d);
    }
    candidates.push_back(std::move(rc));
  }
  RelocaliseOptions ro = RelocaliseOptionsForLevels(levels);
  ro.offsets = o.search_offsets;
  ro.offset_candidates = o.search_candidates;
  ro.local_step = depth ? o.depth_local_step_m : o.local_step_m;
  ro.refine_candidates = depth ? o.depth_refine_candidates : o.refine_candidates;
  ro.threads = o.threads;
  if (depth) {
    ro.fine.geometric_weight = o.depth_weight;
    ro.fine.occlusion_ratio = o.depth_occlusion_ratio;
  }
  out->used_depth = depth != nullptr;
  const RelocaliseResult r = localizer::Relocalise(candidates, frame, ro);
  out->verify_ms = MsSince(t0);
  out->registration = r.registration;
  out->coarse_mad = r.scores;
  out->refined_mad = r.refined_scores;
  if (r.best < 0) {
    out->message = r.registration.message.empty() ? "no candidate registered" : r.registration.message;
    return absl::OkStatus();
  }
  out->best = r.best;
  out->sphere = out->candidates[r.best].sphere;
  out->T_world_camera = r.T_world_cur;
  // The best against the best other place: refined registrations when several were refined,
  // else the coarse scores.
  const std::vector<double>& scores = ro.refine_candidates > 1 ? r.refined_scores : r.scores;
  double other = std::numeric_limits<double>::infinity();
  for (size_t k = 0; k < out->candidates.size(); ++k) {
    if ((out->candidates[k].position - out->candidates[r.best].position).norm() > o.other_place_m) {
      other = std::min(other, scores[k]);
    }
  }
  out->ambiguity = std::isfinite(other) && other > 0 && std::isfinite(scores[r.best]) ? scores[r.best] / other : 0;
  // How far the pose is from the mapped places verified: the nearest candidate sphere or
  // viewpoint (a pose that refined onto a neighbour of its sphere is still among what place
  // recognition proposed).
  double slide = std::numeric_limits<double>::infinity();
  for (size_t k = 0; k < refs.size(); ++k) {
    const SE3d& T = refs[k]->T_world_sphere;
    for (const Eigen::Vector3d& p : {T.translation(), T * out->candidates[k].viewpoint.cast<double>()}) {
      slide = std::min(slide, (out->T_world_camera.translation() - p).norm());
    }
  }
  // How far the registered heading turned from the candidate's (its sphere's frame).
  const PlaceCandidate& chosen = out->candidates[r.best];
  const Eigen::Vector3d z = (refs[r.best]->T_world_sphere.inverse() * out->T_world_camera).rotationMatrix().col(2);
  out->turn_from_candidate = std::abs(std::remainder(std::atan2(z.x(), z.z()) - chosen.yaw, 2 * M_PI));
  {
    // How far it tilted from a level camera at the heading it registered (its pitch and roll in
    // the sphere's frame).
    ViewDirection level;
    level.yaw = std::atan2(z.x(), z.z());
    const Eigen::Matrix3d R = (refs[r.best]->T_world_sphere.inverse() * out->T_world_camera).rotationMatrix();
    out->tilt_from_level = Eigen::AngleAxisd(ViewRotation(level).transpose() * R).angle();
  }
  CorrelationStats cs;
  out->correlation = IntensityCorrelation(refs[r.best]->reference, frame, r.registration.T_cur_ref, 0, o.correlation, &cs);
  out->correlation_whole = cs.whole;
  if (!r.ok()) {
    out->message = std::string("the best candidate's registration ") + RegistrationStatusName(r.registration.status);
  } else if (r.registration.inlier_ratio < o.min_inlier_ratio || r.registration.num_valid < o.min_valid_points) {
    out->message = "the best candidate's registration kept too few points";
  } else if (out->ambiguity > o.max_ambiguity) {
    out->message = "ambiguous: another place registers almost as well";
  } else if (slide > o.max_distance_from_sphere) {
    out->message = "the registration slid away from its sphere";
  } else if (chosen.by_signature && out->turn_from_candidate > o.max_turn_from_signature_yaw) {
    out->message = "the registration turned away from the place's heading";
  } else if (out->tilt_from_level > o.max_tilt_from_level) {
    out->message = "the registration tilted away from level";
  } else if (out->correlation < o.min_correlation) {
    out->message = "the registered view does not correlate with the image";
  } else {
    out->ok = true;
  }
  return absl::OkStatus();
}

}  // namespace spheremap::localizer::places
