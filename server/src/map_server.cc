#include "server/map_server.h"

#include <condition_variable>
#include <mutex>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>

#include "map_service.h"
#include "worker_pool.h"

namespace spheremap::server {

struct MapServer::Impl {
  std::unique_ptr<WorkerPool> pool;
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
  std::unique_ptr<MapServer> s(new MapServer());
  s->impl_ = std::make_unique<Impl>();
  Impl& impl = *s->impl_;
  impl.options = options;
  SM_ASSIGN_OR_RETURN(s->registry_, MapRegistry::Open(options.maps_dir, options.store));
  impl.pool = std::make_unique<WorkerPool>(options.worker_threads, options.max_queued);
  impl.service = std::make_unique<MapServiceImpl>(s->registry_.get(), impl.pool.get(), impl.options);

  grpc::EnableDefaultHealthCheckService(true);
  if (options.reflection) grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.listen, grpc::InsecureServerCredentials(), &s->port_);
  builder.RegisterService(impl.service.get());
  builder.SetMaxReceiveMessageSize(options.max_receive_message_bytes);
  builder.SetMaxSendMessageSize(options.max_send_message_bytes);
  impl.server = builder.BuildAndStart();
  if (!impl.server || s->port_ == 0) {
    return absl::UnavailableError("cannot listen on " + options.listen + " (address in use or invalid)");
  }
  // Build every map's in-memory index in the background now, not on its first query.
  if (options.store.memory_index) {
    for (const MapRegistry::Entry& e : s->registry_->List()) {
      if (!e.store) continue;
      auto store = e.store;
      impl.pool->Submit([store] { (void)store->Nearest(Eigen::Vector3d::Zero(), 1); });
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

void MapServer::Shutdown(std::chrono::milliseconds drain) {
  if (!impl_) return;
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
  }
  return s;
}

void MapServer::Wait() {
  std::unique_lock<std::mutex> lock(impl_->mu);
  impl_->cv.wait(lock, [&] { return impl_->done; });
}

}  // namespace spheremap::server
