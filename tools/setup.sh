#!/usr/bin/env bash
# Install every Debian 12 package tagvio needs to build, test and plot.
# Idempotent: packages already present are skipped by apt.
set -euo pipefail
PKGS=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev libopencv-dev libapriltag-dev
  libmujoco-dev libosmesa6-dev
  libyaml-cpp-dev libcli11-dev libspdlog-dev libfmt-dev zlib1g-dev
  librosbag-storage-dev libsensor-msgs-dev libroscpp-dev libnav-msgs-dev libtf2-msgs-dev python3-rosmaster
  libceres-dev
  libgtest-dev libgmock-dev googletest libbenchmark-dev
  python3-matplotlib python3-numpy python3-scipy python3-yaml python3-pil
)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "tagvio setup: installing ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
