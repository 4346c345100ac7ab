#pragma once
// Relocalisation through a server: place candidates from the map's learned place recognition
// (the Relocalise RPC), verified and refined here by dense registration against the candidate
// spheres, fetched with GetSphere and kept decoded (localizer::places::CandidateVerifier).
// Used by `spheremap relocalise --server` and by `spheremap localize --relocalise`.
// Thread-safety: one call at a time.

#include <optional>
#include <string>

#include "client/map_client.h"
#include "localizer/places/map_relocaliser.h"

namespace spheremap::cli {

class RemoteRelocaliser {
 public:
  // `client` must outlive this object.
  RemoteRelocaliser(client::MapClient& client, localizer::places::MapRelocaliseOptions options);

  // `encoded` is the image as sent (PNG/JPEG bytes), `image` the same decoded. With `prior`, only
  // spheres within `prior_radius` metres of it are candidates.
  Result<localizer::places::MapRelocaliseResult> Relocalise(const std::string& encoded, const ImageU8& image,
                                                            const CameraModel& camera,
                                                            const std::optional<Eigen::Vector3d>& prior = std::nullopt,
                                                            double prior_radius = 0);

 private:
  client::MapClient& client_;
  localizer::places::MapRelocaliseOptions options_;
  localizer::places::CandidateVerifier verifier_;
};

}  // namespace spheremap::cli
