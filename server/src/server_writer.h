#pragma once
// A server-streaming reactor over a MessageSource: the source is built on the worker pool (the
// database work), then each message is produced on the pool and written with one write in flight
// (gRPC's flow control is the back-pressure). Cancellation or a client gone away ends it at the
// next message.

#include <atomic>
#include <functional>
#include <memory>
#include <string>

#include "guard.h"
#include "map_service.h"
#include "proto/convert.h"

namespace spheremap::server {

template <typename Resp>
class MessageSource {
 public:
  virtual ~MessageSource() = default;
  // Fills the next message (may read the database); false at the end; an error ends the call.
  virtual Result<bool> Next(Resp* out) = 0;
  // True when Next only copies from memory: the next message is then made on gRPC's thread
  // without a hand-off to the pool.
  virtual bool InMemory() const { return false; }
};

template <typename Resp>
class ServerWriter final : public grpc::ServerWriteReactor<Resp> {
 public:
  using Loader = std::function<Result<std::unique_ptr<MessageSource<Resp>>>()>;

  ServerWriter(MapServiceImpl* service, grpc::CallbackServerContext* ctx, const char* method, std::string map,
               Loader loader)
      : service_(service), ctx_(ctx), method_(method), map_(std::move(map)), start_(std::chrono::steady_clock::now()) {
    if (auto who = service_->Admit(ctx_, method_, map_); !who.ok()) {
      Done(proto::ToGrpc(who.status()));
      return;
    }
    if (auto slot = service_->downloads_budget.TryTake()) {
      slot_ = std::move(*slot);
    } else {
      service_->refused_over_cap.fetch_add(1, std::memory_order_relaxed);
      Done(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                        "server at its limit of " + std::to_string(service_->downloads_budget.cap()) +
                            " concurrent downloads: retry later"));
      return;
    }
    if (!service_->pool().TrySubmit(Lane::kBulk, [this, loader = std::move(loader)] { Load(loader); })) {
      Done(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "server busy: worker queue full"));
    }
  }

  void OnWriteDone(bool ok) override {
    if (!ok) {
      Done(grpc::Status(grpc::StatusCode::CANCELLED, "client went away"));
      return;
    }
    if (source_->InMemory()) {
      WriteNext();
    } else {
      // Past the queue bound on purpose: one task per download at a time, downloads are capped
      // (max_downloads), so the queue stays within max_queued + max_downloads.
      service_->pool().Submit(Lane::kBulk, [this] { WriteNext(); });
    }
  }
  void OnDone() override { delete this; }

 private:
  void Load(const Loader& loader) {
    if (grpc::Status alive = MapServiceImpl::CheckAlive(ctx_); !alive.ok()) {
      Done(alive);
      return;
    }
    auto source = Guard(loader);
    if (!source.ok()) {
      Done(proto::ToGrpc(source.status()));
      return;
    }
    source_ = std::move(*source);
    WriteNext();
  }

  void WriteNext() {
    if (grpc::Status alive = MapServiceImpl::CheckAlive(ctx_); !alive.ok()) {
      Done(alive);
      return;
    }
    msg_.Clear();
    auto more = Guard([this] { return source_->Next(&msg_); });
    if (!more.ok()) {
      Done(proto::ToGrpc(more.status()));
      return;
    }
    if (!*more) {
      Done(grpc::Status::OK);
      return;
    }
    bytes_ += static_cast<int64_t>(msg_.ByteSizeLong());
    this->StartWrite(&msg_);
  }

  void Done(const grpc::Status& st) {
    if (finished_.exchange(true)) return;
    service_->Log(method_, map_, ctx_, st, start_, bytes_);
    this->Finish(st);
  }

  MapServiceImpl* service_;
  grpc::CallbackServerContext* ctx_;
  const char* method_;
  std::string map_;
  std::chrono::steady_clock::time_point start_;
  std::unique_ptr<MessageSource<Resp>> source_;
  Resp msg_;
  int64_t bytes_ = 0;
  std::atomic<bool> finished_{false};
  Budget::Lease slot_;  // held until OnDone deletes the writer
};

}  // namespace spheremap::server
