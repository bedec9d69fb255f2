#!/usr/bin/env bash
# Install what is needed, build, and run the whole test suite (ctest). Used by CI (.ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
BUILD=${TAGVIO_BUILD_DIR:-build}
cmake -S . -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build "$BUILD" -j "$(nproc)"
ctest --test-dir "$BUILD" --output-on-failure -j "$(nproc)" --timeout 600
