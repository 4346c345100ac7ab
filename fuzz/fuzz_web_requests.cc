// The inspector's request parsing (web/src/request_parse.h) on hostile bytes: a path and a query
// value as a browser (or anyone) sends them. Must never crash; every box it accepts is finite,
// non-empty and within the coordinate cap, every integer within its range.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "request_parse.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string in(reinterpret_cast<const char*>(data), size);
  const size_t split = in.find('\n');
  const std::string path = in.substr(0, split);
  const std::string value = split == std::string::npos ? std::string() : in.substr(split + 1);
  for (const std::string& seg : spheremap::web::SplitPath(path)) {
    if (seg.empty() || seg.find('/') != std::string::npos) std::abort();
    auto id = spheremap::web::ParseInt(seg, "id", 1, INT64_MAX);
    if (id.ok() && *id < 1) std::abort();
  }
  auto box = spheremap::web::ParseBox(value);
  if (box.ok()) {
    for (int k = 0; k < 2; ++k) {
      if (!(box->min[k] < box->max[k]) || !std::isfinite(box->min[k]) || !std::isfinite(box->max[k]) ||
          std::abs(box->min[k]) > spheremap::web::kMaxCoordinate || std::abs(box->max[k]) > spheremap::web::kMaxCoordinate) {
        std::abort();
      }
    }
  }
  auto level = spheremap::web::ParseInt(value, "level", 0, 15);
  if (level.ok() && (*level < 0 || *level > 15)) std::abort();
  return 0;
}
