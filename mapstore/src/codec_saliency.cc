// Saliency order and salient-only level of detail: chunk-sorted pixel indices, delta coded,
// byte planes, zstd (see codec.h for the chunk contract).

#include <algorithm>
#include <cmath>
#include <numeric>

#include "bytes.h"
#include "mapstore/codec.h"
#include "zstd_util.h"

namespace spheremap::mapstore {
namespace {

// Deltas of a chunk-sorted index list (each chunk starts from 0).
std::vector<uint32_t> ChunkDeltas(const std::vector<uint32_t>& sorted, uint32_t* max_delta) {
  std::vector<uint32_t> d(sorted.size());
  *max_delta = 0;
  for (size_t i = 0; i < sorted.size(); ++i) {
    d[i] = (i % kSaliencyChunk == 0) ? sorted[i] : sorted[i] - sorted[i - 1];
    *max_delta = std::max(*max_delta, d[i]);
  }
  return d;
}

// Undoes ChunkDeltas in place, checking each chunk is strictly increasing and below `limit`.
Status UndoChunkDeltas(std::vector<uint32_t>* v, uint64_t limit) {
  for (size_t i = 0; i < v->size(); ++i) {
    if (i % kSaliencyChunk != 0) {
      if ((*v)[i] == 0) return absl::DataLossError("saliency: repeated pixel index");
      (*v)[i] += (*v)[i - 1];
    }
    if ((*v)[i] >= limit) return absl::DataLossError("saliency: pixel index out of range");
  }
  return absl::OkStatus();
}

// Permutation that sorts each chunk of `index` ascending.
std::vector<size_t> ChunkSortPermutation(const std::vector<uint32_t>& index) {
  std::vector<size_t> perm(index.size());
  std::iota(perm.begin(), perm.end(), 0);
  for (size_t s = 0; s < index.size(); s += kSaliencyChunk) {
    const size_t e = std::min(index.size(), s + kSaliencyChunk);
    std::sort(perm.begin() + s, perm.begin() + e, [&](size_t a, size_t b) { return index[a] < index[b]; });
  }
  return perm;
}

Status CheckUnique(const std::vector<uint32_t>& order, uint64_t limit) {
  std::vector<uint8_t> seen(limit, 0);
  for (uint32_t i : order) {
    if (i >= limit) return absl::InvalidArgumentError("saliency: pixel index out of the image");
    if (seen[i]++) return absl::InvalidArgumentError("saliency: pixel index listed twice");
  }
  return absl::OkStatus();
}

}  // namespace

std::vector<uint32_t> CanonicalSaliencyOrder(std::vector<uint32_t> order) {
  for (size_t s = 0; s < order.size(); s += kSaliencyChunk) {
    std::sort(order.begin() + s, order.begin() + std::min(order.size(), s + kSaliencyChunk));
  }
  return order;
}

Result<std::string> EncodeSaliency(const std::vector<uint32_t>& order, int width, int height, int zstd_level) {
  if (width <= 0 || height <= 0) return absl::InvalidArgumentError("EncodeSaliency: bad size");
  const uint64_t limit = uint64_t(width) * height;
  SM_RETURN_IF_ERROR(CheckUnique(order, limit));
  uint32_t max_delta = 0;
  const std::vector<uint32_t> deltas = ChunkDeltas(CanonicalSaliencyOrder(order), &max_delta);
  const int bytes_per = BytesFor(max_delta);
  std::string packed;
  SM_RETURN_IF_ERROR(CompressU32(deltas, bytes_per, zstd_level, &packed));
  std::string payload;
  PutU32(&payload, static_cast<uint32_t>(order.size()));
  PutU8(&payload, static_cast<uint8_t>(bytes_per));
  payload += packed;
  BlobHeader h;
  h.codec = Codec::kSaliencyChunked;
  h.channel = Channel::kSaliency;
  h.elements = 0;
  h.width = width;
  h.height = height;
  h.raw_size = order.size() * sizeof(uint32_t);
  h.param = kSaliencyChunk;
  return AssembleBlob(h, payload);
}

Result<std::vector<uint32_t>> DecodeSaliency(std::string_view blob, size_t max_count) {
  BlobHeader h;
  std::string_view payload;
  SM_RETURN_IF_ERROR(ParseBlob(blob, &h, &payload));
  if (h.channel != Channel::kSaliency || h.codec != Codec::kSaliencyChunked) {
    return absl::InvalidArgumentError("DecodeSaliency: not a saliency blob");
  }
  ByteReader r(payload);
  const uint32_t n = r.U32();
  const int bytes_per = r.U8();
  if (!r.ok() || bytes_per < 1 || bytes_per > 4 || h.raw_size != uint64_t(n) * 4 || h.param != kSaliencyChunk ||
      uint64_t(n) > uint64_t(h.width) * h.height) {
    return absl::DataLossError("DecodeSaliency: inconsistent header");
  }
  std::vector<uint32_t> v;
  SM_RETURN_IF_ERROR(DecompressU32(payload.substr(5), n, bytes_per, &v));
  SM_RETURN_IF_ERROR(UndoChunkDeltas(&v, uint64_t(h.width) * h.height));
  if (max_count > 0 && max_count < v.size()) v.resize(max_count);
  return v;
}

Result<std::string> TruncateSaliency(std::string_view blob, size_t max_count) {
  BlobHeader h;
  std::string_view payload;
  SM_RETURN_IF_ERROR(ParseBlob(blob, &h, &payload));
  if (h.channel != Channel::kSaliency || h.codec != Codec::kSaliencyChunked) {
    return absl::InvalidArgumentError("TruncateSaliency: not a saliency blob");
  }
  const size_t keep = (max_count + kSaliencyChunk - 1) / kSaliencyChunk * kSaliencyChunk;
  if (max_count == 0 || keep * sizeof(uint32_t) >= h.raw_size) return std::string(blob);
  SM_ASSIGN_OR_RETURN(std::vector<uint32_t> order, DecodeSaliency(blob, keep));
  return EncodeSaliency(order, static_cast<int>(h.width), static_cast<int>(h.height));
}

SalientPoints CanonicalSalientPoints(const SalientPoints& p) {
  SalientPoints out = p;
  const std::vector<size_t> perm = ChunkSortPermutation(p.index);
  for (size_t i = 0; i < perm.size(); ++i) {
    out.index[i] = p.index[perm[i]];
    out.intensity[i] = p.intensity[perm[i]];
    out.depth[i] = p.depth[perm[i]];
    if (p.has_gradients()) {
      out.grad2_u[i] = p.grad2_u[perm[i]];
      out.grad2_v[i] = p.grad2_v[perm[i]];
    }
  }
  return out;
}

Result<std::string> EncodeSalientPoints(const SalientPoints& p, double inverse_step, int zstd_level) {
  const size_t n = p.index.size();
  if (p.intensity.size() != n || p.depth.size() != n || p.width <= 0 || p.height <= 0 || p.level < 0 || p.level > 15) {
    return absl::InvalidArgumentError("EncodeSalientPoints: inconsistent point arrays or size");
  }
  const bool grad = !p.grad2_u.empty() || !p.grad2_v.empty();
  if (grad && (p.grad2_u.size() != n || p.grad2_v.size() != n)) {
    return absl::InvalidArgumentError("EncodeSalientPoints: one gradient per point, or none");
  }
  for (const std::vector<int16_t>* g : {&p.grad2_u, &p.grad2_v}) {
    for (int16_t v : *g) {
      if (v < -510 || v > 510) return absl::InvalidArgumentError("EncodeSalientPoints: a doubled gradient outside +-510");
    }
  }
  if (!(inverse_step > 0)) return absl::InvalidArgumentError("EncodeSalientPoints: inverse_step must be > 0");
  SM_RETURN_IF_ERROR(CheckUnique(p.index, uint64_t(p.width) * p.height));
  const SalientPoints c = CanonicalSalientPoints(p);
  uint32_t max_delta = 0;
  const std::vector<uint32_t> deltas = ChunkDeltas(c.index, &max_delta);
  std::vector<uint32_t> inv(n);
  uint32_t max_inv = 0;
  for (size_t i = 0; i < n; ++i) {
    const float d = c.depth[i];
    inv[i] = (d > 0 && std::isfinite(d)) ? std::max<uint32_t>(1, uint32_t(std::lround(1.0 / (d * inverse_step)))) : 0;
    max_inv = std::max(max_inv, inv[i]);
  }
  const int bi = BytesFor(max_delta), bd = BytesFor(max_inv);
  std::string raw, tmp;
  SplitBytePlanes(deltas.data(), n, bi, &tmp);
  raw += tmp;
  raw.append(reinterpret_cast<const char*>(c.intensity.data()), n);
  SplitBytePlanes(inv.data(), n, bd, &tmp);
  raw += tmp;
  if (grad) {
    // Zigzag (small magnitudes -> small codes), then the low and high byte planes of each.
    std::vector<uint32_t> zz(n);
    for (const std::vector<int16_t>* g : {&c.grad2_u, &c.grad2_v}) {
      for (size_t i = 0; i < n; ++i) {
        const int32_t v = (*g)[i];
        zz[i] = uint32_t((v << 1) ^ (v >> 31));
      }
      SplitBytePlanes(zz.data(), n, 2, &tmp);
      raw += tmp;
    }
  }
  std::string packed;
  SM_RETURN_IF_ERROR(ZstdCompress(raw, zstd_level, &packed));
  std::string payload;
  PutU32(&payload, static_cast<uint32_t>(n));
  PutU32(&payload, static_cast<uint32_t>(p.level));
  PutU8(&payload, static_cast<uint8_t>(bi));
  PutU8(&payload, static_cast<uint8_t>(bd));
  payload += packed;
  BlobHeader h;
  h.codec = grad ? Codec::kSalientPointsGrad : Codec::kSalientPoints;
  h.channel = Channel::kSalientPoints;
  h.elements = 0;
  h.width = p.width;
  h.height = p.height;
  h.raw_size = n * (grad ? 4 + 1 + 4 + 4 : 4 + 1 + 4);
  h.param = inverse_step;
  return AssembleBlob(h, payload);
}

Result<SalientPoints> DecodeSalientPoints(std::string_view blob) {
  BlobHeader h;
  std::string_view payload;
  SM_RETURN_IF_ERROR(ParseBlob(blob, &h, &payload));
  if (h.channel == Channel::kSalientPoints && h.codec == Codec::kSalientPointsSectors) return DecodeSalientSectors(blob);
  if (h.channel != Channel::kSalientPoints ||
      (h.codec != Codec::kSalientPoints && h.codec != Codec::kSalientPointsGrad)) {
    return absl::InvalidArgumentError("DecodeSalientPoints: not a salient-points blob");
  }
  const bool grad = h.codec == Codec::kSalientPointsGrad;
  ByteReader r(payload);
  const uint32_t n = r.U32();
  const uint32_t level = r.U32();
  const int bi = r.U8(), bd = r.U8();
  if (!r.ok() || bi < 1 || bi > 4 || bd < 1 || bd > 4 || h.raw_size != uint64_t(n) * (grad ? 13 : 9) || !(h.param > 0) ||
      uint64_t(n) > uint64_t(h.width) * h.height || level > 15) {
    return absl::DataLossError("DecodeSalientPoints: inconsistent header");
  }
  std::string raw;
  SM_RETURN_IF_ERROR(ZstdDecompress(payload.substr(10), size_t(n) * (bi + 1 + bd + (grad ? 4 : 0)), &raw));
  SalientPoints p;
  p.level = static_cast<int>(level);
  p.width = h.width;
  p.height = h.height;
  p.index.resize(n);
  JoinBytePlanes(std::string_view(raw).substr(0, size_t(n) * bi), n, bi, p.index.data());
  SM_RETURN_IF_ERROR(UndoChunkDeltas(&p.index, uint64_t(h.width) * h.height));
  p.intensity.assign(raw.begin() + size_t(n) * bi, raw.begin() + size_t(n) * (bi + 1));
  std::vector<uint32_t> inv(n);
  JoinBytePlanes(std::string_view(raw).substr(size_t(n) * (bi + 1)), n, bd, inv.data());
  p.depth.resize(n);
  for (size_t i = 0; i < n; ++i) p.depth[i] = inv[i] == 0 ? 0.f : float(1.0 / (inv[i] * h.param));
  if (grad) {
    std::vector<uint32_t> zz(n);
    size_t at = size_t(n) * (bi + 1 + bd);
    for (std::vector<int16_t>* g : {&p.grad2_u, &p.grad2_v}) {
      JoinBytePlanes(std::string_view(raw).substr(at, size_t(n) * 2), n, 2, zz.data());
      at += size_t(n) * 2;
      g->resize(n);
      for (size_t i = 0; i < n; ++i) {
        const int32_t v = int32_t(zz[i] >> 1) ^ -int32_t(zz[i] & 1);
        if (v < -510 || v > 510) return absl::DataLossError("DecodeSalientPoints: a gradient outside +-510");
        (*g)[i] = static_cast<int16_t>(v);
      }
    }
  }
  return p;
}

}  // namespace spheremap::mapstore
