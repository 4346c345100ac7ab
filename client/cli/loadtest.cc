// spheremap loadtest --server ADDR --map NAME --clients N --seconds T [--json]
//
// N vehicles against a running spheremapd on gRPC's callback API: each drives along the map's
// route (its spheres in id order, the synthetic city's drive) at --speed m/s, streams
// (StreamSpheres, a pose every 100 ms, a 64 MiB cache budget, the lean stream of salient sectors
// a forward 65-degree camera sees unless --full-levels / --view-half-angle say otherwise, pushes
// read and dropped), asks
// QueryNearest at --nearest-hz and GetSphere of its nearest sphere every --sphere-every seconds.
// Reports calls, errors and p50/p99 latency per RPC, stream pushes and bytes, and, when the server
// runs on this machine, its resident memory from /proc (start, peak, end; the process is the one
// holding the listening socket). Exit 1 when any call failed.
// --no-streams leaves StreamSpheres out (the query load alone); --budget-mib sets each vehicle's
// cache budget.
// JSON keys: clients, seconds, errors, calls, p50_ms, p99_ms (per RPC), stream_messages,
// stream_mb, rss_start_mb, rss_peak_mb, rss_end_mb (-1 when the server is not local).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cmath>
#include <cstdio>
#include <dirent.h>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>
#include <unistd.h>

#include <spdlog/spdlog.h>

#include "cli_util.h"
#include "client/channel.h"
#include "client/sphere_streamer.h"
#include "commands.h"
#include "proto/convert.h"
#include "server_flags.h"
#include "spheremap/v1/map_service.grpc.pb.h"

namespace spheremap::cli {
namespace {

namespace v1 = ::spheremap::v1;
using Clock = std::chrono::steady_clock;

// The pid of the local process listening on `port` (/proc/net/tcp*, then the fds of /proc/*), or -1.
int ListeningPid(int port) {
  std::vector<std::string> inodes;
  for (const char* table : {"/proc/net/tcp", "/proc/net/tcp6"}) {
    std::ifstream f(table);
    std::string line;
    std::getline(f, line);
    while (std::getline(f, line)) {
      std::istringstream in(line);
      std::string sl, local, remote, state, queues, timer, retr, uid, timeout, inode;
      in >> sl >> local >> remote >> state >> queues >> timer >> retr >> uid >> timeout >> inode;
      const size_t colon = local.rfind(':');
      if (state != "0A" || colon == std::string::npos) continue;
      if (std::stoi(local.substr(colon + 1), nullptr, 16) == port) inodes.push_back("socket:[" + inode + "]");
    }
  }
  if (inodes.empty()) return -1;
  DIR* proc = opendir("/proc");
  if (!proc) return -1;
  int found = -1;
  while (dirent* e = readdir(proc)) {
    const int pid = std::atoi(e->d_name);
    if (pid <= 0) continue;
    const std::string fd_dir = "/proc/" + std::string(e->d_name) + "/fd";
    DIR* fds = opendir(fd_dir.c_str());
    if (!fds) continue;
    while (dirent* fd = readdir(fds)) {
      char target[128];
      const ssize_t n = readlink((fd_dir + "/" + fd->d_name).c_str(), target, sizeof(target) - 1);
      if (n <= 0) continue;
      target[n] = 0;
      if (std::find(inodes.begin(), inodes.end(), target) != inodes.end()) found = pid;
    }
    closedir(fds);
    if (found > 0) break;
  }
  closedir(proc);
  return found;
}

double RssMb(int pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/status");
  std::string key;
  while (f >> key) {
    if (key == "VmRSS:") {
      double kb = 0;
      f >> kb;
      return kb / 1024.0;
    }
    std::string rest;
    std::getline(f, rest);
  }
  return -1;
}

struct Latencies {
  std::mutex mu;
  std::map<std::string, std::vector<double>> ms;
  std::map<std::string, int64_t> errors;
  std::map<std::string, std::string> first_error;
  void Add(const std::string& rpc, double v, const grpc::Status& st) {
    std::lock_guard<std::mutex> lock(mu);
    if (st.ok()) {
      ms[rpc].push_back(v);
    } else {
      ++errors[rpc];
      if (!first_error.count(rpc)) first_error[rpc] = std::to_string(st.error_code()) + ": " + st.error_message();
    }
  }
};

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(p * (v.size() - 1) + 0.5))];
}

// One vehicle's stream: a pose every 100 ms from the driver thread, pushes read and dropped.
class Vehicle final : public grpc::ClientBidiReactor<v1::StreamSpheresRequest, v1::StreamSpheresResponse> {
 public:
  Vehicle(v1::MapService::Stub* stub, const client::ClientOptions& co, int64_t budget_bytes, bool full_levels,
          double view_half_angle, Latencies* lat)
      : lat_(lat), budget_bytes_(budget_bytes), full_levels_(full_levels), view_half_angle_(view_half_angle) {
    // What the client library asks for (client/sphere_streamer.h): the lean stream's radius and
    // spacing, or the full stream's.
    const client::StreamerOptions so = full_levels ? client::FullLevelStreaming() : client::StreamerOptions();
    radius_ = so.radius;
    spacing_ = so.sphere_spacing;
    max_spacing_ = so.max_sphere_spacing;
    nearest_ = so.nearest_spheres;
    tiers_ = so.salient_tiers;
    client::AddCredentials(co, &ctx_);
    map_ = co.map;
    stub->async()->StreamSpheres(&ctx_, this);
    StartRead(&in_);
    StartCall();
  }
  // From the driver thread: the next pose (dropped when the previous is still being written).
  void Send(const Pose& pose, const Eigen::Vector3d& velocity) {
    std::lock_guard<std::mutex> lock(mu_);
    if (writing_ || done_) return;
    out_.Clear();
    if (first_) out_.set_map(map_), out_.set_budget_bytes(budget_bytes_);
    first_ = false;
    proto::ToProto(pose, out_.mutable_pose());
    proto::ToProto(velocity, out_.mutable_velocity());
    out_.set_max_lod(full_levels_ ? v1::LOD_FULL : v1::LOD_SALIENT);
    out_.set_view_half_angle(view_half_angle_);
    out_.set_radius(radius_);
    out_.set_sphere_spacing(spacing_);
    out_.set_max_sphere_spacing(max_spacing_);
    out_.set_nearest_spheres(static_cast<uint32_t>(nearest_));
    out_.set_salient_tiers(static_cast<uint32_t>(tiers_));
    for (const auto& [id, h] : held_) {
      v1::HeldSphere* out = out_.add_held();
      out->set_id(id);
      out->set_revision(h.revision);
      out->set_lod(static_cast<v1::Lod>(h.lod));
    }
    writing_ = true;
    StartWrite(&out_);
  }
  void OnWriteDone(bool) override {
    std::lock_guard<std::mutex> lock(mu_);
    writing_ = false;
  }
  // Keeps what a real client's cache keeps (SphereStreamer): complete pushes, minus drops, within
  // the budget (oldest out), reported back as `held` with every pose.
  void OnReadDone(bool ok) override {
    if (!ok) return;
    const int64_t n = static_cast<int64_t>(in_.ByteSizeLong());
    messages_.fetch_add(1, std::memory_order_relaxed);
    bytes_.fetch_add(n, std::memory_order_relaxed);
    {
      std::lock_guard<std::mutex> lock(mu_);
      for (int64_t id : in_.drop()) Evict(id);
      if (in_.has_header()) {
        receiving_ = {in_.header().id(), in_.header().revision(), static_cast<int>(in_.lod()), 0, ++order_};
      }
      receiving_.bytes += n;
      if (in_.sphere_complete() && receiving_.id != 0) {
        Evict(receiving_.id);
        held_[receiving_.id] = receiving_;
        cached_bytes_ += receiving_.bytes;
        while (cached_bytes_ > budget_bytes_ && !held_.empty()) {
          auto oldest = std::min_element(held_.begin(), held_.end(),
                                         [](const auto& a, const auto& b) { return a.second.order < b.second.order; });
          Evict(oldest->first);
        }
        receiving_ = {};
      }
    }
    StartRead(&in_);
  }
  void OnDone(const grpc::Status& st) override {
    std::lock_guard<std::mutex> lock(mu_);
    // The end of the test cancels every stream: that is not an error.
    lat_->Add("StreamSpheres", 0, st.error_code() == grpc::StatusCode::CANCELLED && stopping_ ? grpc::Status::OK : st);
    done_ = true;
    cv_.notify_all();
  }
  void Stop() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stopping_ = true;
    }
    ctx_.TryCancel();
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [&] { return done_; });
  }
  std::atomic<int64_t> messages_{0}, bytes_{0};

 private:
  struct Held {
    int64_t id = 0, revision = 0;
    int lod = 0;
    int64_t bytes = 0, order = 0;
  };
  void Evict(int64_t id) {
    auto it = held_.find(id);
    if (it == held_.end()) return;
    cached_bytes_ -= it->second.bytes;
    held_.erase(it);
  }
  Latencies* lat_;
  int64_t budget_bytes_;
  bool full_levels_;
  double radius_ = 30, spacing_ = 0;
  int nearest_ = 0;
  double max_spacing_ = 0;
  int tiers_ = 0;
  double view_half_angle_;
  std::map<int64_t, Held> held_;
  Held receiving_;
  int64_t cached_bytes_ = 0, order_ = 0;
  grpc::ClientContext ctx_;
  std::string map_;
  v1::StreamSpheresRequest out_;
  v1::StreamSpheresResponse in_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool first_ = true, writing_ = false, done_ = false, stopping_ = false;
};

}  // namespace

int RunLoadtest(int argc, char** argv) {
  CLI::App app{"Load a running spheremapd with N streaming vehicles plus QueryNearest and GetSphere traffic."};
  app.name("spheremap loadtest");
  client::ClientOptions co;
  ServerFlags sf;
  int clients = 50, channels = 8;
  double seconds = 30, speed = 10, nearest_hz = 10, sphere_every = 2;
  int budget_mib = 64;
  bool no_streams = false, full_levels = false;
  double view_half_angle = (32.5 + 5) * M_PI / 180;  // ViewHalfAngleOf a 65-degree pinhole
  CommonFlags flags;
  AddServerFlags(app, &sf, "spheremapd address", /*required=*/true);
  app.add_option("--map", co.map, "the map driven along")->required();
  app.add_option("--clients", clients, "vehicles")->capture_default_str()->check(CLI::Range(1, 100000));
  app.add_option("--seconds", seconds, "duration")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--channels", channels, "connections the vehicles share")->capture_default_str()->check(CLI::Range(1, 1024));
  app.add_option("--speed", speed, "m/s along the route")->capture_default_str();
  app.add_option("--nearest-hz", nearest_hz, "QueryNearest per vehicle per second")->capture_default_str();
  app.add_option("--sphere-every", sphere_every, "seconds between a vehicle's GetSphere calls")->capture_default_str();
  app.add_option("--budget-mib", budget_mib, "each vehicle's cache budget sent to StreamSpheres")
      ->capture_default_str()->check(CLI::Range(1, 4096));
  app.add_flag("--no-streams", no_streams, "vehicles only query (QueryNearest, GetSphere), no StreamSpheres");
  app.add_flag("--full-levels", full_levels, "stream the full level of every sphere too (the lean stream sends the salient level only)");
  app.add_option("--view-half-angle", view_half_angle,
                 "radians each vehicle's camera sees around its heading, with a margin (0 = whole spheres; default: a 65-degree pinhole plus 5 degrees)")
      ->capture_default_str()->check(CLI::Range(0.0, 3.2));
  AddCommonFlags(app, &flags, "print the figures as JSON");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags, /*json_quiets=*/true);
  ApplyServerFlags(sf, &co);

  // The route: the map's spheres in id order.
  auto mc = client::MapClient::Connect(co);
  if (!mc.ok()) return Fail(mc.status(), "loadtest --server");
  auto info = (*mc)->GetMapInfo();
  if (!info.ok()) return Fail(info.status(), "loadtest: map '" + co.map + "' at " + co.address);
  auto graph = (*mc)->GetGraph(info->bounds);
  if (!graph.ok()) return Fail(graph.status(), "loadtest: the map's spheres");
  std::vector<SphereHeader> route = graph->spheres;
  if (route.size() < 2) return Fail(absl::FailedPreconditionError("the map needs at least 2 spheres"), "loadtest");
  std::sort(route.begin(), route.end(), [](const SphereHeader& a, const SphereHeader& b) { return a.id < b.id; });
  std::vector<double> along(route.size(), 0.0);
  for (size_t i = 1; i < route.size(); ++i) {
    along[i] = along[i - 1] + (route[i].pose.translation - route[i - 1].pose.translation).norm();
  }
  const double length = std::max(along.back(), 1.0);
  auto at = [&](double s, Pose* pose, SphereId* nearest, Eigen::Vector3d* direction) {
    s = std::fmod(s, length);
    const size_t i = std::min<size_t>(route.size() - 2, std::upper_bound(along.begin(), along.end(), s) - along.begin() - 1);
    const double seg = std::max(along[i + 1] - along[i], 1e-9), t = std::clamp((s - along[i]) / seg, 0.0, 1.0);
    *pose = route[i].pose;
    pose->translation = (1 - t) * route[i].pose.translation + t * route[i + 1].pose.translation;
    *nearest = t < 0.5 ? route[i].id : route[i + 1].id;
    *direction = (route[i + 1].pose.translation - route[i].pose.translation).normalized();
  };

  std::vector<std::shared_ptr<grpc::Channel>> chans;
  std::vector<std::unique_ptr<v1::MapService::Stub>> stubs;
  for (int i = 0; i < channels; ++i) {
    auto ch = client::MakeChannel(co, i + 1);
    if (!ch.ok()) return Fail(ch.status(), "loadtest --server");
    chans.push_back(*ch);
    stubs.push_back(v1::MapService::NewStub(*ch));
  }
  const int pid = ListeningPid(std::atoi(co.address.substr(co.address.rfind(':') + 1).c_str()));
  const double rss_start = pid > 0 ? RssMb(pid) : -1;
  double rss_peak = rss_start;

  Latencies lat;
  std::vector<std::unique_ptr<Vehicle>> vehicles;
  if (!no_streams) {
    for (int i = 0; i < clients; ++i) {
      vehicles.push_back(
          std::make_unique<Vehicle>(stubs[i % channels].get(), co, int64_t(budget_mib) << 20, full_levels, view_half_angle, &lat));
    }
  }
  std::atomic<int64_t> in_flight{0};
  struct Unary {
    grpc::ClientContext ctx;
    v1::QueryNearestRequest nreq;
    v1::QueryNearestResponse nresp;
    Clock::time_point t0;
  };
  const auto start = Clock::now();
  const auto end = start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
  std::vector<double> next_nearest(clients), next_sphere(clients), next_pose(clients);
  for (int i = 0; i < clients; ++i) {
    next_nearest[i] = (i % 97) / 97.0 / nearest_hz;
    next_sphere[i] = (i % 89) / 89.0 * sphere_every;
    next_pose[i] = (i % 83) / 83.0 * 0.1;
  }
  int64_t skipped = 0;
  for (auto now = Clock::now(); now < end; now = Clock::now()) {
    const double t = std::chrono::duration<double>(now - start).count();
    for (int i = 0; i < clients; ++i) {
      Pose pose;
      SphereId nearest = 0;
      Eigen::Vector3d direction;
      at(length * i / clients + speed * t, &pose, &nearest, &direction);
      const Eigen::Vector3d velocity = speed * direction;  // along the route
      if (!no_streams && t >= next_pose[i]) {
        vehicles[i]->Send(pose, velocity);
        next_pose[i] += 0.1;
      }
      v1::MapService::Stub& stub = *stubs[i % channels];
      if (nearest_hz > 0 && t >= next_nearest[i]) {
        next_nearest[i] += 1.0 / nearest_hz;
        if (in_flight.load() > 4 * clients) {
          ++skipped;
          continue;
        }
        auto* call = new Unary();
        client::AddCredentials(co, &call->ctx);
        call->ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
        call->nreq.set_map(co.map);
        call->nreq.set_k(4);
        proto::ToProto(pose.translation, call->nreq.mutable_position());
        call->t0 = Clock::now();
        ++in_flight;
        stub.async()->QueryNearest(&call->ctx, &call->nreq, &call->nresp, [call, &lat, &in_flight](grpc::Status st) {
          lat.Add("QueryNearest", std::chrono::duration<double, std::milli>(Clock::now() - call->t0).count(), st);
          delete call;
          --in_flight;
        });
      }
      if (sphere_every > 0 && t >= next_sphere[i]) {
        next_sphere[i] += sphere_every;
        struct Download : grpc::ClientReadReactor<v1::GetSphereResponse> {
          grpc::ClientContext ctx;
          v1::GetSphereRequest req;
          v1::GetSphereResponse resp;
          Clock::time_point t0;
          Latencies* lat;
          std::atomic<int64_t>* in_flight;
          void OnReadDone(bool ok) override {
            if (ok) StartRead(&resp);
          }
          void OnDone(const grpc::Status& st) override {
            lat->Add("GetSphere", std::chrono::duration<double, std::milli>(Clock::now() - t0).count(), st);
            --*in_flight;
            delete this;
          }
        };
        auto* d = new Download();
        client::AddCredentials(co, &d->ctx);
        d->ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
        d->req.set_map(co.map);
        d->req.set_id(nearest);
        d->req.set_level(-1);
        d->lat = &lat;
        d->in_flight = &in_flight;
        d->t0 = Clock::now();
        ++in_flight;
        stub.async()->GetSphere(&d->ctx, &d->req, d);
        d->StartRead(&d->resp);
        d->StartCall();
      }
    }
    if (pid > 0) rss_peak = std::max(rss_peak, RssMb(pid));
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  for (auto& v : vehicles) v->Stop();
  while (in_flight.load() > 0) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  const double rss_end = pid > 0 ? RssMb(pid) : -1;
  if (pid > 0) rss_peak = std::max(rss_peak, rss_end);

  nlohmann::json j = {{"clients", clients}, {"seconds", seconds}, {"channels", channels},
                      {"streams", !no_streams}, {"budget_mib", budget_mib}, {"full_levels", full_levels},
                      {"view_half_angle", view_half_angle}};
  int64_t errors = 0, messages = 0, bytes = 0;
  nlohmann::json p50 = nlohmann::json::object(), p99 = nlohmann::json::object(), calls = nlohmann::json::object(),
                 by_rpc = nlohmann::json::object();
  {
    std::lock_guard<std::mutex> lock(lat.mu);
    for (const char* rpc : {"QueryNearest", "GetSphere", "StreamSpheres"}) {
      const auto& v = lat.ms[rpc];
      calls[rpc] = static_cast<int64_t>(v.size()) + lat.errors[rpc];
      by_rpc[rpc] = lat.errors[rpc];
      errors += lat.errors[rpc];
      if (std::string(rpc) != "StreamSpheres") {
        p50[rpc] = Percentile(v, 0.5);
        p99[rpc] = Percentile(v, 0.99);
      }
      if (lat.first_error.count(rpc)) spdlog::error("{}: first error {}", rpc, lat.first_error[rpc]);
    }
  }
  for (const auto& v : vehicles) {
    messages += v->messages_.load();
    bytes += v->bytes_.load();
  }
  j["errors"] = errors;
  j["errors_by_rpc"] = by_rpc;
  j["calls"] = calls;
  j["p50_ms"] = p50;
  j["p99_ms"] = p99;
  j["skipped_queries"] = skipped;
  j["stream_messages"] = messages;
  j["stream_mb"] = bytes / 1e6;
  j["rss_start_mb"] = rss_start;
  j["rss_peak_mb"] = rss_peak;
  j["rss_end_mb"] = rss_end;
  if (flags.json) {
    PrintJson(j);
  } else {
    std::printf("%d clients, %.0f s: %lld errors; QueryNearest p99 %.2f ms, GetSphere p99 %.2f ms; server RSS %.0f -> %.0f "
                "(peak %.0f) MB\n",
                clients, seconds, static_cast<long long>(errors), p99["QueryNearest"].get<double>(),
                p99["GetSphere"].get<double>(), rss_start, rss_end, rss_peak);
  }
  return errors == 0 ? 0 : 1;
}

}  // namespace spheremap::cli
