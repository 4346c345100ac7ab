#!/usr/bin/env bash
# The main job on a fresh Debian 12 machine (as root): installs the Debian packages, builds, and
# runs `spheremap demo` on the built-in synthetic city:
#   synth      a ~465 m loop of 1024x512 RGB-D spheres (+40 m past the start) and a pinhole query run
#   build      the map by the real builder: dense spherical odometry, MAD key spheres, loop closure,
#              pose graph (no ground-truth poses; only the first sphere's pose is given, as a survey)
#   serve      spheremapd's server on loopback
#   localise   the pinhole camera on another path (lane offset, overtaking, other light, moving cars)
#              through the server with streaming
# It prints map size, drift before/after loop closure, ATE/RPE, rate and bytes streamed, and writes
# out/demo/map.png (graph and trajectories) and out/demo/views.png (real | synthesised views).
# Output goes to ./out/demo (override with SPHEREMAP_OUT).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
OUT="${SPHEREMAP_OUT:-out}/demo"
build/bin/spheremap demo --out "$OUT"
build/bin/spheremap inspect "$OUT/maps/city.db"
