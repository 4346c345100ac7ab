#include "proto/blob_chunks.h"

#include <algorithm>
#include <string>

#include "proto/convert.h"

namespace spheremap::proto {

bool BlobSplitter::Next(v1::BlobChunk* out) {
  while (blobs_ && blob_ < blobs_->size()) {
    mapstore::EncodedBlob& b = (*blobs_)[blob_];
    if (offset_ >= b.bytes.size() && !(b.bytes.empty() && offset_ == 0)) {
      ++blob_;
      offset_ = 0;
      continue;
    }
    const size_t n = std::min(limit_ > 0 ? limit_ : chunk_bytes_, b.bytes.size() - offset_);
    out->set_sphere_id(sphere_);
    out->set_channel(ToProto(b.channel));
    out->set_level(b.level);
    out->set_offset(offset_);
    out->set_total_size(b.bytes.size());
    if (consume_ && offset_ == 0 && n == b.bytes.size() && n > 0) {
      out->set_data(std::move(b.bytes));  // one chunk: moved, not copied
      ++blob_;
      return true;
    }
    out->set_data(b.bytes.data() + offset_, n);
    offset_ += n;
    if (n == 0) {  // an empty blob still gets one message
      ++blob_;
      offset_ = 0;
    }
    return true;
  }
  return false;
}

bool BlobSplitter::Fill(google::protobuf::RepeatedPtrField<v1::BlobChunk>* out) {
  size_t used = 0;
  bool any = false;
  while (!done() && used < chunk_bytes_) {
    limit_ = chunk_bytes_ - used;
    v1::BlobChunk* c = out->Add();
    if (!Next(c)) {
      out->RemoveLast();
      break;
    }
    used += c->data().size() + 64;  // the piece's own fields count too
    any = true;
  }
  limit_ = 0;
  return any;
}

Status BlobAssembler::Add(v1::BlobChunk* chunk) {
  const v1::BlobChunk& c = *chunk;
  SM_ASSIGN_OR_RETURN(Channel ch, FromProto(c.channel()));
  if (open_ && (blobs_.back().channel != ch || blobs_.back().level != c.level())) {
    return absl::InvalidArgumentError("blob chunks interleaved: a blob ended before its total_size");
  }
  if (!open_) {
    if (c.offset() != 0) return absl::InvalidArgumentError("a blob's first chunk is not at offset 0");
    if (c.total_size() > max_blob_bytes_) {
      return absl::InvalidArgumentError("a blob of " + std::to_string(c.total_size()) + " bytes is over the limit of " +
                                        std::to_string(max_blob_bytes_));
    }
    if (c.data().size() > c.total_size()) return absl::InvalidArgumentError("a blob chunk past its total_size");
    if (c.data().size() == c.total_size()) {  // the whole blob: no copy
      blobs_.push_back({ch, c.level(), std::move(*chunk->mutable_data())});
      bytes_ += static_cast<int64_t>(blobs_.back().bytes.size());
      return absl::OkStatus();
    }
    blobs_.push_back({ch, c.level(), {}});
    blobs_.back().bytes.reserve(c.total_size());  // under the cap
    total_ = c.total_size();
    open_ = true;
  }
  mapstore::EncodedBlob& b = blobs_.back();
  if (c.offset() != b.bytes.size() || c.offset() + c.data().size() > total_) {
    return absl::InvalidArgumentError("blob chunks out of order or past their total_size");
  }
  b.bytes += c.data();
  bytes_ += static_cast<int64_t>(c.data().size());
  if (b.bytes.size() == total_) open_ = false;
  return absl::OkStatus();
}

Result<std::vector<mapstore::EncodedBlob>> BlobAssembler::Take() {
  if (open_) return absl::InvalidArgumentError("a blob ended before its total_size");
  bytes_ = 0;
  std::vector<mapstore::EncodedBlob> out = std::move(blobs_);
  blobs_.clear();
  return out;
}

}  // namespace spheremap::proto
