#pragma once
// Stereo visual odometry for rectified grayscale pairs (Bag, Venkatachalapathy & Ptucha, section 3):
//  - FAST corners with bucketing: the image is split into windows, each with its own adaptive
//    threshold so that every window keeps a steady feature count (a window that found too few
//    lowers its threshold for the next detection, one that found too many raises it);
//  - left -> right matching along the epipolar line (the same row) by SAD over a patch with
//    sub-pixel refinement (a parabola through the best disparity and its neighbours), and
//    triangulation Z = f B / d, X = (u - cx) Z / f, Y = (v - cy) Z / f (the paper's eqs. 1-4);
//  - pyramidal Lucas-Kanade tracking of the left features t-1 -> t (OpenCV), with a forward-backward
//    check;
//  - RANSAC over minimal subsets with Horn's closed-form absolute orientation (unit quaternions)
//    between the triangulated points at t-1 and t, refined on the inliers with the feature weights;
//  - then (beyond the paper) the motion refined by Gauss-Newton on the stereo reprojection error of
//    the inliers, both ways (the points at t-1 into the pair at t and those at t into the pair at
//    t-1), Huber-weighted: a stereo point is uncertain along its depth as Z^2 / (f B), a pixel is
//    not, and the 3-D fit of Horn's method biases the scale by the depth noise;
//  - feature weights from motion consistency over the last five frames: a feature whose 3-D
//    residual under the estimated motions is large gets a small weight, and weight 0 drops it;
//  - re-detection in the windows that ran low when tracks fall below a fraction of the target.
// Output: the incremental motion with a covariance (from the inliers' residuals).
// Thread-safety: not thread-safe; one instance per stereo stream.

#include <deque>
#include <optional>
#include <vector>

#include "core/se3.h"
#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::localizer {

struct StereoCamera {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  double baseline = 0;  // metres; the right camera sits at +baseline along x of the left
  int width = 0, height = 0;
};

struct BucketingOptions {
  int cols = 8, rows = 4;          // windows. Default 8 x 4.
  int per_window = 12;             // features wanted per window. Default 12.
  int initial_threshold = 20;      // FAST threshold to start with. Default 20.
  int min_threshold = 5, max_threshold = 80;
};

struct StereoVoOptions {
  BucketingOptions bucketing;
  int patch_radius = 3;            // SAD patch (7x7). Default 3.
  double max_disparity = 160;      // pixels. Default 160.
  double min_disparity = 1.0;      // pixels (farther points are too uncertain). Default 1.
  int lk_window = 21, lk_levels = 3;
  double lk_max_fb_error = 1.0;    // forward-backward check (pixels). Default 1.
  int ransac_iterations = 200;
  double ransac_band = 0.95;        // the pose band whose median is taken (RansacOptions::band)
  double ransac_threshold = 0.05;  // metres at 1 m, growing with depth^2 (stereo error). Default 0.05.
  int min_inliers = 12;
  int history = 5;                 // frames of motion consistency for the weights. Default 5.
  double weight_scale = 2.0;       // residual (in units of the threshold) at which the weight halves
  double redetect_fraction = 0.6;  // re-detect when tracks < this fraction of the target
  // Reprojection refinement after RANSAC (see above): iterations (0 = Horn's motion as it is) and
  // the Huber threshold in pixels. Defaults 10, 1.0.
  int refine_iterations = 10;
  double refine_huber_px = 1.0;
  // The previous frame's motion as a check (the paper's step 10): a motion that differs from it
  // by more than this translation (metres) or rotation (radians) per frame is estimated again
  // from the correspondences that agree with the previous motion. Defaults 0.25 m (a car at
  // 10 Hz: 25 m/s^2) and 0.15 rad (the end of a 9 m fillet at 10 m/s: the yaw rate drops by
  // 64 deg/s from one frame to the next).
  double max_motion_change_m = 0.25;
  double max_rotation_change = 0.15;
};

// FAST with bucketing: at most `per_window` corners per window (the strongest), and each window's
// threshold adapted towards the wanted count. `thresholds` (cols x rows) is read and updated.
std::vector<Eigen::Vector2f> DetectBucketed(const ImageU8& grey, const BucketingOptions& options,
                                            std::vector<int>* thresholds, const std::vector<Eigen::Vector2f>& existing = {});

struct StereoMatch {
  bool ok = false;
  double disparity = 0;     // sub-pixel
  Eigen::Vector3d point;    // left camera frame
};
// Matches a left pixel along the same row of the right image and triangulates it.
StereoMatch MatchAndTriangulate(const ImageU8& left, const ImageU8& right, const StereoCamera& cam, float u, float v,
                                const StereoVoOptions& options);

struct StereoVoStep {
  SE3d T_prev_cur;                                 // motion of the left camera, t-1 <- t
  SE3d T_world_cur;                                // accumulated
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Identity();
  int tracked = 0, inliers = 0, features = 0;      // features after re-detection
  bool ok = false;                                 // false: too few inliers (the motion is the prediction)
  bool first = false;
  bool prior_check = false;  // the motion disagreed with the previous one and was estimated again
};

class StereoVo {
 public:
  StereoVo(const StereoCamera& camera, const StereoVoOptions& options = {}, const SE3d& T_world_first = SE3d());
  // Processes one rectified pair (grey, the camera's size).
  Result<StereoVoStep> Track(const ImageU8& left, const ImageU8& right);
  const std::vector<int>& thresholds() const { return thresholds_; }

 private:
  struct Feature {
    Eigen::Vector2f uv;
    Eigen::Vector3d point;          // at the current frame (left camera)
    double disparity = 0;           // of `point`, pixels
    bool has_point = false;
    std::deque<double> residuals;   // motion-consistency residuals of the last frames
    double weight = 1;
  };
  void Redetect(const ImageU8& left, const ImageU8& right);
  // One stereo observation of an inlier: the pixel in the left image and the disparity.
  struct Observation {
    Eigen::Vector2d uv;
    double disparity = 0;
  };
  struct Estimate {
    SE3d motion;  // T_prev_cur
    int inliers = 0;
    Eigen::Matrix<double, 6, 6> covariance;
  };
  // RANSAC + Horn over the correspondences (those of `subset` when it is not empty), refined on
  // the inliers by reprojection. nullopt when RANSAC finds no motion.
  std::optional<Estimate> EstimateMotion(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                                         const std::vector<Observation>& src_obs,
                                         const std::vector<Observation>& dst_obs, const std::vector<double>& thresholds,
                                         const std::vector<double>& weights, const std::vector<uint8_t>& subset) const;
  // How far two motions differ, in units of the allowed change per frame (> 1: too far).
  double MotionChange(const SE3d& a, const SE3d& b) const;
  // Gauss-Newton on the reprojection error both ways; `T_prev_cur` is refined in place. Returns
  // the Hessian (for the covariance) and the residuals' mean square through `mean_square`.
  Eigen::Matrix<double, 6, 6> RefineReprojection(const std::vector<Eigen::Vector3d>& cur_points,
                                                 const std::vector<Eigen::Vector3d>& prev_points,
                                                 const std::vector<Observation>& cur_obs,
                                                 const std::vector<Observation>& prev_obs, SE3d* T_prev_cur,
                                                 double* mean_square) const;

  StereoCamera cam_;
  StereoVoOptions o_;
  SE3d T_world_;
  SE3d last_motion_;
  bool has_last_motion_ = false;
  std::vector<int> thresholds_;
  std::vector<Feature> features_;
  ImageU8 prev_left_;
  bool started_ = false;
};

}  // namespace spheremap::localizer
