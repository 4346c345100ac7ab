#include "localizer/reference.h"

#include <algorithm>
#include <cstring>
#include <cmath>
#include <numeric>

#include "localizer/camera.h"
#include "localizer/run_io.h"
#include "localizer/se3.h"

namespace spheremap::localizer {

ImageU8 Downsample(const ImageU8& img, bool wrap) {
  const int w = img.width, h = img.height, c = img.channels;
  const int w2 = w / 2, h2 = h / 2;
  ImageU8 out(w2, h2, c);
  // Kernel [1 3 3 1] / 8 on each axis, taps at 2x-1 .. 2x+2: vertical pass into 16-bit sums of
  // whole rows (contiguous, vectorised), then horizontal. The sums are exact integers, so the
  // order of the passes does not change the result.
  const size_t stride = size_t(w) * c;
  auto col = [&](int x) { return wrap ? (x % w + w) % w : std::clamp(x, 0, w - 1); };
  std::vector<uint16_t> tmp(stride);
  for (int y = 0; y < h2; ++y) {
    const uint8_t* r0 = &img.data[size_t(std::max(2 * y - 1, 0)) * stride];
    const uint8_t* r1 = &img.data[size_t(2 * y) * stride];
    const uint8_t* r2 = &img.data[size_t(std::min(2 * y + 1, h - 1)) * stride];
    const uint8_t* r3 = &img.data[size_t(std::min(2 * y + 2, h - 1)) * stride];
    uint16_t* t = tmp.data();
    for (size_t i = 0; i < stride; ++i) t[i] = uint16_t(r0[i] + 3 * r1[i] + 3 * r2[i] + r3[i]);
    uint8_t* dst = &out.data[size_t(y) * w2 * c];
    auto put = [&](int x, int ch, int a, int b, int cc, int d) {
      dst[size_t(x) * c + ch] = uint8_t((t[size_t(a) * c + ch] + 3 * t[size_t(b) * c + ch] + 3 * t[size_t(cc) * c + ch] +
                                         t[size_t(d) * c + ch] + 32) / 64);
    };
    if (c == 1) {
      for (int x = 1; 2 * x + 2 < w; ++x) {
        dst[x] = uint8_t((t[2 * x - 1] + 3 * t[2 * x] + 3 * t[2 * x + 1] + t[2 * x + 2] + 32) / 64);
      }
    } else {
      for (int x = 1; 2 * x + 2 < w; ++x)
        for (int ch = 0; ch < c; ++ch) put(x, ch, 2 * x - 1, 2 * x, 2 * x + 1, 2 * x + 2);
    }
    for (int x = 0; x < w2; ++x) {
      if (x >= 1 && 2 * x + 2 < w) continue;  // interior, done above
      for (int ch = 0; ch < c; ++ch) put(x, ch, col(2 * x - 1), col(2 * x), col(2 * x + 1), col(2 * x + 2));
    }
  }
  return out;
}

ImageF DownsampleDepth(const ImageF& d) {
  const int w2 = d.width / 2, h2 = d.height / 2;
  ImageF out(w2, h2, 1);
  for (int y = 0; y < h2; ++y) {
    for (int x = 0; x < w2; ++x) {
      float v[4];
      int n = 0;
      for (int dy = 0; dy < 2; ++dy)
        for (int dx = 0; dx < 2; ++dx) {
          const float z = d.at(2 * x + dx, 2 * y + dy);
          if (z > 0) v[n++] = z;
        }
      if (n == 0) continue;
      std::sort(v, v + n);
      out.at(x, y) = v[(n - 1) / 2];
    }
  }
  return out;
}

std::vector<uint32_t> SaliencyOrder(const ImageU8& I, const ImageF& D, const CameraModel& cam, size_t max_count,
                                    double depth_edge_tolerance) {
  const int w = I.width, h = I.height;
  const float edge_tol = float(depth_edge_tolerance);
  const bool wrap = cam.kind == CameraKind::kEquirectangular;
  // |J_k| for each candidate pixel, k = 0..5 (structure of arrays).
  std::vector<uint32_t> idx;
  std::vector<float> jac[6];
  idx.reserve(I.pixels());
  for (auto& j : jac) j.reserve(I.pixels());
  // dI/dxi for the right-perturbed reference point P -> exp(xi) P, dP/dxi = [I | -hat(P)]:
  // J = [gP, P x gP] with gP = [gu gv] d(u, v)/dP.
  auto push = [&](int x, int y, float gpx, float gpy, float gpz, float X, float Y, float Z) {
    idx.push_back(uint32_t(y) * w + x);
    jac[0].push_back(std::abs(gpx));
    jac[1].push_back(std::abs(gpy));
    jac[2].push_back(std::abs(gpz));
    jac[3].push_back(std::abs(Y * gpz - Z * gpy));
    jac[4].push_back(std::abs(Z * gpx - X * gpz));
    jac[5].push_back(std::abs(X * gpy - Y * gpx));
  };
  const float fx = float(cam.fx), fy = float(cam.fy), cx = float(cam.cx), cy = float(cam.cy);
  for (int y = 1; y < h - 1; ++y) {
    const uint8_t* row = &I.data[size_t(y) * w];
    const uint8_t* up = row - w;
    const uint8_t* dn = row + w;
    const float* drow = &D.data[size_t(y) * w];
    for (int x = 0; x < w; ++x) {
      if (!wrap && (x == 0 || x == w - 1)) continue;
      const float z = drow[x];
      if (!(z > 0)) continue;
      const int xl = x == 0 ? w - 1 : x - 1, xr = x == w - 1 ? 0 : x + 1;
      if (edge_tol > 0) {
        // An occlusion boundary: the gradient mixes two surfaces and changes with the viewpoint.
        // A slanted plane has a near-zero second difference of depth; a depth step does not.
        const float zl = drow[xl], zr = drow[xr], zu = drow[x - w], zd = drow[x + w], tol = edge_tol * z;
        if (!(zl > 0 && zr > 0 && zu > 0 && zd > 0) || std::abs(zl + zr - 2 * z) > tol || std::abs(zu + zd - 2 * z) > tol) {
          continue;
        }
      }
      const float gu = 0.5f * float(int(row[xr]) - int(row[xl]));
      const float gv = 0.5f * float(int(dn[x]) - int(up[x]));
      if (gu == 0 && gv == 0) continue;
      if (!wrap) {
        // Pinhole: P = z ((x - cx) / fx, (y - cy) / fy, 1), du/dP = fx / z (1, 0, -X / z), ...
        const float X = (float(x) - cx) / fx * z, Y = (float(y) - cy) / fy * z, iz = 1.f / z;
        const float a = gu * fx * iz, b = gv * fy * iz;
        push(x, y, a, b, -(a * X + b * Y) * iz, X, Y, z);
        continue;
      }
      const Eigen::Vector3d P = cam.Unproject(x, y, z);
      if (std::hypot(P.x(), P.z()) < 1e-6) continue;
      const Eigen::RowVector3d gP = Eigen::RowVector2d(gu, gv) * ProjectionJacobian(cam, P);
      push(x, y, float(gP[0]), float(gP[1]), float(gP[2]), float(P.x()), float(P.y()), float(P.z()));
    }
  }
  const size_t n = idx.size(), want = std::min(max_count, n);
  if (want == 0) return {};
  // Per DoF, the candidates ranked by |J_k| (descending; ties by position) with a counting sort
  // on the top 16 bits of the float (sign, exponent and 7 mantissa bits: |J| >= 0, so the bits
  // order like the values), which ranks exactly but within buckets of under 1% of the value.
  // Linear in the candidates; only the first `want` of each list can ever be taken. (Measured on
  // 640x480 RGB-D frames: nth_element + sort of 64-bit keys took most of the frame's 58 ms.)
  constexpr size_t kBuckets = 1 << 16;
  std::vector<uint32_t> ranked[6];
  std::vector<uint32_t> start(kBuckets + 1);
  std::vector<uint16_t> bucket(n);
  for (int k = 0; k < 6; ++k) {
    const auto& jk = jac[k];
    std::fill(start.begin(), start.end(), 0);
    for (size_t c = 0; c < n; ++c) {
      uint32_t bits;
      std::memcpy(&bits, &jk[c], 4);
      bucket[c] = static_cast<uint16_t>(0xFFFFu - (bits >> 16));  // larger |J| first
      ++start[bucket[c] + 1];
    }
    for (size_t b = 1; b <= kBuckets; ++b) start[b] += start[b - 1];
    // Buckets past the one that completes `want` are never placed (most candidates).
    const uint16_t last = static_cast<uint16_t>(std::upper_bound(start.begin(), start.end(), uint32_t(want - 1)) - start.begin() - 1);
    ranked[k].resize(want);
    for (size_t c = 0; c < n; ++c) {
      if (bucket[c] > last) continue;
      const uint32_t pos = start[bucket[c]]++;
      if (pos < want) ranked[k][pos] = static_cast<uint32_t>(c);
    }
  }
  std::vector<uint8_t> taken(n, 0);
  std::vector<uint32_t> order;
  order.reserve(want);
  size_t pos[6] = {0, 0, 0, 0, 0, 0};
  while (order.size() < want) {
    bool progressed = false;
    for (int k = 0; k < 6 && order.size() < want; ++k) {
      while (pos[k] < ranked[k].size() && taken[ranked[k][pos[k]]]) ++pos[k];
      if (pos[k] == ranked[k].size()) continue;
      const uint32_t c = ranked[k][pos[k]++];
      taken[c] = 1;
      order.push_back(idx[c]);
      progressed = true;
    }
    if (!progressed) break;
  }
  return order;
}

Result<PreparedSphere> PrepareReference(const ImageU8& image, const ImageF& depth, const CameraModel& camera,
                                        const ReferenceOptions& o) {
  if (!camera.IsValid()) return absl::InvalidArgumentError("PrepareReference: invalid camera model");
  if (image.width != camera.width || image.height != camera.height || depth.width != camera.width ||
      depth.height != camera.height) {
    return absl::InvalidArgumentError("PrepareReference: image, depth and camera sizes differ (" +
                                      std::to_string(image.width) + "x" + std::to_string(image.height) + ", " +
                                      std::to_string(depth.width) + "x" + std::to_string(depth.height) + ", " +
                                      std::to_string(camera.width) + "x" + std::to_string(camera.height) + ")");
  }
  if (o.levels < 1 || o.levels > 8) return absl::InvalidArgumentError("PrepareReference: levels must be in 1..8");
  if (!(o.depth_edge_tolerance >= 0) || !std::isfinite(o.depth_edge_tolerance)) {
    return absl::InvalidArgumentError("PrepareReference: depth_edge_tolerance must be a finite value >= 0");
  }
  if ((camera.width >> (o.levels - 1)) < 8 || (camera.height >> (o.levels - 1)) < 4) {
    return absl::InvalidArgumentError("PrepareReference: too many levels for the image size");
  }
  PreparedSphere out;
  if (o.keep_rgb && image.channels == 3) out.rgb = image;
  const bool wrap = camera.kind == CameraKind::kEquirectangular;
  ReferenceLevel l0;
  l0.camera = camera;
  l0.intensity = ToGrey(image);
  l0.depth = depth;
  for (float& z : l0.depth.data) {
    if (!(z >= o.min_depth) || !std::isfinite(z)) z = 0.f;
  }
  out.levels.push_back(std::move(l0));
  for (int l = 1; l < o.levels; ++l) {
    const ReferenceLevel& prev = out.levels.back();
    ReferenceLevel next;
    next.camera = camera.AtLevel(l);
    next.intensity = Downsample(prev.intensity, wrap);
    next.depth = DownsampleDepth(prev.depth);
    out.levels.push_back(std::move(next));
  }
  for (size_t l = 0; l < out.levels.size(); ++l) {
    ReferenceLevel& lv = out.levels[l];
    lv.saliency = SaliencyOrder(lv.intensity, lv.depth, lv.camera, o.max_salient, l == 0 ? o.depth_edge_tolerance : 0.0);
  }
  const ReferenceLevel& l0r = out.levels[0];
  SalientPoints& sp = out.salient;
  sp.level = 0;
  sp.width = l0r.camera.width;
  sp.height = l0r.camera.height;
  const size_t n = std::min(o.salient_points, l0r.saliency.size());
  sp.index.assign(l0r.saliency.begin(), l0r.saliency.begin() + n);
  for (uint32_t i : sp.index) {
    sp.intensity.push_back(l0r.intensity.data[i]);
    sp.depth.push_back(l0r.depth.data[i]);
  }
  return out;
}

Result<PreparedSphere> ReadPreparedSphere(mapstore::MapStore& store, SphereId id) {
  SM_ASSIGN_OR_RETURN(SphereHeader h, store.GetSphereHeader(id));
  std::vector<mapstore::EncodedBlob> blobs;
  for (const BlobInfo& b : h.blobs) {
    if (b.channel == Channel::kSalientPoints) continue;
    SM_ASSIGN_OR_RETURN(std::string bytes, store.GetBlob(id, b.channel, b.level));
    blobs.push_back({b.channel, b.level, std::move(bytes)});
  }
  return DecodePreparedSphere(h, blobs);
}

Result<PreparedSphere> DecodePreparedSphere(const SphereHeader& h, const std::vector<mapstore::EncodedBlob>& blobs) {
  auto find = [&](Channel c, int level) -> const mapstore::EncodedBlob* {
    for (const auto& b : blobs) {
      if (b.channel == c && b.level == level) return &b;
    }
    return nullptr;
  };
  auto need = [&](Channel c, int level) -> Result<const mapstore::EncodedBlob*> {
    const mapstore::EncodedBlob* b = find(c, level);
    if (!b) {
      return absl::NotFoundError("sphere " + std::to_string(h.id) + ": no " + ChannelName(c) + " blob at level " +
                                 std::to_string(level));
    }
    return b;
  };
  PreparedSphere out;
  if (const auto* rgb = find(Channel::kRgb, 0)) {
    SM_ASSIGN_OR_RETURN(out.rgb, mapstore::DecodeImage(rgb->bytes));
  }
  for (int l = 0; l < h.num_levels; ++l) {
    ReferenceLevel lv;
    lv.camera = h.camera.AtLevel(l);
    SM_ASSIGN_OR_RETURN(const mapstore::EncodedBlob* gi, need(Channel::kIntensity, l));
    SM_ASSIGN_OR_RETURN(const mapstore::EncodedBlob* gd, need(Channel::kDepth, l));
    SM_ASSIGN_OR_RETURN(const mapstore::EncodedBlob* gs, need(Channel::kSaliency, l));
    SM_ASSIGN_OR_RETURN(lv.intensity, mapstore::DecodeImage(gi->bytes));
    SM_ASSIGN_OR_RETURN(lv.depth, mapstore::DecodeDepth(gd->bytes));
    SM_ASSIGN_OR_RETURN(lv.saliency, mapstore::DecodeSaliency(gs->bytes));
    if (lv.intensity.width != lv.camera.width || lv.depth.width != lv.camera.width ||
        lv.intensity.height != lv.camera.height || lv.depth.height != lv.camera.height) {
      return absl::DataLossError("sphere " + std::to_string(h.id) + " level " + std::to_string(l) +
                                 ": stored images do not match the camera model");
    }
    out.levels.push_back(std::move(lv));
  }
  return out;
}

Result<std::vector<mapstore::EncodedBlob>> EncodeReference(const PreparedSphere& s, const EncodeOptions& o) {
  std::vector<mapstore::EncodedBlob> blobs;
  if (!s.rgb.empty()) {
    SM_ASSIGN_OR_RETURN(std::string b, mapstore::EncodeImage(s.rgb, o.image));
    blobs.push_back({Channel::kRgb, 0, std::move(b)});
  }
  for (size_t l = 0; l < s.levels.size(); ++l) {
    const ReferenceLevel& lv = s.levels[l];
    const int level = static_cast<int>(l);
    SM_ASSIGN_OR_RETURN(std::string gi, mapstore::EncodeImage(lv.intensity, o.image));
    blobs.push_back({Channel::kIntensity, level, std::move(gi)});
    SM_ASSIGN_OR_RETURN(std::string gd, mapstore::EncodeDepth(lv.depth, o.depth));
    blobs.push_back({Channel::kDepth, level, std::move(gd)});
    SM_ASSIGN_OR_RETURN(std::string gs, mapstore::EncodeSaliency(lv.saliency, lv.camera.width, lv.camera.height));
    blobs.push_back({Channel::kSaliency, level, std::move(gs)});
  }
  if (s.salient.size() > 0) {
    SM_ASSIGN_OR_RETURN(std::string sp, mapstore::EncodeSalientPoints(s.salient, o.salient_inverse_step));
    blobs.push_back({Channel::kSalientPoints, 0, std::move(sp)});
  }
  return blobs;
}

}  // namespace spheremap::localizer
