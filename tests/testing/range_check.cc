#include "range_check.h"

#include <cmath>

namespace spheremap::localizer {

RangeAgreement CheckRangeAgreement(const ImageF& da, const Pose& Ta, const CameraModel& ca, const ImageF& db,
                                   const Pose& Tb, const CameraModel& cb, double tol, int step) {
  RangeAgreement r;
  const Pose b_from_a = Tb.Inverse() * Ta;
  for (int v = 0; v < ca.height; v += step) {
    for (int u = 0; u < ca.width; u += step) {
      const float d = da.at(u, v);
      if (!(d > 0)) continue;
      const Eigen::Vector3d p = b_from_a * ca.Unproject(u, v, d);
      double ub, vb;
      if (!cb.Project(p, &ub, &vb)) continue;
      int iu = static_cast<int>(std::lround(ub)), iv = static_cast<int>(std::lround(vb));
      if (cb.kind == CameraKind::kEquirectangular) iu = (iu % cb.width + cb.width) % cb.width;
      if (iu < 0 || iu >= cb.width || iv < 0 || iv >= cb.height) continue;
      const float dbv = db.at(iu, iv);
      if (!(dbv > 0)) continue;
      ++r.both;
      const double pred = cb.DepthOf(p);
      if (std::abs(dbv - pred) <= tol * pred) ++r.agree;
    }
  }
  return r;
}

}  // namespace spheremap::localizer
