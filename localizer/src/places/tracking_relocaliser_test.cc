// TrackingRelocaliser: which relocaliser answers (the frame alone, near the hint or not; the run
// of kept frames once there is one and the frame has an odometry pose), what the tracker is given
// (AttachTo), and frames that cannot be kept.

#include "localizer/places/tracking_relocaliser.h"

#include <atomic>
#include <chrono>
#include <mutex>
#include <set>
#include <thread>

#include "localizer/places/sequence_relocaliser.h"

#include "matchers.h"

namespace spheremap::localizer::places {
namespace {

const CameraModel kCamera = CameraModel::Pinhole(64, 48, 50, 50, 31.5, 23.5);

// A map whose ranking always fails with a recognisable message (the sequence path's answer).
SequenceMapAccess FailingMap() {
  SequenceMapAccess m;
  m.rank = [](FrameView, const PlaceQueryOptions&) -> Result<std::vector<PlaceCandidate>> {
    return absl::UnavailableError("the sequence's map was asked");
  };
  m.sphere_pose = [](SphereId) -> Result<SE3d> { return absl::NotFoundError("no sphere"); };
  m.nearest = [](const Eigen::Vector3d&, int) -> Result<std::vector<NearestSphere>> { return std::vector<NearestSphere>{}; };
  m.load = [](SphereId) -> Result<CandidateVerifier::LoadedSphere> { return absl::NotFoundError("no sphere"); };
  return m;
}

struct SingleCalls {
  int calls = 0;
  std::optional<Eigen::Vector3d> prior;
  double radius = -1;
  SingleFrameRelocaliser Fn() {
    return [this](FrameView image, const CameraModel& cam, const std::optional<Eigen::Vector3d>& p, double r) {
      ++calls;
      prior = p;
      radius = r;
      EXPECT_EQ(image.rgb.width, cam.width);
      MapRelocaliseResult out;
      out.ok = true;
      out.T_world_camera = SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(1, 2, 3));
      return Result<MapRelocaliseResult>(out);
    };
  }
};

TEST(TrackingRelocaliser, SingleFramesSearchNearTheHintUnlessTheRadiusIsZero) {
  const ImageU8 image(64, 48, 3, 100);
  const Eigen::Vector3d hint(10, 0, 5);
  SingleCalls near;
  TrackingRelocaliser t(kCamera, near.Fn(), std::nullopt, 100);
  const RelocaliseAttempt a = t.Relocalise(image, 7, hint, std::nullopt);
  EXPECT_TRUE(a.ok);
  EXPECT_EQ(a.T_world_camera.translation(), Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(near.calls, 1);
  ASSERT_TRUE(near.prior.has_value());
  EXPECT_EQ(*near.prior, hint);
  EXPECT_EQ(near.radius, 100);
  EXPECT_EQ(t.last_frames(), 1);
  SingleCalls whole;
  TrackingRelocaliser everywhere(kCamera, whole.Fn(), std::nullopt, 0);
  everywhere.Relocalise(image, 7, hint, SE3d());
  EXPECT_FALSE(whole.prior.has_value());
}

TEST(TrackingRelocaliser, KeptFramesAndAnOdometryPoseRelocaliseFromTheSequence) {
  const ImageU8 image(64, 48, 3, 100);
  SingleCalls single;
  TrackingRelocaliser t(kCamera, single.Fn(), SequenceRelocaliser(FailingMap()), 100);
  TrackerOptions o;
  t.AttachTo(&o);
  ASSERT_TRUE(o.relocalise && o.observe && o.forget);
  // Nothing kept yet: the frame alone.
  EXPECT_TRUE(o.relocalise(FrameImage{image, "png bytes", {}}, 0, std::nullopt, SE3d()).ok);
  EXPECT_EQ(single.calls, 1);
  // Two frames kept (ranked only when needed): the sequence answers (here: its map's error).
  o.observe(FrameImage{image, "", {}}, 3, SE3d());
  o.observe(FrameImage{image, "", {}}, 6, SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, 3)));
  EXPECT_OK(t.last_observe_status());
  const RelocaliseAttempt a = o.relocalise(FrameImage{image, "", {}}, 9, std::nullopt, SE3d());
  EXPECT_FALSE(a.ok);
  EXPECT_NE(a.message.find("the sequence's map was asked"), std::string::npos) << a.message;
  EXPECT_EQ(t.last_frames(), 3);
  EXPECT_EQ(single.calls, 1);
  // Without the frame's odometry pose (VO lost it): the frame alone.
  EXPECT_TRUE(o.relocalise(FrameImage{image, "", {}}, 10, std::nullopt, std::nullopt).ok);
  EXPECT_EQ(single.calls, 2);
  // The odometry was lost: the kept frames are forgotten.
  o.forget();
  EXPECT_TRUE(o.relocalise(FrameImage{image, "", {}}, 11, std::nullopt, SE3d()).ok);
  EXPECT_EQ(single.calls, 3);
  // A frame that does not match the camera is not kept, and says why.
  o.observe(FrameImage{ImageU8(32, 24, 3, 0), "", {}}, 12, SE3d());
  EXPECT_THAT(t.last_observe_status(), testing::StatusIs(absl::StatusCode::kInvalidArgument, "camera"));
}

TEST(TrackingRelocaliser, ErrorsBecomeMessages) {
  const RelocaliseAttempt a = ToAttempt(absl::NotFoundError("no place models"));
  EXPECT_FALSE(a.ok);
  EXPECT_EQ(a.message, "no place models");
  MapRelocaliseResult refused;
  refused.message = "ambiguous";
  EXPECT_EQ(ToAttempt(refused).message, "ambiguous");
  // Without a sequence the tracker gets no observer.
  TrackingRelocaliser t(kCamera, nullptr, std::nullopt, 0);
  TrackerOptions o;
  t.AttachTo(&o);
  EXPECT_TRUE(o.relocalise);
  EXPECT_FALSE(o.observe);
  EXPECT_FALSE(o.relocalise(FrameImage{ImageU8(64, 48, 3, 0), "", {}}, 0, std::nullopt, std::nullopt).ok);
}

// SequenceRelocaliser::RankKept: the kept frames ranked lazily, on two threads, once each; a frame
// whose ranking fails stays unranked (and is ranked again next time) while the others stay ranked.
TEST(SequenceRelocaliserRankKept, RanksEachKeptFrameOnceOnTwoThreadsAndKeepsWhatSucceeded) {
  std::atomic<int> calls{0}, failing_calls{0};
  std::mutex mu;
  std::set<std::thread::id> threads;
  SequenceMapAccess m = FailingMap();
  m.rank = [&](FrameView image, const PlaceQueryOptions&) -> Result<std::vector<PlaceCandidate>> {
    ++calls;
    {
      std::lock_guard<std::mutex> lock(mu);
      threads.insert(std::this_thread::get_id());
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(30));  // long enough for both threads to start
    if (image.rgb.data[0] == 7) {
      ++failing_calls;
      return absl::UnavailableError("this frame's ranking failed");
    }
    PlaceCandidate c;
    c.sphere = image.rgb.data[0];
    return std::vector<PlaceCandidate>{c};
  };
  SequenceRelocaliser seq(m);
  for (int f = 0; f < 6; ++f) {
    const ImageU8 img(64, 48, 3, uint8_t(f == 3 ? 7 : 10 + f));  // frame 3 fails
    ASSERT_OK(seq.AddFrame(img, kCamera, SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(f, 0, 0))));
  }
  EXPECT_EQ(calls, 0);  // lazily: nothing ranked yet
  const Status st = seq.RankKept();
  EXPECT_EQ(st.code(), absl::StatusCode::kUnavailable) << st;
  EXPECT_EQ(calls, 6);
  EXPECT_EQ(threads.size(), 2u);
  // Again: only the frame that failed is asked again.
  EXPECT_EQ(seq.RankKept().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(calls, 7);
  EXPECT_EQ(failing_calls, 2);
}

TEST(SequenceRelocaliserRankKept, OneThreadAndNothingToRank) {
  std::atomic<int> calls{0};
  std::set<std::thread::id> threads;
  SequenceMapAccess m = FailingMap();
  m.rank = [&](FrameView, const PlaceQueryOptions&) -> Result<std::vector<PlaceCandidate>> {
    ++calls;
    threads.insert(std::this_thread::get_id());  // one thread: no lock needed
    return std::vector<PlaceCandidate>{};
  };
  SequenceRelocaliseOptions o;
  o.rank_threads = 1;
  SequenceRelocaliser seq(m, o);
  EXPECT_OK(seq.RankKept());  // no kept frame
  for (int f = 0; f < 4; ++f) ASSERT_OK(seq.AddFrame(ImageU8(64, 48, 3, 50), kCamera, SE3d()));
  EXPECT_OK(seq.RankKept());
  EXPECT_EQ(calls, 4);
  EXPECT_EQ(threads.size(), 1u);
  EXPECT_EQ(*threads.begin(), std::this_thread::get_id());
  EXPECT_OK(seq.RankKept());  // all ranked: nothing asked
  EXPECT_EQ(calls, 4);
}

}  // namespace
}  // namespace spheremap::localizer::places
