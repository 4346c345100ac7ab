#include "server/map_server.h"

#include <condition_variable>
#include <mutex>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>

#include "core/file_io.h"
#include "server/listen_address.h"
#include "map_service.h"
#include "worker_pool.h"

namespace spheremap::server {

namespace {

Result<std::string> ReadPem(const std::filesystem::path& path, const char* what) {
  SM_ASSIGN_OR_RETURN(std::string pem, ReadWholeFile(path, what));
  if (pem.find("-----BEGIN") == std::string::npos) {
    return absl::InvalidArgumentError(std::string("the ") + what + " " + path.string() + " is not PEM");
  }
  return pem;
}

Result<std::shared_ptr<grpc::ServerCredentials>> Credentials(const TlsOptions& tls) {
  if (!tls.enabled()) return grpc::InsecureServerCredentials();
  if (tls.cert_file.empty() || tls.key_file.empty()) {
    return absl::InvalidArgumentError("TLS needs both a certificate (--tls-cert) and its key (--tls-key)");
  }
  grpc::SslServerCredentialsOptions o;
  grpc::SslServerCredentialsOptions::PemKeyCertPair pair;
  SM_ASSIGN_OR_RETURN(pair.cert_chain, ReadPem(tls.cert_file, "TLS certificate"));
  SM_ASSIGN_OR_RETURN(pair.private_key, ReadPem(tls.key_file, "TLS key"));
  o.pem_key_cert_pairs.push_back(std::move(pair));
  if (!tls.client_ca_file.empty()) {
    SM_ASSIGN_OR_RETURN(o.pem_root_certs, ReadPem(tls.client_ca_file, "client CA"));
    o.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  return grpc::SslServerCredentials(o);
}

}  // namespace

struct MapServer::Impl {
  std::unique_ptr<WorkerPool> pool;
  bool anonymous = true;
  std::unique_ptr<MapServiceImpl> service;
  std::unique_ptr<grpc::Server> server;
  ServerOptions options;
  std::mutex mu;
  std::condition_variable cv;
  bool shut_down = false;
  bool done = false;
};

Result<std::unique_ptr<MapServer>> MapServer::Start(const ServerOptions& options) {
  if (options.worker_threads < 1 || options.worker_threads > 256) {
    return absl::InvalidArgumentError("worker_threads must be in [1, 256]");
  }
  if (options.limits.chunk_bytes < 1024 ||
      options.limits.chunk_bytes + 4096 > static_cast<size_t>(options.max_send_message_bytes)) {
    return absl::InvalidArgumentError("chunk_bytes must be >= 1 KiB and leave 4 KiB below max_send_message_bytes");
  }
  SM_ASSIGN_OR_RETURN(const ListenAddress listen, ParseListenAddress(options.listen));
  std::unique_ptr<MapServer> s(new MapServer());
  s->impl_ = std::make_unique<Impl>();
  Impl& impl = *s->impl_;
  impl.options = options;
  auto auth = std::make_shared<Authorizer>(Authorizer::Anonymous());
  if (!options.tokens_file.empty()) {
    SM_ASSIGN_OR_RETURN(*auth, Authorizer::Load(options.tokens_file));
  }
  impl.anonymous = auth->anonymous();
  // Protected mode, as databases do it: off loopback, tokens and TLS or an explicit --insecure.
  if (!listen.loopback && !options.insecure) {
    if (impl.anonymous) {
      return absl::FailedPreconditionError("refusing to listen on " + options.listen +
                                           " without a token file: give --tokens (and TLS), or --insecure for a "
                                           "trusted network");
    }
    if (!options.tls.enabled()) {
      return absl::FailedPreconditionError("refusing to listen on " + options.listen +
                                           " without TLS (tokens would cross the network in clear): give "
                                           "--tls-cert and --tls-key, or --insecure for a trusted network");
    }
  }
  SM_ASSIGN_OR_RETURN(std::shared_ptr<grpc::ServerCredentials> credentials, Credentials(options.tls));
  if (!options.database_url.empty() && !options.maps_dir.empty()) {
    return absl::InvalidArgumentError("serve a maps folder or a database, not both");
  }
  if (options.database_url.empty()) {
    SM_ASSIGN_OR_RETURN(s->registry_, MapRegistry::Open(options.maps_dir, options.store));
  } else {
    SM_ASSIGN_OR_RETURN(s->registry_, MapRegistry::OpenDatabase(options.database_url, options.store));
  }
  impl.pool = std::make_unique<WorkerPool>(options.worker_threads, options.max_queued);
  impl.service = std::make_unique<MapServiceImpl>(s->registry_.get(), impl.pool.get(), impl.options, auth);

  grpc::EnableDefaultHealthCheckService(true);
  if (options.reflection && impl.anonymous) grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  // A port another process holds is an error, not shared (clients would split between servers).
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.AddListeningPort(listen.ToGrpc(), credentials, &s->port_);
  builder.RegisterService(impl.service.get());
  builder.SetMaxReceiveMessageSize(options.max_receive_message_bytes);
  builder.SetMaxSendMessageSize(options.max_send_message_bytes);
  impl.server = builder.BuildAndStart();
  if (!impl.server || s->port_ == 0) {
    impl.server.reset();
    return absl::UnavailableError("cannot listen on " + options.listen +
                                  ": the port is held by another process or the address is not on this host");
  }
  // Build every map's in-memory index in the background now, not on its first query.
  if (options.store.memory_index) {
    for (const MapRegistry::Entry& e : s->registry_->List()) {
      if (!e.store) continue;
      auto store = e.store;
      impl.pool->Submit(Lane::kBulk, [store] { (void)store->Nearest(Eigen::Vector3d::Zero(), 1); });
    }
  }
  auto* health = impl.server->GetHealthCheckService();
  if (health) {
    health->SetServingStatus(true);
    health->SetServingStatus("spheremap.v1.MapService", true);
  }
  return s;
}

MapServer::~MapServer() { Shutdown(std::chrono::milliseconds(0)); }

Result<MapServer::ReloadReport> MapServer::Reload() {
  ReloadReport report;
  if (!impl_->options.tokens_file.empty()) {
    // A bad file keeps the tokens in force: a typo must not lock every client out.
    SM_ASSIGN_OR_RETURN(Authorizer auth, Authorizer::Load(impl_->options.tokens_file));
    report.tokens = auth.size();
    impl_->service->SetAuthorizer(std::make_shared<const Authorizer>(std::move(auth)));
  }
  SM_ASSIGN_OR_RETURN(MapRegistry::RescanReport maps, registry_->Rescan());
  report.added = std::move(maps.added);
  report.removed = std::move(maps.removed);
  return report;
}

void MapServer::Shutdown(std::chrono::milliseconds drain) {
  if (!impl_ || !impl_->server) return;  // never started
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    if (impl_->shut_down) return;
    impl_->shut_down = true;
  }
  if (auto* health = impl_->server->GetHealthCheckService()) health->SetServingStatus(false);
  impl_->service->StartDraining();
  impl_->server->Shutdown(std::chrono::system_clock::now() + drain);
  impl_->server->Wait();
  impl_->pool.reset();  // finishes queued work, joins
  registry_.reset();    // closes every map
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    impl_->done = true;
  }
  impl_->cv.notify_all();
}

MapServer::Stats MapServer::stats() const {
  Stats s;
  if (impl_ && impl_->service) {
    s.stream_spheres_loaded = impl_->service->stream_spheres_loaded;
    s.active_streams = impl_->service->active_streams;
    s.refused_over_cap = impl_->service->refused_over_cap;
    s.ingest_buffered_bytes = impl_->service->ingest_bytes_budget.used();
  }
  return s;
}

void MapServer::Wait() {
  std::unique_lock<std::mutex> lock(impl_->mu);
  impl_->cv.wait(lock, [&] { return impl_->done; });
}

}  // namespace spheremap::server
