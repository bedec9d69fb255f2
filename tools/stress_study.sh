#!/bin/sh
# Stress study (issue 4 item 4): image-level Monte Carlo (render, detect, filter) on the table scene with the
# handheld motion, sweeping exposure time (motion blur), occluded-frame fraction and image read noise, one setting
# changed at a time from a clean baseline (exposure 0, no occluder, no noise). For every setting the detector's
# corner noise is first calibrated on rendered frames of that setting (`--calibrate-frames`, see docs/montecarlo.md)
# and the filter runs with that sigma_px. Seeds 1..RUNS for every setting (common random numbers), calibration
# seeds 1000001.. . Writes docs/results/stress/<setting>/ (summary.json, runs.csv, corner_noise.json, anees.png,
# log) and docs/results/stress_table.md + docs/results/stress.png (detection rate, RMSE, ANEES, calibrated sigma).
#
# usage: tools/stress_study.sh [BUILD_DIR] [RUNS] [DURATION_S] [JOBS] [CALIB_FRAMES]
#   defaults: build-study, 4 runs, 12 s, 2 jobs, 200 calibration frames; run from the repository root.
#   STRESS_EXTRA="--vary-offset 30 ..." adds montecarlo flags to every setting.
# Cost: ~20 frames/s per core without blur; blur renders 8 sub-frames per frame (~4x slower per frame here).
set -eu
BUILD=${1:-build-study}
RUNS=${2:-4}
DUR=${3:-12}
JOBS=${4:-2}
CALIB=${5:-200}
TAGVIO="$BUILD/tools/cli/tagvio"
OUT=${STRESS_OUT:-docs/results/stress}          # override (both) for a trial run elsewhere
TABLE=${STRESS_TABLE:-docs/results/stress_table.md}
mkdir -p "$OUT"

run() {  # name, extra flags
  name=$1
  shift
  mkdir -p "$OUT/$name"
  echo "== $name: $* ($(date +%T))"
  "$TAGVIO" montecarlo --scene table --motion handheld --mode image --runs "$RUNS" --jobs "$JOBS" \
    --duration "$DUR" --seed 1 --skip 2 --calibrate-frames "$CALIB" --out "$OUT/$name" ${STRESS_EXTRA:-} "$@" \
    > "$OUT/$name/log.txt" 2>&1 || true
  grep -E "filter sigma_px|detection rate|^pose |^nis " "$OUT/$name/log.txt" || true
}

run baseline
for e in 0.005 0.01 0.02; do run "exposure_$e" --exposure "$e"; done
for o in 0.1 0.2 0.4; do run "occluded_$o" --occluded "$o"; done
for n in 2 5 10; do run "read_noise_$n" --read-noise "$n"; done

/usr/bin/python3 - "$OUT" "$TABLE" "$RUNS" "$DUR" "$CALIB" "$BUILD" <<'PY'
import json, os, sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

out, table, runs, dur, calib, build = sys.argv[1:7]
# setting -> (sweep, value)
def setting(name):
    if name == "baseline":
        return None
    k, v = name.rsplit("_", 1)
    return k, float(v)

rows = {}
for name in sorted(os.listdir(out)):
    s = os.path.join(out, name, "summary.json")
    if not os.path.exists(s):
        continue
    j = json.load(open(s))
    q = {x["name"]: x for x in j["quantities"]}
    cn = j.get("corner_noise", {})
    tags = [x for x in j["quantities"] if x["name"].startswith("tag")]
    rows[name] = dict(
        sigma=j.get("filter_sigma_px", float("nan")),
        robust=(sum(v * v for v in cn.get("robust_sigma_px", [float("nan")] * 2)) / 2) ** 0.5,
        lag1=max(cn.get("lag1_corr", [float("nan")] * 2)),
        tagdet=cn.get("matched_tags", 0) / max(1, cn.get("projected_tags", 0)),
        det=j.get("detection_rate", float("nan")), det_min=j.get("detection_rate_min_run", float("nan")),
        ate=1e3 * j.get("mean_ate_pos_m", float("nan")), failed=j.get("failed_runs", 0),
        **{k + "_m": q.get(k, {}).get("time_mean", float("nan")) for k in ("pose", "position", "orientation", "velocity", "nis")},
        **{k + "_in": q.get(k, {}).get("fraction_inside", float("nan")) for k in ("pose", "velocity", "nis")},
        tag_m=max([t["time_mean"] for t in tags] or [float("nan")]))

def label(name):
    if name == "baseline":
        return "baseline (clean)"
    k, v = setting(name)
    return {"exposure": "exposure %g ms" % (1e3 * v), "occluded": "occluded %g %%" % (100 * v),
            "read_noise": "read noise %g DN" % v}[k]

order = ["baseline"] + sorted([n for n in rows if n != "baseline"], key=lambda n: setting(n))
with open(table, "w") as f:
    f.write("# Stress study (image level, table scene, handheld motion)\n\n")
    f.write("%s runs x %s s per setting, seeds 1..%s (the same for every setting), ANEES over t >= 2 s; filter "
            "sigma_px calibrated per setting on %s rendered frames (calibration seed 1000001).\n\n" % (runs, dur, runs, calib))
    f.write("Detection rate: delivered frames with >= 1 detection / delivered frames, over the runs. Tags detected: "
            "of the tags fully in view (projected), the fraction the detector found, on the calibration frames.\n\n")
    extra = os.environ.get("STRESS_EXTRA", "").strip()
    f.write("Command (from the repository root): `%stools/stress_study.sh %s %s %s 2 %s`\n\n"
            % ('STRESS_EXTRA="%s" ' % extra if extra else "", build, runs, dur, calib))
    bands = {x["dim"]: x["band_all_runs"] for x in json.load(open(os.path.join(out, "baseline", "summary.json")))["quantities"]
             if x["name"] in ("position", "pose")}
    f.write("95 %% band of the ANEES with all %s runs: d=3 [%.2f, %.2f], d=6 [%.2f, %.2f]; with so few runs the band is "
            "wide, so read the time means as well as the fraction inside.\n\n" % (runs, bands[3][0], bands[3][1], bands[6][0], bands[6][1]))
    f.write("| setting | sigma_px (calibrated) | MAD sigma [px] | detection rate (min run) | failed runs | position ATE [mm] "
            "| tags detected (calibration) | ANEES pose (d=6) | position (3) | orientation (3) | velocity (3) | worst tag (6) | ANIS (8) | pose steps in band |\n")
    f.write("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    for n in order:
        r = rows[n]
        f.write("| %s | %.3f | %.3f | %.1f %% (%.1f %%) | %d | %.2f | %.1f %% | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %.0f %% |\n" % (
            label(n), r["sigma"], r["robust"], 100 * r["det"], 100 * r["det_min"], r["failed"], r["ate"],
            100 * r["tagdet"], r["pose_m"],
            r["position_m"], r["orientation_m"], r["velocity_m"], r["tag_m"], r["nis_m"], 100 * r["pose_in"]))

# one column per sweep (baseline at 0), one row per metric
sweeps = [("exposure", "exposure [ms]", 1e3), ("occluded", "occluded frames [%]", 100), ("read_noise", "read noise [DN]", 1)]
metrics = [("det", "detection rate [%]", 100), ("tagdet", "tags detected [%]", 100), ("ate", "position ATE [mm]", 1), ("pose_m", "pose ANEES (d=6)", 1),
           ("sigma", "calibrated sigma_px [px]", 1)]
fig, axes = plt.subplots(len(metrics), len(sweeps), figsize=(9, 9.5), sharex="col", squeeze=False)
for c, (sw, xl, xs) in enumerate(sweeps):
    names = ["baseline"] + sorted([n for n in rows if n != "baseline" and setting(n)[0] == sw], key=lambda n: setting(n)[1])
    xv = [0.0 if n == "baseline" else xs * setting(n)[1] for n in names]
    for r_, (m, yl, ys) in enumerate(metrics):
        ax = axes[r_, c]
        ax.plot(xv, [ys * rows[n][m] for n in names], "o-")
        if m == "pose_m":
            ax.axhline(6, color="k", ls="--", lw=0.8, label="d = 6")
            # a log axis only when the values span a decade (they did before the corner-noise model)
            vals = [ys * rows[n][m] for n in names]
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
fig.savefig(os.path.join(os.path.dirname(table), "stress.png"), dpi=70)
PY
echo "wrote $TABLE and $(dirname "$TABLE")/stress.png"
