#pragma once
// The inspector's parsing of what a browser sends (path segments, integers, boxes): pure
// functions over strings, in the fuzz tree too (fuzz/fuzz_web_requests.cc). Every failure is an
// InvalidArgument naming the parameter; nothing is allocated beyond the input's size.

#include <cstdint>
#include <string>
#include <vector>

#include "core/status.h"
#include "core/types.h"

namespace spheremap::web {

constexpr double kMaxCoordinate = 1e7;  // metres: beyond, a box is a mistake

// "/api/maps/city/graph" -> {"api", "maps", "city", "graph"} (empty segments dropped).
std::vector<std::string> SplitPath(const std::string& path);

// A decimal integer in [lo, hi] (at most 20 characters), named `what` in the error.
Result<int64_t> ParseInt(const std::string& text, const char* what, int64_t lo, int64_t hi);

// "x0,y0,x1,y1" (metres, map frame): InvalidArgument unless four finite numbers with x0 < x1 and
// y0 < y1, each within kMaxCoordinate. z is the whole range.
Result<Box3> ParseBox(const std::string& text);

}  // namespace spheremap::web
