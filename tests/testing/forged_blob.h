#pragma once
// Test helper: a blob whose header claims whatever the test says, with a valid checksum (what a
// hostile writer sends to reach the decoders). Header-only over mapstore/blob.h.
#include <cstdint>
#include <string>

#include "mapstore/blob.h"

namespace spheremap::testing {

inline std::string ForgedBlob(Channel channel, mapstore::Codec codec, uint8_t elements, uint32_t w, uint32_t h,
                              uint64_t raw_size, double param, const std::string& payload) {
  mapstore::BlobHeader header;
  header.codec = codec;
  header.channel = channel;
  header.elements = elements;
  header.width = w;
  header.height = h;
  header.raw_size = raw_size;
  header.param = param;
  return mapstore::AssembleBlob(header, payload);
}

}  // namespace spheremap::testing
