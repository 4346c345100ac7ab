#!/usr/bin/env bash
# Installs the Debian packages, builds, and runs the whole test suite with CTest (2 in parallel).
# Tests that need ../shared/data say SKIPPED when it is absent. Then the fuzz targets, 20 s each (the suite and
# the fuzzing stay within 30 minutes on 2 cores; docs/SECURITY.md has the longer runs).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
(cd build && ctest -j "${SPHEREMAP_JOBS:-2}" --output-on-failure --timeout 900)
# Every libFuzzer target for a bounded time (docs/SECURITY.md has the longer runs).
FUZZ_SECONDS="${FUZZ_SECONDS:-20}" bash scripts/fuzz.sh
