#pragma once
// SphereStreamer: the client side of StreamSpheres (Meilland et al. 2015, 6.2: "a parallel thread
// streams out the farthest spheres and streams in new ones with respect to the current camera
// pose").
//
// A reader thread receives what the server pushes (the salient level, and with full_levels the
// full level after it, in order of predicted need) into a cache of encoded spheres bounded in bytes (farthest from the
// client evicted first; the server's drop lists are applied too). A control thread sends the
// client's pose, velocity and cache contents to the server (at most `update_hz`) and decodes the
// spheres nearest the client's predicted position into registration references, so that the
// localisation thread never decodes and never waits on the network: Nearest() returns what is
// decoded now.
//
//   auto streamer = SphereStreamer::Start(client, {});
//   streamer->UpdatePose(position, velocity);        // every frame, non-blocking
//   auto refs = streamer->Nearest(position, 2, 10);  // decoded references, nearest first
//
// Memory: `cache_bytes` of encoded spheres plus `decoded_spheres` decoded references (about
// 40 bytes per salient point: ~15 MB for a 2048x1024 sphere with 3 levels of 120,000 points).
// Thread-safety: every method may be called from any thread.

#include <cmath>
#include <memory>
#include <vector>

#include "client/disk_cache.h"
#include "client/map_client.h"
#include "localizer/tracking/reference_source.h"

namespace spheremap::client {

struct StreamerOptions {
  int64_t cache_bytes = int64_t(64) << 20;  // encoded spheres held. Default 64 MiB.
  double horizon_s = 3.0;                  // how far ahead the server predicts. Default 3 s.
  // Metres around the predicted path. Default 15 m, the tracker's max_distance: a sphere farther
  // from the path is never registered on (30 m, the full stream's, sent 2x the bytes for the same
  // ATE: docs/PERFORMANCE.md, bench-stream).
  double radius = 15.0;
  int decoded_spheres = 4;                 // references kept decoded. Default 4.
  double decode_lookahead_s = 0.5;         // decode for where the client will be. Default 0.5 s.
  double update_hz = 10;                   // state messages per second at most. Default 10.
  std::vector<Channel> channels = {Channel::kIntensity, Channel::kDepth, Channel::kSaliency};
  // The lean stream (default): the server sends each sphere's salient level only and the spheres
  // are registered on it (localizer::RegistrationReference::FromSalient). true: the full level
  // too (`channels`), registered on as before; a map without a salient level with gradients
  // needs it.
  bool full_levels = false;
  // Half the angle the camera sees around its forward axis, with a margin (radians): the salient
  // level is sent as the sectors within it of the orientation given by UpdateView. 0 = the whole
  // sphere (a spherical camera). A pinhole: atan(width / 2 fx) plus ~10 degrees.
  double view_half_angle = 0;
  // Metres between the spheres streamed (StreamSpheresRequest.sphere_spacing): a sphere closer
  // than this to one held or sent is not sent. Default 0, every sphere near the path: thinning
  // halves the bytes but is not reliable yet (demo city, seed 1: 3 m and 5 m kept the ATE at
  // 3.0-3.1 cm with 37.6 and 24.6 KB/m, 4 m ended 1.16 m off; the small test city lost a frame
  // at 5 m: docs/PERFORMANCE.md).
  double sphere_spacing = 0;
  // Metres the server may thin to while the link cannot bring every needed sphere before the
  // vehicle reaches it (StreamSpheresRequest.max_sphere_spacing; server/stream_planner.h
  // PlanStreamOnLink): a link that keeps up is never thinned. Default 5 m (3 Mbit/s at 20 m/s:
  // demo city, seed 1, 0 lost, ATE 3.07-3.12 cm; 2.5 m there: 0 lost, 2.97 cm, but the streamed
  // tracking test's denser city then lost 9 of 100 frames: docs/PERFORMANCE.md); 0 = never.
  double max_sphere_spacing = 5;
  // Only the spheres among this many nearest of some point of the predicted path are streamed
  // (StreamSpheresRequest.nearest_spheres, at most 16): the tracker registers on its two nearest
  // spheres (TrackerOptions::spheres), one more is the margin for a path that is not where it was
  // predicted. Default 3; 0 = every sphere within `radius` of the path.
  int nearest_spheres = 3;
  // The salient level's tiers streamed (StreamSpheresRequest.salient_tiers; mapstore/codec.h):
  // 1 (default) = tier 0, the more salient half of each sector: the tracker registers with a
  // motion prior, and the same drive ends at the same ATE from half the bytes (docs/PERFORMANCE.md);
  // 0 = all tiers (a registration that must match the full level's pose within 2 mm).
  int salient_tiers = 1;
  // Nice value of the decoding thread (Linux; ignored where threads have no nice value): decoding
  // ahead is background work that should not take the core of the registration that needs the
  // spheres less urgently than it needs the CPU. Default 5; 0 or less leaves the priority as it is.
  int decode_nice = 5;
  // The persistent cache (client/disk_cache.h), shared; nullptr = none. Every sphere received is
  // stored in it, and before each state message the spheres it holds near the predicted path
  // (within `radius` of it, and with nearest_spheres those the planner's nearest-N selection
  // would send: core/path_nearest.h) are loaded, verified, and announced as held, so that the server sends
  // only what is missing (a sector, a level) or newer (a revision: the new copy replaces the
  // cached one). A corrupt entry is erased and fetched again. A sphere the server drops while it
  // is near the predicted path (deleted, thinned out) is not loaded from the disk again in this
  // stream; one dropped behind the client is, when the route comes back to it.
  std::shared_ptr<DiskCache> disk_cache;
  // Entries loaded from the disk per state message at most (~1 ms each): all the server would
  // otherwise send now, for a path of a few hundred metres of spheres.
  int disk_loads_per_update = 256;
  // A stream the server ends (a replica draining) or that breaks (UNAVAILABLE: a replica gone) is
  // opened again on the client's channel, which a list of replicas balances to a live one
  // (client/channel.h), with the cache as it is: the first state message of the new stream says
  // what is held, so nothing held is sent again. Given up (status() then says why) after this
  // many streams in a row ended without a message (no replica answers: ~0.6 s of attempts with the
  // default backoff); 0 = never resumed. Default 5.
  int max_failed_resumes = 5;
  // Wait before opening the stream again (doubled for each failed attempt in a row, at most 1 s).
  double resume_backoff_s = 0.02;
};

// The options of the full stream (the path before the lean one): every sphere within 30 m of the
// path, every level and channel (view synthesis, inspection, map building, a map without a salient
// level with gradients).
StreamerOptions FullLevelStreaming();

// The view_half_angle for a camera: 0 (the whole sphere) for a spherical camera, else half its
// horizontal field of view plus `margin_rad` (default 5 degrees: the sphere is seen from
// elsewhere than the camera, and the camera turns before the next state message; chosen on the
// demo city's seed 1: 10 degrees sent a third sector more often for the same ATE).
double ViewHalfAngleOf(const CameraModel& camera, double margin_rad = 5 * M_PI / 180);

struct StreamerCounters {
  int64_t hits = 0;        // Nearest(): the nearest held sphere was decoded
  int64_t misses = 0;      // Nearest(): a nearer sphere was held but not decoded yet (a farther one served)
  int64_t stalls = 0;      // Nearest(): nothing usable within the distance asked
  int64_t nearest_waits = 0;      // WaitForNearest() calls that had to wait
  double nearest_wait_ms = 0;     // time spent in them
  int64_t bytes_received = 0;
  int64_t spheres_received = 0;   // full level
  int64_t salient_received = 0;   // salient-only level (whole pushes and sector additions)
  int64_t sector_adds = 0;        // of those, pushes of sectors added to a held sphere
  int64_t sector_add_bytes = 0;   // their blob bytes
  int64_t thinned_pushes = 0;     // pushes planned with a spacing above sphere_spacing (a late link)
  double max_plan_spacing = 0;    // the largest such spacing (m)
  int64_t drops = 0;              // evicted on the server's word
  int64_t evictions = 0;          // evicted for the byte budget
  int64_t decoded = 0;
  int64_t decode_errors = 0;
  double decode_ms = 0;           // total time spent decoding (control thread)
  int64_t cache_bytes = 0;        // encoded bytes held now
  int64_t cached_spheres = 0;
  int64_t state_messages = 0;
  int64_t disk_loads = 0;         // spheres loaded from the disk cache
  int64_t disk_load_errors = 0;   // entries that failed verification (erased, fetched again)
  int64_t disk_stores = 0;
  int64_t disk_store_errors = 0;
  int64_t resumes = 0;            // streams opened again after the server ended one or it broke
  double resume_gap_ms = 0;       // longest time from a stream's end to the next stream's first message
};

// The tracker's reference source over a server (localizer/tracking/reference_source.h).
class SphereStreamer final : public localizer::ReferenceSource {
 public:
  // Opens the stream on `client`'s map; `client` must outlive the streamer.
  static Result<std::unique_ptr<SphereStreamer>> Start(MapClient& client, const StreamerOptions& options = {});
  ~SphereStreamer();  // cancels the stream and joins its threads

  // A velocity that is not finite counts as zero; one faster than proto::kMaxStreamSpeed is
  // clamped to it.
  void UpdatePose(const Eigen::Vector3d& position, const Eigen::Vector3d& velocity) override;
  void UpdateView(const Eigen::Quaterniond& R_world_camera) override;
  // Decoded references nearest `position` within `max_distance` (nearest first, at most k).
  std::vector<std::shared_ptr<const localizer::ReadySphere>> Nearest(const Eigen::Vector3d& position, int k,
                                                          double max_distance) override;
  // Blocks until Nearest(position, 1, max_distance) would return a sphere, or the timeout.
  bool WaitUntilReady(const Eigen::Vector3d& position, double max_distance, double timeout_s) override;
  // Blocks while the nearest sphere held (full level, within max_distance) is not decoded yet
  // but a farther one is, at most timeout_s: registering against a farther sphere because the
  // decoder is a sphere behind costs accuracy (measured: 0.4 m jumps when the localiser ran
  // ahead of the decoder). Returns true when the nearest held sphere is decoded or none is held.
  bool WaitForNearest(const Eigen::Vector3d& position, double max_distance, double timeout_s) override;

  StreamerCounters counters() const;
  // The server the stream is on now, as gRPC names it ("ipv4:127.0.0.1:50051"; empty before its
  // first message): which replica of a list serves this client.
  std::string peer() const;
  // The stream's error, OK while it runs (and while a broken stream is being resumed).
  Status status() const override;

  struct Impl;

 private:
  SphereStreamer() = default;
  std::unique_ptr<Impl> impl_;
};

}  // namespace spheremap::client
