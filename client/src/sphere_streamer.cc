#include "client/sphere_streamer.h"

#if defined(__linux__)
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>
#endif

#include <limits>

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <map>
#include <mutex>
#include <set>
#include <thread>

#include "client_impl.h"
#include "core/path_nearest.h"
#include "localizer/reference.h"
#include "proto/convert.h"

namespace spheremap::client {
namespace {

using Clock = std::chrono::steady_clock;

struct Entry {
  SphereHeader header;
  int lod = 0;  // v1::Lod
  bool adds = false;     // a push of sectors to merge with those held (StreamSpheresResponse.adds_sectors)
  uint32_t sectors = 0;  // salient level: the sectors received (0 = all)
  // Shared, not copied, with the decoder (which reads it unlocked).
  std::shared_ptr<const std::vector<mapstore::EncodedBlob>> blobs;
  int64_t bytes = 0;
};

int64_t BlobBytes(const std::vector<mapstore::EncodedBlob>& blobs) {
  int64_t n = 0;
  for (const auto& b : blobs) n += static_cast<int64_t>(b.bytes.size());
  return n;
}

// `added` (a push of salient sectors) merged into the blobs `held` of the same sphere and
// revision, level by level; a level only one side has is taken as it is, and a level that does
// not merge (not sectored: a whole-sphere blob) is the pushed one.
void MergeSectors(const std::vector<mapstore::EncodedBlob>& held, std::vector<mapstore::EncodedBlob>* added) {
  for (mapstore::EncodedBlob& b : *added) {
    if (b.channel != Channel::kSalientPoints) continue;
    for (const mapstore::EncodedBlob& h : held) {
      if (h.channel != b.channel || h.level != b.level) continue;
      auto merged = mapstore::MergeSalientSectors(h.bytes, b.bytes);
      if (merged.ok()) b.bytes = std::move(*merged);
    }
  }
  for (const mapstore::EncodedBlob& h : held) {
    const bool present = std::any_of(added->begin(), added->end(), [&](const mapstore::EncodedBlob& b) {
      return b.channel == h.channel && b.level == h.level;
    });
    if (!present) added->push_back(h);
  }
}

}  // namespace

struct SphereStreamer::Impl {
  MapClient* client = nullptr;
  StreamerOptions options;
  // The stream now: replaced by the reader when it resumes (under stream_mu, which a write holds).
  std::mutex stream_mu;
  std::unique_ptr<grpc::ClientContext> ctx;
  std::unique_ptr<grpc::ClientReaderWriter<v1::StreamSpheresRequest, v1::StreamSpheresResponse>> stream;
  bool stream_fresh = true;  // guarded by mu: the next state message is the stream's first
  int generation = 0;        // guarded by mu: streams opened so far
  bool awaiting_first = false;       // guarded by mu: a resumed stream has not delivered yet
  std::string peer;                  // guarded by mu: the server of the stream now
  Clock::time_point resume_started;  // guarded by mu: when the stream it replaces ended

  mutable std::mutex mu;
  std::condition_variable cv;        // control thread: new pose, new sphere, stop
  std::condition_variable ready_cv;  // WaitUntilReady
  bool stop = false;
  Status status;
  bool have_pose = false;
  bool pose_dirty = false;
  Eigen::Vector3d position = Eigen::Vector3d::Zero(), velocity = Eigen::Vector3d::Zero();
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  // The level registered on: the salient one in the lean stream, else the full one.
  int usable_lod() const { return options.full_levels ? v1::LOD_FULL : v1::LOD_SALIENT; }
  std::map<SphereId, Entry> cache;
  int64_t cache_bytes = 0;
  bool cache_dirty = false;
  std::map<SphereId, std::shared_ptr<const localizer::ReadySphere>> decoded;
  StreamerCounters counters;
  std::string map_uuid;           // the disk cache's key (with disk_cache)
  // Not loaded from the disk again in this stream: entries that failed verification, and spheres
  // the server dropped while they were within `radius` of the predicted path (deleted from the
  // map, or thinned out: loading them again would only be dropped again). Spheres dropped behind
  // the client are not in it: a loop back to them reads them from the disk.
  std::set<SphereId> not_from_disk;
  // Distance of `p` from the predicted path (position to position + velocity * horizon_s), what
  // the server's planner measures. REQUIRES: mu held.
  double PathDistance(const Eigen::Vector3d& p) const {
    const Eigen::Vector3d d = velocity * options.horizon_s;
    const double t = d.squaredNorm() > 0 ? std::clamp((p - position).dot(d) / d.squaredNorm(), 0.0, 1.0) : 0.0;
    return (position + t * d - p).norm();
  }

  std::thread reader, control;

  void ReaderLoop();               // every stream in turn, resuming
  // One stream until it ends; its status (OK: the server ended it), `bad`: what this client found
  // wrong in what it received (not resumed).
  grpc::Status ReadStream(Status* bad, bool* received);
  void OpenStream();               // REQUIRES: stream_mu held
  void ControlLoop();
  void Insert(Entry e, bool from_disk = false);  // REQUIRES: mu held
  void EvictOverBudget();         // REQUIRES: mu held
  bool SendState();               // control thread only
  void DecodeNearest();           // control thread only
  void LoadFromDisk();            // control thread only
  void StoreOnDisk(const Entry& e);  // reader thread only
};

void SphereStreamer::Impl::Insert(Entry e, bool from_disk) {
  auto it = cache.find(e.header.id);
  if (it != cache.end()) {
    if (it->second.lod > e.lod && it->second.header.revision == e.header.revision) return;  // keep the full one
    cache_bytes -= it->second.bytes;
    cache.erase(it);
  }
  if (from_disk) {
    ++counters.disk_loads;
  } else if (e.lod == v1::LOD_FULL) {
    ++counters.spheres_received;
  } else {
    ++counters.salient_received;
  }
  decoded.erase(e.header.id);  // a new revision replaces a decoded one
  cache_bytes += e.bytes;
  const SphereId id = e.header.id;
  cache.emplace(id, std::move(e));
  cache_dirty = true;
  EvictOverBudget();
}

void SphereStreamer::Impl::EvictOverBudget() {
  while (cache_bytes > options.cache_bytes && !cache.empty()) {
    auto far = cache.begin();
    double far_d = -1;
    for (auto it = cache.begin(); it != cache.end(); ++it) {
      const double d = (it->second.header.pose.translation - position).squaredNorm();
      if (d > far_d) {
        far_d = d;
        far = it;
      }
    }
    cache_bytes -= far->second.bytes;
    decoded.erase(far->first);
    cache.erase(far);
    ++counters.evictions;
  }
}

void SphereStreamer::Impl::OpenStream() {
  ctx = std::make_unique<grpc::ClientContext>();
  client->impl().Authorize(ctx.get());
  stream = client->impl().stub->StreamSpheres(ctx.get());
}

void SphereStreamer::Impl::ReaderLoop() {
  int failures_in_a_row = 0;
  for (;;) {
    Status bad;
    bool received = false;
    const grpc::Status st = ReadStream(&bad, &received);
    const auto ended = Clock::now();
    std::unique_lock<std::mutex> lock(mu);
    if (stop) break;
    // Resumed: a replica that drained (OK) or went away (UNAVAILABLE). Not resumed: what this
    // client found wrong, and the server's refusals (a bad request, a map gone, no permission).
    const bool resumable = bad.ok() && (st.ok() || st.error_code() == grpc::StatusCode::UNAVAILABLE);
    failures_in_a_row = received ? 0 : failures_in_a_row + 1;
    if (!resumable || failures_in_a_row > options.max_failed_resumes || options.max_failed_resumes == 0) {
      status = !bad.ok() ? bad : st.ok() ? absl::UnavailableError("StreamSpheres ended by the server") : proto::FromGrpc(st);
      break;
    }
    const double wait_s =
        std::min(1.0, options.resume_backoff_s * double(1 << std::min(std::max(failures_in_a_row - 1, 0), 10)));
    cv.wait_for(lock, std::chrono::microseconds(static_cast<int64_t>(wait_s * 1e6)), [&] { return stop; });
    if (stop) break;
    ++counters.resumes;
    lock.unlock();
    {
      // Under stream_mu, and only if not stopping: the destructor cancels the stream it finds
      // there, so a stream opened after it looked would never end.
      std::lock_guard<std::mutex> hold(stream_mu);
      {
        std::lock_guard<std::mutex> stopping(mu);
        if (stop) break;
      }
      OpenStream();
    }
    lock.lock();
    stream_fresh = true;
    ++generation;
    cache_dirty = true;  // the new stream's first state message says what is held
    resume_started = ended;
    awaiting_first = true;
    lock.unlock();
    cv.notify_all();
  }
  cv.notify_all();
  ready_cv.notify_all();
}

grpc::Status SphereStreamer::Impl::ReadStream(Status* bad_out, bool* received) {
  v1::StreamSpheresResponse msg;
  Entry current;
  bool in_sphere = false;
  proto::BlobAssembler blobs;
  Status bad;
  while (stream->Read(&msg)) {
    std::unique_lock<std::mutex> lock(mu);
    if (!*received) peer = ctx->peer();  // the reader's own ctx: stable while it reads
    *received = true;
    if (awaiting_first) {
      awaiting_first = false;
      counters.resume_gap_ms = std::max(
          counters.resume_gap_ms, std::chrono::duration<double, std::milli>(Clock::now() - resume_started).count());
    }
    counters.bytes_received += static_cast<int64_t>(msg.ByteSizeLong());
    for (int64_t id : msg.drop()) {
      auto it = cache.find(id);
      if (it == cache.end()) continue;
      if (PathDistance(it->second.header.pose.translation) <= options.radius) not_from_disk.insert(id);
      cache_bytes -= it->second.bytes;
      cache.erase(it);
      decoded.erase(id);
      ++counters.drops;
      cache_dirty = true;
    }
    lock.unlock();
    if (msg.has_header()) {
      auto h = proto::FromProto(msg.header());
      if (!h.ok()) {
        bad = h.status();
        break;
      }
      current = Entry();
      current.header = std::move(*h);
      current.lod = msg.lod();
      current.adds = msg.adds_sectors();
      in_sphere = true;
      if (msg.plan_spacing() > options.sphere_spacing) {
        std::lock_guard<std::mutex> hold(mu);
        ++counters.thinned_pushes;
        counters.max_plan_spacing = std::max(counters.max_plan_spacing, msg.plan_spacing());
      }
    }
    if (msg.chunks_size() > 0 && !in_sphere) {
      bad = absl::DataLossError("StreamSpheres: a chunk outside a sphere");
      break;
    }
    for (auto& c : *msg.mutable_chunks()) {
      if (Status st = ServerDataLoss(blobs.Add(&c)); !st.ok()) {
        bad = st;
        break;
      }
    }
    if (!bad.ok()) break;
    if (msg.sphere_complete() && in_sphere) {
      auto taken = blobs.Take();
      if (!taken.ok()) {
        bad = ServerDataLoss(taken.status());
        break;
      }
      if (current.lod == v1::LOD_SALIENT && current.adds) {
        // Sectors to add to the ones held of this revision: merged per level (what is not held
        // any more, or not of this revision, is replaced instead).
        std::shared_ptr<const std::vector<mapstore::EncodedBlob>> held;
        {
          std::lock_guard<std::mutex> hold(mu);
          auto it = cache.find(current.header.id);
          if (it != cache.end() && it->second.lod == v1::LOD_SALIENT &&
              it->second.header.revision == current.header.revision) {
            held = it->second.blobs;
          }
        }
        {
          std::lock_guard<std::mutex> hold(mu);
          ++counters.sector_adds;
          counters.sector_add_bytes += BlobBytes(*taken);
        }
        if (held) MergeSectors(*held, &*taken);
      }
      if (current.lod == v1::LOD_SALIENT) {
        // The sectors received, from the level-0 blob (a whole-sphere blob: all of them).
        for (const auto& b : *taken) {
          if (b.channel != Channel::kSalientPoints || b.level != 0) continue;
          auto info = mapstore::InspectSalientSectors(b.bytes);
          current.sectors = info.ok() && info->present != info->all() ? info->present : 0;
        }
      }
      current.bytes = BlobBytes(*taken);
      current.blobs = std::make_shared<const std::vector<mapstore::EncodedBlob>>(std::move(*taken));
      in_sphere = false;
      StoreOnDisk(current);
      lock.lock();
      Insert(std::move(current));
      lock.unlock();
      cv.notify_all();
    }
  }
  std::lock_guard<std::mutex> hold(stream_mu);
  if (!bad.ok()) ctx->TryCancel();
  *bad_out = bad;
  return stream->Finish();
}

bool SphereStreamer::Impl::SendState() {
  v1::StreamSpheresRequest req;
  {
    std::lock_guard<std::mutex> lock(mu);
    if (stream_fresh) {
      req.set_map(client->options().map);
      for (Channel c : options.channels) req.add_channels(proto::ToProto(c));
      stream_fresh = false;
    }
    Pose pose;
    pose.translation = position;
    pose.rotation = rotation;
    proto::ToProto(pose, req.mutable_pose());
    req.set_max_lod(options.full_levels ? v1::LOD_FULL : v1::LOD_SALIENT);
    req.set_view_half_angle(options.view_half_angle);
    req.set_sphere_spacing(options.sphere_spacing);
    req.set_max_sphere_spacing(options.max_sphere_spacing);
    req.set_nearest_spheres(static_cast<uint32_t>(options.nearest_spheres));
    req.set_salient_tiers(static_cast<uint32_t>(options.salient_tiers));
    proto::ToProto(velocity, req.mutable_velocity());
    for (const auto& [id, e] : cache) {
      v1::HeldSphere* h = req.add_held();
      h->set_id(id);
      h->set_revision(e.header.revision);
      h->set_lod(static_cast<v1::Lod>(e.lod));
      h->set_sectors(e.sectors);
    }
    req.set_budget_bytes(options.cache_bytes);
    req.set_horizon_s(options.horizon_s);
    req.set_radius(options.radius);
    pose_dirty = false;
    cache_dirty = false;
    ++counters.state_messages;
  }
  std::lock_guard<std::mutex> hold(stream_mu);
  return stream->Write(req);
}

void SphereStreamer::Impl::DecodeNearest() {
  std::vector<std::pair<double, SphereId>> order;
  struct Todo {
    SphereHeader header;
    std::shared_ptr<const std::vector<mapstore::EncodedBlob>> blobs;
    int lod;
  };
  std::vector<Todo> todo;
  {
    std::lock_guard<std::mutex> lock(mu);
    const Eigen::Vector3d ahead = position + velocity * options.decode_lookahead_s;
    for (const auto& [id, e] : cache) {
      if (e.lod < usable_lod()) continue;
      const Eigen::Vector3d& c = e.header.pose.translation;
      order.push_back({std::min((c - position).norm(), (c - ahead).norm()), id});
    }
    std::sort(order.begin(), order.end());
    if (order.size() > static_cast<size_t>(options.decoded_spheres)) order.resize(options.decoded_spheres);
    for (auto it = decoded.begin(); it != decoded.end();) {
      const bool wanted = std::any_of(order.begin(), order.end(), [&](const auto& o) { return o.second == it->first; });
      it = wanted ? std::next(it) : decoded.erase(it);
    }
    for (const auto& [d, id] : order) {
      if (decoded.count(id)) continue;
      const Entry& e = cache.at(id);
      todo.push_back({e.header, e.blobs, e.lod});  // the blobs are shared: decoding runs unlocked
    }
  }
  for (const Todo& t : todo) {
    const SphereHeader& header = t.header;
    const auto t0 = Clock::now();
    Result<localizer::RegistrationReference> ref = [&]() -> Result<localizer::RegistrationReference> {
      if (t.lod == v1::LOD_FULL) {
        SM_ASSIGN_OR_RETURN(localizer::PreparedSphere prepared, localizer::DecodePreparedSphere(header, *t.blobs));
        return localizer::RegistrationReference::FromPrepared(prepared);
      }
      SM_ASSIGN_OR_RETURN(std::vector<SalientPoints> levels, localizer::DecodeSalientLevels(header, *t.blobs));
      return localizer::RegistrationReference::FromSalient(header.camera, levels);
    }();
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    std::lock_guard<std::mutex> lock(mu);
    counters.decode_ms += ms;
    if (!ref.ok()) {
      ++counters.decode_errors;
      cache_bytes -= cache.count(header.id) ? cache.at(header.id).bytes : 0;
      cache.erase(header.id);  // a corrupt sphere is not kept (nor asked for again this stream)
      continue;
    }
    if (!cache.count(header.id)) continue;  // dropped meanwhile
    auto ready = std::make_shared<localizer::ReadySphere>();
    ready->header = header;
    ready->reference = std::move(*ref);
    decoded[header.id] = std::move(ready);
    ++counters.decoded;
    ready_cv.notify_all();
  }
}

void SphereStreamer::Impl::StoreOnDisk(const Entry& e) {
  if (!options.disk_cache) return;
  CachedSphere c;
  c.header = e.header;
  c.full_level = e.lod == v1::LOD_FULL;
  c.sectors = e.sectors;
  c.blobs = *e.blobs;  // the entry's are shared with the decoder; the cache consumes this copy
  const Status st = options.disk_cache->Store(map_uuid, std::move(c));
  std::lock_guard<std::mutex> lock(mu);
  ++(st.ok() ? counters.disk_stores : counters.disk_store_errors);
}

void SphereStreamer::Impl::LoadFromDisk() {
  if (!options.disk_cache) return;
  // What the server would send now: the spheres within `radius` of the predicted path (a ball
  // around the path's middle holds them all; PathDistance keeps those the planner would).
  Eigen::Vector3d from, mid;
  double reach;
  {
    std::lock_guard<std::mutex> lock(mu);
    from = position;
    mid = position + 0.5 * velocity * options.horizon_s;
    reach = options.radius + (mid - from).norm();
  }
  auto near = options.disk_cache->Near(map_uuid, mid, reach);
  if (!near.ok()) return;  // the disk is optional: the server sends what it would have given
  std::vector<std::pair<double, CachedSphereInfo>> todo;
  {
    std::lock_guard<std::mutex> lock(mu);
    for (const CachedSphereInfo& e : *near) {
      if (PathDistance(e.position) > options.radius || not_from_disk.count(e.id)) continue;
      if (e.full_level != options.full_levels) continue;  // the level this stream registers on
      auto it = cache.find(e.id);
      if (it != cache.end() && it->second.header.revision >= e.revision) continue;  // held already
      todo.push_back({(e.position - from).norm(), e});
    }
    if (options.nearest_spheres > 0 && !todo.empty()) {
      // The planner's nearest-N selection (core/path_nearest.h) over what the client knows of the
      // map (these entries and the spheres held): an entry it would not send is not loaded (the
      // server would drop it, and a dropped one is not loaded again in this stream).
      std::vector<Eigen::Vector3d> points;
      for (const auto& t : todo) points.push_back(t.second.position);
      for (const auto& [id, e] : cache) points.push_back(e.header.pose.translation);
      PathNearestOptions po;
      po.k = options.nearest_spheres;
      po.radius = options.radius;
      po.horizon_s = options.horizon_s;
      const std::vector<double> due = NearestAlongPath(points, position, velocity, po);
      size_t kept = 0;
      for (size_t i = 0; i < todo.size(); ++i) {
        if (due[i] >= 0) todo[kept++] = std::move(todo[i]);
      }
      todo.resize(kept);
    }
  }
  std::sort(todo.begin(), todo.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  if (todo.size() > static_cast<size_t>(std::max(1, options.disk_loads_per_update))) {
    todo.resize(static_cast<size_t>(std::max(1, options.disk_loads_per_update)));
  }
  for (const auto& [d, info] : todo) {
    Result<CachedSphere> c = options.disk_cache->Load(map_uuid, info.id);
    std::lock_guard<std::mutex> lock(mu);
    if (!c.ok()) {
      ++counters.disk_load_errors;
      not_from_disk.insert(info.id);
      continue;
    }
    Entry e;
    e.header = std::move(c->header);
    e.lod = c->full_level ? v1::LOD_FULL : v1::LOD_SALIENT;
    e.sectors = c->sectors;
    e.bytes = BlobBytes(c->blobs);
    e.blobs = std::make_shared<const std::vector<mapstore::EncodedBlob>>(std::move(c->blobs));
    Insert(std::move(e), /*from_disk=*/true);
  }
}

void SphereStreamer::Impl::ControlLoop() {
#if defined(__linux__)
  // Linux gives each thread its own nice value (setpriority on the thread id); lowering it needs
  // no privilege. A failure leaves the priority as it was. Measured (spheremap localize, server
  // in its own process, alternating runs): 14.1-14.4 -> 13.3-14.2 ms per frame, no cache misses.
  if (options.decode_nice > 0) setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), options.decode_nice);
#endif
  const auto period = std::chrono::microseconds(static_cast<int64_t>(1e6 / std::max(0.1, options.update_hz)));
  auto last_send = Clock::now() - period;
  for (;;) {
    bool send = false;
    {
      std::unique_lock<std::mutex> lock(mu);
      cv.wait_for(lock, period, [&] { return stop || pose_dirty || cache_dirty; });
      if (stop || !status.ok()) return;
      send = have_pose && (pose_dirty || cache_dirty) && Clock::now() - last_send >= period;
    }
    if (send) {
      last_send = Clock::now();
      LoadFromDisk();
      int sent_on = 0;
      {
        std::lock_guard<std::mutex> lock(mu);
        sent_on = generation;
      }
      if (!SendState()) {
        // The stream broke: the reader resumes it (or reports why); the state goes on the next.
        std::unique_lock<std::mutex> lock(mu);
        cv.wait_for(lock, std::chrono::seconds(1), [&] { return stop || !status.ok() || generation != sent_on; });
        if (stop || !status.ok()) return;
        cache_dirty = true;
        continue;
      }
    }
    DecodeNearest();
    if (!send) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}

Result<std::unique_ptr<SphereStreamer>> SphereStreamer::Start(MapClient& client, const StreamerOptions& options) {
  if (!(options.sphere_spacing >= 0) || options.sphere_spacing > 1000) {
    return absl::InvalidArgumentError("StreamerOptions: sphere_spacing must be in [0, 1000] m");
  }
  if (!(options.max_sphere_spacing >= 0) || options.max_sphere_spacing > 1000) {
    return absl::InvalidArgumentError("StreamerOptions: max_sphere_spacing must be in [0, 1000] m");
  }
  if (options.nearest_spheres < 0 || options.nearest_spheres > 16) {
    return absl::InvalidArgumentError("StreamerOptions: nearest_spheres must be in [0, 16]");
  }
  if (options.salient_tiers < 0 || options.salient_tiers > 4) {
    return absl::InvalidArgumentError("StreamerOptions: salient_tiers must be in [0, 4]");
  }
  if (options.max_failed_resumes < 0 || !(options.resume_backoff_s >= 0) || options.resume_backoff_s > 10) {
    return absl::InvalidArgumentError("StreamerOptions: max_failed_resumes must be >= 0, resume_backoff_s in [0, 10] s");
  }
  if (options.cache_bytes <= 0 || options.decoded_spheres < 1 || !(options.update_hz > 0)) {
    return absl::InvalidArgumentError("StreamerOptions: cache_bytes, decoded_spheres and update_hz must be positive");
  }
  std::unique_ptr<SphereStreamer> s(new SphereStreamer());
  s->impl_ = std::make_unique<Impl>();
  Impl& impl = *s->impl_;
  impl.client = &client;
  impl.options = options;
  if (options.disk_cache) {
    SM_ASSIGN_OR_RETURN(MapInfo info, client.GetMapInfo());
    if (info.uuid.empty()) return absl::FailedPreconditionError("SphereStreamer: the map has no uuid to cache it by");
    impl.map_uuid = info.uuid;
  }
  {
    std::lock_guard<std::mutex> hold(impl.stream_mu);
    impl.OpenStream();
  }
  impl.reader = std::thread([&impl] { impl.ReaderLoop(); });
  impl.control = std::thread([&impl] { impl.ControlLoop(); });
  return s;
}

SphereStreamer::~SphereStreamer() {
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    impl_->stop = true;
  }
  impl_->cv.notify_all();
  impl_->control.join();
  {
    std::lock_guard<std::mutex> hold(impl_->stream_mu);
    impl_->ctx->TryCancel();
  }
  impl_->reader.join();
}

void SphereStreamer::UpdatePose(const Eigen::Vector3d& position, const Eigen::Vector3d& velocity) {
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    impl_->position = position;
    constexpr double kSpeed = 0.99 * proto::kMaxStreamSpeed;  // under it after rounding
    // The server refuses (and ends the stream on) a state faster than kMaxStreamSpeed or not
    // finite: a position jump divided by a frame time is not a speed worth prefetching along.
    if (!velocity.allFinite()) {
      impl_->velocity = Eigen::Vector3d::Zero();
    } else if (velocity.norm() > kSpeed) {
      impl_->velocity = velocity.normalized() * kSpeed;
    } else {
      impl_->velocity = velocity;
    }
    impl_->have_pose = true;
    impl_->pose_dirty = true;
  }
  impl_->cv.notify_all();
}

StreamerOptions FullLevelStreaming() {
  StreamerOptions o;
  o.full_levels = true;
  o.radius = 30;
  o.sphere_spacing = 0;
  o.max_sphere_spacing = 0;
  o.nearest_spheres = 0;
  o.salient_tiers = 0;
  return o;
}

double ViewHalfAngleOf(const CameraModel& camera, double margin_rad) {
  if (camera.kind != CameraKind::kPinhole || !(camera.fx > 0)) return 0;
  const double half = std::atan(std::max(camera.cx + 0.5, camera.width - camera.cx - 0.5) / camera.fx) + margin_rad;
  return half >= M_PI ? 0 : half;
}

void SphereStreamer::UpdateView(const Eigen::Quaterniond& R_world_camera) {
  if (!R_world_camera.coeffs().allFinite() || R_world_camera.norm() < 0.5) return;
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    const Eigen::Quaterniond q = R_world_camera.normalized();
    // A new view matters to the server only when the sectors it wants may change.
    if (impl_->options.view_half_angle > 0 && q.angularDistance(impl_->rotation) > 0.05) impl_->pose_dirty = true;
    impl_->rotation = q;
  }
  impl_->cv.notify_all();
}

std::vector<std::shared_ptr<const localizer::ReadySphere>> SphereStreamer::Nearest(const Eigen::Vector3d& position, int k,
                                                                        double max_distance) {
  std::lock_guard<std::mutex> lock(impl_->mu);
  std::vector<std::pair<double, std::shared_ptr<const localizer::ReadySphere>>> ready;
  for (const auto& [id, r] : impl_->decoded) {
    const double d = (r->header.pose.translation - position).norm();
    if (d <= max_distance) ready.push_back({d, r});
  }
  std::sort(ready.begin(), ready.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  if (ready.empty()) {
    ++impl_->counters.stalls;
    return {};
  }
  double nearest_held = ready.front().first;
  for (const auto& [id, e] : impl_->cache) {
    if (e.lod >= impl_->usable_lod()) nearest_held = std::min(nearest_held, (e.header.pose.translation - position).norm());
  }
  if (nearest_held < ready.front().first) {
    ++impl_->counters.misses;
  } else {
    ++impl_->counters.hits;
  }
  std::vector<std::shared_ptr<const localizer::ReadySphere>> out;
  for (size_t i = 0; i < ready.size() && static_cast<int>(i) < k; ++i) out.push_back(ready[i].second);
  return out;
}

bool SphereStreamer::WaitForNearest(const Eigen::Vector3d& position, double max_distance, double timeout_s) {
  std::unique_lock<std::mutex> lock(impl_->mu);
  auto nearest_decoded = [&] {
    if (!impl_->status.ok()) return true;
    double held = max_distance, decoded = std::numeric_limits<double>::infinity();
    SphereId held_id = -1;
    for (const auto& [id, e] : impl_->cache) {
      const double d = (e.header.pose.translation - position).norm();
      if (e.lod >= impl_->usable_lod() && d <= held) {
        held = d;
        held_id = id;
      }
    }
    if (held_id < 0) return true;  // nothing held within reach: nothing to wait for
    for (const auto& [id, r] : impl_->decoded) decoded = std::min(decoded, (r->header.pose.translation - position).norm());
    return impl_->decoded.count(held_id) > 0 || decoded <= held;
  };
  if (nearest_decoded()) return true;
  const auto t0 = Clock::now();
  const bool ok = impl_->ready_cv.wait_for(lock, std::chrono::microseconds(static_cast<int64_t>(timeout_s * 1e6)),
                                           nearest_decoded);
  ++impl_->counters.nearest_waits;
  impl_->counters.nearest_wait_ms += std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  return ok;
}

bool SphereStreamer::WaitUntilReady(const Eigen::Vector3d& position, double max_distance, double timeout_s) {
  std::unique_lock<std::mutex> lock(impl_->mu);
  return impl_->ready_cv.wait_for(lock, std::chrono::microseconds(static_cast<int64_t>(timeout_s * 1e6)), [&] {
    if (!impl_->status.ok()) return true;
    for (const auto& [id, r] : impl_->decoded) {
      if ((r->header.pose.translation - position).norm() <= max_distance) return true;
    }
    return false;
  }) && impl_->status.ok();
}

StreamerCounters SphereStreamer::counters() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  StreamerCounters c = impl_->counters;
  c.cache_bytes = impl_->cache_bytes;
  c.cached_spheres = static_cast<int64_t>(impl_->cache.size());
  return c;
}

std::string SphereStreamer::peer() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->peer;
}

Status SphereStreamer::status() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->status;
}

}  // namespace spheremap::client
