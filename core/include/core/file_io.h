#pragma once
// Whole small files read in one call (images of runs, token files, PEM certificates).
// Thread-safety: reentrant.

#include <filesystem>
#include <string>

#include "core/status.h"

namespace spheremap {

// The file's bytes; NotFound naming `what` and the path when it cannot be opened, Unavailable on a
// read error.
Result<std::string> ReadWholeFile(const std::filesystem::path& path, const char* what);

}  // namespace spheremap
