#pragma once
// InspectorApi: the inspector's JSON/binary API (web/inspector.h lists the routes) as a function
// of a parsed request, over a MapClient to spheremapd. Independent of the HTTP library: the
// server (http_server.cc) parses and answers, this decides. Every answer comes from RPCs made
// with the request's token; the cached tile lists of the overview are only used after an
// authorised GetMapInfo of the same revision.
// Thread-safety: Handle() may be called from many threads at once.

#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "client/map_client.h"
#include "core/status.h"
#include "web/inspector.h"

namespace spheremap::web {

struct ApiRequest {
  std::string path;                          // e.g. /api/maps/city/graph
  std::map<std::string, std::string> query;  // decoded query parameters
  std::string token;                         // from `Authorization: Bearer`; empty: none
};

struct ApiResponse {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;
};

// The HTTP status of a Status's code (400, 401, 403, 404, 409, 413, 429, 502, 503, 504, 500).
int HttpStatusOf(const Status& st);
// {"error": message, "code": "NOT_FOUND"} with that status.
ApiResponse ErrorResponse(const Status& st);

class InspectorApi {
 public:
  // `replicas`: one client per server of a replica list (--server A,B,C), for the vehicles of
  // every replica (ListStreams is per server); empty: the backend's alone.
  InspectorApi(std::unique_ptr<client::MapClient> backend, const InspectorOptions& options,
               std::vector<std::unique_ptr<client::MapClient>> replicas = {});
  // Never throws; a path that is not a route: 404.
  ApiResponse Handle(const ApiRequest& request);

 private:
  Result<ApiResponse> Route(const ApiRequest& r);
  std::unique_ptr<client::MapClient> For(const std::string& map, const ApiRequest& r) const;
  // Every tile of the map at `info`'s revision (ListTiles by strips), cached per map and revision.
  Result<std::shared_ptr<const std::vector<TileInfo>>> AllTiles(client::MapClient& c, const MapInfo& info);

  // Every replica's streams on `map` (or the backend's), each with the replica's address.
  Result<ApiResponse> Vehicles(const std::string& map, const ApiRequest& r);

  std::unique_ptr<client::MapClient> backend_;
  std::vector<std::unique_ptr<client::MapClient>> replicas_;
  InspectorOptions options_;
  struct CachedTiles {
    Revision revision = -1;
    std::string uuid;
    std::shared_ptr<const std::vector<TileInfo>> tiles;
  };
  std::mutex mu_;
  std::map<std::string, CachedTiles> tiles_;
};

}  // namespace spheremap::web
