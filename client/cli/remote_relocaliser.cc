#include "remote_relocaliser.h"

#include <chrono>

#include "localizer/reference.h"

namespace spheremap::cli {

RemoteRelocaliser::RemoteRelocaliser(client::MapClient& client, localizer::places::MapRelocaliseOptions options)
    : client_(client),
      options_(std::move(options)),
      verifier_([&client](SphereId id) -> Result<localizer::places::CandidateVerifier::LoadedSphere> {
        SM_ASSIGN_OR_RETURN(client::RemoteSphere s, client.GetSphere(id));
        localizer::places::CandidateVerifier::LoadedSphere out;
        SM_ASSIGN_OR_RETURN(out.prepared, localizer::DecodePreparedSphere(s.header, s.blobs));
        out.T_world_sphere = localizer::SE3d::FromPose(s.header.pose);
        return out;
      }) {}

Result<localizer::places::MapRelocaliseResult> RemoteRelocaliser::Relocalise(const std::string& encoded,
                                                                             const ImageU8& image,
                                                                             const CameraModel& camera,
                                                                             const std::optional<Eigen::Vector3d>& prior,
                                                                             double prior_radius) {
  const auto t0 = std::chrono::steady_clock::now();
  SM_ASSIGN_OR_RETURN(auto remote,
                      client_.Relocalise(encoded, options_.query.k, prior ? &*prior : nullptr, prior ? prior_radius : 0, &camera));
  localizer::places::MapRelocaliseResult res;
  res.place_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  for (const auto& c : remote) {
    localizer::places::PlaceCandidate pc;
    pc.sphere = c.sphere;
    pc.score = c.score;
    pc.yaw = c.yaw;
    pc.by_signature = c.by_signature;
    pc.position = c.position.cast<float>();
    pc.viewpoint = c.viewpoint.cast<float>();
    pc.group = c.group;
    res.candidates.push_back(std::move(pc));
  }
  SM_RETURN_IF_ERROR(verifier_.Verify(image, camera, options_, &res));
  return res;
}

}  // namespace spheremap::cli
