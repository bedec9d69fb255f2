#!/bin/sh
# Two cameras against one: the `room` scene with the `fast` motion (by default with 10 ms of motion blur and optics
# blur 0.4 px, as the scene matrix renders it; STEREO_STRESS replaces those `simulate` options), simulated with the VI-Sensor's stereo rig (EuRoC cam0 and cam1, `simulate --stereo`)
# and run twice on the same files with the recommended configuration: both cameras, and cam0 only (`run --mono`).
# Per seed and over the seeds: position RMSE, the tag map error (RMS over the estimated tags of their position error
# in the reference tag's frame) and the tag-to-tag distance RMSE, orientation RMSE, mean pose NEES (d = 6) and mean
# tag NEES; the ratios stereo / mono, against the bound of 0.8 for position RMSE and tag map error. Writes
# $STEREO_OUT/seed<k>/{D,E2,E1,F2,F1} and the table $STEREO_TABLE.
#
# usage: tools/stereo_study.sh [BUILD_DIR] [DURATION_S] [SEEDS]     defaults: build, 30 s, "1 2 3"; from the repo root
#   STEREO_OUT (default out/stereo), STEREO_TABLE (default $STEREO_OUT/stereo_table.md),
#   STEREO_REUSE=1 (run again on the datasets simulated before), STEREO_STRESS (default "--optics-blur 0.4 --exposure 0.01 --blur-subframes 4"; "" for sharp renders)
# Cost with the defaults: about 6 min on 2 cores.
set -eu
BUILD=${1:-build}
DUR=${2:-30}
SEEDS=${3:-"1 2 3"}
TAGVIO="$BUILD/tools/cli/tagvio"
OUT=${STEREO_OUT:-out/stereo}
TABLE=${STEREO_TABLE:-$OUT/stereo_table.md}
STRESS=${STEREO_STRESS-"--optics-blur 0.4 --exposure 0.01 --blur-subframes 4"}
if [ ! -x "$TAGVIO" ]; then
  echo "stereo_study.sh: $TAGVIO not found; build it first: cmake --build $BUILD -j2 --target tagvio" >&2
  exit 2
fi
mkdir -p "$OUT" "$(dirname "$TABLE")"

for seed in $SEEDS; do
  cell="$OUT/seed$seed"
  echo "== room / fast / seed $seed, $DUR s ($(date +%T))"
  if [ -n "${STEREO_REUSE:-}" ] && [ -d "$cell/D/mav0" ]; then
    : > "$cell/log.txt"
  else
    rm -rf "$cell"
    mkdir -p "$cell"
    # shellcheck disable=SC2086
    "$TAGVIO" simulate --scene scenes/room.xml --motion fast --duration "$DUR" --seed "$seed" --stereo $STRESS \
      --out "$cell/D" --force --quiet > "$cell/log.txt" 2>&1
  fi
  "$TAGVIO" run "$cell/D" --config config/vi_sensor.yaml --out "$cell/E2" --force >> "$cell/log.txt" 2>&1
  "$TAGVIO" run "$cell/D" --mono --config config/vi_sensor.yaml --out "$cell/E1" --force >> "$cell/log.txt" 2>&1
  "$TAGVIO" eval --gt "$cell/D" --est "$cell/E2" --out "$cell/F2" --no-plot >> "$cell/log.txt" 2>&1
  "$TAGVIO" eval --gt "$cell/D" --est "$cell/E1" --out "$cell/F1" --no-plot >> "$cell/log.txt" 2>&1
done

/usr/bin/python3 - "$OUT" "$TABLE" "$DUR" "$SEEDS" "$STRESS" <<'PY'
import json, math, os, sys

out, table, dur, seeds, stress = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4].split(), sys.argv[5]

def figures(path):
    m = json.load(open(path))
    tags = m["tags"]["per_tag"]
    return {
        "pos": m["ate_position_rmse_m"] * 1e3,
        "rot": m["ate_rotation_rmse_deg"],
        "map": math.sqrt(sum(t["position_error_m"] ** 2 for t in tags) / len(tags)) * 1e3 if tags else float("nan"),
        "dist": m["tags"]["distance_rmse_m"] * 1e3,
        "nees": m["mean_nees"]["pose"],
        "tag_nees": sum(t["nees"] for t in tags) / len(tags) if tags else float("nan"),
        "tags": len(tags),
    }

rows = []
all2, all1 = [], []
for seed in seeds:
    cell = os.path.join(out, "seed" + seed)
    s, m = figures(os.path.join(cell, "F2", "metrics.json")), figures(os.path.join(cell, "F1", "metrics.json"))
    all2.append(s)
    all1.append(m)
    for name, f in (("cam0 + cam1", s), ("cam0 only", m)):
        rows.append("| %s | %s | %.2f | %.3f | %.2f | %.2f | %.2f | %.1f | %d |" % (
            seed, name, f["pos"], f["rot"], f["map"], f["dist"], f["nees"], f["tag_nees"], f["tags"]))

def rms(fs, k):
    return math.sqrt(sum(f[k] ** 2 for f in fs) / len(fs))

lines = [
    "Two cameras against one on `room` / `fast` (%s s, seeds %s, `simulate --stereo %s`; `config/vi_sensor.yaml`). "
    "Written by `tools/stereo_study.sh`." % (dur, ", ".join(seeds), stress or "(sharp renders)"),
    "",
    "| seed | cameras | position RMSE [mm] | orientation RMSE [deg] | tag map error [mm] | tag-to-tag distance RMSE [mm] "
    "| pose NEES (d = 6) | tag NEES (d = 6) | tags |",
    "|---|---|---|---|---|---|---|---|---|",
] + rows
p2, p1, t2, t1 = rms(all2, "pos"), rms(all1, "pos"), rms(all2, "map"), rms(all1, "map")
lines += [
    "",
    "Over the seeds (RMS): position %.2f mm with both cameras, %.2f mm with cam0 only: ratio %.2f (bound 0.8, %s); "
    "tag map error %.2f against %.2f mm: ratio %.2f (bound 0.8, %s)." % (
        p2, p1, p2 / p1, "met" if p2 / p1 <= 0.8 else "MISSED", t2, t1, t2 / t1, "met" if t2 / t1 <= 0.8 else "MISSED"),
]
open(table, "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
