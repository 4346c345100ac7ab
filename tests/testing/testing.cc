#include <random>

#include "matchers.h"

namespace spheremap::testing {

TempDir::TempDir() {
  static std::mt19937_64 rng(std::random_device{}());
  path_ = std::filesystem::temp_directory_path() / ("spheremap_test_" + std::to_string(rng()));
  std::filesystem::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  std::filesystem::remove_all(path_, ec);
}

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
