// spheremap bench-fleet [--out DIR] [--reuse] [--pg URL] [--clients 8] [--seconds 5] [--json]
//
// The fleet engine on this machine, in one run (docs/FLEET.md): the demo's city map served by
// spheremapd processes over SQLite (its file) and over PostgreSQL (a copy in a throwaway cluster
// this command starts through support/pg_cluster.h, or --pg URL), 1 replica and 3, loaded by
// --clients concurrent clients along the demo's query; then a vehicle tracking the query in real
// time over the list of 3 PostgreSQL replicas while the replica serving its stream is killed with
// SIGKILL half-way; then how long a sphere ingested through one replica takes to be served by
// another. Keys: nearest_qps_{sqlite,pg,pg_3}, getsphere_mbps_{sqlite,pg,pg_3} (and
// *_{sqlite,pg}_uncached: the servers without their blob cache),
// failover_lost_frames, failover_gap_ms, failover_resumes, change_visible_ms_{p50,p99}, copy_s.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cstring>
#include <optional>
#include <thread>

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "bench_util.h"
#include "cli_util.h"
#include "client/map_client.h"
#include "client/sphere_streamer.h"
#include "commands.h"
#include "demo_city.h"
#include "localizer/run_io.h"
#include "localizer/tracking/tracker.h"
#include "mapstore/map_copy.h"
#include "mapstore/pg_maps.h"
#include "support/pg_cluster.h"

namespace spheremap::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// A spheremapd process of this build (the sibling binary), on a port it picked.
class ServerProcess {
 public:
  static Result<std::unique_ptr<ServerProcess>> Start(const std::vector<std::string>& args, const fs::path& log) {
    std::error_code ec;
    const fs::path self = fs::read_symlink("/proc/self/exe", ec);
    const fs::path binary = (ec ? fs::path(".") : self.parent_path()) / "spheremapd";
    int out[2];
    if (::pipe(out) != 0) return absl::ResourceExhaustedError("no pipe");
    const pid_t pid = ::fork();
    if (pid < 0) return absl::ResourceExhaustedError("fork failed");
    if (pid == 0) {
      ::dup2(out[1], 1);
      const int err = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      if (err >= 0) ::dup2(err, 2);
      ::close(out[0]);
      std::vector<std::string> all = {binary.string()};
      all.insert(all.end(), args.begin(), args.end());
      std::vector<char*> argv;
      for (auto& a : all) argv.push_back(a.data());
      argv.push_back(nullptr);
      ::execv(binary.c_str(), argv.data());
      _exit(127);
    }
    ::close(out[1]);
    std::unique_ptr<ServerProcess> p(new ServerProcess());
    p->pid_ = pid;
    p->stdout_ = out[0];
    // "port N" on its stdout once it listens.
    std::string text;
    const auto deadline = Clock::now() + std::chrono::seconds(60);
    while (Clock::now() < deadline && text.find('\n') == std::string::npos) {
      pollfd f{out[0], POLLIN, 0};
      if (::poll(&f, 1, 200) <= 0) continue;
      char buf[256];
      const ssize_t n = ::read(out[0], buf, sizeof(buf));
      if (n <= 0) break;
      text.append(buf, static_cast<size_t>(n));
    }
    if (text.rfind("port ", 0) != 0) {
      return absl::UnavailableError("spheremapd did not start (its log: " + log.string() + ")");
    }
    p->port_ = std::atoi(text.c_str() + 5);
    return p;
  }
  ~ServerProcess() {
    if (pid_ > 0) {
      ::kill(pid_, SIGTERM);
      int status = 0;
      ::waitpid(pid_, &status, 0);
    }
    if (stdout_ >= 0) ::close(stdout_);
  }
  void Kill9() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGKILL);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
  }
  int port() const { return port_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }

 private:
  ServerProcess() = default;
  pid_t pid_ = -1;
  int stdout_ = -1;
  int port_ = 0;
};

struct Load {
  double nearest_qps = 0, getsphere_mbps = 0;
};

// `clients` threads, each with its own client (its own connection), for `seconds` each phase:
// QueryNearest (k = 4) at the query's positions in turn, then GetSphere of the spheres nearest them.
Result<Load> Measure(const std::string& address, const std::vector<Eigen::Vector3d>& positions, int clients,
                     double seconds) {
  std::vector<SphereId> ids;
  {
    client::ClientOptions co;
    co.address = address;
    co.map = "city";
    SM_ASSIGN_OR_RETURN(auto c, client::MapClient::Connect(co));
    for (size_t i = 0; i < positions.size(); i += 5) {
      SM_ASSIGN_OR_RETURN(auto near, c->QueryNearest(positions[i], 1));
      if (!near.empty() && (ids.empty() || ids.back() != near[0].header.id)) ids.push_back(near[0].header.id);
    }
  }
  if (ids.empty()) return absl::FailedPreconditionError("no sphere near the query");
  Load load;
  for (int phase = 0; phase < 2; ++phase) {
    std::atomic<int64_t> done{0}, bytes{0}, errors{0};
    std::vector<std::thread> threads;
    const auto t0 = Clock::now();
    const auto until = t0 + std::chrono::microseconds(static_cast<int64_t>(seconds * 1e6));
    for (int t = 0; t < clients; ++t) {
      threads.emplace_back([&, t] {
        client::ClientOptions co;
        co.address = address;
        co.map = "city";
        auto c = client::MapClient::Connect(co);
        if (!c.ok()) {
          ++errors;
          return;
        }
        for (size_t i = static_cast<size_t>(t) * 7; Clock::now() < until; ++i) {
          if (phase == 0) {
            auto r = (*c)->QueryNearest(positions[i % positions.size()], 4);
            if (r.ok()) ++done; else ++errors;
          } else {
            auto r = (*c)->GetSphere(ids[i % ids.size()]);
            if (r.ok()) {
              ++done;
              bytes += r->bytes();
            } else {
              ++errors;
            }
          }
        }
      });
    }
    for (auto& th : threads) th.join();
    const double s = std::chrono::duration<double>(Clock::now() - t0).count();
    if (errors > 0) return absl::InternalError(std::to_string(errors.load()) + " failed calls against " + address);
    if (phase == 0) load.nearest_qps = done / s;
    else load.getsphere_mbps = bytes / s / 1e6;
  }
  return load;
}

}  // namespace

int RunBenchFleet(int argc, char** argv) {
  CLI::App app{"The fleet engine: SQLite and PostgreSQL backends, 1 and 3 replicas of spheremapd, concurrent clients,\n"
               "a replica killed with SIGKILL under a tracking vehicle, and how fast a change reaches another replica."};
  app.name("spheremap bench-fleet");
  std::string out = "out/bench-stream";
  bool reuse = false;
  std::string pg_url;
  int clients = 8;
  double seconds = 5;
  int change_reps = 40;
  DemoCityOptions city;
  CommonFlags flags;
  app.add_option("--out", out, "directory of the demo city (the map, the query run; bench-stream's)")->capture_default_str();
  app.add_flag("--reuse", reuse, "reuse the city and map in --out when they are there (else they are built)");
  app.add_option("--pg", pg_url, "a PostgreSQL database to use (postgresql://...; default: a throwaway cluster)");
  app.add_option("--clients", clients, "concurrent clients of the throughput phases")->capture_default_str()->check(CLI::Range(1, 256));
  app.add_option("--seconds", seconds, "seconds of each throughput phase")->capture_default_str()->check(CLI::Range(0.5, 600.0));
  app.add_option("--change-reps", change_reps, "ingests timed until another replica serves them")
      ->capture_default_str()->check(CLI::Range(5, 10000));
  AddCommonFlags(app, &flags, "print the figures as JSON on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags, /*json_quiets=*/false);

  const fs::path dir = out;
  const fs::path map_path = dir / "maps" / "city.db";
  nlohmann::json figures;
  figures["clients"] = clients;
  figures["seconds_per_phase"] = seconds;
  if (!(reuse && fs::exists(map_path) && fs::exists(dir / "world" / "query0"))) {
    std::error_code ec;
    fs::remove_all(dir / "maps", ec);
    auto built = BuildDemoCity(city, dir, [](const std::string& s, int d, int t) {
      spdlog::info("city: {} {}/{}", s, d, t);
    });
    if (!built.ok()) return Fail(built.status(), "bench-fleet: the city");
  }
  auto query = localizer::OpenRun(dir / "world" / "query0");
  if (!query.ok()) return Fail(query.status(), "bench-fleet");
  std::vector<Eigen::Vector3d> positions;
  for (const auto& f : query->frames) {
    if (!f.ground_truth) return Fail(absl::InvalidArgumentError("the query run lacks ground truth"), "bench-fleet");
    positions.push_back(f.ground_truth->translation);
  }
  const fs::path logs = dir / "fleet-logs";
  fs::create_directories(logs);

  // The database: a throwaway cluster unless given, the map copied into it.
  std::unique_ptr<support::PgCluster> cluster;
  if (pg_url.empty()) {
    support::PgClusterOptions po;
    po.settings = {"max_connections=200", "shared_buffers=256MB"};  // durable (fsync on): a server's setting
    auto started = support::PgCluster::Start(po);
    if (!started.ok()) return Fail(started.status(), "bench-fleet: PostgreSQL");
    cluster = std::move(*started);
    if (Status st = cluster->Psql("CREATE DATABASE maps"); !st.ok()) return Fail(st, "bench-fleet: PostgreSQL");
    pg_url = cluster->url("maps");
  }
  {
    (void)mapstore::DropDatabaseMap(pg_url, "city");
    (void)mapstore::DropDatabaseMap(pg_url, "changes");
    auto src = OpenExistingMap(map_path.string());
    if (!src.ok()) return Fail(src.status(), "bench-fleet: the map");
    auto info = (*src)->GetMapInfo();
    if (!info.ok()) return Fail(info.status(), "bench-fleet: the map");
    mapstore::Options o;
    o.error_if_exists = true;
    o.tile_size = info->tile_size;
    auto dst = mapstore::MapStore::Open(o, mapstore::DatabaseMapUrl(pg_url, "city"));
    if (!dst.ok()) return Fail(dst.status(), "bench-fleet: the database map");
    const auto t0 = Clock::now();
    auto copied = mapstore::CopyMap(**src, **dst);
    if (!copied.ok()) return Fail(copied.status(), "bench-fleet: copy into the database");
    figures["copy_s"] = std::chrono::duration<double>(Clock::now() - t0).count();
    figures["spheres"] = copied->spheres;
    figures["blob_bytes"] = copied->blob_bytes;
    spdlog::info("copied the map into PostgreSQL: {} spheres, {:.1f} MB, {:.1f} s", copied->spheres,
                 copied->blob_bytes / 1e6, figures["copy_s"].get<double>());
  }
  const std::vector<std::string> common = {"--listen", "127.0.0.1:0", "--threads", "2", "--no-request-log"};
  auto server_args = [&](bool pg) {
    std::vector<std::string> a = common;
    if (pg) {
      a.push_back("--store");
      a.push_back(pg_url);
    } else {
      a.push_back("--maps");
      a.push_back((dir / "maps").string());
    }
    return a;
  };

  // Throughput: one replica of each backend (with the server's blob cache, its default, and
  // without: every blob read from the store), then three of PostgreSQL behind one list.
  for (const char* backend : {"sqlite", "pg"}) {
    for (bool cached : {true, false}) {
      std::vector<std::string> args = server_args(std::string(backend) == "pg");
      if (!cached) {
        args.push_back("--blob-cache-mib");
        args.push_back("0");
      }
      auto server = ServerProcess::Start(args, logs / (std::string(backend) + ".log"));
      if (!server.ok()) return Fail(server.status(), "bench-fleet");
      auto load = Measure((*server)->address(), positions, clients, seconds);
      if (!load.ok()) return Fail(load.status(), "bench-fleet");
      const std::string suffix = std::string(backend) + (cached ? "" : "_uncached");
      figures["nearest_qps_" + suffix] = load->nearest_qps;
      figures["getsphere_mbps_" + suffix] = load->getsphere_mbps;
      spdlog::info("{}, 1 replica{}: {:.0f} QueryNearest/s, GetSphere {:.1f} MB/s", backend,
                   cached ? "" : ", no blob cache", load->nearest_qps, load->getsphere_mbps);
    }
  }
  std::vector<std::unique_ptr<ServerProcess>> replicas;
  std::string list;
  for (int i = 0; i < 3; ++i) {
    auto s = ServerProcess::Start(server_args(true), logs / ("replica" + std::to_string(i) + ".log"));
    if (!s.ok()) return Fail(s.status(), "bench-fleet");
    list += (i ? "," : "") + (*s)->address();
    replicas.push_back(std::move(*s));
  }
  {
    auto load = Measure(list, positions, clients, seconds);
    if (!load.ok()) return Fail(load.status(), "bench-fleet");
    figures["nearest_qps_pg_3"] = load->nearest_qps;
    figures["getsphere_mbps_pg_3"] = load->getsphere_mbps;
    spdlog::info("pg, 3 replicas: {:.0f} QueryNearest/s, GetSphere {:.1f} MB/s", load->nearest_qps, load->getsphere_mbps);
  }

  // Change visibility: a sphere ingested through replica 0, polled on replica 1 until served.
  {
    client::ClientOptions ca, cb;
    ca.address = replicas[0]->address();
    cb.address = replicas[1]->address();
    ca.map = cb.map = "changes";
    auto a = client::MapClient::Connect(ca);
    auto b = client::MapClient::Connect(cb);
    if (!a.ok() || !b.ok()) return Fail(a.ok() ? b.status() : a.status(), "bench-fleet");
    auto src = OpenExistingMap(map_path.string());
    if (!src.ok()) return Fail(src.status(), "bench-fleet");
    auto first = (*src)->NewSphereIterator();
    first->SeekToFirst();
    if (!first->Valid()) return Fail(absl::FailedPreconditionError("the map is empty"), "bench-fleet");
    SphereHeader h = first->header();
    std::vector<mapstore::EncodedBlob> blobs;
    for (const BlobInfo& bi : h.blobs) {
      auto bytes = (*src)->GetBlob(h.id, bi.channel, bi.level);
      if (!bytes.ok()) return Fail(bytes.status(), "bench-fleet");
      blobs.push_back({bi.channel, bi.level, std::move(*bytes)});
    }
    h.blobs.clear();
    std::vector<double> visible_ms;
    for (int rep = 0; rep < change_reps; ++rep) {
      auto one = mapstore::MapStore::Open(mapstore::Options(), mapstore::kInMemoryPath);
      if (!one.ok()) return Fail(one.status(), "bench-fleet");
      SphereHeader put = h;
      put.id = 1000 + rep;
      put.pose.translation += Eigen::Vector3d(1000.0 + 10.0 * rep, 0, 0);  // a place of its own
      mapstore::WriteBatch batch;
      batch.PutSphere(put, blobs);
      if (Status st = (*one)->Write(batch).status(); !st.ok()) return Fail(st, "bench-fleet");
      const auto t0 = Clock::now();
      auto ingested = (*a)->Ingest(**one);
      if (!ingested.ok()) return Fail(ingested.status(), "bench-fleet: ingest");
      double ms = -1;
      while (Clock::now() - t0 < std::chrono::seconds(10)) {
        auto near = (*b)->QueryNearest(put.pose.translation, 1, 0.01);
        if (near.ok() && !near->empty() && near->front().header.id == put.id) {
          ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
          break;
        }
      }
      if (ms < 0) return Fail(absl::DeadlineExceededError("a change never reached the other replica"), "bench-fleet");
      visible_ms.push_back(ms);
    }
    figures["change_visible_ms_p50"] = Percentile(visible_ms, 0.5);
    figures["change_visible_ms_p99"] = Percentile(visible_ms, 0.99);
    spdlog::info("ingest through one replica until another serves it: p50 {:.1f} ms, p99 {:.1f} ms",
                 figures["change_visible_ms_p50"].get<double>(), figures["change_visible_ms_p99"].get<double>());
  }

  // Failover: the query tracked in real time over the 3 replicas; half-way, the replica serving
  // the stream is killed with SIGKILL.
  {
    client::ClientOptions co;
    co.address = list;
    co.map = "city";
    auto c = client::MapClient::Connect(co);
    if (!c.ok()) return Fail(c.status(), "bench-fleet");
    client::StreamerOptions so;
    so.view_half_angle = client::ViewHalfAngleOf(query->intrinsics.camera);
    auto streamer = client::SphereStreamer::Start(**c, so);
    if (!streamer.ok()) return Fail(streamer.status(), "bench-fleet");
    localizer::TrackerOptions to;
    to.realtime = true;
    to.wait_s = 60;
    const size_t kill_at = query->frames.size() / 2;
    std::vector<double> localised_at;  // wall seconds of each localised frame
    double killed_at = -1;
    std::string killed;
    int lost = 0;
    const auto t0 = Clock::now();
    auto summary = localizer::TrackRun(*query, **streamer, *query->frames[0].ground_truth, to,
                                       [&](const localizer::TrackedFrame& f) {
                                         const double now = std::chrono::duration<double>(Clock::now() - t0).count();
                                         if (f.status == "converged") localised_at.push_back(now); else ++lost;
                                         if (f.index + 1 == kill_at) {
                                           const std::string peer = (*streamer)->peer();
                                           for (auto& r : replicas) {
                                             if (r && peer.size() > 0 &&
                                                 peer.find(":" + std::to_string(r->port())) != std::string::npos) {
                                               killed = r->address();
                                               r->Kill9();
                                               killed_at = now;
                                             }
                                           }
                                         }
                                       });
    if (!summary.ok()) return Fail(summary.status(), "bench-fleet: the drive");
    if (killed_at < 0) return Fail(absl::InternalError("no replica served the stream at the kill"), "bench-fleet");
    double gap = 0;
    for (size_t i = 1; i < localised_at.size(); ++i) {
      // The longest interval between two localised frames around the kill (from 2 s before to 5 s after).
      if (localised_at[i] < killed_at - 2 || localised_at[i - 1] > killed_at + 5) continue;
      gap = std::max(gap, localised_at[i] - localised_at[i - 1]);
    }
    const client::StreamerCounters sc = (*streamer)->counters();
    figures["failover_frames"] = query->frames.size();
    figures["failover_lost_frames"] = lost;
    figures["failover_gap_ms"] = gap * 1e3;
    figures["failover_frame_interval_ms"] = 1e3 * summary->wall_s / std::max<size_t>(1, query->frames.size());
    figures["failover_resumes"] = sc.resumes;
    figures["failover_resume_gap_ms"] = sc.resume_gap_ms;
    figures["failover_stalls"] = sc.stalls;
    figures["failover_killed"] = killed;
    spdlog::info("failover: killed {} at frame {}; {} lost of {}, longest gap {:.0f} ms, {} resumes ({:.0f} ms)", killed,
                 kill_at, lost, query->frames.size(), gap * 1e3, sc.resumes, sc.resume_gap_ms);
    if (Status st = (*streamer)->status(); !st.ok()) return Fail(st, "bench-fleet: the stream");
  }
  replicas.clear();
  PrintJson(figures);
  return 0;
}

}  // namespace spheremap::cli
