// IngestSpheres: a client stream of sphere headers, blob chunks and edges; each `commit` (and the
// end of the stream) writes the batch so far in one transaction. A batch over the size limit is
// refused with RESOURCE_EXHAUSTED and nothing of it is written; a malformed item fails the call
// with INVALID_ARGUMENT, also without writing the open batch.

#include <cmath>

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
    StartRead(&req_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      // End of the client's stream: commit what is open, then answer.
      Commit(/*then_read=*/false);
      return;
    }
    Status st = Take(&req_);
    if (!st.ok()) {
      Done(proto::ToGrpc(st));
      return;
    }
    if (req_.item_case() == Req::kCommit) {
      Commit(/*then_read=*/true);
      return;
    }
    StartRead(&req_);
  }

  void OnDone() override { delete this; }

 private:
  Status Take(Req* req) {
    const Req& r = *req;
    if (!store_) {
      if (r.map().empty()) return absl::InvalidArgumentError("the first IngestSpheres message must name the map");
      map_ = r.map();
      if (!std::isfinite(r.tile_size()) || r.tile_size() < 0) return absl::InvalidArgumentError("bad tile_size");
      auto store = r.create_if_missing() ? service_->registry().GetOrCreate(r.map(), r.tile_size())
                                         : service_->registry().Get(r.map());
      if (!store.ok()) return store.status();
      store_ = *store;
    }
    switch (r.item_case()) {
      case Req::kHeader: {
        SM_RETURN_IF_ERROR(AttachBlobs());
        SM_ASSIGN_OR_RETURN(SphereHeader h, proto::FromProto(r.header()));
        h.blobs.clear();
        puts_.push_back({std::move(h), {}});
        return absl::OkStatus();
      }
      case Req::kChunk: {
        if (puts_.empty()) return absl::InvalidArgumentError("a blob chunk before any sphere header");
        pending_bytes_ += static_cast<int64_t>(r.chunk().data().size());
        if (pending_bytes_ > service_->limits().max_ingest_batch_bytes) {
          return absl::ResourceExhaustedError("ingest batch over the server limit of " +
                                              std::to_string(service_->limits().max_ingest_batch_bytes) +
                                              " bytes: nothing of it was written; commit smaller batches");
        }
        return blobs_.Add(req->mutable_chunk());
      }
      case Req::kEdge: {
        SM_RETURN_IF_ERROR(AttachBlobs());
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

  void Commit(bool then_read) {
    Status st = AttachBlobs();
    if (!st.ok()) {
      Done(proto::ToGrpc(st));
      return;
    }
    if (!store_ || (puts_.empty() && edges_.empty())) {
      if (then_read) {
        StartRead(&req_);
      } else {
        Done(store_ ? grpc::Status::OK : grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "empty ingest stream"));
      }
      return;
    }
    const bool queued = service_->pool().TrySubmit([this, then_read] {
      mapstore::WriteBatch batch;
      for (auto& put : puts_) batch.PutSphere(std::move(put.header), std::move(put.blobs));
      for (const Edge& e : edges_) batch.PutEdge(e);
      puts_.clear();
      edges_.clear();
      pending_bytes_ = 0;
      auto written = store_->Write(batch);
      if (!written.ok()) {
        Done(proto::ToGrpc(written.status()));
        return;
      }
      resp_->set_revision(written->revision);
      for (SphereId id : written->sphere_ids) resp_->add_sphere_ids(id);
      for (EdgeId id : written->edge_ids) resp_->add_edge_ids(id);
      resp_->set_batches(resp_->batches() + 1);
      if (then_read) {
        StartRead(&req_);
      } else {
        Done(grpc::Status::OK);
      }
    });
    if (!queued) Done(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "server busy: worker queue full"));
  }

  void Done(const grpc::Status& st) {
    if (finished_) return;
    finished_ = true;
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
  std::vector<mapstore::WriteBatch::Put> puts_;
  std::vector<Edge> edges_;
  proto::BlobAssembler blobs_;  // of the sphere begun last
  int64_t pending_bytes_ = 0;
  bool finished_ = false;
};

}  // namespace

grpc::ServerReadReactor<v1::IngestSpheresRequest>* MapServiceImpl::IngestSpheres(grpc::CallbackServerContext* ctx,
                                                                                v1::IngestSpheresResponse* resp) {
  return new IngestReactor(this, ctx, resp);
}

}  // namespace spheremap::server
