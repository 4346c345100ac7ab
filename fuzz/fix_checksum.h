#pragma once
// Fuzz harness helper: writes the right CRC-32 into a blob's header (bytes 36..39) so that
// mutated blobs get past ParseBlob's checksum to the code behind it.
#include <string>

#include "mapstore/blob.h"

inline void FixChecksum(std::string* blob) {
  using namespace spheremap::mapstore;
  if (blob->size() < kBlobHeaderSize) return;
  const std::string_view all(*blob);
  const uint32_t crc = Crc32(all.substr(kBlobHeaderSize), Crc32(all.substr(0, kBlobHeaderSize - 4)));
  for (int i = 0; i < 4; ++i) (*blob)[36 + i] = static_cast<char>((crc >> (8 * i)) & 0xff);
}
