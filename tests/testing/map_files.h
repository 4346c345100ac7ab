#pragma once
// Map files in tests: a map opened read-only and existing (a server's files read beside it).

#include <filesystem>
#include <memory>

#include "mapstore/map_store.h"

namespace spheremap::testing {

// The map at `path` opened read-only (it must exist); a test failure and nullptr otherwise.
std::unique_ptr<mapstore::MapStore> OpenReadOnlyMap(const std::filesystem::path& path);

}  // namespace spheremap::testing
