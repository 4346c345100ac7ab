#pragma once
// The plan of StreamSpheres: which spheres a moving client will need next, in which order and at
// which level of detail, and which of its cached spheres to drop.
//
// Levels of detail: the salient level (what registration runs on, issue 23) is pushed for every
// needed sphere, as the azimuth sectors the client's view wants of it (StreamCandidate::
// wanted_sectors; a sphere held without a wanted sector is sent the sectors it lacks, to merge
// with those it holds, once the client is due at it within sector_lead_s); the full level
// only when the client asks for it (max_lod kFull).
//
// The client's path is predicted at constant velocity over `horizon_s`: p(t) = p0 + v t. A sphere
// at c is needed from the time the path enters the disc of `radius` around it,
//     t_need = max(0, t* - sqrt(radius^2 - d^2) / |v|),  t* = clamp((c - p0).v / |v|^2, 0, horizon),
// where d = |p(t*) - c| is its distance from the path; spheres farther than `radius` from the
// predicted path are not needed. (A stationary client needs every sphere within `radius`, nearest
// first.) Pushes are ordered by when they are due: the salient-only level of a sphere at t_need,
// its full level full_lead_s before the closest approach t* (and not before t_need), so that the
// next seconds of the route become usable at once and full detail arrives in time for the
// sphere's turn as the localiser's nearest. Pushes stop when the client's budget would be exceeded by what
// it must keep (needed spheres it holds) plus what is pushed. Held spheres that are not needed,
// or whose revision is stale, are dropped (stale ones are pushed again). With sphere_spacing,
// the needed spheres are thinned: those the client holds come first, then those nearest the
// predicted path (to the metre; in order of need among equals), each taken when it is at least
// sphere_spacing from all taken before it (a held sphere is always kept: its bytes are paid and
// the client may be registered on it). With nearest_spheres = N (the client's localiser
// registers on its N - 1 nearest spheres; one more for the margin), only the spheres that are
// among the N nearest of some point of the predicted path are needed (due as above, when the
// path enters their disc): a sphere beside the road behind a nearer one is never registered on,
// so it is neither pushed nor kept.
//
// Thinning when the link is late (PlanStreamOnLink): a link that cannot carry every needed sphere
// in time (3 Mbit/s at 20 m/s carries ~19 KB a metre; the lean stream needs ~21-27) loses the
// track however the pushes are ordered. Given the rate at which the link has taken the pushes
// and the bytes already queued before the plan, each push's arrival is predicted; a push that
// would arrive after the client's closest approach to its sphere (plus late_grace_s) is late.
// While the plan has late pushes, the spacing is raised a step (adaptive_step_m) up to
// max_sphere_spacing; it is lowered a step when the plan one step lower would have none on a link
// down_headroom times slower. On a link that keeps up nothing changes.
// Thread-safety: pure functions.

#include <cstdint>
#include <optional>
#include <unordered_map>
#include <vector>

#include "mapstore/types.h"

namespace spheremap::server {

enum class Lod : int { kNone = 0, kSalient = 1, kFull = 2 };

struct HeldState {
  Revision revision = 0;
  Lod lod = Lod::kNone;
  uint32_t sectors = 0;  // salient-level sectors held (0 = all the sphere has)
};

struct StreamClientState {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  int64_t budget_bytes = int64_t(64) << 20;
  double horizon_s = 3.0;
  double radius = 30.0;
  Lod max_lod = Lod::kSalient;  // kFull: the full level after the salient one
  // The camera's forward axis (map frame) and the half angle around it that it sees (0 = the
  // whole sphere): the salient sectors wanted of each sphere (StreamCandidate::wanted_sectors).
  Eigen::Vector3d forward = Eigen::Vector3d::UnitZ();
  double view_half_angle = 0;
  // Thinning: a needed sphere within this distance (m) of one taken before it (held ones first,
  // then the nearest the path) is neither pushed nor kept (held ones are kept). 0 = every
  // needed sphere.
  double sphere_spacing = 0;
  // The most PlanStreamOnLink may thin to when the link is late (m; 0 = never; below
  // sphere_spacing: sphere_spacing).
  double max_sphere_spacing = 0;
  // Nearest-N selection: a sphere is needed only while it is among the nearest_spheres nearest
  // (within `radius`) of some point of the predicted path, sampled every path_step_m. 0 = every
  // sphere within `radius` of the path.
  int nearest_spheres = 0;
  // The salient level's tiers wanted (1..4; 0 = all): the server's wanted_sectors hold their frames.
  int salient_tiers = 0;
  std::unordered_map<SphereId, HeldState> held;
};

struct StreamCandidate {
  SphereHeader header;
  int64_t salient_bytes = 0;  // 0: the sphere has no salient-only level (bytes of what is sent of it)
  int64_t full_bytes = 0;     // bytes of the channels a full push sends
  // Salient-level frames (sectors of tiers, mapstore/codec.h) the client's view wants of this
  // sphere (0 = all): a sphere held at the salient level without one of them is pushed again with
  // them.
  uint32_t wanted_sectors = 0;
  // Of those, the frames the view needs now (a cone sector_add_slack_deg narrower: a lane change
  // or a glance that only moves the margin over a sector boundary does not re-push): a held sphere
  // is pushed again only when it lacks one of these, and then with all the wanted ones it lacks.
  // Unset: wanted_sectors; 0: none (the narrow cone sees no frame the sphere has).
  std::optional<uint32_t> needed_sectors;
};

struct PlannedPush {
  SphereId id = kInvalidSphereId;
  Lod lod = Lod::kFull;
  uint32_t sectors = 0;  // salient pushes: the sectors to send (0 = all)
  double need_s = 0;  // predicted time until the client needs it
  double closest_s = 0;  // predicted time of the client's closest approach to the sphere
  int64_t bytes = 0;
  // Salient pushes: the sectors add to those the client holds of this revision (it merges them,
  // mapstore::MergeSalientSectors), and the sectors it holds after the push; otherwise the push
  // replaces what it holds and held_after = sectors.
  bool adds = false;
  uint32_t held_after = 0;
};

struct StreamPlan {
  std::vector<PlannedPush> pushes;  // in order
  std::vector<SphereId> drops;
  int64_t kept_bytes = 0;  // bytes of needed spheres the client already holds
};

struct PlannerOptions {
  double full_lead_s = 1.5;  // see the header comment. Default 1.5 s.
  double min_speed = 0.2;   // m/s; slower counts as stationary
  // A held sphere lacking a sector the view wants is pushed again once the client's closest
  // approach to it is at most this far ahead (a stationary client: at once). Default 1 s.
  double sector_lead_s = 1.0;
  // How much narrower (degrees of half angle) the cone of StreamCandidate::needed_sectors is than
  // the client's view_half_angle (the stream reactor computes the masks). Default 10 (the lean
  // client's margin is 5: a sector the camera sees less than 5 degrees of is not re-pushed; demo
  // city, seed 1, 10 Mbit/s: 34 sector additions -> 21, 27.0 -> 25.6 KB/m, the same ATE:
  // docs/PERFORMANCE.md).
  double sector_add_slack_deg = 10.0;
  // Spacing of the predicted path's points for the nearest-N selection (at most 128 points; a
  // longer path is sampled more coarsely). Default 1 m.
  double path_step_m = 1.0;
  // PlanStreamOnLink (see the header comment). Defaults: steps of 2.5 m; a push is late when it
  // would arrive more than 0.25 s after the closest approach (a sphere that becomes one of the
  // nearest beside the vehicle is due at once); one step down when the link has twice the rate
  // the lower plan needs.
  double adaptive_step_m = 2.5;
  double late_grace_s = 0.25;
  double down_headroom = 2.0;
};

// What the stream's link carries: the rate at which it took the pushes (bytes a second while a
// write waited on it; 0 = not known yet) and the bytes queued before the plan's first push.
struct LinkEstimate {
  double rate_bytes_per_s = 0;
  int64_t queued_bytes = 0;
};

// The pushes of `plan` that would arrive after the closest approach to their sphere plus
// grace_s on `link` (0 when the rate is not known).
int LatePushes(const StreamPlan& plan, const LinkEstimate& link, double grace_s);

StreamPlan PlanStream(const StreamClientState& state, const std::vector<StreamCandidate>& candidates,
                      const PlannerOptions& options = {});

// PlanStream with the spacing the link allows. *level is the thinning step (0 = the client's
// sphere_spacing; k = k * adaptive_step_m, at most max_sphere_spacing), carried from one plan of a
// stream to the next; *spacing (when not null) is the spacing planned with.
StreamPlan PlanStreamOnLink(const StreamClientState& state, const std::vector<StreamCandidate>& candidates,
                            const LinkEstimate& link, int* level, double* spacing = nullptr,
                            const PlannerOptions& options = {});

// The bounding box of the predicted path grown by the radius (where candidates are looked up).
Box3 PredictionBox(const StreamClientState& state);

}  // namespace spheremap::server
