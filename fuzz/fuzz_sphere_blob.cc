// What ingest runs on every blob it is sent: CheckSphereBlob against a sphere (the first bytes
// choose the sphere's camera, levels and the blob's channel and level; the rest is the blob).
#include <cstddef>
#include <cstdint>
#include <string>

#include "fix_checksum.h"
#include "mapstore/blob_check.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace spheremap;
  if (size < 6) return 0;
  SphereHeader h;
  h.id = 1;
  const int width = 8 + 8 * (data[0] % 64), height = 4 + 4 * (data[1] % 64);
  h.camera = (data[2] & 1) ? CameraModel::Pinhole(width, height, 100, 100, width / 2.0, height / 2.0)
                           : CameraModel::Equirectangular(width, height);
  h.num_levels = 1 + (data[2] >> 1) % 4;
  mapstore::EncodedBlob b;
  b.channel = static_cast<Channel>(1 + data[3] % 5);
  b.level = data[4] % 5;
  b.bytes.assign(reinterpret_cast<const char*>(data) + 5, size - 5);
  FixChecksum(&b.bytes);
  (void)mapstore::CheckSphereCamera(h);
  (void)mapstore::CheckSphereBlob(h, b);
  return 0;
}
