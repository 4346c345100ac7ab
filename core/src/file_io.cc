#include "core/file_io.h"

#include <cstdio>
#include <system_error>

namespace spheremap {

Result<std::string> ReadWholeFile(const std::filesystem::path& path, const char* what) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return absl::NotFoundError(std::string("cannot read ") + what + " " + path.string());
  std::string bytes;
  char buf[1 << 16];
  size_t n;
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (!ec) bytes.reserve(size_t(size));
  while ((n = std::fread(buf, 1, sizeof(buf), f)) > 0) bytes.append(buf, n);
  const bool failed = std::ferror(f) != 0;
  std::fclose(f);
  if (failed) return absl::UnavailableError(std::string("cannot read ") + what + " " + path.string());
  return bytes;
}

}  // namespace spheremap
