#pragma once
// A sphere's channels as images a browser shows: the blobs of one channel and level, as
// spheremapd sends them (checksummed), decoded and drawn as PNG files.
//   rgb       the colour panorama (level 0)
//   intensity the grey level of any pyramid level
//   depth     range in metres coloured with turbo (near red, far blue; unknown black), with the
//             range used returned for a colour bar
//   saliency  the level's intensity dimmed, the salient pixels coloured by rank (most salient
//             red, the least blue), `points` of them (0 = all stored)
// Thread-safety: free functions, reentrant.

#include <string>
#include <vector>

#include "core/status.h"
#include "mapstore/map_store.h"

namespace spheremap::web {

struct ChannelPng {
  std::string png;
  int width = 0, height = 0;
  double depth_min_m = 0, depth_max_m = 0;  // depth: the range the colours span
  int64_t points = 0;                       // saliency: pixels drawn
};

// The sphere channels DrawChannel needs for `channel` (saliency: the saliency order and the
// intensity under it); InvalidArgument for a name it does not draw.
Result<std::vector<Channel>> ChannelsDrawn(const std::string& channel);

// `blobs`: what GetSphere sent for the channel (and, for saliency, the level's intensity).
// InvalidArgument for an unknown channel name; NotFound when the sphere has no such blob;
// DataLoss when a blob does not decode.
Result<ChannelPng> DrawChannel(const std::string& channel, int level, const std::vector<mapstore::EncodedBlob>& blobs,
                               int64_t saliency_points = 0);

}  // namespace spheremap::web
