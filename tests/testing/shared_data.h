#pragma once
// Where the real data of ../shared/data is on this machine (tests and benchmarks; no GoogleTest).

#include <filesystem>
#include <string>

namespace spheremap::testing {

// ../shared/data/<name> (or ../../shared/data/<name>) when present, SPHEREMAP_SHARED_DATA
// overriding the root; else empty.
std::filesystem::path SharedDataDir(const std::string& name);

}  // namespace spheremap::testing
