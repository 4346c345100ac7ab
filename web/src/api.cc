#include "api.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <exception>
#include <future>

#include <nlohmann/json.hpp>

#include "images.h"
#include "request_parse.h"
#include "mapstore/blob.h"
#include "mapstore/geodesy.h"

namespace spheremap::web {
namespace {

using nlohmann::json;

constexpr int64_t kMaxTilesAnswer = 20000;  // tiles in one /tiles answer (more: use the overview)
constexpr int64_t kTilesPerStrip = 16384;   // tile cells per ListTiles of AllTiles

// Numbers rounded to what the page draws (mm, 1e-9 for unit quaternions) keep answers small.
// (Divided by the power of ten, not multiplied by the step: the shortest decimal is printed.)
double R(double v, double step) {
  const double scale = std::round(1.0 / step);
  return std::round(v * scale) / scale;
}

Result<int64_t> IntParam(const ApiRequest& r, const char* name, int64_t fallback, int64_t lo, int64_t hi) {
  auto it = r.query.find(name);
  if (it == r.query.end()) return fallback;
  return ParseInt(it->second, name, lo, hi);
}

Result<Box3> BoxParam(const ApiRequest& r, bool required) {
  auto it = r.query.find("box");
  if (it == r.query.end()) {
    if (required) return absl::InvalidArgumentError("box=x0,y0,x1,y1 is required");
    return Box3();
  }
  return ParseBox(it->second);
}

std::string Hex64(uint64_t v) {
  static const char* digits = "0123456789abcdef";
  std::string s(16, '0');
  for (int i = 15; i >= 0; --i, v >>= 4) s[i] = digits[v & 15];
  return s;
}

json Vec(const Eigen::Vector3d& v) { return json::array({R(v.x(), 1e-4), R(v.y(), 1e-4), R(v.z(), 1e-4)}); }
json Quat(const Eigen::Quaterniond& q) {
  return json::array({R(q.x(), 1e-9), R(q.y(), 1e-9), R(q.z(), 1e-9), R(q.w(), 1e-9)});
}

json TileJson(const TileInfo& t, double tile_size) {
  return {{"tx", t.key.tx},
          {"ty", t.key.ty},
          {"x0", t.origin.x()},
          {"y0", t.origin.y()},
          {"size", tile_size},
          {"revision", t.revision},
          {"content_hash", Hex64(t.content_hash)},
          {"spheres", t.sphere_count}};
}

json InfoJson(const MapInfo& m) {
  json j = {{"name", m.name},
            {"uuid", m.uuid},
            {"revision", m.revision},
            {"tile_size", m.tile_size},
            {"spheres", m.sphere_count},
            {"edges", m.edge_count},
            {"tiles", m.tile_count},
            {"created_unix", m.created_unix},
            {"creator", m.creator}};
  if (m.bounds.IsValid() && m.sphere_count > 0) {
    j["bounds"] = {{"min", Vec(m.bounds.min)}, {"max", Vec(m.bounds.max)}};
  } else {
    j["bounds"] = nullptr;
  }
  if (m.has_geodetic_origin) {
    j["origin"] = {{"lat_deg", m.origin_lat_deg}, {"lon_deg", m.origin_lon_deg}, {"height_m", m.origin_alt_m}};
  } else {
    j["origin"] = nullptr;
  }
  return j;
}

ApiResponse Json(const json& j) {
  ApiResponse r;
  r.body = j.dump();
  return r;
}

// The step (degrees) of a graticule with a few lines over `span` degrees.
double NiceStep(double span) {
  static const double steps[] = {1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3,
                                 1e-2, 2e-2, 5e-2, 0.1,  0.2,  0.5,  1,    2,    5, 10};
  for (double s : steps) {
    if (span / s <= 8) return s;
  }
  return 10;
}

}  // namespace

int HttpStatusOf(const Status& st) {
  switch (st.code()) {
    case absl::StatusCode::kOk: return 200;
    case absl::StatusCode::kInvalidArgument: return 400;
    case absl::StatusCode::kUnauthenticated: return 401;
    case absl::StatusCode::kPermissionDenied: return 403;
    case absl::StatusCode::kNotFound: return 404;
    case absl::StatusCode::kFailedPrecondition:
    case absl::StatusCode::kAlreadyExists:
    case absl::StatusCode::kAborted: return 409;
    case absl::StatusCode::kOutOfRange: return 413;  // an answer over the inspector's limits
    case absl::StatusCode::kResourceExhausted: return 429;
    case absl::StatusCode::kDataLoss: return 502;
    case absl::StatusCode::kUnavailable: return 503;
    case absl::StatusCode::kDeadlineExceeded:
    case absl::StatusCode::kCancelled: return 504;
    default: return 500;
  }
}

ApiResponse ErrorResponse(const Status& st) {
  ApiResponse r;
  r.status = HttpStatusOf(st);
  r.body = json({{"error", std::string(st.message())}, {"code", absl::StatusCodeToString(st.code())}}).dump();
  return r;
}

InspectorApi::InspectorApi(std::unique_ptr<client::MapClient> backend, const InspectorOptions& options,
                           std::vector<std::unique_ptr<client::MapClient>> replicas)
    : backend_(std::move(backend)), replicas_(std::move(replicas)), options_(options) {}

Result<ApiResponse> InspectorApi::Vehicles(const std::string& map, const ApiRequest& r) {
  // Each replica asked at once; one that cannot be reached is named, not an error, while another
  // answers (a token refused is an error: every replica has the same token file).
  std::vector<client::MapClient*> servers;
  for (const auto& c : replicas_) servers.push_back(c.get());
  if (servers.empty()) servers.push_back(backend_.get());
  std::vector<std::future<Result<std::vector<client::RemoteStream>>>> answers;
  for (client::MapClient* server : servers) {
    answers.push_back(std::async(std::launch::async, [server, &map, &r] { return server->Share(map, r.token)->ListStreams(); }));
  }
  json out = json::array();
  json unreachable = json::array();
  Status first_error = absl::OkStatus();
  size_t answered = 0;
  for (size_t k = 0; k < servers.size(); ++k) {
    Result<std::vector<client::RemoteStream>> streams = answers[k].get();
    const std::string& replica = servers[k]->options().address;
    if (!streams.ok()) {
      if (!absl::IsUnavailable(streams.status()) && !absl::IsDeadlineExceeded(streams.status())) return streams.status();
      unreachable.push_back(replica);
      if (first_error.ok()) first_error = streams.status();
      continue;
    }
    ++answered;
    for (const auto& s : *streams) {
      json v = {{"id", s.id},
                {"replica", replica},
                {"token_id", s.token_id},
                {"peer", s.peer},
                {"velocity", Vec(s.velocity)},
                {"speed", R(s.velocity.norm(), 1e-3)},
                {"bytes_sent", s.bytes_sent},
                {"spheres_sent", s.spheres_sent},
                {"connected_s", R(s.connected_s, 1e-3)},
                {"idle_s", R(s.idle_s, 1e-3)}};
      if (s.has_pose) {
        v["position"] = Vec(s.pose.translation);
        v["rotation"] = Quat(s.pose.rotation);
      } else {
        v["position"] = nullptr;
        v["rotation"] = nullptr;
      }
      out.push_back(std::move(v));
    }
  }
  if (answered == 0) return first_error;
  return Json({{"vehicles", out}, {"replicas", servers.size()}, {"unreachable", unreachable}});
}

std::unique_ptr<client::MapClient> InspectorApi::For(const std::string& map, const ApiRequest& r) const {
  return backend_->Share(map, r.token);
}

ApiResponse InspectorApi::Handle(const ApiRequest& request) {
  try {
    Result<ApiResponse> r = Route(request);
    if (!r.ok()) return ErrorResponse(r.status());
    return std::move(*r);
  } catch (const std::exception& e) {
    return ErrorResponse(absl::InternalError(std::string("inspector: ") + e.what()));
  } catch (...) {
    return ErrorResponse(absl::InternalError("inspector: unknown exception"));
  }
}

Result<std::shared_ptr<const std::vector<TileInfo>>> InspectorApi::AllTiles(client::MapClient& c, const MapInfo& info) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = tiles_.find(info.name);
    if (it != tiles_.end() && it->second.revision == info.revision && it->second.uuid == info.uuid) return it->second.tiles;
  }
  auto tiles = std::make_shared<std::vector<TileInfo>>();
  if (info.sphere_count > 0 && info.bounds.IsValid()) {
    // Strips of at most kTilesPerStrip tile cells: each answer bounded, whatever the map's size.
    const double ts = info.tile_size;
    const int64_t tx0 = static_cast<int64_t>(std::floor(info.bounds.min.x() / ts));
    const int64_t tx1 = static_cast<int64_t>(std::floor(info.bounds.max.x() / ts));
    const int64_t ty0 = static_cast<int64_t>(std::floor(info.bounds.min.y() / ts));
    const int64_t ty1 = static_cast<int64_t>(std::floor(info.bounds.max.y() / ts));
    const int64_t columns = tx1 - tx0 + 1;
    const int64_t rows_per_strip = std::max<int64_t>(1, kTilesPerStrip / columns);
    for (int64_t ty = ty0; ty <= ty1; ty += rows_per_strip) {
      Box3 strip;
      strip.min = Eigen::Vector3d(tx0 * ts, ty * ts, -kMaxCoordinate);
      // Tiles are [origin, origin + size): the strip's far edge just below the next strip's.
      strip.max = Eigen::Vector3d((tx1 + 1) * ts, std::nextafter((ty + rows_per_strip) * ts, -1e300), kMaxCoordinate);
      SM_ASSIGN_OR_RETURN(std::vector<TileInfo> part, c.ListTiles(&strip));
      for (TileInfo& t : part) {
        if (t.key.ty >= ty && t.key.ty < ty + rows_per_strip) tiles->push_back(std::move(t));
      }
    }
  }
  std::lock_guard<std::mutex> lock(mu_);
  if (tiles_.size() > 64) tiles_.clear();  // bounded: a gateway over many maps re-reads
  tiles_[info.name] = CachedTiles{info.revision, info.uuid, tiles};
  return std::shared_ptr<const std::vector<TileInfo>>(tiles);
}

Result<ApiResponse> InspectorApi::Route(const ApiRequest& r) {
  const std::vector<std::string> seg = SplitPath(r.path);
  if (seg.size() < 2 || seg[0] != "api" || seg[1] != "maps") return absl::NotFoundError("no such API route: " + r.path);
  if (seg.size() == 2) {
    SM_ASSIGN_OR_RETURN(std::vector<client::RemoteMap> maps, For("", r)->ListMaps());
    json out = json::array();
    for (const auto& m : maps) {
      json e = {{"name", m.name}, {"available", m.available}};
      if (m.available) e["info"] = InfoJson(m.info);
      else e["error"] = m.error;
      out.push_back(std::move(e));
    }
    return Json({{"maps", out}});
  }
  const std::string& map = seg[2];
  auto c = For(map, r);
  if (seg.size() == 3) {
    SM_ASSIGN_OR_RETURN(MapInfo info, c->GetMapInfo());
    return Json(InfoJson(info));
  }
  const std::string& what = seg[3];
  if (what == "overview" && seg.size() == 4) {
    SM_ASSIGN_OR_RETURN(MapInfo info, c->GetMapInfo());  // authorises, and names the revision
    SM_ASSIGN_OR_RETURN(Box3 box, BoxParam(r, false));
    SM_ASSIGN_OR_RETURN(auto tiles, AllTiles(*c, info));
    // The coarsest grid of tile multiples (1, 2, 4, ... tiles a side) whose cells in the box
    // (or the map's bounds) are at most max_overview_cells.
    Box3 area = box;
    if (r.query.count("box") == 0) {
      if (!info.bounds.IsValid() || info.sphere_count == 0) return Json({{"cell", info.tile_size}, {"cells", json::array()}, {"spheres", 0}, {"tiles", 0}});
      area = info.bounds;
    }
    const double w = area.max.x() - area.min.x(), h = area.max.y() - area.min.y();
    double cell = info.tile_size;
    while ((std::floor(w / cell) + 2) * (std::floor(h / cell) + 2) > options_.max_overview_cells) cell *= 2;
    std::map<std::pair<int64_t, int64_t>, int64_t> counts;
    int64_t spheres = 0, in_box = 0;
    for (const TileInfo& t : *tiles) {
      const Eigen::Vector2d c0 = t.origin, c1 = t.origin + Eigen::Vector2d::Constant(info.tile_size);
      if (c1.x() < area.min.x() || c0.x() > area.max.x() || c1.y() < area.min.y() || c0.y() > area.max.y()) continue;
      const Eigen::Vector2d mid = t.origin + Eigen::Vector2d::Constant(info.tile_size / 2);
      counts[{static_cast<int64_t>(std::floor(mid.x() / cell)), static_cast<int64_t>(std::floor(mid.y() / cell))}] +=
          t.sphere_count;
      spheres += t.sphere_count;
      ++in_box;
    }
    json cells = json::array();
    for (const auto& [k, n] : counts) cells.push_back(json::array({k.first * cell, k.second * cell, n}));
    return Json({{"revision", info.revision}, {"cell", cell}, {"cells", cells}, {"spheres", spheres}, {"tiles", in_box}});
  }
  if (what == "tiles" && seg.size() == 4) {
    SM_ASSIGN_OR_RETURN(MapInfo info, c->GetMapInfo());
    SM_ASSIGN_OR_RETURN(Box3 box, BoxParam(r, false));
    std::vector<TileInfo> tiles;
    if (r.query.count("box")) {
      // Only the part of the box over the map can hold tiles: a zoomed-out view of a small map is
      // not refused for the empty land around it.
      if (info.bounds.IsValid() && info.sphere_count > 0) {
        for (int k = 0; k < 2; ++k) {
          box.min[k] = std::max(box.min[k], info.bounds.min[k] - info.tile_size);
          box.max[k] = std::min(box.max[k], info.bounds.max[k] + info.tile_size);
        }
        if (!(box.min.x() < box.max.x()) || !(box.min.y() < box.max.y())) {
          return Json({{"revision", info.revision}, {"tiles", json::array()}, {"spheres", 0}});
        }
      }
      const double cells = (box.max.x() - box.min.x()) / info.tile_size * (box.max.y() - box.min.y()) / info.tile_size;
      if (cells > 4.0 * kMaxTilesAnswer) {
        return absl::OutOfRangeError("the box spans " + std::to_string(static_cast<int64_t>(cells)) +
                                     " tile cells: ask for a smaller box or the overview");
      }
      SM_ASSIGN_OR_RETURN(tiles, c->ListTiles(&box));
    } else {
      if (info.tile_count > kMaxTilesAnswer) {
        return absl::OutOfRangeError("the map has " + std::to_string(info.tile_count) +
                                     " tiles: ask for a box, or the overview");
      }
      SM_ASSIGN_OR_RETURN(tiles, c->ListTiles(nullptr));
    }
    if (static_cast<int64_t>(tiles.size()) > kMaxTilesAnswer) {
      return absl::OutOfRangeError("the box holds " + std::to_string(tiles.size()) + " tiles, over the limit " +
                                   std::to_string(kMaxTilesAnswer) + ": ask for a smaller box or the overview");
    }
    json out = json::array();
    int64_t spheres = 0;
    for (const TileInfo& t : tiles) {
      out.push_back(TileJson(t, info.tile_size));
      spheres += t.sphere_count;
    }
    return Json({{"revision", info.revision}, {"tiles", out}, {"spheres", spheres}});
  }
  if (what == "graph" && seg.size() == 4) {
    SM_ASSIGN_OR_RETURN(Box3 box, BoxParam(r, true));
    // (spheremapd's own node limit answers RESOURCE_EXHAUSTED, passed on as 429 with its message.)
    SM_ASSIGN_OR_RETURN(const mapstore::Graph g, c->GetGraph(box));
    if (static_cast<int64_t>(g.spheres.size()) > options_.max_graph_spheres) {
      return absl::OutOfRangeError("the box holds " + std::to_string(g.spheres.size()) + " spheres, over the limit " +
                                   std::to_string(options_.max_graph_spheres) + ": ask for a smaller box");
    }
    json nodes = json::array();
    for (const SphereHeader& h : g.spheres) {
      const auto& t = h.pose.translation;
      const auto& q = h.pose.rotation;
      nodes.push_back(json::array({h.id, R(t.x(), 1e-4), R(t.y(), 1e-4), R(t.z(), 1e-4), R(q.x(), 1e-9), R(q.y(), 1e-9),
                                   R(q.z(), 1e-9), R(q.w(), 1e-9), h.revision}));
    }
    json edges = json::array();
    for (const Edge& e : g.edges) {
      edges.push_back(json::array({e.id, e.from, e.to, static_cast<int>(e.kind)}));
    }
    return Json({{"node_fields", {"id", "x", "y", "z", "qx", "qy", "qz", "qw", "revision"}},
                 {"edge_fields", {"id", "from", "to", "kind"}},
                 {"edge_kinds", {{"1", EdgeKindName(EdgeKind::kOdometry)},
                                 {"2", EdgeKindName(EdgeKind::kLoopClosure)},
                                 {"3", EdgeKindName(EdgeKind::kExternal)}}},
                 {"nodes", nodes},
                 {"edges", edges}});
  }
  if (what == "spheres" && (seg.size() == 5 || seg.size() == 6)) {
    SM_ASSIGN_OR_RETURN(const int64_t id, ParseInt(seg[4], "sphere id", 1, INT64_MAX));
    if (seg.size() == 5) {
      // The header (and its blob list) with the least blob bytes: one chunk of saliency.
      client::SphereSelection sel;
      sel.channels = {Channel::kSaliency};
      sel.level = 0;
      sel.saliency_budget = 1;
      SM_ASSIGN_OR_RETURN(client::RemoteSphere s, c->GetSphere(id, sel));
      const SphereHeader& h = s.header;
      json blobs = json::array();
      int64_t total = 0;
      for (const BlobInfo& b : h.blobs) {
        blobs.push_back(json{{"channel", ChannelName(b.channel)},
                             {"level", b.level},
                             {"codec", mapstore::CodecName(static_cast<mapstore::Codec>(b.codec))},
                             {"bytes", b.bytes}});
        total += b.bytes;
      }
      json cam = {{"kind", h.camera.kind == CameraKind::kEquirectangular ? "equirectangular" : "pinhole"},
                  {"width", h.camera.width},
                  {"height", h.camera.height}};
      if (h.camera.kind != CameraKind::kEquirectangular) {
        cam["fx"] = h.camera.fx;
        cam["fy"] = h.camera.fy;
        cam["cx"] = h.camera.cx;
        cam["cy"] = h.camera.cy;
      }
      return Json({{"id", h.id},
                   {"position", Vec(h.pose.translation)},
                   {"rotation", Quat(h.pose.rotation)},
                   {"stamp", h.stamp},
                   {"camera", cam},
                   {"levels", h.num_levels},
                   {"provenance", h.provenance},
                   {"tile", {h.tile.tx, h.tile.ty}},
                   {"revision", h.revision},
                   {"blobs", blobs},
                   {"blob_bytes", total}});
    }
    const std::string& file = seg[5];
    if (file.size() < 5 || file.compare(file.size() - 4, 4, ".png") != 0) {
      return absl::NotFoundError("sphere images are CHANNEL.png (rgb, intensity, depth, saliency)");
    }
    const std::string channel = file.substr(0, file.size() - 4);
    SM_ASSIGN_OR_RETURN(const int64_t level, IntParam(r, "level", 0, 0, 15));
    SM_ASSIGN_OR_RETURN(const int64_t points, IntParam(r, "points", 0, 0, int64_t(1) << 32));
    client::SphereSelection sel;
    auto drawn = ChannelsDrawn(channel);
    if (!drawn.ok()) return absl::NotFoundError(std::string(drawn.status().message()));
    sel.channels = std::move(*drawn);
    sel.level = channel == "rgb" ? 0 : static_cast<int>(level);
    if (channel == "saliency") sel.saliency_budget = static_cast<uint32_t>(std::min<int64_t>(points, UINT32_MAX));
    SM_ASSIGN_OR_RETURN(client::RemoteSphere s, c->GetSphere(id, sel));
    SM_ASSIGN_OR_RETURN(ChannelPng png, DrawChannel(channel, static_cast<int>(level), s.blobs, points));
    ApiResponse out;
    out.content_type = "image/png";
    out.body = std::move(png.png);
    out.headers.emplace_back("X-Image-Size", std::to_string(png.width) + "x" + std::to_string(png.height));
    if (channel == "depth") {
      out.headers.emplace_back("X-Depth-Range", std::to_string(png.depth_min_m) + "," + std::to_string(png.depth_max_m));
    }
    if (channel == "saliency") out.headers.emplace_back("X-Points", std::to_string(png.points));
    return out;
  }
  if (what == "tiles" && seg.size() == 7 && seg[6] == "cloud.drc") {
    SM_ASSIGN_OR_RETURN(const int64_t tx, ParseInt(seg[4], "tx", INT32_MIN, INT32_MAX));
    SM_ASSIGN_OR_RETURN(const int64_t ty, ParseInt(seg[5], "ty", INT32_MIN, INT32_MAX));
    SM_ASSIGN_OR_RETURN(const int64_t level, IntParam(r, "level", 0, 0, 15));
    SM_ASSIGN_OR_RETURN(const int64_t stride, IntParam(r, "stride", 4, 1, 64));
    TileKey key;
    key.tx = static_cast<int32_t>(tx);
    key.ty = static_cast<int32_t>(ty);
    int64_t points = 0;
    SM_ASSIGN_OR_RETURN(std::string drc, c->GetTileCloud(key, static_cast<int>(level), static_cast<int>(stride), &points));
    ApiResponse out;
    out.content_type = "application/octet-stream";
    out.body = std::move(drc);
    out.headers.emplace_back("X-Points", std::to_string(points));
    return out;
  }
  if (what == "changes" && seg.size() == 4) {
    SM_ASSIGN_OR_RETURN(const int64_t since, IntParam(r, "since", 0, 0, INT64_MAX));
    SM_ASSIGN_OR_RETURN(MapInfo info, c->GetMapInfo());
    SM_ASSIGN_OR_RETURN(client::Changes ch, c->GetChanges(since));
    json tiles = json::array();
    for (const TileInfo& t : ch.tiles) tiles.push_back(TileJson(t, info.tile_size));
    return Json({{"since", since}, {"revision", ch.revision}, {"tiles", tiles}});
  }
  if (what == "vehicles" && seg.size() == 4) return Vehicles(map, r);
  if (what == "graticule" && seg.size() == 4) {
    SM_ASSIGN_OR_RETURN(Box3 box, BoxParam(r, true));
    SM_ASSIGN_OR_RETURN(MapInfo info, c->GetMapInfo());
    SM_ASSIGN_OR_RETURN(mapstore::Wgs84 origin, mapstore::GeodeticOriginOf(info));
    SM_ASSIGN_OR_RETURN(mapstore::GeoFrame frame, mapstore::GeoFrame::Create(origin));
    const double z = 0;
    double lat0 = 1e9, lat1 = -1e9, lon0 = 1e9, lon1 = -1e9;
    for (int i = 0; i <= 4; ++i) {
      for (int j = 0; j <= 4; ++j) {
        const double x = box.min.x() + (box.max.x() - box.min.x()) * i / 4;
        const double y = box.min.y() + (box.max.y() - box.min.y()) * j / 4;
        SM_ASSIGN_OR_RETURN(mapstore::Wgs84 g, frame.ToWgs84(Eigen::Vector3d(x, y, z)));
        lat0 = std::min(lat0, g.lat_deg), lat1 = std::max(lat1, g.lat_deg);
        lon0 = std::min(lon0, g.lon_deg), lon1 = std::max(lon1, g.lon_deg);
      }
    }
    const double step = NiceStep(std::max(lat1 - lat0, lon1 - lon0));
    auto line = [&](bool along_lon, double fixed) -> Result<json> {
      json pts = json::array();
      for (int k = 0; k <= 16; ++k) {
        mapstore::Wgs84 g;
        g.height_m = origin.height_m;
        if (along_lon) {
          g.lat_deg = fixed;
          g.lon_deg = lon0 + (lon1 - lon0) * k / 16;
        } else {
          g.lon_deg = fixed;
          g.lat_deg = lat0 + (lat1 - lat0) * k / 16;
        }
        SM_ASSIGN_OR_RETURN(Eigen::Vector3d p, frame.ToMap(g));
        pts.push_back(json::array({R(p.x(), 1e-3), R(p.y(), 1e-3)}));
      }
      return json({{"deg", fixed}, {"points", pts}});
    };
    json lats = json::array(), lons = json::array();
    for (double v = std::ceil(lat0 / step) * step; v <= lat1; v += step) {
      SM_ASSIGN_OR_RETURN(json l, line(true, v));
      lats.push_back(std::move(l));
    }
    for (double v = std::ceil(lon0 / step) * step; v <= lon1; v += step) {
      SM_ASSIGN_OR_RETURN(json l, line(false, v));
      lons.push_back(std::move(l));
    }
    return Json({{"step_deg", step}, {"lat", lats}, {"lon", lons}});
  }
  return absl::NotFoundError("no such API route: " + r.path);
}

}  // namespace spheremap::web
