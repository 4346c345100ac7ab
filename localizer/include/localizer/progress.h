#pragma once
// Progress reporting of long library operations: the library calls it, the binary draws it.

#include <functional>
#include <string>

namespace spheremap::localizer {

// Called with the stage name and (done, total) after each unit of work. May be empty.
using Progress = std::function<void(const std::string& stage, int done, int total)>;

}  // namespace spheremap::localizer
