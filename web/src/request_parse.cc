#include "request_parse.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>

namespace spheremap::web {

std::vector<std::string> SplitPath(const std::string& path) {
  std::vector<std::string> out;
  size_t start = 0;
  while (start < path.size()) {
    size_t slash = path.find('/', start);
    if (slash == std::string::npos) slash = path.size();
    if (slash > start) out.push_back(path.substr(start, slash - start));
    start = slash + 1;
  }
  return out;
}

Result<int64_t> ParseInt(const std::string& text, const char* what, int64_t lo, int64_t hi) {
  if (text.empty() || text.size() > 20) return absl::InvalidArgumentError(std::string(what) + " must be an integer");
  char* end = nullptr;
  errno = 0;
  const long long v = std::strtoll(text.c_str(), &end, 10);
  if (errno != 0 || end != text.c_str() + text.size() || v < lo || v > hi) {
    return absl::InvalidArgumentError(std::string(what) + " must be an integer in [" + std::to_string(lo) + ", " +
                                      std::to_string(hi) + "], not '" + text + "'");
  }
  return static_cast<int64_t>(v);
}

Result<Box3> ParseBox(const std::string& text) {
  if (text.size() > 256) return absl::InvalidArgumentError("box must be x0,y0,x1,y1 (four numbers)");
  double v[4];
  size_t start = 0;
  for (int i = 0; i < 4; ++i) {
    const size_t comma = i < 3 ? text.find(',', start) : text.size();
    if (comma == std::string::npos || start > text.size()) {
      return absl::InvalidArgumentError("box must be x0,y0,x1,y1 (four numbers)");
    }
    const std::string item = text.substr(start, comma - start);
    char* end = nullptr;
    v[i] = std::strtod(item.c_str(), &end);
    if (item.empty() || end != item.c_str() + item.size() || !std::isfinite(v[i]) || std::abs(v[i]) > kMaxCoordinate) {
      return absl::InvalidArgumentError("box must be x0,y0,x1,y1: '" + item + "' is not a finite number within 1e7 m");
    }
    start = comma + 1;
  }
  if (!(v[0] < v[2]) || !(v[1] < v[3])) return absl::InvalidArgumentError("box is empty or inverted (need x0 < x1, y0 < y1)");
  Box3 b;
  b.min = Eigen::Vector3d(v[0], v[1], -kMaxCoordinate);
  b.max = Eigen::Vector3d(v[2], v[3], kMaxCoordinate);
  return b;
}

}  // namespace spheremap::web
