#include "localizer/places/place_index.h"

#include "localizer/places/place_views.h"
#include "localizer/places/view_signature.h"

#include <cmath>
#include <cstring>

namespace spheremap::localizer::places {
namespace {

constexpr char kMagic[4] = {'S', 'M', 'P', 'I'};
// 1: embeddings only; 2: appearance signatures after the tiles; 3: then where the viewpoints of
// both were synthesised.
constexpr uint32_t kVersion = 3;

class Writer {
 public:
  template <typename T>
  void Put(T v) {
    out.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  template <typename T>
  void PutArray(const T* p, size_t n) {
    out.append(reinterpret_cast<const char*>(p), n * sizeof(T));
  }
  std::string out;
};

class Reader {
 public:
  explicit Reader(std::string_view s) : s_(s) {}
  template <typename T>
  bool Get(T* v) {
    if (s_.size() - pos_ < sizeof(T)) return false;
    std::memcpy(v, s_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }
  template <typename T>
  bool GetArray(T* p, size_t n) {
    if (n > (s_.size() - pos_) / sizeof(T)) return false;
    std::memcpy(p, s_.data() + pos_, n * sizeof(T));
    pos_ += n * sizeof(T);
    return true;
  }
  size_t remaining() const { return s_.size() - pos_; }

 private:
  std::string_view s_;
  size_t pos_ = 0;
};

int FloorDiv(int a, int b) { return a >= 0 ? a / b : -((-a + b - 1) / b); }

}  // namespace

std::string GroupKey::Name() const { return "g" + std::to_string(gx) + "_" + std::to_string(gy); }

GroupKey GroupOfTile(TileKey tile, int group_tiles) {
  const int g = std::max(1, group_tiles);
  return {FloorDiv(tile.tx, g), FloorDiv(tile.ty, g)};
}

IndexViewRenderer::IndexViewRenderer(const PlaceIndex& index, int source_width, int source_height) {
  samplers_.reserve(index.per_viewpoint());
  for (float yaw : index.yaws) {
    for (float fov : index.fovs_deg) {
      ViewDirection d;
      d.yaw = yaw;
      d.hfov_deg = fov;
      samplers_.emplace_back(d, source_width, source_height);
    }
  }
}

std::vector<ImageU8> IndexViewRenderer::Render(const ImageU8& source) const {
  std::vector<ImageU8> views;
  views.reserve(samplers_.size());
  for (const ViewSampler& s : samplers_) views.push_back(s.Render(source));
  return views;
}

std::vector<ImageU8> IndexViews(const PlaceIndex& index, const ImageU8& source) {
  return IndexViewRenderer(index, source.width, source.height).Render(source);
}

void CentreDescriptor(const std::vector<float>& mean, float* v) {
  if (mean.empty()) return;
  double n = 0;
  for (size_t i = 0; i < mean.size(); ++i) {
    v[i] -= mean[i];
    n += double(v[i]) * v[i];
  }
  const float inv = n > 0 ? static_cast<float>(1.0 / std::sqrt(n)) : 0.0f;
  for (size_t i = 0; i < mean.size(); ++i) v[i] *= inv;
}

std::string SerializeIndex(const PlaceIndex& x) {
  Writer w;
  w.PutArray(kMagic, 4);
  w.Put<uint32_t>(kVersion);
  w.Put<int32_t>(x.group.gx);
  w.Put<int32_t>(x.group.gy);
  w.Put<int32_t>(x.group_tiles);
  w.Put<uint32_t>(static_cast<uint32_t>(x.dim));
  w.Put<uint32_t>(static_cast<uint32_t>(x.yaws.size()));
  w.PutArray(x.yaws.data(), x.yaws.size());
  w.Put<uint32_t>(static_cast<uint32_t>(x.fovs_deg.size()));
  w.PutArray(x.fovs_deg.data(), x.fovs_deg.size());
  w.Put<uint32_t>(static_cast<uint32_t>(x.viewpoints));
  w.Put<uint32_t>(static_cast<uint32_t>(x.spheres.size()));
  w.PutArray(x.spheres.data(), x.spheres.size());
  for (const auto& p : x.positions) w.PutArray(p.data(), 3);
  w.PutArray(x.descriptors.data(), x.descriptors.size());
  w.Put<uint32_t>(static_cast<uint32_t>(x.mean.size()));
  w.PutArray(x.mean.data(), x.mean.size());
  w.Put<uint32_t>(static_cast<uint32_t>(x.tiles.size()));
  for (const auto& t : x.tiles) {
    w.Put<int32_t>(t.tile.tx);
    w.Put<int32_t>(t.tile.ty);
    w.Put<uint64_t>(t.content_hash);
    w.Put<int64_t>(t.spheres);
  }
  w.Put<float>(x.has_signatures() ? x.signature_fov_deg : 0.0f);
  w.Put<uint32_t>(x.has_signatures() ? static_cast<uint32_t>(x.signature_yaws) : 0u);
  w.Put<uint32_t>(x.has_signatures() ? static_cast<uint32_t>(x.signature_viewpoints) : 0u);
  if (x.has_signatures()) {
    w.PutArray(x.signatures.data(), x.signatures.size());
    w.PutArray(x.signature_scales.data(), x.signature_scales.size());
  }
  auto put_offsets = [&w](const std::vector<Eigen::Vector3f>& offsets) {
    w.Put<uint32_t>(static_cast<uint32_t>(offsets.size()));
    for (const auto& p : offsets) w.PutArray(p.data(), 3);
  };
  put_offsets(x.viewpoint_offsets);
  put_offsets(x.has_signatures() ? x.signature_offsets : std::vector<Eigen::Vector3f>{});
  return std::move(w.out);
}

Result<PlaceIndex> DeserializeIndex(std::string_view bytes) {
  Reader r(bytes);
  char magic[4];
  if (!r.GetArray(magic, 4) || std::memcmp(magic, kMagic, 4) != 0) return absl::DataLossError("not a place index");
  uint32_t version = 0;
  if (!r.Get(&version)) return absl::DataLossError("place index truncated");
  if (version < 1 || version > kVersion) return absl::UnimplementedError("place index format " + std::to_string(version));
  PlaceIndex x;
  uint32_t dim = 0, ny = 0, nf = 0, ns = 0, nt = 0;
  auto bad = [] { return absl::DataLossError("place index truncated or damaged"); };
  if (!r.Get(&x.group.gx) || !r.Get(&x.group.gy) || !r.Get(&x.group_tiles) || !r.Get(&dim) || !r.Get(&ny)) return bad();
  if (dim < 1 || dim > 4096 || ny < 1 || ny > 360) return bad();
  x.dim = static_cast<int>(dim);
  x.yaws.resize(ny);
  if (!r.GetArray(x.yaws.data(), ny) || !r.Get(&nf) || nf < 1 || nf > 16) return bad();
  x.fovs_deg.resize(nf);
  uint32_t nv = 0;
  if (!r.GetArray(x.fovs_deg.data(), nf) || !r.Get(&nv) || nv < 1 || nv > 64 || !r.Get(&ns)) return bad();
  x.viewpoints = static_cast<int>(nv);
  const size_t floats = size_t(ns) * nv * ny * nf * dim;
  if (floats > r.remaining() / sizeof(float)) return bad();
  x.spheres.resize(ns);
  x.positions.resize(ns);
  if (!r.GetArray(x.spheres.data(), ns)) return bad();
  for (auto& p : x.positions) {
    if (!r.GetArray(p.data(), 3)) return bad();
  }
  x.descriptors.resize(floats);
  uint32_t nm = 0;
  if (!r.GetArray(x.descriptors.data(), floats) || !r.Get(&nm) || (nm != 0 && nm != dim)) return bad();
  x.mean.resize(nm);
  if (!r.GetArray(x.mean.data(), nm) || !r.Get(&nt)) return bad();
  if (nt > r.remaining() / 24) return bad();
  x.tiles.resize(nt);
  for (auto& t : x.tiles) {
    if (!r.Get(&t.tile.tx) || !r.Get(&t.tile.ty) || !r.Get(&t.content_hash) || !r.Get(&t.spheres)) return bad();
  }
  if (version >= 2) {
    uint32_t sy = 0, sv = 0;
    if (!r.Get(&x.signature_fov_deg) || !r.Get(&sy) || !r.Get(&sv)) return bad();
    if (sy > 360 || sv > 64 || (sy == 0) != (sv == 0)) return bad();
    if (sy > 0) {
      if (!(x.signature_fov_deg > 1 && x.signature_fov_deg < 170)) return bad();
      x.signature_yaws = static_cast<int>(sy);
      x.signature_viewpoints = static_cast<int>(sv);
      const size_t views = size_t(ns) * sy * sv;
      if (views > r.remaining() / (kSignatureSize + sizeof(float))) return bad();
      x.signatures.resize(views * kSignatureSize);
      x.signature_scales.resize(views);
      if (!r.GetArray(x.signatures.data(), x.signatures.size()) ||
          !r.GetArray(x.signature_scales.data(), views)) {
        return bad();
      }
      for (float v : x.signature_scales) {
        if (!std::isfinite(v) || v < 0) return absl::DataLossError("place index holds a damaged signature scale");
      }
    }
  }
  if (version >= 3) {
    // Either all of a set's offsets (viewpoints - 1) or none; finite, within 100 m.
    auto get_offsets = [&r](size_t viewpoints, std::vector<Eigen::Vector3f>* offsets) {
      uint32_t n = 0;
      if (!r.Get(&n) || (n != 0 && n + 1 != viewpoints)) return false;
      offsets->resize(n);
      for (auto& p : *offsets) {
        if (!r.GetArray(p.data(), 3) || !p.allFinite() || p.norm() > 100) return false;
      }
      return true;
    };
    if (!get_offsets(x.viewpoints, &x.viewpoint_offsets) ||
        !get_offsets(x.signature_viewpoints, &x.signature_offsets)) {
      return bad();
    }
  }
  if (r.remaining() != 0) return bad();
  for (float v : x.descriptors) {
    if (!std::isfinite(v)) return absl::DataLossError("place index holds a non-finite descriptor");
  }
  return x;
}

}  // namespace spheremap::localizer::places
