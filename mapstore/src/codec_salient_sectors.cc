// The salient level in azimuth sectors (codec salient-points-sectors): each sector of a sphere's
// salient points is its own zstd frame, so that a server sends the sectors a camera will see by
// cutting the blob (CutSalientSectors: frames copied, a new header, no re-compression).
//
// Payload: u32 level, u8 layout (bits 0-5: azimuth sector count S, 1..32; bits 6-7: tier count
// T - 1, T = 1..4; S x T <= 32), u32 mask of the frames present, then per present frame in
// ascending order: u32 points n, u32 frame bytes, u8 index bytes bi, u8 depth and gradient code
// (bits 0-3: inverse-depth bytes bd; bits 4-7: log2 of the gradient step q, 0..4), and the zstd
// frame of the n points' raster-ordered index deltas (bi byte planes), intensities, inverse depths
// (bd byte planes) and the zig-zag doubled gradients u and v divided by q and rounded (2 byte
// planes each when q <= 2, else 1; a blob written before the step has q = 1).
// Frame f = t S + s holds tier t of azimuth sector s, whose columns are [s W / S, (s + 1) W / S)
// of the level. (A blob of one tier is the format before tiers: its layout byte is S.)

#include <algorithm>
#include <cmath>
#include <numeric>

#include "bytes.h"
#include "mapstore/codec.h"
#include "zstd_util.h"

namespace spheremap::mapstore {
namespace {

constexpr uint64_t kBytesPerPoint = 13;  // raw size: index 4, intensity 1, depth 4, gradients 4

// Byte planes of a gradient stored in steps of q (round(g / q), zig-zagged).
int GradientPlanes(int q) { return q <= 2 ? 2 : 1; }
// The largest |round(g / q)| stored: that of 510, within what the planes hold (one plane: zig-zag
// codes of -128..127, so 510 is 127 steps of 4). A decoded gradient is clamped to +-510.
int32_t GradientLimit(int q) { return std::min<int32_t>(GradientPlanes(q) == 1 ? 127 : 65535, (510 + q / 2) / q); }

int SectorOfColumn(uint32_t x, uint32_t width, int sectors) {
  return static_cast<int>(uint64_t(x) * uint64_t(sectors) / width);
}

struct SectorFrame {
  int sector;
  uint32_t points;
  std::string_view bytes;  // u32 n, u32 size, u8 bi, u8 bd, frame
};

struct Parsed {
  BlobHeader header;
  uint32_t level = 0;
  int sectors = 0;  // azimuth sectors S
  int tiers = 1;
  uint32_t mask = 0;
  int frame_count() const { return sectors * tiers; }
  std::vector<SectorFrame> frames;
};

Result<Parsed> Parse(std::string_view blob) {
  Parsed p;
  std::string_view payload;
  SM_RETURN_IF_ERROR(ParseBlob(blob, &p.header, &payload));
  if (p.header.channel != Channel::kSalientPoints || p.header.codec != Codec::kSalientPointsSectors) {
    return absl::InvalidArgumentError("salient sectors: not a sectored salient-points blob");
  }
  ByteReader r(payload);
  p.level = r.U32();
  const uint8_t layout = r.U8();
  p.sectors = layout & 63;
  p.tiers = (layout >> 6) + 1;
  p.mask = r.U32();
  if (!r.ok() || p.level > 15 || p.sectors < 1 || p.frame_count() > 32 ||
      (p.frame_count() < 32 && (p.mask >> p.frame_count()) != 0) || uint32_t(p.sectors) > p.header.width) {
    return absl::DataLossError("salient sectors: inconsistent header");
  }
  uint64_t total = 0;
  for (int s = 0; s < p.frame_count(); ++s) {
    if (!(p.mask & (1u << s))) continue;
    const size_t at = payload.size() - r.remaining();
    const uint32_t n = r.U32();
    const uint32_t size = r.U32();
    (void)r.U8();
    (void)r.U8();
    r.Bytes(size);
    if (!r.ok()) return absl::DataLossError("salient sectors: truncated sector " + std::to_string(s));
    total += n;
    p.frames.push_back({s, n, payload.substr(at, 10 + size_t(size))});
  }
  if (r.remaining() != 0) return absl::DataLossError("salient sectors: trailing bytes");
  if (p.header.raw_size != total * kBytesPerPoint || total > uint64_t(p.header.width) * p.header.height) {
    return absl::DataLossError("salient sectors: point count does not match the header");
  }
  return p;
}

// A blob of `header`'s kind holding `frames` (in ascending sector order).
uint8_t Layout(int sectors, int tiers) { return static_cast<uint8_t>(sectors | ((tiers - 1) << 6)); }

std::string Assemble(const BlobHeader& header, uint32_t level, int sectors, int tiers,
                     const std::vector<const SectorFrame*>& frames) {
  std::string payload;
  PutU32(&payload, level);
  PutU8(&payload, Layout(sectors, tiers));
  uint32_t mask = 0;
  for (const SectorFrame* f : frames) mask |= 1u << f->sector;
  PutU32(&payload, mask);
  uint64_t total = 0;
  for (const SectorFrame* f : frames) {
    payload.append(f->bytes.data(), f->bytes.size());
    total += f->points;
  }
  BlobHeader h = header;
  h.raw_size = total * kBytesPerPoint;
  return AssembleBlob(h, payload);
}

std::string Reassemble(const Parsed& p, uint32_t mask) {
  std::vector<const SectorFrame*> frames;
  for (const SectorFrame& f : p.frames) {
    if (mask & (1u << f.sector)) frames.push_back(&f);
  }
  return Assemble(p.header, p.level, p.sectors, p.tiers, frames);
}

}  // namespace

Result<std::string> EncodeSalientSectors(const SalientPoints& p, int sectors, double inverse_step, int zstd_level,
                                         int tiers, int gradient_step) {
  const size_t n = p.index.size();
  if (p.intensity.size() != n || p.depth.size() != n || p.width <= 0 || p.height <= 0 || p.level < 0 || p.level > 15) {
    return absl::InvalidArgumentError("EncodeSalientSectors: inconsistent point arrays or size");
  }
  if (!p.has_gradients() && n > 0) return absl::InvalidArgumentError("EncodeSalientSectors: the points need gradients");
  if (sectors < 1 || sectors > 32 || sectors > p.width) {
    return absl::InvalidArgumentError("EncodeSalientSectors: 1..32 sectors, at most one per column");
  }
  if (tiers < 1 || tiers > 4 || sectors * tiers > 32) {
    return absl::InvalidArgumentError("EncodeSalientSectors: 1..4 tiers, at most 32 sectors x tiers");
  }
  if (!(inverse_step > 0)) return absl::InvalidArgumentError("EncodeSalientSectors: inverse_step must be > 0");
  int step_log2 = 0;
  while (step_log2 < 4 && (1 << step_log2) < gradient_step) ++step_log2;
  if (gradient_step != (1 << step_log2)) {
    return absl::InvalidArgumentError("EncodeSalientSectors: the gradient step must be 1, 2, 4, 8 or 16");
  }
  const int gplanes = GradientPlanes(gradient_step);
  const int32_t glimit = GradientLimit(gradient_step);
  const uint64_t npix = uint64_t(p.width) * p.height;
  std::vector<std::vector<uint32_t>> of(static_cast<size_t>(sectors));  // point positions per sector
  {
    std::vector<uint8_t> seen(npix, 0);
    for (size_t i = 0; i < n; ++i) {
      const uint32_t idx = p.index[i];
      if (idx >= npix) return absl::InvalidArgumentError("EncodeSalientSectors: an index out of the level");
      if (seen[idx]++) return absl::InvalidArgumentError("EncodeSalientSectors: an index twice");
      const int16_t gu = p.grad2_u[i], gv = p.grad2_v[i];
      if (gu < -510 || gu > 510 || gv < -510 || gv > 510) {
        return absl::InvalidArgumentError("EncodeSalientSectors: a doubled gradient outside +-510");
      }
      of[size_t(SectorOfColumn(idx % uint32_t(p.width), uint32_t(p.width), sectors))].push_back(uint32_t(i));
    }
  }
  if (tiers > 1) {
    // Tier t of a sector: the t-th of `tiers` equal parts of its points in the given order.
    std::vector<std::vector<uint32_t>> by_frame(size_t(sectors * tiers));
    for (int s = 0; s < sectors; ++s) {
      const std::vector<uint32_t>& pts = of[size_t(s)];
      for (size_t k = 0; k < pts.size(); ++k) {
        by_frame[size_t(int(k * size_t(tiers) / pts.size()) * sectors + s)].push_back(pts[k]);
      }
    }
    of = std::move(by_frame);
  }
  const int frames = sectors * tiers;
  std::string payload;
  PutU32(&payload, static_cast<uint32_t>(p.level));
  PutU8(&payload, Layout(sectors, tiers));
  uint32_t mask = 0;
  for (int s = 0; s < frames; ++s) mask |= of[size_t(s)].empty() ? 0u : (1u << s);
  PutU32(&payload, mask);
  std::string raw, tmp, packed;
  std::vector<uint32_t> v;
  for (int s = 0; s < frames; ++s) {
    std::vector<uint32_t>& pts = of[size_t(s)];
    if (pts.empty()) continue;
    std::sort(pts.begin(), pts.end(), [&](uint32_t a, uint32_t b) { return p.index[a] < p.index[b]; });
    const size_t m = pts.size();
    raw.clear();
    v.resize(m);
    uint32_t max_delta = 0, max_inv = 0;
    for (size_t k = 0; k < m; ++k) {
      v[k] = p.index[pts[k]] - (k == 0 ? 0 : p.index[pts[k - 1]]);
      max_delta = std::max(max_delta, v[k]);
    }
    const int bi = BytesFor(max_delta);
    SplitBytePlanes(v.data(), m, bi, &tmp);
    raw += tmp;
    for (size_t k = 0; k < m; ++k) raw.push_back(static_cast<char>(p.intensity[pts[k]]));
    for (size_t k = 0; k < m; ++k) {
      const float d = p.depth[pts[k]];
      v[k] = (d > 0 && std::isfinite(d)) ? std::max<uint32_t>(1, uint32_t(std::lround(1.0 / (d * inverse_step)))) : 0;
      max_inv = std::max(max_inv, v[k]);
    }
    const int bd = BytesFor(max_inv);
    SplitBytePlanes(v.data(), m, bd, &tmp);
    raw += tmp;
    for (const std::vector<int16_t>* g : {&p.grad2_u, &p.grad2_v}) {
      for (size_t k = 0; k < m; ++k) {
        // Rounded half away from zero (a symmetric error), clamped to what the planes hold.
        const int32_t g0 = (*g)[pts[k]];
        const int32_t a = std::min(glimit, (std::abs(g0) + gradient_step / 2) / gradient_step);
        const int32_t x = g0 < 0 ? -a : a;
        v[k] = uint32_t((x << 1) ^ (x >> 31));
      }
      SplitBytePlanes(v.data(), m, gplanes, &tmp);
      raw += tmp;
    }
    SM_RETURN_IF_ERROR(ZstdCompress(raw, zstd_level, &packed));
    PutU32(&payload, static_cast<uint32_t>(m));
    PutU32(&payload, static_cast<uint32_t>(packed.size()));
    PutU8(&payload, static_cast<uint8_t>(bi));
    PutU8(&payload, static_cast<uint8_t>(bd | (step_log2 << 4)));
    payload += packed;
  }
  BlobHeader h;
  h.codec = Codec::kSalientPointsSectors;
  h.channel = Channel::kSalientPoints;
  h.elements = 0;
  h.width = p.width;
  h.height = p.height;
  h.raw_size = n * kBytesPerPoint;
  h.param = inverse_step;
  return AssembleBlob(h, payload);
}

Result<std::string> CutSalientSectors(std::string_view blob, uint32_t mask) {
  SM_ASSIGN_OR_RETURN(Parsed p, Parse(blob));
  if ((mask & p.mask) == p.mask) return std::string(blob);
  return Reassemble(p, mask);
}

Result<std::string> MergeSalientSectors(std::string_view held, std::string_view added) {
  SM_ASSIGN_OR_RETURN(Parsed a, Parse(held));
  SM_ASSIGN_OR_RETURN(Parsed b, Parse(added));
  if (a.level != b.level || a.sectors != b.sectors || a.tiers != b.tiers || a.header.width != b.header.width ||
      a.header.height != b.header.height || a.header.param != b.header.param) {
    return absl::InvalidArgumentError("MergeSalientSectors: the blobs are not of one level of one sphere");
  }
  if ((b.mask & ~a.mask) == 0) return std::string(held);
  std::vector<const SectorFrame*> frames;
  size_t i = 0, j = 0;
  while (i < a.frames.size() || j < b.frames.size()) {
    if (j == b.frames.size() || (i < a.frames.size() && a.frames[i].sector < b.frames[j].sector)) {
      frames.push_back(&a.frames[i++]);
    } else if (i == a.frames.size() || b.frames[j].sector < a.frames[i].sector) {
      frames.push_back(&b.frames[j++]);
    } else {  // both: the held one (the same sector of the same revision)
      frames.push_back(&a.frames[i++]);
      ++j;
    }
  }
  return Assemble(a.header, a.level, a.sectors, a.tiers, frames);
}

Result<SalientSectorsInfo> InspectSalientSectors(std::string_view blob) {
  SM_ASSIGN_OR_RETURN(Parsed p, Parse(blob));
  SalientSectorsInfo info;
  info.level = static_cast<int>(p.level);
  info.sectors = p.sectors;
  info.tiers = p.tiers;
  info.present = p.mask;
  for (const SectorFrame& f : p.frames) info.points[size_t(f.sector)] = f.points;
  return info;
}

Result<SalientPoints> DecodeSalientSectors(std::string_view blob) {
  SM_ASSIGN_OR_RETURN(Parsed p, Parse(blob));
  SalientPoints out;
  out.level = static_cast<int>(p.level);
  out.width = static_cast<int>(p.header.width);
  out.height = static_cast<int>(p.header.height);
  out.sectors = p.sectors;
  out.tiers = p.tiers;
  out.sector_mask = p.mask;
  const uint64_t npix = uint64_t(p.header.width) * p.header.height;
  std::string raw;
  std::vector<uint32_t> v;
  for (const SectorFrame& f : p.frames) {
    ByteReader r(f.bytes);
    const uint32_t m = r.U32();
    const uint32_t size = r.U32();
    const int bi = r.U8(), code = r.U8();
    const int bd = code & 15, step_log2 = code >> 4;
    if (!r.ok() || bi < 1 || bi > 4 || bd < 1 || bd > 4 || step_log2 > 4 || m == 0) {
      return absl::DataLossError("salient sectors: inconsistent sector " + std::to_string(f.sector));
    }
    const int q = 1 << step_log2, gplanes = GradientPlanes(q);
    SM_RETURN_IF_ERROR(ZstdDecompress(r.Bytes(size), size_t(m) * size_t(bi + 1 + bd + 2 * gplanes), &raw));
    std::string_view rv(raw);
    v.resize(m);
    JoinBytePlanes(rv.substr(0, size_t(m) * bi), m, bi, v.data());
    const uint32_t az = uint32_t(f.sector % p.sectors);
    const uint32_t lo = uint32_t(uint64_t(az) * p.header.width / uint32_t(p.sectors));
    const uint32_t hi = uint32_t(uint64_t(az + 1) * p.header.width / uint32_t(p.sectors));
    uint64_t idx = 0;
    for (size_t k = 0; k < m; ++k) {
      if (k > 0 && v[k] == 0) return absl::DataLossError("salient sectors: repeated pixel index");
      idx += v[k];
      const uint32_t x = uint32_t(idx % p.header.width);
      if (idx >= npix || x < lo || x >= hi) return absl::DataLossError("salient sectors: a pixel outside its sector");
      out.index.push_back(uint32_t(idx));
    }
    const char* in = rv.data() + size_t(m) * bi;
    for (size_t k = 0; k < m; ++k) out.intensity.push_back(static_cast<uint8_t>(in[k]));
    JoinBytePlanes(rv.substr(size_t(m) * (bi + 1), size_t(m) * bd), m, bd, v.data());
    for (size_t k = 0; k < m; ++k) out.depth.push_back(v[k] == 0 ? 0.f : float(1.0 / (v[k] * p.header.param)));
    size_t at = size_t(m) * (bi + 1 + bd);
    for (std::vector<int16_t>* g : {&out.grad2_u, &out.grad2_v}) {
      JoinBytePlanes(rv.substr(at, size_t(m) * gplanes), m, gplanes, v.data());
      at += size_t(m) * gplanes;
      const int32_t limit = GradientLimit(q);
      for (size_t k = 0; k < m; ++k) {
        const int32_t x = int32_t(v[k] >> 1) ^ -int32_t(v[k] & 1);
        if (x < -limit || x > limit) return absl::DataLossError("salient sectors: a gradient outside +-510");
        g->push_back(static_cast<int16_t>(std::clamp(x * q, -510, 510)));
      }
    }
  }
  return out;
}

uint32_t SalientSectorMask(const Eigen::Quaterniond& sphere_rotation, const Eigen::Vector3d& view_dir_world,
                           double half_angle_rad, int sectors) {
  if (sectors < 1 || sectors > 32) return 0;
  const uint32_t all = sectors == 32 ? 0xffffffffu : ((1u << sectors) - 1);
  if (!(half_angle_rad < M_PI) || !view_dir_world.allFinite() || view_dir_world.norm() < 1e-9) return all;
  // The direction in the sphere's frame, its longitude (docs/CONVENTIONS.md: lon = atan2(x, z)).
  const Eigen::Vector3d d = sphere_rotation.conjugate() * view_dir_world;
  const double lon = std::atan2(d.x(), d.z());
  const double width = 2 * M_PI / sectors;
  uint32_t mask = 0;
  for (int s = 0; s < sectors; ++s) {
    // The sector's centre longitude against the view's, on the circle.
    const double centre = -M_PI + (s + 0.5) * width;
    double diff = std::fmod(std::abs(centre - lon), 2 * M_PI);
    if (diff > M_PI) diff = 2 * M_PI - diff;
    if (diff <= half_angle_rad + width / 2) mask |= 1u << s;
  }
  return mask;
}

uint32_t SalientTierMask(uint32_t azimuth_mask, int sectors, int tiers) {
  if (sectors < 1 || sectors > 32 || tiers < 1) return 0;
  const uint32_t az = sectors == 32 ? azimuth_mask : azimuth_mask & ((1u << sectors) - 1);
  uint32_t mask = 0;
  for (int t = 0; t < tiers && (t + 1) * sectors <= 32; ++t) mask |= az << (t * sectors);
  return mask;
}

}  // namespace spheremap::mapstore
