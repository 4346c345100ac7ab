#include "localizer/places/place_training.h"

#include <chrono>
#include <map>

#include <opencv2/imgproc.hpp>

#include "localizer/places/view_signature.h"
#include "localizer/reference.h"
#include "localizer/view_synthesis.h"

namespace spheremap::localizer::places {
namespace {

struct Group {
  std::vector<TileInfo> tiles;
  std::vector<SphereHeader> spheres;
};

bool SameTiles(const std::vector<TileStamp>& stored, const std::vector<TileInfo>& now) {
  if (stored.size() != now.size()) return false;
  for (size_t i = 0; i < now.size(); ++i) {
    if (stored[i].tile.tx != now[i].key.tx || stored[i].tile.ty != now[i].key.ty ||
        stored[i].content_hash != now[i].content_hash || stored[i].spheres != now[i].sphere_count) {
      return false;
    }
  }
  return true;
}

// Per sphere: its view source and, when every sphere has all `offsets` synthesised panoramas,
// those (else the source alone, for every sphere).
std::vector<std::vector<const ImageU8*>> Viewpoints(const std::vector<ImageU8>& sources,
                                                    const std::vector<std::vector<ImageU8>>& synthesised, size_t offsets) {
  bool all = offsets > 0;
  for (const auto& p : synthesised) all = all && p.size() == offsets;
  std::vector<std::vector<const ImageU8*>> out(sources.size());
  for (size_t i = 0; i < sources.size(); ++i) {
    out[i].push_back(&sources[i]);
    if (all) {
      for (const ImageU8& p : synthesised[i]) out[i].push_back(&p);
    }
  }
  return out;
}

}  // namespace

std::vector<int> ClusterPlaces(const std::vector<Eigen::Vector3d>& positions, double radius, int* places) {
  std::vector<int> label(positions.size(), -1);
  std::vector<Eigen::Vector2d> centres;
  for (size_t i = 0; i < positions.size(); ++i) {
    const Eigen::Vector2d p = positions[i].head<2>();
    double best = radius;
    for (size_t c = 0; c < centres.size(); ++c) {
      const double d = (centres[c] - p).norm();
      if (d <= best) {
        best = d;
        label[i] = static_cast<int>(c);
      }
    }
    if (label[i] < 0) {
      label[i] = static_cast<int>(centres.size());
      centres.push_back(p);
    }
  }
  if (places) *places = static_cast<int>(centres.size());
  return label;
}

double YawOfWorldHeading(const Eigen::Matrix3d& R_world_sphere, double heading) {
  const Eigen::Vector3d dir(std::cos(heading), std::sin(heading), 0.0);
  const Eigen::Vector3d in_sphere = R_world_sphere.transpose() * dir;
  return std::atan2(in_sphere.x(), in_sphere.z());
}

Result<ImageU8> SphereViewSource(mapstore::MapStore& store, SphereId id, int width) {
  auto rgb = mapstore::ReadImage(store, id, Channel::kRgb, 0);
  if (!rgb.ok()) {
    if (rgb.status().code() != absl::StatusCode::kNotFound) return rgb.status();
    rgb = mapstore::ReadImage(store, id, Channel::kIntensity, 0);
    if (!rgb.ok()) return rgb.status();
  }
  return ViewSource(*rgb, width);
}

std::vector<ImageU8> OffsetSources(const ImageU8& source, const ImageF& depth, const std::vector<Eigen::Vector3d>& offsets) {
  std::vector<ImageU8> out;
  if (source.channels != 3 || depth.empty() || offsets.empty()) return out;
  PreparedSphere ps;
  ps.rgb = source;
  ReferenceLevel l0;
  l0.camera = CameraModel::Equirectangular(source.width, source.height);
  l0.depth = depth;
  while (l0.depth.width >= 2 * source.width) l0.depth = DownsampleDepth(l0.depth);
  if (l0.depth.width != source.width || l0.depth.height != source.height) {
    ImageF d(source.width, source.height, 1, 0.0f);
    cv::resize(cv::Mat(l0.depth.height, l0.depth.width, CV_32F, l0.depth.data.data()),
               cv::Mat(d.height, d.width, CV_32F, d.data.data()), cv::Size(d.width, d.height), 0, 0, cv::INTER_NEAREST);
    l0.depth = std::move(d);
  }
  ps.levels.push_back(std::move(l0));
  for (const Eigen::Vector3d& off : offsets) {
    auto r = RenderView({{&ps, SE3d()}}, ps.levels[0].camera, SE3d(Eigen::Matrix3d::Identity(), off));
    if (!r.ok()) continue;
    ImageU8 pano = std::move(r->rgb);
    for (size_t i = 0; i < r->depth.data.size(); ++i) {
      if (r->depth.data[i] > 0) continue;
      for (int c = 0; c < 3; ++c) pano.data[3 * i + c] = source.data[3 * i + c];
    }
    out.push_back(std::move(pano));
  }
  return out;
}

Status DescribeSpheres(const PlaceModel& model, const std::vector<std::vector<const ImageU8*>>& viewpoints,
                       PlaceIndex* index, int threads) {
  if (viewpoints.size() != index->spheres.size()) return absl::InvalidArgumentError("viewpoints for every sphere");
  for (const auto& v : viewpoints) {
    if (static_cast<int>(v.size()) != index->viewpoints) {
      return absl::InvalidArgumentError("every sphere needs index->viewpoints viewpoints");
    }
  }
  index->dim = model.dim();
  index->descriptors.assign(viewpoints.size() * index->per_sphere() * index->dim, 0.0f);
  // One sample table per source size (in practice one for the whole group).
  const size_t vps = static_cast<size_t>(index->viewpoints);
  std::vector<IndexViewRenderer> renderers;
  std::vector<std::vector<size_t>> renderer_of(viewpoints.size(), std::vector<size_t>(vps));
  for (size_t s = 0; s < viewpoints.size(); ++s) {
    for (size_t v = 0; v < vps; ++v) {
      const ImageU8& src = *viewpoints[s][v];
      size_t r = 0;
      while (r < renderers.size() && !renderers[r].fits(src)) ++r;
      if (r == renderers.size()) renderers.emplace_back(*index, src.width, src.height);
      renderer_of[s][v] = r;
    }
  }
  // Sphere by sphere: its viewpoints rendered in parallel, its ~120 views embedded in one batch
  // (8 spheres per batch ran 2x slower: their activations no longer fit the caches).
  std::vector<std::vector<ImageU8>> rendered(vps);
  std::vector<const ImageU8*> ptrs;
  for (size_t s = 0; s < viewpoints.size(); ++s) {
#pragma omp parallel for schedule(dynamic, 1) num_threads(std::max(1, threads))
    for (int v = 0; v < static_cast<int>(vps); ++v) rendered[v] = renderers[renderer_of[s][v]].Render(*viewpoints[s][v]);
    ptrs.clear();
    for (const auto& views : rendered) {
      for (const ImageU8& view : views) ptrs.push_back(&view);
    }
    SM_ASSIGN_OR_RETURN(std::vector<float> e, model.Embed(ptrs));
    std::copy(e.begin(), e.end(), index->descriptors.begin() + s * index->per_sphere() * index->dim);
  }
  const size_t n = viewpoints.size() * index->per_sphere();
  index->mean.assign(index->dim, 0.0f);
  for (size_t i = 0; i < n; ++i) {
    for (int k = 0; k < index->dim; ++k) index->mean[k] += index->descriptors[i * index->dim + k] / n;
  }
  for (size_t i = 0; i < n; ++i) CentreDescriptor(index->mean, &index->descriptors[i * index->dim]);
  return absl::OkStatus();
}

Status DescribeSignatures(const std::vector<std::vector<const ImageU8*>>& viewpoints, int yaws, float fov_deg,
                          PlaceIndex* index, int threads) {
  if (viewpoints.size() != index->spheres.size()) return absl::InvalidArgumentError("viewpoints for every sphere");
  if (yaws < 1 || yaws > 360 || !(fov_deg > 1 && fov_deg < 170)) {
    return absl::InvalidArgumentError("signatures: bad yaws or field of view");
  }
  const size_t n = viewpoints.size(), ny = static_cast<size_t>(yaws), nv = n ? viewpoints[0].size() : 0;
  for (const auto& v : viewpoints) {
    if (v.empty() || v.size() != nv) return absl::InvalidArgumentError("every sphere needs the same viewpoints");
  }
  index->signature_yaws = yaws;
  index->signature_fov_deg = fov_deg;
  index->signature_viewpoints = static_cast<int>(nv);
  index->signatures.assign(n * nv * ny * kSignatureSize, 0);
  index->signature_scales.assign(n * nv * ny, 0.0f);
  if (n == 0) return absl::OkStatus();
  std::vector<ViewSampler> samplers;  // per yaw, for sources of the first one's size
  for (size_t y = 0; y < ny; ++y) {
    ViewDirection d;
    d.yaw = 2 * M_PI * double(y) / double(ny);
    d.hfov_deg = fov_deg;
    samplers.emplace_back(d, viewpoints[0][0]->width, viewpoints[0][0]->height);
  }
#pragma omp parallel for schedule(dynamic, 1) num_threads(std::max(1, threads))
  for (size_t i = 0; i < n; ++i) {
    for (size_t v = 0; v < nv; ++v) {
      for (size_t y = 0; y < ny; ++y) {
        const size_t k = (i * nv + v) * ny + y;
        ComputeSignature(samplers[y].Render(*viewpoints[i][v]), &index->signatures[k * kSignatureSize],
                         &index->signature_scales[k]);
      }
    }
  }
  return absl::OkStatus();
}

Result<TrainPlacesReport> TrainPlaces(mapstore::MapStore& store, const TrainPlacesOptions& o, const Progress& progress) {
  if (o.group_tiles < 1 || o.index_headings < 1 || o.index_fovs_deg.empty() || o.heading_sectors < 1 ||
      !(o.place_radius > 0)) {
    return absl::InvalidArgumentError("train-places: invalid options");
  }
  const auto t0 = std::chrono::steady_clock::now();
  SM_ASSIGN_OR_RETURN(std::vector<TileInfo> tiles, store.TilesInBox());
  std::map<GroupKey, Group> groups;
  for (const TileInfo& t : tiles) {
    if (t.sphere_count == 0) continue;
    Group& g = groups[GroupOfTile(t.key, o.group_tiles)];
    g.tiles.push_back(t);
    SM_ASSIGN_OR_RETURN(std::vector<SphereHeader> s, store.SpheresOfTile(t.key));
    g.spheres.insert(g.spheres.end(), s.begin(), s.end());
  }
  if (groups.empty()) return absl::FailedPreconditionError("train-places: the map has no spheres");
  TrainPlacesReport report;
  int done = 0;
  for (auto& [key, g] : groups) {
    const auto g0 = std::chrono::steady_clock::now();
    std::sort(g.tiles.begin(), g.tiles.end(),
              [](const TileInfo& a, const TileInfo& b) { return std::tie(a.key.tx, a.key.ty) < std::tie(b.key.tx, b.key.ty); });
    std::sort(g.spheres.begin(), g.spheres.end(), [](const SphereHeader& a, const SphereHeader& b) { return a.id < b.id; });
    GroupReport gr;
    gr.name = key.Name();
    gr.spheres = static_cast<int>(g.spheres.size());
    report.spheres += gr.spheres;
    // Unchanged since the last run?
    auto stored_index = store.GetArtifact(IndexArtifact(key));
    auto stored_model = store.GetArtifact(ModelArtifact(key));
    if (!o.force && stored_index.ok() && stored_model.ok()) {
      auto idx = DeserializeIndex(*stored_index);
      if (idx.ok() && idx->group_tiles == o.group_tiles && SameTiles(idx->tiles, g.tiles)) {
        gr.unchanged = true;
        report.model_bytes += static_cast<int64_t>(stored_model->size());
        report.index_bytes += static_cast<int64_t>(stored_index->size());
        report.groups.push_back(gr);
        if (progress) progress("place groups", ++done, static_cast<int>(groups.size()));
        continue;
      }
    }
    const auto t_prepare = std::chrono::steady_clock::now();
    std::vector<ImageU8> sources;
    sources.reserve(g.spheres.size());
    bool grey = false;
    for (const SphereHeader& h : g.spheres) {
      SM_ASSIGN_OR_RETURN(ImageU8 src, SphereViewSource(store, h.id, o.source_width));
      grey = grey || src.channels == 1;
      sources.push_back(std::move(src));
    }
    // Training panoramas per class (place): its spheres' own and those synthesised beside them.
    std::vector<Eigen::Vector3d> positions;
    for (const SphereHeader& h : g.spheres) positions.push_back(h.pose.translation);
    int num_places = 0;
    const std::vector<int> place_of = ClusterPlaces(positions, o.place_radius, &num_places);
    struct ClassSource {
      const ImageU8* panorama;
      Eigen::Matrix3d R_world_sphere;
    };
    std::vector<std::vector<ClassSource>> class_sources(num_places);
    std::vector<std::vector<ImageU8>> offset_sources(g.spheres.size());
    // The panoramas the appearance signatures are also taken from (one depth read per sphere
    // for both sets of offsets).
    std::vector<std::vector<ImageU8>> signature_sources(g.spheres.size());
    const bool signatures = o.signature_yaws > 0;
    {
      // A sphere without depth has no synthesised views; a damaged depth blob is an error.
      std::vector<Status> depth_status(g.spheres.size());
#pragma omp parallel for schedule(dynamic, 1) num_threads(std::max(1, o.train.threads))
      for (size_t i = 0; i < g.spheres.size(); ++i) {
        auto depth = mapstore::ReadDepth(store, g.spheres[i].id, 0);
        if (!depth.ok()) {
          if (depth.status().code() != absl::StatusCode::kNotFound) depth_status[i] = depth.status();
          continue;
        }
        if (grey) continue;
        offset_sources[i] = OffsetSources(sources[i], *depth, o.offsets);
        if (signatures) signature_sources[i] = OffsetSources(sources[i], *depth, o.signature_offsets);
      }
      for (const Status& st : depth_status) SM_RETURN_IF_ERROR(st);
      for (size_t i = 0; i < g.spheres.size(); ++i) {
        const Eigen::Matrix3d R = g.spheres[i].pose.rotation.toRotationMatrix();
        class_sources[place_of[i]].push_back({&sources[i], R});
        for (const ImageU8& p : offset_sources[i]) class_sources[place_of[i]].push_back({&p, R});
      }
    }
    gr.prepare_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_prepare).count();
    PlaceModel model;
    std::string model_bytes;
    if (o.index_only) {
      if (!stored_model.ok()) {
        return absl::FailedPreconditionError("train-places --index-only: group " + gr.name + " has no model yet");
      }
      SM_ASSIGN_OR_RETURN(model, PlaceModel::Deserialize(*stored_model));
      model_bytes = *stored_model;
    } else if (num_places * o.heading_sectors < 2) {
      // Fewer than two classes is no classification problem: the group is left without places
      // (the report shows it untrained and undescribed).
      gr.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - g0).count();
      report.groups.push_back(gr);
      if (progress) progress("place groups", ++done, static_cast<int>(groups.size()));
      continue;
    } else {
      PlaceTrainOptions to = o.train;
      to.net.grey = grey;
      const DirectionSampling sampling = o.sampling;
      const AugmentOptions augment = o.train.augment;
      // Class = (place, sector of world heading): the views of one class look the same way.
      const int sectors = o.heading_sectors;
      ViewGenerator gen = [&class_sources, sampling, augment, sectors](int label, std::mt19937* rng) {
        const auto& cs = class_sources[label / sectors];
        const ClassSource& src = cs[std::uniform_int_distribution<size_t>(0, cs.size() - 1)(*rng)];
        ViewDirection d = SampleDirection(rng, sampling);
        const double heading = 2 * M_PI * (label % sectors + std::uniform_real_distribution<double>(0, 1)(*rng)) / sectors;
        d.yaw = YawOfWorldHeading(src.R_world_sphere, heading);
        ImageU8 v = RenderSphereView(*src.panorama, d);
        Augment(&v, rng, augment);
        return v;
      };
      Progress inner;
      if (progress) {
        inner = [&](const std::string&, int d, int t) { progress("train " + gr.name, d, t); };
      }
      SM_ASSIGN_OR_RETURN(model, PlaceModel::Train(num_places * sectors, gen, to, &gr.train, inner));
      gr.places = num_places;
      SM_ASSIGN_OR_RETURN(model_bytes, model.Serialize());
      gr.trained = true;
    }
    PlaceIndex index;
    index.group = key;
    index.group_tiles = o.group_tiles;
    for (int y = 0; y < o.index_headings; ++y) index.yaws.push_back(static_cast<float>(2 * M_PI * y / o.index_headings));
    index.fovs_deg = o.index_fovs_deg;
    for (const SphereHeader& h : g.spheres) {
      index.spheres.push_back(h.id);
      index.positions.push_back(h.pose.translation.cast<float>());
    }
    for (const TileInfo& t : g.tiles) index.tiles.push_back({t.key, t.content_hash, t.sphere_count});
    // Viewpoints described: the centre, and the offsets when every sphere has them.
    const auto viewpoints = Viewpoints(sources, offset_sources, o.index_offsets ? o.offsets.size() : 0);
    index.viewpoints = viewpoints.empty() ? 1 : static_cast<int>(viewpoints[0].size());
    if (index.viewpoints > 1) {
      for (const Eigen::Vector3d& off : o.offsets) index.viewpoint_offsets.push_back(off.cast<float>());
    }
    const auto t_describe = std::chrono::steady_clock::now();
    SM_RETURN_IF_ERROR(DescribeSpheres(model, viewpoints, &index, o.train.threads));
    if (signatures) {
      SM_RETURN_IF_ERROR(DescribeSignatures(Viewpoints(sources, signature_sources, o.signature_offsets.size()),
                                            o.signature_yaws, o.signature_fov_deg, &index, o.train.threads));
      if (index.signature_viewpoints > 1) {
        for (const Eigen::Vector3d& off : o.signature_offsets) index.signature_offsets.push_back(off.cast<float>());
      }
    }
    gr.describe_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_describe).count();
    const std::string index_bytes = SerializeIndex(index);
    // Model first: an index never refers to a model that is not there.
    if (gr.trained) SM_RETURN_IF_ERROR(store.PutArtifact(ModelArtifact(key), model_bytes));
    SM_RETURN_IF_ERROR(store.PutArtifact(IndexArtifact(key), index_bytes));
    gr.described = true;
    report.model_bytes += static_cast<int64_t>(model_bytes.size());
    report.index_bytes += static_cast<int64_t>(index_bytes.size());
    gr.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - g0).count();
    report.groups.push_back(gr);
    if (progress) progress("place groups", ++done, static_cast<int>(groups.size()));
  }
  // Groups whose tiles are all gone.
  SM_ASSIGN_OR_RETURN(std::vector<mapstore::ArtifactInfo> artifacts, store.ListArtifacts(kPlacesPrefix));
  for (const mapstore::ArtifactInfo& a : artifacts) {
    bool live = false;
    for (const auto& [key, g] : groups) live = live || a.name.rfind("places/" + key.Name() + "/", 0) == 0;
    if (!live) SM_RETURN_IF_ERROR(store.DeleteArtifacts(a.name).status());
  }
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return report;
}

}  // namespace spheremap::localizer::places
