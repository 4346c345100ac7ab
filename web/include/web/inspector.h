#pragma once
// The map inspector's HTTP side (spheremap-web): a single-page app's files and a small JSON/binary
// API over one spheremapd (or a replica set) through gRPC. The inspector holds no privilege of its
// own: every API call is made with the token the page sends (`Authorization: Bearer <token>`), so
// spheremapd's authentication and scopes apply to the person using the page (docs/SERVER.md,
// "The web inspector"). The API (docs/SERVER.md lists it whole):
//
//   GET /api/maps                                   maps the token may read
//   GET /api/maps/NAME                              map info (bounds, tiles, revision, origin)
//   GET /api/maps/NAME/overview?box=x0,y0,x1,y1     sphere counts on a coarse grid (level of detail)
//   GET /api/maps/NAME/tiles?box=x0,y0,x1,y1        tiles with counts, revisions, content hashes
//   GET /api/maps/NAME/graph?box=x0,y0,x1,y1        spheres and edges in a box
//   GET /api/maps/NAME/spheres/ID                   a sphere's header, pose and blobs
//   GET /api/maps/NAME/spheres/ID/CHANNEL.png       rgb, intensity, depth or saliency as a PNG
//   GET /api/maps/NAME/tiles/TX/TY/cloud.drc        the tile's Draco point cloud (GetTileCloud)
//   GET /api/maps/NAME/changes?since=REV            the change feed (tiles written after REV)
//   GET /api/maps/NAME/vehicles                     StreamSpheres clients (ListStreams)
//   GET /api/maps/NAME/graticule?box=x0,y0,x1,y1    WGS84 grid lines in the map frame
//
// Errors: JSON {"error": MESSAGE, "code": GRPC_CODE} with the HTTP status of the gRPC code (400
// bad argument, 401 no or bad token, 403 scope, 404 unknown, 413 over a limit, 503 unavailable).
// Thread-safety: an InspectorServer serves requests on its own threads; Stop() from any thread.

#include <filesystem>
#include <functional>
#include <memory>
#include <string>

#include "client/map_client.h"
#include "core/status.h"

namespace spheremap::web {

struct InspectorOptions {
  std::string listen = "127.0.0.1:8080";  // HOST:PORT (port 0 picks one)
  // The built page (web/app, `npm run build`): index.html and assets/. Empty or missing: the API
  // is served and / answers 503 saying how to build the page.
  std::filesystem::path web_root;
  client::ClientOptions backend;  // spheremapd's address and TLS; its token is not used
  int threads = 8;                // HTTP worker threads. Default 8.
  // Most spheres a graph answer may hold (more: 413, ask for a smaller box). Default 50,000.
  int max_graph_spheres = 50000;
  // Most cells of an overview answer (the grid is coarsened to fit). Default 4,096.
  int max_overview_cells = 4096;
  // TLS for the page (PEM files); both empty: plain HTTP (loopback, or behind a TLS proxy).
  std::string tls_cert_file, tls_key_file;
  // One line per request (method, path without query, status, bytes, ms); called on the HTTP
  // threads. Empty: none.
  std::function<void(const std::string& line)> on_request;
};

class InspectorServer {
 public:
  // Binds and starts serving; InvalidArgument for a bad --listen or TLS file, Unavailable when
  // the port is taken.
  static Result<std::unique_ptr<InspectorServer>> Start(const InspectorOptions& options);
  ~InspectorServer();  // Stop()s
  int port() const;
  void Stop();
  // Blocks until Stop().
  void Wait();

  struct Impl;

 private:
  InspectorServer() = default;
  std::unique_ptr<Impl> impl_;
};

}  // namespace spheremap::web
