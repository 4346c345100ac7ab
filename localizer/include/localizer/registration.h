#pragma once
// Dense direct photometric registration of a current image (pinhole or spherical) against an
// augmented reference sphere or key-frame (Meilland, Comport & Rives 2015, sections 2 and 5.1).
//
// The reference's salient points P_i (3-D, reference frame) are warped into the current camera by
// T = T_cur_ref, sampled bilinearly, and compared with the reference intensities:
//     e_i(T) = I(pi_cur(T P_i)) - I*(p_i).
// Gauss-Newton with robust weights (Huber or Tukey, scale from the median absolute deviation of the
// residuals, medians from histograms as in 6.1) and a Jacobian that is either the reference-side one,
// precomputed once (inverse compositional), or the ESM mean of the reference-side and current-side
// Jacobians (Malis 2004; Meilland 2010). The pose is updated on the right: T <- T * exp(delta).
// Coarse to fine over the pyramid, 3 / 5 / 8 iterations by default (coarsest first, as in the
// paper), stopping early on a small update.
//
// Thread-safety: a RegistrationReference and a CurrentFrame are immutable once built and may be
// shared; Register() is reentrant and keeps its scratch buffers per thread (no allocation per
// call once warm).

#include <array>
#include <vector>

#include "localizer/reference.h"
#include "core/se3.h"
#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::localizer {

enum class RobustLoss { kHuber, kTukey };
enum class JacobianMode { kInverseCompositional, kEsm };

struct RegistrationOptions {
  // Iterations per level, finest level first (level 0, 1, 2); levels beyond the list use its last
  // value. Default {8, 5, 3}: the paper's "3, 5, 8 iterations ... (from coarse to fine)" (6.3.3).
  std::vector<int> iterations = {8, 5, 3};
  // Salient points used per level, finest first: the N most salient of the reference's points
  // that project into the current camera at the pose the level starts from (with a margin of
  // 10% of the image), so that a pinhole camera that sees a sixth of a sphere still gets N useful
  // points. Levels beyond the list use its last value. Default {60000, 15000, 3750}: the paper's
  // 60,000 salient pixels at full resolution, the same fraction of each coarser level's pixels
  // (a level has a quarter of the pixels of the one below; more reference points than the
  // current level has pixels add cost, not information).
  std::vector<size_t> max_points = {60000, 15000, 3750};
  size_t MaxPointsAt(int level) const {
    return max_points.empty() ? 0 : level < int(max_points.size()) ? max_points[size_t(level)] : max_points.back();
  }
  RobustLoss loss = RobustLoss::kHuber;
  JacobianMode jacobian = JacobianMode::kEsm;
  // Stop a level when the update is below these (metres, radians). Default 2e-4 m / 2e-5 rad:
  // about a hundredth of a pixel at f = 600 px and 10 m. Near the solution the robust reweighting
  // (IRLS) converges linearly, about 0.6x per iteration on the paper's configuration, so the steps
  // go on shrinking below the registration's accuracy (~1 mm there) without changing it.
  double min_translation_step = 2e-4;
  double min_rotation_step = 2e-5;
  // The result is converged when the finest level's last update is below these. Default
  // 1e-3 m and 1e-3 rad (the update is still shrinking then; the early stop above ends sooner).
  double converged_translation = 1e-3;
  double converged_rotation = 1e-3;
  // Below this fraction of usable points (of those tried) at a level, registration fails.
  double min_valid_fraction = 0.05;
  size_t min_valid_points = 200;
  // Threads over blocks of points (OpenMP). Default 1: the online loop owns one core.
  int threads = 1;
  // Rotation initialisation (5.2): rotation-only iterations at the coarsest level before the full
  // pose (rotation about the current camera's centre: at that resolution the pixel motion of a
  // rotation dominates and does not depend on the scene's depth). Default 4.
  int rotation_iterations = 4;
  // Affine brightness model (gain, bias) of the current image against the reference, re-fitted
  // after every warp by matching robust means and spreads: global illumination and exposure
  // changes (a 0.6x gain is absorbed; without it the pose is worse). Default false: measured on
  // the courtyard spheres (4 m apart, occlusions), fitting it at the coarse levels can pull one
  // of four pairs off; fitting it only once aligned is the next step.
  bool affine_brightness = false;
  // Weight of the geometric (depth) residual D_cur(p') - depth(P') beside the photometric one
  // (DVO-style joint cost; each residual is normalised by its own robust scale). Needs a current
  // frame built with depth. 0 = photometric only. Default 0.
  double geometric_weight = 0;
  // Weight of the photometric residual in the joint cost (with geometric_weight > 0). Default 1;
  // 0 registers on depth alone (textureless scenes, checks).
  double photometric_weight = 1;
  // With the geometric residual: a point that warps behind the current depth at its pixel by
  // more than this fraction of its own depth (and by more than occlusion_min_m) is hidden there
  // by something the reference does not hold (a vehicle in front of the camera); neither of its
  // residuals is used. 0 = off (default); the map relocaliser uses 0.3 with a query's depth.
  double occlusion_ratio = 0;
  double occlusion_min_m = 0.5;
  // RegisterMulti with several references: a robust scale and (with affine_brightness) a
  // brightness model per reference, each reference's residuals normalised by its own variance.
  // A previous frame (model + odometry, 5.3) shares the camera's light and noise, a map sphere
  // does not: with one scale for all, the sphere's larger residuals are weighted as outliers and
  // the estimate drifts with the odometry. Default true; false shares one of each.
  bool per_reference_statistics = true;
  // The vectorised (AVX2 + FMA) loops when the CPU has them: the warp of pinhole cameras and their
  // geometric residual (spheres warp in scalar code), the visibility test, the median histogram
  // and the normal equations of every case. Default true; false forces the scalar loops
  // everywhere (checks; the environment variable SPHEREMAP_NO_SIMD=1 does the same for a whole
  // process).
  bool simd = true;
};

// The reference side, prepared once per sphere: per level, structure-of-arrays of the salient
// points with their intensity and precomputed reference-side Jacobian.
class RegistrationReference {
 public:
  struct Level {
    CameraModel camera;
    std::vector<float> x, y, z;        // point in the reference frame, metres
    std::vector<float> intensity;      // I*(p_i)
    std::array<std::vector<float>, 6> j;  // dI*(pi_ref(exp(x) P_i))/dx at 0
    std::vector<uint32_t> rank;        // position in the saliency order (0 = most salient)
    size_t size() const { return x.size(); }
  };
  // From a prepared sphere (intensity, depth and saliency per level): every point of each level's
  // saliency order, kept in raster order (warped neighbours then read neighbouring memory).
  static Result<RegistrationReference> FromPrepared(const PreparedSphere& sphere);
  // From the salient levels alone (what a lean stream carries: PreparedSphere::salient, or
  // DecodeSalientLevels of received blobs): level l's points of `camera`.AtLevel(l), each with the
  // stored intensity, depth and gradient, so a point gives the same numbers as from the full
  // level. Levels must be 0, 1, ... in order; FailedPrecondition when a level has no gradients
  // (a map stored before they were).
  static Result<RegistrationReference> FromSalient(const CameraModel& camera, const std::vector<SalientPoints>& levels);

  const std::vector<Level>& levels() const { return levels_; }

 private:
  std::vector<Level> levels_;
};

// The current image's pyramid (grey), with its gradients for ESM.
class CurrentFrame {
 public:
  struct Level {
    CameraModel camera;
    ImageU8 grey;  // the level's intensity
    // Spheres only: interleaved (I, dI/du, dI/dv) per pixel, row-major, so that one bilinear
    // lookup gives the intensity and its gradient (central differences, intensity units per
    // pixel) with the horizontal wrap. Pinholes compute the same from `grey`'s 4x4 neighbourhood
    // of the tap (a byte per pixel stays in cache; twelve bytes did not), and use only the
    // interior (a pixel from the border).
    std::vector<float> igg;
    // Interleaved (D, dD/du, dD/dv) of the current depth (metres; range for spheres, z for
    // pinholes), empty without depth. D = 0 marks unknown depth and depth edges (> 5% jumps).
    std::vector<float> dgg;
  };
  // `depth` (optional, same size) enables the geometric residual.
  static Result<CurrentFrame> Build(const ImageU8& image, const CameraModel& camera, int levels,
                                    const ImageF* depth = nullptr);
  const std::vector<Level>& levels() const { return levels_; }

 private:
  std::vector<Level> levels_;
};

enum class RegistrationStatus {
  kConverged,     // the last level ended with a small update
  kNotConverged,  // iterations ran out with a large update: the pose is the last estimate
  kFailed,        // too few usable points or a singular system: the pose is not a result
};
const char* RegistrationStatusName(RegistrationStatus s);

struct RegistrationResult {
  RegistrationStatus status = RegistrationStatus::kFailed;
  SE3d T_cur_ref;                                // maps reference coordinates into the current frame
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();  // of the right increment
  std::vector<int> iterations;                   // per level, finest first
  // Statistics of the last iteration, at the finest level that was registered:
  double residual_mad = 0;                       // intensity units
  double final_cost = 0;                         // mean robust cost
  double inlier_ratio = 0;                       // points with weight > 0.5 among the usable ones
  size_t num_valid = 0;                          // usable points
  double gain = 1, bias = 0;                     // brightness model: gain * I_cur + bias ~ I*
  std::string message;                           // why, when not converged
  // Where the time went (milliseconds, summed over levels and iterations).
  double warp_ms = 0;        // transform, project, sample, residual and Jacobian per point
  double robust_ms = 0;      // median / MAD histograms
  double accumulate_ms = 0;  // weights and the 6x6 normal equations
  double solve_ms = 0;       // Cholesky (LDLT) solve and pose update
  bool converged() const { return status == RegistrationStatus::kConverged; }
};

// Registers `current` against `reference` starting from `T_cur_ref_init`.
RegistrationResult Register(const RegistrationReference& reference, const CurrentFrame& current,
                            const SE3d& T_cur_ref_init, const RegistrationOptions& options = {});

// One reference of a multi-reference registration, with its pose in the first reference's frame
// (from the map's graph): the two-sphere smooth localisation of 5.1.3 stacks the residuals of the
// two nearest spheres.
struct ReferenceInput {
  const RegistrationReference* reference = nullptr;  // not owned
  SE3d T_first_ref;                                   // identity for the first reference
  double weight = 1.0;                                // scales this reference's normal equations
};
// One camera of a rig (stereo pair, multi-camera rig), with its extrinsics T_cam_rig.
struct CameraInput {
  const CurrentFrame* frame = nullptr;  // not owned
  SE3d T_cam_rig;
};
// All references against all cameras in one system: the result's T_cur_ref is T_rig_first (the
// rig's frame from the first reference's frame). Robust scale and brightness model: per reference
// (RegistrationOptions::per_reference_statistics); the result's gain and bias are the first's.
RegistrationResult RegisterMulti(const std::vector<ReferenceInput>& references, const std::vector<CameraInput>& cameras,
                                 const SE3d& T_rig_first_init, const RegistrationOptions& options = {});

// Median and median absolute deviation of values in [-256, 256] from a histogram of 1/8 bins
// (exact to the bin width), as the paper's implementation does (6.1).
struct MedianMad {
  double median = 0, mad = 0;
};
MedianMad HistogramMedianMad(const float* values, size_t n);
// The same over several spans of values.
MedianMad HistogramMedianMad(const std::vector<std::pair<const float*, size_t>>& spans);

}  // namespace spheremap::localizer
