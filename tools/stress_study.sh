#!/bin/sh
# Stress study: image-level Monte Carlo (render, detect, filter) on the table scene with the handheld motion,
# sweeping exposure time (motion blur), occluded-frame fraction, image read noise and calibration error (a
# Kalibr-typical error times 1, 2, 4, drawn per run: `montecarlo --calib-error`), one setting changed at a time
# from the baseline: montecarlo's default camera profile, the real VI-Sensor's image formation (vi_sensor:
# 4 ms exposure, 0.74 DN read noise, ...; sim/camera_profile.hpp), no occluder, the true calibration. For every setting the detector's corner noise is first
# calibrated on rendered frames of that setting (`--calibrate-frames`, docs/montecarlo.md) and the filter runs with
# the calibrated sigma_px. Seeds 1..RUNS for every setting (common random numbers), calibration seeds 1000001.. .
# Writes $STRESS_OUT/<setting>/ (the montecarlo outputs and log.txt), the table $STRESS_TABLE and the plot
# $STRESS_PLOT (detection rate, tags detected, ATE, pose ANEES, calibrated sigma per setting).
#
# usage: tools/stress_study.sh [BUILD_DIR] [RUNS] [DURATION_S] [JOBS] [CALIB_FRAMES]
#   defaults: build, 4 runs, 12 s, 2 jobs, 200 calibration frames; run from the repository root.
#   STRESS_EXTRA="--vary-offset 30 ..." adds montecarlo flags to every setting (tools/results.sh uses
#   "--vary-offset 30 --bias-correction corner").
#   STRESS_REUSE=1 keeps the settings that already have a summary.json in STRESS_OUT (the table and plot again),
#   STRESS_SWEEPS (default "exposure occluded read_noise calib_error": the sweeps to run, baseline always),
#   STRESS_OUT (default out/stress), STRESS_TABLE (default $STRESS_OUT/stress_table.md),
#   STRESS_PLOT (default $STRESS_OUT/stress.png).
# Cost with the defaults: about 60 min on 2 cores (13 settings of ~4-5 min: the vi_sensor baseline renders 4 sub-frames
# at twice the resolution per frame, the exposure sweep 8; measured 5.3 min per setting with 3 runs x 10 s, 100
# calibration frames, 1 job).
set -eu
BUILD=${1:-build}
RUNS=${2:-4}
DUR=${3:-12}
JOBS=${4:-2}
CALIB=${5:-200}
TAGVIO="$BUILD/tools/cli/tagvio"
OUT=${STRESS_OUT:-out/stress}
TABLE=${STRESS_TABLE:-$OUT/stress_table.md}
PLOT=${STRESS_PLOT:-$OUT/stress.png}
if [ ! -x "$TAGVIO" ]; then
  echo "stress_study.sh: $TAGVIO not found; build it first: cmake --build $BUILD -j2 --target tagvio" >&2
  exit 2
fi
mkdir -p "$OUT" "$(dirname "$TABLE")" "$(dirname "$PLOT")"

run() {  # name, extra flags
  name=$1
  shift
  mkdir -p "$OUT/$name"
  if [ "${STRESS_REUSE:-0}" = 1 ] && [ -f "$OUT/$name/summary.json" ]; then
    echo "== $name: kept from an earlier run (STRESS_REUSE=1)"
    return
  fi
  echo "== $name: $* ($(date +%T))"
  "$TAGVIO" montecarlo --scene table --motion handheld --mode image --runs "$RUNS" --jobs "$JOBS" \
    --duration "$DUR" --seed 1 --skip 2 --calibrate-frames "$CALIB" --out "$OUT/$name" ${STRESS_EXTRA:-} "$@" \
    > "$OUT/$name/log.txt" 2>&1 || true
  grep -E "filter sigma_px|detection rate|^pose |^nis " "$OUT/$name/log.txt" || true
}

SWEEPS=${STRESS_SWEEPS:-exposure occluded read_noise calib_error}
run baseline
for sweep in $SWEEPS; do
  case $sweep in
    exposure) for e in 0.005 0.01 0.02; do run "exposure_$e" --exposure "$e" --subframes 8; done ;;
    occluded) for o in 0.1 0.2 0.4; do run "occluded_$o" --occluded "$o"; done ;;
    read_noise) for n in 2 5 10; do run "read_noise_$n" --read-noise "$n"; done ;;
    calib_error) for k in 1 2 4; do run "calib_error_$k" --calib-error "$k"; done ;;
    *) echo "stress_study.sh: unknown sweep '$sweep' in STRESS_SWEEPS" >&2; exit 2 ;;
  esac
done

/usr/bin/python3 - "$OUT" "$TABLE" "$RUNS" "$DUR" "$CALIB" "$BUILD" "$PLOT" "$JOBS" <<'PY'
import json, os, sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

out, table, runs, dur, calib, build, plot, jobs = sys.argv[1:9]
nan = float("nan")
# setting -> (sweep, value)
def setting(name):
    if name == "baseline":
        return None
    k, v = name.rsplit("_", 1)
    return k, float(v)

def num(x):
    return x if isinstance(x, (int, float)) else nan

rows = {}
for name in sorted(os.listdir(out)):
    s = os.path.join(out, name, "summary.json")
    if not os.path.exists(s):
        continue
    j = json.load(open(s))
    qs = j.get("quantities", [])
    q = {x.get("name"): x for x in qs}
    cn = j.get("corner_noise", {}) or {}
    tags = [x for x in qs if str(x.get("name", "")).startswith("tag")]
    rows[name] = dict(
        sigma=num(j.get("filter_sigma_px")),
        tagdet=num(cn.get("matched_tags", nan)) / max(1, cn.get("projected_tags", 0) or 0),
        det=num(j.get("detection_rate")), det_min=num(j.get("detection_rate_min_run")),
        ate=1e3 * num(j.get("mean_ate_pos_m")), failed=int(j.get("failed_runs", 0) or 0),
        **{k + "_m": num(q.get(k, {}).get("time_mean")) for k in ("pose", "position", "orientation", "velocity", "nis")},
        **{k + "_in": num(q.get(k, {}).get("fraction_inside")) for k in ("pose", "velocity", "nis")},
        tag_m=max([num(t.get("time_mean")) for t in tags] or [nan]),
        bands={x.get("dim"): x.get("band_all_runs") for x in qs if x.get("name") in ("position", "pose")})

def label(name):
    if name == "baseline":
        return "baseline (vi_sensor)"
    k, v = setting(name)
    return {"exposure": "exposure %g ms" % (1e3 * v), "occluded": "occluded %g %%" % (100 * v),
            "read_noise": "read noise %g DN" % v, "calib_error": "calibration error %g x Kalibr" % v}.get(k, name)

def baseline_value(key):
    # the baseline's own setting of a sweep, from the simulation spec in its command.txt (0 when absent)
    try:
        spec = open(os.path.join(out, "baseline", "command.txt")).read().split("spec ", 1)[1].split(" ", 1)[0]
    except (OSError, IndexError):
        return 0.0
    kv = dict(x.split("=", 1) for x in spec.replace("sim:", "").rstrip(",").split(",") if "=" in x)
    return float({"exposure": kv.get("exposure", 0), "read_noise": kv.get("read_noise", 0)}.get(key, 0))

if "baseline" not in rows:
    sys.exit("stress_study.sh: no baseline/summary.json in %s (see %s/baseline/log.txt)" % (out, out))
order = ["baseline"] + sorted([n for n in rows if n != "baseline"], key=lambda n: setting(n))
with open(table, "w") as f:
    extra = os.environ.get("STRESS_EXTRA", "").strip()
    f.write("# Stress study (image level, table scene, handheld motion)\n\n")
    f.write("Command (from the repository root): `%stools/stress_study.sh %s %s %s %s %s`\n\n"
            % ('STRESS_EXTRA="%s" ' % extra if extra else "", build, runs, dur, jobs, calib))
    f.write("%s runs x %s s per setting, seeds 1..%s for every setting, ANEES over t >= 2 s; filter sigma_px "
            "calibrated per setting on %s rendered frames. Detection: delivered frames with >= 1 detection. Tags "
            "detected: of the tags fully in view on the calibration frames, the fraction found.\n" % (runs, dur, runs, calib))
    b = rows["baseline"]["bands"]
    if b.get(3) and b.get(6):
        f.write("95 %% band of the ANEES with %s runs: d=3 [%.2f, %.2f], d=6 [%.2f, %.2f] (few runs: a sweep, not a "
                "consistency verdict).\n" % (runs, b[3][0], b[3][1], b[6][0], b[6][1]))
    f.write("\n| setting | sigma_px | detection | tags detected | failed runs | position ATE [mm] "
            "| ANEES pose (6) | pose in band | position (3) | orientation (3) | velocity (3) | worst tag (6) | ANIS (8) |\n")
    f.write("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    for n in order:
        r = rows[n]
        f.write("| %s | %.3f | %.1f %% | %.1f %% | %d | %.2f | %.2f | %.0f %% | %.2f | %.2f | %.2f | %.2f | %.2f |\n" % (
            label(n), r["sigma"], 100 * r["det"], 100 * r["tagdet"], r["failed"], r["ate"], r["pose_m"],
            100 * r["pose_in"], r["position_m"], r["orientation_m"], r["velocity_m"], r["tag_m"], r["nis_m"]))

# one column per sweep (baseline at 0), one row per metric
sweeps = [("exposure", "exposure [ms]", 1e3), ("occluded", "occluded frames [%]", 100), ("read_noise", "read noise [DN]", 1),
          ("calib_error", "calibration error [x Kalibr]", 1)]
sweeps = [x for x in sweeps if any(n != "baseline" and setting(n)[0] == x[0] for n in rows)] or sweeps[:1]
metrics = [("det", "detection rate [%]", 100), ("tagdet", "tags detected [%]", 100), ("ate", "position ATE [mm]", 1), ("pose_m", "pose ANEES (d=6)", 1),
           ("sigma", "calibrated sigma_px [px]", 1)]
fig, axes = plt.subplots(len(metrics), len(sweeps), figsize=(11, 9.5), sharex="col", squeeze=False)
for c, (sw, xl, xs) in enumerate(sweeps):
    names = ["baseline"] + sorted([n for n in rows if n != "baseline" and setting(n)[0] == sw], key=lambda n: setting(n)[1])
    xv = [xs * (baseline_value(sw) if n == "baseline" else setting(n)[1]) for n in names]
    for r_, (m, yl, ys) in enumerate(metrics):
        ax = axes[r_, c]
        ax.plot(xv, [ys * rows[n][m] for n in names], "o-")
        if m == "pose_m":
            ax.axhline(6, color="k", ls="--", lw=0.8, label="d = 6")
            # a log axis only when the values span a decade
            vals = [v for v in (ys * rows[n][m] for n in names) if v == v] or [6.0]
            if max(vals) > 10 * 6:
                ax.set_yscale("log")
            else:
                ax.set_ylim(0, max(12.0, 1.1 * max(vals)))
            ax.legend(fontsize=7)
        if m in ("det", "tagdet"):
            ax.set_ylim(0, 105)
        ax.grid(alpha=0.3)
        if c == 0:
            ax.set_ylabel(yl, fontsize=8)
        if r_ == len(metrics) - 1:
            ax.set_xlabel(xl)
fig.suptitle("stress study: table / handheld, image level, %s runs x %s s per setting" % (runs, dur), fontsize=10)
fig.tight_layout()
fig.savefig(plot, dpi=70)
PY
echo "wrote $TABLE and $PLOT"
