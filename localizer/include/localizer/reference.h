#pragma once
// Reference preparation (done once, at map-build time, and stored in the map): the Gaussian
// pyramid of intensity and depth, and the saliency order of Meilland et al. 2015, section 3.6
// (after Meilland, Comport & Rives 2010): each pixel's photometric Jacobian with respect to the
// six pose parameters J = dI/dp * dp/dP * dP/dxi; the pixels are ranked per degree of freedom by
// |J_i| and taken round-robin over the six DoF, so that every prefix of the order conditions all
// six DoF. A client takes the first N for its budget.
// Thread-safety: free functions, reentrant.

#include <vector>

#include "mapstore/codec.h"
#include "mapstore/map_store.h"
#include "mapstore/types.h"

namespace spheremap::localizer {

struct ReferenceOptions {
  int levels = 3;                    // pyramid levels (level 0 = full resolution). Default 3.
  // Saliency order length per level, finest first; levels beyond the list use its last value.
  // Default {120000} on every level (a map sphere: a client takes the prefix it can afford).
  // Key-frames registered once (odometry) need no more than the registration takes: a quarter
  // per coarser level, as RegistrationOptions::max_points.
  std::vector<size_t> max_salient = {120000};
  // The salient level (the lean level of detail a vehicle registers on before, or instead of, the
  // full level): the first salient_points of level 0's saliency order, half as many per coarser
  // level (a quarter would leave a pinhole that sees a sixth of the sphere too few points at the
  // coarsest level), each point with its intensity, depth and intensity gradient (the reference
  // side of the registration). 0 = none. Default 16,000: 113 KB at 1024x512 (3.7 bytes a point),
  // a sphere camera registers on it within 0.6 mm of the full level's pose; a 65-degree pinhole
  // needs 60,000 (registration_test, docs/PERFORMANCE.md).
  size_t salient_points = 16000;
  size_t SalientPointsAt(int level) const { return level >= 32 ? 0 : salient_points >> level; }
  // Spheres store their salient level in azimuth sectors (mapstore EncodeSalientSectors), so that a
  // camera that sees part of the sphere receives only those sectors: each of the salient_sectors
  // sectors holds the first SalientPointsAt(level) * salient_sector_density / salient_sectors
  // points of its own columns (1 or mapstore::kSalientSectors, the sectors a server's masks
  // refer to). A pinhole that sees two of eight sectors then receives
  // salient_sector_density / 4 of salient_points at level 0, all of them in view. 1 = one whole
  // blob per level (pinhole key-frames always). Default 8 sectors, density 4: a 65-degree pinhole
  // receives two sectors (30,000 points of all levels, 108 KB; 97 KB with the gradients in steps
  // of 8) and registers within 1.4 mm of the full level's pose; density 3 gave 2.05 mm from 83 KB,
  // 6 gave 0.41 mm from 155 KB (registration_test, tuned on that one pair; docs/PERFORMANCE.md).
  int salient_sectors = mapstore::kSalientSectors;
  double salient_sector_density = 4.0;
  // Each sector's points in tiers (1 or mapstore::kSalientTiers): tier 0 the more salient half,
  // tier 1 the rest. The lean stream sends tier 0 (client StreamerOptions::salient_tiers): a
  // tracker with a motion prior registers on it as well as on both (demo city: the same ATE from
  // half the bytes, docs/PERFORMANCE.md); a registration from farther off, or one that must match
  // the full level's pose within 2 mm, takes both. Default 2.
  int salient_tiers = mapstore::kSalientTiers;
  bool keep_rgb = true;              // store level-0 RGB too (view synthesis, viewers)
  double min_depth = 0.1;            // metres; closer depth is treated as unknown
  // Level-0 pixels on a depth edge (a neighbour unknown, or the second difference of depth
  // across the pixel above this fraction of its depth) are left out of the saliency order: their
  // gradient mixes two surfaces and moves with the viewpoint. 0 (default) keeps them. Measured
  // with 0.05 (docs/PERFORMANCE.md, "Registration accuracy"): noiseless pinhole -> sphere 0.51-1.04
  // -> 0.45-0.67 mm; livingroom1_micro gap 1 RPE median 0.81 -> 0.54 mm, RMSE 1.00 -> 0.83 mm; but
  // gap 5 RMSE 2.49 -> 2.54 mm (OpenCV 2.51) and the small-map relocalisation under other light
  // (places_test) 3-9 -> 3-14 cm, so it is not the default. Coarser levels always keep them:
  // there most pixels touch an edge (a 320x240 pinhole against a 1024 sphere kept 98 usable
  // points of 179 at the coarsest level with the test on every level, and failed).
  double depth_edge_tolerance = 0.0;

  size_t MaxSalientAt(int level) const {
    return max_salient.empty() ? 0 : level < int(max_salient.size()) ? max_salient[size_t(level)] : max_salient.back();
  }
};

struct ReferenceLevel {
  CameraModel camera;
  ImageU8 intensity;
  ImageF depth;
  std::vector<uint32_t> saliency;  // pixel indices, most salient first
};

struct PreparedSphere {
  ImageU8 rgb;  // level 0 (empty unless keep_rgb)
  std::vector<ReferenceLevel> levels;
  // The salient level, one entry per pyramid level (ReferenceOptions::salient_points); empty
  // without one.
  std::vector<SalientPoints> salient;
};

// Halves an image with a 4x4 binomial kernel centred between pixels (level-l+1 pixel (x, y) sits
// at level-l coordinates (2x + 0.5, 2y + 0.5)). Equirectangular images wrap horizontally.
ImageU8 Downsample(const ImageU8& img, bool wrap);
// Halves a depth map taking, per 2x2 block, the median of its valid values (never mixing
// surfaces across a depth edge).
ImageF DownsampleDepth(const ImageF& depth);

// Ranks the pixels of one level (see the header comment). Pixels without depth or gradient, and
// with depth_edge_tolerance > 0 those on a depth edge (ReferenceOptions), are left out; at most
// `max_count` indices are returned. The intensity (one channel) and depth must have the same size
// (PrepareReference checks it); smaller than 3x3, or not so, nothing is returned.
std::vector<uint32_t> SaliencyOrder(const ImageU8& intensity, const ImageF& depth, const CameraModel& camera,
                                    size_t max_count, double depth_edge_tolerance = 0.0);

// Builds the pyramid, saliency orders and salient points of one sphere or key-frame.
Result<PreparedSphere> PrepareReference(const ImageU8& rgb_or_grey, const ImageF& depth, const CameraModel& camera,
                                        const ReferenceOptions& options = {});

struct EncodeOptions {
  mapstore::ImageCodecOptions image;
  mapstore::DepthCodecOptions depth;
  double salient_inverse_step = 5e-5;
  // The salient level's gradients in steps of this many grey levels of the doubled gradient
  // (mapstore EncodeSalientSectors: 1, 2, 4, 8 or 16; sectored levels only). Default 8 (4 grey
  // levels a pixel): over half of a point's bytes were its two gradients; at 8 they are 0.78
  // bytes a point instead of 1.61 (2.15 bytes a point in all instead of 2.98), and the lean
  // drive's ATE on the demo city moved 13.99 -> 13.99 mm (4: 13.99, 16: 14.04;
  // docs/PERFORMANCE.md, session 26). The reference side of the Jacobian tolerates it: ESM
  // averages it with the current image's exact gradient.
  int salient_gradient_step = 8;
};
// The prepared sphere stored in a map (the inverse of EncodeReference + PutSphere): intensity,
// depth and saliency of every level, RGB when stored; the salient-only level is not read.
Result<PreparedSphere> ReadPreparedSphere(mapstore::MapStore& store, SphereId id);
// The same from blobs received over the wire (a client's cache): intensity, depth and saliency of
// every level of `header` must be among `blobs`; RGB is decoded when present.
Result<PreparedSphere> DecodePreparedSphere(const SphereHeader& header, const std::vector<mapstore::EncodedBlob>& blobs);

// The salient levels among a sphere's blobs (channel salient_points, levels 0, 1, ... while
// present), decoded. NotFound when the sphere has none.
Result<std::vector<SalientPoints>> DecodeSalientLevels(const SphereHeader& header,
                                                       const std::vector<mapstore::EncodedBlob>& blobs);

// The blobs of a prepared sphere, ready for WriteBatch::PutSphere.
Result<std::vector<mapstore::EncodedBlob>> EncodeReference(const PreparedSphere& sphere, const EncodeOptions& options = {});

}  // namespace spheremap::localizer
