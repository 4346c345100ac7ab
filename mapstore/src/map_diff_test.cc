#include "mapstore/map_diff.h"

#include <gtest/gtest.h>

#include "mapstore/codec.h"
#include "matchers.h"

namespace spheremap::mapstore {
namespace {

std::vector<EncodedBlob> Blobs(uint8_t seed) {
  ImageU8 img(32, 16, 1);
  for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = uint8_t(i * 5 + seed);
  return {{Channel::kIntensity, 0, *EncodeImage(img)}, {Channel::kDepth, 0, *EncodeDepth(ImageF(32, 16, 1, 4.0f))}};
}

// Spheres every 5 m along x from x0 (tile size 50: x in [0, 50) is tile 0, [50, 100) tile 1),
// chained by odometry edges; `seed` changes their pixels.
std::unique_ptr<MapStore> Street(double x0, double x1, uint8_t seed, double tile = 50) {
  Options o;
  o.tile_size = tile;
  auto store = *MapStore::Open(o, kInMemoryPath);
  WriteBatch b;
  SphereId id = 1;
  for (double x = x0; x < x1; x += 5, ++id) {
    SphereHeader h;
    h.id = id;
    h.pose.translation = {x, 1, 2};
    h.camera = CameraModel::Equirectangular(32, 16);
    b.PutSphere(h, Blobs(seed));
    if (id > 1) {
      Edge e;
      e.from = id - 1;
      e.to = id;
      e.from_T_to.translation = {5, 0, 0};
      b.PutEdge(e);
    }
  }
  EXPECT_TRUE(store->Write(b).ok());
  return store;
}

TEST(MapDiff, TileByTileAndApplyAsOneRevision) {
  auto old_map = Street(2, 100, 1);                // tiles 0 and 1
  auto new_map = Street(2, 150, 1);                // the same pixels in tile 0, ...
  // ... tile 1 re-mapped (other pixels) and tile 2 newly mapped.
  {
    WriteBatch b;
    for (SphereId id = 11; id <= 30; ++id) {
      auto h = new_map->GetSphereHeader(id);
      ASSERT_TRUE(h.ok());
      SphereHeader hh = *h;
      b.PutSphere(hh, Blobs(9));
    }
    ASSERT_TRUE(new_map->Write(b).ok());
  }
  ASSERT_OK_AND_ASSIGN(auto diff, DiffMaps(*old_map, *new_map));
  ASSERT_EQ(diff.size(), 3u);
  EXPECT_EQ(diff[0].change, TileChange::kSame);
  EXPECT_EQ(diff[1].change, TileChange::kChanged);
  EXPECT_EQ(diff[2].change, TileChange::kOnlyNew);
  EXPECT_EQ(diff[1].old_spheres, 10);
  EXPECT_EQ(diff[2].new_spheres, 10);
  ASSERT_OK_AND_ASSIGN(MapInfo before, old_map->GetMapInfo());
  ASSERT_OK_AND_ASSIGN(ApplyReport r, ApplyNewTiles(*old_map, *new_map, diff));
  EXPECT_EQ(r.tiles, 2);
  EXPECT_EQ(r.spheres_removed, 10);
  EXPECT_EQ(r.spheres_added, 20);
  EXPECT_EQ(r.revision, before.revision + 1);  // one transaction
  ASSERT_OK_AND_ASSIGN(MapInfo after, old_map->GetMapInfo());
  EXPECT_EQ(after.sphere_count, 30);
  // Now the old map holds what the new one has, tile by tile (under fresh ids: the content hash
  // covers the ids, so the tiles still differ by hash).
  ASSERT_OK_AND_ASSIGN(auto again, DiffMaps(*old_map, *new_map));
  ASSERT_EQ(again.size(), 3u);
  for (const auto& d : again) EXPECT_EQ(d.old_spheres, d.new_spheres) << d.key.tx;
  ASSERT_OK_AND_ASSIGN(auto near, old_map->Nearest({52, 1, 2}, 1));
  ASSERT_EQ(near.size(), 1u);
  ASSERT_OK_AND_ASSIGN(std::string got, old_map->GetBlob(near[0].header.id, Channel::kIntensity, 0));
  EXPECT_EQ(got, Blobs(9)[0].bytes);  // the re-mapped pixels
  // The graph stays connected across the seam at x = 50.
  ASSERT_OK_AND_ASSIGN(Graph g, old_map->GraphInBox(Box3()));
  int external = 0;
  for (const Edge& e : g.edges) external += e.kind == EdgeKind::kExternal;
  EXPECT_GE(external, 1);
  EXPECT_EQ(static_cast<int>(g.edges.size()), 9 + 19 + external);
}

TEST(MapDiff, NothingToApplyAndMismatchedTiles) {
  auto a = Street(2, 60, 1), b = Street(2, 60, 1);
  ASSERT_OK_AND_ASSIGN(auto diff, DiffMaps(*a, *b));
  for (const auto& d : diff) EXPECT_EQ(d.change, TileChange::kSame);
  ASSERT_OK_AND_ASSIGN(MapInfo before, a->GetMapInfo());
  ASSERT_OK_AND_ASSIGN(ApplyReport r, ApplyNewTiles(*a, *b, diff));
  EXPECT_EQ(r.tiles, 0);
  EXPECT_EQ(r.revision, before.revision);
  auto c = Street(2, 60, 1, 20);
  EXPECT_THAT(DiffMaps(*a, *c).status(), ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "tile sizes"));
}

}  // namespace
}  // namespace spheremap::mapstore
