#pragma once
// Channel codecs: each channel of a sphere is compressed on its own into a self-describing blob
// (mapstore/blob.h). Decoders verify the header and checksum first; a corrupt or truncated blob
// gives DataLoss, a blob of another channel InvalidArgument, never garbage pixels.
// Thread-safety: all functions are reentrant.

#include <array>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "mapstore/blob.h"
#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::mapstore {

// ---- Depth --------------------------------------------------------------------------------
// Pixel predictor of the lossless depth and filtered-image codecs (stored in the payload).
enum class Predictor : uint8_t {
  kLeft = 0,  // previous pixel of the row (horizontal delta)
  kMed = 1,   // LOCO-I median edge detector over left, up and up-left
  kPlanar = 2,  // left + up - up-left: exact on planes (walls, ground) in a pinhole depth map
  kAuto = 255,  // encoder only: tries kLeft and kPlanar and keeps the smaller blob
};

// How a depth blob's prediction residuals are entropy-coded (the layout is stored in the payload).
enum class DepthEntropy : uint8_t {
  kZstd = 0,     // 8/16-bit byte planes + zstd: fast to decode (the lossless target: >= 5x PNG-16)
  kContext = 1,  // adaptive binary range coding, the neighbouring residuals as context: smaller on
                 // noisy sensor depth, ~1-2 decisions per pixel to decode (slower than kZstd)
  kAuto = 255,   // encoder only: kZstd for the lossless codec; for the noise-matched one both and
                 // the near-lossless layout (the step's rounding applied to prediction residuals,
                 // not values: a smooth slanted surface costs ~nothing; ~2x slower to decode than
                 // kContext), the smallest kept
};

struct DepthCodecOptions {
  // kDepthLosslessMm: range quantised to 1 mm (exact for any depth that is a whole number of mm).
  // kDepthInverse: noise-matched; inverse depth quantised at `inverse_step`, so that
  //   |1/d - 1/d'| <= inverse_step / 2, i.e. |d - d'| <~ d^2 * inverse_step / 2.
  // Default: kDepthLosslessMm.
  Codec codec = Codec::kDepthLosslessMm;
  // Step of the inverse depth, in 1/m. Default 1e-4 (1.25 mm at 5 m, 5 cm at 32 m, ≈ stereo noise).
  double inverse_step = 1e-4;
  // Default kAuto: kPlanar wins on smooth (rendered, spherical) depth, kLeft on noisy sensor
  // depth; both decode at the same speed. kMed is no smaller than kPlanar and decodes ~1.7x slower.
  // Measured in docs/PERFORMANCE.md.
  Predictor predictor = Predictor::kAuto;
  // Also try coding the values as indices into the sorted list of their distinct values, when a
  // sample shows few of them (disparity-based sensors: one depth per disparity step), and keep
  // the smaller blob. open3d_rgbd: 0.66x -> 0.54x PNG-16 and faster to decode (PERFORMANCE.md).
  bool palette = true;
  // zstd level; 0 = automatic: 19 up to 400,000 pixels (640x480 key-frames: 25-30% smaller than level 9
  // at the same decode speed, encode ~0.25 s), 9 above (spheres: 10-25% smaller than level 3, fast encode).
  int zstd_level = 0;
  // Default kAuto (see DepthEntropy): the noise-matched codec is there for size.
  DepthEntropy entropy = DepthEntropy::kAuto;
};
// Depth in metres, 0 (or non-finite, negative) = unknown.
Result<std::string> EncodeDepth(const ImageF& depth, const DepthCodecOptions& options = {});
Result<ImageF> DecodeDepth(std::string_view blob);
// The same into `out`, reusing its memory (a decode thread's buffers stay warm). On error `out`
// holds no valid image.
Status DecodeDepthInto(std::string_view blob, ImageF* out);
// Largest absolute error the blob's codec may introduce at depth `d` (0 for lossless mm data).
double DepthErrorBound(const BlobHeader& header, double d);

// ---- Intensity / RGB ------------------------------------------------------------------------
struct ImageCodecOptions {
  // Lossless: kImageZstdFiltered (default: smallest and fastest of the three lossless codecs
  // measured, docs/PERFORMANCE.md), kImagePng, kImageWebpLossless. Lossy: kImageJpeg, kImageWebp.
  Codec codec = Codec::kImageZstdFiltered;
  int quality = 90;  // lossy codecs only, 1..100
  int zstd_level = 3;
};
// 1 channel = intensity, 3 channels = RGB (R, G, B byte order).
Result<std::string> EncodeImage(const ImageU8& image, const ImageCodecOptions& options = {});
Result<ImageU8> DecodeImage(std::string_view blob);

// ---- Saliency ---------------------------------------------------------------------------------
// The saliency channel stores pixel indices (y * width + x) ordered from most to least salient.
// For compactness the order is kept exactly between chunks of kSaliencyChunk indices and
// raster-sorted within each chunk: the first k * kSaliencyChunk entries are exactly the most
// salient ones, and a client taking the first N gets the right set to within one chunk.
constexpr size_t kSaliencyChunk = 8192;
// The form an order takes after a round trip through the codec.
std::vector<uint32_t> CanonicalSaliencyOrder(std::vector<uint32_t> order);
Result<std::string> EncodeSaliency(const std::vector<uint32_t>& order, int width, int height,
                                   int zstd_level = 3);
// `max_count` (0 = all) decodes only a prefix.
Result<std::vector<uint32_t>> DecodeSaliency(std::string_view blob, size_t max_count = 0);
// A saliency blob cut to its first `max_count` entries rounded up to whole chunks (what a server
// sends for a client's saliency budget). A blob already within the budget is returned as it is.
Result<std::string> TruncateSaliency(std::string_view blob, size_t max_count);

// ---- Salient-only level of detail ------------------------------------------------------------
// Indices are chunk-sorted as above (intensity and depth follow their pixel); depth is stored as
// inverse depth at `inverse_step` (1/m), error bound as for kDepthInverse.
Result<std::string> EncodeSalientPoints(const SalientPoints& points, double inverse_step = 5e-5,
                                        int zstd_level = 9);
Result<SalientPoints> DecodeSalientPoints(std::string_view blob);
SalientPoints CanonicalSalientPoints(const SalientPoints& points);

// The number of sectors maps are built with (localizer ReferenceOptions): masks a server computes
// for a client (SalientSectorMask) are in these sectors.
inline constexpr int kSalientSectors = 8;
// The most tiers maps are built with (localizer ReferenceOptions::salient_tiers).
inline constexpr int kSalientTiers = 2;
// The salient level in `sectors` azimuth sectors (1..32; sector s holds the columns
// [s W / S, (s + 1) W / S)) and `tiers` tiers (1..4, sectors x tiers <= 32): tier t of a sector
// holds the t-th of `tiers` equal parts of its points in the order given (the saliency order:
// tier 0 the most salient), so that a client registering with a motion prior takes tier 0 and one
// that needs more precision all of them. Each (tier, sector) is a frame of its own, frame
// f = t x sectors + s (the bit of the masks below), its points in raster order (the saliency
// order is not kept within a frame). Needs gradients, stored in steps of `gradient_step` (1, 2, 4,
// 8 or 16 of the doubled gradient, rounded half away from zero; 1 = as given): a decoded gradient
// is the given one's nearest multiple of the step clamped to +-510 (at step 4, whose one byte
// plane holds 127 steps, +-508 at most). Decoding (DecodeSalientPoints or DecodeSalientSectors)
// gives the points of the frames present, frame after frame.
Result<std::string> EncodeSalientSectors(const SalientPoints& points, int sectors, double inverse_step = 5e-5,
                                         int zstd_level = 9, int tiers = 1, int gradient_step = 1);
Result<SalientPoints> DecodeSalientSectors(std::string_view blob);
// The blob with only the sectors of `mask` (frames copied, a new header and checksum; no
// re-compression: what a server sends a camera that sees part of the sphere). The blob itself
// when the mask holds every sector present.
Result<std::string> CutSalientSectors(std::string_view blob, uint32_t mask);
// The blob with the sectors of both (frames copied; `held`'s where both have one): what a client
// holds after a push of the sectors it lacked. InvalidArgument when they are not cuts of one
// level of one sphere (level, sector count, size or depth step differ); DataLoss for a damaged one.
Result<std::string> MergeSalientSectors(std::string_view held, std::string_view added);
struct SalientSectorsInfo {
  int level = 0;
  int sectors = 0;  // azimuth sectors
  int tiers = 1;
  uint32_t present = 0;               // frames present (bit t x sectors + s)
  std::array<uint32_t, 32> points{};  // per frame
  int frames() const { return sectors * tiers; }
  uint32_t all() const { return frames() >= 32 ? 0xffffffffu : (1u << frames()) - 1; }
};
Result<SalientSectorsInfo> InspectSalientSectors(std::string_view blob);
// Sectors a camera looking along `view_dir_world` sees of a sphere of rotation `sphere_rotation`
// (R_world_sphere), within `half_angle_rad` of the view direction (its half field of view plus a
// margin for the parallax and turns ahead); every sector when half_angle_rad >= pi or the
// direction is zero.
uint32_t SalientSectorMask(const Eigen::Quaterniond& sphere_rotation, const Eigen::Vector3d& view_dir_world,
                           double half_angle_rad, int sectors);
// The frames of tiers 0..tiers-1 of the azimuth sectors of `azimuth_mask` (a mask of `sectors`
// bits), for blobs of `sectors` sectors (tiers beyond 32 / sectors do not exist and are left out).
uint32_t SalientTierMask(uint32_t azimuth_mask, int sectors, int tiers);

// Reads only the header of a blob (checksum verified).
Result<BlobHeader> InspectBlob(std::string_view blob);

}  // namespace spheremap::mapstore
