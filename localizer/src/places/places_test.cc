// Learned place recognition: the views, the network, the stored index, training over a map and
// recognition of query images taken off the mapped path, in other light.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <random>
#include <tuple>

#include "core/image.h"
#include "core/image_io.h"
#include "localizer/places/map_relocaliser.h"
#include "localizer/places/place_index.h"
#include "localizer/places/place_model.h"
#include "localizer/places/place_recognizer.h"
#include "localizer/places/place_training.h"
#include "localizer/places/sequence_relocaliser.h"
#include "localizer/places/view_signature.h"
#include "localizer/reference.h"
#include "core/se3.h"
#include "localizer/synth/runs.h"
#include "localizer/synth/world.h"
#include "mapstore/codec.h"
#include "matchers.h"

namespace spheremap::localizer::places {
namespace {

// The k best candidates, the other options their defaults.
PlaceQueryOptions TopK(int k) {
  PlaceQueryOptions o;
  o.k = k;
  return o;
}

using mapstore::EncodedBlob;
using ::spheremap::testing::StatusIs;

// R = column / 2, G = row: a view's pixel tells where on the panorama it was sampled.
ImageU8 CoordinatePanorama(int w, int h) {
  ImageU8 p(w, h, 3);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      p.at(x, y, 0) = static_cast<uint8_t>(x * 256 / w);
      p.at(x, y, 1) = static_cast<uint8_t>(y * 256 / h);
      p.at(x, y, 2) = 0;
    }
  }
  return p;
}

TEST(PlaceViews, TheViewCentreLooksAlongItsYawAndPitch) {
  const ImageU8 pano = CoordinatePanorama(512, 256);
  for (double yaw_deg : {0.0, 45.0, 90.0, -120.0}) {
    ViewDirection d;
    d.yaw = yaw_deg * M_PI / 180;
    d.hfov_deg = 60;
    const ImageU8 v = RenderSphereView(pano, d);
    ASSERT_EQ(v.width, kViewWidth);
    ASSERT_EQ(v.height, kViewHeight);
    // Ray (sin yaw, 0, cos yaw): longitude = yaw, u = (yaw + pi) W / 2pi - 0.5.
    double u;
    double vv;
    ASSERT_TRUE(CameraModel::Equirectangular(512, 256).Project(Eigen::Vector3d(std::sin(d.yaw), 0, std::cos(d.yaw)), &u, &vv));
    const double expected = (u + 0.5) * 256 / 512;
    const double got = 0.5 * (v.at(31, 23, 0) + v.at(32, 24, 0));
    EXPECT_NEAR(got, expected, 2.0) << "yaw " << yaw_deg;
    EXPECT_NEAR(0.5 * (v.at(31, 23, 1) + v.at(32, 24, 1)), 128, 2.0);
  }
  ViewDirection down;
  down.pitch = 20 * M_PI / 180;  // positive looks down: the centre samples rows below the horizon
  const ImageU8 v = RenderSphereView(pano, down);
  EXPECT_NEAR(0.5 * (v.at(31, 23, 1) + v.at(32, 24, 1)), 128 + 20.0 / 180 * 256, 2.5);
  // ViewRotation is R_sphere_camera: the camera's z axis in the sphere frame.
  ViewDirection d;
  d.yaw = 0.7;
  const Eigen::Vector3d z = ViewRotation(d).col(2);
  EXPECT_NEAR(std::atan2(z.x(), z.z()), 0.7, 1e-12);
}

TEST(PlaceViews, ASamplerGivesExactlyTheDirectRenderAndFallsBackOnAnotherSize) {
  const ImageU8 pano = CoordinatePanorama(512, 256), other = CoordinatePanorama(256, 128);
  std::mt19937 rng(3);
  for (int i = 0; i < 6; ++i) {
    ViewDirection d;
    d.yaw = std::uniform_real_distribution<double>(-M_PI, M_PI)(rng);
    d.pitch = std::uniform_real_distribution<double>(-0.3, 0.3)(rng);
    d.roll = std::uniform_real_distribution<double>(-0.1, 0.1)(rng);
    d.hfov_deg = std::uniform_real_distribution<double>(40, 120)(rng);
    const ViewSampler sampler(d, pano.width, pano.height);
    EXPECT_TRUE(sampler.fits(pano));
    EXPECT_EQ(sampler.Render(pano).data, RenderSphereView(pano, d).data) << "view " << i;
    EXPECT_FALSE(sampler.fits(other));
    EXPECT_EQ(sampler.Render(other).data, RenderSphereView(other, d).data) << "view " << i;
  }
}

TEST(PlaceViews, QueryViewCropsToFourThirdsAndRejectsBadImages) {
  ImageU8 wide(400, 150, 3, 0);
  for (int y = 0; y < 150; ++y) {
    for (int x = 100; x < 300; ++x) wide.at(x, y, 0) = 200;  // the centred 200 x 150 crop is red
  }
  ASSERT_OK_AND_ASSIGN(ImageU8 q, QueryView(wide));
  EXPECT_EQ(q.width, kViewWidth);
  EXPECT_EQ(q.height, kViewHeight);
  EXPECT_EQ(q.at(0, 0, 0), 200);
  EXPECT_EQ(q.at(kViewWidth - 1, kViewHeight - 1, 0), 200);
  EXPECT_THAT(QueryView(ImageU8()), StatusIs(absl::StatusCode::kInvalidArgument, "too small"));
  EXPECT_THAT(ViewSource(ImageU8(), 512), StatusIs(absl::StatusCode::kInvalidArgument, "empty"));
}

TEST(PlaceViews, AugmentIsSeededAndChangesTheView) {
  const ImageU8 pano = CoordinatePanorama(512, 256);
  const ImageU8 v = RenderSphereView(pano, {});
  ImageU8 a = v, b = v, c = v;
  std::mt19937 r1(5), r2(5), r3(6);
  AugmentOptions always;
  always.weather = 1.0;
  Augment(&a, &r1, always);
  Augment(&b, &r2, always);
  Augment(&c, &r3, always);
  EXPECT_EQ(a, b);
  EXPECT_FALSE(a == v);
  EXPECT_FALSE(a == c);
  EXPECT_EQ(a.width, kViewWidth);
}

TEST(PlaceIndex, RoundTripsAndRefusesDamage) {
  PlaceIndex x;
  x.group = {-1, 2};
  x.dim = 4;
  x.yaws = {0.0f, 3.0f};
  x.fovs_deg = {60};
  x.spheres = {7, 9};
  x.positions = {Eigen::Vector3f(1, 2, 3), Eigen::Vector3f(4, 5, 6)};
  x.descriptors = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  x.tiles = {{{-4, 8}, 123, 2}};
  const std::string bytes = SerializeIndex(x);
  ASSERT_OK_AND_ASSIGN(PlaceIndex y, DeserializeIndex(bytes));
  EXPECT_EQ(y.group, x.group);
  EXPECT_EQ(y.spheres, x.spheres);
  EXPECT_EQ(y.descriptors, x.descriptors);
  EXPECT_EQ(y.tiles[0].content_hash, 123u);
  EXPECT_EQ(y.descriptor(1, 1, 0)[3], 1.0f);
  EXPECT_THAT(DeserializeIndex(bytes.substr(0, bytes.size() - 3)), StatusIs(absl::StatusCode::kDataLoss, ""));
  EXPECT_THAT(DeserializeIndex("garbage"), StatusIs(absl::StatusCode::kDataLoss, "not a place index"));
  EXPECT_EQ(GroupOfTile({-1, 7}, 4), (GroupKey{-1, 1}));
  EXPECT_EQ(GroupOfTile({-5, 0}, 4), (GroupKey{-2, 0}));
  EXPECT_EQ(ModelArtifact({-1, 1}), "places/g-1_1/model");
}

// A one-epoch model of two classes (the panorama seen forward and backward).
PlaceTrainOptions TinyModelOptions() {
  PlaceTrainOptions o;
  o.epochs = 1;
  o.views_per_class = 8;
  o.batch = 8;
  o.net.base_channels = 4;
  o.net.embedding = 16;
  return o;
}
ViewGenerator ForwardBackward(const ImageU8& pano) {
  return [&pano](int label, std::mt19937*) {
    ViewDirection d;
    d.yaw = label * M_PI;
    return RenderSphereView(pano, d);
  };
}

TEST(PlaceModel, SerializedModelGivesTheSameEmbeddingsAndGarbageIsDataLoss) {
  const ImageU8 pano = CoordinatePanorama(512, 256);
  PlaceTrainOptions o = TinyModelOptions();
  const ViewGenerator gen = ForwardBackward(pano);
  ASSERT_OK_AND_ASSIGN(PlaceModel m, PlaceModel::Train(2, gen, o));
  EXPECT_EQ(m.dim(), 16);
  EXPECT_EQ(m.classes(), 2);
  const ImageU8 v = RenderSphereView(pano, {});
  ASSERT_OK_AND_ASSIGN(std::vector<float> e1, m.Embed({&v}));
  ASSERT_EQ(e1.size(), 16u);
  double norm = 0;
  for (float f : e1) norm += f * f;
  EXPECT_NEAR(norm, 1.0, 1e-4);
  ASSERT_OK_AND_ASSIGN(std::string bytes, m.Serialize());
  ASSERT_OK_AND_ASSIGN(PlaceModel m2, PlaceModel::Deserialize(bytes));
  ASSERT_OK_AND_ASSIGN(std::vector<float> e2, m2.Embed({&v}));
  for (size_t i = 0; i < e1.size(); ++i) EXPECT_FLOAT_EQ(e1[i], e2[i]);
  std::string damaged = bytes;
  damaged.resize(damaged.size() / 2);
  EXPECT_THAT(PlaceModel::Deserialize(damaged), StatusIs(absl::StatusCode::kDataLoss, ""));
  EXPECT_THAT(PlaceModel::Deserialize("not a model at all, just text of some length"),
              StatusIs(absl::StatusCode::kDataLoss, "not a spheremap place model"));
  const ImageU8 wrong(32, 32, 3);
  EXPECT_THAT(m.Embed({&wrong}), StatusIs(absl::StatusCode::kInvalidArgument, "64x48"));
  EXPECT_THAT(PlaceModel::Train(1, gen, o), StatusIs(absl::StatusCode::kInvalidArgument, "2 classes"));
}

// Models written before the head was stored (format 1: mean pooling, a 28-byte header) still
// load; an unknown head is damage.
TEST(PlaceModel, FormatOneModelsLoadAsMeanPoolAndAnUnknownHeadIsDataLoss) {
  const ImageU8 pano = CoordinatePanorama(512, 256);
  PlaceTrainOptions o = TinyModelOptions();
  o.net.head = PlaceHead::kMeanPool;
  const ViewGenerator gen = ForwardBackward(pano);
  ASSERT_OK_AND_ASSIGN(PlaceModel m, PlaceModel::Train(2, gen, o));
  ASSERT_OK_AND_ASSIGN(std::string v2, m.Serialize());
  ASSERT_EQ(v2[4], 2);
  // Format 1: version 1 and no head word (bytes 24-27) before the body size.
  std::string v1 = v2;
  v1[4] = 1;
  v1.erase(24, 4);
  ASSERT_OK_AND_ASSIGN(PlaceModel m1, PlaceModel::Deserialize(v1));
  const ImageU8 v = RenderSphereView(pano, {});
  ASSERT_OK_AND_ASSIGN(std::vector<float> e, m.Embed({&v}));
  ASSERT_OK_AND_ASSIGN(std::vector<float> e1, m1.Embed({&v}));
  for (size_t i = 0; i < e.size(); ++i) EXPECT_FLOAT_EQ(e[i], e1[i]);
  // A spatial model's archive does not load as a mean-pool one (its embedding layer is wider).
  o.net.head = PlaceHead::kSpatial;
  ASSERT_OK_AND_ASSIGN(PlaceModel ms, PlaceModel::Train(2, gen, o));
  ASSERT_OK_AND_ASSIGN(std::string s2, ms.Serialize());
  std::string as_mean = s2;
  as_mean[24] = 0;
  EXPECT_THAT(PlaceModel::Deserialize(as_mean), StatusIs(absl::StatusCode::kDataLoss, "does not load"));
  std::string unknown = s2;
  unknown[24] = 7;
  EXPECT_THAT(PlaceModel::Deserialize(unknown), StatusIs(absl::StatusCode::kDataLoss, "damaged"));
  std::string future = s2;
  future[4] = 9;
  EXPECT_THAT(PlaceModel::Deserialize(future), StatusIs(absl::StatusCode::kUnimplemented, "format 9"));
}

// A pinhole image of a pattern fixed to directions (longitude, latitude): what any camera looking
// along +z sees of it, whatever its field of view.
ImageU8 DirectionPattern(const CameraModel& cam) {
  ImageU8 img(cam.width, cam.height, 3);
  for (int v = 0; v < cam.height; ++v) {
    for (int u = 0; u < cam.width; ++u) {
      const Eigen::Vector3d r = cam.Ray(u + 0.5, v + 0.5);
      const double lon = std::atan2(r.x(), r.z()), lat = std::atan2(-r.y(), std::hypot(r.x(), r.z()));
      const double g = 128 + 90 * std::sin(9 * lon) * std::cos(7 * lat + 0.5) + 30 * std::sin(23 * lat);
      for (int c = 0; c < 3; ++c) img.at(u, v, c) = static_cast<uint8_t>(std::clamp(g, 0.0, 255.0));
    }
  }
  return img;
}

TEST(ViewSignature, IgnoresGainAndBiasTellsViewsApartAndFlatViewsMatchNothing) {
  const CameraModel view_cam = CameraModel::Pinhole(kViewWidth, kViewHeight, 40, 40, 32, 24);
  const ImageU8 a = DirectionPattern(view_cam);
  ImageU8 brighter = a;
  for (auto& p : brighter.data) p = static_cast<uint8_t>(std::min(255.0, 0.8 * p + 30));
  int8_t sa[kSignatureSize], sb[kSignatureSize], sc[kSignatureSize];
  float ka = 0, kb = 0, kc = 0;
  ComputeSignature(a, sa, &ka);
  ComputeSignature(brighter, sb, &kb);
  EXPECT_NEAR(SignatureDot(sa, ka, sa, ka), 1.0, 0.01);  // unit length, despite the int8 values
  EXPECT_GT(SignatureDot(sa, ka, sb, kb), 0.97);
  // The view turned by about 27 degrees (the principal point moved).
  const ImageU8 turned = DirectionPattern(CameraModel::Pinhole(kViewWidth, kViewHeight, 40, 40, 12, 24));
  ComputeSignature(turned, sc, &kc);
  EXPECT_LT(SignatureDot(sa, ka, sc, kc), 0.5);
  const ImageU8 flat(kViewWidth, kViewHeight, 3, 77);
  ComputeSignature(flat, sc, &kc);
  EXPECT_EQ(kc, 0.0f);
  EXPECT_EQ(SignatureDot(sa, ka, sc, kc), 0.0f);
}

TEST(ViewSignature, DotIsTheExactIntegerSumScaled) {
  // Random signatures with the int8 extremes (-128 x -128 at every position is the largest sum),
  // against the sum written out here: the SIMD path (on a CPU with AVX2) gives the same float.
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> value(-128, 127);
  std::vector<int8_t> a(kSignatureSize), b(kSignatureSize);
  for (int trial = 0; trial < 50; ++trial) {
    for (int i = 0; i < kSignatureSize; ++i) {
      a[i] = int8_t(trial == 0 ? -128 : value(rng));
      b[i] = int8_t(trial == 0 ? -128 : trial == 1 ? 127 : value(rng));
    }
    int64_t sum = 0;
    for (int i = 0; i < kSignatureSize; ++i) sum += int64_t(a[i]) * int64_t(b[i]);
    const float scale_a = 0.01f * float(trial + 1), scale_b = 0.003f;
    EXPECT_EQ(SignatureDot(a.data(), scale_a, b.data(), scale_b), float(sum) * scale_a * scale_b) << trial;
  }
}

TEST(ViewSignature, AQueryIsCutToTheIndexFieldOfViewAboutItsPrincipalPoint) {
  // A 90-degree camera cut to 60 degrees sees what a 60-degree view sees.
  const CameraModel wide = CameraModel::Pinhole(640, 480, 320, 320, 320, 240);
  // It sees exactly 90 degrees (and 67.5 vertically, the 4:3 window's height).
  EXPECT_TRUE(SeesSignatureView(wide, 90.0));
  EXPECT_FALSE(SeesSignatureView(wide, 91.0));
  // KITTI's 1241x376 (81 degrees across): wide enough for 60 degrees but too short for their 4:3
  // window; 16:9 at 90 degrees is tall enough.
  EXPECT_FALSE(SeesSignatureView(CameraModel::Pinhole(1241, 376, 718.9, 718.9, 607.2, 185.2), 60.0));
  EXPECT_TRUE(SeesSignatureView(CameraModel::Pinhole(1280, 720, 640, 640, 640, 360), 60.0));
  EXPECT_FALSE(SeesSignatureView(CameraModel::Equirectangular(640, 320), 60.0));
  const ImageU8 img = DirectionPattern(wide);
  ASSERT_OK_AND_ASSIGN(ImageU8 cut, SignatureQueryView(img, wide, 60));
  ASSERT_EQ(cut.width, kViewWidth);
  ASSERT_EQ(cut.height, kViewHeight);
  const double f60 = 32 / std::tan(30 * M_PI / 180);
  const ImageU8 direct = DirectionPattern(CameraModel::Pinhole(kViewWidth, kViewHeight, f60, f60, 32, 24));
  double diff = 0;
  for (size_t i = 0; i < cut.data.size(); ++i) diff += std::abs(int(cut.data[i]) - int(direct.data[i]));
  EXPECT_LT(diff / cut.data.size(), 8.0);
  int8_t s1[kSignatureSize], s2[kSignatureSize];
  float k1 = 0, k2 = 0;
  ComputeSignature(cut, s1, &k1);
  ComputeSignature(direct, s2, &k2);
  EXPECT_GT(SignatureDot(s1, k1, s2, k2), 0.9);
  // Too narrow a camera, another model, an image that is not the camera's.
  EXPECT_THAT(SignatureQueryView(img, CameraModel::Pinhole(640, 480, 700, 700, 320, 240), 60),
              StatusIs(absl::StatusCode::kInvalidArgument, "sees less than 60"));
  EXPECT_THAT(SignatureQueryView(img, CameraModel::Equirectangular(640, 320), 60),
              StatusIs(absl::StatusCode::kInvalidArgument, "pinhole"));
  EXPECT_THAT(SignatureQueryView(ImageU8(320, 240, 3), wide, 60), StatusIs(absl::StatusCode::kInvalidArgument, "size"));
}

TEST(PlaceIndex, SignaturesAndTheirOffsetsRoundTripAndOlderFormatsLoadWithout) {
  PlaceIndex x;
  x.dim = 4;
  x.yaws = {0.f, 1.f};
  x.fovs_deg = {60.f};
  x.spheres = {3, 9};
  x.positions = {Eigen::Vector3f(1, 2, 3), Eigen::Vector3f(4, 5, 6)};
  x.descriptors.assign(2 * 2 * 4, 0.25f);
  x.signature_fov_deg = 60;
  x.signature_yaws = 3;
  x.signature_viewpoints = 2;
  x.signatures.resize(2 * 3 * 2 * kSignatureSize);
  for (size_t i = 0; i < x.signatures.size(); ++i) x.signatures[i] = static_cast<int8_t>(i * 7);
  x.signature_scales.assign(2 * 3 * 2, 0.01f);
  x.signature_scales[5] = 0.02f;
  x.signature_offsets = {Eigen::Vector3f(-3.0f, 0.7f, 0.0f)};
  const std::string bytes = SerializeIndex(x);
  ASSERT_OK_AND_ASSIGN(PlaceIndex y, DeserializeIndex(bytes));
  EXPECT_TRUE(y.has_signatures());
  EXPECT_EQ(y.signature_yaws, 3);
  EXPECT_EQ(y.signature_viewpoints, 2);
  EXPECT_EQ(y.signature_fov_deg, 60.f);
  EXPECT_EQ(y.signatures, x.signatures);
  EXPECT_EQ(y.signature_scales, x.signature_scales);
  EXPECT_EQ(y.signature_offsets, x.signature_offsets);
  EXPECT_TRUE(y.viewpoint_offsets.empty());
  EXPECT_EQ(y.SignatureOffset(0), Eigen::Vector3f::Zero());
  EXPECT_EQ(y.SignatureOffset(1), Eigen::Vector3f(-3.0f, 0.7f, 0.0f));
  EXPECT_EQ(y.ViewpointOffset(0), Eigen::Vector3f::Zero());
  // The offsets section (format 3): two counts, then one offset of the signatures.
  constexpr size_t kOffsetsBytes = 4 + 4 + 12;
  // Format 2: no offsets; they are unknown (zero: the sphere's centre).
  std::string v2 = bytes.substr(0, bytes.size() - kOffsetsBytes);
  v2[4] = 2;
  ASSERT_OK_AND_ASSIGN(PlaceIndex w, DeserializeIndex(v2));
  EXPECT_EQ(w.signatures, x.signatures);
  EXPECT_TRUE(w.signature_offsets.empty());
  EXPECT_EQ(w.SignatureOffset(1), Eigen::Vector3f::Zero());
  // Offsets that do not match the viewpoints, or are not finite, are damage.
  std::string two = bytes;
  two[two.size() - 16] = 2;  // the signature offsets' count
  EXPECT_THAT(DeserializeIndex(two), StatusIs(absl::StatusCode::kDataLoss, ""));
  std::string nan_offset = bytes;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(&nan_offset[nan_offset.size() - 4], &nan, 4);
  EXPECT_THAT(DeserializeIndex(nan_offset), StatusIs(absl::StatusCode::kDataLoss, ""));
  // Format 1: no signature section.
  PlaceIndex plain = x;
  plain.signature_yaws = 0;
  std::string v1 = SerializeIndex(plain);
  v1.resize(v1.size() - 12 - 8);  // the empty signature header and offsets section
  v1[4] = 1;
  ASSERT_OK_AND_ASSIGN(PlaceIndex z, DeserializeIndex(v1));
  EXPECT_FALSE(z.has_signatures());
  EXPECT_EQ(z.descriptors, x.descriptors);
  // Damage: a truncated signature block, a non-finite scale.
  EXPECT_THAT(DeserializeIndex(bytes.substr(0, bytes.size() - 5)), StatusIs(absl::StatusCode::kDataLoss, ""));
  std::string nan_scale = bytes;
  std::memcpy(&nan_scale[nan_scale.size() - kOffsetsBytes - 4], &nan, 4);
  EXPECT_THAT(DeserializeIndex(nan_scale), StatusIs(absl::StatusCode::kDataLoss, "signature scale"));
}

// A small synthetic map: spheres 10 m apart along the route, RGB only.
struct SmallMap {
  std::shared_ptr<const synth::World> world = synth::World::Generate({});
  std::unique_ptr<mapstore::MapStore> store;
  std::vector<double> arc;  // arc length of each sphere, by id - 1
};

void AddSphere(SmallMap* m, double s) {
  const CameraModel cam = CameraModel::Equirectangular(512, 256);
  SphereHeader h;
  h.pose = m->world->VehiclePose(s, 3.0, 2.2);
  h.camera = cam;
  h.provenance = "places_test";
  const auto r = m->world->Render(h.pose, cam, {});
  // Everything the localiser reads (pyramid, saliency, RGB), as the map builder stores it.
  ReferenceOptions ro;
  ro.levels = 4;
  ro.salient_points = 0;
  auto prepared = PrepareReference(r.rgb, r.depth, cam, ro);
  ASSERT_OK(prepared);
  ASSERT_OK_AND_ASSIGN(std::vector<EncodedBlob> blobs, EncodeReference(*prepared));
  h.num_levels = ro.levels;
  mapstore::WriteBatch b;
  b.PutSphere(h, std::move(blobs));
  ASSERT_OK(m->store->Write(b));
  m->arc.push_back(s);
}

SmallMap MakeSmallMap(int spheres) {
  SmallMap m;
  m.store = *mapstore::MapStore::Open(mapstore::Options(), mapstore::kInMemoryPath);
  for (int i = 0; i < spheres; ++i) AddSphere(&m, 15 + 10.0 * i);
  return m;
}

TrainPlacesOptions SmallTraining() {
  TrainPlacesOptions o;
  o.train.epochs = 10;
  o.train.views_per_class = 32;
  o.train.net.base_channels = 8;
  o.train.net.embedding = 64;
  return o;
}

TEST(PlaceRecognition, ATinyModelTrainedOnASmallMapRecognisesViewsOffThePathInOtherLight) {
  SmallMap m = MakeSmallMap(12);
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_OK_AND_ASSIGN(TrainPlacesReport rep, TrainPlaces(*m.store, SmallTraining()));
  const double train_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(rep.groups.size(), 1u);
  EXPECT_TRUE(rep.groups[0].trained);
  ASSERT_OK_AND_ASSIGN(PlaceRecognizer rec, PlaceRecognizer::Load(*m.store));
  EXPECT_EQ(rec.spheres(), 12u);
  // Queries: a pinhole 1 m left of the mapped path, 0.7 m lower, 2-3 m along, looking forward,
  // sideways or back, in the query runs' light (another sun, cloud shadows, darker).
  synth::RenderOptions ro;
  ro.lighting = synth::QueryRunOptions().lighting;
  const CameraModel pin = CameraModel::Pinhole(320, 240, 250, 250, 159.5, 119.5);
  // The index knows where its synthesised viewpoints are.
  {
    ASSERT_OK_AND_ASSIGN(std::string bytes, m.store->GetArtifact("places/" + rep.groups[0].name + "/index"));
    ASSERT_OK_AND_ASSIGN(PlaceIndex x, DeserializeIndex(bytes));
    const TrainPlacesOptions t = SmallTraining();
    ASSERT_EQ(x.signature_offsets.size(), t.signature_offsets.size());
    ASSERT_EQ(x.viewpoint_offsets.size(), t.offsets.size());
    for (size_t v = 0; v < t.signature_offsets.size(); ++v) {
      EXPECT_EQ(x.SignatureOffset(v + 1), t.signature_offsets[v].cast<float>());
    }
    EXPECT_EQ(x.ViewpointOffset(1), t.offsets[0].cast<float>());
  }
  int queries = 0, top1 = 0, top3 = 0, yaw_ok = 0, sig_top1 = 0, sig_yaw_ok = 0;
  for (size_t i = 0; i < m.arc.size(); ++i) {
    for (double yaw_deg : {0.0, 90.0, 180.0}) {
      const double yaw = yaw_deg * M_PI / 180;
      const Pose cam = m.world->VehiclePose(m.arc[i] + 2.5, 2.0, 1.5, yaw);
      const ImageU8 img = m.world->Render(cam, pin, ro).rgb;
      ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> c, rec.Query(img, TopK(5)));
      ASSERT_FALSE(c.empty());
      ++queries;
      const SphereId truth = static_cast<SphereId>(i + 1);
      if (c[0].sphere == truth) {
        ++top1;
        // The candidate's yaw against the true R_sphere_camera.
        ASSERT_OK_AND_ASSIGN(SphereHeader h, m.store->GetSphereHeader(truth));
        const SE3d T_sc = SE3d::FromPose(h.pose).inverse() * SE3d::FromPose(cam);
        const Eigen::Vector3d z = T_sc.rotationMatrix().col(2);
        const double err = std::abs(std::remainder(std::atan2(z.x(), z.z()) - c[0].yaw, 2 * M_PI));
        if (err < 20 * M_PI / 180) ++yaw_ok;
      }
      for (size_t k = 0; k < std::min<size_t>(3, c.size()); ++k) top3 += c[k].sphere == truth;
      // The same query with its camera known: ranked by appearance signatures.
      PlaceQueryOptions qs;
      qs.k = 5;
      qs.camera = pin;
      ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> cs, rec.Query(img, qs));
      ASSERT_FALSE(cs.empty());
      EXPECT_TRUE(cs[0].by_signature);
      if (cs[0].sphere == truth) {
        ++sig_top1;
        ASSERT_OK_AND_ASSIGN(SphereHeader h, m.store->GetSphereHeader(truth));
        const SE3d T_sc = SE3d::FromPose(h.pose).inverse() * SE3d::FromPose(cam);
        const Eigen::Vector3d z = T_sc.rotationMatrix().col(2);
        const double err = std::abs(std::remainder(std::atan2(z.x(), z.z()) - cs[0].yaw, 2 * M_PI));
        if (err < 10 * M_PI / 180) ++sig_yaw_ok;
      }
    }
  }
  std::printf("places by signature: top-1 %d of %d, yaw within 10 deg %d of them\n", sig_top1, queries, sig_yaw_ok);
  {
    // A camera at one of the index's synthesised viewpoints (sphere frame), looking sideways
    // (where 3 m of parallax shows most), in other light: its candidate says it was seen best
    // from there, the start of the verifier's registration.
    int at_viewpoint = 0, right = 0, n = 0;
    for (size_t i = 0; i < m.arc.size(); ++i) {
      ASSERT_OK_AND_ASSIGN(SphereHeader h, m.store->GetSphereHeader(static_cast<SphereId>(i + 1)));
      for (const Eigen::Vector3d& off : SmallTraining().signature_offsets) {
        const SE3d T_sc(Eigen::Quaterniond(Eigen::AngleAxisd(-M_PI / 2, Eigen::Vector3d::UnitY())), off);
        const SE3d T_wc = SE3d::FromPose(h.pose) * T_sc;
        Pose cam;
        cam.translation = T_wc.translation();
        cam.rotation = T_wc.unit_quaternion();
        PlaceQueryOptions qs;
        qs.k = 1;
        qs.camera = pin;
        ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> cs, rec.Query(m.world->Render(cam, pin, ro).rgb, qs));
        ASSERT_FALSE(cs.empty());
        ++n;
        if (cs[0].sphere != h.id) continue;
        ++right;
        at_viewpoint += (cs[0].viewpoint.cast<double>() - off).norm() < 1e-4;
      }
    }
    std::printf("cameras at the synthesised viewpoints: %d of %d at the right sphere, %d of them seen best from "
                "their viewpoint\n", right, n, at_viewpoint);
    EXPECT_GE(right, n * 3 / 4);
    EXPECT_GE(at_viewpoint, right * 3 / 4);
  }
  {
    // A camera that does not see the signature view (too short for it) is ranked by the
    // embedding, not refused.
    const CameraModel strip = CameraModel::Pinhole(320, 100, 250, 250, 159.5, 49.5);
    const ImageU8 img = m.world->Render(m.world->VehiclePose(m.arc[0] + 2.5, 2.0, 1.5), strip, ro).rgb;
    PlaceQueryOptions qs;
    qs.camera = strip;
    ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> c, rec.Query(img, qs));
    ASSERT_FALSE(c.empty());
    EXPECT_FALSE(c[0].by_signature);
  }
  std::printf("places: %d queries, top-1 %d (%.0f%%), top-3 %d, yaw within 20 deg %d of the top-1; training %.1f s"
              " (last epoch: loss %.3f, accuracy %.2f)\n",
              queries, top1, 100.0 * top1 / queries, top3, yaw_ok, train_s, rep.groups[0].train.last_epoch_loss,
              rep.groups[0].train.last_epoch_accuracy);
  // Chance is 1 in 12 (3 of 36). Measured (session 5): top-1 16 of 36, top-3 27, yaw 15 of the 16;
  // the bounds leave room for the framework's numerics and thread scheduling.
  EXPECT_GE(top1, 11);
  EXPECT_GE(top3, 22);
  EXPECT_GE(yaw_ok, top1 * 7 / 10);
  // Signatures (the camera known): measured (session 13) top-1 32 of 36, yaw within 10 deg 30 of them.
  EXPECT_GE(sig_top1, 28);
  EXPECT_GE(sig_yaw_ok, sig_top1 * 8 / 10);
}

TEST(PlaceTraining, UnchangedGroupsAreKeptAndNewSpheresJoinWithoutRetraining) {
  SmallMap m = MakeSmallMap(4);
  TrainPlacesOptions o = SmallTraining();
  o.train.epochs = 2;
  ASSERT_OK_AND_ASSIGN(TrainPlacesReport first, TrainPlaces(*m.store, o));
  ASSERT_EQ(first.groups.size(), 1u);
  const std::string group = first.groups[0].name;
  ASSERT_OK_AND_ASSIGN(std::string model_before, m.store->GetArtifact("places/" + group + "/model"));
  ASSERT_OK_AND_ASSIGN(TrainPlacesReport again, TrainPlaces(*m.store, o));
  ASSERT_EQ(again.groups.size(), 1u);
  EXPECT_TRUE(again.groups[0].unchanged);
  EXPECT_FALSE(again.groups[0].trained);
  // A fifth sphere: --index-only describes it with the stored model.
  AddSphere(&m, 55);
  o.index_only = true;
  ASSERT_OK_AND_ASSIGN(TrainPlacesReport joined, TrainPlaces(*m.store, o));
  EXPECT_FALSE(joined.groups[0].trained);
  EXPECT_TRUE(joined.groups[0].described);
  ASSERT_OK_AND_ASSIGN(std::string model_after, m.store->GetArtifact("places/" + group + "/model"));
  EXPECT_EQ(model_after, model_before);
  ASSERT_OK_AND_ASSIGN(PlaceRecognizer rec, PlaceRecognizer::Load(*m.store));
  EXPECT_EQ(rec.spheres(), 5u);
  // One of its indexed views (from its centre at yaw 0, 60 degrees) ranks it first: it was
  // described by the model trained before it existed.
  ASSERT_OK_AND_ASSIGN(ImageU8 src, SphereViewSource(*m.store, 5, 512));
  ViewDirection d;
  d.yaw = 0;
  d.hfov_deg = 60;
  ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> c, rec.Query(RenderSphereView(src, d), TopK(3)));
  EXPECT_EQ(c[0].sphere, 5);
  EXPECT_NEAR(c[0].score, 1.0, 1e-3);
  EXPECT_NEAR(c[0].yaw, 0.0, 0.3);
  // A panorama query: sphere 5's own panorama turned by 90 degrees (128 of 512 columns) is sphere
  // 5, turned by 90 degrees.
  ImageU8 turned = src;
  for (int y = 0; y < src.height; ++y) {
    for (int x = 0; x < src.width; ++x) {
      for (int ch = 0; ch < 3; ++ch) turned.at((x + 128) % src.width, y, ch) = src.at(x, y, ch);
    }
  }
  ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> pc, rec.QueryPanorama(turned, TopK(3)));
  EXPECT_EQ(pc[0].sphere, 5);
  EXPECT_NEAR(pc[0].score, 1.0, 1e-3);
  EXPECT_NEAR(std::abs(pc[0].yaw), M_PI / 2, 1e-3);
  // The prior restricts the ranking; a descriptor of the wrong length is refused.
  PlaceQueryOptions near;
  near.prior = m.store->GetSphereHeader(1)->pose.translation;
  near.prior_radius = 5;
  ASSERT_OK_AND_ASSIGN(c, rec.Query(RenderSphereView(src, d), near));
  ASSERT_EQ(c.size(), 1u);
  EXPECT_EQ(c[0].sphere, 1);
  EXPECT_THAT(rec.QueryDescriptor(group, {1.0f, 2.0f}), StatusIs(absl::StatusCode::kInvalidArgument, "values"));
  EXPECT_THAT(rec.QueryDescriptor("g9_9", {1.0f}), StatusIs(absl::StatusCode::kNotFound, "no place group"));
  auto empty = *mapstore::MapStore::Open(mapstore::Options(), mapstore::kInMemoryPath);
  EXPECT_THAT(PlaceRecognizer::Load(*empty), StatusIs(absl::StatusCode::kNotFound, "train-places"));
  EXPECT_THAT(TrainPlaces(*empty), StatusIs(absl::StatusCode::kFailedPrecondition, "no spheres"));
}

TEST(MapRelocaliser, SearchOffsetsAreAGridAroundTheSphereAndBelowIt) {
  const std::vector<Eigen::Vector3d> level = SearchOffsets(1.0, 0);
  EXPECT_EQ(level.size(), 8u);
  for (const Eigen::Vector3d& p : level) {
    EXPECT_EQ(p.y(), 0);
    EXPECT_GT(p.norm(), 0.9);
    EXPECT_LE(std::max(std::abs(p.x()), std::abs(p.z())), 1.0);
  }
  const std::vector<Eigen::Vector3d> both = SearchOffsets(1.0, 0.7);
  EXPECT_EQ(both.size(), 17u);
  EXPECT_EQ(std::count_if(both.begin(), both.end(), [](const Eigen::Vector3d& p) { return p.y() == 0.7; }), 9);
}

// A candidate of sphere `h` at `yaw` (its frame), as place recognition would give it.
PlaceCandidate CandidateOf(const SphereHeader& h, double yaw, bool by_signature) {
  PlaceCandidate c;
  c.sphere = h.id;
  c.yaw = static_cast<float>(yaw);
  c.position = h.pose.translation.cast<float>();
  c.by_signature = by_signature;
  return c;
}

// The verifier tests' scene: sphere 2 of a 3-sphere map, a verifier of the map's spheres and a
// 320x240 pinhole camera.
struct VerifierScene {
  SmallMap m = MakeSmallMap(3);
  CandidateVerifier verifier{StoreLoader(*m.store)};
  CameraModel pin = CameraModel::Pinhole(320, 240, 250, 250, 159.5, 119.5);
  SphereHeader h = *m.store->GetSphereHeader(2);
  // A camera's heading in the sphere's frame (about its y axis), as a candidate's yaw.
  double YawOf(const SE3d& T_world_camera) const {
    const Eigen::Vector3d z = (SE3d::FromPose(h.pose).inverse() * T_world_camera).rotationMatrix().col(2);
    return std::atan2(z.x(), z.z());
  }
};

// The verifier's correlation: high at the true pose over every cell; a camera 1.5 m aside does
// not correlate; a part of the image hidden (two of the twelve cells: a car) leaves two thirds
// of the cells agreeing, half of it hidden does not.
TEST(MapRelocaliser, TheCorrelationNeedsTwoThirdsOfTheImageToAgree) {
  VerifierScene sc;
  const SmallMap& m = sc.m;
  const CameraModel& pin = sc.pin;
  const SphereHeader& h = sc.h;
  ASSERT_OK_AND_ASSIGN(PreparedSphere prepared, ReadPreparedSphere(*m.store, 2));
  ASSERT_OK_AND_ASSIGN(RegistrationReference ref, RegistrationReference::FromPrepared(prepared));
  const Pose cam = m.world->VehiclePose(m.arc[1] + 1.5, 2.5, 1.8, 0.3);
  const ImageU8 img = ToGrey(m.world->Render(cam, pin, {}).rgb);
  const SE3d T_cur_ref = SE3d::FromPose(cam).inverse() * SE3d::FromPose(h.pose);
  auto correlate = [&](const ImageU8& image, const SE3d& T, CorrelationStats* st) {
    return IntensityCorrelation(ref, *CurrentFrame::Build(image, pin, 3), T, 0, {}, st);
  };
  CorrelationStats truth, aside, car, half;
  // Measured: 0.806 at the truth, 0.044 aside, 0.730 with two cells hidden, 0 with half.
  EXPECT_GT(correlate(img, T_cur_ref, &truth), 0.7);
  const SE3d moved = SE3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(1.5, 0, 0)) * T_cur_ref;
  EXPECT_LT(correlate(img, moved, &aside), 0.25);
  // Cells are 80x80 pixels: hide two of them (a car), then the left half.
  auto hide = [&](int x1, int y1) {
    ImageU8 out = img;
    for (int y = 0; y < y1; ++y) {
      for (int x = 0; x < x1; ++x) out.data[size_t(y) * out.width + x] = 90;
    }
    return out;
  };
  EXPECT_GT(correlate(hide(160, 80), T_cur_ref, &car), 0.6);  // passes the verifier's 0.5
  EXPECT_LT(correlate(hide(160, 240), T_cur_ref, &half), 0.1);
  std::printf("correlation: truth %.3f (whole %.3f, %d cells, %zu points), 1.5 m aside %.3f (whole %.3f), two cells "
              "hidden %.3f (whole %.3f), half hidden %.3f (whole %.3f)\n",
              truth.cell_quantile, truth.whole, truth.cells, truth.points, aside.cell_quantile, aside.whole,
              car.cell_quantile, car.whole, half.cell_quantile, half.whole);
  EXPECT_EQ(truth.cells, 12);
  EXPECT_GT(half.whole, half.cell_quantile);  // the whole image still half agrees
}

// A signature candidate's yaw is trusted to a signature step: a registration that ends far from
// it (here it starts 40 deg off and converges from the -30 deg offset onto the truth) is refused,
// while an embedding candidate (a 30 deg step) at the same yaw is accepted.
TEST(MapRelocaliser, ARegistrationThatTurnsFarFromASignatureCandidatesYawIsRefused) {
  VerifierScene sc;
  auto& [m, verifier, pin, h] = sc;
  const Pose cam = m.world->VehiclePose(m.arc[1], 3.0, 2.2, 0.6);  // at the sphere, turned
  const ImageU8 img = m.world->Render(cam, pin, {}).rgb;
  const double truth_yaw = sc.YawOf(SE3d::FromPose(cam));
  MapRelocaliseOptions o;  // both kinds of candidate from the same starts (0, +-30 deg)
  for (bool by_signature : {false, true}) {
    MapRelocaliseResult r;
    r.candidates = {CandidateOf(h, truth_yaw + 40 * M_PI / 180, by_signature)};
    ASSERT_OK(verifier.Verify(img, pin, o, &r));
    const SE3d err = SE3d::FromPose(cam).inverse() * r.T_world_camera;
    std::printf("turn test (%s): ok %d, %s, %.3f m, turned %.1f deg\n", by_signature ? "signature" : "embedding", r.ok,
                r.message.c_str(), err.translation().norm(), r.turn_from_candidate * 180 / M_PI);
    EXPECT_NEAR(r.turn_from_candidate * 180 / M_PI, 40, 3);
    if (by_signature) {
      EXPECT_FALSE(r.ok);
      EXPECT_THAT(r.message, ::testing::HasSubstr("turned away"));
    } else {
      EXPECT_TRUE(r.ok) << r.message;
      EXPECT_LT(err.translation().norm(), 0.1);  // measured 4.1 cm
    }
  }
}

TEST(MapRelocaliser, ATiltedRegistrationIsRefusedUnlessTheCameraIsAllowedToTilt) {
  // A camera at sphere 2 looking along the street, level, then pitched 8 deg down: the level one
  // registers level and is reported; the pitched one registers pitched (its pose is right) and is
  // refused by default (max_tilt_from_level 5 deg: level cameras are the index's assumption, a
  // tilt is a wrong minimum's sign), reported when the tilt is allowed.
  VerifierScene sc;
  auto& [m, verifier, pin, h] = sc;
  const SE3d level = SE3d::FromPose(m.world->VehiclePose(m.arc[1], 3.0, 2.2, 0.0));
  const SE3d pitched = level * SE3d(Eigen::Quaterniond(Eigen::AngleAxisd(-8 * M_PI / 180, Eigen::Vector3d::UnitX())),
                                    Eigen::Vector3d::Zero());
  MapRelocaliseOptions allowed;
  allowed.max_tilt_from_level = std::numeric_limits<double>::infinity();
  for (const auto& [name, cam, o, reported] :
       {std::make_tuple("level", level, MapRelocaliseOptions(), true),
        std::make_tuple("pitched", pitched, MapRelocaliseOptions(), false),
        std::make_tuple("pitched, allowed", pitched, allowed, true)}) {
    const ImageU8 img = m.world->Render(cam.ToPose(), pin, {}).rgb;
    MapRelocaliseResult r;
    r.candidates = {CandidateOf(h, sc.YawOf(cam), true)};
    ASSERT_OK(verifier.Verify(img, pin, o, &r));
    const SE3d err = cam.inverse() * r.T_world_camera;
    std::printf("tilt test (%s): ok %d, %s, %.3f m, tilted %.1f deg\n", name, r.ok, r.message.c_str(),
                err.translation().norm(), r.tilt_from_level * 180 / M_PI);
    EXPECT_LT(err.translation().norm(), 0.1) << name;
    EXPECT_EQ(r.ok, reported) << name << ": " << r.message;
    if (!reported) {
      EXPECT_THAT(r.message, ::testing::HasSubstr("tilted away")) << name;
    }
    EXPECT_NEAR(r.tilt_from_level * 180 / M_PI, cam.unit_quaternion().isApprox(level.unit_quaternion()) ? 0 : 8, 1.5)
        << name;
  }
}

// A query with depth (an RGB-D camera): the refinement registers its depth too (used_depth) and
// its pose is closer than the image's alone (measured: 0.4 mm against 4.8 cm). With a box 4 m in
// front of the camera that the map does not have (a quarter of the image) the map points behind
// it drop out as occluded (depth_occlusion_ratio) and the pose is as good (measured 0.2 mm);
// without that test the depth's Huber residuals all pull one way and the refinement fails
// (measured): refused, never a wrong pose reported; the image alone gets 6.9 cm there. Weight 0
// verifies the image alone, exactly as a query without depth; a depth of another size is refused.
TEST(MapRelocaliser, AQueryWithDepthIsRefinedWithItAndADepthOfAnotherSizeIsRefused) {
  VerifierScene sc;
  auto& [m, verifier, pin, h] = sc;
  const SE3d cam = SE3d::FromPose(m.world->VehiclePose(m.arc[1] + 1.0, 3.0, 1.6, 0.1));  // 1 m on, 0.6 m lower
  const synth::Rendered clean = m.world->Render(cam.ToPose(), pin, {});
  synth::Rendered car = clean;  // a dark box in the lower middle of the view, 4 m away
  for (int y = 110; y < 240; ++y) {
    for (int x = 90; x < 230; ++x) {
      for (int c = 0; c < 3; ++c) car.rgb.at(x, y, c) = static_cast<uint8_t>(30 + (x / 20 + y / 20) % 2 * 25);
      car.depth.at(x, y) = 4.0f;
    }
  }
  MapRelocaliseOptions image_only;
  image_only.depth_weight = 0;
  for (const auto& [name, frame] : {std::make_pair("clean", &clean), std::make_pair("a car", static_cast<const synth::Rendered*>(&car))}) {
    auto verify = [&](const MapRelocaliseOptions& o) {
      MapRelocaliseResult r;
      r.candidates = {CandidateOf(h, sc.YawOf(cam), true)};
      EXPECT_OK(verifier.Verify(FrameView(frame->rgb, &frame->depth), pin, o, &r));
      return r;
    };
    const MapRelocaliseResult with = verify(MapRelocaliseOptions());
    const MapRelocaliseResult without = verify(image_only);
    MapRelocaliseResult no_depth;
    no_depth.candidates = {CandidateOf(h, sc.YawOf(cam), true)};
    ASSERT_OK(verifier.Verify(frame->rgb, pin, MapRelocaliseOptions(), &no_depth));
    const double e_with = (cam.inverse() * with.T_world_camera).translation().norm();
    const double e_without = (cam.inverse() * without.T_world_camera).translation().norm();
    std::printf("depth test (%s): with depth ok %d %.4f m (%s), image alone ok %d %.4f m (%s)\n", name, with.ok, e_with,
                (with.message + " " + with.registration.message).c_str(), without.ok, e_without, without.message.c_str());
    EXPECT_TRUE(with.used_depth);
    EXPECT_FALSE(without.used_depth);
    EXPECT_FALSE(no_depth.used_depth);
    EXPECT_TRUE(!with.ok || e_with < 0.05) << name << ": a wrong pose reported, " << e_with << " m";
    EXPECT_TRUE(with.ok) << name << ": " << with.message;
    EXPECT_LT(e_with, 0.001) << name;  // measured 0.4 mm clean, 0.2 mm with the car
    EXPECT_LT(e_with, e_without) << name;
    if (frame != &clean) {
      MapRelocaliseOptions no_occlusion;
      no_occlusion.depth_occlusion_ratio = 0;
      const MapRelocaliseResult r = verify(no_occlusion);
      EXPECT_FALSE(r.ok) << "the car pulls the depth residuals one way: "
                         << (cam.inverse() * r.T_world_camera).translation().norm() << " m";
    }
    // Weight 0 is the image alone, exactly as a query without depth.
    EXPECT_EQ(without.ok, no_depth.ok);
    EXPECT_LT((without.T_world_camera.translation() - no_depth.T_world_camera.translation()).norm(), 1e-9);
  }
  MapRelocaliseResult r;
  r.candidates = {CandidateOf(h, 0, true)};
  const ImageF small(10, 10, 1, 5.0f);
  EXPECT_THAT(verifier.Verify(FrameView(clean.rgb, &small), pin, MapRelocaliseOptions(), &r),
              StatusIs(absl::StatusCode::kInvalidArgument, "depth"));
}

// The issue-25 case: a candidate whose heading is turned about (176 deg, as a street that looks
// alike both ways gives) and a camera 1 m lower than the rig. Its registration may converge with
// most points inliers (their weights are scaled by the residuals' own MAD), but the view at that
// pose does not correlate with the image over two thirds of its cells, and it is not reported.
// The same camera from the right heading is reported, its correlation near the measured one.
TEST(MapRelocaliser, APoseTurnedAboutIsNotReportedTheRightOneIs) {
  VerifierScene sc;
  auto& [m, verifier, pin, h] = sc;
  const Pose cam = m.world->VehiclePose(m.arc[1] + 1.0, 3.0, 1.2, 0.0);  // 1 m ahead, 1 m low
  const ImageU8 img = m.world->Render(cam, pin, {}).rgb;
  const double truth_yaw = sc.YawOf(SE3d::FromPose(cam));
  MapRelocaliseOptions no_gate;
  no_gate.min_correlation = -1;
  int wrong_without_gate = 0;
  for (double turn_deg : {0.0, 176.0, -176.0, 90.0}) {
    for (const MapRelocaliseOptions& o : {MapRelocaliseOptions(), no_gate}) {
      MapRelocaliseResult r;
      r.candidates = {CandidateOf(h, truth_yaw + turn_deg * M_PI / 180, true)};
      ASSERT_OK(verifier.Verify(img, pin, o, &r));
      const SE3d err = SE3d::FromPose(cam).inverse() * r.T_world_camera;
      const bool right = err.translation().norm() < 0.1 && SE3d::LogSO3(err.unit_quaternion()).norm() < 1 * M_PI / 180;
      std::printf("turned %.0f deg%s: ok %d (%s), %.3f m off, correlation %.3f (whole image %.3f)\n", turn_deg,
                  o.min_correlation < 0 ? " (no correlation test)" : "", r.ok, r.message.c_str(),
                  err.translation().norm(), r.correlation, r.correlation_whole);
      if (o.min_correlation < 0) {
        wrong_without_gate += r.ok && !right;
        continue;
      }
      if (turn_deg == 0) {
        EXPECT_TRUE(r.ok) << r.message;
        EXPECT_TRUE(right);
        EXPECT_GT(r.correlation, 0.75);  // measured 0.848
      } else {
        EXPECT_FALSE(r.ok) << "a wrong pose reported, turned " << turn_deg << " deg";
        if (std::abs(turn_deg) > 170) {
          // Measured: converged 1.1 m / 3.3 m off, refused by the correlation (0.087 / 0.035).
          EXPECT_TRUE(r.registration.converged());
          EXPECT_THAT(r.message, ::testing::HasSubstr("does not correlate"));
          EXPECT_LT(r.correlation, 0.2);
        }
      }
    }
  }
  std::printf("wrong poses reported without the correlation test: %d of 3\n", wrong_without_gate);
  EXPECT_GE(wrong_without_gate, 1);  // what the verifier reported before (measured: both turned about)
}

TEST(MapRelocaliser, FindsThePoseOfACameraWithNoPriorAndRefusesBadInput) {
  SmallMap m = MakeSmallMap(12);
  ASSERT_OK(TrainPlaces(*m.store, SmallTraining()));
  ASSERT_OK_AND_ASSIGN(PlaceRecognizer rec, PlaceRecognizer::Load(*m.store));
  MapRelocaliser reloc(*m.store, rec);
  const CameraModel pin = CameraModel::Pinhole(320, 240, 250, 250, 159.5, 119.5);
  // Random poses near the spheres (as in a map with key spheres a few metres apart): up to 1 m
  // along from a sphere, 0.3-0.8 m beside the mapped path, 0-0.4 m lower, looking any way.
  synth::RenderOptions ro;
  // Darker, another sun, cloud shadows (the query runs' light without their +8 bias and low sun:
  // with those, 1 of the 12 is reported, right; session 5).
  ro.lighting.gain = 0.85;
  ro.lighting.sun_azimuth_deg = 200;
  ro.lighting.cloud_shadow = 0.5;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u01(0, 1);
  int n = 0, ok = 0, accurate = 0;
  double ms = 0;
  for (int q = 0; q < 12; ++q) {
    const double s = 15 + 10.0 * (q % 12) + 2 * u01(rng) - 1;
    const Pose cam = m.world->VehiclePose(s, 2.2 + 0.5 * u01(rng), 1.8 + 0.4 * u01(rng), 2 * M_PI * u01(rng));
    const ImageU8 img = m.world->Render(cam, pin, ro).rgb;
    const auto t0 = std::chrono::steady_clock::now();
    ASSERT_OK_AND_ASSIGN(MapRelocaliseResult r, reloc.Relocalise(img, pin));
    ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    ++n;
    const SE3d err = SE3d::FromPose(cam).inverse() * r.T_world_camera;
    std::printf("  q%d: ok %d sphere %ld (first candidate %ld), error %.3f m %.2f deg; mad %.1f inliers %.2f valid %zu ambiguity %.2f %s\n",
                q, r.ok, (long)r.sphere, r.candidates.empty() ? -1L : (long)r.candidates[0].sphere,
                err.translation().norm(), SE3d::LogSO3(err.unit_quaternion()).norm() * 180 / M_PI,
                r.registration.residual_mad, r.registration.inlier_ratio, r.registration.num_valid, r.ambiguity,
                r.message.c_str());
    if (!r.ok) continue;
    ++ok;
    accurate += err.translation().norm() < 0.1 && SE3d::LogSO3(err.unit_quaternion()).norm() < 1 * M_PI / 180;
  }
  std::printf("map relocaliser: %d queries, %d reported ok, %d within 10 cm and 1 deg, %.1f ms per query\n", n, ok,
              accurate, ms / n);
  // Measured (session 5): 12 queries, 3 reported, all 3 within 3-10 cm and 0.2 deg (the others:
  // a wrong place registered, or the fine registration did not converge). A reported pose must be
  // right. Session 14 (the candidates' viewpoints, 3 candidates refined): 6 reported, all 6 within
  // 10 cm and 1 deg.
  // Session 22 (the correlation test): 5 reported, all 5 right. No wrong pose is reported.
  EXPECT_GE(accurate, 4);
  EXPECT_EQ(accurate, ok);
  // A cache smaller than the candidates of one query evicts only spheres no longer in use, and
  // gives the same poses.
  MapRelocaliseOptions tiny;
  tiny.max_cached_spheres = 2;
  MapRelocaliser small_cache(*m.store, rec);
  for (int q = 0; q < 3; ++q) {
    const Pose cam = m.world->VehiclePose(20 + 30.0 * q, 2.5, 2.0, 0.5 * q);
    const ImageU8 img = m.world->Render(cam, pin, ro).rgb;
    ASSERT_OK_AND_ASSIGN(MapRelocaliseResult a, reloc.Relocalise(img, pin));
    ASSERT_OK_AND_ASSIGN(MapRelocaliseResult b, small_cache.Relocalise(img, pin, tiny));
    EXPECT_EQ(a.ok, b.ok);
    EXPECT_EQ(a.sphere, b.sphere);
    EXPECT_LT((a.T_world_camera.translation() - b.T_world_camera.translation()).norm(), 1e-9);
  }
  {
    // A sequence: a car 0.5 m beside the mapped path and 0.4 m lower, looking ahead, a frame every
    // 3 m, its odometry in a frame of its own (a turn and a shift away from the map's). The
    // latest frame's pose from it and the 4 before it; then the same with an odometry that put
    // the earlier frames 500 m aside: the check refuses what the verifier found.
    // The map read through a SequenceMapAccess that counts the rankings: kept frames are ranked
    // when a relocalisation first needs them, once.
    std::atomic<int> ranked_frames{0};  // kept frames are ranked on two threads
    SequenceMapAccess counting = LocalSequenceMap(*m.store, rec);
    counting.rank = [&, local = counting.rank](FrameView image, const PlaceQueryOptions& q) {
      ++ranked_frames;
      return local(image, q);
    };
    SequenceRelocaliser seq(counting);
    const SE3d T_odom_world(Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ())),
                            Eigen::Vector3d(12, -40, 3));
    std::vector<Pose> cams;
    for (int f = 0; f < 5; ++f) cams.push_back(m.world->VehiclePose(52 + 3.0 * f, 2.5, 1.8));
    for (int f = 0; f < 4; ++f) {
      ASSERT_OK(seq.AddFrame(m.world->Render(cams[f], pin, ro).rgb, pin, T_odom_world * SE3d::FromPose(cams[f])));
    }
    EXPECT_EQ(seq.kept(), 4u);
    EXPECT_EQ(ranked_frames, 0);
    const ImageU8 latest = m.world->Render(cams[4], pin, ro).rgb;
    const SE3d T_odom_latest = T_odom_world * SE3d::FromPose(cams[4]);
    double support = -1;
    ASSERT_OK_AND_ASSIGN(MapRelocaliseResult r, seq.Relocalise(latest, pin, T_odom_latest, &support));
    const SE3d err = SE3d::FromPose(cams[4]).inverse() * r.T_world_camera;
    std::printf("sequence relocalisation: ok %d (%s), %.3f m, %.2f deg, support %.2f\n", r.ok, r.message.c_str(),
                err.translation().norm(), SE3d::LogSO3(err.unit_quaternion()).norm() * 180 / M_PI, support);
    EXPECT_TRUE(r.ok) << r.message;
    EXPECT_LT(err.translation().norm(), 0.1);
    EXPECT_GE(support, 0.5);
    EXPECT_EQ(ranked_frames, 5);  // the 4 kept and the latest
    // What was verified: first the sphere nearest to 2.5 m ahead of the best-ranked candidate's
    // camera, started at that camera; then only candidates of the sequence's place (cameras
    // within 8 m of that one).
    ASSERT_OK_AND_ASSIGN(std::vector<PlaceCandidate> ranked, seq.Rank(latest, pin, T_odom_latest));
    EXPECT_EQ(ranked_frames, 6);  // the latest again, the kept ones not
    ASSERT_FALSE(ranked.empty());
    ASSERT_GE(r.candidates.size(), 2u);
    auto camera_of = [&](const PlaceCandidate& c) {
      const SphereHeader h = m.store->GetSphereHeader(c.sphere).value();
      return CandidateCameraPose(c, SE3d::FromPose(h.pose));
    };
    const SE3d guess = camera_of(ranked[0]);
    ASSERT_OK_AND_ASSIGN(auto ahead, m.store->Nearest(guess * Eigen::Vector3d(0, 0, 2.5), 1));
    EXPECT_EQ(r.candidates[0].sphere, ahead[0].header.id);
    EXPECT_LT((camera_of(r.candidates[0]).translation() - guess.translation()).norm(), 1e-4);
    for (size_t i = 1; i < r.candidates.size(); ++i) {
      EXPECT_LE((camera_of(r.candidates[i]).translation() - guess.translation()).head<2>().norm(), 8.0 + 1e-6);
    }
    seq.Reset();
    EXPECT_EQ(seq.kept(), 0u);
    // An odometry that put the earlier frames 500 m aside: the check refuses what the verifier
    // found (every pose checked: trusted_mad 0) ...
    SequenceRelocaliseOptions checked;
    checked.trusted_mad = 0;
    checked.rank_on_add = true;
    std::atomic<int> strict_ranked{0};
    SequenceMapAccess strict_access = LocalSequenceMap(*m.store, rec);
    strict_access.rank = [&, local = strict_access.rank](FrameView image, const PlaceQueryOptions& q) {
      ++strict_ranked;
      return local(image, q);
    };
    SequenceRelocaliser strict(strict_access, checked);
    const SE3d aside(Eigen::Quaterniond::Identity(), Eigen::Vector3d(500, 0, 0));
    for (int f = 0; f < 4; ++f) {
      const ImageU8 img = m.world->Render(cams[f], pin, ro).rgb;
      const SE3d T_odom_cam = aside * T_odom_world * SE3d::FromPose(cams[f]);
      ASSERT_OK(seq.AddFrame(img, pin, T_odom_cam));
      ASSERT_OK(strict.AddFrame(img, pin, T_odom_cam));
      EXPECT_EQ(strict_ranked, f + 1);  // ranked as it was added
    }
    // (strict ranks its frames as they are added: rank_on_add.)
    ASSERT_OK_AND_ASSIGN(MapRelocaliseResult bad, strict.Relocalise(latest, pin, T_odom_latest, &support));
    // Measured: the pose verified, then refused by the frames 500 m aside (support 0).
    EXPECT_FALSE(bad.ok);
    EXPECT_GE(bad.best, 0);
    EXPECT_THAT(bad.message, ::testing::HasSubstr("do not support"));
    // ... unless the registration is as good as a wrong place never is (the default trusted_mad):
    // then the pose stands on its own, and it is the right one.
    ASSERT_OK_AND_ASSIGN(MapRelocaliseResult trusted, seq.Relocalise(latest, pin, T_odom_latest, &support));
    std::printf("500 m aside: strict ok %d (%s), trusted ok %d (MAD %.2f, support %.2f)\n", bad.ok, bad.message.c_str(),
                trusted.ok, trusted.registration.residual_mad, support);
    // Measured: reported with MAD 6.6 (trusted at <= 8) although nothing supports it.
    EXPECT_TRUE(trusted.ok) << trusted.message;
    EXPECT_LE(trusted.registration.residual_mad, SequenceRelocaliseOptions().trusted_mad);
    EXPECT_LT((SE3d::FromPose(cams[4]).inverse() * trusted.T_world_camera).translation().norm(), 0.1);
    EXPECT_EQ(support, 0.0);
    // A pose not trusted (trusted_mad 0 here) is confirmed by the last kept frame: registered from
    // where the pose and the odometry put it, it stays there. An odometry 2 m off (the frames
    // before still support the pose within 6 m) puts it where its registration does not stay.
    SequenceRelocaliseOptions confirming;
    confirming.trusted_mad = 0;
    for (double off : {0.0, 2.0}) {
      SequenceRelocaliser conf(LocalSequenceMap(*m.store, rec), confirming);
      const SE3d shift(Eigen::Quaterniond::Identity(), Eigen::Vector3d(off, 0, 0));
      for (int f = 0; f < 4; ++f) {
        ASSERT_OK(conf.AddFrame(m.world->Render(cams[f], pin, ro).rgb, pin, shift * T_odom_world * SE3d::FromPose(cams[f])));
      }
      ASSERT_OK_AND_ASSIGN(MapRelocaliseResult c, conf.Relocalise(latest, pin, T_odom_latest, &support));
      std::printf("confirmation with the odometry %.0f m off: ok %d (%s), support %.2f, the earlier frame moved %.2f m\n", off,
                  c.ok, c.message.c_str(), support, c.confirmation_m);
      if (off == 0) {
        EXPECT_TRUE(c.ok) << c.message;
        EXPECT_LT(c.confirmation_m, 0.1);
        EXPECT_GE(c.confirmation_m, 0.0);
      } else {
        // Measured: supported (1.0) and refused, the earlier frame 2.0 m from where it was put.
        EXPECT_GE(c.best, 0);
        EXPECT_GE(support, 0.5);
        EXPECT_FALSE(c.ok);
        EXPECT_THAT(c.message, ::testing::HasSubstr("does not confirm"));
        EXPECT_GT(c.confirmation_m, 0.25);
      }
    }
    // A latest frame that cannot be verified (something beside the camera fills its view: here
    // nothing but grey): a kept frame is verified instead and its pose carried to the latest by
    // the odometry (fallback_frames); without it, no pose. The confirmation by another kept frame
    // is off here: measured, that frame's registration stopped 3.5 cm / 0.07 deg from where the
    // pose put it but "not converged", which refuses it (the confirmation's own strictness).
    ImageU8 blind = latest;
    std::fill(blind.data.begin(), blind.data.end(), 128);
    for (int fallback : {0, 2}) {
      SequenceRelocaliseOptions fo;
      fo.fallback_frames = fallback;
      fo.confirm_m = 0;
      SequenceRelocaliser fb(LocalSequenceMap(*m.store, rec), fo);
      for (int f = 0; f < 4; ++f) {
        ASSERT_OK(fb.AddFrame(m.world->Render(cams[f], pin, ro).rgb, pin, T_odom_world * SE3d::FromPose(cams[f])));
      }
      ASSERT_OK_AND_ASSIGN(MapRelocaliseResult c, fb.Relocalise(blind, pin, T_odom_latest, &support));
      const SE3d e = SE3d::FromPose(cams[4]).inverse() * c.T_world_camera;
      std::printf("a blind latest frame, fallback %d: ok %d (%s), %.3f m, confirmation %.3f m\n", fallback, c.ok,
                  c.message.c_str(), e.translation().norm(), c.confirmation_m);
      if (fallback == 0) {
        EXPECT_FALSE(c.ok);
      } else {
        EXPECT_TRUE(c.ok) << c.message;
        EXPECT_LT(e.translation().norm(), 0.1);  // measured 2 mm
        EXPECT_GE(support, 0.5);                 // checked by the frames before it
      }
    }
    // Bad input: a non-finite odometry pose.
    const SE3d nan_pose(Eigen::Quaterniond::Identity(), Eigen::Vector3d(std::nan(""), 0, 0));
    EXPECT_THAT(seq.AddFrame(latest, pin, nan_pose), StatusIs(absl::StatusCode::kInvalidArgument, "not finite"));
    EXPECT_THAT(seq.AddFrame(ImageU8(10, 10, 3), pin, T_odom_latest),
                StatusIs(absl::StatusCode::kInvalidArgument, "does not match its camera"));
    EXPECT_THAT(seq.Relocalise(latest, pin, nan_pose).status(), StatusIs(absl::StatusCode::kInvalidArgument, "not finite"));
  }
  EXPECT_THAT(reloc.Relocalise(ImageU8(10, 10, 3), pin), StatusIs(absl::StatusCode::kInvalidArgument, "camera"));
  EXPECT_THAT(reloc.Relocalise(ImageU8(320, 240, 3), CameraModel::Equirectangular(320, 240)),
              StatusIs(absl::StatusCode::kInvalidArgument, "pinhole"));
}

}  // namespace
}  // namespace spheremap::localizer::places
