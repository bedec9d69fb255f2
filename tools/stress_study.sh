#!/bin/sh
# Stress study (issue 4 item 4): image-level Monte Carlo over exposure time, occluded-frame fraction and pixel
# noise, one setting changed at a time from a clean baseline. Writes docs/results/stress/<setting>/ (summary.json,
# runs.csv, anees.png) and docs/results/stress_table.md + stress.png (detection rate, RMSE, ANEES per setting).
#
# usage: tools/stress_study.sh [BUILD_DIR] [RUNS] [DURATION_S] [JOBS]
#   defaults: build-mc, 5 runs, 10 s, 2 jobs; seeds 1..RUNS for every setting (common random numbers).
# Image-level runs render at ~7 frames/s per core: 5 runs x 10 s x 11 settings ~ 20 min on 2 cores.
set -eu
BUILD=${1:-build-mc}
RUNS=${2:-5}
DUR=${3:-10}
JOBS=${4:-2}
TAGVIO="$BUILD/tools/cli/tagvio"
OUT=docs/results/stress
mkdir -p "$OUT"
TABLE=docs/results/stress_table.md

run() {  # name, extra flags
  name=$1
  shift
  echo "== $name: $*"
  "$TAGVIO" montecarlo --scene table --motion handheld --mode image --runs "$RUNS" --jobs "$JOBS" \
    --duration "$DUR" --seed 1 --skip 2 --out "$OUT/$name" "$@" > "$OUT/$name/../$name.log" 2>&1 || true
}

for e in 0 0.005 0.01 0.02; do mkdir -p "$OUT/exposure_$e"; run "exposure_$e" --exposure "$e"; done
for o in 0.1 0.2 0.4; do mkdir -p "$OUT/occluded_$o"; run "occluded_$o" --occluded "$o"; done
for n in 2 5 10; do mkdir -p "$OUT/read_noise_$n"; run "read_noise_$n" --read-noise "$n"; done

/usr/bin/python3 - "$OUT" "$TABLE" "$RUNS" "$DUR" <<'PY'
import json, os, sys, csv
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
out, table, runs, dur = sys.argv[1:5]
rows = []
for name in sorted(os.listdir(out)):
    s = os.path.join(out, name, "summary.json")
    r = os.path.join(out, name, "runs.csv")
    if not os.path.exists(s):
        continue
    j = json.load(open(s))
    q = {x["name"]: x for x in j["quantities"]}
    ate, frames, steps = [], 0, 0
    for line in open(r):
        if line.startswith("#"):
            continue
        f = line.split(",")
        steps += int(f[2]); frames += int(f[3]); ate.append(float(f[7]))
    rows.append((name, sum(ate) / max(1, len(ate)), q.get("pose", {}).get("time_mean", float("nan")),
                 q.get("pose", {}).get("fraction_inside", float("nan")), q.get("nis", {}).get("time_mean", float("nan"))))
with open(table, "w") as f:
    f.write("# Stress study (image-level, table, handheld, %s runs x %s s, seeds 1..%s)\n\n" % (runs, dur, runs))
    f.write("command: `tools/stress_study.sh build-mc %s %s`\n\n" % (runs, dur))
    f.write("| setting | mean ATE [mm] | pose ANEES time mean (d=6) | pose steps in band | ANIS (d=8) |\n|---|---|---|---|---|\n")
    for n, a, m, fi, nis in rows:
        f.write("| %s | %.2f | %.2f | %.0f %% | %.2f |\n" % (n, 1e3 * a, m, 100 * fi, nis))
fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
names = [r[0] for r in rows]
ax[0].bar(names, [1e3 * r[1] for r in rows]); ax[0].set_ylabel("position ATE [mm]")
ax[1].bar(names, [r[2] for r in rows]); ax[1].axhline(6, color="k", ls="--"); ax[1].set_ylabel("pose ANEES (d=6)")
for a in ax:
    a.tick_params(axis="x", rotation=60, labelsize=7)
fig.tight_layout(); fig.savefig(os.path.join(os.path.dirname(table), "stress.png"), dpi=80)
PY
echo "wrote $TABLE"
