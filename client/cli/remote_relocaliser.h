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
#include "localizer/places/sequence_relocaliser.h"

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
  localizer::places::SequenceMapAccess map_;  // sphere poses and nearest spheres (the candidates ahead)
  localizer::places::CandidateVerifier verifier_;
};

// A candidate sphere for verification, fetched with GetSphere and decoded.
localizer::places::CandidateVerifier::Loader RemoteSphereLoader(client::MapClient& client);

// The server as a sequence relocaliser's map (`spheremap localize --relocalise-frames`): frames
// ranked by the Relocalise RPC (sent as PNG, with their camera), sphere poses from GetSphere's
// headers alone (each sphere's looked up once and kept: a map revision that moves spheres needs
// a new one), nearest spheres by QueryNearest, candidate spheres by RemoteSphereLoader.
// `client` must outlive what this returns.
localizer::places::SequenceMapAccess RemoteSequenceMap(client::MapClient& client);

}  // namespace spheremap::cli
