// The tracker (localizer/tracking/tracker.h) against a map served in-process and streamed: stereo VO
// fused with map registration (a correction every 10 frames keeps the trajectory within a bound
// that VO alone drifts past), the client relocalising by itself when tracking is lost (a gap in
// the run), and the same trajectory from the map file as from the server.

#include "core/image_io.h"
#include "localizer/tracking/tracker.h"

#include <algorithm>
#include <chrono>
#include <thread>
#include <cmath>
#include <optional>
#include <utility>

#include "client/map_client.h"
#include "client/sphere_streamer.h"
#include "localizer/tracking/map_reference_source.h"
#include "localizer/mapping/build_gt.h"
#include "localizer/run_io.h"
#include "localizer/synth/runs.h"
#include "mapstore/map_store.h"
#include "matchers.h"
#include "server/map_server.h"
#include "support/link_proxy.h"

#include <sqlite3.h>

namespace spheremap::client {
namespace {

namespace fs = std::filesystem;
using localizer::TrackedFrame;
using localizer::TrackerOptions;
using localizer::TrackSummary;

class StreamedTrackingTest : public ::testing::Test {
 protected:
  // A one-block city: spheres (1024x512) every 2 m over 170 m of the route, and a stereo query run
  // (640x480, 0.5 m baseline, 1 m per frame, other lane, other light, traffic) over 150 m of it.
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    localizer::synth::SynthOptions so;
    so.world.route_blocks_x = 1;
    so.world.route_blocks_y = 1;
    so.world.block_pitch = 60;
    so.mapping.length = 170;
    so.query.start = 8;
    so.query.length = 150;
    auto synth = localizer::synth::WriteSynthRuns(so, dir_->path() / "world");
    ASSERT_TRUE(synth.ok()) << synth.status();
    auto mapping = localizer::OpenRun(dir_->path() / "world" / "mapping");
    ASSERT_TRUE(mapping.ok()) << mapping.status();
    fs::create_directories(dir_->path() / "maps");
    mapstore::Options mo;
    mo.map_name = "city";
    auto store = mapstore::MapStore::Open(mo, dir_->path() / "maps" / "city.db");
    ASSERT_TRUE(store.ok()) << store.status();
    localizer::BuildGtOptions bo;
    ASSERT_TRUE(localizer::BuildMapFromGroundTruth(*mapping, **store, bo).ok());
    store->reset();
    server::ServerOptions o;
    o.maps_dir = dir_->path() / "maps";
    o.listen = "127.0.0.1:0";
    auto s = server::MapServer::Start(o);
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = s->release();
    auto query = localizer::OpenRun(dir_->path() / "world" / "query0");
    ASSERT_TRUE(query.ok()) << query.status();
    query_ = new localizer::Run(std::move(*query));
  }
  static void TearDownTestSuite() {
    delete query_;
    delete server_;
    delete dir_;
  }

  struct Localised {
    TrackSummary summary;
    std::vector<TrackedFrame> frames;
    double max_error_m = 0;  // against the ground truth, every frame
  };
  // Tracks `run` against the served map, streamed.
  static Result<Localised> Localise(const localizer::Run& run, const TrackerOptions& options) {
    ClientOptions co;
    co.address = "127.0.0.1:" + std::to_string(server_->port());
    co.map = "city";
    SM_ASSIGN_OR_RETURN(auto client, MapClient::Connect(co));
    SM_ASSIGN_OR_RETURN(auto streamer, SphereStreamer::Start(*client, StreamerOptions()));
    return Track(run, *streamer, options);
  }
  // A client of the served city through a shaped link (the link outlives the client).
  struct Shaped {
    std::unique_ptr<support::LinkProxy> link;
    std::unique_ptr<MapClient> client;
  };
  static Result<Shaped> ThroughLink(double rate_bps, double rtt_s) {
    support::LinkProfile p;
    p.rate_bps = rate_bps;
    p.delay_s = rtt_s / 2;
    Shaped out;
    SM_ASSIGN_OR_RETURN(out.link, support::LinkProxy::Start("127.0.0.1", server_->port(), p));
    ClientOptions co;
    co.address = "127.0.0.1:" + std::to_string(out.link->port());
    co.map = "city";
    SM_ASSIGN_OR_RETURN(out.client, MapClient::Connect(co));
    return out;
  }
  static Result<Localised> Track(const localizer::Run& run, localizer::ReferenceSource& source,
                                 const TrackerOptions& options) {
    Localised out;
    SM_ASSIGN_OR_RETURN(out.summary, TrackRun(run, source, *run.frames[0].ground_truth, options,
                                              [&](const TrackedFrame& f) { out.frames.push_back(f); }));
    for (const TrackedFrame& f : out.frames) {
      const double e = (f.estimate.translation() - run.frames[f.index].ground_truth->translation).norm();
      out.max_error_m = std::max(out.max_error_m, e);
    }
    return out;
  }
  static TrackerOptions VoOptions(int correct_every) {
    TrackerOptions o;
    o.vo = true;
    o.correct_every = correct_every;
    return o;
  }

  // The served map's uuid (the disk cache's key).
  static std::string cache_uuid() {
    auto store = mapstore::MapStore::Open(mapstore::Options(), dir_->path() / "maps" / "city.db");
    return store.ok() ? (*store)->GetMapInfo()->uuid : "";
  }

  static testing::TempDir* dir_;
  static server::MapServer* server_;
  static localizer::Run* query_;
};
testing::TempDir* StreamedTrackingTest::dir_ = nullptr;
server::MapServer* StreamedTrackingTest::server_ = nullptr;
localizer::Run* StreamedTrackingTest::query_ = nullptr;

// Fused: 0.20 m in most runs, 0.26 m when a sphere was not decoded in time for a correction;
// VO alone 0.83 m.
constexpr double kBoundM = 0.35;

TEST_F(StreamedTrackingTest, VoAloneDriftsPastTheBoundAndACorrectionEveryTenFramesKeepsWithinIt) {
  ASSERT_OK_AND_ASSIGN(Localised alone, Localise(*query_, VoOptions(0)));
  ASSERT_OK_AND_ASSIGN(Localised fused, Localise(*query_, VoOptions(10)));
  const int n = static_cast<int>(query_->frames.size());
  std::printf("max error over %d frames: VO alone %.3f m, VO + correction every 10 frames %.3f m (%d corrections)\n", n,
              alone.max_error_m, fused.max_error_m, fused.summary.converged);
  EXPECT_GT(alone.max_error_m, kBoundM);
  EXPECT_LT(fused.max_error_m, kBoundM);
  // VO alone never sees the map, and says it is lost once it drove max_unanchored_m without it.
  EXPECT_EQ(alone.summary.converged, 0);
  EXPECT_EQ(alone.summary.vo + alone.summary.lost, n);
  EXPECT_GT(alone.summary.lost, 0);
  EXPECT_EQ(alone.frames.back().status, "lost");
  EXPECT_EQ(fused.summary.lost, 0);
  EXPECT_GE(fused.summary.converged, n / 10);
  EXPECT_LE(fused.summary.converged, n / 10 + 4);  // corrections at the cadence, few retries
  EXPECT_EQ(fused.summary.converged + fused.summary.vo, n);
  for (const TrackedFrame& f : fused.frames) {
    EXPECT_TRUE(f.vo_ok) << "frame " << f.index;
    if (f.index % 10 == 0) {
      EXPECT_TRUE(f.correction) << "frame " << f.index;
    }
    EXPECT_TRUE(f.status == "converged" || f.status == "vo") << f.status;
  }
}

TEST_F(StreamedTrackingTest, TrackingLostAtAGapRelocalisesByItselfAndSaysSo) {
  // 25 m of the run are missing: VO loses its tracks and the map registration from the predicted
  // pose fails. The relocaliser stands in for place recognition (tested in localizer/places):
  // it is handed the frame that needs it and answers with that frame's surveyed pose.
  localizer::Run gap = *query_;
  const size_t cut = 40;
  gap.frames.erase(gap.frames.begin() + cut, gap.frames.begin() + cut + 25);
  std::vector<size_t> asked;
  TrackerOptions o = VoOptions(10);
  // What a sequence relocaliser would be given: every 3rd frame VO tracked with its VO pose,
  // forgotten when VO loses its tracks; the relocalised frame's VO pose.
  std::vector<std::pair<size_t, SE3d>> observed;
  std::vector<size_t> forgotten_at;  // observed.size() when forget was called
  std::optional<SE3d> asked_odom;
  o.observe = [&](FrameView image, size_t frame, const SE3d& T_odom_camera) {
    EXPECT_EQ(image.rgb.width, 640);
    EXPECT_FALSE(image.encoded.empty());
    observed.emplace_back(frame, T_odom_camera);
  };
  o.forget = [&] { forgotten_at.push_back(observed.size()); };
  o.relocalise = [&](FrameView image, size_t frame, const std::optional<Eigen::Vector3d>& hint,
                     const std::optional<SE3d>& T_odom_camera) {
    asked.push_back(frame);
    if (asked.size() == 1) asked_odom = T_odom_camera;
    EXPECT_EQ(image.rgb.width, 640);
    // The frame's file as it was read: it decodes to the same image.
    const Result<ImageU8> decoded = DecodeRgb(image.encoded);
    EXPECT_TRUE(decoded.ok() && decoded->data == image.rgb.data);
    EXPECT_TRUE(hint.has_value());
    localizer::RelocaliseAttempt a;
    a.ok = true;
    a.T_world_camera = SE3d::FromPose(*gap.frames[frame].ground_truth);
    return a;
  };
  ASSERT_OK_AND_ASSIGN(Localised r, Localise(gap, o));
  ASSERT_FALSE(asked.empty());
  EXPECT_GE(asked.front(), cut);
  EXPECT_LT(asked.front(), cut + o.lost_after + 2);
  EXPECT_EQ(r.summary.relocalised, 1);
  EXPECT_EQ(r.frames[asked.front()].status, "relocalised");
  EXPECT_EQ(r.frames[asked.front()].relocalisation, "ok");
  // Before the relocalisation the frames at the gap were lost and said so (VO lost its tracks at
  // the gap; the VO poses after it are not anchored to the map).
  EXPECT_FALSE(r.frames[cut].vo_ok);
  for (size_t i = cut; i < asked.front(); ++i) EXPECT_EQ(r.frames[i].status, "lost") << "frame " << i;
  // After it, tracking resumes: the rest of the run within the bound.
  double after = 0;
  for (size_t i = asked.front(); i < r.frames.size(); ++i) {
    after = std::max(after, (r.frames[i].estimate.translation() - gap.frames[i].ground_truth->translation).norm());
    if (i > asked.front()) {
      EXPECT_TRUE(r.frames[i].localised()) << "frame " << i << ": " << r.frames[i].status;
    }
  }
  EXPECT_LT(after, kBoundM);
  // The observed frames: every 3rd, none at the gap (VO lost there and forgot what came before),
  // their VO poses chained as the true motion between them (within 10 cm + 5% of it: VO's local
  // error over 3 frames reached 4%).
  ASSERT_GE(observed.size(), 5u);
  ASSERT_FALSE(forgotten_at.empty());
  for (size_t k = 0; k < observed.size(); ++k) {
    EXPECT_EQ(observed[k].first % 3, 0u);
    EXPECT_NE(observed[k].first, cut);
    if (k == 0 || std::count(forgotten_at.begin(), forgotten_at.end(), k)) continue;
    const auto& [a, Ta] = observed[k - 1];
    const auto& [b, Tb] = observed[k];
    const SE3d truth = SE3d::FromPose(*gap.frames[a].ground_truth).inverse() * SE3d::FromPose(*gap.frames[b].ground_truth);
    EXPECT_LT(((Ta.inverse() * Tb).translation() - truth.translation()).norm(), 0.1 + 0.05 * truth.translation().norm())
        << "frames " << a << "-" << b;
  }
  EXPECT_EQ(forgotten_at.front(), static_cast<size_t>(std::count_if(observed.begin(), observed.end(), [&](const auto& x) {
              return x.first < cut;
            })));
  // VO tracked the relocalised frame again (the gap was a few frames before): its pose came along.
  EXPECT_TRUE(asked_odom.has_value());

  // A relocaliser that finds nothing: the frames are reported lost, the run goes on, it is asked
  // again every lost_after frames.
  asked.clear();
  o.relocalise = [&](FrameView, size_t frame, const std::optional<Eigen::Vector3d>&, const std::optional<SE3d>&) {
    asked.push_back(frame);
    localizer::RelocaliseAttempt a;
    a.message = "no place";
    return a;
  };
  o.max_frames = cut + 12;
  ASSERT_OK_AND_ASSIGN(Localised lost, Localise(gap, o));
  EXPECT_EQ(lost.summary.relocalised, 0);
  EXPECT_GE(asked.size(), 2u);
  EXPECT_EQ(lost.summary.lost, static_cast<int>(o.max_frames - cut));  // from the gap on
  EXPECT_EQ(lost.frames[asked.front()].relocalisation, "no place");
}

TEST_F(StreamedTrackingTest, AfterABlankFrameVoReanchorsOnTwoAgreeingCorrections) {
  // One blank stereo pair (a camera glitch): VO loses its tracks, the map registration fails,
  // nothing relocalises. The VO poses after it are not anchored until two corrections in a row
  // agree on where the VO track is; one re-anchors a frame earlier.
  localizer::Run blank = *query_;
  const size_t k = 33;
  const fs::path grey = dir_->path() / "grey.png";
  ASSERT_OK(SaveRgbPng(grey, ImageU8(640, 480, 3, 128)));
  blank.frames[k].rgb = blank.frames[k].right = grey.string();
  TrackerOptions o = VoOptions(10);
  o.max_frames = k + 12;
  for (int agree : {2, 1}) {
    o.reanchor_agree = agree;
    ASSERT_OK_AND_ASSIGN(Localised r, Localise(blank, o));
    EXPECT_FALSE(r.frames[k].vo_ok);
    EXPECT_EQ(r.frames[k].status, "lost");
    size_t first = k + 1;
    while (first < r.frames.size() && r.frames[first].status != "converged") ++first;
    ASSERT_LT(first, r.frames.size()) << "never re-anchored";
    for (size_t i = k; i < first; ++i) EXPECT_EQ(r.frames[i].status, "lost") << "frame " << i;
    for (size_t i = first; i < r.frames.size(); ++i) EXPECT_TRUE(r.frames[i].localised()) << "frame " << i;
    if (agree == 2) {
      EXPECT_TRUE(r.frames[first - 1].rejected.rfind("re-anchoring: 1 of 2", 0) == 0) << r.frames[first - 1].rejected;
    }
    std::printf("reanchor_agree %d: re-anchored %zu frames after the blank one, max error %.3f m\n", agree, first - k,
                r.max_error_m);
    EXPECT_LT(r.max_error_m, kBoundM);
  }
}

TEST_F(StreamedTrackingTest, MapOnlyPredictsAcrossADropoutAtConstantVelocityInTime) {
  // 6 frames (6 m, 0.6 s) missing from the stream, map-only: the frame after the dropout is
  // predicted 7 m ahead of the last, and registers. Extrapolating one frame's motion only leaves
  // it 6 m behind (beyond max_step): that registration ends metres off (measured: 7.2 m,
  // "converged" into a wrong place).
  localizer::Run dropout = *query_;
  const size_t cut = 20;
  dropout.frames.erase(dropout.frames.begin() + cut, dropout.frames.begin() + cut + 6);
  TrackerOptions o;
  o.max_frames = cut + 10;
  ASSERT_OK_AND_ASSIGN(Localised in_time, Localise(dropout, o));
  for (const TrackedFrame& f : in_time.frames) {
    if (f.status != "converged") std::printf("frame %zu: %s (%s)\n", f.index, f.status.c_str(), f.rejected.c_str());
  }
  EXPECT_EQ(in_time.summary.converged, static_cast<int>(o.max_frames));
  EXPECT_LT(in_time.max_error_m, 0.1);
  o.max_extrapolation_s = 0.1;  // one frame
  ASSERT_OK_AND_ASSIGN(Localised per_frame, Localise(dropout, o));
  std::printf("after the dropout: %.3f m off (constant velocity in time), %.3f m (one frame's motion)\n",
              (in_time.frames[cut].estimate.translation() - dropout.frames[cut].ground_truth->translation).norm(),
              (per_frame.frames[cut].estimate.translation() - dropout.frames[cut].ground_truth->translation).norm());
  EXPECT_GT((per_frame.frames[cut].estimate.translation() - dropout.frames[cut].ground_truth->translation).norm(), 1.0);
}

TEST_F(StreamedTrackingTest, TrackingTheMapFileEqualsTrackingTheServedMap) {
  // The same frames against the same map, once from the file (MapReferenceSource) and once
  // streamed by the server (SphereStreamer), map-only and fused with VO: the same poses. The
  // streamer is given the whole map decoded before the run starts, so that both sources hand the
  // tracker the same nearest spheres (a streamer's choice otherwise depends on the decoder's pace).
  ASSERT_OK_AND_ASSIGN(auto store, mapstore::MapStore::Open(mapstore::Options(), dir_->path() / "maps" / "city.db"));
  ASSERT_OK_AND_ASSIGN(MapInfo info, store->GetMapInfo());
  // Both levels: the salient one (the lean stream; the file source on the salient level) and the
  // full one.
  for (const bool lean : {true, false})
  for (const bool vo : {false, true}) {
    SCOPED_TRACE(lean ? "salient level" : "full level");
    TrackerOptions o = VoOptions(10);
    o.vo = vo;
    o.max_frames = 40;
    localizer::MapReferenceSourceOptions fo;
    fo.salient_level = lean;
    localizer::MapReferenceSource file(*store, fo);
    ASSERT_OK_AND_ASSIGN(Localised local, Track(*query_, file, o));

    ClientOptions co;
    co.address = "127.0.0.1:" + std::to_string(server_->port());
    co.map = "city";
    ASSERT_OK_AND_ASSIGN(auto client, MapClient::Connect(co));
    StreamerOptions so;
    so.full_levels = !lean;
    so.radius = 1000;  // the server's largest: the whole test map
    so.sphere_spacing = 0;  // every sphere, as the file source has
    so.nearest_spheres = 0;
    so.salient_tiers = 0;  // and every salient point
    so.decoded_spheres = static_cast<int>(info.sphere_count);
    so.cache_bytes = int64_t(4) << 30;
    ASSERT_OK_AND_ASSIGN(auto streamer, SphereStreamer::Start(*client, so));
    streamer->UpdatePose(query_->frames[0].ground_truth->translation, Eigen::Vector3d::Zero());
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (streamer->counters().decoded < info.sphere_count && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    ASSERT_OK(streamer->status());
    ASSERT_EQ(streamer->counters().decoded, info.sphere_count);
    ASSERT_OK_AND_ASSIGN(Localised served, Track(*query_, *streamer, o));

    ASSERT_EQ(local.frames.size(), served.frames.size());
    ASSERT_EQ(local.frames.size(), 40u);
    double largest = 0;
    for (size_t i = 0; i < local.frames.size(); ++i) {
      const TrackedFrame& a = local.frames[i];
      const TrackedFrame& b = served.frames[i];
      EXPECT_EQ(a.status, b.status) << "frame " << i;
      EXPECT_EQ(a.spheres, b.spheres) << "frame " << i;
      const double d = (a.estimate.translation() - b.estimate.translation()).norm();
      largest = std::max(largest, d);
      EXPECT_LT(d, 1e-9) << "frame " << i;
      EXPECT_LT((a.estimate.unit_quaternion().coeffs() - b.estimate.unit_quaternion().coeffs()).norm(), 1e-9)
          << "frame " << i;
    }
    std::printf("%s, %s: file and server trajectories differ by at most %.3g m over %zu frames (max error %.3f m)\n",
                lean ? "salient level" : "full level", vo ? "VO + map" : "map only", largest, local.frames.size(),
                local.max_error_m);
    EXPECT_EQ(local.summary.converged, served.summary.converged);
    EXPECT_GT(local.summary.converged, 0);
    EXPECT_LT(local.max_error_m, kBoundM);
    EXPECT_EQ(file.counters().decode_errors, 0);
    EXPECT_GT(file.counters().decoded, 0);
  }
}

TEST_F(StreamedTrackingTest, ThroughAShapedLinkInRealTimeNothingIsLostAndTheRepeatDriveComesFromTheDisk) {
  // The lean stream through 10 Mbit/s with 80 ms of round trip (the link), the camera at
  // its own pace (10 m/s, 10 frames a second), with a disk cache: every frame converges, no stall.
  // The first 60 m again read the spheres from the disk (the first drive went 100 m, so that it
  // received what the repeat prefetches ahead of its end): at most 10% of the first drive's bytes
  // (measured 2.6% with gRPC's own receive window, 7.5-8.1% with the client's 256 KiB, 4.8% since
  // the server re-pushes only sectors a narrower cone needs (sector_add_slack_deg): the repeat
  // received 10 pushes, 7 of them sector additions, now 5 and 2; bench-stream's demo city
  // repeats at 0.1-1.3%, the figure). A corrupt
  // entry is dropped and its sphere fetched again, and the drive is as good. (This map has a
  // sphere every 2 m: before the nearest-N selection and the salient tiers the lean stream took
  // 200-260 KB/m here and needed 30 Mbit/s; docs/PERFORMANCE.md, sessions 19 and 20.)
  testing::TempDir cache_dir;
  ASSERT_OK_AND_ASSIGN(auto cache, DiskCache::Open({cache_dir.path() / "spheres.db"}));
  TrackerOptions o;
  o.realtime = true;
  struct DriveFigures {
    Localised r;
    StreamerCounters counters;
    int64_t link_bytes = 0;
  };
  auto drive = [&](int frames) -> Result<DriveFigures> {
    o.max_frames = frames;
    SM_ASSIGN_OR_RETURN(Shaped shaped, ThroughLink(10e6, 0.08));
    auto& [link, client] = shaped;
    StreamerOptions so;
    so.view_half_angle = ViewHalfAngleOf(query_->intrinsics.camera);
    so.disk_cache = cache;
    SM_ASSIGN_OR_RETURN(auto streamer, SphereStreamer::Start(*client, so));
    DriveFigures d;
    SM_ASSIGN_OR_RETURN(d.r, Track(*query_, *streamer, o));
    d.counters = streamer->counters();
    streamer.reset();
    client.reset();
    d.link_bytes = link->counters().bytes_down;
    return d;
  };
  ASSERT_OK_AND_ASSIGN(DriveFigures first, drive(100));
  EXPECT_EQ(first.r.summary.converged, 100);
  EXPECT_EQ(first.counters.stalls, 0);
  EXPECT_EQ(first.counters.thinned_pushes, 0);  // a link that keeps up is never thinned
  EXPECT_LT(first.r.max_error_m, 0.1);
  EXPECT_GT(first.counters.salient_received, 5);
  EXPECT_EQ(first.counters.disk_stores, first.counters.salient_received);
  ASSERT_OK_AND_ASSIGN(DriveFigures second, drive(60));
  EXPECT_EQ(second.r.summary.converged, 60);
  EXPECT_EQ(second.counters.stalls, 0);
  EXPECT_GT(second.counters.disk_loads, 5);
  EXPECT_LE(second.link_bytes, first.link_bytes / 10)
      << second.link_bytes << " of " << first.link_bytes << "; received " << second.counters.salient_received
      << ", drops " << second.counters.drops << ", disk errors " << second.counters.disk_load_errors << ", evictions "
      << second.counters.evictions << ", disk entries " << cache->entries() << ", first drive stored "
      << first.counters.disk_stores << " (" << first.counters.disk_store_errors << " errors), state messages "
      << second.counters.state_messages;
  std::printf("shaped link, 10 Mbit/s 80 ms: first drive %lld bytes (%lld pushes, %lld of them sector additions), "
              "repeat %lld bytes (%lld from disk, %lld pushes, %lld sector additions of %lld bytes), "
              "max error %.3f / %.3f m, max lag %.3f s\n",
              static_cast<long long>(first.link_bytes), static_cast<long long>(first.counters.salient_received),
              static_cast<long long>(first.counters.sector_adds), static_cast<long long>(second.link_bytes),
              static_cast<long long>(second.counters.disk_loads), static_cast<long long>(second.counters.salient_received),
              static_cast<long long>(second.counters.sector_adds), static_cast<long long>(second.counters.sector_add_bytes),
              first.r.max_error_m, second.r.max_error_m, first.r.summary.max_lag_s);
  // Damage the entry of the sphere nearest the start behind the cache's back.
  ASSERT_OK_AND_ASSIGN(auto near, cache->Near(cache_uuid(), query_->frames[0].ground_truth->translation, 30));
  ASSERT_FALSE(near.empty());
  std::sort(near.begin(), near.end(), [&](const CachedSphereInfo& a, const CachedSphereInfo& b) {
    const Eigen::Vector3d& start = query_->frames[0].ground_truth->translation;
    return (a.position - start).norm() < (b.position - start).norm();
  });
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open((cache_dir.path() / "spheres.db").c_str(), &db), SQLITE_OK);
    const std::string sql = "UPDATE spheres SET data = substr(data, 1, 200) || x'5a' || substr(data, 202) WHERE id = " +
                            std::to_string(near.front().id);
    ASSERT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, nullptr), SQLITE_OK);
    sqlite3_close(db);
  }
  ASSERT_OK_AND_ASSIGN(DriveFigures third, drive(60));
  EXPECT_GE(third.counters.disk_load_errors, 1);
  EXPECT_GE(third.counters.salient_received, 1);  // fetched again
  EXPECT_EQ(third.r.summary.converged, 60);
  EXPECT_LT(third.r.max_error_m, 0.1);
  EXPECT_OK(cache->Load(cache_uuid(), near.front().id).status());  // and stored again, whole
}

TEST_F(StreamedTrackingTest, AStreamResumesOnAnotherReplicaWithItsCacheAndNoFrameIsLost) {
  // Two more servers of the same map (replicas: the same file), the client given both
  // (HOST:PORT,HOST:PORT: round robin over the healthy ones), the camera at its own pace. One
  // replica is shut down at frame 20 and started again at 45, the other shut down at 70: the
  // stream lives on at least one of them at each kill and must move at least once. Every frame
  // converges and nothing stalls.
  server::ServerOptions o;
  o.maps_dir = dir_->path() / "maps";
  o.listen = "127.0.0.1:0";
  std::unique_ptr<server::MapServer> replicas[2];
  for (auto& r : replicas) {
    ASSERT_OK_AND_ASSIGN(r, server::MapServer::Start(o));
  }
  const int port_b = replicas[0]->port();
  ClientOptions co;
  co.address = "127.0.0.1:" + std::to_string(port_b) + ",127.0.0.1:" + std::to_string(replicas[1]->port());
  co.map = "city";
  ASSERT_OK_AND_ASSIGN(auto client, MapClient::Connect(co));
  StreamerOptions so;
  so.view_half_angle = ViewHalfAngleOf(query_->intrinsics.camera);
  ASSERT_OK_AND_ASSIGN(auto streamer, SphereStreamer::Start(*client, so));
  TrackerOptions to;
  to.realtime = true;
  to.max_frames = 100;
  std::vector<std::thread> kills;
  std::mutex replicas_mu;
  Localised out;
  auto summary = TrackRun(*query_, *streamer, *query_->frames[0].ground_truth, to, [&](const TrackedFrame& f) {
    out.frames.push_back(f);
    auto later = [&](std::function<void()> act) { kills.emplace_back(std::move(act)); };
    if (f.index == 20) {
      later([&] {
        std::lock_guard<std::mutex> lock(replicas_mu);
        replicas[0]->Shutdown(std::chrono::milliseconds(100));
        replicas[0].reset();
      });
    } else if (f.index == 45) {
      later([&, port_b] {
        server::ServerOptions again = o;
        again.listen = "127.0.0.1:" + std::to_string(port_b);
        auto started = server::MapServer::Start(again);
        ASSERT_TRUE(started.ok()) << started.status();
        std::lock_guard<std::mutex> lock(replicas_mu);
        replicas[0] = std::move(*started);
      });
    } else if (f.index == 70) {
      later([&] {
        std::lock_guard<std::mutex> lock(replicas_mu);
        replicas[1]->Shutdown(std::chrono::milliseconds(100));
        replicas[1].reset();
      });
    }
  });
  for (auto& k : kills) k.join();
  ASSERT_OK(summary.status());
  const StreamerCounters c = streamer->counters();
  double max_error = 0;
  for (const TrackedFrame& f : out.frames) {
    max_error = std::max(max_error, (f.estimate.translation() - query_->frames[f.index].ground_truth->translation).norm());
  }
  std::printf("failover: %lld resumes, longest gap %.1f ms, %lld state messages, %lld pushes, max error %.3f m\n",
              static_cast<long long>(c.resumes), c.resume_gap_ms, static_cast<long long>(c.state_messages),
              static_cast<long long>(c.salient_received), max_error);
  EXPECT_OK(streamer->status());
  EXPECT_GE(c.resumes, 1);
  EXPECT_EQ(summary->converged, 100);
  EXPECT_EQ(c.stalls, 0);
  EXPECT_LT(max_error, 0.1);
}

TEST_F(StreamedTrackingTest, ALinkTooSlowForTheStreamIsThinnedAndNothingIsLost) {
  // 3 Mbit/s with 150 ms of round trip at 20 m/s (the drive re-stamped at twice its speed): the
  // link carries ~19 KB a metre, less than the lean stream takes of this map. The server thins
  // the stream while its pushes would arrive late (max_sphere_spacing, 5 m by default), and
  // every frame converges. Without it the same drive loses frames (measured below, not asserted:
  // how many depends on the machine).
  localizer::Run fast = *query_;
  for (auto& f : fast.frames) f.stamp = query_->frames[0].stamp + (f.stamp - query_->frames[0].stamp) / 2;
  TrackerOptions o;
  o.realtime = true;
  o.max_frames = 100;
  auto drive = [&](double max_spacing, StreamerCounters* counters, int64_t* link_bytes) -> Result<Localised> {
    SM_ASSIGN_OR_RETURN(Shaped shaped, ThroughLink(3e6, 0.15));
    auto& [link, client] = shaped;
    StreamerOptions so;
    so.view_half_angle = ViewHalfAngleOf(fast.intrinsics.camera);
    so.max_sphere_spacing = max_spacing;
    SM_ASSIGN_OR_RETURN(auto streamer, SphereStreamer::Start(*client, so));
    SM_ASSIGN_OR_RETURN(Localised r, Track(fast, *streamer, o));
    *counters = streamer->counters();
    streamer.reset();
    client.reset();
    *link_bytes = link->counters().bytes_down;
    return r;
  };
  StreamerCounters thinned, plain;
  int64_t thinned_bytes = 0, plain_bytes = 0;
  const StreamerOptions defaults;
  ASSERT_OK_AND_ASSIGN(Localised r, drive(defaults.max_sphere_spacing, &thinned, &thinned_bytes));
  EXPECT_EQ(r.summary.converged, 100);
  EXPECT_EQ(thinned.stalls, 0);
  EXPECT_LT(r.max_error_m, 0.1);
  EXPECT_GT(thinned.thinned_pushes, 0);
  EXPECT_LE(thinned.max_plan_spacing, defaults.max_sphere_spacing);
  ASSERT_OK_AND_ASSIGN(Localised without, drive(0, &plain, &plain_bytes));
  EXPECT_EQ(plain.thinned_pushes, 0);
  std::printf("3 Mbit/s 150 ms at 20 m/s: thinned %lld of %lld pushes, %lld bytes, %d of 100 converged, max error "
              "%.3f m; without thinning %lld bytes, %d converged, %lld stalls\n",
              static_cast<long long>(thinned.thinned_pushes), static_cast<long long>(thinned.salient_received),
              static_cast<long long>(thinned_bytes), r.summary.converged, r.max_error_m,
              static_cast<long long>(plain_bytes), without.summary.converged, static_cast<long long>(plain.stalls));
}

TEST_F(StreamedTrackingTest, BadOptionsAreInvalidArgument) {
  localizer::Run mono = *query_;
  for (auto& f : mono.frames) f.right.clear();
  mono.stereo_baseline = 0;
  EXPECT_THAT(Localise(mono, VoOptions(10)).status(), testing::StatusIs(absl::StatusCode::kInvalidArgument, "right images"));
  EXPECT_THAT(Localise(*query_, VoOptions(-1)).status(),
              testing::StatusIs(absl::StatusCode::kInvalidArgument, "correct_every"));
  TrackerOptions o = VoOptions(10);
  o.lost_after = 0;
  EXPECT_THAT(Localise(*query_, o).status(), testing::StatusIs(absl::StatusCode::kInvalidArgument, "lost_after"));
  o = VoOptions(10);
  o.reanchor_agree = 0;
  EXPECT_THAT(Localise(*query_, o).status(), testing::StatusIs(absl::StatusCode::kInvalidArgument, "reanchor_agree"));
  o = VoOptions(10);
  o.max_extrapolation_s = std::nan("");
  EXPECT_THAT(Localise(*query_, o).status(),
              testing::StatusIs(absl::StatusCode::kInvalidArgument, "max_extrapolation_s"));
}

}  // namespace
}  // namespace spheremap::client
