// InspectorServer on cpp-httplib (Debian's libcpp-httplib-dev, built with OpenSSL):
// GET /api/... to InspectorApi, everything else from the built page's folder. Requests are GETs
// of at most a URL: bodies are refused (64 KiB cap), other methods on /api are 405.
// Eigen (through api.h) before httplib.h: glibc's <resolv.h>, which httplib includes, defines
// `_res`, a parameter name of Eigen's.
#include "api.h"
#include "server/listen_address.h"
#include "web/inspector.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <thread>

#include <httplib.h>

namespace spheremap::web {
namespace {

// The page loads only its own files; the Draco decoder runs as WebAssembly in a blob: worker.
constexpr char kContentSecurityPolicy[] =
    "default-src 'self'; script-src 'self' 'wasm-unsafe-eval'; worker-src 'self' blob:; "
    "img-src 'self' blob: data:; style-src 'self' 'unsafe-inline'; connect-src 'self' blob: data:; "
    "object-src 'none'; base-uri 'none'; frame-ancestors 'none'";

std::string BearerToken(const httplib::Request& req) {
  const std::string auth = req.get_header_value("Authorization");
  constexpr std::string_view kBearer = "Bearer ";
  if (auth.size() > kBearer.size() && auth.compare(0, kBearer.size(), kBearer) == 0) return auth.substr(kBearer.size());
  return {};
}

}  // namespace

struct InspectorServer::Impl {
  InspectorOptions options;
  std::unique_ptr<httplib::Server> http;
  std::unique_ptr<InspectorApi> api;
  std::thread thread;
  int port = 0;
  bool stopped = false;
};

Result<std::unique_ptr<InspectorServer>> InspectorServer::Start(const InspectorOptions& options) {
  SM_ASSIGN_OR_RETURN(const server::ListenAddress listen, server::ParseListenAddress(options.listen));
  if (options.threads < 1 || options.threads > 256) return absl::InvalidArgumentError("threads must be 1..256");
  if (options.tls_cert_file.empty() != options.tls_key_file.empty()) {
    return absl::InvalidArgumentError("TLS needs both a certificate and its key");
  }
  client::ClientOptions backend = options.backend;
  backend.token.clear();  // the page's tokens only
  SM_ASSIGN_OR_RETURN(std::unique_ptr<client::MapClient> c, client::MapClient::Connect(backend));
  // A replica list: one client per replica as well, for the vehicles of each (ListStreams is per
  // server; every other call goes over the balanced channel).
  std::vector<std::unique_ptr<client::MapClient>> replicas;
  if (backend.address.find(',') != std::string::npos) {
    size_t start = 0;
    while (start <= backend.address.size()) {
      const size_t comma = std::min(backend.address.find(',', start), backend.address.size());
      client::ClientOptions one = backend;
      one.address = backend.address.substr(start, comma - start);
      start = comma + 1;
      if (one.address.empty()) return absl::InvalidArgumentError("--server has an empty entry: '" + backend.address + "'");
      SM_ASSIGN_OR_RETURN(auto r, client::MapClient::Connect(one));
      replicas.push_back(std::move(r));
    }
  }
  std::unique_ptr<InspectorServer> s(new InspectorServer());
  s->impl_ = std::make_unique<Impl>();
  Impl& impl = *s->impl_;
  impl.options = options;
  impl.api = std::make_unique<InspectorApi>(std::move(c), options, std::move(replicas));
  if (!options.tls_cert_file.empty()) {
    for (const auto& f : {options.tls_cert_file, options.tls_key_file}) {
      if (!std::filesystem::is_regular_file(f)) return absl::InvalidArgumentError("TLS file '" + f + "' does not exist");
    }
    auto ssl = std::make_unique<httplib::SSLServer>(options.tls_cert_file.c_str(), options.tls_key_file.c_str());
    if (!ssl->is_valid()) return absl::InvalidArgumentError("the TLS certificate or key does not load");
    impl.http = std::move(ssl);
  } else {
    impl.http = std::make_unique<httplib::Server>();
  }
  httplib::Server& http = *impl.http;
  const int threads = options.threads;
  http.new_task_queue = [threads] { return new httplib::ThreadPool(threads); };
  http.set_payload_max_length(64 << 10);
  http.set_read_timeout(10);
  http.set_write_timeout(60);
  http.set_keep_alive_timeout(30);
  http.set_tcp_nodelay(true);  // without it a 550 KB bundle took 1.3 s on loopback (delayed ACKs)
  http.set_default_headers({{"Content-Security-Policy", kContentSecurityPolicy},
                            {"X-Content-Type-Options", "nosniff"},
                            {"Referrer-Policy", "no-referrer"},
                            {"X-Frame-Options", "DENY"}});
  // Debian's httplib compresses with brotli at quality 11 when the browser offers it: 1.1 s for
  // the page's 550 KB bundle (gzip: 19 ms). Offers of br are dropped before httplib reads them
  // (the Request is httplib's own mutable object, handed over as const).
  http.set_pre_routing_handler([](const httplib::Request& req, httplib::Response&) {
    auto& headers = const_cast<httplib::Request&>(req).headers;
    auto it = headers.find("Accept-Encoding");
    if (it != headers.end() && it->second.find("br") != std::string::npos) {
      it->second = it->second.find("gzip") != std::string::npos ? "gzip" : "identity";
    }
    return httplib::Server::HandlerResponse::Unhandled;
  });
  InspectorApi* api = impl.api.get();
  http.Get(R"(/api(/.*)?)", [api](const httplib::Request& req, httplib::Response& res) {
    ApiRequest ar;
    ar.path = req.path;
    for (const auto& [k, v] : req.params) ar.query[k] = v;
    ar.token = BearerToken(req);
    ApiResponse out = api->Handle(ar);
    res.status = out.status;
    for (const auto& [k, v] : out.headers) res.set_header(k, v);
    res.set_header("Cache-Control", "no-store");
    res.set_content(std::move(out.body), out.content_type.c_str());
  });
  auto not_allowed = [](const httplib::Request&, httplib::Response& res) {
    res.status = 405;
    res.set_header("Allow", "GET");
    res.set_content(R"({"error":"the inspector's API is read-only: GET only","code":"UNIMPLEMENTED"})", "application/json");
  };
  http.Post(R"(/api(/.*)?)", not_allowed);
  http.Put(R"(/api(/.*)?)", not_allowed);
  http.Patch(R"(/api(/.*)?)", not_allowed);
  http.Delete(R"(/api(/.*)?)", not_allowed);
  const bool built = !options.web_root.empty() && std::filesystem::is_regular_file(options.web_root / "index.html");
  if (built) {
    // Hashed assets may be cached for long; index.html is revalidated (a rebuilt page is seen).
    http.set_mount_point("/", options.web_root.string());
    http.set_file_request_handler([](const httplib::Request& req, httplib::Response& res) {
      if (req.path.rfind("/assets/", 0) == 0) res.set_header("Cache-Control", "public, max-age=31536000, immutable");
      else res.set_header("Cache-Control", "no-cache");
    });
    http.set_file_extension_and_mimetype_mapping("wasm", "application/wasm");
    http.set_file_extension_and_mimetype_mapping("mjs", "text/javascript");
  } else {
    const std::string why = "the inspector's page is not built (" +
                            (options.web_root.empty() ? std::string("no --web-root") : options.web_root.string() + "/index.html missing") +
                            "): run scripts/build.sh (npm ci and vite build in web/app); the API under /api is served\n";
    http.Get("/", [why](const httplib::Request&, httplib::Response& res) {
      res.status = 503;
      res.set_content(why, "text/plain");
    });
  }
  if (options.on_request) {
    auto log = options.on_request;
    http.set_logger([log](const httplib::Request& req, const httplib::Response& res) {
      log("method=" + req.method + " path=" + req.path + " status=" + std::to_string(res.status) +
          " bytes=" + std::to_string(res.body.size()) + " remote=" + req.remote_addr);
    });
  }
  if (listen.port == 0) {
    impl.port = http.bind_to_any_port(listen.host);
    if (impl.port <= 0) return absl::UnavailableError("cannot listen on " + options.listen);
  } else {
    if (!http.bind_to_port(listen.host, listen.port)) {
      return absl::UnavailableError("cannot listen on " + options.listen + " (taken, or not an address of this machine)");
    }
    impl.port = listen.port;
  }
  impl.thread = std::thread([&http] { http.listen_after_bind(); });
  // Serving once listen_after_bind has started its loop (Stop() before would be lost).
  for (int i = 0; i < 500 && !http.is_running(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  return s;
}

InspectorServer::~InspectorServer() { Stop(); }

int InspectorServer::port() const { return impl_->port; }

void InspectorServer::Stop() {
  if (!impl_ || impl_->stopped) return;
  impl_->stopped = true;
  impl_->http->stop();
  if (impl_->thread.joinable()) impl_->thread.join();
}

void InspectorServer::Wait() {
  while (!impl_->stopped && impl_->http->is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(100));
}

}  // namespace spheremap::web
