#include "mapstore/cloud.h"

#include <fstream>

#include "mapstore/codec.h"

namespace spheremap::mapstore {

Eigen::Vector3d TileCloudOrigin(const TileInfo& tile) { return Eigen::Vector3d(tile.origin.x(), tile.origin.y(), 0); }

Status AppendSpherePoints(MapStore& store, SphereId id, const CloudOptions& o, const Eigen::Vector3d& origin,
                          PointCloud* cloud) {
  if (o.level < 0 || o.stride < 1) return absl::InvalidArgumentError("cloud: level >= 0 and stride >= 1 required");
  SM_ASSIGN_OR_RETURN(SphereHeader h, store.GetSphereHeader(id));
  if (o.level >= h.num_levels) {
    return absl::InvalidArgumentError("sphere " + std::to_string(id) + " has " + std::to_string(h.num_levels) +
                                      " levels, level " + std::to_string(o.level) + " asked");
  }
  SM_ASSIGN_OR_RETURN(ImageF depth, ReadDepth(store, id, o.level));
  const CameraModel cam = h.camera.AtLevel(o.level);
  if (depth.width != cam.width || depth.height != cam.height) {
    return absl::DataLossError("sphere " + std::to_string(id) + ": depth size differs from its camera model");
  }
  // Colour: RGB at level 0 (sampled at the level's pixel centres) or the level's intensity.
  ImageU8 colour;
  int scale = 1;
  auto rgb = ReadImage(store, id, Channel::kRgb, 0);
  if (rgb.ok()) {
    colour = std::move(*rgb);
    scale = 1 << o.level;
  } else if (absl::IsNotFound(rgb.status())) {
    SM_ASSIGN_OR_RETURN(colour, ReadImage(store, id, Channel::kIntensity, o.level));
  } else {
    return rgb.status();
  }
  const Pose T = h.pose;
  const Eigen::Matrix3d R = T.rotation.toRotationMatrix();
  const Eigen::Vector3d t = T.translation - origin;
  for (int y = 0; y < cam.height; y += o.stride) {
    for (int x = 0; x < cam.width; x += o.stride) {
      const float d = depth.at(x, y);
      if (!(d > 0) || d > o.max_range) continue;
      const Eigen::Vector3d p = R * cam.Unproject(x, y, d) + t;
      cloud->points.push_back(p.cast<float>());
      const int cx = std::min(colour.width - 1, x * scale + scale / 2), cy = std::min(colour.height - 1, y * scale + scale / 2);
      if (colour.channels == 3) {
        cloud->colours.push_back({colour.at(cx, cy, 0), colour.at(cx, cy, 1), colour.at(cx, cy, 2)});
      } else {
        const uint8_t g = colour.at(cx, cy);
        cloud->colours.push_back({g, g, g});
      }
    }
  }
  return absl::OkStatus();
}

Status WritePly(const std::filesystem::path& path, const PointCloud& c) {
  std::ofstream out(path, std::ios::binary);
  if (!out) return absl::UnavailableError("cannot write " + path.string());
  out << "ply\nformat binary_little_endian 1.0\ncomment spheremap map cloud (map frame, metres)\nelement vertex "
      << c.size() << "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\n"
      << "property uchar green\nproperty uchar blue\nend_header\n";
  for (size_t i = 0; i < c.size(); ++i) {
    out.write(reinterpret_cast<const char*>(c.points[i].data()), 12);
    out.write(reinterpret_cast<const char*>(c.colours[i].data()), 3);
  }
  return out ? absl::OkStatus() : absl::UnavailableError("write failed: " + path.string());
}

}  // namespace spheremap::mapstore
