#include "localizer/places/place_recognizer.h"

#include "localizer/places/view_signature.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>

namespace spheremap::localizer::places {
namespace {

bool NearPrior(const Eigen::Vector3f& p, const PlaceQueryOptions& o) {
  return !o.prior || (p.cast<double>() - *o.prior).head<2>().norm() <= o.prior_radius;
}

bool GroupNearPrior(const PlaceIndex& idx, const PlaceQueryOptions& o) {
  if (!o.prior) return true;
  for (const auto& p : idx.positions) {
    if (NearPrior(p, o)) return true;
  }
  return false;
}

using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// The candidate of sphere `s` from its best score per yaw (yaws evenly spaced from `yaw0`) and
// the viewpoint that gave it: the best, its yaw refined by a parabola through its neighbours'
// scores.
PlaceCandidate CandidateOfYaws(const PlaceIndex& x, size_t s, const std::vector<float>& by_yaw,
                               const std::vector<Eigen::Vector3f>& viewpoint_of_yaw, float yaw0, const std::string& group) {
  const size_t ny = by_yaw.size();
  const size_t best = std::max_element(by_yaw.begin(), by_yaw.end()) - by_yaw.begin();
  float yaw = yaw0 + static_cast<float>(2 * M_PI * best / ny);
  if (ny >= 3) {
    const float a = by_yaw[(best + ny - 1) % ny], b = by_yaw[best], c = by_yaw[(best + 1) % ny];
    const float den = a - 2 * b + c;
    if (den < 0) yaw += 0.5f * (a - c) / den * static_cast<float>(2 * M_PI / ny);
  }
  PlaceCandidate pc;
  pc.sphere = x.spheres[s];
  pc.score = by_yaw[best];
  pc.yaw = static_cast<float>(std::remainder(yaw, 2 * M_PI));
  pc.viewpoint = viewpoint_of_yaw[best];
  pc.position = x.positions[s];
  pc.group = group;
  return pc;
}

// A candidate per sphere near the prior: score(sphere, viewpoint, yaw) maximised over the
// viewpoints per yaw, then CandidateOfYaws; `offset(v)` is where viewpoint v is.
template <typename Score, typename Offset>
void RankByYaw(const PlaceIndex& x, const PlaceQueryOptions& o, size_t viewpoints, size_t yaws, float yaw0,
               const std::string& group, bool by_signature, std::vector<PlaceCandidate>* out, const Score& score,
               const Offset& offset) {
  std::vector<float> by_yaw(yaws);
  std::vector<Eigen::Vector3f> viewpoint_of_yaw(yaws);
  for (size_t s = 0; s < x.spheres.size(); ++s) {
    if (!NearPrior(x.positions[s], o)) continue;
    std::fill(by_yaw.begin(), by_yaw.end(), -2.0f);
    for (size_t v = 0; v < viewpoints; ++v) {
      for (size_t y = 0; y < yaws; ++y) {
        const float sc = score(s, v, y);
        if (sc > by_yaw[y]) {
          by_yaw[y] = sc;
          viewpoint_of_yaw[y] = offset(v);
        }
      }
    }
    out->push_back(CandidateOfYaws(x, s, by_yaw, viewpoint_of_yaw, yaw0, group));
    out->back().by_signature = by_signature;
  }
}

}  // namespace

PlaceRecognizer::PlaceRecognizer() = default;
PlaceRecognizer::~PlaceRecognizer() = default;
PlaceRecognizer::PlaceRecognizer(PlaceRecognizer&&) noexcept = default;
PlaceRecognizer& PlaceRecognizer::operator=(PlaceRecognizer&&) noexcept = default;

Result<PlaceRecognizer> PlaceRecognizer::Load(mapstore::MapStore& store) {
  SM_ASSIGN_OR_RETURN(std::vector<mapstore::ArtifactInfo> artifacts, store.ListArtifacts(kPlacesPrefix));
  PlaceRecognizer r;
  for (const mapstore::ArtifactInfo& a : artifacts) {
    const std::string suffix = "/index";
    if (a.name.size() <= suffix.size() || a.name.compare(a.name.size() - suffix.size(), suffix.size(), suffix) != 0) continue;
    SM_ASSIGN_OR_RETURN(std::string index_bytes, store.GetArtifact(a.name));
    Group g;
    SM_ASSIGN_OR_RETURN(g.index, DeserializeIndex(index_bytes));
    SM_ASSIGN_OR_RETURN(std::string model_bytes, store.GetArtifact(ModelArtifact(g.index.group)));
    SM_ASSIGN_OR_RETURN(g.model, PlaceModel::Deserialize(model_bytes));
    if (g.model.dim() != g.index.dim) {
      return absl::DataLossError(a.name + ": index and model disagree on the descriptor length");
    }
    g.name = g.index.group.Name();
    r.groups_.push_back(std::move(g));
  }
  if (r.groups_.empty()) return absl::NotFoundError("the map has no place models: run `spheremap train-places MAP.db`");
  return r;
}

size_t PlaceRecognizer::spheres() const {
  size_t n = 0;
  for (const auto& g : groups_) n += g.index.spheres.size();
  return n;
}

std::vector<std::string> PlaceRecognizer::group_names() const {
  std::vector<std::string> out;
  for (const auto& g : groups_) out.push_back(g.name);
  return out;
}

const PlaceRecognizer::Group* PlaceRecognizer::Find(const std::string& name) const {
  for (const auto& g : groups_) {
    if (g.name == name) return &g;
  }
  return nullptr;
}

void PlaceRecognizer::Rank(const Group& g, const float* q, const PlaceQueryOptions& o,
                           std::vector<PlaceCandidate>* out) const {
  const PlaceIndex& x = g.index;
  const size_t per = x.per_sphere(), ny = x.yaws.size(), nf = x.fovs_deg.size(), nv = x.viewpoints;
  const Eigen::Map<const RowMatrix> d(x.descriptors.data(), x.spheres.size() * per, x.dim);
  std::vector<float> qc(q, q + x.dim);
  CentreDescriptor(x.mean, qc.data());
  const Eigen::VectorXf sims = d * Eigen::Map<const Eigen::VectorXf>(qc.data(), x.dim);
  // Best yaw over every field of view and viewpoint.
  RankByYaw(x, o, nv, ny, x.yaws[0], g.name, false, out, [&](size_t s, size_t v, size_t y) {
    float best = -2.0f;
    for (size_t f = 0; f < nf; ++f) best = std::max(best, sims[s * per + (v * ny + y) * nf + f]);
    return best;
  }, [&x](size_t v) { return x.ViewpointOffset(v); });
}

void PlaceRecognizer::RankSignatures(const Group& g, const int8_t* q, float q_scale, const PlaceQueryOptions& o,
                                     std::vector<PlaceCandidate>* out) const {
  const PlaceIndex& x = g.index;
  const size_t ny = x.signature_yaws, per = x.signatures_per_sphere();
  RankByYaw(x, o, x.signature_viewpoints, ny, 0.0f, g.name, true, out, [&](size_t s, size_t v, size_t y) {
    const size_t i = s * per + v * ny + y;
    return SignatureDot(&x.signatures[i * kSignatureSize], x.signature_scales[i], q, q_scale);
  }, [&x](size_t v) { return x.SignatureOffset(v); });
}

Result<std::vector<PlaceCandidate>> PlaceRecognizer::Query(const ImageU8& image, const PlaceQueryOptions& o) const {
  // Appearance signatures when the camera allows and every group has them (their scores and the
  // embeddings' are not comparable, so one kind ranks the whole query).
  if (o.signatures && o.camera && o.camera->kind == CameraKind::kPinhole) {
    float fov = 0;
    bool all = true;
    for (const auto& g : groups_) {
      if (!GroupNearPrior(g.index, o)) continue;
      all = all && g.index.has_signatures() && (fov == 0 || g.index.signature_fov_deg == fov);
      fov = g.index.signature_fov_deg;
    }
    if (all && fov > 0 && SeesSignatureView(*o.camera, fov)) {
      SM_ASSIGN_OR_RETURN(ImageU8 sview, SignatureQueryView(image, *o.camera, fov));
      int8_t sig[kSignatureSize];
      float scale = 0;
      ComputeSignature(sview, sig, &scale);
      std::vector<PlaceCandidate> all_c;
      for (const auto& g : groups_) {
        if (GroupNearPrior(g.index, o)) RankSignatures(g, sig, scale, o, &all_c);
      }
      KeepBest(&all_c, o.k);
      return all_c;
    }
  }
  SM_ASSIGN_OR_RETURN(ImageU8 view, QueryView(image));
  std::vector<PlaceCandidate> all;
  for (const auto& g : groups_) {
    if (!GroupNearPrior(g.index, o)) continue;
    SM_ASSIGN_OR_RETURN(std::vector<float> q, g.model.Embed({&view}));
    Rank(g, q.data(), o, &all);
  }
  KeepBest(&all, o.k);
  return all;
}

Result<std::vector<PlaceCandidate>> PlaceRecognizer::QueryPanorama(const ImageU8& equirect,
                                                                   const PlaceQueryOptions& o) const {
  SM_ASSIGN_OR_RETURN(ImageU8 source, ViewSource(equirect, 512));
  std::vector<PlaceCandidate> all;
  for (const auto& g : groups_) {
    const PlaceIndex& x = g.index;
    if (!GroupNearPrior(x, o)) continue;
    const size_t ny = x.yaws.size(), nf = x.fovs_deg.size(), per = x.per_viewpoint();
    const std::vector<ImageU8> views = IndexViews(x, source);
    std::vector<const ImageU8*> ptrs;
    for (const ImageU8& v : views) ptrs.push_back(&v);
    SM_ASSIGN_OR_RETURN(std::vector<float> q, g.model.Embed(ptrs));
    for (size_t i = 0; i < per; ++i) CentreDescriptor(x.mean, &q[i * x.dim]);
    const Eigen::Map<const RowMatrix> Q(q.data(), per, x.dim);
    RowMatrix S(per, per);  // query view i vs sphere view j
    for (size_t s = 0; s < x.spheres.size(); ++s) {
      if (!NearPrior(x.positions[s], o)) continue;
      const Eigen::Map<const RowMatrix> D(x.descriptor(s, 0, 0, 0), per, x.dim);  // the centre
      S.noalias() = Q * D.transpose();
      // Query view (y, f) against sphere view ((y + shift) % ny, f): the query turned by `shift`.
      float best = -2;
      size_t best_shift = 0;
      for (size_t shift = 0; shift < ny; ++shift) {
        float sum = 0;
        for (size_t y = 0; y < ny; ++y) {
          for (size_t f = 0; f < nf; ++f) sum += S(y * nf + f, ((y + shift) % ny) * nf + f);
        }
        sum /= static_cast<float>(per);
        if (sum > best) {
          best = sum;
          best_shift = shift;
        }
      }
      PlaceCandidate pc;
      pc.sphere = x.spheres[s];
      pc.score = best;
      pc.yaw = static_cast<float>(std::remainder(x.yaws[best_shift], 2 * M_PI));
      pc.position = x.positions[s];
      pc.group = g.name;
      all.push_back(std::move(pc));
    }
  }
  KeepBest(&all, o.k);
  return all;
}

Result<std::vector<float>> PlaceRecognizer::Describe(const std::string& group, const ImageU8& image) const {
  const Group* g = Find(group);
  if (!g) return absl::NotFoundError("no place group '" + group + "' in the map");
  SM_ASSIGN_OR_RETURN(ImageU8 view, QueryView(image));
  return g->model.Embed({&view});
}

Result<std::vector<PlaceCandidate>> PlaceRecognizer::QueryDescriptor(const std::string& group,
                                                                     const std::vector<float>& descriptor,
                                                                     const PlaceQueryOptions& o) const {
  const Group* g = Find(group);
  if (!g) return absl::NotFoundError("no place group '" + group + "' in the map");
  if (static_cast<int>(descriptor.size()) != g->index.dim) {
    return absl::InvalidArgumentError("descriptor has " + std::to_string(descriptor.size()) + " values, group " + group +
                                      " uses " + std::to_string(g->index.dim));
  }
  for (float v : descriptor) {
    if (!std::isfinite(v)) return absl::InvalidArgumentError("descriptor holds a non-finite value");
  }
  std::vector<PlaceCandidate> all;
  Rank(*g, descriptor.data(), o, &all);
  KeepBest(&all, o.k);
  return all;
}

}  // namespace spheremap::localizer::places
