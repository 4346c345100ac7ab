#!/usr/bin/env bash
# Configures and builds spheremap in Release into ./build (one build tree, 2 jobs by default).
set -euo pipefail
cd "$(dirname "$0")/.."
JOBS="${SPHEREMAP_JOBS:-2}"
GEN=()
command -v ninja >/dev/null 2>&1 && GEN=(-G Ninja)
if [ -f build/CMakeCache.txt ] && ! grep -q "CMAKE_GENERATOR:INTERNAL=${GEN[1]:-Unix Makefiles}" build/CMakeCache.txt; then
  rm -rf build  # generator changed
fi
cmake -S . -B build "${GEN[@]}" -DCMAKE_BUILD_TYPE=Release "$@"
cmake --build build -j "$JOBS"
