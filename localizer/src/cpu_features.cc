#include "cpu_features.h"

#include <cstdlib>
#include <cstring>

namespace spheremap::localizer {

bool SimdAvailable() {
  static const bool available = [] {
    const char* off = std::getenv("SPHEREMAP_NO_SIMD");
    if (off && *off && std::strcmp(off, "0") != 0) return false;
#if defined(__x86_64__)
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
    return false;
#endif
  }();
  return available;
}

}  // namespace spheremap::localizer
