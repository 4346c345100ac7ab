#include "localizer/mapping/build_gt.h"

#include <chrono>
#include <thread>
#include "core/image_io.h"

namespace spheremap::localizer {

namespace {
struct Prepared {
  Status status;
  SphereHeader header;
  std::vector<mapstore::EncodedBlob> blobs;
};

Prepared PrepareFrame(const Run& run, const RunFrame& f, const BuildGtOptions& o) {
  Prepared p;
  auto rgb = LoadRgb(f.rgb);
  if (!rgb.ok()) return {rgb.status(), {}, {}};
  if (f.depth.empty()) return {absl::InvalidArgumentError("frame " + f.rgb.string() + " has no depth"), {}, {}};
  auto depth = LoadDepth(f.depth, run.intrinsics.depth_scale);
  if (!depth.ok()) return {depth.status(), {}, {}};
  auto prepared = PrepareReference(*rgb, *depth, run.intrinsics.camera, o.reference);
  if (!prepared.ok()) return {prepared.status(), {}, {}};
  auto blobs = EncodeReference(*prepared, o.encode);
  if (!blobs.ok()) return {blobs.status(), {}, {}};
  p.blobs = std::move(*blobs);
  p.header.pose = *f.ground_truth;
  p.header.stamp = f.stamp;
  p.header.camera = run.intrinsics.camera;
  p.header.num_levels = o.reference.levels;
  p.header.provenance = "build-gt " + f.rgb.lexically_relative(run.dir).string();
  return p;
}
}  // namespace

Result<BuildGtSummary> BuildMapFromGroundTruth(const Run& run, mapstore::MapStore& store, const BuildGtOptions& o,
                                               const Progress& progress) {
  const auto t0 = std::chrono::steady_clock::now();
  if (!run.has_ground_truth) return absl::InvalidArgumentError(run.dir.string() + " has no groundtruth.txt");
  if (o.stride < 1 || o.batch_size < 1 || o.threads < 1) return absl::InvalidArgumentError("stride, batch and threads must be >= 1");
  // Frames to use.
  std::vector<const RunFrame*> frames;
  const Pose* last = nullptr;
  for (size_t i = 0; i < run.frames.size(); i += o.stride) {
    const RunFrame& f = run.frames[i];
    if (!f.ground_truth) continue;
    if (last && o.min_spacing > 0 && (f.ground_truth->translation - last->translation).norm() < o.min_spacing) continue;
    frames.push_back(&f);
    last = &*f.ground_truth;
  }
  if (frames.empty()) return absl::InvalidArgumentError(run.dir.string() + ": no frame has a ground-truth pose");
  BuildGtSummary summary;
  SphereId prev_id = kInvalidSphereId;
  Pose prev_pose;
  for (size_t start = 0; start < frames.size(); start += o.batch_size) {
    const size_t end = std::min(frames.size(), start + o.batch_size);
    std::vector<Prepared> prepared(end - start);
    std::atomic<size_t> next{start};
    auto work = [&] {
      for (size_t i = next++; i < end; i = next++) prepared[i - start] = PrepareFrame(run, *frames[i], o);
    };
    std::vector<std::thread> pool;
    for (int t = 1; t < o.threads; ++t) pool.emplace_back(work);
    work();
    for (auto& t : pool) t.join();
    mapstore::WriteBatch batch;
    for (auto& p : prepared) {
      if (!p.status.ok()) return p.status;
      for (const auto& b : p.blobs) summary.bytes += static_cast<int64_t>(b.bytes.size());
      batch.PutSphere(p.header, p.blobs);
    }
    SM_ASSIGN_OR_RETURN(mapstore::WriteResult written, store.Write(batch));
    // Odometry edges with the known relative poses, in a second batch (they need the ids).
    mapstore::WriteBatch edges;
    for (size_t i = 0; i < written.sphere_ids.size(); ++i) {
      const Pose& pose = prepared[i].header.pose;
      if (prev_id != kInvalidSphereId) {
        Edge e;
        e.from = prev_id;
        e.to = written.sphere_ids[i];
        e.kind = EdgeKind::kOdometry;
        e.from_T_to = prev_pose.Inverse() * pose;
        e.information = Eigen::Matrix<double, 6, 6>::Identity() * 1e6;  // known poses: near-exact
        edges.PutEdge(e);
      }
      prev_id = written.sphere_ids[i];
      prev_pose = pose;
    }
    if (!edges.empty()) SM_RETURN_IF_ERROR(store.Write(edges).status());
    summary.spheres += static_cast<int>(written.sphere_ids.size());
    summary.edges += static_cast<int>(edges.edges().size());
    if (progress) progress("build-gt", static_cast<int>(end), static_cast<int>(frames.size()));
  }
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return summary;
}

}  // namespace spheremap::localizer
