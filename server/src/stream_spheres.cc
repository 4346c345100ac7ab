// StreamSpheres: the bidirectional predictive stream (see server/stream_planner.h for the plan).
//
// Reads: each client message replaces the client state (pose, velocity, held spheres, budget).
// Work: one task at a time on the worker pool re-plans when the state changed and loads the next
// planned sphere into the outbox (header message, chunk messages, completion message).
// Writes: one in flight, from the outbox. The stream ends when the client half-closes, cancels or
// goes away, on an invalid message, over the update-rate limit, or when the server drains (after
// the sphere being sent).

#include <algorithm>
#include <cmath>
#include <deque>
#include <mutex>
#include <unordered_map>

#include "guard.h"
#include "link_rate.h"
#include "mapstore/codec.h"
#include "request_checks.h"
#include "map_service.h"
#include "proto/convert.h"
#include "server/stream_planner.h"
#include "sphere_payload.h"

namespace spheremap::server {
namespace {

using Req = v1::StreamSpheresRequest;
using Resp = v1::StreamSpheresResponse;
using Clock = std::chrono::steady_clock;

class StreamSpheresReactor final : public grpc::ServerBidiReactor<Req, Resp>, public ServedStream {
 public:
  StreamSpheresReactor(MapServiceImpl* service, grpc::CallbackServerContext* ctx)
      : service_(service), ctx_(ctx), start_(Clock::now()) {
    ++service_->active_streams;
    service_->AddStream(this);
    peer_ = ctx_->peer();
    if (service_->draining()) {
      std::unique_lock<std::mutex> lock(mu_);
      fail_ = grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is shutting down");
      reads_done_ = true;
      Pump(lock);
      return;
    }
    if (auto slot = service_->streams_budget.TryTake()) {
      slot_ = std::move(*slot);
    } else {
      std::unique_lock<std::mutex> lock(mu_);
      service_->refused_over_cap.fetch_add(1, std::memory_order_relaxed);
      fail_ = grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                           "server at its limit of " + std::to_string(service_->streams_budget.cap()) +
                               " concurrent streams: retry later");
      reads_done_ = true;
      Pump(lock);
      return;
    }
    StartRead(&req_);
  }

  void OnReadDone(bool ok) override {
    std::unique_lock<std::mutex> lock(mu_);
    if (!ok) {
      reads_done_ = true;
      Pump(lock);
      return;
    }
    const auto now = Clock::now();
    if (now - window_start_ > std::chrono::seconds(1)) {
      window_start_ = now;
      window_updates_ = 0;
    }
    if (++window_updates_ > service_->limits().max_stream_updates_per_s) {
      fail_ = grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                           "stream update rate over the server limit of " +
                               std::to_string(service_->limits().max_stream_updates_per_s) + " per second");
      reads_done_ = true;
      Pump(lock);
      return;
    }
    if (Status st = Apply(req_); !st.ok()) {
      fail_ = proto::ToGrpc(st);
      reads_done_ = true;
      Pump(lock);
      return;
    }
    state_changed_ = true;
    StartRead(&req_);
    Pump(lock);
  }

  void OnWriteDone(bool ok) override {
    std::unique_lock<std::mutex> lock(mu_);
    write_in_flight_ = false;
    if (ok) {
      link_rate_.Written(Seconds(write_start_), Seconds(Clock::now()), write_bytes_);
    } else {
      gone_ = true;
    }
    Pump(lock);
  }

  void OnCancel() override {
    std::unique_lock<std::mutex> lock(mu_);
    gone_ = true;
    Pump(lock);
  }

  void OnDone() override {
    service_->RemoveStream(this);
    --service_->active_streams;
    delete this;
  }

  void Drain() override {
    std::unique_lock<std::mutex> lock(mu_);
    Pump(lock);
  }

  StreamSnapshot Snapshot() override {
    std::lock_guard<std::mutex> lock(mu_);
    const auto now = Clock::now();
    StreamSnapshot s;
    s.map = store_ ? map_ : std::string();
    s.token_id = token_id_;
    s.peer = peer_;
    s.has_pose = has_pose_;
    s.pose = pose_;
    s.velocity = state_.velocity;
    s.bytes_sent = bytes_out_;
    s.spheres_sent = spheres_sent_;
    s.connected_s = std::chrono::duration<double>(now - start_).count();
    s.idle_s = std::chrono::duration<double>(now - last_message_).count();
    return s;
  }

 private:
  // Validates and applies a client message. REQUIRES: mu_ held.
  Status Apply(const Req& r) {
    if (!store_) {
      if (r.map().empty()) return absl::InvalidArgumentError("the first StreamSpheres message must name the map");
      map_ = r.map();
      SM_ASSIGN_OR_RETURN(const Identity who, service_->Admit(ctx_, "StreamSpheres", map_));
      token_id_ = who.anonymous ? std::string() : who.token_id;
      if (!who.anonymous) {
        auto slot = service_->token_streams_budget.TryTake(who.token_id);
        if (!slot) {
          service_->refused_over_cap.fetch_add(1, std::memory_order_relaxed);
          return absl::ResourceExhaustedError("token " + who.token_id + " has " +
                                              std::to_string(service_->token_streams_budget.cap()) +
                                              " streams open, its limit");
        }
        token_slot_ = std::move(*slot);
      }
      SM_ASSIGN_OR_RETURN(store_, service_->registry().Get(r.map()));
      SM_ASSIGN_OR_RETURN(full_.channels, CheckStreamChannels(r));
    } else if (!r.map().empty() && r.map() != map_) {
      return absl::InvalidArgumentError("a stream serves one map");
    }
    SM_ASSIGN_OR_RETURN(state_, CheckStreamUpdate(r));
    last_message_ = Clock::now();
    if (r.has_pose()) {
      SM_ASSIGN_OR_RETURN(pose_, proto::FromProto(r.pose()));
      has_pose_ = true;
    }
    // Pushes the client confirms are no longer ours to remember; ones it never reported after a
    // while it has evicted.
    const auto now = Clock::now();
    for (auto it = sent_.begin(); it != sent_.end();) {
      const bool reported = state_.held.count(it->first) > 0;
      if (reported || now - it->second.when > std::chrono::seconds(2)) {
        it = sent_.erase(it);
      } else {
        ++it;
      }
    }
    return absl::OkStatus();
  }

  bool Stopping() const { return gone_ || !fail_.ok() || reads_done_ || service_->draining(); }
  bool HaveWork() const { return state_changed_ || !pending_.empty(); }

  // Moves the stream forward. REQUIRES: mu_ held (through `lock`).
  void Pump(std::unique_lock<std::mutex>& lock) {
    if (finished_) return;
    if (!gone_ && !write_in_flight_ && !outbox_.empty()) {
      current_ = std::move(outbox_.front());
      outbox_.pop_front();
      write_in_flight_ = true;
      write_bytes_ = static_cast<int64_t>(current_.ByteSizeLong());
      write_start_ = Clock::now();
      bytes_out_ += write_bytes_;
      outbox_bytes_ -= write_bytes_;
      StartWrite(&current_);
    }
    if (Stopping()) {
      // Finish once nothing is in flight: after a failure or cancellation at once, otherwise after
      // the sphere being sent (the outbox) has gone out.
      const bool drained = outbox_.empty() || gone_ || !fail_.ok();
      if (!task_running_ && !write_in_flight_ && drained) {
        finished_ = true;
        grpc::Status st = !fail_.ok() ? fail_
                          : gone_     ? grpc::Status(grpc::StatusCode::CANCELLED, "client went away")
                                      : grpc::Status::OK;
        service_->Log("StreamSpheres", map_, ctx_, st, start_, bytes_out_);
        lock.unlock();
        Finish(st);
      }
      return;
    }
    if (!task_running_ && outbox_.empty() && HaveWork() && store_) {
      task_running_ = true;
      service_->pool().Submit(Lane::kBulk, [this] { Step(); });
    }
  }

  // One unit of work on the pool: re-plan if needed, then load the next sphere into the outbox.
  void Step() {
    std::unique_lock<std::mutex> lock(mu_);
    if (state_changed_) {
      state_changed_ = false;
      StreamClientState s = state_;
      for (const auto& [id, sent] : sent_) s.held[id] = sent.held;  // in flight counts as held
      LinkEstimate link;
      link.rate_bytes_per_s = link_rate_.BytesPerSecond(Seconds(Clock::now()));
      link.queued_bytes = outbox_bytes_ + (write_in_flight_ ? write_bytes_ : 0);
      lock.unlock();
      std::vector<SphereId> drops;
      std::deque<PlannedPush> pending;
      Status st = Guard([&] { return Replan(s, link, &drops, &pending); });
      lock.lock();
      if (!st.ok()) {
        fail_ = proto::ToGrpc(st);
      } else {
        pending_ = std::move(pending);
        if (!drops.empty()) {
          Resp msg;
          for (SphereId id : drops) {
            msg.add_drop(id);
            sent_.erase(id);
          }
          outbox_bytes_ += static_cast<int64_t>(msg.ByteSizeLong());
          outbox_.push_back(std::move(msg));
        }
      }
    }
    if (fail_.ok() && !pending_.empty() && !gone_) {
      const PlannedPush push = pending_.front();
      pending_.pop_front();
      lock.unlock();
      std::deque<Resp> msgs;
      LoadPush(push, &msgs);
      lock.lock();
      for (auto& m : msgs) {
        outbox_bytes_ += static_cast<int64_t>(m.ByteSizeLong());
        outbox_.push_back(std::move(m));
      }
    }
    task_running_ = false;
    Pump(lock);
  }

  Status Replan(const StreamClientState& s, const LinkEstimate& link, std::vector<SphereId>* drops,
                std::deque<PlannedPush>* pending) {
    SM_ASSIGN_OR_RETURN(std::vector<SphereHeader> near, store_->SpheresInBox(PredictionBox(s)));
    if (near.size() > service_->limits().max_stream_candidates) {
      std::nth_element(near.begin(), near.begin() + service_->limits().max_stream_candidates, near.end(),
                       [&](const SphereHeader& a, const SphereHeader& b) {
                         return (a.pose.translation - s.position).squaredNorm() <
                                (b.pose.translation - s.position).squaredNorm();
                       });
      near.resize(service_->limits().max_stream_candidates);
    }
    std::vector<StreamCandidate> candidates;
    candidates.reserve(near.size());
    BlobSelection salient;
    salient.channels = {Channel::kSalientPoints};
    const bool partial = s.view_half_angle > 0;
    const int tiers = s.salient_tiers > 0 ? s.salient_tiers : int(kMaxSalientTiers);
    std::unique_lock<std::mutex> lock(mu_);  // frames_of_
    for (SphereHeader& h : near) {
      StreamCandidate c;
      c.salient_bytes = SelectedBytes(h, salient);
      if (partial || s.salient_tiers > 0) {
        // The frames of this sphere the camera sees, of the tiers asked for (a map without
        // sectors is sent whole). Once a sphere was loaded its frames are known: frames it does
        // not have are not wanted (they would be missing forever), and the planner's byte count
        // is exact; before, it assumes kSalientTiers tiers.
        const uint32_t az = partial ? mapstore::SalientSectorMask(h.pose.rotation, s.forward, s.view_half_angle,
                                                                  mapstore::kSalientSectors)
                                    : 0xffu;
        c.wanted_sectors = mapstore::SalientTierMask(az, mapstore::kSalientSectors, tiers);
        const double slack = service_->planner().sector_add_slack_deg * M_PI / 180;
        if (partial && slack > 0) {
          const uint32_t az_needed = mapstore::SalientSectorMask(
              h.pose.rotation, s.forward, std::max(0.01, s.view_half_angle - slack), mapstore::kSalientSectors);
          c.needed_sectors = mapstore::SalientTierMask(az_needed, mapstore::kSalientSectors, tiers);
        }
        auto known = frames_of_.find(h.id);
        int frames = mapstore::kSalientSectors * mapstore::kSalientTiers;
        bool none = false;
        if (known != frames_of_.end()) {
          c.wanted_sectors &= known->second;
          if (c.needed_sectors) *c.needed_sectors &= known->second;
          frames = std::max(1, __builtin_popcount(known->second));
          none = c.wanted_sectors == 0;                                 // no point in view: nothing to send
          if (c.wanted_sectors == known->second) c.wanted_sectors = 0;  // all it has
        }
        if (none) {
          c.salient_bytes = 0;
        } else if (c.wanted_sectors != 0) {
          c.salient_bytes = std::max<int64_t>(
              1, c.salient_bytes * std::min(frames, __builtin_popcount(c.wanted_sectors)) / frames);
        }
      }
      c.full_bytes = SelectedBytes(h, full_);
      c.header = std::move(h);
      candidates.push_back(std::move(c));
    }
    lock.unlock();
    // thin_level_ and plan_spacing_ belong to the one Step running.
    StreamPlan plan = PlanStreamOnLink(s, candidates, link, &thin_level_, &plan_spacing_, service_->planner());
    *drops = std::move(plan.drops);
    pending->assign(plan.pushes.begin(), plan.pushes.end());
    return absl::OkStatus();
  }

  // Loads one planned push into messages. A sphere deleted meanwhile is skipped; a corrupt one is
  // skipped and counted (DATA_LOSS affects that sphere only; the stream goes on).
  void LoadPush(const PlannedPush& push, std::deque<Resp>* msgs) {
    BlobSelection sel = full_;
    if (push.lod == Lod::kSalient) sel.channels = {Channel::kSalientPoints};
    auto payload = Guard([&]() -> Result<SpherePayload> {
      SM_ASSIGN_OR_RETURN(SpherePayload p, LoadSphere(store_, push.id, sel, &service_->verified_blobs, service_->blobs()));
      if (push.lod == Lod::kSalient) {
        // The frames the sphere has (from its level-0 blob's header): what later plans may want.
        for (const mapstore::EncodedBlob& b : p.blobs) {
          if (b.level != 0) continue;
          if (auto info = mapstore::InspectSalientSectors(b.bytes); info.ok()) {
            std::lock_guard<std::mutex> lock(mu_);
            if (frames_of_.size() >= kMaxKnownFrames) frames_of_.clear();
            frames_of_[push.id] = info->present;
          }
        }
      }
      if (push.lod == Lod::kSalient && push.sectors != 0) {
        // Only the frames the view wants, cut from the stored blobs (frames copied).
        for (mapstore::EncodedBlob& b : p.blobs) {
          auto cut = mapstore::CutSalientSectors(b.bytes, push.sectors);
          if (cut.ok()) b.bytes = std::move(*cut);
          else if (!absl::IsInvalidArgument(cut.status())) return cut.status();  // not sectored: sent whole
        }
      }
      return p;
    });
    ++service_->stream_spheres_loaded;
    if (!payload.ok()) {
      if (!absl::IsNotFound(payload.status())) ++corrupt_;
      return;
    }
    proto::BlobSplitter cursor(payload->header.id, &payload->blobs, service_->limits().chunk_bytes, /*consume=*/true);
    Resp head;
    proto::ToProto(payload->header, head.mutable_header());
    head.set_lod(push.lod == Lod::kSalient ? v1::LOD_SALIENT : v1::LOD_FULL);
    head.set_predicted_need_s(push.need_s);
    head.set_adds_sectors(push.lod == Lod::kSalient && push.adds);
    head.set_plan_spacing(plan_spacing_);
    cursor.Fill(head.mutable_chunks());
    msgs->push_back(std::move(head));
    while (!cursor.done()) {
      Resp m;
      if (!cursor.Fill(m.mutable_chunks())) break;
      msgs->push_back(std::move(m));
    }
    msgs->back().set_sphere_complete(true);
    std::lock_guard<std::mutex> lock(mu_);
    ++spheres_sent_;
    sent_[push.id] = Sent{HeldState{payload->header.revision, push.lod, push.lod == Lod::kSalient ? push.held_after : 0u},
                          Clock::now()};
  }

  struct Sent {
    HeldState held;
    Clock::time_point when;
  };

  double Seconds(Clock::time_point t) const { return std::chrono::duration<double>(t - start_).count(); }

  MapServiceImpl* service_;
  grpc::CallbackServerContext* ctx_;
  const Clock::time_point start_;
  std::mutex mu_;
  Req req_;
  Resp current_;
  std::string map_;
  std::shared_ptr<mapstore::MapStore> store_;
  BlobSelection full_;
  StreamClientState state_;
  bool state_changed_ = false;
  std::unordered_map<SphereId, Sent> sent_;
  // The salient frames each sphere loaded has (bounded: cleared when full, relearnt on loads).
  static constexpr size_t kMaxKnownFrames = 65536;
  std::unordered_map<SphereId, uint32_t> frames_of_;
  std::deque<PlannedPush> pending_;
  std::deque<Resp> outbox_;
  int64_t outbox_bytes_ = 0;  // serialised bytes of outbox_
  // The link (PlanStreamOnLink): the write in flight, the rate of those done, the thinning step.
  Clock::time_point write_start_;
  int64_t write_bytes_ = 0;
  LinkRate link_rate_;
  int thin_level_ = 0;
  double plan_spacing_ = 0;
  bool write_in_flight_ = false;
  bool task_running_ = false;
  bool reads_done_ = false;
  bool gone_ = false;
  bool finished_ = false;
  grpc::Status fail_;
  Clock::time_point window_start_ = Clock::now();
  int window_updates_ = 0;
  int64_t bytes_out_ = 0;
  int64_t corrupt_ = 0;
  // What ListStreams shows (Snapshot).
  std::string peer_, token_id_;
  Pose pose_;
  bool has_pose_ = false;
  int64_t spheres_sent_ = 0;
  Clock::time_point last_message_ = Clock::now();
  Budget::Lease slot_;
  KeyedBudget::Lease token_slot_;
};

}  // namespace

grpc::ServerBidiReactor<v1::StreamSpheresRequest, v1::StreamSpheresResponse>* MapServiceImpl::StreamSpheres(
    grpc::CallbackServerContext* ctx) {
  return new StreamSpheresReactor(this, ctx);
}

}  // namespace spheremap::server
