// Any bytes as a Draco point cloud (what a viewer decodes from GetTileCloud).
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "mapstore/cloud.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  (void)spheremap::mapstore::DecodeDraco(std::string_view(reinterpret_cast<const char*>(data), size));
  return 0;
}
