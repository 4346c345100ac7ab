#include "mapstore/geodesy.h"

#include <nlohmann/json.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "mapstore/codec.h"
#include "mapstore/geojson.h"
#include "matchers.h"

namespace spheremap::mapstore {
namespace {

constexpr double kDeg = M_PI / 180;

TEST(GeoFrame, IsEastNorthUpAtTheOrigin) {
  const Wgs84 origin{48.85, 2.35, 35};
  ASSERT_OK_AND_ASSIGN(GeoFrame f, GeoFrame::Create(origin));
  ASSERT_OK_AND_ASSIGN(Eigen::Vector3d o, f.ToMap(origin));
  EXPECT_LT(o.norm(), 1e-6);
  ASSERT_OK_AND_ASSIGN(Eigen::Vector3d up, f.ToMap({48.85, 2.35, 45}));
  EXPECT_LT((up - Eigen::Vector3d(0, 0, 10)).norm(), 1e-6);
  // Small steps north and east against the ellipsoid's radii of curvature (meridian M, prime
  // vertical N) at the origin's latitude.
  const double a = 6378137.0, f_inv = 298.257223563, e2 = (2 - 1 / f_inv) / f_inv;
  const double s = std::sin(origin.lat_deg * kDeg);
  const double M = a * (1 - e2) / std::pow(1 - e2 * s * s, 1.5), N = a / std::sqrt(1 - e2 * s * s);
  const double d = 1e-4;  // degrees: ~11 m north, ~7 m east
  ASSERT_OK_AND_ASSIGN(Eigen::Vector3d north, f.ToMap({origin.lat_deg + d, origin.lon_deg, origin.height_m}));
  EXPECT_NEAR(north.y(), M * d * kDeg, 1e-3);
  EXPECT_NEAR(north.x(), 0, 1e-6);
  ASSERT_OK_AND_ASSIGN(Eigen::Vector3d east, f.ToMap({origin.lat_deg, origin.lon_deg + d, origin.height_m}));
  EXPECT_NEAR(east.x(), N * std::cos(origin.lat_deg * kDeg) * d * kDeg, 1e-3);
  EXPECT_NEAR(east.y(), 0, 1e-3);
  EXPECT_LT(east.z(), 0);  // the earth curves away below the tangent plane
  EXPECT_GT(east.z(), -1e-5);
}

TEST(GeoFrame, RoundTripsWithinAMillimetreAnywhereOnACity) {
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-1, 1);
  for (const Wgs84& origin : {Wgs84{48.85, 2.35, 35}, Wgs84{-33.9, 151.2, 5}, Wgs84{64.1, -21.9, 20}, Wgs84{0, 179.99, 0}}) {
    ASSERT_OK_AND_ASSIGN(GeoFrame f, GeoFrame::Create(origin));
    double worst = 0, worst_deg = 0;
    for (int i = 0; i < 200; ++i) {
      // WGS84 -> map -> WGS84 within 20 km of the origin, and map -> WGS84 -> map.
      const Wgs84 g{origin.lat_deg + 0.15 * u(rng), origin.lon_deg + 0.15 * u(rng), origin.height_m + 100 * u(rng)};
      if (std::abs(g.lon_deg) > 180) continue;
      ASSERT_OK_AND_ASSIGN(Eigen::Vector3d p, f.ToMap(g));
      ASSERT_OK_AND_ASSIGN(Wgs84 back, f.ToWgs84(p));
      worst_deg = std::max({worst_deg, std::abs(back.lat_deg - g.lat_deg), std::abs(back.lon_deg - g.lon_deg)});
      EXPECT_NEAR(back.height_m, g.height_m, 1e-3);
      const Eigen::Vector3d q(20000 * u(rng), 20000 * u(rng), 50 * u(rng));
      ASSERT_OK_AND_ASSIGN(Wgs84 gq, f.ToWgs84(q));
      ASSERT_OK_AND_ASSIGN(Eigen::Vector3d q2, f.ToMap(gq));
      worst = std::max(worst, (q2 - q).norm());
    }
    EXPECT_LT(worst, 1e-3) << origin.lat_deg;
    EXPECT_LT(worst_deg, 1e-8) << origin.lat_deg;  // ~1 mm
  }
}

TEST(GeoFrame, BadInputsAreInvalidArgument) {
  EXPECT_THAT(GeoFrame::Create({91, 0, 0}).status(), ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "lat"));
  EXPECT_THAT(GeoFrame::Create({0, NAN, 0}).status(), ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "lat"));
  ASSERT_OK_AND_ASSIGN(GeoFrame f, GeoFrame::Create({10, 10, 0}));
  EXPECT_THAT(f.ToMap({0, 181, 0}).status(), ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "lon"));
  EXPECT_THAT(f.ToWgs84(Eigen::Vector3d(INFINITY, 0, 0)).status(),
              ::spheremap::testing::StatusIs(absl::StatusCode::kInvalidArgument, "finite"));
  GeoFrame moved = std::move(f);
  EXPECT_TRUE(moved.ToMap({10, 10, 0}).ok());
}

TEST(GeoJson, TheMapsSpheresEdgesAndTilesOnTheEarth) {
  Options o;
  o.has_geodetic_origin = true;
  o.origin_lat_deg = 48.85;
  o.origin_lon_deg = 2.35;
  o.origin_alt_m = 35;
  o.tile_size = 50;
  ASSERT_OK_AND_ASSIGN(auto store, MapStore::Open(o, kInMemoryPath));
  WriteBatch b;
  const std::vector<Eigen::Vector3d> at = {{10, 20, 1.5}, {60, 20, 1.5}, {60, -30, 2.0}};
  for (size_t i = 0; i < at.size(); ++i) {
    SphereHeader h;
    h.id = SphereId(i + 1);
    h.pose.translation = at[i];
    h.camera = CameraModel::Equirectangular(64, 32);
    ImageU8 img(64, 32, 1, 100);
    b.PutSphere(h, {{Channel::kIntensity, 0, *EncodeImage(img)}});
  }
  Edge e1, e2;
  e1.from = 1, e1.to = 2;
  e2.from = 2, e2.to = 3, e2.kind = EdgeKind::kLoopClosure;
  b.PutEdge(e1);
  b.PutEdge(e2);
  ASSERT_OK(store->Write(b).status());
  ASSERT_OK_AND_ASSIGN(std::string text, MapToGeoJson(*store));
  const nlohmann::json doc = nlohmann::json::parse(text);
  ASSERT_EQ(doc["type"], "FeatureCollection");
  ASSERT_OK_AND_ASSIGN(GeoFrame frame, GeoFrame::Create({48.85, 2.35, 35}));
  int points = 0, lines = 0, polygons = 0;
  for (const auto& f : doc["features"]) {
    ASSERT_EQ(f["type"], "Feature");
    const auto& g = f["geometry"];
    const std::string type = g["type"];
    if (type == "Point") {
      ++points;
      const auto& c = g["coordinates"];
      ASSERT_EQ(c.size(), 3u);
      // [lon, lat, height]: back in the map frame, the sphere's position within a millimetre.
      ASSERT_OK_AND_ASSIGN(Eigen::Vector3d p, frame.ToMap({c[1].get<double>(), c[0].get<double>(), c[2].get<double>()}));
      const SphereId id = f["properties"]["id"];
      EXPECT_LT((p - at[size_t(id - 1)]).norm(), 1e-3) << id;
      EXPECT_EQ(f["properties"]["kind"], "sphere");
    } else if (type == "LineString") {
      ++lines;
      EXPECT_EQ(g["coordinates"].size(), 2u);
      EXPECT_EQ(f["properties"]["kind"], "edge");
    } else if (type == "Polygon") {
      ++polygons;
      const auto& ring = g["coordinates"][0];
      ASSERT_EQ(ring.size(), 5u);
      EXPECT_EQ(ring[0], ring[4]) << "a linear ring is closed";
      double area2 = 0;  // shoelace in (lon, lat): positive = counter-clockwise (RFC 7946 3.1.6)
      for (size_t i = 0; i + 1 < ring.size(); ++i) {
        area2 += ring[i][0].get<double>() * ring[i + 1][1].get<double>() - ring[i + 1][0].get<double>() * ring[i][1].get<double>();
      }
      EXPECT_GT(area2, 0);
      for (const auto& pos : ring) {
        EXPECT_LE(std::abs(pos[0].get<double>()), 180);
        EXPECT_LE(std::abs(pos[1].get<double>()), 90);
      }
    } else {
      ADD_FAILURE() << "unexpected geometry " << type;
    }
  }
  EXPECT_EQ(points, 3);
  EXPECT_EQ(lines, 2);
  EXPECT_EQ(polygons, 3);  // tiles (0, 0), (1, 0), (1, -1)
  // A map without an origin cannot be placed on the earth.
  ASSERT_OK_AND_ASSIGN(auto local, MapStore::Open(Options(), kInMemoryPath));
  EXPECT_THAT(MapToGeoJson(*local).status(),
              ::spheremap::testing::StatusIs(absl::StatusCode::kFailedPrecondition, "no geodetic origin"));
}

}  // namespace
}  // namespace spheremap::mapstore
