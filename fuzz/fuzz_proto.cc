// Any bytes as a request on the wire: parsed as each request message the server reads, then through
// the conversions to mapstore types every handler starts with (proto/convert.h) and, for ingest
// chunks, the blob assembler (proto/blob_chunks.h).
#include <cstddef>
#include <cstdint>

#include "proto/blob_chunks.h"
#include "proto/convert.h"

namespace {

namespace v1 = ::spheremap::v1;
using namespace spheremap;

void Convert(const v1::Pose& p) { (void)proto::FromProto(p); }

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const int n = static_cast<int>(size);
  {
    v1::IngestSpheresRequest r;
    if (r.ParseFromArray(data, n)) {
      if (r.has_header()) (void)proto::FromProto(r.header());
      if (r.has_edge()) (void)proto::FromProto(r.edge());
      if (r.has_chunk()) {
        proto::BlobAssembler blobs;
        if (blobs.Add(r.mutable_chunk()).ok()) (void)blobs.Take();
      }
    }
  }
  {
    v1::StreamSpheresRequest r;
    if (r.ParseFromArray(data, n)) {
      Convert(r.pose());
      (void)proto::FromProto(r.velocity());
      for (int c : r.channels()) (void)proto::FromProto(static_cast<v1::Channel>(c));
    }
  }
  {
    v1::QueryNearestRequest r;
    if (r.ParseFromArray(data, n)) {
      (void)proto::FromProto(r.position());
      Convert(r.pose());
    }
  }
  {
    v1::RenderViewRequest r;
    if (r.ParseFromArray(data, n)) {
      Convert(r.pose());
      (void)proto::FromProto(r.camera());
    }
  }
  {
    v1::GetGraphRequest r;
    if (r.ParseFromArray(data, n)) (void)proto::FromProto(r.box());
  }
  {
    v1::GetTileRequest r;
    if (r.ParseFromArray(data, n)) (void)proto::FromProto(r.key());
  }
  {
    v1::RankPlacesResponse r;  // what a client reads back
    if (r.ParseFromArray(data, n)) {
      for (const auto& c : r.candidates()) (void)proto::FromProto(c);
    }
  }
  {
    v1::GetSphereResponse r;  // a client reassembling a server's chunks
    if (r.ParseFromArray(data, n)) {
      if (r.has_header()) (void)proto::FromProto(r.header());
      proto::BlobAssembler blobs;
      for (auto& c : *r.mutable_chunks()) {
        if (!blobs.Add(&c).ok()) break;
      }
      (void)blobs.Take();
    }
  }
  return 0;
}
