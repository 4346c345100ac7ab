#pragma once
// ServiceLimits: the per-request limits and global caps of spheremapd (docs/SECURITY.md lists them
// with the memory bound they give; deploy/spheremapd.toml has their config keys).
// Thread-safety: a plain struct.

#include <cstddef>
#include <cstdint>

#include "proto/blob_chunks.h"

namespace spheremap::server {

// Request limits; a request over one is answered with the status code named.
struct ServiceLimits {
  int max_k = 64;                        // QueryNearest k (INVALID_ARGUMENT above). Default 64.
  double max_box_area_m2 = 4e6;          // GetGraph box x-y area (INVALID_ARGUMENT above). Default 4 km^2.
  int64_t max_ingest_batch_bytes = int64_t(512) << 20;  // one ingest batch (RESOURCE_EXHAUSTED). 512 MiB.
  size_t chunk_bytes = proto::kBlobChunkBytes;  // blob bytes per streamed message (messages stay <= 1 MiB)
  double max_stream_updates_per_s = 100; // client state messages per stream (RESOURCE_EXHAUSTED). Default 100.
  size_t max_stream_candidates = 4096;   // spheres considered per stream plan. Default 4096.
  size_t max_graph_nodes = 200000;       // GetGraph (RESOURCE_EXHAUSTED above). Default 200,000.
  // Global caps: a call over one is RESOURCE_EXHAUSTED at once and the server stays responsive
  // (docs/SECURITY.md has the memory bound they give).
  int max_streams = 256;            // concurrent StreamSpheres. Default 256.
  int max_streams_per_token = 32;   // concurrent StreamSpheres per bearer token (not anonymous). Default 32.
  int max_downloads = 256;          // concurrent GetSphere, GetTile and GetTileCloud. Default 256.
  int max_ingests = 8;              // concurrent IngestSpheres. Default 8.
  int64_t max_ingest_buffered_bytes = int64_t(1) << 30;  // all ingests' uncommitted bytes. 1 GiB.
  int max_renders = 2;              // concurrent RenderView. Default 2.
  int64_t max_cloud_points = 4000000;  // points of one GetTileCloud. Default 4 M.
  // Verified blobs kept in memory for GetSphere, GetTile and StreamSpheres (server BlobCache,
  // least recently used out). 0 = none. Default 256 MiB.
  int64_t blob_cache_bytes = int64_t(256) << 20;
};

}  // namespace spheremap::server
