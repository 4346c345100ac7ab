#!/usr/bin/env bash
# Builds the libFuzzer targets (fuzz/, clang with ASan and UBSan, tree build-fuzz/) and runs each
# for FUZZ_SECONDS (default 60) from seed corpora made of real blobs: a small synthetic map built
# by the main tree's `spheremap` (build/bin, built first by scripts/build.sh) is split into its
# blobs, its run's PNG frames and its Draco cloud. Exit 1 on the first crash, leak, timeout or
# out-of-memory; the reproducer is left in build-fuzz/artifacts/. Prints executions per target.
#   FUZZ_SECONDS=600 bash scripts/fuzz.sh      # a longer run (docs/SECURITY.md has the figures)
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_TARGET="${FUZZ_SECONDS:-60}"
ROOT="$PWD"
FUZZ_BUILD="$ROOT/build-fuzz"
CLI="$ROOT/build/bin/spheremap"
[ -x "$CLI" ] || { echo "fuzz: $CLI is missing: run scripts/build.sh first" >&2; exit 1; }

cmake -S . -B "$FUZZ_BUILD" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
  -DSPHEREMAP_FUZZERS=ON -DSPHEREMAP_BUILD_TESTS=OFF -DSPHEREMAP_BUILD_BENCHMARKS=OFF > /dev/null
cmake --build "$FUZZ_BUILD" -j2 --target fuzz_blob fuzz_sphere_blob fuzz_png fuzz_draco fuzz_tokens fuzz_run_readers fuzz_proto fuzz_requests fuzz_web_requests

SEEDS="$FUZZ_BUILD/seeds"
if [ ! -d "$SEEDS/fuzz_blob" ]; then
  work="$(mktemp -d)"
  trap 'rm -rf "$work"' EXIT
  "$CLI" synth --out "$work/w" --blocks-x 1 --blocks-y 1 --sphere-width 128 --spacing 30 --overlap 0 \
    --query-length 2 --query-fps 5 -q
  "$CLI" build-gt --input "$work/w" --out "$work/m.db" --salient-points 500 -q
  "$CLI" export-cloud "$work/m.db" --out "$work/c.drc" -q
  mkdir -p "$SEEDS"/{fuzz_blob,fuzz_sphere_blob,fuzz_png,fuzz_draco,fuzz_tokens,fuzz_run_readers,fuzz_proto}
  /usr/bin/python3 - "$work/m.db" "$SEEDS" <<'PY'
import os, sqlite3, sys
db, seeds = sys.argv[1], sys.argv[2]
con = sqlite3.connect(db)
rows = con.execute("SELECT b.id, b.channel, b.level, b.data, s.width, s.height, s.camera_kind, s.num_levels"
                   " FROM blobs b JOIN spheres s ON s.id = b.sphere_id ORDER BY b.id LIMIT 200").fetchall()
for bid, channel, level, data, w, h, kind, levels in rows:
    open(os.path.join(seeds, "fuzz_blob", f"blob{bid}"), "wb").write(data)
    # fuzz_sphere_blob's prefix: the sphere's camera, levels, the blob's channel and level.
    if (w - 8) % 8 == 0 and (h - 4) % 4 == 0 and (w - 8) // 8 < 64 and (h - 4) // 4 < 64:
        kind_bit = 1 if kind == 1 else 0
        prefix = bytes([(w - 8) // 8, (h - 4) // 4, kind_bit | (((levels - 1) % 4) << 1), channel - 1, level])
        open(os.path.join(seeds, "fuzz_sphere_blob", f"blob{bid}"), "wb").write(prefix + data)
PY
  n=0
  for f in $(find "$work/w" -name '*.png' | head -40); do cp "$f" "$SEEDS/fuzz_png/seed$((n++)).png"; done
  cp "$work/c.drc" "$SEEDS/fuzz_draco/cloud.drc"
  for i in 1 2 3; do "$CLI" token create --scope read,localize --maps "city,m$i" --json > "$SEEDS/fuzz_tokens/t$i.json"; done
  "$CLI" token create --scope admin --json | /usr/bin/python3 -c 'import json,sys; print(json.load(sys.stdin)["entry"])' \
    > "$SEEDS/fuzz_tokens/entry"
  printf '127.0.0.1:50051' > "$SEEDS/fuzz_tokens/listen4"
  printf '[::1]:0' > "$SEEDS/fuzz_tokens/listen6"
  for f in rgb.txt depth.txt intrinsics.txt groundtruth.txt; do
    [ -f "$work/w/query0/$f" ] && head -c 20000 "$work/w/query0/$f" > "$SEEDS/fuzz_run_readers/$f"
  done
  PYTHONPATH="$ROOT/scripts" /usr/bin/python3 - "$work/m.db" "$SEEDS/fuzz_proto" <<'PY'
import os, sqlite3, sys
from proto_wire import f_int, f_msg
# Wire messages by hand (protobuf encoding): an IngestSpheresRequest chunk of a real blob and a
# GetSphereResponse of one, so the fuzzer starts from valid messages.
con = sqlite3.connect(sys.argv[1])
for i, (sid, ch, lvl, data) in enumerate(con.execute("SELECT sphere_id, channel, level, data FROM blobs LIMIT 6")):
    data = data[:4000]
    chunk = f_int(1, sid) + f_int(2, ch) + f_int(3, lvl) + f_int(5, len(data)) + f_msg(6, data)
    open(os.path.join(sys.argv[2], f"ingest{i}"), "wb").write(f_msg(5, chunk))
    open(os.path.join(sys.argv[2], f"sphere{i}"), "wb").write(f_msg(2, chunk))
PY
fi
mkdir -p "$SEEDS"/{fuzz_tokens,fuzz_run_readers,fuzz_proto,fuzz_requests}
if [ ! -e "$SEEDS/fuzz_requests/nearest" ]; then
  # Valid requests by hand (protobuf encoding): QueryNearest with a position and a heading, a
  # StreamSpheres update with a pose, velocity and held spheres, a GetGraph box, a RenderView.
  PYTHONPATH="$ROOT/scripts" /usr/bin/python3 - "$SEEDS/fuzz_requests" <<'PY'
import os, sys
from proto_wire import f_dbl, f_int, f_msg
def vec(x, y, z): return f_dbl(1, x) + f_dbl(2, y) + f_dbl(3, z)
pose = f_msg(1, vec(10, 2, 1.5)) + f_msg(2, f_dbl(4, 1.0))
seeds = {
    "nearest": f_msg(1, b"city") + f_msg(2, vec(10, 2, 1.5)) + f_int(4, 4) + f_dbl(5, 30) + f_dbl(6, 0.5),
    "stream": f_msg(1, b"city") + f_msg(2, pose) + f_msg(3, vec(10, 0, 0)) +
              f_msg(4, f_int(1, 3) + f_int(2, 1) + f_int(3, 2)) + f_int(5, 1 << 24) + f_dbl(6, 3) + f_dbl(7, 30) + f_int(8, 3),
    "graph": f_msg(1, b"city") + f_msg(2, f_msg(1, vec(0, 0, -5)) + f_msg(2, vec(100, 100, 5))),
    "render": f_msg(1, b"city") + f_msg(2, pose) +
              f_msg(3, f_int(1, 2) + f_int(2, 320) + f_int(3, 240) + f_dbl(4, 300) + f_dbl(5, 300) + f_dbl(6, 160) + f_dbl(7, 120)) +
              f_int(4, 2) + f_dbl(5, 20),
}
for name, data in seeds.items():
    open(os.path.join(sys.argv[1], name), "wb").write(data)
PY
fi

# The inspector's requests: a path, a newline, a query value (a box or an integer).
mkdir -p "$SEEDS/fuzz_web_requests"
printf '/api/maps/city/graph\n-24.5,-40.9,184.4,121.0' > "$SEEDS/fuzz_web_requests/graph"
printf '/api/maps/city/spheres/12/depth.png\n3' > "$SEEDS/fuzz_web_requests/sphere"
printf '/api/maps/city/tiles/-1/2/cloud.drc\n4' > "$SEEDS/fuzz_web_requests/cloud"

mkdir -p "$FUZZ_BUILD/artifacts" "$FUZZ_BUILD/corpus"
total=0
for target in ${FUZZ_TARGETS:-fuzz_blob fuzz_sphere_blob fuzz_png fuzz_draco fuzz_tokens fuzz_run_readers fuzz_proto fuzz_requests fuzz_web_requests}; do
  corpus="$FUZZ_BUILD/corpus/$target"
  mkdir -p "$corpus"
  log="$FUZZ_BUILD/$target.log"
  if ! "$FUZZ_BUILD/fuzz/$target" "$corpus" "$SEEDS/$target" -max_total_time="$SECONDS_PER_TARGET" \
      -rss_limit_mb=2048 -malloc_limit_mb=1024 -timeout=10 -max_len=1048576 \
      -artifact_prefix="$FUZZ_BUILD/artifacts/$target-" -print_final_stats=1 > "$log" 2>&1; then
    echo "fuzz: $target FAILED; its log:" >&2
    tail -60 "$log" >&2
    exit 1
  fi
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*' || echo 0)
  total=$((total + runs))
  echo "fuzz: $target: $runs executions in ${SECONDS_PER_TARGET} s, coverage $cov edges, no crash"
done
echo "fuzz: $total executions in all, no crash"
