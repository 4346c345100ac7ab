#include "shared_data.h"

#include <cstdlib>
#include <system_error>
#include <vector>

namespace spheremap::testing {

std::filesystem::path SharedDataDir(const std::string& name) {
  std::vector<std::filesystem::path> roots;
  if (const char* env = std::getenv("SPHEREMAP_SHARED_DATA")) roots.emplace_back(env);
  roots.emplace_back("../shared/data");
  roots.emplace_back("../../shared/data");
  for (const auto& r : roots) {
    std::error_code ec;
    if (std::filesystem::is_directory(r / name, ec)) return std::filesystem::canonical(r / name);
  }
  return {};
}

}  // namespace spheremap::testing
