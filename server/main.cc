// spheremapd: the spheremap map server.
//
//   spheremapd --maps DIR --listen 127.0.0.1:50051 [--config spheremapd.toml]
//   spheremapd --store postgresql://HOST/DB --listen ...     (every map of a PostgreSQL database)
//
// Serves every NAME.db in DIR, or every map of the database (spheremap.v1.MapService, gRPC health checking, reflection without
// tokens). Logs one structured line per RPC (key=value, or JSON with --log-json; values escaped) to
// stderr. Without --tokens it serves anonymous clients on loopback only; elsewhere it needs --tokens
// and --tls-cert/--tls-key, or --insecure (docs/SECURITY.md). SIGHUP re-reads the token file and
// the maps folder. SIGTERM or SIGINT: stops accepting, lets streams finish their current sphere and
// RPCs complete within --drain-seconds, then closes every map cleanly and exits 0. A bad --listen,
// a held port or a bad TLS file: a clear message and exit 1.
#include <csignal>
#include <cstdio>
#include <iostream>

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "support/process_tuning.h"
#include "mapstore/pg_maps.h"
#include "server/map_server.h"
#include "support/log_escape.h"

#ifndef SPHEREMAP_VERSION
#define SPHEREMAP_VERSION "unknown"
#endif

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
  std::string store_url;
  auto* maps_opt = app.add_option("--maps", maps_dir, "directory of NAME.db map files")->check(CLI::ExistingDirectory);
  auto* store_opt = app.add_option("--store", store_url,
                                   "serve every map of this PostgreSQL database instead (postgresql://[USER@]HOST[:PORT]/DB;"
                                   " password from PGPASSWORD or a PGPASSFILE, not the command line)")
                        ->check([](const std::string& v) {
                          return spheremap::mapstore::IsDatabaseUrl(v) ? std::string()
                                                                       : std::string("--store takes a postgresql:// URL");
                        });
  maps_opt->excludes(store_opt);
  app.set_version_flag("--version", std::string("spheremapd ") + SPHEREMAP_VERSION);
  app.add_option("--listen", o.listen, "HOST:PORT to listen on (port 0 picks one)")->capture_default_str();
  std::string tokens, tls_cert, tls_key, tls_client_ca;
  app.add_option("--tokens", tokens, "token file (spheremap token create); without it: anonymous, loopback only")
      ->check(CLI::ExistingFile);
  app.add_option("--tls-cert", tls_cert, "TLS certificate chain (PEM)")->check(CLI::ExistingFile);
  app.add_option("--tls-key", tls_key, "TLS private key (PEM)")->check(CLI::ExistingFile);
  app.add_option("--tls-client-ca", tls_client_ca, "require client certificates signed by this CA (mTLS)")
      ->check(CLI::ExistingFile);
  app.add_flag("--insecure", o.insecure, "allow a non-loopback --listen without tokens or TLS (trusted networks)");
  bool synchronous_full = false;
  app.add_flag("--synchronous-full", synchronous_full, "fsync every commit (survives power loss; slower ingest)");
  app.add_option("--world-extent", o.store.world_extent_m, "positions beyond +-this (m) are refused")->capture_default_str();
  app.add_option("--threads", o.worker_threads, "worker threads for database work")->capture_default_str()->check(CLI::Range(1, 256));
  app.add_option("--max-queued", o.max_queued, "queued requests before RESOURCE_EXHAUSTED")->capture_default_str();
  app.add_option("--max-k", o.limits.max_k, "QueryNearest k limit")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--max-box-area", o.limits.max_box_area_m2, "box area limit of GetGraph, m^2")->capture_default_str();
  int64_t max_ingest_mib = o.limits.max_ingest_batch_bytes >> 20;
  app.add_option("--max-ingest-mib", max_ingest_mib, "ingest batch limit (MiB)")
      ->capture_default_str()->check(CLI::Range(int64_t(1), int64_t(1) << 20));
  app.add_option("--max-stream-rate", o.limits.max_stream_updates_per_s, "client state messages per second per stream")
      ->capture_default_str();
  app.add_option("--max-streams", o.limits.max_streams, "concurrent StreamSpheres")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--max-streams-per-token", o.limits.max_streams_per_token, "concurrent StreamSpheres per token")
      ->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--max-downloads", o.limits.max_downloads, "concurrent GetSphere, GetTile, GetTileCloud")
      ->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--max-ingests", o.limits.max_ingests, "concurrent IngestSpheres")->capture_default_str()->check(CLI::PositiveNumber);
  int64_t max_ingest_buffer_mib = o.limits.max_ingest_buffered_bytes >> 20;
  app.add_option("--max-ingest-buffer-mib", max_ingest_buffer_mib, "uncommitted ingest bytes of all streams (MiB)")
      ->capture_default_str()->check(CLI::Range(int64_t(1), int64_t(1) << 20));
  app.add_option("--max-renders", o.limits.max_renders, "concurrent RenderView")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--max-cloud-points", o.limits.max_cloud_points, "points of one GetTileCloud")->capture_default_str();
  int64_t blob_cache_mib = o.limits.blob_cache_bytes >> 20;
  app.add_option("--blob-cache-mib", blob_cache_mib, "verified blobs kept in memory (MiB, 0 = none)")
      ->capture_default_str()->check(CLI::Range(int64_t(0), int64_t(1) << 20));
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
  if (maps_dir.empty() == store_url.empty()) {
    std::cerr << "spheremapd: give --maps DIR or --store postgresql://... (one of them)\n";
    return 2;
  }
  o.maps_dir = maps_dir;
  o.database_url = store_url;
  o.tokens_file = tokens;
  o.tls.cert_file = tls_cert;
  o.tls.key_file = tls_key;
  o.tls.client_ca_file = tls_client_ca;
  o.store.synchronous_full = synchronous_full;
  o.limits.max_ingest_batch_bytes = max_ingest_mib << 20;
  o.limits.max_ingest_buffered_bytes = max_ingest_buffer_mib << 20;
  o.limits.blob_cache_bytes = blob_cache_mib << 20;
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
    return log_json ? "\"" + k + "\":\"" + spheremap::support::JsonString(v) + "\""
                    : k + "=" + spheremap::support::LogfmtValue(v);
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
  sigaddset(&signals, SIGHUP);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  auto server = MapServer::Start(o);
  if (!server.ok()) {
    spdlog::error("{}", log_json ? msg("cannot start") + "," + kv("error", std::string(server.status().message()))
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
  for (;;) {
    sigwait(&signals, &sig);
    if (sig != SIGHUP) break;
    auto reloaded = (*server)->Reload();
    if (!reloaded.ok()) {
      spdlog::error("{}", log_json ? msg("reload failed") + "," + kv("error", std::string(reloaded.status().message()))
                                   : "reload failed (tokens and maps unchanged): " +
                                         std::string(reloaded.status().message()));
      continue;
    }
    for (const std::string& m : reloaded->added) {
      spdlog::info("{}", log_json ? msg("map loaded") + "," + kv("map", m) : "map loaded: " + kv("map", m));
    }
    for (const std::string& m : reloaded->removed) {
      spdlog::info("{}", log_json ? msg("map removed") + "," + kv("map", m) : "map removed: " + kv("map", m));
    }
    spdlog::info("{}", log_json ? msg("reloaded") + "," + kv("tokens", std::to_string(reloaded->tokens))
                                : "reloaded: " + kv("tokens", std::to_string(reloaded->tokens)));
  }
  spdlog::info("{}", log_json ? msg("shutting down") + "," + kv("signal", std::to_string(sig))
                              : "signal " + std::to_string(sig) + ": draining and shutting down");
  (*server)->Shutdown(std::chrono::milliseconds(static_cast<int64_t>(drain_s * 1000)));
  spdlog::info("{}", log_json ? msg("stopped") : "stopped: every map closed");
  return 0;
}
