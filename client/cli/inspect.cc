// spheremap inspect MAP.db [--json] [--tiles]
// spheremap inspect --server ADDR --map NAME [--json] [--tiles]

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <cstdio>
#include <map>
#include <tuple>

#include "cli_util.h"
#include "server_flags.h"
#include "client/map_client.h"
#include "commands.h"
#include "mapstore/blob.h"
#include "mapstore/map_store.h"

namespace spheremap::cli {

int RunInspect(int argc, char** argv) {
  CLI::App app{"Map info, tiles, sphere counts, sizes per channel and level, edges."};
  app.name("spheremap inspect");
  std::string path, map_name;
  bool tiles = false;
  CommonFlags flags;
  app.add_option("map", path, "map database (or --server and --map)");
  ServerFlags sf;
  AddServerFlags(app, &sf, "inspect a map served by spheremapd at this address");
  app.add_option("--map", map_name, "with --server: the map's name");
  app.add_flag("--tiles", tiles, "list every tile");
  AddCommonFlags(app, &flags, "print JSON on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  if (path.empty() == sf.server.empty() || sf.server.empty() != map_name.empty()) {
    return Fail(absl::InvalidArgumentError("give a map file, or --server and --map"), "inspect");
  }
  Result<MapInfo> info;
  Result<mapstore::MapStats> stats;
  Result<std::vector<TileInfo>> tile_list;
  bool remote = !sf.server.empty();
  if (remote) {
    // Over the wire: the map's info and tiles, and the per-channel sizes summed from the headers.
    client::ClientOptions co;
    ApplyServerFlags(sf, &co);
    co.map = map_name;
    auto c = client::MapClient::Connect(co);
    if (!c.ok()) return Fail(c.status(), "inspect --server");
    info = (*c)->GetMapInfo();
    if (!info.ok()) return Fail(info.status(), "inspect: map '" + map_name + "' at " + sf.server);
    tile_list = (*c)->ListTiles();
    if (!tile_list.ok()) return Fail(tile_list.status(), "inspect");
    mapstore::MapStats st;
    std::map<std::tuple<int, int, int>, mapstore::ChannelStat> by;
    for (const TileInfo& t : *tile_list) {
      auto tile = (*c)->GetTile(t.key);
      if (!tile.ok()) return Fail(tile.status(), "inspect");
      for (const SphereHeader& h : tile->second) {
        for (const BlobInfo& b : h.blobs) {
          auto& cs = by[{static_cast<int>(b.channel), b.level, b.codec}];
          cs.channel = b.channel;
          cs.level = b.level;
          cs.codec = b.codec;
          ++cs.blobs;
          cs.bytes += b.bytes;
        }
      }
    }
    for (auto& [k, cs] : by) st.channels.push_back(cs);
    stats = st;
  } else {
    auto store = OpenExistingMap(path);
    if (!store.ok()) return Fail(store.status(), "inspect " + path);
    info = (*store)->GetMapInfo();
    if (!info.ok()) return Fail(info.status(), "inspect");
    stats = (*store)->GetStats();
    if (!stats.ok()) return Fail(stats.status(), "inspect");
    tile_list = (*store)->TilesInBox();
    if (!tile_list.ok()) return Fail(tile_list.status(), "inspect");
  }

  nlohmann::json j;
  j["name"] = info->name;
  j["uuid"] = info->uuid;
  j["revision"] = info->revision;
  j["tile_size_m"] = info->tile_size;
  j["creator"] = info->creator;
  j["created_unix"] = info->created_unix;
  if (info->has_geodetic_origin) {
    j["origin"] = {{"lat_deg", info->origin_lat_deg}, {"lon_deg", info->origin_lon_deg}, {"alt_m", info->origin_alt_m}};
  }
  j["spheres"] = info->sphere_count;
  j["edges"] = info->edge_count;
  j["tiles"] = info->tile_count;
  if (!remote) j["file_bytes"] = stats->file_bytes;
  if (remote) j["server"] = sf.server;
  if (info->sphere_count > 0) {
    j["bounds"] = {{"min", {info->bounds.min.x(), info->bounds.min.y(), info->bounds.min.z()}},
                   {"max", {info->bounds.max.x(), info->bounds.max.y(), info->bounds.max.z()}}};
  }
  if (!remote) {
    j["edges_by_kind"] = {{"odometry", stats->edges_by_kind[1]},
                          {"loop_closure", stats->edges_by_kind[2]},
                          {"external", stats->edges_by_kind[3]}};
  }
  int64_t total = 0;
  nlohmann::json channels = nlohmann::json::array();
  for (const auto& c : stats->channels) {
    total += c.bytes;
    channels.push_back({{"channel", ChannelName(c.channel)},
                        {"level", c.level},
                        {"codec", mapstore::CodecName(static_cast<mapstore::Codec>(c.codec))},
                        {"blobs", c.blobs},
                        {"bytes", c.bytes},
                        {"mean_kb", c.blobs ? c.bytes / 1024.0 / c.blobs : 0.0}});
  }
  j["channels"] = channels;
  j["blob_bytes"] = total;
  if (tiles) {
    nlohmann::json t = nlohmann::json::array();
    for (const auto& ti : *tile_list) {
      t.push_back({{"tx", ti.key.tx}, {"ty", ti.key.ty}, {"spheres", ti.sphere_count}, {"revision", ti.revision},
                   {"content_hash", ti.content_hash}});
    }
    j["tile_list"] = t;
  }
  if (flags.json) {
    PrintJson(j);
    return 0;
  }
  std::printf("map        %s  (uuid %s, revision %lld)\n", info->name.c_str(), info->uuid.c_str(),
              static_cast<long long>(info->revision));
  std::printf("created    by %s\n", info->creator.c_str());
  if (info->has_geodetic_origin) {
    std::printf("origin     lat %.8f lon %.8f alt %.3f\n", info->origin_lat_deg, info->origin_lon_deg, info->origin_alt_m);
  }
  std::printf("spheres    %lld in %lld tiles of %.0f m\n", static_cast<long long>(info->sphere_count),
              static_cast<long long>(info->tile_count), info->tile_size);
  if (info->sphere_count > 0) {
    std::printf("bounds     (%.2f, %.2f, %.2f) .. (%.2f, %.2f, %.2f)\n", info->bounds.min.x(), info->bounds.min.y(),
                info->bounds.min.z(), info->bounds.max.x(), info->bounds.max.y(), info->bounds.max.z());
  }
  std::printf("edges      %lld (odometry %lld, loop closure %lld, external %lld)\n",
              static_cast<long long>(info->edge_count), static_cast<long long>(stats->edges_by_kind[1]),
              static_cast<long long>(stats->edges_by_kind[2]), static_cast<long long>(stats->edges_by_kind[3]));
  std::printf("file       %.2f MB, blobs %.2f MB\n\n", stats->file_bytes / 1e6, total / 1e6);
  std::printf("%-16s %5s %-18s %7s %12s %10s\n", "channel", "level", "codec", "blobs", "bytes", "mean KB");
  for (const auto& c : stats->channels) {
    std::printf("%-16s %5d %-18s %7lld %12lld %10.1f\n", ChannelName(c.channel), c.level,
                mapstore::CodecName(static_cast<mapstore::Codec>(c.codec)), static_cast<long long>(c.blobs),
                static_cast<long long>(c.bytes), c.blobs ? c.bytes / 1024.0 / c.blobs : 0.0);
  }
  if (tiles) {
    std::printf("\n%6s %6s %8s %9s %18s\n", "tx", "ty", "spheres", "revision", "content hash");
    for (const auto& t : *tile_list) {
      std::printf("%6d %6d %8lld %9lld   %016llx\n", t.key.tx, t.key.ty, static_cast<long long>(t.sphere_count),
                  static_cast<long long>(t.revision), static_cast<unsigned long long>(t.content_hash));
    }
  }
  return 0;
}

}  // namespace spheremap::cli
