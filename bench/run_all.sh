#!/bin/sh
# Every performance budget of docs/performance.md, measured in one run on this machine, as a table with the ratio
# and PASS/MISS. Speed goals live here, never in ctest.
#
# usage: sh bench/run_all.sh [BUILD_DIR]      from the repository root; BUILD_DIR defaults to build
#   needs a Release build with the benchmarks: cmake -S . -B build -DCMAKE_BUILD_TYPE=Release (Google Benchmark found)
#   then cmake --build build -j2 --target tagvio bench_filter bench_detect bench_simulate
#   BENCH_OUT (default out/bench): scratch folder (renders, runs, logs)
# Cost: about 5 min on 2 cores (three 20 s renders, the EuRoC recording, the benchmark programs).
set -eu
BUILD=${1:-build}
T="$BUILD/tools/cli/tagvio"
OUT=${BENCH_OUT:-out/bench}
EUROC=${EUROC:-../shared/data/euroc_imu_april}
for b in "$T" "$BUILD/bench/bench_filter" "$BUILD/bench/bench_detect" "$BUILD/bench/bench_simulate"; do
  if [ ! -x "$b" ]; then
    echo "run_all.sh: $b not found; build it first (see the header of this script)" >&2
    exit 2
  fi
done
mkdir -p "$OUT"
ROWS="$OUT/rows.tsv"
: > "$ROWS"
# row BUDGET MEASURED VALUE LIMIT DIRECTION(le|ge)
row() { printf '%s\t%s\t%s\t%s\t%s\n' "$1" "$2" "$3" "$4" "$5" >> "$ROWS"; }
json() { /usr/bin/python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2], {}, {'d': d}))" "$@"; }

# renders: one 20 s dataset per scene, then the full run and the detector alone on each
for scene in aprilgrid dense table; do
  echo "== $scene: simulate, run, run --detect-only ($(date +%T))"
  "$T" simulate --scene "scenes/$scene.xml" --motion handheld --duration 20 --seed 1 --optics-blur 0.4 \
    --out "$OUT/$scene/D" --force --quiet > "$OUT/$scene.log" 2>&1
  "$T" run "$OUT/$scene/D" --config config/vi_sensor.yaml --out "$OUT/$scene/E" --force --no-eval >> "$OUT/$scene.log" 2>&1
  "$T" run "$OUT/$scene/D" --config config/vi_sensor.yaml --out "$OUT/$scene/G" --force --detect-only >> "$OUT/$scene.log" 2>&1
  S="$OUT/$scene/E/summary.json" G="$OUT/$scene/G/summary.json"
  run_fps=$(json "$S" "d['frames'] / d['time_s']['total']")
  det_fps=$(json "$G" "d['frames'] / d['time_s']['total']")
  row "tagvio run throughput vs detector only, $scene" "$(printf '%.1f vs %.1f frames/s' "$run_fps" "$det_fps")" \
    "$(json "$S" "$run_fps / $det_fps")" 0.9 ge
  # what reading (decoding) and writing add to the run: the time the busiest stage (the detection thread, or the
  # filter) is not at work; the filter thread's wait for the decoder and its writing are shown beside it
  row "image decoding and output writing, share of run time, $scene" \
    "$(json "$S" "'%.2f of %.2f s (the filter thread reads %.2f s, writes %.2f s)' % (d['time_s']['total'] - max(d['time_s']['detection'], d['time_s']['filter']), d['time_s']['total'], d['time_s']['read'], d['time_s']['total'] - d['time_s']['filter'] - d['time_s']['wait_detection'] - d['time_s']['read'])")" \
    "$(json "$S" "(d['time_s']['total'] - max(d['time_s']['detection'], d['time_s']['filter'])) / d['time_s']['total']")" 0.15 le
  if [ "$scene" = aprilgrid ]; then
    row "filter time / detection time per frame, aprilgrid ($(json "$S" "d['tags']") tags in state, $(json "$S" "'%.0f' % (d['detections'] / max(d['frames'], 1))") seen)" \
      "$(json "$S" "'%.2f vs %.2f ms' % (1e3 * d['time_s']['filter'] / d['frames'], 1e3 * d['time_s']['detection'] / d['frames'])")" \
      "$(json "$S" "d['time_s']['filter'] / d['time_s']['detection']")" 0.25 le
  fi
done

# the real recording: filter time per frame
if [ -d "$EUROC" ]; then
  echo "== real EuRoC recording ($(date +%T))"
  "$T" run "$EUROC" --config config/euroc_aprilgrid.yaml --out "$OUT/euroc" --force --no-eval > "$OUT/euroc.log" 2>&1
  S="$OUT/euroc/summary.json"
  row "filter per frame, real EuRoC recording ($(json "$S" "d['tags']") tags)" \
    "$(json "$S" "'%.2f ms (%.1fx real time on one core)' % (1e3 * d['time_s']['filter'] / d['frames'], d['frames'] / 20.0 / d['time_s']['filter'])")" \
    "$(json "$S" "1e3 * d['time_s']['filter'] / d['frames']")" 3 le
fi

# image-level Monte Carlo on one and on two workers: runs per wall minute
echo "== image-level Monte Carlo, 1 and 2 workers ($(date +%T))"
# (wall time and the CPU time of the process: the cores it keeps busy)
for j in 1 2; do
  set -- $(/usr/bin/python3 - "$T" "$OUT" "$j" <<'PY'
import resource, subprocess, sys, time
t, out, j = sys.argv[1:4]
t0 = time.time()
with open("%s/mc_j%s.log" % (out, j), "w") as log:
    subprocess.run([t, "montecarlo", "--scene", "table", "--motion", "handheld", "--mode", "image", "--runs", "4",
                    "--jobs", j, "--duration", "5", "--skip", "1", "--calibrate-frames", "40",
                    "--out", "%s/mc_j%s" % (out, j)], stdout=log, stderr=log)
wall = time.time() - t0
ru = resource.getrusage(resource.RUSAGE_CHILDREN)
print(wall, (ru.ru_utime + ru.ru_stime) / wall)
PY
)
  eval "wall_$j=$1 cores_$j=$2"
done
# the budget is that a Monte Carlo keeps both cores busy; llvmpipe renders on every core, so one worker already
# does, and a second adds little (the runs per wall minute of both are shown)
row "image-level Monte Carlo uses both cores (4 runs x 5 s): CPU time / wall time with 2 workers" \
  "$(/usr/bin/python3 -c "print('%.1f / %.1f runs per wall minute with 2 / 1 workers; cores busy %.2f / %.2f of $(nproc)' % (240 / $wall_2, 240 / $wall_1, $cores_2, $cores_1))")" \
  "$cores_2" 1.6 ge

# a short measurement-level Monte Carlo with and without its plot (alternated, median of 3 each): the plot's share
# of the wall time, the cost of plotting on the critical path
echo "== measurement-level Monte Carlo with and without its plot ($(date +%T))"
set -- $(/usr/bin/python3 - "$T" "$OUT" <<'PY'
import statistics, subprocess, sys, time
t, out = sys.argv[1:3]
wall = {True: [], False: []}
for _ in range(3):
    for plot in (True, False):
        t0 = time.time()
        r = subprocess.run([t, "montecarlo", "--runs", "20", "--duration", "30", "--out", "%s/mc_plot" % out]
                           + ([] if plot else ["--no-plot"]), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if r.returncode not in (0, 1):  # 1: the study missed its target, still a timing
            sys.exit("tagvio montecarlo failed (exit %d)" % r.returncode)
        wall[plot].append(time.time() - t0)
w, wo = statistics.median(wall[True]), statistics.median(wall[False])
print(w, wo, max(0.0, w - wo) / w)
PY
)
row "Monte Carlo plot, share of a short study's wall time (20 x 30 s, measurement level)" \
  "$(printf '%.2f s with, %.2f s without' "$1" "$2")" "$(printf '%.3f' "$3")" 0.05 le

# benchmark programs
echo "== bench_filter ($(date +%T))"
"$BUILD/bench/bench_filter" > "$OUT/bench_filter.txt" 2>&1
echo "== bench_detect ($(date +%T))"
"$BUILD/bench/bench_detect" > "$OUT/bench_detect.txt" 2>&1
t100=$(sed -n 's/^budget: 100 tags in state, 30 seen: \([0-9.]*\) ms.*/\1/p' "$OUT/bench_filter.txt")
row "filter per frame, 100 tags in state, 30 seen (synthetic)" "$t100 ms" "$t100" 10 le
for k in 10 30; do
  p=$(sed -n "s/^budget: $k tags seen that cannot be initialised: +\([0-9.]*\) ms.*/\1/p" "$OUT/bench_filter.txt")
  row "extra filter work per frame, $k grazing tags seen (synthetic)" "+$p ms" "$p" 1 le
done
for scene in table aprilgrid dense room; do
  echo "== bench_simulate $scene ($(date +%T))"
  "$BUILD/bench/bench_simulate" --scene "scenes/$scene.xml" --benchmark_min_time=2 > "$OUT/bench_simulate_$scene.txt" 2>&1
  r=$(sed -n 's/^interleaved, steady state: .* ratio \([0-9.]*\).*/\1/p' "$OUT/bench_simulate_$scene.txt")
  row "tagvio simulate vs bare render loop, $scene" "$(sed -n 's/^interleaved, steady state: \(.*\), ratio.*/\1/p' "$OUT/bench_simulate_$scene.txt")" "$r" 0.9 ge
done

echo
echo "machine: $(nproc) cores, $(sed -n 's/^model name\s*: //p' /proc/cpuinfo | head -1); $(date -u '+%Y-%m-%d %H:%M UTC'); commit $(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
echo
/usr/bin/python3 - "$ROWS" <<'PY'
import sys
print("| budget | measured | ratio or value | limit | verdict |")
print("|---|---|---|---|---|")
for line in open(sys.argv[1]):
    name, measured, value, limit, how = line.rstrip("\n").split("\t")
    try:
        v, l = float(value), float(limit)
        ok = v <= l if how == "le" else v >= l
        print("| %s | %s | %.3g | %s %s | %s |" % (name, measured, v, "<=" if how == "le" else ">=", limit,
                                                 "PASS" if ok else "**MISS**"))
    except ValueError:
        print("| %s | %s | n/a | %s | **MISS** (not measured) |" % (name, measured, limit))
PY
echo
echo "filter cost against tags in state (bench_filter):"
sed -n '/^filter time per frame/,/^cost grows/p' "$OUT/bench_filter.txt"
echo
echo "detection (bench_detect):"
sed -n '/^real EuRoC AprilGrid image/,$p' "$OUT/bench_detect.txt"
