#include "mapstore/geojson.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <unordered_map>

namespace spheremap::mapstore {
namespace {

// [lon, lat, height] rounded to 1e-9 deg and 1e-4 m (RFC 7946 coordinate order).
nlohmann::json Position(const Wgs84& g, bool with_height = true) {
  auto r = [](double v, double q) { return std::round(v / q) * q; };
  nlohmann::json p = nlohmann::json::array({r(g.lon_deg, 1e-9), r(g.lat_deg, 1e-9)});
  if (with_height) p.push_back(r(g.height_m, 1e-4));
  return p;
}

nlohmann::json Feature(nlohmann::json geometry, nlohmann::json properties) {
  return {{"type", "Feature"}, {"geometry", std::move(geometry)}, {"properties", std::move(properties)}};
}

}  // namespace

Result<std::string> MapToGeoJson(MapStore& store) {
  SM_ASSIGN_OR_RETURN(MapInfo info, store.GetMapInfo());
  SM_ASSIGN_OR_RETURN(Wgs84 origin, GeodeticOriginOf(info));
  SM_ASSIGN_OR_RETURN(GeoFrame frame, GeoFrame::Create(origin));
  SM_ASSIGN_OR_RETURN(std::vector<SphereHeader> spheres, store.SpheresInBox(Box3()));
  SM_ASSIGN_OR_RETURN(Graph graph, store.GraphInBox(Box3()));
  SM_ASSIGN_OR_RETURN(std::vector<TileInfo> tiles, store.TilesInBox(Box3()));
  nlohmann::json features = nlohmann::json::array();
  std::unordered_map<SphereId, Wgs84> where;
  for (const SphereHeader& h : spheres) {
    SM_ASSIGN_OR_RETURN(Wgs84 g, frame.ToWgs84(h.pose.translation));
    where[h.id] = g;
    const TileKey t = store.TileOf(h.pose.translation);
    features.push_back(Feature({{"type", "Point"}, {"coordinates", Position(g)}},
                               {{"kind", "sphere"}, {"id", h.id}, {"revision", h.revision}, {"stamp", h.stamp},
                                {"tile", {t.tx, t.ty}}}));
  }
  for (const Edge& e : graph.edges) {
    auto a = where.find(e.from), b = where.find(e.to);
    if (a == where.end() || b == where.end()) continue;  // an end deleted meanwhile
    features.push_back(Feature({{"type", "LineString"}, {"coordinates", {Position(a->second), Position(b->second)}}},
                               {{"kind", "edge"}, {"id", e.id}, {"edge_kind", EdgeKindName(e.kind)}, {"from", e.from},
                                {"to", e.to}}));
  }
  const double size = store.tile_size();
  for (const TileInfo& t : tiles) {
    // The cell's corners counter-clockwise seen from above (x east, y north), closed.
    nlohmann::json ring = nlohmann::json::array();
    const double x0 = t.origin.x(), y0 = t.origin.y();
    for (const auto& [dx, dy] : {std::pair{0.0, 0.0}, {size, 0.0}, {size, size}, {0.0, size}, {0.0, 0.0}}) {
      SM_ASSIGN_OR_RETURN(Wgs84 g, frame.ToWgs84(Eigen::Vector3d(x0 + dx, y0 + dy, 0)));
      ring.push_back(Position(g, /*with_height=*/false));
    }
    features.push_back(Feature({{"type", "Polygon"}, {"coordinates", nlohmann::json::array({ring})}},
                               {{"kind", "tile"}, {"tx", t.key.tx}, {"ty", t.key.ty}, {"spheres", t.sphere_count},
                                {"revision", t.revision}}));
  }
  nlohmann::json doc = {{"type", "FeatureCollection"},
                        {"name", info.name},
                        {"features", std::move(features)}};
  return doc.dump();
}

}  // namespace spheremap::mapstore
