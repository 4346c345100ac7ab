// IngestSpheres: a client stream of sphere headers, blob chunks and edges; each `commit` writes the
// batch so far in one transaction, and nothing else writes. The open batch is dropped whatever ends
// the stream (cancel, disconnect, deadline, error, or a plain end: FAILED_PRECONDITION naming what
// was dropped). A batch over the size limit (headers, edges and blob bytes) is RESOURCE_EXHAUSTED; a
// malformed item INVALID_ARGUMENT; an existing id without `replace` ALREADY_EXISTS. A new map's file
// is created by its first commit. The stream holds the map's write lease: DeleteMap waits for it.

#include <cmath>

#include "guard.h"
#include "map_service.h"
#include "proto/blob_chunks.h"
#include "proto/convert.h"

namespace spheremap::server {
namespace {

using Req = v1::IngestSpheresRequest;

class IngestReactor final : public grpc::ServerReadReactor<Req> {
 public:
  IngestReactor(MapServiceImpl* service, grpc::CallbackServerContext* ctx, v1::IngestSpheresResponse* resp)
      : service_(service), ctx_(ctx), resp_(resp), start_(std::chrono::steady_clock::now()) {
    if (auto slot = service_->ingests_budget.TryTake()) {
      slot_ = std::move(*slot);
    } else {
      service_->refused_over_cap.fetch_add(1, std::memory_order_relaxed);
      Done(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                        "server at its limit of " + std::to_string(service_->ingests_budget.cap()) +
                            " concurrent ingests: retry later"));
      return;
    }
    StartRead(&req_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      // The client's stream ended (half-close, cancel, disconnect or deadline: all the same here).
      // Only a commit writes; what is open is dropped.
      const size_t open = puts_.size() + edges_.size() + (blobs_.bytes() > 0 ? 1 : 0);
      if (open == 0 && (store_ || create_)) {
        Done(grpc::Status::OK);
      } else if (!store_ && !create_) {
        Done(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "empty ingest stream"));
      } else {
        Done(grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                          "the stream ended with " + std::to_string(puts_.size()) + " sphere(s) and " +
                              std::to_string(edges_.size()) +
                              " edge(s) not committed: nothing of them was written (end each batch with commit)"));
      }
      return;
    }
    Status st = Guard([&] { return Take(&req_); });
    if (!st.ok()) {
      Done(proto::ToGrpc(st));
      return;
    }
    if (req_.item_case() == Req::kCommit) {
      Commit();
      return;
    }
    StartRead(&req_);
  }

  void OnDone() override { delete this; }

 private:
  Status CountBytes(int64_t n) {
    // Every ingest's uncommitted bytes together stay under max_ingest_buffered_bytes.
    auto more = service_->ingest_bytes_budget.TryTake(n);
    if (!more) {
      service_->refused_over_cap.fetch_add(1, std::memory_order_relaxed);
      return absl::ResourceExhaustedError("the server holds " + std::to_string(service_->ingest_bytes_budget.used()) +
                                          " uncommitted ingest bytes, its limit is " +
                                          std::to_string(service_->ingest_bytes_budget.cap()) +
                                          ": nothing of this batch was written; retry later or commit smaller batches");
    }
    buffered_.Merge(std::move(*more));
    pending_bytes_ += n;
    if (pending_bytes_ > service_->limits().max_ingest_batch_bytes) {
      return absl::ResourceExhaustedError("ingest batch over the server limit of " +
                                          std::to_string(service_->limits().max_ingest_batch_bytes) +
                                          " bytes (headers, edges and blobs): nothing of it was written; commit "
                                          "smaller batches");
    }
    return absl::OkStatus();
  }

  Status Take(Req* req) {
    const Req& r = *req;
    if (!store_ && !create_) {
      if (r.map().empty()) return absl::InvalidArgumentError("the first IngestSpheres message must name the map");
      map_ = r.map();
      if (!std::isfinite(r.tile_size()) || r.tile_size() < 0) return absl::InvalidArgumentError("bad tile_size");
      tile_size_ = r.tile_size();
      replace_ = r.replace();
      SM_ASSIGN_OR_RETURN(const Identity who, service_->Admit(ctx_, "IngestSpheres", map_));
      SM_ASSIGN_OR_RETURN(lease_, service_->registry().BeginWrite(map_));
      auto store = service_->registry().Get(map_);
      if (store.ok()) {
        store_ = *store;
      } else if (absl::IsNotFound(store.status()) && r.create_if_missing()) {
        // Creating a map is admin's.
        SM_RETURN_IF_ERROR(Authorizer::Authorize(who, kScopeAdmin, map_));
        create_ = true;  // the file is made by the first commit
      } else {
        return store.status();
      }
    }
    switch (r.item_case()) {
      case Req::kHeader: {
        SM_RETURN_IF_ERROR(AttachBlobs());
        SM_RETURN_IF_ERROR(CountBytes(static_cast<int64_t>(r.header().ByteSizeLong())));
        SM_ASSIGN_OR_RETURN(SphereHeader h, proto::FromProto(r.header()));
        h.blobs.clear();
        puts_.push_back({std::move(h), {}});
        return absl::OkStatus();
      }
      case Req::kChunk: {
        if (puts_.empty()) return absl::InvalidArgumentError("a blob chunk before any sphere header");
        SM_RETURN_IF_ERROR(CountBytes(static_cast<int64_t>(r.chunk().ByteSizeLong())));
        return blobs_.Add(req->mutable_chunk());
      }
      case Req::kEdge: {
        SM_RETURN_IF_ERROR(AttachBlobs());
        SM_RETURN_IF_ERROR(CountBytes(static_cast<int64_t>(r.edge().ByteSizeLong())));
        SM_ASSIGN_OR_RETURN(Edge e, proto::FromProto(r.edge()));
        edges_.push_back(e);
        return absl::OkStatus();
      }
      case Req::kCommit:
        return AttachBlobs();
      case Req::ITEM_NOT_SET:
        return absl::OkStatus();  // the opening message may carry only the map
    }
    return absl::OkStatus();
  }

  // Attaches the blobs received since to the sphere begun last; a blob cut short is an error.
  Status AttachBlobs() {
    SM_ASSIGN_OR_RETURN(std::vector<mapstore::EncodedBlob> blobs, blobs_.Take());
    if (blobs.empty()) return absl::OkStatus();
    auto& to = puts_.back().blobs;
    for (auto& b : blobs) to.push_back(std::move(b));
    return absl::OkStatus();
  }

  void Commit() {
    if (puts_.empty() && edges_.empty()) {
      StartRead(&req_);
      return;
    }
    const bool queued = service_->pool().TrySubmit(Lane::kBulk, [this] {
      Status st = Guard([this]() -> Status {
        if (!store_) {
          SM_ASSIGN_OR_RETURN(store_, service_->registry().GetOrCreate(map_, tile_size_));
        }
        mapstore::WriteBatch batch;
        batch.set_refuse_replace(!replace_);
        for (auto& put : puts_) batch.PutSphere(std::move(put.header), std::move(put.blobs));
        for (const Edge& e : edges_) batch.PutEdge(e);
        puts_.clear();
        edges_.clear();
        pending_bytes_ = 0;
        SM_ASSIGN_OR_RETURN(mapstore::WriteResult written, store_->Write(batch));
        buffered_.Release();  // written: the batch leaves this stream's memory (on an error, Done)
        resp_->set_revision(written.revision);
        for (SphereId id : written.sphere_ids) resp_->add_sphere_ids(id);
        for (EdgeId id : written.edge_ids) resp_->add_edge_ids(id);
        resp_->set_batches(resp_->batches() + 1);
        resp_->set_unchanged_spheres(resp_->unchanged_spheres() + written.unchanged_spheres);
        resp_->set_unchanged_edges(resp_->unchanged_edges() + written.unchanged_edges);
        return absl::OkStatus();
      });
      if (!st.ok()) {
        Done(proto::ToGrpc(st));
        return;
      }
      StartRead(&req_);
    });
    if (!queued) Done(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "server busy: worker queue full"));
  }

  void Done(const grpc::Status& st) {
    if (finished_) return;
    finished_ = true;
    lease_.Release();
    slot_.Release();
    buffered_.Release();
    service_->Log("IngestSpheres", map_, ctx_, st, start_, 0);
    Finish(st);
  }

  MapServiceImpl* service_;
  grpc::CallbackServerContext* ctx_;
  v1::IngestSpheresResponse* resp_;
  const std::chrono::steady_clock::time_point start_;
  Req req_;
  std::string map_;
  std::shared_ptr<mapstore::MapStore> store_;
  MapRegistry::WriteLease lease_;
  bool create_ = false;  // the map does not exist yet: the first commit creates it
  double tile_size_ = 0;
  bool replace_ = false;
  std::vector<mapstore::WriteBatch::Put> puts_;
  std::vector<Edge> edges_;
  proto::BlobAssembler blobs_;  // of the sphere begun last
  int64_t pending_bytes_ = 0;
  bool finished_ = false;
  Budget::Lease slot_;
  Budget::Lease buffered_;  // this stream's share of ingest_bytes_budget
};

}  // namespace

grpc::ServerReadReactor<v1::IngestSpheresRequest>* MapServiceImpl::IngestSpheres(grpc::CallbackServerContext* ctx,
                                                                                v1::IngestSpheresResponse* resp) {
  return new IngestReactor(this, ctx, resp);
}

}  // namespace spheremap::server
