#!/usr/bin/env bash
# Install what is needed, build, and run the whole test suite (ctest), then the library's unit tests under the
# sanitizers. Used by CI (.ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
BUILD=${TAGVIO_BUILD_DIR:-build}
cmake -S . -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build "$BUILD" -j "$(nproc)"
ctest --test-dir "$BUILD" --output-on-failure -j "$(nproc)" --timeout 600
# the library and its unit tests once more under AddressSanitizer + UndefinedBehaviorSanitizer (CMakePresets.json,
# preset "sanitize": about 6 min to build and 1 min to run on 2 cores), the parser fuzz tests included
SECONDS=0
cmake --preset sanitize > /dev/null
cmake --build --preset sanitize -j "$(nproc)"
ctest --preset sanitize -j "$(nproc)"
echo "tools/test.sh: sanitizer build and unit tests took ${SECONDS} s"
