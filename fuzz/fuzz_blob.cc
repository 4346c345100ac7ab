// Any bytes as a stored blob: ParseBlob and every decoder (what a reader of a map or a client of a
// server runs on bytes it did not write). Errors are fine; crashes, hangs and huge allocations are
// not.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "mapstore/blob.h"
#include "mapstore/codec.h"
#include "fix_checksum.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace spheremap::mapstore;
  // The checksum is made right here, so that mutations reach the decoders instead of stopping at
  // the CRC (a wrong checksum is tested by codec_test).
  std::string bytes(reinterpret_cast<const char*>(data), size);
  FixChecksum(&bytes);
  const std::string_view blob(bytes);
  BlobHeader h;
  std::string_view payload;
  if (!ParseBlob(blob, &h, &payload).ok()) return 0;
  (void)InspectBlob(blob);
  (void)DecodeDepth(blob);
  (void)DecodeImage(blob);
  (void)DecodeSaliency(blob);
  (void)DecodeSaliency(blob, 100);
  (void)TruncateSaliency(blob, kSaliencyChunk);
  (void)DecodeSalientPoints(blob);
  (void)InspectSalientSectors(blob);
  if (auto cut = CutSalientSectors(blob, 0x5au); cut.ok()) (void)DecodeSalientSectors(*cut);
  return 0;
}
