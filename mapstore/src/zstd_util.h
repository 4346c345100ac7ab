#pragma once
// zstd behind Status-returning helpers; codec_zstd.cc is the only file that includes zstd.h.

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"

namespace spheremap::mapstore {

Status ZstdCompress(std::string_view in, int level, std::string* out);
// Decompresses exactly `expected_size` bytes; any other size is DataLoss.
Status ZstdDecompress(std::string_view in, size_t expected_size, std::string* out);
// The same into caller memory of exactly `size` bytes (no zero-fill of a fresh buffer).
Status ZstdDecompressInto(std::string_view in, char* dst, size_t size);

// Splits n values of `bytes_per` bytes each into byte planes (all low bytes, then the next, ...),
// which groups the near-constant high bytes of small residuals for the entropy coder.
void SplitBytePlanes(const uint32_t* values, size_t n, int bytes_per, std::string* out);
// Bytes a value needs in SplitBytePlanes (1..4).
inline int BytesFor(uint32_t v) { return v < 256u ? 1 : v < 65536u ? 2 : v < (1u << 24) ? 3 : 4; }
// Inverse of SplitBytePlanes; `planes` must hold n * bytes_per bytes.
void JoinBytePlanes(std::string_view planes, size_t n, int bytes_per, uint32_t* values);

// zstd(byte planes(values)), prefixed by nothing: the caller records n and bytes_per.
Status CompressU32(const std::vector<uint32_t>& values, int bytes_per, int level, std::string* out);
Status DecompressU32(std::string_view in, size_t n, int bytes_per, std::vector<uint32_t>* values);

}  // namespace spheremap::mapstore
