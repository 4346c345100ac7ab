#pragma once
// Relocalisation through a server: place candidates from the map's learned place recognition
// (the RankPlaces RPC), verified and refined here by dense registration against the candidate
// spheres, fetched with GetSphere and kept decoded (localizer::places::CandidateVerifier, torch-
// free). Used by `spheremap relocalise --server` and by `spheremap localize --relocalise`.
// Thread-safety: one call at a time.

#include <optional>
#include <string>

#include "core/image_io.h"
#include "client/map_client.h"
#include "localizer/places/candidate_verifier.h"
#include "localizer/places/sequence_relocaliser.h"

namespace spheremap::client {

class RemoteRelocaliser {
 public:
  // `client` must outlive this object.
  RemoteRelocaliser(MapClient& client, localizer::places::MapRelocaliseOptions options);

  // The frame's pixels and the bytes they came in (PNG/JPEG, sent as they are; encoded as PNG
  // when the caller has none). With `prior`, only spheres within `prior_radius` metres of it are
  // candidates.
  Result<localizer::places::MapRelocaliseResult> Relocalise(FrameView image, const CameraModel& camera,
                                                            const std::optional<Eigen::Vector3d>& prior = std::nullopt,
                                                            double prior_radius = 0);

 private:
  MapClient& client_;
  localizer::places::MapRelocaliseOptions options_;
  localizer::places::SequenceMapAccess map_;  // sphere poses and nearest spheres (the candidates ahead)
  localizer::places::CandidateVerifier verifier_;
};

// A candidate sphere for verification, fetched with GetSphere and decoded.
localizer::places::CandidateVerifier::Loader RemoteSphereLoader(MapClient& client);

// The server as a sequence relocaliser's map (`spheremap localize --relocalise-frames`): frames
// ranked by the RankPlaces RPC (sent as the bytes they came in, else as PNG, with their camera),
// sphere poses from GetSphere's
// headers alone (each sphere's looked up once and kept: a map revision that moves spheres needs
// a new one), nearest spheres by QueryNearest, candidate spheres by RemoteSphereLoader.
// `client` must outlive what this returns.
localizer::places::SequenceMapAccess RemoteSequenceMap(MapClient& client);

}  // namespace spheremap::client
