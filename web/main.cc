// spheremap-web: the map inspector in the browser, over spheremapd.
//
//   spheremap-web --server 127.0.0.1:50051 --listen 127.0.0.1:8080
//
// Serves the single-page app (web/app, built by scripts/build.sh into build/share/spheremap/web) and its JSON API
// (web/inspector.h), making every call to spheremapd with the token the page sends, so tokens and
// scopes are spheremapd's. Listening beyond loopback needs --tls-cert/--tls-key (tokens travel in
// headers), or --insecure for a TLS proxy in front. SIGINT/SIGTERM: stops and exits 0; a bad
// flag 2; a port that cannot be bound 1.
#include <csignal>
#include <cstdio>
#include <thread>

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "server/listen_address.h"
#include "web/inspector.h"

#ifndef SPHEREMAP_VERSION
#define SPHEREMAP_VERSION "unknown"
#endif
#ifndef SPHEREMAP_WEB_ROOT
#define SPHEREMAP_WEB_ROOT ""
#endif

namespace {
volatile std::sig_atomic_t g_stop = 0;
void OnSignal(int) { g_stop = 1; }

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"spheremap-web: the map inspector in the browser (graph, panoramas, point clouds, changes, vehicles)"};
  app.set_version_flag("--version", std::string("spheremap-web ") + SPHEREMAP_VERSION);
  spheremap::web::InspectorOptions o;
  std::string web_root = SPHEREMAP_WEB_ROOT;
  bool insecure = false;
  std::string log_level = "info";
  bool log_requests = true;
  app.add_option("--server", o.backend.address,
                 "spheremapd address (HOST:PORT, a comma-separated replica list, or a gRPC target such as dns:///NAME:PORT)")
      ->capture_default_str();
  app.add_option("--listen", o.listen, "HOST:PORT the page is served on (port 0 picks one)")->capture_default_str();
  app.add_option("--web-root", web_root, "folder of the built page (index.html, assets/)")->capture_default_str();
  app.add_option("--threads", o.threads, "HTTP worker threads")->capture_default_str()->check(CLI::Range(1, 256));
  app.add_option("--ca", o.backend.ca_file, "TLS to spheremapd with this CA (PEM)")->check(CLI::ExistingFile);
  app.add_flag("--tls", o.backend.tls, "TLS to spheremapd with the system's roots");
  app.add_option("--client-cert", o.backend.client_cert_file, "mTLS to spheremapd: this certificate (PEM)")
      ->check(CLI::ExistingFile);
  app.add_option("--client-key", o.backend.client_key_file, "mTLS to spheremapd: its key (PEM)")->check(CLI::ExistingFile);
  app.add_option("--tls-server-name", o.backend.tls_server_name, "name spheremapd's certificate carries");
  app.add_option("--tls-cert", o.tls_cert_file, "serve the page over HTTPS with this certificate (PEM)")
      ->check(CLI::ExistingFile);
  app.add_option("--tls-key", o.tls_key_file, "... and its key (PEM)")->check(CLI::ExistingFile);
  app.add_flag("--insecure", insecure, "listen beyond loopback over plain HTTP (behind a TLS proxy only)");
  app.add_option("--max-graph-spheres", o.max_graph_spheres, "most spheres in one graph answer")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000000));
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error")->capture_default_str();
  app.add_flag("!--no-request-log", log_requests, "do not log each HTTP request");
  CLI11_PARSE(app, argc, argv);

  spdlog::set_default_logger(spdlog::stderr_color_mt("spheremap-web"));
  spdlog::set_level(spdlog::level::from_str(log_level));
  auto listen = spheremap::server::ParseListenAddress(o.listen);
  if (!listen.ok()) {
    std::fprintf(stderr, "spheremap-web: %s\n", std::string(listen.status().message()).c_str());
    return 2;
  }
  if (!listen->loopback && o.tls_cert_file.empty() && !insecure) {
    std::fprintf(stderr,
                 "spheremap-web: --listen %s is beyond loopback: tokens would cross the network in clear. Give "
                 "--tls-cert/--tls-key, or --insecure behind a TLS proxy\n",
                 o.listen.c_str());
    return 2;
  }
  o.web_root = web_root;
  if (log_requests) o.on_request = [](const std::string& line) { spdlog::info("{}", line); };
  auto server = spheremap::web::InspectorServer::Start(o);
  if (!server.ok()) {
    std::fprintf(stderr, "spheremap-web: %s\n", std::string(server.status().message()).c_str());
    return 1;
  }
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  spdlog::info("inspector on {}://{}:{} over spheremapd {} (page: {})", o.tls_cert_file.empty() ? "http" : "https",
               o.listen.substr(0, o.listen.rfind(':')), (*server)->port(), o.backend.address,
               web_root.empty() ? "not built" : web_root);
  std::printf("listening on %d\n", (*server)->port());
  std::fflush(stdout);
  while (!g_stop) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  spdlog::info("stopping");
  (*server)->Stop();
  return 0;
}
