#include <random>

#include "map_files.h"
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

std::unique_ptr<mapstore::MapStore> OpenReadOnlyMap(const std::filesystem::path& path) {
  mapstore::Options o;
  o.read_only = true;
  o.create_if_missing = false;
  auto store = mapstore::MapStore::Open(o, path);
  if (!store.ok()) {
    ADD_FAILURE() << "opening " << path << ": " << store.status();
    return nullptr;
  }
  return std::move(*store);
}

}  // namespace spheremap::testing
