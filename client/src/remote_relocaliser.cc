#include "client/remote_relocaliser.h"

#include <chrono>
#include <map>
#include <memory>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/image_io.h"
#include "localizer/reference.h"

namespace spheremap::client {

localizer::places::CandidateVerifier::Loader RemoteSphereLoader(MapClient& client) {
  return [&client](SphereId id) -> Result<localizer::places::CandidateVerifier::LoadedSphere> {
    SM_ASSIGN_OR_RETURN(RemoteSphere s, client.GetSphere(id));
    localizer::places::CandidateVerifier::LoadedSphere out;
    SM_ASSIGN_OR_RETURN(out.prepared, localizer::DecodePreparedSphere(s.header, s.blobs));
    out.T_world_sphere = SE3d::FromPose(s.header.pose);
    return out;
  };
}

namespace {

// A frame whose caller has no encoded bytes, as PNG (fast compression: it only travels).
Result<std::string> EncodePng(const ImageU8& image) {
  if (image.empty() || (image.channels != 1 && image.channels != 3)) {
    return absl::InvalidArgumentError("relocalise: the frame is not a grey or RGB image");
  }
  cv::Mat m(image.height, image.width, image.channels == 3 ? CV_8UC3 : CV_8UC1, const_cast<uint8_t*>(image.data.data()));
  cv::Mat bgr;
  if (image.channels == 3) cv::cvtColor(m, bgr, cv::COLOR_RGB2BGR);
  std::vector<uint8_t> buf;
  if (!cv::imencode(".png", image.channels == 3 ? bgr : m, buf, {cv::IMWRITE_PNG_COMPRESSION, 1})) {
    return absl::InternalError("relocalise: the frame could not be encoded as PNG");
  }
  return std::string(buf.begin(), buf.end());
}

}  // namespace

localizer::places::SequenceMapAccess RemoteSequenceMap(MapClient& client) {
  localizer::places::SequenceMapAccess m;
  m.rank = [&client](FrameView image,
                     const localizer::places::PlaceQueryOptions& q) -> Result<std::vector<localizer::places::PlaceCandidate>> {
    std::string png;
    if (image.encoded.empty()) {
      SM_ASSIGN_OR_RETURN(png, EncodePng(image.rgb));
    }
    const CameraModel* camera = q.camera ? &*q.camera : nullptr;
    return client.RankPlaces(image.encoded.empty() ? std::string_view(png) : image.encoded, q.k,
                             q.prior ? &*q.prior : nullptr, q.prior ? q.prior_radius : 0, camera);
  };
  auto poses = std::make_shared<std::map<SphereId, SE3d>>();
  m.sphere_pose = [&client, poses](SphereId id) -> Result<SE3d> {
    auto it = poses->find(id);
    if (it != poses->end()) return it->second;
    // A level no sphere has: the header alone.
    SphereSelection header_only;
    header_only.channels = {Channel::kIntensity};
    header_only.level = 15;
    SM_ASSIGN_OR_RETURN(RemoteSphere s, client.GetSphere(id, header_only));
    return poses->emplace(id, SE3d::FromPose(s.header.pose)).first->second;
  };
  m.nearest = [&client](const Eigen::Vector3d& p, int k) -> Result<std::vector<localizer::places::NearestSphere>> {
    SM_ASSIGN_OR_RETURN(std::vector<mapstore::Neighbor> n, client.QueryNearest(p, k));
    return localizer::places::ToNearestSpheres(n);
  };
  m.load = RemoteSphereLoader(client);
  return m;
}

RemoteRelocaliser::RemoteRelocaliser(MapClient& client, localizer::places::MapRelocaliseOptions options)
    : client_(client), options_(std::move(options)), map_(RemoteSequenceMap(client)), verifier_(map_.load) {}

Result<localizer::places::MapRelocaliseResult> RemoteRelocaliser::Relocalise(FrameView image,
                                                                             const CameraModel& camera,
                                                                             const std::optional<Eigen::Vector3d>& prior,
                                                                             double prior_radius) {
  SM_RETURN_IF_ERROR(localizer::places::CheckPinholeQuery(image.rgb, camera));  // before the request
  const auto t0 = std::chrono::steady_clock::now();
  localizer::places::PlaceQueryOptions q = options_.query;
  q.camera = camera;
  q.prior = prior;
  if (prior) q.prior_radius = prior_radius;
  localizer::places::MapRelocaliseResult res;
  SM_ASSIGN_OR_RETURN(res.candidates, map_.rank(image, q));
  res.place_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  SM_RETURN_IF_ERROR(localizer::places::PutCandidatesAhead(map_.sphere_pose, map_.nearest, options_, &res.candidates));
  SM_RETURN_IF_ERROR(verifier_.Verify(image, camera, options_, &res));
  return res;
}

}  // namespace spheremap::client
