#include "localizer/reference.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <iterator>
#include <numeric>
#include <random>
#include <unordered_map>

#include <Eigen/Eigenvalues>

#include "core/image.h"
#include "core/camera.h"
#include "localizer/run_io.h"
#include "core/se3.h"
#include "localizer/synth/world.h"
#include "matchers.h"
#include "mapstore/blob.h"
#include "mapstore/codec.h"

namespace spheremap::localizer {
namespace {

TEST(Pyramid, DownsampleKeepsPixelCentres) {
  // A horizontal ramp I = 2x: level-1 pixel x sits at level-0 coordinate 2x + 0.5, value 4x + 1.
  ImageU8 img(32, 8, 1);
  for (int y = 0; y < 8; ++y)
    for (int x = 0; x < 32; ++x) img.at(x, y) = uint8_t(2 * x);
  const ImageU8 half = Downsample(img, false);
  ASSERT_EQ(half.width, 16);
  for (int x = 1; x < 15; ++x) EXPECT_NEAR(half.at(x, 3), 4 * x + 1, 1) << x;
}

TEST(Pyramid, DepthDownsampleNeverMixesSurfaces) {
  ImageF d(4, 2, 1);
  d.data = {1.f, 1.f, 5.f, 0.f, 1.f, 9.f, 5.f, 5.f};
  const ImageF h = DownsampleDepth(d);
  EXPECT_EQ(h.at(0, 0), 1.f);  // median of {1, 1, 1, 9}
  EXPECT_EQ(h.at(1, 0), 5.f);  // the hole is ignored
}

Eigen::Matrix<double, 6, 6> Hessian(const std::vector<uint32_t>& pixels, const ImageU8& I, const ImageF& D,
                                    const CameraModel& cam) {
  Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
  for (uint32_t i : pixels) {
    const int x = i % cam.width, y = i / cam.width;
    const int xl = (x + cam.width - 1) % cam.width, xr = (x + 1) % cam.width;
    const Eigen::RowVector2d g(0.5 * (I.at(xr, y) - I.at(xl, y)), 0.5 * (I.at(x, y + 1) - I.at(x, y - 1)));
    const Eigen::Vector3d P = cam.Unproject(x, y, D.at(x, y));
    const Eigen::RowVector3d gP = g * ProjectionJacobian(cam, P);
    Eigen::Matrix<double, 1, 6> J;
    J.head<3>() = gP;
    J.tail<3>() = -gP * SE3d::hat(P);
    H += J.transpose() * J;
  }
  return H;
}

TEST(Saliency, PrefixConditionsAllSixDofBetterThanRandomPixels) {
  const auto world = synth::World::Generate({});
  const CameraModel cam = CameraModel::Equirectangular(512, 256);
  const synth::Rendered r = world->Render(world->VehiclePose(35, 3, 2.2), cam, {});
  const ImageU8 grey = ToGrey(r.rgb);
  const std::vector<uint32_t> order = SaliencyOrder(grey, r.depth, cam, 20000);
  ASSERT_EQ(order.size(), 20000u);
  std::vector<uint8_t> seen(cam.width * cam.height, 0);
  for (uint32_t i : order) {
    ASSERT_LT(i, seen.size());
    ASSERT_EQ(seen[i]++, 0) << "pixel listed twice";
    ASSERT_GT(r.depth.data[i], 0.f);
  }
  // Same count of random valid pixels.
  std::vector<uint32_t> valid;
  for (int y = 1; y < cam.height - 1; ++y)
    for (int x = 0; x < cam.width; ++x)
      if (r.depth.at(x, y) > 0) valid.push_back(y * cam.width + x);
  std::mt19937 rng(1);
  std::shuffle(valid.begin(), valid.end(), rng);
  const size_t n = 2000;
  const std::vector<uint32_t> prefix(order.begin(), order.begin() + n), random(valid.begin(), valid.begin() + n);
  // Scale-free comparison: each DoF's information (the Hessian's diagonal) must be higher for the
  // salient prefix than for random pixels, and so must the smallest eigenvalue.
  const auto Hs = Hessian(prefix, grey, r.depth, cam), Hr = Hessian(random, grey, r.depth, cam);
  for (int k = 0; k < 6; ++k) EXPECT_GT(Hs(k, k), 2.0 * Hr(k, k)) << "DoF " << k;
  const double ls = Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>>(Hs).eigenvalues()[0];
  const double lr = Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>>(Hr).eigenvalues()[0];
  EXPECT_GT(ls, 2.0 * lr);
}

// The order of section 3.6 written plainly: every candidate's |J_k| in double precision with the
// camera model's own Unproject and ProjectionJacobian, an exact sort per DoF, the round robin.
std::vector<uint32_t> PlainSaliencyOrder(const ImageU8& I, const ImageF& D, const CameraModel& cam, size_t max_count) {
  const bool wrap = cam.kind == CameraKind::kEquirectangular;
  std::vector<uint32_t> pixel;
  std::vector<std::array<double, 6>> J;
  for (int y = 1; y < cam.height - 1; ++y) {
    for (int x = wrap ? 0 : 1; x < (wrap ? cam.width : cam.width - 1); ++x) {
      const double z = D.at(x, y);
      if (!(z > 0)) continue;
      const int xl = (x + cam.width - 1) % cam.width, xr = (x + 1) % cam.width;
      const Eigen::RowVector2d g(0.5 * (I.at(xr, y) - I.at(xl, y)), 0.5 * (I.at(x, y + 1) - I.at(x, y - 1)));
      if (g.isZero()) continue;
      const Eigen::Vector3d P = cam.Unproject(x, y, z);
      const Eigen::RowVector3d gP = g * ProjectionJacobian(cam, P);
      const Eigen::Vector3d r = P.cross(gP.transpose());
      pixel.push_back(uint32_t(y * cam.width + x));
      J.push_back({std::abs(gP[0]), std::abs(gP[1]), std::abs(gP[2]), std::abs(r[0]), std::abs(r[1]), std::abs(r[2])});
    }
  }
  const size_t want = std::min(max_count, pixel.size());
  std::array<std::vector<uint32_t>, 6> ranked;
  for (int k = 0; k < 6; ++k) {
    ranked[k].resize(pixel.size());
    std::iota(ranked[k].begin(), ranked[k].end(), 0u);
    std::stable_sort(ranked[k].begin(), ranked[k].end(), [&](uint32_t a, uint32_t b) { return J[a][k] > J[b][k]; });
  }
  std::vector<uint8_t> taken(pixel.size(), 0);
  std::vector<uint32_t> order;
  size_t pos[6] = {0, 0, 0, 0, 0, 0};
  while (order.size() < want) {
    for (int k = 0; k < 6 && order.size() < want; ++k) {
      while (taken[ranked[k][pos[k]]]) ++pos[k];
      taken[ranked[k][pos[k]]] = 1;
      order.push_back(pixel[ranked[k][pos[k]]]);
    }
  }
  return order;
}

// The fast order (float keys of 7 mantissa bits, counting sorts to the depth the round robin
// reaches, SIMD selection) against the plain one, on a sphere and on a pinhole, for a short and a
// long order: the same pixels up to the rounding of the keys.
TEST(Saliency, MatchesThePlainComputation) {
  const auto world = synth::World::Generate({});
  for (const CameraModel& cam : {CameraModel::Equirectangular(512, 256), CameraModel::Pinhole(320, 240, 250, 250, 159.5, 119.5)}) {
    const synth::Rendered r = world->Render(world->VehiclePose(35, 3, 2.2), cam, {});
    const ImageU8 grey = ToGrey(r.rgb);
    size_t candidates = 0;
    for (size_t want : {size_t(3000), size_t(30000), size_t(1) << 20}) {
      const std::vector<uint32_t> fast = SaliencyOrder(grey, r.depth, cam, want);
      const std::vector<uint32_t> plain = PlainSaliencyOrder(grey, r.depth, cam, want);
      if (want > candidates) candidates = plain.size();
      ASSERT_EQ(fast.size(), plain.size()) << cam.width;
      for (size_t prefix : {fast.size() / 10, fast.size()}) {
        std::vector<uint32_t> a(fast.begin(), fast.begin() + prefix), b(plain.begin(), plain.begin() + prefix);
        std::sort(a.begin(), a.end());
        std::sort(b.begin(), b.end());
        std::vector<uint32_t> common;
        std::set_intersection(a.begin(), a.end(), b.begin(), b.end(), std::back_inserter(common));
        EXPECT_GE(double(common.size()), 0.97 * double(prefix)) << cam.width << " want " << want << " prefix " << prefix;
      }
    }
    EXPECT_GT(candidates, 30000u);
  }
}

TEST(Saliency, TooSmallOrMismatchedInputGivesNothing) {
  const CameraModel sphere = CameraModel::Equirectangular(2, 1);
  ImageU8 grey(2, 1, 1);
  ImageF depth(2, 1, 1);
  depth.data = {1.f, 1.f};
  EXPECT_TRUE(SaliencyOrder(grey, depth, sphere, 10).empty());
  const CameraModel cam = CameraModel::Pinhole(8, 8, 8, 8, 3.5, 3.5);
  ImageU8 g8(8, 8, 1);
  for (size_t i = 0; i < g8.data.size(); ++i) g8.data[i] = uint8_t(i * 7);
  ImageF d8(8, 8, 1), d4(4, 4, 1);
  for (float& z : d8.data) z = 2.f;
  EXPECT_FALSE(SaliencyOrder(g8, d8, cam, 10).empty());
  EXPECT_TRUE(SaliencyOrder(g8, d4, cam, 10).empty());
}

TEST(Saliency, DepthEdgesAreLeftOutOnlyWhenAsked) {
  // A pinhole looking at a textured slanted plane (depth 2 + x / 100 m: smooth, kept) with a
  // box 1 m in front of it in columns 20-29 (a depth step at columns 19|20 and 29|30).
  const CameraModel cam = CameraModel::Pinhole(48, 32, 40, 40, 23.5, 15.5);
  ImageU8 grey(48, 32, 1);
  ImageF depth(48, 32, 1);
  for (int y = 0; y < 32; ++y) {
    for (int x = 0; x < 48; ++x) {
      grey.at(x, y) = uint8_t((x * 37 + y * 11) % 200 + 20);
      depth.at(x, y) = (x >= 20 && x < 30) ? 1.0f : 2.0f + x / 100.f;
    }
  }
  auto edge_pixels = [&](const std::vector<uint32_t>& order) {
    int n = 0;
    for (uint32_t i : order) n += (i % 48 == 19 || i % 48 == 20 || i % 48 == 29 || i % 48 == 30);
    return n;
  };
  const std::vector<uint32_t> all = SaliencyOrder(grey, depth, cam, 5000);
  const std::vector<uint32_t> no_edges = SaliencyOrder(grey, depth, cam, 5000, 0.05);
  EXPECT_EQ(edge_pixels(all), 4 * 30);  // rows 1-30 of the four columns beside the steps
  EXPECT_EQ(edge_pixels(no_edges), 0);
  EXPECT_EQ(no_edges.size(), all.size() - 4 * 30);  // the slanted plane is not an edge
  // The prepared reference applies it to level 0 only.
  ReferenceOptions o;
  o.levels = 2;
  o.depth_edge_tolerance = 0.05;
  ASSERT_OK_AND_ASSIGN(PreparedSphere p, PrepareReference(grey, depth, cam, o));
  EXPECT_EQ(edge_pixels(p.levels[0].saliency), 0);
  o.depth_edge_tolerance = 0;
  ASSERT_OK_AND_ASSIGN(PreparedSphere q, PrepareReference(grey, depth, cam, o));
  EXPECT_EQ(q.levels[1].saliency.size(), p.levels[1].saliency.size());
  for (double bad : {-0.1, std::nan(""), HUGE_VAL}) {
    o.depth_edge_tolerance = bad;
    EXPECT_THAT(PrepareReference(grey, depth, cam, o), ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "depth_edge_tolerance"));
  }
}

// Spheres store the salient level in azimuth sectors: each sector the most salient points of its
// own columns up to its quota, every point one of the level's saliency order.
TEST(Reference, SphereSalientLevelIsStoredInSectors) {
  const auto world = synth::World::Generate({});
  const CameraModel cam = CameraModel::Equirectangular(256, 128);
  const synth::Rendered r = world->Render(world->VehiclePose(15, 3, 2.2), cam, {});
  ReferenceOptions o;
  o.salient_points = 4000;  // 8 sectors of 4000 x 4 / 8 = 2000 points each at level 0
  ASSERT_OK_AND_ASSIGN(PreparedSphere p, PrepareReference(r.rgb, r.depth, cam, o));
  ASSERT_EQ(p.salient.size(), 3u);
  for (size_t l = 0; l < 3; ++l) {
    const SalientPoints& sp = p.salient[l];
    EXPECT_EQ(sp.sectors, 8);
    const size_t quota = size_t(std::ceil((4000 >> l) * o.salient_sector_density / 8));
    std::array<size_t, 8> per{};
    const std::vector<uint32_t>& order = p.levels[l].saliency;
    std::unordered_map<uint32_t, size_t> rank;
    for (size_t k = 0; k < order.size(); ++k) rank[order[k]] = k;
    std::array<size_t, 8> worst{};  // the worst rank taken per sector
    for (uint32_t i : sp.index) {
      const size_t s = (i % uint32_t(sp.width)) * 8 / uint32_t(sp.width);
      ++per[s];
      ASSERT_EQ(rank.count(i), 1u);
      worst[s] = std::max(worst[s], rank[i]);
    }
    for (size_t s = 0; s < 8; ++s) {
      EXPECT_LE(per[s], quota) << "level " << l << " sector " << s;
      // A sector below its quota took every point of its columns in the order.
      if (per[s] < quota) {
        size_t in_order = 0;
        for (uint32_t i : order) in_order += (i % uint32_t(sp.width)) * 8 / uint32_t(sp.width) == s;
        EXPECT_EQ(per[s], in_order);
      }
      // No point of the order in this sector ranked before the worst taken was left out.
      size_t before = 0;
      for (size_t k = 0; k <= worst[s] && k < order.size(); ++k) before += (order[k] % uint32_t(sp.width)) * 8 / uint32_t(sp.width) == s;
      EXPECT_EQ(before, per[s]) << "level " << l << " sector " << s;
    }
  }
  ASSERT_OK_AND_ASSIGN(auto blobs, EncodeReference(p));
  for (const auto& b : blobs) {
    if (b.channel != Channel::kSalientPoints) continue;
    ASSERT_OK_AND_ASSIGN(mapstore::BlobHeader h, mapstore::InspectBlob(b.bytes));
    EXPECT_EQ(h.codec, mapstore::Codec::kSalientPointsSectors);
  }
  o.salient_sectors = 0;
  EXPECT_THAT(PrepareReference(r.rgb, r.depth, cam, o), ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "salient_sectors"));
}

TEST(Reference, PrepareAndEncodeRoundTripThroughTheStore) {
  const auto world = synth::World::Generate({});
  const CameraModel cam = CameraModel::Equirectangular(256, 128);
  const synth::Rendered r = world->Render(world->VehiclePose(15, 3, 2.2), cam, {});
  ReferenceOptions o;
  o.salient_points = 5000;
  o.salient_sectors = 1;  // one whole blob per level (the sectored layout: below)
  ASSERT_OK_AND_ASSIGN(PreparedSphere p, PrepareReference(r.rgb, r.depth, cam, o));
  ASSERT_EQ(p.levels.size(), 3u);
  EXPECT_EQ(p.levels[2].intensity.width, 64);
  ASSERT_EQ(p.salient.size(), 3u);  // one salient level per pyramid level, half as many each
  EXPECT_EQ(p.salient[0].size(), 5000u);
  EXPECT_EQ(p.salient[1].size(), 2500u);
  EXPECT_EQ(p.salient[2].size(), std::min<size_t>(1250u, p.levels[2].saliency.size()));
  ASSERT_OK_AND_ASSIGN(auto blobs, EncodeReference(p));
  EXPECT_EQ(blobs.size(), 1u + 3 * 3 + 3);
  ASSERT_OK_AND_ASSIGN(auto store, mapstore::MapStore::Open({}, mapstore::kInMemoryPath));
  mapstore::WriteBatch b;
  SphereHeader h;
  h.camera = cam;
  h.num_levels = 3;
  b.PutSphere(h, blobs);
  ASSERT_OK_AND_ASSIGN(auto w, store->Write(b));
  const SphereId id = w.sphere_ids[0];
  ASSERT_OK_AND_ASSIGN(ImageU8 i1, mapstore::ReadImage(*store, id, Channel::kIntensity, 1));
  EXPECT_TRUE(i1 == p.levels[1].intensity);
  ASSERT_OK_AND_ASSIGN(auto sal, mapstore::ReadSaliency(*store, id, 2));
  EXPECT_EQ(sal, mapstore::CanonicalSaliencyOrder(p.levels[2].saliency));
  for (int l = 0; l < 3; ++l) {
    ASSERT_OK_AND_ASSIGN(SalientPoints sp, mapstore::ReadSalientPoints(*store, id, l));
    EXPECT_TRUE(sp == mapstore::CanonicalSalientPoints(p.salient[l]) || sp.index == mapstore::CanonicalSalientPoints(p.salient[l]).index);
    EXPECT_EQ(sp.grad2_u, mapstore::CanonicalSalientPoints(p.salient[l]).grad2_u);
  }
  EXPECT_THAT(PrepareReference(r.rgb, ImageF(3, 3), cam, o),
              ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "sizes differ"));
  // One order length per level, finest first, the last repeating; an empty list is an error.
  o.max_salient = {3000, 700};
  ASSERT_OK_AND_ASSIGN(PreparedSphere q, PrepareReference(r.rgb, r.depth, cam, o));
  EXPECT_EQ(q.levels[0].saliency.size(), 3000u);
  EXPECT_EQ(q.levels[1].saliency.size(), 700u);
  EXPECT_EQ(q.levels[2].saliency.size(), 700u);
  EXPECT_TRUE(std::equal(q.levels[1].saliency.begin(), q.levels[1].saliency.end(), p.levels[1].saliency.begin()))
      << "a shorter order is a prefix of the longer one";
  o.max_salient.clear();
  EXPECT_THAT(PrepareReference(r.rgb, r.depth, cam, o),
              ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "max_salient"));
}

}  // namespace
}  // namespace spheremap::localizer
