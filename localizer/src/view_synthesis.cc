#include "localizer/view_synthesis.h"

#include <cmath>

namespace spheremap::localizer {

Result<RenderedView> RenderView(const std::vector<ViewSource>& sources, const CameraModel& camera,
                                const SE3d& T_world_camera, const RenderViewOptions& o) {
  if (!camera.IsValid()) return absl::InvalidArgumentError("render: invalid camera");
  if (sources.empty()) return absl::InvalidArgumentError("render: no source sphere");
  const int W = camera.width, H = camera.height;
  RenderedView out;
  out.rgb = ImageU8(W, H, 3);
  out.depth = ImageF(W, H, 1);
  // Z-buffer of the source being drawn (range from the camera); a source only writes pixels no
  // earlier source filled.
  std::vector<float> zbuf(static_cast<size_t>(W) * H);
  std::vector<uint8_t> done(static_cast<size_t>(W) * H, 0);
  const bool pinhole = camera.kind == CameraKind::kPinhole;
  const double focal = pinhole ? 0.5 * (camera.fx + camera.fy) : W / (2 * M_PI);
  int filled_total = 0;
  for (const ViewSource& src : sources) {
    if (!src.sphere || src.sphere->levels.empty()) return absl::InvalidArgumentError("render: source without levels");
    const PreparedSphere& s = *src.sphere;
    const ReferenceLevel& l0 = s.levels[0];
    if (s.rgb.width != l0.camera.width || s.rgb.height != l0.camera.height || s.rgb.channels != 3) {
      return absl::InvalidArgumentError("render: source sphere has no level-0 RGB (map built without keep_rgb)");
    }
    if (l0.depth.width != l0.camera.width || l0.depth.height != l0.camera.height) {
      return absl::InvalidArgumentError("render: source depth does not match its camera");
    }
    const SE3d T_cam_src = T_world_camera.inverse() * src.T_world_sphere;
    const Eigen::Matrix3f R = T_cam_src.unit_quaternion().toRotationMatrix().cast<float>();
    const Eigen::Vector3f t = T_cam_src.translation().cast<float>();
    // Angular size of one source pixel (equirectangular: 2 pi / W; pinhole: 1 / f).
    const double src_pixel_angle =
        l0.camera.kind == CameraKind::kEquirectangular ? 2 * M_PI / l0.camera.width : 2.0 / (l0.camera.fx + l0.camera.fy);
    std::fill(zbuf.begin(), zbuf.end(), std::numeric_limits<float>::infinity());
    std::vector<int> written;  // pixels this source wrote
    const int SW = l0.camera.width, SH = l0.camera.height;
    for (int y = 0; y < SH; ++y) {
      for (int x = 0; x < SW; ++x) {
        const float d = l0.depth.at(x, y);
        if (!(d > 0)) continue;
        const Eigen::Vector3f P = R * l0.camera.Unproject(x, y, d).cast<float>() + t;
        double u, v;
        if (!camera.Project(P.cast<double>(), &u, &v)) continue;
        const float range = P.norm();
        const float depth_here = pinhole ? P.z() : range;
        // Footprint: the source pixel's extent (d * angle, widened on oblique surfaces by at most
        // the splat limit) seen from the camera at `range`.
        const double footprint = focal * d * src_pixel_angle / std::max(1e-3f, pinhole ? P.z() : range);
        const int r = std::min(o.max_splat_radius, static_cast<int>(std::floor(0.5 * footprint + 0.5)));
        const int cu = static_cast<int>(std::lround(u)), cv = static_cast<int>(std::lround(v));
        for (int dv = -r; dv <= r; ++dv) {
          const int py = cv + dv;
          if (py < 0 || py >= H) continue;
          for (int du = -r; du <= r; ++du) {
            int px = cu + du;
            if (!pinhole) px = ((px % W) + W) % W;
            if (px < 0 || px >= W) continue;
            const size_t i = static_cast<size_t>(py) * W + px;
            if (done[i]) continue;
            if (range < zbuf[i] * (1 - o.depth_tolerance) || (range < zbuf[i] && (du == 0 && dv == 0))) {
              if (zbuf[i] == std::numeric_limits<float>::infinity()) written.push_back(static_cast<int>(i));
              zbuf[i] = range;
              out.depth.data[i] = depth_here;
              for (int c = 0; c < 3; ++c) out.rgb.data[i * 3 + c] = s.rgb.at(x, y, c);
            }
          }
        }
      }
    }
    for (int i : written) done[i] = 1;
    out.filled.push_back(static_cast<int>(written.size()));
    filled_total += static_cast<int>(written.size());
  }
  out.coverage = static_cast<double>(filled_total) / (static_cast<double>(W) * H);
  return out;
}

Result<RenderedView> RenderViewFromMap(mapstore::MapStore& store, const CameraModel& camera, const SE3d& T_world_camera,
                                       int spheres, double max_distance, std::vector<SphereId>* used,
                                       const RenderViewOptions& options) {
  if (spheres < 1 || spheres > 8) return absl::InvalidArgumentError("render: spheres must be in 1..8");
  if (!T_world_camera.translation().allFinite() || !T_world_camera.unit_quaternion().coeffs().allFinite()) {
    return absl::InvalidArgumentError("render: non-finite pose");
  }
  SM_ASSIGN_OR_RETURN(auto near, store.Nearest(T_world_camera.translation(), spheres, max_distance));
  if (near.empty()) {
    return absl::NotFoundError("render: no sphere within " + std::to_string(max_distance) + " m of the camera");
  }
  std::vector<PreparedSphere> prepared;
  std::vector<ViewSource> sources;
  prepared.reserve(near.size());
  for (const auto& n : near) {
    SM_ASSIGN_OR_RETURN(PreparedSphere p, ReadPreparedSphere(store, n.header.id));
    prepared.push_back(std::move(p));
    sources.push_back({&prepared.back(), SE3d::FromPose(n.header.pose)});
    if (used) used->push_back(n.header.id);
  }
  return RenderView(sources, camera, T_world_camera, options);
}

}  // namespace spheremap::localizer
