// spheremap bench-server: the map server's figures (docs/PERFORMANCE.md), each against bare gRPC
// measured in the same run on the same machine:
//   * QueryNearest (k = 4) on a map of N header-only spheres (default 1,000,000) with C concurrent
//     clients (default 16, one channel each) on loopback: QPS, p50, p99; against a bare echo RPC
//     with the same request and response sizes.
//   * GetSphere of full 2048x1024 spheres (every channel): MB/s; against a bare server stream of
//     the same bytes in the same chunk size.
//   * StreamSpheres: a client moving at 20 m/s along a synthetic city map (spheres every 2 m) with
//     a 64 MiB cache, localiser ticks at 30 Hz: stalls, bytes per metre.

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <atomic>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <random>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "bench_util.h"
#include "cli_util.h"
#include "client/map_client.h"
#include "client/sphere_streamer.h"
#include "commands.h"
#include "localizer/mapping/build_gt.h"
#include "localizer/reference.h"
#include "localizer/synth/runs.h"
#include "localizer/synth/world.h"
#include "mapstore/map_store.h"
#include "server/map_server.h"
#include "spheremap/bench/v1/echo.grpc.pb.h"
#include "spheremap/v1/map_service.grpc.pb.h"

namespace spheremap::cli {
namespace {

namespace fs = std::filesystem;
namespace v1 = ::spheremap::v1;
namespace bench = ::spheremap::bench::v1;
using nlohmann::json;

// The bare baseline: echo replies inline on gRPC's callback threads, no database, no pool.
class EchoImpl final : public bench::EchoService::CallbackService {
 public:
  grpc::ServerUnaryReactor* Echo(grpc::CallbackServerContext* ctx, const bench::EchoRequest* req,
                                 bench::EchoResponse* resp) override {
    resp->mutable_payload()->assign(static_cast<size_t>(req->response_bytes()), 'x');
    auto* r = ctx->DefaultReactor();
    r->Finish(grpc::Status::OK);
    return r;
  }
  grpc::ServerWriteReactor<bench::EchoResponse>* Stream(grpc::CallbackServerContext*, const bench::EchoRequest* req) override {
    class Writer : public grpc::ServerWriteReactor<bench::EchoResponse> {
     public:
      explicit Writer(const bench::EchoRequest* req) : left_(req->stream_messages()) {
        msg_.mutable_payload()->assign(static_cast<size_t>(req->response_bytes()), 'x');
        Next();
      }
      void OnWriteDone(bool ok) override {
        if (!ok) {
          Finish(grpc::Status::CANCELLED);
          return;
        }
        Next();
      }
      void OnDone() override { delete this; }

     private:
      void Next() {
        if (left_-- <= 0) {
          Finish(grpc::Status::OK);
          return;
        }
        StartWrite(&msg_);
      }
      int left_;
      bench::EchoResponse msg_;
    };
    return new Writer(req);
  }
};

std::shared_ptr<grpc::Channel> NewChannel(int port, int id) {
  grpc::ChannelArguments args;
  args.SetInt("spheremap.bench.channel", id);  // distinct arguments: a connection per client
  args.SetMaxReceiveMessageSize(8 << 20);
  return grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials(), args);
}

struct LoadResult {
  double qps = 0, p50_ms = 0, p99_ms = 0;
  int64_t calls = 0, errors = 0;
};

// QPS and latency percentiles of per-client latency lists over `wall_s`.
LoadResult Summarise(const std::vector<std::vector<double>>& latencies, int64_t errors, double wall_s) {
  std::vector<double> all;
  for (const auto& l : latencies) all.insert(all.end(), l.begin(), l.end());
  LoadResult r;
  r.calls = static_cast<int64_t>(all.size());
  r.errors = errors;
  r.qps = all.size() / wall_s;
  r.p50_ms = Percentile(all, 0.5);
  r.p99_ms = Percentile(all, 0.99);
  return r;
}

// Runs `call(stub, rng)` from `clients` threads for `seconds`, each with its own channel.
template <typename Service, typename Call>
LoadResult RunLoad(int port, int clients, double seconds, Call call) {
  std::vector<std::vector<double>> lat(clients);
  std::atomic<int64_t> errors{0};
  std::vector<std::thread> threads;
  const auto end = BenchClock::now() + std::chrono::microseconds(static_cast<int64_t>(seconds * 1e6));
  const auto t0 = BenchClock::now();
  for (int c = 0; c < clients; ++c) {
    threads.emplace_back([&, c] {
      auto stub = Service::NewStub(NewChannel(port, c));
      std::mt19937_64 rng(c + 1);
      while (BenchClock::now() < end) {
        const auto a = BenchClock::now();
        if (!call(*stub, rng)) ++errors;
        lat[c].push_back(Ms(a, BenchClock::now()));
      }
    });
  }
  for (auto& t : threads) t.join();
  return Summarise(lat, errors, Ms(t0, BenchClock::now()) / 1000.0);
}

// The same load with gRPC's callback client API: each client (its own channel) keeps one call in
// flight and issues the next from the completion, so no thread blocks per client and the cores
// go to gRPC and the server. `issue(client, done)` starts one call and calls done(ok) at its end.
template <typename Service, typename Issue>
LoadResult RunAsyncLoad(int port, int clients, double seconds, Issue issue) {
  struct Client {
    std::unique_ptr<typename Service::Stub> stub;
    std::mt19937_64 rng;
    std::vector<double> lat;
    int64_t errors = 0;
  };
  std::vector<Client> cs(clients);
  std::mutex mu;
  std::condition_variable cv;
  int active = clients;
  const auto end = BenchClock::now() + std::chrono::microseconds(static_cast<int64_t>(seconds * 1e6));
  std::function<void(int)> next = [&](int i) {
    if (BenchClock::now() >= end) {
      std::lock_guard<std::mutex> lock(mu);
      if (--active == 0) cv.notify_all();
      return;
    }
    const auto t0 = BenchClock::now();
    issue(*cs[i].stub, cs[i].rng, [&, i, t0](bool ok) {
      cs[i].lat.push_back(Ms(t0, BenchClock::now()));
      if (!ok) ++cs[i].errors;
      next(i);
    });
  };
  for (int i = 0; i < clients; ++i) {
    cs[i].stub = Service::NewStub(NewChannel(port, 100 + i));
    cs[i].rng.seed(i + 1);
  }
  const auto t0 = BenchClock::now();
  for (int i = 0; i < clients; ++i) next(i);
  {
    std::unique_lock<std::mutex> lock(mu);
    cv.wait(lock, [&] { return active == 0; });
  }
  const double wall = Ms(t0, BenchClock::now()) / 1000.0;
  std::vector<std::vector<double>> lat;
  int64_t errors = 0;
  for (auto& c : cs) {
    lat.push_back(std::move(c.lat));
    errors += c.errors;
  }
  return Summarise(lat, errors, wall);
}

// A map of full spheres rendered in the synthetic city (2048x1024 by default).
Status BuildSphereMap(const fs::path& path, int count, int width) {
  auto world = localizer::synth::World::Generate({});
  mapstore::Options o;
  o.error_if_exists = true;
  SM_ASSIGN_OR_RETURN(auto store, mapstore::MapStore::Open(o, path));
  const CameraModel cam = CameraModel::Equirectangular(width, width / 2);
  for (int i = 0; i < count; ++i) {
    const Pose pose = world->VehiclePose(20.0 + 2.0 * i, 3.0, 2.2);
    localizer::synth::RenderOptions ro;
    auto img = world->Render(pose, cam, ro);
    SM_ASSIGN_OR_RETURN(auto prepared, localizer::PrepareReference(img.rgb, img.depth, cam));
    SM_ASSIGN_OR_RETURN(auto blobs, localizer::EncodeReference(prepared));
    SphereHeader h;
    h.pose = pose;
    h.camera = cam;
    h.num_levels = static_cast<int>(prepared.levels.size());
    h.provenance = "bench-server";
    mapstore::WriteBatch b;
    b.PutSphere(h, std::move(blobs));
    SM_RETURN_IF_ERROR(store->Write(b).status());
  }
  return absl::OkStatus();
}

// The synthetic city's mapping run made into a map (spheres every 2 m along the route).
Status BuildCityMap(const fs::path& work, const fs::path& path, int width) {
  localizer::synth::SynthOptions so;
  so.world.route_blocks_x = 1;
  so.world.route_blocks_y = 1;
  so.mapping.width = width;
  so.mapping.height = width / 2;
  so.mapping.overlap = 0;
  so.query_runs = 0;
  SM_RETURN_IF_ERROR(localizer::synth::WriteSynthRuns(so, work / "city").status());
  SM_ASSIGN_OR_RETURN(localizer::Run run, localizer::OpenRun(work / "city" / "mapping"));
  mapstore::Options o;
  o.error_if_exists = true;
  SM_ASSIGN_OR_RETURN(auto store, mapstore::MapStore::Open(o, path));
  return localizer::BuildMapFromGroundTruth(run, *store, {}).status();
}

// What the phases share: the servers' ports, the maps and the command's options.
struct Phases {
  int port = 0, echo_port = 0;
  int clients = 16;
  double seconds = 5, speed = 20, cache_mib = 64;
  int64_t spheres = 0;
  bool blocking_clients = false;
  fs::path nearest_map, full_map, city_map;
};

Status InContext(const Status& st, const std::string& what) {
  return Status(st.code(), what + ": " + std::string(st.message()));
}

// QueryNearest against a bare echo of the same message sizes, `clients` in parallel.
Status BenchNearest(const Phases& ph, json& j) {
  const int port = ph.port, echo_port = ph.echo_port, clients = ph.clients;
  const double seconds = ph.seconds;
  const int64_t spheres = ph.spheres;
  const bool blocking_clients = ph.blocking_clients;
  const fs::path& nearest_map = ph.nearest_map;
  const std::string nearest_name = nearest_map.stem().string();
  const int64_t streets = StreetsFor(spheres);
  auto make_query = [&](std::mt19937_64& rng) {
    std::uniform_int_distribution<int64_t> pick(0, spheres - 1);
    std::uniform_real_distribution<double> jitter(-6, 6);
    const Eigen::Vector3d q = StreetPosition(pick(rng), streets) + Eigen::Vector3d(jitter(rng), jitter(rng), 0);
    v1::QueryNearestRequest req;
    req.set_map(nearest_name);
    req.mutable_position()->set_x(q.x());
    req.mutable_position()->set_y(q.y());
    req.mutable_position()->set_z(q.z());
    req.set_k(4);
    return req;
  };
  // Message sizes for the echo, from real calls.
  size_t req_bytes = 0, resp_bytes = 0;
  {
    auto stub = v1::MapService::NewStub(NewChannel(port, 1000));
    std::mt19937_64 rng(7);
    for (int i = 0; i < 50; ++i) {
      grpc::ClientContext ctx;
      v1::QueryNearestResponse resp;
      const auto req = make_query(rng);
      const auto t_first = BenchClock::now();
      grpc::Status st = stub->QueryNearest(&ctx, req, &resp);
      // The first query builds the map's in-memory position index (once per server start).
      if (i == 0) j["nearest_first_query_ms"] = Ms(t_first, BenchClock::now());
      if (!st.ok()) return InContext(absl::UnavailableError(st.error_message()), "bench-server: QueryNearest");
      req_bytes += req.ByteSizeLong();
      resp_bytes += resp.ByteSizeLong();
    }
    req_bytes /= 50;
    resp_bytes /= 50;
  }
  spdlog::info("QueryNearest: {} clients for {} s", clients, seconds);
  struct NearestCall {
    grpc::ClientContext ctx;
    v1::QueryNearestRequest req;
    v1::QueryNearestResponse resp;
  };
  struct EchoCall {
    grpc::ClientContext ctx;
    bench::EchoRequest req;
    bench::EchoResponse resp;
  };
  bench::EchoRequest echo_req;
  echo_req.mutable_payload()->assign(req_bytes > 4 ? req_bytes - 4 : 1, 'q');
  echo_req.set_response_bytes(static_cast<int>(resp_bytes > 3 ? resp_bytes - 3 : 1));
  LoadResult nearest, bare;
  if (!blocking_clients) {
    nearest = RunAsyncLoad<v1::MapService>(port, clients, seconds, [&](v1::MapService::Stub& stub, std::mt19937_64& rng,
                                                              std::function<void(bool)> done) {
      auto call = std::make_shared<NearestCall>();
      call->req = make_query(rng);
      stub.async()->QueryNearest(&call->ctx, &call->req, &call->resp, [call, done](grpc::Status st) {
        done(st.ok() && call->resp.neighbors_size() == 4);
      });
    });
    spdlog::info("echo: {} clients for {} s", clients, seconds);
    bare = RunAsyncLoad<bench::EchoService>(echo_port, clients, seconds, [&](bench::EchoService::Stub& stub, std::mt19937_64&,
                                                               std::function<void(bool)> done) {
      auto call = std::make_shared<EchoCall>();
      call->req = echo_req;
      stub.async()->Echo(&call->ctx, &call->req, &call->resp, [call, done](grpc::Status st) { done(st.ok()); });
    });
  } else {
    nearest = RunLoad<v1::MapService>(port, clients, seconds, [&](v1::MapService::Stub& stub, std::mt19937_64& rng) {
      grpc::ClientContext ctx;
      v1::QueryNearestResponse resp;
      return stub.QueryNearest(&ctx, make_query(rng), &resp).ok() && resp.neighbors_size() == 4;
    });
    spdlog::info("echo: {} clients for {} s", clients, seconds);
    bare = RunLoad<bench::EchoService>(echo_port, clients, seconds, [&](bench::EchoService::Stub& stub, std::mt19937_64&) {
      grpc::ClientContext ctx;
      bench::EchoResponse resp;
      return stub.Echo(&ctx, echo_req, &resp).ok();
    });
  }
  j["load_generator"] = blocking_clients ? "one blocking thread per client" : "callback API, one call in flight per client";
  j["request_bytes"] = req_bytes;
  j["response_bytes"] = resp_bytes;
  j["nearest_qps"] = nearest.qps;
  j["nearest_p50_ms"] = nearest.p50_ms;
  j["nearest_p99_ms"] = nearest.p99_ms;
  j["nearest_errors"] = nearest.errors;
  j["echo_qps"] = bare.qps;
  j["echo_p50_ms"] = bare.p50_ms;
  j["echo_p99_ms"] = bare.p99_ms;
  j["nearest_vs_echo"] = bare.qps > 0 ? nearest.qps / bare.qps : 0;

  return absl::OkStatus();
}

// GetSphere's MB/s against a bare stream of the same bytes, and the raw RPC's and the store's shares.
Status BenchGetSphere(const Phases& ph, json& j) {
  const int port = ph.port, echo_port = ph.echo_port;
  const double seconds = ph.seconds;
  const fs::path& full_map = ph.full_map;
  client::ClientOptions co;
  co.address = "127.0.0.1:" + std::to_string(port);
  co.map = full_map.stem().string();
  auto c = client::MapClient::Connect(co);
  if (!c.ok()) return InContext(c.status(), "bench-server");
  auto near = (*c)->QueryNearest(Eigen::Vector3d::Zero(), 64);
  if (!near.ok() || near->empty()) return InContext(near.ok() ? absl::NotFoundError("no spheres") : near.status(), "bench-server");
  int64_t bytes = 0, fetched = 0;
  const auto t0 = BenchClock::now();
  while (Ms(t0, BenchClock::now()) < seconds * 1000) {
    for (const auto& n : *near) {
      auto s = (*c)->GetSphere(n.header.id);
      if (!s.ok()) return InContext(s.status(), "bench-server: GetSphere");
      bytes += s->bytes();
      ++fetched;
    }
  }
  const double s = Ms(t0, BenchClock::now()) / 1000.0;
  const int64_t per_sphere = bytes / std::max<int64_t>(1, fetched);
  // The same RPC on a raw stub (no reassembly): the client library's share.
  {
    auto raw = v1::MapService::NewStub(NewChannel(port, 3000));
    std::vector<double> ms;
    for (int rep = 0; rep < 20; ++rep) {
      const auto a = BenchClock::now();
      grpc::ClientContext ctx;
      v1::GetSphereRequest req;
      req.set_map(co.map);
      req.set_id(near->front().header.id);
      req.set_level(-1);
      auto reader = raw->GetSphere(&ctx, req);
      v1::GetSphereResponse m;
      while (reader->Read(&m)) {
      }
      if (!reader->Finish().ok()) return InContext(absl::UnavailableError("raw GetSphere failed"), "bench-server");
      ms.push_back(Ms(a, BenchClock::now()));
    }
    j["getsphere_raw_ms"] = Percentile(ms, 0.5);
  }
  j["getsphere_mbps"] = bytes / 1e6 / s;
  j["getsphere_sphere_bytes"] = per_sphere;
  j["getsphere_ms"] = 1000.0 * s / fetched;
  auto stub = bench::EchoService::NewStub(NewChannel(echo_port, 2000));
  const int chunk = static_cast<int>(proto::kBlobChunkBytes);  // the server's messages
  bench::EchoRequest req;
  req.set_response_bytes(chunk);
  req.set_stream_messages(static_cast<int>((per_sphere + chunk - 1) / chunk));
  int64_t bare_bytes = 0;
  const auto t1 = BenchClock::now();
  while (Ms(t1, BenchClock::now()) < seconds * 1000) {
    grpc::ClientContext ctx;
    auto reader = stub->Stream(&ctx, req);
    bench::EchoResponse m;
    int64_t got = 0;
    while (reader->Read(&m)) got += static_cast<int64_t>(m.payload().size());
    if (!reader->Finish().ok()) return InContext(absl::UnavailableError("bare stream failed"), "bench-server");
    // Count what GetSphere would have counted for this sphere: the sphere's bytes.
    bare_bytes += std::min<int64_t>(got, per_sphere);
  }
  j["bare_stream_mbps"] = bare_bytes / 1e6 / (Ms(t1, BenchClock::now()) / 1000.0);
  j["getsphere_vs_bare"] = j["getsphere_mbps"].get<double>() / j["bare_stream_mbps"].get<double>();
  // The store's share: reading the same blobs from the map file in this process.
  {
    mapstore::Options ro;
    ro.read_only = true;
    ro.create_if_missing = false;
    auto local = mapstore::MapStore::Open(ro, full_map);
    if (!local.ok()) return InContext(local.status(), "bench-server");
    const SphereHeader& h = near->front().header;
    auto full = (*local)->GetSphereHeader(h.id);
    if (!full.ok()) return InContext(full.status(), "bench-server");
    j["getsphere_store_read_ms"] = TimeMs(9, [&] {
      for (const BlobInfo& b : full->blobs) (void)(*local)->GetBlob(h.id, b.channel, b.level);
    });
  }
  return absl::OkStatus();
}

// Predictive streaming to a client driving the city's spheres' path at `speed`.
Status BenchStreaming(const Phases& ph, json& j) {
  const int port = ph.port;
  const double speed = ph.speed, cache_mib = ph.cache_mib;
  const fs::path& city_map = ph.city_map;
  mapstore::Options ro;
  ro.read_only = true;
  ro.create_if_missing = false;
  auto local = mapstore::MapStore::Open(ro, city_map);
  if (!local.ok()) return InContext(local.status(), "bench-server");
  std::vector<Eigen::Vector3d> path;
  auto it = (*local)->NewSphereIterator();
  for (it->SeekToFirst(); it->Valid(); it->Next()) path.push_back(it->header().pose.translation);
  local->reset();
  client::ClientOptions co;
  co.address = "127.0.0.1:" + std::to_string(port);
  co.map = city_map.stem().string();
  auto c = client::MapClient::Connect(co);
  if (!c.ok()) return InContext(c.status(), "bench-server");
  client::StreamerOptions sto;
  sto.cache_bytes = static_cast<int64_t>(cache_mib * (1 << 20));
  auto streamer = client::SphereStreamer::Start(**c, sto);
  if (!streamer.ok()) return InContext(streamer.status(), "bench-server");
  // Arc length along the spheres' path.
  std::vector<double> s_at(path.size(), 0);
  for (size_t i = 1; i < path.size(); ++i) s_at[i] = s_at[i - 1] + (path[i] - path[i - 1]).norm();
  auto at = [&](double s, Eigen::Vector3d* dir) {
    size_t i = std::upper_bound(s_at.begin(), s_at.end(), s) - s_at.begin();
    i = std::clamp<size_t>(i, 1, path.size() - 1);
    const double f = std::clamp((s - s_at[i - 1]) / std::max(1e-9, s_at[i] - s_at[i - 1]), 0.0, 1.0);
    *dir = (path[i] - path[i - 1]).normalized();
    return Eigen::Vector3d(path[i - 1] + f * (path[i] - path[i - 1]));
  };
  Eigen::Vector3d dir = Eigen::Vector3d::UnitX();
  const Eigen::Vector3d start_position = at(0, &dir);
  (*streamer)->UpdatePose(start_position, dir * speed);
  (*streamer)->WaitUntilReady(path.front(), 3.0, 30);
  const client::StreamerCounters start = (*streamer)->counters();
  const double length = s_at.back();
  const double tick = 1.0 / 30;
  int ticks = 0;
  const auto t0 = BenchClock::now();
  for (;;) {
    const double t = Ms(t0, BenchClock::now()) / 1000.0;
    const double s = t * speed;
    if (s >= length) break;
    const Eigen::Vector3d p = at(s, &dir);
    (*streamer)->UpdatePose(p, dir * speed);
    (*streamer)->Nearest(p, 2, 3.0);  // a usable sphere within 1.5 sphere spacings
    ++ticks;
    std::this_thread::sleep_until(t0 + std::chrono::microseconds(static_cast<int64_t>(ticks * tick * 1e6)));
  }
  const client::StreamerCounters c1 = (*streamer)->counters();
  j["stream_length_m"] = length;
  j["stream_speed_mps"] = speed;
  j["stream_ticks"] = ticks;
  j["stream_stalls"] = c1.stalls - start.stalls;
  j["stream_misses"] = c1.misses - start.misses;
  j["stream_bytes_per_m"] = (c1.bytes_received) / length;
  j["stream_full_spheres"] = c1.spheres_received;
  j["stream_salient_spheres"] = c1.salient_received;
  j["stream_decode_ms_mean"] = c1.decoded ? c1.decode_ms / c1.decoded : 0;
  j["stream_evictions"] = c1.evictions;
  j["stream_drops"] = c1.drops;
  j["stream_error"] = std::string((*streamer)->status().message());
  return absl::OkStatus();
}

}  // namespace

int RunBenchServer(int argc, char** argv) {
  CLI::App app{"Map server figures against bare gRPC in the same run: QueryNearest QPS and latency with concurrent\n"
               "clients, GetSphere MB/s, and predictive streaming to a client moving at 20 m/s."};
  app.name("spheremap bench-server");
  std::string work = "bench-server-work";
  Phases ph;  // the options the phases take are bound to it directly
  ph.spheres = 1000000;
  int full_spheres = 4, full_width = 2048, city_width = 1024, threads = 4;
  bool skip_stream = false, no_inline = false;
  CommonFlags flags;
  app.add_option("--work", work, "directory for the benchmark maps (kept and reused)")->capture_default_str();
  app.add_option("--spheres", ph.spheres, "spheres of the QueryNearest map")->capture_default_str();
  app.add_option("--clients", ph.clients, "concurrent QueryNearest clients")->capture_default_str();
  app.add_option("--seconds", ph.seconds, "duration of each load phase")->capture_default_str();
  app.add_option("--full-spheres", full_spheres, "full spheres for GetSphere")->capture_default_str();
  app.add_option("--full-width", full_width, "their width (height = width / 2)")->capture_default_str();
  app.add_option("--city-width", city_width, "sphere width of the streaming map")->capture_default_str();
  app.add_option("--speed", ph.speed, "streaming client speed (m/s)")->capture_default_str();
  app.add_option("--cache-mib", ph.cache_mib, "streaming client cache (MiB)")->capture_default_str();
  app.add_option("--threads", threads, "server worker threads")->capture_default_str();
  app.add_flag("--blocking-clients", ph.blocking_clients, "one blocking client thread per connection instead of the callback API");
  app.add_flag("--no-inline", no_inline, "run QueryNearest on the worker pool too (ServerOptions::inline_queries)");
  app.add_flag("--skip-stream", skip_stream, "leave out the streaming phase (it builds a city map first)");
  AddCommonFlags(app, &flags, "print JSON on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  const fs::path maps = fs::path(work) / "maps";
  fs::create_directories(maps);
  json j;
  j["machine_cores"] = std::thread::hardware_concurrency();
  j["clients"] = ph.clients;
  j["spheres"] = ph.spheres;

  // ---- maps (built once, reused) ----
  ph.nearest_map = maps / ("nearest" + std::to_string(ph.spheres) + ".db");
  if (!fs::exists(ph.nearest_map)) {
    spdlog::info("building a {}-sphere header map", ph.spheres);
    json b;
    if (Status st = BuildHeaderMap(ph.nearest_map, ph.spheres, &b); !st.ok()) return Fail(st, "bench-server");
  }
  ph.full_map = maps / ("full" + std::to_string(full_width) + ".db");
  if (!fs::exists(ph.full_map)) {
    spdlog::info("rendering {} spheres of {}x{}", full_spheres, full_width, full_width / 2);
    if (Status st = BuildSphereMap(ph.full_map, full_spheres, full_width); !st.ok()) return Fail(st, "bench-server");
  }
  ph.city_map = maps / ("city" + std::to_string(city_width) + ".db");
  if (!skip_stream && !fs::exists(ph.city_map)) {
    spdlog::info("building the synthetic city map ({}x{} spheres every 2 m)", city_width, city_width / 2);
    if (Status st = BuildCityMap(work, ph.city_map, city_width); !st.ok()) return Fail(st, "bench-server");
  }

  server::ServerOptions so;
  so.maps_dir = maps;
  so.listen = "127.0.0.1:0";
  so.worker_threads = threads;
  so.inline_queries = !no_inline;
  auto srv = server::MapServer::Start(so);
  if (!srv.ok()) return Fail(srv.status(), "bench-server");
  EchoImpl echo;
  grpc::ServerBuilder eb;
  int echo_port = 0;
  eb.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &echo_port);
  eb.RegisterService(&echo);
  eb.SetMaxSendMessageSize(8 << 20);
  auto echo_server = eb.BuildAndStart();
  if (!echo_server) return Fail(absl::UnavailableError("echo server did not start"), "bench-server");

  ph.port = (*srv)->port();
  ph.echo_port = echo_port;
  Status st = BenchNearest(ph, j);
  if (st.ok()) st = BenchGetSphere(ph, j);
  if (st.ok() && !skip_stream) st = BenchStreaming(ph, j);
  echo_server->Shutdown();
  (*srv)->Shutdown(std::chrono::seconds(2));
  if (!st.ok()) return Fail(st, "bench-server");
  if (flags.json) {
    PrintJson(j);
  } else {
    std::printf("%s\n", j.dump(2).c_str());
  }
  return 0;
}

}  // namespace spheremap::cli
