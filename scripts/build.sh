#!/usr/bin/env bash
# Configures and builds spheremap in Release into ./build (one build tree, 2 jobs by default),
# the inspector's page into ./build/share/spheremap/web.
set -euo pipefail
cd "$(dirname "$0")/.."
JOBS="${SPHEREMAP_JOBS:-2}"
GEN=()
command -v ninja >/dev/null 2>&1 && GEN=(-G Ninja)
if [ -f build/CMakeCache.txt ] && ! grep -q "CMAKE_GENERATOR:INTERNAL=${GEN[1]:-Unix Makefiles}" build/CMakeCache.txt; then
  rm -rf build  # generator changed
fi
# The inspector's page (web/app): its npm packages, exactly as package-lock.json pins them, before
# CMake configures (the web_app target builds the page with Vite when they are there).
if command -v npm >/dev/null 2>&1; then
  if [ ! -f web/app/node_modules/.package-lock.json ] || [ web/app/package-lock.json -nt web/app/node_modules/.package-lock.json ]; then
    (cd web/app && npm ci --no-audit --no-fund --loglevel=error)
  fi
else
  echo "build: npm not found: the inspector's page is not built (scripts/install-deps.sh installs it)" >&2
fi
cmake -S . -B build "${GEN[@]}" -DCMAKE_BUILD_TYPE=Release "$@"
cmake --build build -j "$JOBS"
