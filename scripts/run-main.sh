#!/usr/bin/env bash
# The main job on a fresh Debian 12 machine (as root): installs the Debian packages, builds, and
# runs spheremap on the built-in synthetic world: `synth` (a ~470 m loop of 1024x512 RGB-D
# spheres and a query run), `build-gt` (the map from the known poses) and `inspect`.
# Output goes to ./out (override with SPHEREMAP_OUT).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
OUT="${SPHEREMAP_OUT:-out}"
BIN=build/bin/spheremap
rm -rf "$OUT/world" "$OUT/map.db" "$OUT/map.db-wal" "$OUT/map.db-shm"
"$BIN" synth --out "$OUT/world" --query-length 150
"$BIN" build-gt --input "$OUT/world" --out "$OUT/map.db"
"$BIN" inspect "$OUT/map.db"
