#!/usr/bin/env bash
# Installs the Debian packages excaplan builds, tests, benchmarks and plots with. Idempotent:
# packages already present are not touched, so a second run does nothing.
set -euo pipefail

packages=(
  g++ cmake ninja-build pkg-config
  libeigen3-dev
  coinor-libipopt-dev liblapack-dev libblas-dev
  libnlopt-cxx-dev
  nlohmann-json3-dev
  catch2
  libbenchmark-dev
  python3-matplotlib python3-numpy python3-pil
  doxygen
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all packages present"
  exit 0
fi

sudo=""
if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
echo "setup: installing ${missing[*]}"
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
