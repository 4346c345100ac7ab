#!/usr/bin/env bash
# The main job on a fresh Debian 12 machine (as root): installs the Debian packages, builds, and
# runs spheremap end to end on the built-in synthetic world:
#   synth     a ~470 m loop of 1024x512 RGB-D spheres and a pinhole RGB-D query run
#   build-gt  the map from the known poses, inspected
#   spheremapd serves it; `spheremap localize` localises the query run against the served map,
#   streaming the spheres around the camera; `spheremap eval` scores the trajectory.
# Output goes to ./out (override with SPHEREMAP_OUT).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
OUT="${SPHEREMAP_OUT:-out}"
BIN=build/bin
rm -rf "$OUT/world" "$OUT/maps" "$OUT/map.db" "$OUT/map.db-wal" "$OUT/map.db-shm"
mkdir -p "$OUT/maps"
"$BIN/spheremap" synth --out "$OUT/world" --query-length 150
"$BIN/spheremap" build-gt --input "$OUT/world" --out "$OUT/maps/city.db"
"$BIN/spheremap" inspect "$OUT/maps/city.db"

# Serve the map on a free loopback port, localise against it, stop the server cleanly.
"$BIN/spheremapd" --maps "$OUT/maps" --listen 127.0.0.1:0 --no-request-log >"$OUT/spheremapd.port" 2>"$OUT/spheremapd.log" &
SERVER=$!
trap 'kill -TERM $SERVER 2>/dev/null || true' EXIT
for _ in $(seq 100); do grep -q '^port ' "$OUT/spheremapd.port" 2>/dev/null && break; sleep 0.1; done
PORT=$(awk '/^port /{print $2}' "$OUT/spheremapd.port")
"$BIN/spheremap" inspect --server "127.0.0.1:$PORT" --map city
"$BIN/spheremap" localize --server "127.0.0.1:$PORT" --map city --input "$OUT/world/query0" \
  --out "$OUT/localized.txt" --frames-out "$OUT/localized_frames.jsonl" --init-from-gt
kill -TERM $SERVER
wait $SERVER
trap - EXIT
"$BIN/spheremap" eval --gt "$OUT/world/query0/groundtruth.txt" --est "$OUT/localized.txt" --no-align
