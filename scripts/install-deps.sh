#!/usr/bin/env bash
# Installs every build and test dependency of spheremap from Debian 12 packages.
# Idempotent; needs root (or sudo). No other network access is used (the page's npm packages:
# scripts/build.sh).
set -euo pipefail
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
PKGS=(
  build-essential cmake pkg-config ninja-build
  libgrpc++-dev libgrpc-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  libeigen3-dev libopencv-dev libpng-dev libdeflate-dev libsqlite3-dev libzstd-dev libdraco-dev
  libcli11-dev libspdlog-dev libfmt-dev nlohmann-json3-dev libgtest-dev libgmock-dev libbenchmark-dev
  python3 python3-grpcio python3-protobuf python3-yaml
  libceres-dev libgoogle-glog-dev zlib1g-dev libopenexr-dev libjpeg-dev libwebp-dev libssl-dev openssl
  clang libclang-rt-14-dev
  libtorch-dev
  postgresql-15 postgresql-15-postgis-3 libpq-dev libproj-dev
  libcpp-httplib-dev chromium
)
# The inspector's page is built with Node.js and npm (web/app; its packages come from the npm
# registry in scripts/build.sh). A machine with NodeSource's nodejs has npm inside it: Debian's
# npm package would conflict with it, so it is added only when there is no npm.
command -v node >/dev/null 2>&1 || PKGS+=(nodejs)
command -v npm >/dev/null 2>&1 || PKGS+=(npm)
# --peers adds the optional peers of `spheremap bench-peers` (Open3D).
if [ "${1:-}" = "--peers" ]; then PKGS+=(libopen3d-dev); fi
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PKGS[@]} packages present"
  exit 0
fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
