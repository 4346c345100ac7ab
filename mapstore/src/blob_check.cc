#include "mapstore/blob_check.h"

#include <string>

#include "mapstore/blob.h"
#include "mapstore/codec.h"

namespace spheremap::mapstore {
namespace {

Status SizeMatches(const std::string& who, int width, int height, const CameraModel& camera) {
  if (width != camera.width || height != camera.height) {
    return absl::InvalidArgumentError(who + " is " + std::to_string(width) + "x" + std::to_string(height) +
                                      ", the camera at its level is " + std::to_string(camera.width) + "x" +
                                      std::to_string(camera.height));
  }
  return absl::OkStatus();
}

Status Wrap(const std::string& who, const Status& st) {
  if (st.ok()) return st;
  return absl::InvalidArgumentError(who + ": " + std::string(st.message()));
}

}  // namespace

Status CheckSphereCamera(const SphereHeader& sphere) {
  const CameraModel& c = sphere.camera;
  if (!c.IsValid()) return absl::InvalidArgumentError("invalid camera model");
  if (uint64_t(c.width) > kMaxBlobSide || uint64_t(c.height) > kMaxBlobSide ||
      uint64_t(c.width) * uint64_t(c.height) > kMaxBlobPixels) {
    return absl::InvalidArgumentError("camera of " + std::to_string(c.width) + "x" + std::to_string(c.height) +
                                      " is over the blob caps (" + std::to_string(kMaxBlobSide) + " a side, " +
                                      std::to_string(kMaxBlobPixels) + " pixels)");
  }
  if (sphere.num_levels < 1 || sphere.num_levels > 16) return absl::InvalidArgumentError("num_levels must be in 1..16");
  const CameraModel top = c.AtLevel(sphere.num_levels - 1);
  if (top.width < 1 || top.height < 1) {
    return absl::InvalidArgumentError(std::to_string(sphere.num_levels) + " levels of a " + std::to_string(c.width) +
                                      "x" + std::to_string(c.height) + " camera leave an empty level");
  }
  return absl::OkStatus();
}

Status CheckSphereBlob(const SphereHeader& sphere, const EncodedBlob& blob) {
  const std::string who = std::string(ChannelName(blob.channel)) + " blob of level " + std::to_string(blob.level);
  if (blob.level < 0 || blob.level >= sphere.num_levels) return absl::InvalidArgumentError(who + ": level out of range");
  BlobHeader h;
  std::string_view payload;
  SM_RETURN_IF_ERROR(Wrap(who, ParseBlob(blob.bytes, &h, &payload)));
  if (h.channel != blob.channel) return absl::InvalidArgumentError(who + ": the blob's header holds another channel");
  const CameraModel camera = sphere.camera.AtLevel(blob.level);
  switch (blob.channel) {
    case Channel::kRgb:
    case Channel::kIntensity: {
      Result<ImageU8> img = DecodeImage(blob.bytes);
      SM_RETURN_IF_ERROR(Wrap(who, img.status()));
      return SizeMatches(who, img->width, img->height, camera);
    }
    case Channel::kDepth: {
      Result<ImageF> depth = DecodeDepth(blob.bytes);
      SM_RETURN_IF_ERROR(Wrap(who, depth.status()));
      return SizeMatches(who, depth->width, depth->height, camera);
    }
    case Channel::kSaliency: {
      SM_RETURN_IF_ERROR(SizeMatches(who, int(h.width), int(h.height), camera));
      return Wrap(who, DecodeSaliency(blob.bytes).status());  // indices checked against width x height
    }
    case Channel::kSalientPoints: {
      Result<SalientPoints> points = DecodeSalientPoints(blob.bytes);
      SM_RETURN_IF_ERROR(Wrap(who, points.status()));
      if (points->level < 0 || points->level >= sphere.num_levels) {
        return absl::InvalidArgumentError(who + ": the points refer to level " + std::to_string(points->level) +
                                          ", the sphere has " + std::to_string(sphere.num_levels));
      }
      if (points->level != blob.level) {
        return absl::InvalidArgumentError(who + ": the points of level " + std::to_string(points->level) +
                                          " are stored as level " + std::to_string(blob.level));
      }
      return SizeMatches(who, points->width, points->height, sphere.camera.AtLevel(points->level));
    }
  }
  return absl::InvalidArgumentError(who + ": unknown channel");
}

}  // namespace spheremap::mapstore
