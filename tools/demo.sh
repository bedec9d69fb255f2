#!/usr/bin/env bash
# The main job: simulate the default scene, run the estimator on it, print its accuracy and write plots.
#   bash tools/demo.sh [OUT_DIR]        (default OUT_DIR: out/demo)
# Environment: DURATION (s, default 60), SEED (default 1), SCENE (default scenes/table.xml), MOTION (default handheld).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
BUILD=${TAGVIO_BUILD_DIR:-build}
cmake -S . -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build "$BUILD" -j "$(nproc)" --target tagvio
OUT=${1:-out/demo}
DURATION=${DURATION:-60}
SEED=${SEED:-1}
SCENE=${SCENE:-scenes/table.xml}
MOTION=${MOTION:-handheld}
TAGVIO="$BUILD/tools/cli/tagvio"
mkdir -p "$OUT"

echo "== 1/3 simulate $SCENE, $MOTION, ${DURATION} s, seed $SEED -> $OUT/dataset"
"$TAGVIO" simulate --scene "$SCENE" --motion "$MOTION" --duration "$DURATION" --seed "$SEED" --out "$OUT/dataset" --force

echo "== 2/3 estimate (images -> AprilTag -> EKF) -> $OUT/estimate"
"$TAGVIO" run "$OUT/dataset" --config config/vi_sensor.yaml --out "$OUT/estimate" --force

if "$TAGVIO" eval --help > /dev/null 2>&1; then
  echo "== 3/3 evaluate and plot -> $OUT/eval"
  "$TAGVIO" eval --gt "$OUT/dataset" --est "$OUT/estimate" --out "$OUT/eval"
  echo "plots: $OUT/eval/*.png"
fi
