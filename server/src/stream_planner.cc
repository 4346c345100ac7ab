#include "server/stream_planner.h"

#include <algorithm>
#include <cmath>
#include <unordered_set>

#include "core/path_nearest.h"

namespace spheremap::server {

Box3 PredictionBox(const StreamClientState& s) {
  const Eigen::Vector3d end = s.position + s.velocity * s.horizon_s;
  Box3 b;
  b.min = s.position.cwiseMin(end).array() - s.radius;
  b.max = s.position.cwiseMax(end).array() + s.radius;
  return b;
}

StreamPlan PlanStream(const StreamClientState& s, const std::vector<StreamCandidate>& candidates,
                      const PlannerOptions& o) {
  struct Need {
    const StreamCandidate* c;
    double need_s;     // entry into the sphere's disc: the salient level is due
    double closest_s;  // closest approach: the full level is due full_lead_s before
    double distance;
    double path_distance;  // from the predicted path (its closest approach)
  };
  const double speed = s.velocity.norm();
  const bool moving = speed >= o.min_speed;
  std::vector<Need> needed;
  needed.reserve(candidates.size());
  for (const StreamCandidate& c : candidates) {
    const Eigen::Vector3d rel = c.header.pose.translation - s.position;
    double t_need = 0, t_star = 0, d = rel.norm();
    if (moving) {
      t_star = std::clamp(rel.dot(s.velocity) / (speed * speed), 0.0, s.horizon_s);
      d = (s.position + s.velocity * t_star - c.header.pose.translation).norm();
      if (d > s.radius) continue;
      t_need = std::max(0.0, t_star - std::sqrt(std::max(0.0, s.radius * s.radius - d * d)) / speed);
    } else if (d > s.radius) {
      continue;
    }
    needed.push_back({&c, t_need, t_star, rel.norm(), d});
  }
  std::sort(needed.begin(), needed.end(), [](const Need& a, const Need& b) {
    return a.need_s != b.need_s ? a.need_s < b.need_s : a.distance < b.distance;
  });

  // Thinning: the spheres taken so far (held ones first), and whether one is within the spacing.
  std::vector<Eigen::Vector3d> taken;
  std::unordered_set<SphereId> taken_ids;
  const double spacing2 = s.sphere_spacing * s.sphere_spacing;
  auto near_taken = [&](const Eigen::Vector3d& p) {
    return std::any_of(taken.begin(), taken.end(), [&](const Eigen::Vector3d& t) { return (t - p).squaredNorm() < spacing2; });
  };
  auto fresh_held = [&](const SphereHeader& h) {
    auto it = s.held.find(h.id);
    return it != s.held.end() && it->second.revision == h.revision && it->second.lod != Lod::kNone;
  };
  if (s.sphere_spacing > 0) {
    // The held ones first; then the others nearest the path first (spheres on the road before
    // those of a street beside it), in order of need among equals.
    std::vector<const Need*> order;
    for (const Need& n : needed) order.push_back(&n);
    std::stable_sort(order.begin(), order.end(), [&](const Need* a, const Need* b) {
      const bool ha = fresh_held(a->c->header), hb = fresh_held(b->c->header);
      if (ha != hb) return ha;
      return std::floor(a->path_distance) < std::floor(b->path_distance);
    });
    for (const Need* n : order) {
      if (!fresh_held(n->c->header) && near_taken(n->c->header.pose.translation)) continue;
      taken.push_back(n->c->header.pose.translation);
      taken_ids.insert(n->c->header.id);
    }
  }

  // Nearest-N selection: only the spheres among the nearest_spheres nearest (of those within the
  // radius, after thinning) of some point of the predicted path.
  std::unordered_set<SphereId> nearest;
  if (s.nearest_spheres > 0) {
    std::vector<Eigen::Vector3d> eligible;
    std::vector<SphereId> ids;
    for (const Need& n : needed) {
      if (s.sphere_spacing > 0 && !taken_ids.count(n.c->header.id)) continue;
      eligible.push_back(n.c->header.pose.translation);
      ids.push_back(n.c->header.id);
    }
    PathNearestOptions po;
    po.k = s.nearest_spheres;
    po.radius = s.radius;
    po.horizon_s = s.horizon_s;
    po.step_m = o.path_step_m;
    const std::vector<double> due =
        NearestAlongPath(eligible, s.position, moving ? s.velocity : Eigen::Vector3d::Zero(), po);
    for (size_t i = 0; i < due.size(); ++i) {
      if (due[i] >= 0) nearest.insert(ids[i]);
    }
  }

  StreamPlan plan;
  std::unordered_set<SphereId> keep;
  std::vector<PlannedPush> pushes;
  std::unordered_map<SphereId, int64_t> salient_bytes;
  for (const Need& n : needed) {
    const SphereHeader& h = n.c->header;
    if (s.sphere_spacing > 0 && !taken_ids.count(h.id)) continue;  // thinned out: neither pushed nor kept
    // Selected spheres keep the disc-entry order (nearest first among those due now): ordering
    // them by when they first are among the nearest let a tracker that jumped ahead (a gap in its
    // frames) find only farther spheres decoded, and one registration ended 8 m off.
    const double need_s = n.need_s;
    if (s.nearest_spheres > 0 && !nearest.count(h.id)) continue;  // never among the nearest: neither pushed nor kept
    auto it = s.held.find(h.id);
    const bool fresh = it != s.held.end() && it->second.revision == h.revision;
    const Lod held = fresh ? it->second.lod : Lod::kNone;
    const uint32_t held_sectors = fresh ? it->second.sectors : 0;  // 0 = all
    const uint32_t wanted = n.c->wanted_sectors;                    // 0 = all
    // Held at the salient level without a sector the view now wants, and due within
    // sector_lead_s: pushed again with them. (Earlier, the view may turn back before the client
    // gets there: a lane change, a glance. Measured on the repeat drive of the streamed tracking
    // test: re-pushing at once re-sent spheres held from the disk cache for every turn of the view.)
    const bool lacks = n.c->needed_sectors ? (*n.c->needed_sectors & ~held_sectors) != 0
                                           : wanted == 0 || (wanted & ~held_sectors) != 0;  // wanted 0 = all
    const bool missing = held == Lod::kSalient && held_sectors != 0 && lacks && n.closest_s <= o.sector_lead_s;
    if (held != Lod::kNone) {
      keep.insert(h.id);
      plan.kept_bytes += held == Lod::kFull ? n.c->full_bytes : n.c->salient_bytes;
    }
    if ((held < Lod::kSalient || missing) && n.c->salient_bytes > 0) {
      PlannedPush p;
      p.id = h.id;
      p.lod = Lod::kSalient;
      p.sectors = wanted;
      p.need_s = need_s;
      p.closest_s = n.closest_s;
      p.bytes = n.c->salient_bytes;
      if (missing && wanted != 0) {
        // Only the sectors it lacks (salient_bytes is for the wanted ones), merged by the client.
        p.sectors = wanted & ~held_sectors;
        p.bytes = std::max<int64_t>(1, n.c->salient_bytes * __builtin_popcount(p.sectors) /
                                           std::max(1, __builtin_popcount(wanted)));
        p.adds = true;
        p.held_after = wanted | held_sectors;
      } else {
        p.held_after = p.sectors;
      }
      pushes.push_back(p);
      salient_bytes[h.id] = p.bytes;
    }
    if (s.max_lod == Lod::kFull && held < Lod::kFull) {
      const double due = std::max(need_s, n.closest_s - o.full_lead_s);
      PlannedPush p;
      p.id = h.id;
      p.lod = Lod::kFull;
      p.need_s = due;
      p.closest_s = n.closest_s;
      p.bytes = n.c->full_bytes;
      pushes.push_back(p);
    }
  }
  std::stable_sort(pushes.begin(), pushes.end(),
                   [](const PlannedPush& a, const PlannedPush& b) { return a.need_s < b.need_s; });
  // A full push replaces the salient level in the cache: count the larger of the two per sphere.
  int64_t used = plan.kept_bytes;
  std::unordered_set<SphereId> salient_pushed;
  for (const PlannedPush& p : pushes) {
    int64_t cost = p.bytes;
    if (p.lod == Lod::kFull && salient_pushed.count(p.id)) cost -= salient_bytes[p.id];
    if (used + cost > s.budget_bytes) continue;  // does not fit: smaller, later pushes may
    used += cost;
    if (p.lod == Lod::kSalient) salient_pushed.insert(p.id);
    plan.pushes.push_back(p);
  }
  for (const auto& [id, h] : s.held) {
    if (!keep.count(id)) plan.drops.push_back(id);
  }
  std::sort(plan.drops.begin(), plan.drops.end());
  return plan;
}

int LatePushes(const StreamPlan& plan, const LinkEstimate& link, double grace_s) {
  if (!(link.rate_bytes_per_s > 0)) return 0;
  int late = 0;
  double queued = static_cast<double>(std::max<int64_t>(0, link.queued_bytes));
  for (const PlannedPush& p : plan.pushes) {
    queued += static_cast<double>(p.bytes);
    if (queued / link.rate_bytes_per_s > p.closest_s + grace_s) ++late;
  }
  return late;
}

StreamPlan PlanStreamOnLink(const StreamClientState& state, const std::vector<StreamCandidate>& candidates,
                            const LinkEstimate& link, int* level, double* spacing, const PlannerOptions& o) {
  const double base = state.sphere_spacing;
  const double step = o.adaptive_step_m > 0 ? o.adaptive_step_m : 2.5;
  const int top = state.max_sphere_spacing > base ? static_cast<int>(std::ceil((state.max_sphere_spacing - 1e-9) / step)) : 0;
  auto spacing_at = [&](int k) { return k <= 0 ? base : std::max(base, std::min(state.max_sphere_spacing, k * step)); };
  StreamClientState s = state;
  auto plan_at = [&](int k) {
    s.sphere_spacing = spacing_at(k);
    return PlanStream(s, candidates, o);
  };
  int k = std::clamp(*level, 0, top);
  if (!(link.rate_bytes_per_s > 0)) k = 0;  // nothing known of the link: the client's spacing
  StreamPlan plan = plan_at(k);
  if (k > 0) {
    // One step down when that plan would be in time on a slower link.
    StreamPlan lower = plan_at(k - 1);
    LinkEstimate slower = link;
    slower.rate_bytes_per_s /= std::max(1.0, o.down_headroom);
    if (LatePushes(lower, slower, o.late_grace_s) == 0) {
      plan = std::move(lower);
      --k;
    }
  }
  // Up while late. (Up only while a step lowers the count of late pushes was tried: demo city,
  // seed 1, 3 Mbit/s at 20 m/s thinned 13 pushes instead of ~45 and lost 2 frames, ATE 30 cm. A
  // late push is a sign of a saturated link even when thinning cannot bring that one in time.)
  while (k < top && LatePushes(plan, link, o.late_grace_s) > 0) plan = plan_at(++k);
  *level = k;
  if (spacing) *spacing = spacing_at(k);
  return plan;
}

}  // namespace spheremap::server
