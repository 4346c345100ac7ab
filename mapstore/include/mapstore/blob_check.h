#pragma once
// The full check of one stored blob against the sphere it belongs to: the blob is decoded (every
// codec's own checks run) and its size compared with the sphere's camera at the blob's level. A
// blob that passes can be read by every reader without error; one that fails is never stored
// (MapStore::Write runs this on every blob of a batch unless Options::validate_blobs is off) and is
// what `spheremap check` reports in a file.
//
//   Channel        level                 size that must match
//   rgb, intensity 0..num_levels-1       camera.AtLevel(level)
//   depth          0..num_levels-1       camera.AtLevel(level)
//   saliency       0..num_levels-1       camera.AtLevel(level) (indices inside the image)
//   salient_points the points' own level camera.AtLevel(level)
//                  (< num_levels)
// Thread-safety: reentrant.

#include "core/status.h"
#include "mapstore/map_store.h"

namespace spheremap::mapstore {

// InvalidArgument naming the channel and level when the blob does not decode or does not fit.
Status CheckSphereBlob(const SphereHeader& sphere, const EncodedBlob& blob);

// The header's own limits for a sphere that holds blobs: the camera at most kMaxBlobPixels.
Status CheckSphereCamera(const SphereHeader& sphere);

}  // namespace spheremap::mapstore
