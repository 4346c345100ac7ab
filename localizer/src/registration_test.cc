#include "localizer/registration.h"

#include <cstdio>
#include <random>
#include <string>
#include <unordered_map>

#include "core/camera.h"
#include "localizer/synth/world.h"
#include "mapstore/codec.h"
#include "matchers.h"

namespace spheremap::localizer {
namespace {

double TransErr(const SE3d& a, const SE3d& b) { return (a.inverse() * b).translation().norm(); }
double RotErrDeg(const SE3d& a, const SE3d& b) {
  return SE3d::LogSO3((a.inverse() * b).unit_quaternion()).norm() * 180.0 / M_PI;
}

struct Scene {
  std::shared_ptr<const synth::World> world = synth::World::Generate({});
  // Four pyramid levels: measured, the coarsest 128x64 level widens the basin from ~0.4 m to
  // beyond 1.2 m of translation between spheres (ESM); the paper's three suit its 800x600 camera.
  static constexpr int kLevels = 4;
  RegistrationReference Reference(const Pose& pose, int width, double depth_edge_tolerance = 0) const {
    const CameraModel cam = CameraModel::Equirectangular(width, width / 2);
    const synth::Rendered r = world->Render(pose, cam, {});
    ReferenceOptions ro;
    ro.levels = kLevels;
    ro.depth_edge_tolerance = depth_edge_tolerance;
    ro.salient_points = 100;
    const PreparedSphere p = *PrepareReference(r.rgb, r.depth, cam, ro);
    return *RegistrationReference::FromPrepared(p);
  }
  CurrentFrame Current(const Pose& pose, const CameraModel& cam, const synth::RenderOptions& ro = {}) const {
    return *CurrentFrame::Build(world->Render(pose, cam, ro).rgb, cam, kLevels);
  }
};

// An RGB-D pinhole pair on the street, 0.4 m apart (10 cm aside, 5 cm up, 1.7 deg): the key-frame
// as the reference (every point), the current frame's image and depth, and the true pose.
struct RgbdPair {
  CameraModel pin = CameraModel::Pinhole(320, 240, 250, 250, 159.5, 119.5);
  RegistrationReference ref;
  synth::Rendered cur;
  SE3d truth;
  explicit RgbdPair(const Scene& sc) {
    const Pose K = sc.world->VehiclePose(80, 2.5, 1.5), C = sc.world->VehiclePose(80.4, 2.4, 1.55, 0.03);
    const synth::Rendered rk = sc.world->Render(K, pin, {});
    cur = sc.world->Render(C, pin, {});
    ReferenceOptions ro;
    ro.levels = Scene::kLevels;
    ro.salient_points = 0;
    ref = *RegistrationReference::FromPrepared(*PrepareReference(rk.rgb, rk.depth, pin, ro));
    truth = SE3d::FromPose(C).inverse() * SE3d::FromPose(K);
  }
  // A box 3 m in front of the current camera over columns 40-159, rows 60-199 (22% of the image):
  // its depth, and with `texture` a checkerboard in the image too.
  void AddBox(bool texture) {
    for (int y = 60; y < 200; ++y) {
      for (int x = 40; x < 160; ++x) {
        if (texture) {
          for (int c = 0; c < 3; ++c) cur.rgb.at(x, y, c) = static_cast<uint8_t>(40 + (x / 12 + y / 12) % 2 * 60);
        }
        cur.depth.at(x, y) = 3.0f;
      }
    }
  }
  CurrentFrame Current() const { return *CurrentFrame::Build(cur.rgb, pin, Scene::kLevels, &cur.depth); }
};

// FromPrepared's points and reference Jacobians (written out per camera kind for speed) are the
// camera model's: P = Unproject(pixel, depth), J = [g dpi/dP, P x (g dpi/dP)] with g the central
// differences of the level's intensity (wrapped on a sphere), on every level of both kinds.
TEST(RegistrationReference, PointsAndJacobiansAreTheCameraModels) {
  const auto world = synth::World::Generate({});
  for (const CameraModel cam : {CameraModel::Equirectangular(256, 128), CameraModel::Pinhole(160, 120, 120, 120, 79.5, 59.5)}) {
    const synth::Rendered r = world->Render(world->VehiclePose(35, 2, 1.6), cam, {});
    ReferenceOptions ro;
    ro.levels = 3;
    ro.salient_points = 0;
    const PreparedSphere p = *PrepareReference(r.rgb, r.depth, cam, ro);
    const RegistrationReference ref = *RegistrationReference::FromPrepared(p);
    const bool wrap = cam.kind == CameraKind::kEquirectangular;
    size_t checked = 0;
    for (size_t l = 0; l < ref.levels().size(); ++l) {
      const auto& lv = ref.levels()[l];
      const ReferenceLevel& pl = p.levels[l];
      const CameraModel& c = pl.camera;
      ASSERT_GT(lv.size(), 100u);
      for (size_t i = 0; i < lv.size(); ++i) {
        const uint32_t pix = pl.saliency[lv.rank[i]];
        const int x = int(pix % uint32_t(c.width)), y = int(pix / uint32_t(c.width));
        const int xl = wrap ? (x + c.width - 1) % c.width : std::max(x - 1, 0);
        const int xr = wrap ? (x + 1) % c.width : std::min(x + 1, c.width - 1);
        const int yu = std::max(y - 1, 0), yd = std::min(y + 1, c.height - 1);
        const Eigen::RowVector2d g((pl.intensity.at(xr, y) - pl.intensity.at(xl, y)) / double(xr - xl + (xr < xl ? c.width : 0)),
                                   (pl.intensity.at(x, yd) - pl.intensity.at(x, yu)) / double(yd - yu));
        const Eigen::Vector3d P = c.Unproject(x, y, pl.depth.at(x, y));
        const Eigen::RowVector3d a = g * ProjectionJacobian(c, P);
        const Eigen::Vector3d Pa = P.cross(a.transpose());
        const double tol = 1e-4 * (1 + a.norm() + Pa.norm());
        ASSERT_NEAR(lv.x[i], P.x(), 1e-4 * (1 + P.norm())) << l << " " << i;
        ASSERT_NEAR(lv.y[i], P.y(), 1e-4 * (1 + P.norm()));
        ASSERT_NEAR(lv.z[i], P.z(), 1e-4 * (1 + P.norm()));
        ASSERT_EQ(lv.intensity[i], float(pl.intensity.at(x, y)));
        for (int k = 0; k < 3; ++k) ASSERT_NEAR(lv.j[size_t(k)][i], a[k], tol) << "level " << l << " point " << i << " k " << k;
        for (int k = 0; k < 3; ++k) ASSERT_NEAR(lv.j[size_t(k + 3)][i], Pa[k], tol) << "level " << l << " point " << i;
        ++checked;
      }
    }
    EXPECT_GT(checked, 1000u);
  }
}

// The salient level carries what FromPrepared computes per point (intensity, depth, gradient):
// the same pixel gives the same point and Jacobian, through the blobs too (DecodeSalientLevels).
TEST(RegistrationReference, SalientLevelPointsAreTheFullLevelsPoints) {
  const auto world = synth::World::Generate({});
  for (const CameraModel cam : {CameraModel::Equirectangular(256, 128), CameraModel::Pinhole(160, 120, 120, 120, 79.5, 59.5)}) {
    const synth::Rendered r = world->Render(world->VehiclePose(35, 2, 1.6), cam, {});
   for (int sectors : {1, 8}) {
    ReferenceOptions ro;
    ro.levels = 3;
    ro.salient_points = 4000;
    ro.salient_sectors = sectors;
    const PreparedSphere p = *PrepareReference(r.rgb, r.depth, cam, ro);
    const bool sectored = sectors > 1 && cam.kind == CameraKind::kEquirectangular;
    // Gradients stored exactly (the default's steps move the Jacobian by up to half a step: the
    // pose that gives is Registration.OnTheSalientLevelAloneLikeOnTheFullLevel's).
    EncodeOptions exact;
    exact.salient_gradient_step = 1;
    ASSERT_OK_AND_ASSIGN(auto blobs, EncodeReference(p, exact));
    SphereHeader h;
    h.id = 7;
    h.camera = cam;
    h.num_levels = 3;
    ASSERT_OK_AND_ASSIGN(std::vector<SalientPoints> levels, DecodeSalientLevels(h, blobs));
    ASSERT_EQ(levels.size(), 3u);
    ASSERT_OK_AND_ASSIGN(RegistrationReference lean, RegistrationReference::FromSalient(cam, levels));
    const RegistrationReference full = *RegistrationReference::FromPrepared(p);
    size_t compared = 0;
    for (size_t l = 0; l < 3; ++l) {
      const auto& a = lean.levels()[l];
      const auto& b = full.levels()[l];
      if (!sectored) {
        EXPECT_EQ(a.size(), std::min<size_t>(ro.SalientPointsAt(int(l)), p.levels[l].saliency.size()));
      }
      EXPECT_EQ(levels[l].sectors, sectored ? 8 : 0);
      // Full-level points by pixel; each lean point must be one of them with the same numbers
      // (depth within the salient level's inverse-depth step).
      std::unordered_map<uint32_t, size_t> at;
      for (size_t i = 0; i < b.size(); ++i) at[p.levels[l].saliency[b.rank[i]]] = i;
      for (size_t i = 0; i < a.size(); ++i) {
        const Eigen::Vector3d P(a.x[i], a.y[i], a.z[i]);
        auto it = at.find(levels[l].index[a.rank[i]]);
        ASSERT_NE(it, at.end()) << "level " << l << " point " << i;
        const size_t k = it->second;
        const Eigen::Vector3d Q(b.x[k], b.y[k], b.z[k]);
        ASSERT_LT((P - Q).norm(), 1e-4 * Q.squaredNorm() + 1e-4);  // inverse depth at 5e-5 1/m
        ASSERT_EQ(a.intensity[i], b.intensity[k]);
        // The Jacobian goes with 1 / depth: within the depth's relative error, 5e-5 1/m x depth.
        const double rel = 1e-4 + 1e-4 * Q.norm();
        for (int j = 0; j < 6; ++j) ASSERT_NEAR(a.j[size_t(j)][i], b.j[size_t(j)][k], rel * (1 + std::abs(b.j[size_t(j)][k])));
        ++compared;
      }
    }
    EXPECT_GT(compared, 4000u);
    // A level stored without gradients (an older map) cannot be registered on: said so.
    std::vector<SalientPoints> old = levels;
    old[1].grad2_u.clear();
    old[1].grad2_v.clear();
    EXPECT_THAT(RegistrationReference::FromSalient(cam, old),
                ::spheremap::testing::StatusIs(absl::StatusCode::kFailedPrecondition, "no gradients"));
    EXPECT_THAT(RegistrationReference::FromSalient(cam.AtLevel(1), levels),
                ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "the camera's level"));
    SphereHeader none = h;
    EXPECT_THAT(DecodeSalientLevels(none, {}), ::spheremap::testing::StatusIs(absl::StatusCode::kNotFound, "no salient level"));
   }
  }
}

TEST(HistogramMedianMad, MatchesTheExactValuesToTheBinWidth) {
  std::mt19937 rng(3);
  std::normal_distribution<float> N(2.0f, 7.0f);
  std::vector<float> v(10001);
  for (float& x : v) x = N(rng);
  const MedianMad mm = HistogramMedianMad(v.data(), v.size());
  std::vector<float> s = v;
  std::nth_element(s.begin(), s.begin() + 5000, s.end());
  const float med = s[5000];
  for (float& x : s) x = std::abs(x - med);
  std::nth_element(s.begin(), s.begin() + 5000, s.end());
  EXPECT_NEAR(mm.median, med, 0.13);
  EXPECT_NEAR(mm.mad, s[5000], 0.13);
}

// Each Jacobian mode from inside its measured basin: ESM from 0.8 m and 2 degrees away, the
// inverse-compositional (reference-side Jacobian only) from 0.4 m.
class SphereToSphere : public ::testing::TestWithParam<std::tuple<JacobianMode, double>> {};

TEST_P(SphereToSphere, RecoversTheRelativePoseExactly) {
  const auto [mode, forward] = GetParam();
  const Scene sc;
  const Pose A = sc.world->VehiclePose(40, 3, 2.2);
  const Pose B = sc.world->VehiclePose(40 + forward, 3.2, 2.25, 0.035);  // + 0.2 m sideways, 5 cm up, 2 deg
  const RegistrationReference ref = sc.Reference(A, 1024);
  const CurrentFrame cur = sc.Current(B, CameraModel::Equirectangular(1024, 512));
  const SE3d truth = SE3d::FromPose(B).inverse() * SE3d::FromPose(A);
  RegistrationOptions o;
  o.jacobian = mode;
  o.iterations = {10, 10, 15, 20};
  const RegistrationResult r = Register(ref, cur, SE3d(), o);  // from the identity
  EXPECT_TRUE(r.converged()) << RegistrationStatusName(r.status) << " " << r.message;
  EXPECT_LT(TransErr(r.T_cur_ref, truth), 1e-3);
  EXPECT_LT(RotErrDeg(r.T_cur_ref, truth), 0.01);
  EXPECT_GT(r.num_valid, 10000u);
  EXPECT_GT(r.inlier_ratio, 0.6);  // occlusions and resampling between the two views
  EXPECT_TRUE(r.covariance.allFinite());
  EXPECT_GT(r.covariance.diagonal().minCoeff(), 0);
}
INSTANTIATE_TEST_SUITE_P(Modes, SphereToSphere,
                         ::testing::Values(std::make_tuple(JacobianMode::kEsm, 0.8),
                                           std::make_tuple(JacobianMode::kInverseCompositional, 0.4)));

TEST(Registration, PinholeToSphereRecoversThePose) {
  const Scene sc;
  const Pose A = sc.world->VehiclePose(60, 3, 2.2);
  const Pose C = sc.world->VehiclePose(60.8, 2.4, 1.5, -0.03);
  const CameraModel pin = CameraModel::Pinhole(640, 480, 500, 500, 319.5, 239.5);
  const RegistrationReference ref = sc.Reference(A, 2048);
  const CurrentFrame cur = sc.Current(C, pin);
  const SE3d truth = SE3d::FromPose(C).inverse() * SE3d::FromPose(A);
  // Start 10 cm and ~2 degrees off the truth.
  SE3d::Tangent off;
  off << 0.06, -0.05, 0.06, 0.02, -0.02, 0.015;
  RegistrationOptions o;
  o.iterations = {10, 10, 15, 20};
  const RegistrationResult r = Register(ref, cur, truth * SE3d::exp(off), o);
  EXPECT_TRUE(r.converged()) << r.message;
  // Measured 1.9 mm / 0.004 deg (1.1 mm / 0.002 deg with depth edges out of the saliency order,
  // 0.2-3.3 mm at other poses 0-0.8 m from the sphere): this pinhole samples the scene 1.5x finer
  // than the 2048 sphere (500 against 326 px per radian), so their intensities differ by more
  // than the warp's error. The exact case is the next test.
  EXPECT_LT(TransErr(r.T_cur_ref, truth), 4e-3);
  EXPECT_LT(RotErrDeg(r.T_cur_ref, truth), 0.02);
}

// Issue 3's exact recovery for the pinhole -> sphere pair: a pinhole with the sphere's angular
// resolution (f = W / 2 pi), at the sphere and up to 0.8 m forward, 0.6 m aside and 0.7 m below
// it, from 10 cm / 2 degrees off, with depth edges out of level 0's saliency order
// (ReferenceOptions::depth_edge_tolerance 0.05). Measured 0.45-0.67 mm, 0.003-0.004 deg; with the
// default (edges kept) 0.51-1.04 mm, 0.004-0.005 deg.
TEST(Registration, PinholeAtTheSpheresResolutionRecoversThePoseExactly) {
  const Scene sc;
  const Pose A = sc.world->VehiclePose(60, 3, 2.2);
  const RegistrationReference ref = sc.Reference(A, 2048, 0.05);
  const double f = 2048 / (2 * M_PI);
  const CameraModel pin = CameraModel::Pinhole(640, 480, f, f, 319.5, 239.5);
  SE3d::Tangent off;
  off << 0.06, -0.05, 0.06, 0.02, -0.02, 0.015;
  for (double forward : {0.0, 0.3, 0.8}) {
    const Pose C = sc.world->VehiclePose(60 + forward, 3 - 0.75 * forward, 2.2 - 0.9 * forward, -0.03);
    const SE3d truth = SE3d::FromPose(C).inverse() * SE3d::FromPose(A);
    RegistrationOptions o;
    o.iterations = {10, 10, 15, 20};
    const RegistrationResult r = Register(ref, sc.Current(C, pin), truth * SE3d::exp(off), o);
    EXPECT_TRUE(r.converged()) << forward << ": " << r.message;
    EXPECT_LT(TransErr(r.T_cur_ref, truth), 1e-3) << forward;
    EXPECT_LT(RotErrDeg(r.T_cur_ref, truth), 0.01) << forward;
    // The stereo pair (0.5 m baseline, the rig frame at the left camera) in one system.
    Pose right = C;
    right.translation += C.rotation * Eigen::Vector3d(0.5, 0, 0);
    SE3d T_right_rig;
    T_right_rig.translation() = Eigen::Vector3d(-0.5, 0, 0);
    const CurrentFrame cl = sc.Current(C, pin), cr = sc.Current(right, pin);
    const RegistrationResult s = RegisterMulti({{&ref, SE3d()}}, {{&cl, SE3d()}, {&cr, T_right_rig}}, truth * SE3d::exp(off), o);
    std::printf("exact pinhole->sphere %.1f m forward: %.2f mm %.4f deg; stereo %.2f mm %.4f deg\n", forward,
                1000 * TransErr(r.T_cur_ref, truth), RotErrDeg(r.T_cur_ref, truth), 1000 * TransErr(s.T_cur_ref, truth), RotErrDeg(s.T_cur_ref, truth));
    EXPECT_TRUE(s.converged()) << forward << ": " << s.message;
    EXPECT_LT(TransErr(s.T_cur_ref, truth), 1e-3) << forward;
    EXPECT_LT(RotErrDeg(s.T_cur_ref, truth), 0.01) << forward;
  }
}

// Registration on the salient level alone against the full level, the same pair: sphere ->
// sphere and pinhole -> sphere (issue 23: within 2 mm and 0.05 deg of each other). The figures per
// salient-level size are printed (docs/PERFORMANCE.md).
TEST(Registration, OnTheSalientLevelAloneLikeOnTheFullLevel) {
  const Scene sc;
  const Pose A = sc.world->VehiclePose(60, 3, 2.2);
  struct Case {
    const char* name;
    CameraModel cam;
    Pose pose;
    int sphere_width;
  };
  const Case cases[] = {
      {"sphere", CameraModel::Equirectangular(1024, 512), sc.world->VehiclePose(60.8, 3.2, 2.25, 0.035), 1024},
      {"pinhole", CameraModel::Pinhole(640, 480, 500, 500, 319.5, 239.5), sc.world->VehiclePose(60.8, 2.4, 1.5, -0.03), 2048},
  };
  for (const Case& c : cases) {
    const CameraModel scam = CameraModel::Equirectangular(c.sphere_width, c.sphere_width / 2);
    const synth::Rendered rr = sc.world->Render(A, scam, {});
    const CurrentFrame cur = sc.Current(c.pose, c.cam);
    const SE3d truth = SE3d::FromPose(c.pose).inverse() * SE3d::FromPose(A);
    SE3d::Tangent off;
    off << 0.06, -0.05, 0.06, 0.02, -0.02, 0.015;
    RegistrationOptions o;
    o.iterations = {10, 10, 15, 20};
    ReferenceOptions ro;
    ro.levels = Scene::kLevels;
    ro.salient_points = 120000;
    ro.salient_sectors = 1;  // the whole-sphere level, cut to sizes below
    const PreparedSphere p = *PrepareReference(rr.rgb, rr.depth, scam, ro);
    const RegistrationResult full = Register(*RegistrationReference::FromPrepared(p), cur, truth * SE3d::exp(off), o);
    ASSERT_TRUE(full.converged()) << c.name << " full: " << full.message;
    for (size_t n : {120000, 60000, 30000, 16000, 8000}) {
      std::vector<SalientPoints> levels = p.salient;
      size_t bytes = 0;
      for (size_t l = 0; l < levels.size(); ++l) {
        ReferenceOptions cut;
        cut.salient_points = n;
        const size_t keep = std::min(levels[l].size(), cut.SalientPointsAt(int(l)));
        for (auto* v : {&levels[l].index}) v->resize(keep);
        levels[l].intensity.resize(keep);
        levels[l].depth.resize(keep);
        levels[l].grad2_u.resize(keep);
        levels[l].grad2_v.resize(keep);
        bytes += mapstore::EncodeSalientPoints(levels[l])->size();
      }
      ASSERT_OK_AND_ASSIGN(RegistrationReference lean, RegistrationReference::FromSalient(scam, levels));
      const RegistrationResult r = Register(lean, cur, truth * SE3d::exp(off), o);
      std::printf("salient level %s %zu points (%.1f KB): %.2f mm %.4f deg from the full level's pose (full %.2f mm, lean %.2f mm from the truth), %d its %s\n",
                  c.name, n, bytes / 1024.0, 1000 * TransErr(r.T_cur_ref, full.T_cur_ref), RotErrDeg(r.T_cur_ref, full.T_cur_ref),
                  1000 * TransErr(full.T_cur_ref, truth), 1000 * TransErr(r.T_cur_ref, truth), r.iterations[0], r.message.c_str());
      // A sphere registers on a whole-sphere level of 16,000 points (113 KB at 1024x512) within the
      // issue's bound; a 65-degree pinhole sees a tenth of the sphere and needs 60,000 of them
      // (30,000 leave it 211 points at the coarsest level): the sectors below are its lean level.
      if (n == (std::string(c.name) == "sphere" ? 16000 : 60000)) {
        EXPECT_TRUE(r.converged()) << c.name << ": " << r.message;
        EXPECT_LT(TransErr(r.T_cur_ref, full.T_cur_ref), 2e-3) << c.name;
        EXPECT_LT(RotErrDeg(r.T_cur_ref, full.T_cur_ref), 0.05) << c.name;
      }
    }
    // The default level (sectored), through the blobs: the sectors within the camera's half field
    // of view plus 10 degrees of its forward axis (a sphere camera: all of them), cut from the
    // stored blobs as a server sends them, decoded as a client does. The bound: 2 mm and
    // 0.05 deg from the full level's pose.
    ReferenceOptions dro;
    dro.levels = Scene::kLevels;
    const PreparedSphere dp = *PrepareReference(rr.rgb, rr.depth, scam, dro);
    ASSERT_OK_AND_ASSIGN(std::vector<mapstore::EncodedBlob> blobs, EncodeReference(dp));
    const bool sphere = c.cam.kind == CameraKind::kEquirectangular;
    const double half = sphere ? M_PI : std::atan(c.cam.width / (2 * c.cam.fx)) + 10 * M_PI / 180;
    const Eigen::Vector3d forward = c.pose.rotation * Eigen::Vector3d::UnitZ();
    const uint32_t mask = mapstore::SalientSectorMask(A.rotation, forward, half, dro.salient_sectors);
    // Both tiers (the salient level as stored) within the bound; tier 0 alone (what the
    // lean stream sends a tracker, which registers from a motion prior: its drives end at the
    // same ATE, docs/PERFORMANCE.md) from this test's far start (6 cm, 2 degrees) within 1 cm.
    for (int tiers : {dro.salient_tiers, 1}) {
      const uint32_t frames = mapstore::SalientTierMask(mask, dro.salient_sectors, tiers);
      size_t bytes = 0, points = 0;
      std::vector<mapstore::EncodedBlob> sent;
      for (const auto& b : blobs) {
        if (b.channel != Channel::kSalientPoints) continue;
        ASSERT_OK_AND_ASSIGN(std::string cut, mapstore::CutSalientSectors(b.bytes, frames));
        bytes += cut.size();
        sent.push_back({b.channel, b.level, std::move(cut)});
      }
      SphereHeader h;
      h.camera = scam;
      h.num_levels = Scene::kLevels;
      ASSERT_OK_AND_ASSIGN(std::vector<SalientPoints> levels, DecodeSalientLevels(h, sent));
      for (const auto& l : levels) points += l.size();
      ASSERT_OK_AND_ASSIGN(RegistrationReference lean, RegistrationReference::FromSalient(scam, levels));
      const RegistrationResult r = Register(lean, cur, truth * SE3d::exp(off), o);
      std::printf("salient sectors %s, %d tier(s): frames %04x, %zu points (%.1f KB) sent: %.2f mm %.4f deg from the full level's pose (full %.2f mm, lean %.2f mm from the truth) %s\n",
                  c.name, tiers, frames, points, bytes / 1024.0, 1000 * TransErr(r.T_cur_ref, full.T_cur_ref),
                  RotErrDeg(r.T_cur_ref, full.T_cur_ref), 1000 * TransErr(full.T_cur_ref, truth),
                  1000 * TransErr(r.T_cur_ref, truth), r.message.c_str());
      if (tiers == dro.salient_tiers) {
        EXPECT_TRUE(r.converged()) << c.name << " sectors: " << r.message;
        EXPECT_LT(TransErr(r.T_cur_ref, full.T_cur_ref), 2e-3) << c.name << " sectors";
        EXPECT_LT(RotErrDeg(r.T_cur_ref, full.T_cur_ref), 0.05) << c.name << " sectors";
      } else {
        EXPECT_LT(TransErr(r.T_cur_ref, full.T_cur_ref), 1e-2) << c.name << " tier 0";
        EXPECT_LT(RotErrDeg(r.T_cur_ref, full.T_cur_ref), 0.1) << c.name << " tier 0";
      }
    }
    if (!sphere) {
      EXPECT_LE(__builtin_popcount(mask), 3) << "a pinhole is sent the sectors it sees";
    }
  }
}

TEST(Registration, RobustToAGlobalIlluminationChangeAndMovers) {
  const Scene sc;
  const Pose A = sc.world->VehiclePose(100, 3, 2.2);
  const Pose B = sc.world->VehiclePose(100.4, 2.8, 2.2, 0.02);
  synth::Traffic traffic;
  traffic.cars.push_back({104.0, 0.0, 2.0, {0.9f, 0.9f, 0.1f}});
  traffic.cars.push_back({97.0, 0.0, 2.0, {0.1f, 0.9f, 0.1f}});
  synth::RenderOptions ro;
  ro.traffic = &traffic;
  ro.lighting.gain = 1.05;
  ro.lighting.bias = 4;
  const RegistrationReference ref = sc.Reference(A, 1024);
  const CurrentFrame cur = sc.Current(B, CameraModel::Equirectangular(1024, 512), ro);
  const SE3d truth = SE3d::FromPose(B).inverse() * SE3d::FromPose(A);
  RegistrationOptions o;
  o.loss = RobustLoss::kTukey;
  o.iterations = {10, 10, 15, 20};
  const RegistrationResult r = Register(ref, cur, SE3d(), o);
  EXPECT_LT(TransErr(r.T_cur_ref, truth), 0.01) << r.message;
  EXPECT_LT(RotErrDeg(r.T_cur_ref, truth), 0.1);
}

TEST(Registration, AffineBrightnessAbsorbsAnExposureChange) {
  const Scene sc;
  const Pose A = sc.world->VehiclePose(40, 3, 2.2);
  const Pose B = sc.world->VehiclePose(40.5, 3.1, 2.2, 0.02);
  synth::RenderOptions dark;
  dark.lighting.gain = 0.6;
  dark.lighting.bias = 25;
  const RegistrationReference ref = sc.Reference(A, 1024);
  const CurrentFrame cur = sc.Current(B, CameraModel::Equirectangular(1024, 512), dark);
  const SE3d truth = SE3d::FromPose(B).inverse() * SE3d::FromPose(A);
  RegistrationOptions o;
  o.iterations = {10, 10, 15, 20};
  o.affine_brightness = true;
  const RegistrationResult with = Register(ref, cur, SE3d(), o);
  EXPECT_TRUE(with.converged()) << with.message;
  EXPECT_LT(TransErr(with.T_cur_ref, truth), 2e-3);
  EXPECT_NEAR(with.gain, 1 / 0.6, 0.1);  // I* ~ I / 0.6 - 25 / 0.6
  o.affine_brightness = false;
  const RegistrationResult without = Register(ref, cur, SE3d(), o);
  EXPECT_GT(TransErr(without.T_cur_ref, truth), TransErr(with.T_cur_ref, truth));
}

TEST(Registration, TwoSphereSmoothLocalisationStacksBothSpheres) {
  const Scene sc;
  const Pose A = sc.world->VehiclePose(40, 3, 2.2), B = sc.world->VehiclePose(42, 3, 2.2);
  const Pose C = sc.world->VehiclePose(41.1, 2.8, 2.2, 0.02);  // between the two spheres
  const RegistrationReference ra = sc.Reference(A, 1024), rb = sc.Reference(B, 1024);
  const CurrentFrame cur = sc.Current(C, CameraModel::Equirectangular(1024, 512));
  const SE3d TA = SE3d::FromPose(A), TB = SE3d::FromPose(B), TC = SE3d::FromPose(C);
  const SE3d truth = TC.inverse() * TA;  // T_cur_first
  RegistrationOptions o;
  o.iterations = {10, 10, 15, 20};
  const RegistrationResult single = Register(ra, cur, SE3d(), o);
  const RegistrationResult both = RegisterMulti({{&ra, SE3d()}, {&rb, TA.inverse() * TB}}, {{&cur, SE3d()}}, SE3d(), o);
  EXPECT_TRUE(both.converged()) << both.message;
  EXPECT_LT(TransErr(both.T_cur_ref, truth), 1e-3);
  EXPECT_LT(RotErrDeg(both.T_cur_ref, truth), 0.01);
  EXPECT_GT(both.num_valid, single.num_valid * 3 / 2);  // the points of both spheres
}

TEST(Registration, StereoRigAgainstASphereInOneSystem) {
  const Scene sc;
  const Pose A = sc.world->VehiclePose(60, 3, 2.2);
  const Pose left = sc.world->VehiclePose(60.6, 2.5, 1.5, -0.02);
  const double baseline = 0.5;
  Pose right = left;
  right.translation += left.rotation * Eigen::Vector3d(baseline, 0, 0);
  const CameraModel pin = CameraModel::Pinhole(640, 480, 500, 500, 319.5, 239.5);
  const RegistrationReference ref = sc.Reference(A, 2048);
  const CurrentFrame cl = sc.Current(left, pin), cr = sc.Current(right, pin);
  SE3d T_right_rig;  // the rig frame is the left camera; the right camera sits at +baseline along x
  T_right_rig.translation() = Eigen::Vector3d(-baseline, 0, 0);
  const SE3d truth = SE3d::FromPose(left).inverse() * SE3d::FromPose(A);
  SE3d::Tangent off;
  off << 0.06, -0.05, 0.06, 0.02, -0.02, 0.015;
  RegistrationOptions o;
  o.iterations = {10, 10, 15, 20};
  const RegistrationResult r = RegisterMulti({{&ref, SE3d()}}, {{&cl, SE3d()}, {&cr, T_right_rig}}, truth * SE3d::exp(off), o);
  EXPECT_TRUE(r.converged()) << r.message;
  EXPECT_LT(TransErr(r.T_cur_ref, truth), 5e-3);
  EXPECT_LT(RotErrDeg(r.T_cur_ref, truth), 0.05);
  // Wrong extrinsics (the right camera taken for the left one) do not fit as well.
  const RegistrationResult bad = RegisterMulti({{&ref, SE3d()}}, {{&cl, SE3d()}, {&cr, SE3d()}}, truth * SE3d::exp(off), o);
  EXPECT_GT(bad.residual_mad, r.residual_mad);
}

TEST(Registration, FailureIsReportedNotHidden) {
  const Scene sc;
  const Pose A = sc.world->VehiclePose(40, 3, 2.2);
  const RegistrationReference ref = sc.Reference(A, 512);
  // A pinhole camera looking at the sky from far away: nothing of the reference projects into it.
  Pose far = A;
  far.translation += Eigen::Vector3d(0, 0, 400);
  const CameraModel pin = CameraModel::Pinhole(320, 240, 250, 250, 159.5, 119.5);
  const CurrentFrame cur = sc.Current(far, pin);
  const SE3d init = SE3d::FromPose(far).inverse() * SE3d::FromPose(A);
  const RegistrationResult r = Register(ref, cur, init, {});
  EXPECT_EQ(r.status, RegistrationStatus::kFailed);
  EXPECT_FALSE(r.message.empty());
}

}  // namespace
}  // namespace spheremap::localizer

namespace spheremap::localizer {
namespace {

// Success rate over random initial errors (uniform up to 0.3 m and 10 degrees, random axes).
double Basin(const RegistrationReference& ref, const CurrentFrame& cur, const SE3d& truth, const RegistrationOptions& o,
             int trials, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> N(0, 1);
  std::uniform_real_distribution<double> U(0, 1);
  int ok = 0;
  for (int i = 0; i < trials; ++i) {
    Eigen::Vector3d dt(N(rng), N(rng), N(rng)), dr(N(rng), N(rng), N(rng));
    dt = dt.normalized() * 0.3 * U(rng);
    dr = dr.normalized() * (10.0 * M_PI / 180) * U(rng);
    SE3d::Tangent off;
    off << dt, dr;
    const RegistrationResult r = Register(ref, cur, SE3d::exp(off) * truth, o);
    ok += r.converged() && TransErr(r.T_cur_ref, truth) < 0.01 && RotErrDeg(r.T_cur_ref, truth) < 0.1;
  }
  return double(ok) / trials;
}

TEST(RegistrationBasin, SphereToSphereFromUpTo30cmAnd10Degrees) {
  const Scene sc;
  const Pose A = sc.world->VehiclePose(40, 3, 2.2), B = sc.world->VehiclePose(40.5, 3.1, 2.2, 0.02);
  const RegistrationReference ref = sc.Reference(A, 512);
  const CurrentFrame cur = sc.Current(B, CameraModel::Equirectangular(512, 256));
  const SE3d truth = SE3d::FromPose(B).inverse() * SE3d::FromPose(A);
  RegistrationOptions o;
  o.iterations = {10, 10, 15, 20};
  const double with_rotation_init = Basin(ref, cur, truth, o, 200, 1);
  o.rotation_iterations = 0;
  const double without = Basin(ref, cur, truth, o, 50, 1);
  std::printf("sphere-to-sphere basin: %.1f%% with rotation initialisation, %.1f%% without\n",
              100 * with_rotation_init, 100 * without);
  // Measured 100% both: within 30 cm and 10 degrees the pyramid alone converges.
  EXPECT_GE(with_rotation_init, 0.95);
  EXPECT_GE(without, 0.95);
}

TEST(RegistrationBasin, PinholeToSphereFromUpTo30cmAnd10Degrees) {
  const Scene sc;
  const Pose A = sc.world->VehiclePose(60, 3, 2.2), C = sc.world->VehiclePose(60.5, 2.5, 1.5, -0.03);
  const RegistrationReference ref = sc.Reference(A, 1024);
  const CurrentFrame cur = sc.Current(C, CameraModel::Pinhole(320, 240, 250, 250, 159.5, 119.5));
  const SE3d truth = SE3d::FromPose(C).inverse() * SE3d::FromPose(A);
  RegistrationOptions o;
  o.iterations = {10, 10, 15, 20};
  const double with_rotation_init = Basin(ref, cur, truth, o, 200, 2);
  o.rotation_iterations = 0;
  const double without = Basin(ref, cur, truth, o, 50, 2);
  std::printf("pinhole-to-sphere basin: %.1f%% with rotation initialisation, %.1f%% without\n",
              100 * with_rotation_init, 100 * without);
  // Measured 100% both (2026-12-24).
  EXPECT_GE(with_rotation_init, 0.90);
  EXPECT_GE(without, 0.90);
}

}  // namespace
}  // namespace spheremap::localizer

namespace spheremap::localizer {
namespace {

// Dynamic environments (5.3): the model error (against the sphere) and the odometry error (against
// the last registered image, which shares the current lighting and movers) in one system, through
// RegisterMulti with the previous RGB-D frame as a second reference at its known pose.
TEST(Registration, ModelPlusOdometryErrorTracksThroughAStrongLightingChange) {
  const Scene sc;
  const Pose S = sc.world->VehiclePose(60, 3, 2.2);
  const Pose prev = sc.world->VehiclePose(60.3, 2.5, 1.5, 0.01), now = sc.world->VehiclePose(60.6, 2.5, 1.5, 0.02);
  const CameraModel pin = CameraModel::Pinhole(320, 240, 250, 250, 159.5, 119.5);
  synth::RenderOptions evening;
  evening.lighting.gain = 0.45;
  evening.lighting.bias = 10;
  evening.lighting.sun_azimuth_deg = 300;
  evening.lighting.cloud_shadow = 0.8;
  const RegistrationReference sphere = sc.Reference(S, 1024);
  // The previous frame, registered before (its pose is known), as a second reference.
  const synth::Rendered rp = sc.world->Render(prev, pin, evening);
  ReferenceOptions ro;
  ro.levels = Scene::kLevels;
  ro.salient_points = 0;
  const RegistrationReference last = *RegistrationReference::FromPrepared(*PrepareReference(rp.rgb, rp.depth, pin, ro));
  const CurrentFrame cur = sc.Current(now, pin, evening);
  const SE3d TS = SE3d::FromPose(S), Tp = SE3d::FromPose(prev), Tn = SE3d::FromPose(now);
  const SE3d truth = Tn.inverse() * TS;
  const SE3d init = Tp.inverse() * TS;  // the previous pose as the prior
  RegistrationOptions o;
  o.iterations = {10, 10, 15, 20};
  o.loss = RobustLoss::kTukey;
  const RegistrationResult model_only = Register(sphere, cur, init, o);
  const RegistrationResult both = RegisterMulti({{&sphere, SE3d()}, {&last, TS.inverse() * Tp}}, {{&cur, SE3d()}}, init, o);
  std::printf("model only: %.4f m, model + odometry: %.4f m\n", TransErr(model_only.T_cur_ref, truth),
              TransErr(both.T_cur_ref, truth));
  EXPECT_TRUE(both.converged()) << both.message;
  EXPECT_LT(TransErr(both.T_cur_ref, truth), 0.01);   // measured 1.3 mm
  EXPECT_GT(TransErr(model_only.T_cur_ref, truth), 0.05);  // measured 3 m: the sphere alone is lost
}

}  // namespace
}  // namespace spheremap::localizer

namespace spheremap::localizer {
namespace {

// The geometric (depth) residual: pinhole RGB-D key-frame to pinhole RGB-D frame on depth alone
// (which checks its Jacobian end to end), and jointly with the photometric residual.
// Issue 3's exact recovery for the pinhole -> pinhole pair (RGB-D odometry): a 640x480 RGB-D
// key-frame and views 0.1 and 0.2 m on (10 cm aside, 5 cm up, 1.7 deg), photometric only, from
// the identity. Measured 0.41-0.47 mm, 0.002 deg; 0.4 m on: 1.17 mm (0.93 mm with depth edges out
// of the saliency order).
TEST(Registration, PinholeToPinholeRecoversThePoseExactly) {
  const Scene sc;
  const CameraModel pin = CameraModel::Pinhole(640, 480, 500, 500, 319.5, 239.5);
  const Pose K = sc.world->VehiclePose(80, 2.5, 1.5);
  const synth::Rendered rk = sc.world->Render(K, pin, {});
  ReferenceOptions ro;
  ro.levels = Scene::kLevels;
  ro.salient_points = 0;
  const RegistrationReference ref = *RegistrationReference::FromPrepared(*PrepareReference(rk.rgb, rk.depth, pin, ro));
  for (double forward : {0.1, 0.2}) {
    const Pose C = sc.world->VehiclePose(80 + forward, 2.4, 1.55, 0.03);
    const SE3d truth = SE3d::FromPose(C).inverse() * SE3d::FromPose(K);
    RegistrationOptions o;
    o.iterations = {10, 10, 15, 20};
    const RegistrationResult r = Register(ref, sc.Current(C, pin), SE3d(), o);
    std::printf("pinhole->pinhole %.1f m on: %.2f mm %.4f deg\n", forward, 1000 * TransErr(r.T_cur_ref, truth), RotErrDeg(r.T_cur_ref, truth));
    EXPECT_TRUE(r.converged()) << forward << ": " << r.message;
    EXPECT_LT(TransErr(r.T_cur_ref, truth), 1e-3) << forward;
    EXPECT_LT(RotErrDeg(r.T_cur_ref, truth), 0.01) << forward;
  }
}

TEST(Registration, GeometricResidualAloneAndJointly) {
  const Scene sc;
  const RgbdPair pair(sc);
  const auto& [pin, ref, rc, truth] = pair;
  const CurrentFrame cur = pair.Current();
  RegistrationOptions o;
  o.iterations = {10, 10, 15, 20};
  o.geometric_weight = 1;
  o.photometric_weight = 0;
  // Depth alone is not run at the coarsest level (40x30): there the street's depth barely
  // constrains the vertical, and from the identity 0.4 m away the estimate slid 1 m upwards
  // there, the finer levels then recovering or not depending on float summation order.
  o.iterations = {10, 10, 15, 0};
  const RegistrationResult depth_only = Register(ref, cur, SE3d(), o);
  EXPECT_TRUE(depth_only.converged()) << depth_only.message;
  EXPECT_LT(TransErr(depth_only.T_cur_ref, truth), 5e-3);
  EXPECT_LT(RotErrDeg(depth_only.T_cur_ref, truth), 0.1);
  o.photometric_weight = 1;
  o.iterations = {10, 10, 15, 20};
  const RegistrationResult joint = Register(ref, cur, SE3d(), o);
  EXPECT_TRUE(joint.converged()) << joint.message;
  EXPECT_LT(TransErr(joint.T_cur_ref, truth), 2e-3);
  // Without depth in the current frame the option is refused, not ignored.
  const CurrentFrame no_depth = *CurrentFrame::Build(rc.rgb, pin, Scene::kLevels);
  EXPECT_EQ(Register(ref, no_depth, SE3d(), o).status, RegistrationStatus::kFailed);
}

// A box 3 m in front of the current camera that the reference does not hold (a car overtaken):
// with occlusion_ratio the reference points behind it drop out of both residuals (num_valid falls
// by about the box's share of the usable points) and the joint pose is as exact as without the
// box (measured 0.85 mm against 0.46); without the test the box's pixels stay in both residuals
// and pull the registration away.
TEST(Registration, PointsHiddenByANearerObjectDropOut) {
  const Scene sc;
  RgbdPair pair(sc);
  const SE3d truth = pair.truth;
  RegistrationOptions o;
  o.iterations = {10, 10, 15, 20};
  o.geometric_weight = 1;
  const RegistrationResult base = Register(pair.ref, pair.Current(), SE3d(), o);
  pair.AddBox(true);
  const CurrentFrame boxed = pair.Current();
  const RegistrationReference& ref = pair.ref;
  const RegistrationResult kept = Register(ref, boxed, SE3d(), o);
  o.occlusion_ratio = 0.3;
  const RegistrationResult dropped = Register(ref, boxed, SE3d(), o);
  std::printf("occluder: clean %.2f mm (%zu points), box kept %.2f mm (%zu), box dropped %.2f mm (%zu)\n",
              1000 * TransErr(base.T_cur_ref, truth), base.num_valid, 1000 * TransErr(kept.T_cur_ref, truth),
              kept.num_valid, 1000 * TransErr(dropped.T_cur_ref, truth), dropped.num_valid);
  ASSERT_TRUE(base.converged()) << base.message;
  ASSERT_TRUE(dropped.converged()) << dropped.message;
  EXPECT_LT(TransErr(dropped.T_cur_ref, truth), 2e-3);
  EXPECT_LT(RotErrDeg(dropped.T_cur_ref, truth), 0.05);
  // The box covers 22% of the image; the points behind it are no longer usable (measured 75% of
  // the clean frame's).
  EXPECT_LT(double(dropped.num_valid), 0.9 * double(base.num_valid));
  EXPECT_GT(double(dropped.num_valid), 0.6 * double(base.num_valid));
  // Kept, they pull the pose off (measured: 18 m, 218 points left).
  EXPECT_TRUE(kept.status == RegistrationStatus::kFailed || TransErr(kept.T_cur_ref, truth) > 0.05);
}

}  // namespace
}  // namespace spheremap::localizer

// The AVX2 kernels against the scalar definitions they vectorise (skipped on a CPU without AVX2).
#include "cpu_features.h"
#include "registration_kernels.h"

namespace spheremap::localizer {
namespace {

TEST(RegistrationKernels, SimdAndScalarRegistrationsAgree) {
  if (!SimdAvailable()) GTEST_SKIP() << "no AVX2 on this CPU (or SPHEREMAP_NO_SIMD set)";
  const Scene sc;
  const Pose S = sc.world->VehiclePose(60, 3, 2.2), C = sc.world->VehiclePose(60.4, 2.6, 1.6, 0.02);
  const CameraModel sphere = CameraModel::Equirectangular(1024, 512);
  const CameraModel pin = CameraModel::Pinhole(320, 240, 250, 250, 159.5, 119.5);
  const synth::Rendered rs = sc.world->Render(S, sphere, {}), rc = sc.world->Render(C, pin, {});
  ReferenceOptions ro;
  ro.salient_points = 0;
  const RegistrationReference ref = *RegistrationReference::FromPrepared(*PrepareReference(rs.rgb, rs.depth, sphere, ro));
  const CurrentFrame cur = *CurrentFrame::Build(rc.rgb, pin, 3);
  const SE3d truth = SE3d::FromPose(C).inverse() * SE3d::FromPose(S);
  const SE3d init = truth * SE3d::exp((SE3d::Tangent() << 0.05, -0.03, 0.04, 0.01, -0.01, 0.015).finished());
  for (RobustLoss loss : {RobustLoss::kHuber, RobustLoss::kTukey}) {
    RegistrationOptions o;
    o.loss = loss;
    o.affine_brightness = loss == RobustLoss::kTukey;  // as the localiser runs it
    o.iterations = {10, 10, 15};
    const RegistrationResult a = Register(ref, cur, init, o);
    o.simd = false;
    const RegistrationResult b = Register(ref, cur, init, o);
    ASSERT_TRUE(a.converged()) << a.message;
    ASSERT_TRUE(b.converged()) << b.message;
    EXPECT_EQ(a.num_valid, b.num_valid);
    EXPECT_LT(TransErr(a.T_cur_ref, b.T_cur_ref), 1e-4);
    EXPECT_LT(RotErrDeg(a.T_cur_ref, b.T_cur_ref), 1e-3);
    EXPECT_NEAR(a.residual_mad, b.residual_mad, 0.25);
    EXPECT_LT(TransErr(a.T_cur_ref, truth), 5e-3);
  }
}

// The geometric residual's kernel (with the occlusion test) against the scalar loop: an RGB-D
// pinhole pair with a box in front of the current camera, joint cost.
TEST(RegistrationKernels, SimdAndScalarGeometricRegistrationsAgree) {
  if (!SimdAvailable()) GTEST_SKIP() << "no AVX2 on this CPU (or SPHEREMAP_NO_SIMD set)";
  const Scene sc;
  RgbdPair pair(sc);
  pair.AddBox(false);
  const RegistrationReference& ref = pair.ref;
  const CurrentFrame cur = pair.Current();
  const SE3d truth = pair.truth;
  for (double occlusion : {0.0, 0.3}) {
    RegistrationOptions o;
    o.iterations = {10, 10, 15, 0};
    o.geometric_weight = 1;
    o.occlusion_ratio = occlusion;
    o.affine_brightness = true;
    const RegistrationResult a = Register(ref, cur, SE3d(), o);
    o.simd = false;
    const RegistrationResult b = Register(ref, cur, SE3d(), o);
    EXPECT_EQ(a.status, b.status) << occlusion;
    EXPECT_NEAR(double(a.num_valid), double(b.num_valid), 0.002 * double(b.num_valid)) << occlusion;
    EXPECT_LT(TransErr(a.T_cur_ref, b.T_cur_ref), 1e-4) << occlusion;
    EXPECT_LT(RotErrDeg(a.T_cur_ref, b.T_cur_ref), 1e-3) << occlusion;
    if (occlusion > 0) {
      EXPECT_LT(TransErr(a.T_cur_ref, truth), 2e-3);  // the hidden points left out
    }
  }
}

TEST(RegistrationKernels, HistogramMatchesTheScalarBinning) {
  if (!SimdAvailable()) GTEST_SKIP() << "no AVX2 on this CPU (or SPHEREMAP_NO_SIMD set)";
  std::vector<float> e = {0.f, -0.f, 0.0625f, -0.0625f, 0.07f, -0.07f, 255.9f, 300.f, -1e9f, NAN, 3.3f, -7.1f, 1.f};
  std::vector<uint8_t> valid(e.size(), 1);
  valid[3] = 0;
  std::vector<uint32_t> simd(2 * 2048 + 1, 0), scalar(simd.size(), 0);
  const size_t added = kernels::HistogramAvx2(e.data(), valid.data(), e.size(), 8, 2048, simd.data());
  size_t expected = 0;
  for (size_t i = 0; i < e.size(); ++i) {
    if (!valid[i]) continue;
    const long b = std::isnan(e[i]) ? -2048 : std::clamp<long>(std::lround(double(e[i]) * 8), -2048, 2048);
    ++scalar[b + 2048];
    ++expected;
  }
  EXPECT_EQ(added, expected);
  EXPECT_EQ(simd, scalar);
}

TEST(RegistrationKernels, BrightnessMomentsMatchTheirDefinition) {
  if (!SimdAvailable()) GTEST_SKIP() << "no AVX2 on this CPU (or SPHEREMAP_NO_SIMD set)";
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> E(-40.f, 40.f), X(0.f, 255.f);
  const size_t n = 5003;  // not a multiple of 8, and over the 64-group flush
  std::vector<float> e(n), x(n);
  std::vector<uint8_t> valid(n);
  for (size_t i = 0; i < n; ++i) {
    e[i] = E(rng);
    x[i] = X(rng);
    valid[i] = (rng() % 7) != 0;
  }
  e[5] = 0.f;
  const float gain = 1.1f, bias = -3.f, k = 6.5f;
  for (size_t begin : {size_t(0), size_t(3)}) {
    double simd[5] = {0, 0, 0, 0, 0}, plain[5] = {0, 0, 0, 0, 0};
    kernels::BrightnessMomentsAvx2(e.data(), x.data(), valid.data(), begin, n, gain, bias, k, simd);
    for (size_t i = begin; i < n; ++i) {
      if (!valid[i]) continue;
      const double ae = std::abs(double(e[i])), w = ae <= k ? 1.0 : k / ae;
      const double y = double(gain) * x[i] + bias - e[i];
      const double v[5] = {w, w * x[i], w * y, w * x[i] * x[i], w * y * y};
      for (int q = 0; q < 5; ++q) plain[q] += v[q];
    }
    for (int q = 0; q < 5; ++q) EXPECT_NEAR(simd[q], plain[q], 1e-5 * std::abs(plain[q])) << q;
  }
}

TEST(RegistrationKernels, VisibilityAndGradientRowsMatchTheirDefinitions) {
  if (!SimdAvailable()) GTEST_SKIP() << "no AVX2 on this CPU (or SPHEREMAP_NO_SIMD set)";
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> U(-4.f, 4.f);
  std::vector<float> x(1003), y(1003), z(1003);
  for (size_t i = 0; i < x.size(); ++i) {
    x[i] = U(rng);
    y[i] = U(rng);
    z[i] = U(rng);
  }
  kernels::PinholeView v = {{0.98f, -0.2f, 0.f, 0.2f, 0.98f, 0.f, 0.f, 0.f, 1.f}, {0.1f, -0.2f, 0.3f}, 250, 250, 160, 120,
                            -32, 351, -24, 263};
  std::vector<uint32_t> got(x.size());
  got.resize(kernels::VisiblePinholeAvx2(v, x.data(), y.data(), z.data(), x.size(), got.data()));
  std::vector<uint32_t> want;
  for (size_t i = 0; i < x.size(); ++i) {
    const float px = v.R[0] * x[i] + v.R[1] * y[i] + v.R[2] * z[i] + v.t[0];
    const float py = v.R[3] * x[i] + v.R[4] * y[i] + v.R[5] * z[i] + v.t[1];
    const float pz = v.R[6] * x[i] + v.R[7] * y[i] + v.R[8] * z[i] + v.t[2];
    if (pz < 1e-3f) continue;
    const float u = v.fx * px / pz + v.cx, vv = v.fy * py / pz + v.cy;
    if (u >= v.umin && u <= v.umax && vv >= v.vmin && vv <= v.vmax) want.push_back(uint32_t(i));
  }
  EXPECT_GT(want.size(), 50u);
  EXPECT_EQ(got, want);
  // One row of (I, dI/du, dI/dv).
  const int w = 37;
  std::vector<uint8_t> row(w), up(w), dn(w);
  for (int i = 0; i < w; ++i) {
    row[i] = uint8_t(rng() & 255);
    up[i] = uint8_t(rng() & 255);
    dn[i] = uint8_t(rng() & 255);
  }
  std::vector<float> out(3 * w, -1.f);
  const int end = kernels::InterleaveGradientRowAvx2(row.data(), up.data(), dn.data(), w, 0.5f, out.data());
  EXPECT_EQ(end, 33);  // 1 + 8 k <= w - 1
  for (int i = 1; i < end; ++i) {
    EXPECT_EQ(out[3 * i], float(row[i])) << i;
    EXPECT_EQ(out[3 * i + 1], 0.5f * (float(row[i + 1]) - float(row[i - 1]))) << i;
    EXPECT_EQ(out[3 * i + 2], 0.5f * (float(dn[i]) - float(up[i]))) << i;
  }
  EXPECT_EQ(out[0], -1.f);
  EXPECT_EQ(out[3 * end], -1.f);
}

}  // namespace
}  // namespace spheremap::localizer
