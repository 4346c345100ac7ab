#include "synthetic_street.h"

#include "localizer/reference.h"
#include "localizer/synth/world.h"
#include "mapstore/codec.h"
#include "mapstore/map_store.h"

namespace spheremap::testing {

Status WriteSyntheticStreet(const std::filesystem::path& path, const SyntheticStreet& s) {
  const auto world = localizer::synth::World::Generate({});
  mapstore::Options o;
  o.tile_size = s.tile_size;
  SM_ASSIGN_OR_RETURN(auto store, mapstore::MapStore::Open(o, path));
  const CameraModel cam = CameraModel::Equirectangular(s.width, s.width / 2);
  mapstore::WriteBatch b;
  for (int i = 0; i < s.spheres; ++i) {
    const Pose pose = world->VehiclePose(10.0 + s.spacing_m * i, 3.0, 2.2);
    localizer::synth::RenderOptions ro;
    ro.threads = 2;
    auto img = world->Render(pose, cam, ro);
    localizer::ReferenceOptions po;
    po.salient_points = s.salient_points;
    SM_ASSIGN_OR_RETURN(auto prepared, localizer::PrepareReference(img.rgb, img.depth, cam, po));
    SphereHeader h;
    h.id = i + 1;
    h.pose = pose;
    h.camera = cam;
    h.num_levels = static_cast<int>(prepared.levels.size());
    h.provenance = "test/" + std::to_string(i);
    SM_ASSIGN_OR_RETURN(std::vector<mapstore::EncodedBlob> blobs, localizer::EncodeReference(prepared));
    if (s.rgb) {
      bool has_rgb = false;
      for (const auto& bl : blobs) has_rgb = has_rgb || bl.channel == Channel::kRgb;
      if (!has_rgb) {
        SM_ASSIGN_OR_RETURN(std::string rgb, mapstore::EncodeImage(img.rgb));
        blobs.push_back({Channel::kRgb, 0, std::move(rgb)});
      }
    }
    b.PutSphere(h, blobs);
    if (i > 0) {
      Edge e;
      e.from = i;
      e.to = i + 1;
      b.PutEdge(e);
    }
  }
  if (s.loop_closure && s.spheres > 1) {
    Edge loop;
    loop.from = s.spheres;
    loop.to = 1;
    loop.kind = EdgeKind::kLoopClosure;
    b.PutEdge(loop);
  }
  return store->Write(b).status();
}

}  // namespace spheremap::testing
