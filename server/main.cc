// spheremapd: the spheremap map server.
//
//   spheremapd --maps DIR --listen 127.0.0.1:50051 [--config spheremapd.toml]
//
// Serves every NAME.db in DIR (spheremap.v1.MapService, gRPC health checking, reflection). Logs
// one structured line per RPC (key=value, or JSON with --log-json) to stderr. SIGTERM or SIGINT:
// stops accepting, lets streams finish their current sphere and RPCs complete within
// --drain-seconds, then closes every map cleanly and exits 0.
#include <csignal>
#include <cstdio>
#include <iostream>

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "support/process_tuning.h"
#include "server/map_server.h"

int main(int argc, char** argv) {
  spheremap::support::TuneMallocForLargeBuffers();
  spheremap::support::TuneMutexesForProduction();
  using spheremap::server::MapServer;
  using spheremap::server::RequestRecord;
  using spheremap::server::ServerOptions;

  CLI::App app{"spheremapd: the spheremap map server (gRPC spheremap.v1.MapService)"};
  app.set_config("--config", "", "TOML or INI file with the same options (command-line flags win)");
  ServerOptions o;
  std::string maps_dir;
  double drain_s = 10;
  std::string log_level = "info";
  bool log_json = false;
  bool log_requests = true;
  int max_message_mib = 4;
  app.add_option("--maps", maps_dir, "directory of NAME.db map files")->required()->check(CLI::ExistingDirectory);
  app.add_option("--listen", o.listen, "address:port to listen on (port 0 picks one)")->capture_default_str();
  app.add_option("--threads", o.worker_threads, "worker threads for database work")->capture_default_str()->check(CLI::Range(1, 256));
  app.add_option("--max-queued", o.max_queued, "queued requests before RESOURCE_EXHAUSTED")->capture_default_str();
  app.add_option("--max-k", o.limits.max_k, "QueryNearest k limit")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--max-box-area", o.limits.max_box_area_m2, "box area limit of GetGraph, m^2")->capture_default_str();
  app.add_option("--max-ingest-mib", o.limits.max_ingest_batch_bytes, "ingest batch limit")
      ->capture_default_str()
      ->transform([](std::string s) { return std::to_string(std::stoll(s) << 20); });
  app.add_option("--max-stream-rate", o.limits.max_stream_updates_per_s, "client state messages per second per stream")
      ->capture_default_str();
  app.add_option("--max-message-mib", max_message_mib, "largest message received or sent")->capture_default_str()->check(CLI::Range(2, 64));
  app.add_option("--drain-seconds", drain_s, "time given to streams and RPCs on shutdown")->capture_default_str();
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error")->capture_default_str();
  app.add_flag("--log-json", log_json, "one JSON object per log line");
  app.add_flag("!--no-request-log", log_requests, "do not log each RPC");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  o.maps_dir = maps_dir;
  o.max_receive_message_bytes = max_message_mib << 20;
  o.max_send_message_bytes = max_message_mib << 20;
  spdlog::set_default_logger(spdlog::stderr_color_mt("spheremapd"));
  spdlog::set_level(spdlog::level::from_str(log_level));
  if (log_json) {
    spdlog::set_pattern(R"({"time":"%Y-%m-%dT%H:%M:%S.%e%z","level":"%l",%v})");
  } else {
    spdlog::set_pattern("%Y-%m-%d %H:%M:%S.%e %l %v");
  }
  auto kv = [&](const std::string& k, const std::string& v) {
    return log_json ? "\"" + k + "\":\"" + v + "\"" : k + "=" + v;
  };
  auto msg = [&](const std::string& m) { return log_json ? "\"msg\":\"" + m + "\"" : m; };
  if (log_requests) {
    o.on_request = [&, log_json](const RequestRecord& r) {
      const std::string sep = log_json ? "," : " ";
      spdlog::info("{}{}{}{}{}{}{}{}{}{}{}{}{}", msg("rpc"), sep, kv("method", r.method), sep, kv("map", r.map), sep,
                   kv("code", std::to_string(r.code)), sep, kv("ms", fmt::format("{:.3f}", r.duration_ms)), sep,
                   kv("bytes_out", std::to_string(r.bytes_out)), sep,
                   kv("peer", r.peer) + (r.code != 0 ? sep + kv("error", r.message) : ""));
    };
  }

  // Block the shutdown signals before any thread starts, then wait for them here.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  auto server = MapServer::Start(o);
  if (!server.ok()) {
    spdlog::error("{}", log_json ? "\"msg\":\"cannot start\",\"error\":\"" + std::string(server.status().message()) + "\""
                                 : "cannot start: " + std::string(server.status().message()));
    return 1;
  }
  for (const auto& e : (*server)->registry().List()) {
    if (e.store) {
      spdlog::info("{}", log_json ? msg("map loaded") + "," + kv("map", e.name) : "map loaded: " + e.name);
    } else {
      spdlog::warn("{}", log_json ? msg("map not served") + "," + kv("map", e.name) + "," +
                                        kv("error", std::string(e.open_status.message()))
                                  : "map not served: " + e.name + ": " + std::string(e.open_status.message()));
    }
  }
  spdlog::info("{}", log_json ? msg("listening") + "," + kv("port", std::to_string((*server)->port()))
                              : "listening on port " + std::to_string((*server)->port()) + " (" + o.listen + ")");
  // For scripts: the port on stdout.
  std::cout << "port " << (*server)->port() << std::endl;

  int sig = 0;
  sigwait(&signals, &sig);
  spdlog::info("{}", log_json ? msg("shutting down") + "," + kv("signal", std::to_string(sig))
                              : "signal " + std::to_string(sig) + ": draining and shutting down");
  (*server)->Shutdown(std::chrono::milliseconds(static_cast<int64_t>(drain_s * 1000)));
  spdlog::info("{}", log_json ? msg("stopped") : "stopped: every map closed");
  return 0;
}
