#!/usr/bin/env bash
# Regenerates docs/results/: the current figures of tagvio, and docs/results/README.md written from the outputs.
#
#   bash tools/results.sh [BUILD_DIR]       run from the repository root; BUILD_DIR defaults to build
#
# Takes about 2 h on 2 cores (README demo ~2 min, measurement-level Monte Carlo table and dense ~1 min,
# image-level Monte Carlo ~18 min, real EuRoC data ~1 min, scene x motion matrix ~15 min, stress study ~60 min, the twin of the real recording ~19 min, the batch refinement ~16 min).
# Needs a Release build of the CLI (cmake --build BUILD_DIR -j2 --target tagvio), Debian's /usr/bin/python3 with
# numpy, matplotlib and PIL (tools/setup.sh), and for the real-data study ../shared/data/euroc_imu_april.
#
# Environment:
#   RESULTS_QUICK=1    smoke test of this script: few, short runs (~10 min); writes out/results-quick unless RESULTS_OUT
#   RESULTS_OUT=DIR    where the results go (default docs/results); everything in it is replaced
#   RESULTS_WORK=DIR   scratch folder with every study's full outputs and logs (default out/results-work)
#   EUROC=DIR          the EuRoC imu_april corner recording (default ../shared/data/euroc_imu_april)
#   SKIP_STRESS=1      leave the stress study out
#   SKIP_MATRIX=1      leave the scene x motion matrix out
#   SKIP_TWIN=1        leave the twin of the real recording out (tools/twin_study.sh)
#   SKIP_REFINE=1      leave the batch refinement against the filter out (tools/refine_study.sh)
# Exit code 0 when every study ran (a Monte Carlo target that is missed is a result, not a failure), else 1.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
if [ $# -ge 1 ]; then BUILD=$(cd "$1" && pwd); BUILD_SHOWN=$1; else BUILD=$ROOT/build; BUILD_SHOWN=build; fi
cd "$ROOT"
T=$BUILD/tools/cli/tagvio
if [ ! -x "$T" ]; then
  echo "results.sh: $T not found; build it first: cmake --build $BUILD_SHOWN -j2 --target tagvio" >&2
  exit 2
fi
QUICK=${RESULTS_QUICK:-0}
if [ "$QUICK" = 1 ]; then OUT=${RESULTS_OUT:-out/results-quick}; else OUT=${RESULTS_OUT:-docs/results}; fi
WORK=${RESULTS_WORK:-out/results-work}
EUROC=${EUROC:-../shared/data/euroc_imu_april}
if [ -d "$OUT" ] && [ -n "$(ls -A "$OUT")" ] && [ "$OUT" != docs/results ] && ! head -1 "$OUT/README.md" 2>/dev/null | grep -q 'tools/results.sh'; then
  echo "results.sh: $OUT is not empty and was not written by this script; not replacing it" >&2
  exit 2
fi

if [ "$QUICK" = 1 ]; then
  DEMO_S=20 MC_RUNS=4 MC_S=5 IMG_RUNS=2 IMG_S=4 IMG_CAL=40 STRESS_ARGS=(2 3 2 20) MATRIX_S=3
else
  DEMO_S=60 MC_RUNS=50 MC_S=30 IMG_RUNS=20 IMG_S=20 IMG_CAL=400 STRESS_ARGS=(4 12 2 200) MATRIX_S=20
fi
if [ -e "$WORK" ] && [ ! -f "$WORK/steps.tsv" ]; then
  echo "results.sh: $WORK exists and is not a work folder of this script; not deleting it (set RESULTS_WORK)" >&2
  exit 2
fi
rm -rf "$WORK"
mkdir -p "$WORK/stage"
STAGE=$WORK/stage
STEPS=$WORK/steps.tsv
: > "$STEPS"
T0=$SECONDS

# study NAME CMD...: runs CMD (stdout and stderr to WORK/NAME.log) and records its exit code, wall time and the
# command as a user types it (SHOWN overrides that).
study() {
  local name=$1 rc=0 t0=$SECONDS shown=${SHOWN:-}
  shift
  if [ -z "$shown" ]; then
    shown=tagvio
    for a in "${@:2}"; do shown+=" $(printf '%q' "$a")"; done
  fi
  echo "== $name ($(date +%T)): $shown"
  "$@" > "$WORK/$name.log" 2>&1 || rc=$?
  printf '%s\t%s\t%s\t%s\n' "$name" "$rc" "$((SECONDS - t0))" "$shown" >> "$STEPS"
}

# README demo
study demo_simulate "$T" simulate --scene scenes/table.xml --motion handheld --duration "$DEMO_S" --seed 1 \
  --out "$WORK/demo/D" --force
study demo_run "$T" run "$WORK/demo/D" --config config/vi_sensor.yaml --out "$WORK/demo/E" --force
study demo_eval "$T" eval --gt "$WORK/demo/D" --est "$WORK/demo/E" --out "$WORK/demo/F"

# Monte Carlo, measurement level
study mc_table "$T" montecarlo --scene table --motion handheld --runs "$MC_RUNS" --jobs 2 --duration "$MC_S" \
  --out "$WORK/mc_table"
study mc_dense "$T" montecarlo --scene dense --motion handheld --runs "$MC_RUNS" --jobs 2 --duration "$MC_S" \
  --config config/far_tags.yaml --out "$WORK/mc_dense"

# Monte Carlo, image level
study mc_image "$T" montecarlo --scene table --motion handheld --mode image --camera-profile ideal --runs "$IMG_RUNS" --jobs 2 \
  --duration "$IMG_S" --skip 2 --calibrate-frames "$IMG_CAL" --vary-offset 30 --bias-correction corner \
  --optics-blur 0.4 --supersample 2 --min-fraction 0.8 --max-mean-deviation 1 --anees-target-only \
  --out "$WORK/mc_image"

# real data
if [ -d "$EUROC" ]; then
  study euroc "$T" validate "$EUROC" --config config/euroc_aprilgrid.yaml --out "$WORK/euroc"
else
  printf 'euroc\tmissing\t0\t%s\n' "tagvio validate $EUROC --config config/euroc_aprilgrid.yaml" >> "$STEPS"
fi

# every scene with every motion, the recommended config
if [ "${SKIP_MATRIX:-0}" != 1 ]; then
  SHOWN="sh tools/scene_matrix.sh $BUILD_SHOWN $MATRIX_S" \
    study matrix env MATRIX_OUT="$WORK/matrix" MATRIX_TABLE="$WORK/matrix/matrix_table.md" \
    sh tools/scene_matrix.sh "$BUILD" "$MATRIX_S"
fi

# stress study
if [ "${SKIP_STRESS:-0}" != 1 ]; then
  SHOWN="STRESS_EXTRA=\"--vary-offset 30 --bias-correction corner\" sh tools/stress_study.sh $BUILD_SHOWN ${STRESS_ARGS[*]}" \
    study stress env STRESS_EXTRA="--vary-offset 30 --bias-correction corner" STRESS_OUT="$WORK/stress" \
    STRESS_TABLE="$WORK/stress/stress_table.md" STRESS_PLOT="$STAGE/stress.png" \
    sh tools/stress_study.sh "$BUILD" "${STRESS_ARGS[@]}"
fi

# the twin of the real recording
if [ "${SKIP_TWIN:-0}" != 1 ] && [ -d "$EUROC" ]; then
  SHOWN="sh tools/twin_study.sh $BUILD_SHOWN" \
    study twin env TWIN_REAL="$EUROC" TWIN_OUT="$WORK/twin" TWIN_TABLE="$STAGE/twin_table.md" TWIN_PLOT="$STAGE/twin.png" \
    TWIN_SIDE_BY_SIDE="$ROOT/docs/images/vi_sensor_real_vs_render.png" sh tools/twin_study.sh "$BUILD"
fi

# the batch refinement against the filter
if [ "${SKIP_REFINE:-0}" != 1 ] && [ -d "$EUROC" ]; then
  SHOWN="sh tools/refine_study.sh $BUILD_SHOWN" \
    study refine env REFINE_REAL="$EUROC" REFINE_OUT="$WORK/refine" REFINE_TABLE="$STAGE/refine_table.md" \
    REFINE_PLOT="$STAGE/refine.png" sh tools/refine_study.sh "$BUILD"
fi

# the kept files: summaries and a few plots
cp_if() { if [ -f "$1" ]; then cp "$1" "$STAGE/$2"; fi; }
cp_if "$WORK/demo/F/metrics.json" demo_metrics.json
cp_if "$WORK/demo/E/summary.json" demo_summary.json
cp_if "$WORK/demo/F/errors.png" demo_errors.png
cp_if "$WORK/demo/F/tags_over_time.png" demo_tags_over_time.png
for m in mc_table mc_dense mc_image; do
  cp_if "$WORK/$m/summary.json" "$m.json"
  cp_if "$WORK/$m/anees.png" "$m.png"
done
if grep -q '^euroc	0	' "$STEPS"; then cp_if "$WORK/euroc.log" euroc_validate.txt; fi

COMMIT=$(git rev-parse --short HEAD 2>/dev/null || echo unknown)
DIRTY=$(git status --porcelain --untracked-files=no -- . ':!docs/results' 2>/dev/null | head -1)
rc=0
/usr/bin/python3 - "$WORK" "$STAGE" "$COMMIT" "${DIRTY:+1}" "$((SECONDS - T0))" "$(nproc)" "$QUICK" <<'PY' || rc=$?
import glob, json, os, re, sys, time
from PIL import Image

work, stage, commit, dirty, total_s, ncores, quick = sys.argv[1:8]
nan = float("nan")
steps = {}
for line in open(os.path.join(work, "steps.tsv")):
    name, rc, secs, shown = line.rstrip("\n").split("\t", 3)
    steps[name] = dict(rc=rc, secs=int(secs), shown=shown)

# the plots as 32-colour palette PNGs (a third to a fifth of matplotlib's size)
for p in glob.glob(os.path.join(stage, "*.png")):
    Image.open(p).convert("RGB").quantize(colors=32, method=Image.Quantize.MEDIANCUT).save(p, optimize=True)

def load(name):
    p = os.path.join(stage, name)
    return json.load(open(p)) if os.path.exists(p) else {}

def f(x, fmt="%.3g", scale=1.0):
    return fmt % (scale * x) if isinstance(x, (int, float)) else "n/a"

def dur(secs):
    return "%d s" % secs if secs < 90 else "%.0f min" % (secs / 60.0)

L = []
def out(s=""):
    L.append(s)

def ok(names, good=("0",)):
    return all(n in steps and steps[n]["rc"] in good for n in names)

def failed(names, good=("0",)):
    for n in names:
        s = steps.get(n)
        if s is None or s["rc"] in good:
            continue
        if s["rc"] == "missing":
            out("Not run: the data folder is missing.")
            continue
        out("**Failed** (`%s` exit code %s); the last lines of its log:" % (n, s["rc"]))
        out()
        log = os.path.join(work, n + ".log")
        for l in (open(log, errors="replace").read().splitlines()[-6:] if os.path.exists(log) else []):
            out("    " + l)
        out()

def commands(names):
    for n in names:
        if n in steps:
            out("    " + steps[n]["shown"])
    out()

def section(title, names):
    secs = sum(steps[n]["secs"] for n in names if n in steps)
    out("## %s (%s)" % (title, dur(secs)))
    out()
    commands(names)

out("<!-- written by tools/results.sh from the outputs of the commands below; do not edit by hand -->")
out("# Results")
out()
out("The current figures of tagvio. `bash tools/results.sh [BUILD_DIR]` (from the repository root; about 55 min on 2 "
    "otherwise idle cores) reran every command below and wrote every file here, this one included.")
out("Commit %s%s, %s, %s cores; this run took %s.%s" % (
    commit, " with uncommitted changes" if dirty else "", time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), ncores,
    dur(int(total_s)), " **Quick mode (RESULTS_QUICK=1): few, short runs, not the real figures.**" if quick == "1" else ""))
out()
out("Monte Carlo columns: per time step the NEES (or NIS) averaged over the runs (ANEES), against its exact chi-square "
    "95 % band for that step's number of runs; *inside / above / below*: fractions of the steps; *mean/d*: time mean of "
    "the ANEES over its dimension d (1 is consistent, above 1 overconfident). Method: docs/montecarlo.md.")
out()

# ---- README demo
names = ["demo_simulate", "demo_run", "demo_eval"]
section("README demo: table scene, handheld motion, rendered images, AprilTag, EKF", names)
failed(names)
m, s = load("demo_metrics.json"), load("demo_summary.json")
if m and ok(names):
    tags, nees = m.get("tags", {}), m.get("mean_nees", {})
    out("| figure | value |")
    out("|---|---|")
    out("| states compared (filter start at t = %s s, reference tag %s) | %s |" % (
        f(s.get("start_time_s"), "%.2f"), m.get("reference_tag", "n/a"), m.get("states_compared", "n/a")))
    out("| position RMSE (max) | %s mm (%s mm) |" % (f(m.get("ate_position_rmse_m"), "%.2f", 1e3), f(m.get("position_max_m"), "%.2f", 1e3)))
    out("| orientation RMSE | %s deg |" % f(m.get("ate_rotation_rmse_deg"), "%.3f"))
    out("| velocity RMSE | %s cm/s |" % f(m.get("velocity_rmse_mps"), "%.2f", 1e2))
    out("| body-rate RMSE | %s rad/s |" % f(m.get("body_rate_rmse_radps"), "%.4f"))
    out("| tag-to-tag distance error RMSE (max), %d pairs | %s mm (%s mm) |" % (
        len(tags.get("pairs", [])), f(tags.get("distance_rmse_m"), "%.3f", 1e3), f(tags.get("distance_max_m"), "%.3f", 1e3)))
    out("| tag relative rotation error RMSE (max) | %s deg (%s deg) |" % (
        f(tags.get("rotation_rmse_deg"), "%.3f"), f(tags.get("rotation_max_deg"), "%.3f")))
    out("| mean NEES pose / position / orientation / velocity (d = 6 / 3 / 3 / 3) | %s / %s / %s / %s |" % tuple(
        f(nees.get(k), "%.2f") for k in ("pose", "position", "orientation", "velocity")))
    out("| mean NIS (d = 8), accepted updates, gated, re-initialisations | %s, %s, %s, %s |" % (
        f(s.get("mean_nis"), "%.2f"), s.get("updates_accepted", "n/a"), s.get("outliers_gated", "n/a"),
        s.get("reinitialisations", "n/a")))
    ts = s.get("time_s", {})
    out("| run time: detection / filter / total | %s / %s / %s s |" % tuple(
        f(ts.get(k), "%.2f") for k in ("detection", "filter", "total")))
    out()
    out("Plots: `demo_errors.png` (position, rotation and velocity errors with 3 sigma), `demo_tags_over_time.png` "
        "(tag-to-tag errors). Numbers: `demo_metrics.json` (`tagvio eval`), `demo_summary.json` (`tagvio run`).")
    out()

# ---- Monte Carlo
def mc(title, name, extra=None):
    section(title, [name])
    failed([name], good=("0", "1"))
    j = load(name + ".json")
    if not j or not ok([name], good=("0", "1")):
        return
    qs = j.get("quantities", [])
    band = {q.get("dim"): q.get("band_all_runs") for q in qs if q.get("name") in ("pose", "position")}
    tgt = j.get("target", {})
    out("%s runs (%s failed), steps from t >= %s s, mean position ATE %s mm; band with all runs d=3 [%s], d=6 [%s]. "
        "Target (inside >= %s of the steps, |mean/d - 1| <= %s%s): **%s**." % (
            j.get("runs", "n/a"), j.get("failed_runs", "n/a"), f(j.get("skip_s"), "%g"),
            f(j.get("mean_ate_pos_m"), "%.2f", 1e3),
            ", ".join(f(x, "%.2f") for x in (band.get(3) or [])), ", ".join(f(x, "%.2f") for x in (band.get(6) or [])),
            f(tgt.get("min_fraction_inside"), "%.0f %%", 100), f(tgt.get("max_time_mean_deviation"), "%.0f %%", 100),
            "; ANEES only, NIS reported" if j.get("anees_only") else "",
            "MET" if j.get("all_meet_target") else "NOT MET"))
    out("Plot: `%s.png` (ANEES over time with the bands); numbers: `%s.json` (the run's summary.json)." % (name, name))
    if extra:
        extra(j)
    out()
    out("| quantity | d | steps | inside | above | below | mean/d | verdict |")
    out("|---|---|---|---|---|---|---|---|")
    tags = [q for q in qs if str(q.get("name", "")).startswith("tag")]
    def row(q):
        v = q.get("verdict", "n/a")
        if q.get("judged") is False:
            v += " (not judged)"
        elif "meets_target" in q:
            v += ", meets" if q["meets_target"] else ", misses"
        out("| %s | %s | %s | %s | %s | %s | %s | %s |" % (
            {"nis": "NIS"}.get(q.get("name"), q.get("name")), q.get("dim"), q.get("steps", "n/a"),
            f(q.get("fraction_inside"), "%.1f %%", 100), f(q.get("fraction_above"), "%.1f %%", 100),
            f(q.get("fraction_below"), "%.1f %%", 100), f(q.get("time_mean_ratio"), "%.3f"), v))
    def rng(key, fmt, scale=1.0):
        v = [q2.get(key) for q2 in tags if isinstance(q2.get(key), (int, float))]
        return "%s - %s" % (f(min(v), fmt, scale), f(max(v), fmt, scale)) if v else "n/a"
    for q in qs:
        if q in tags and len(tags) > 3:
            continue
        if q.get("name") == "nis" and len(tags) > 3:  # many tags: one row with their ranges
            unjudged = [q2 for q2 in tags if q2.get("judged") is False]
            miss = [q2 for q2 in tags if q2.get("meets_target") is False and q2 not in unjudged]
            out("| %d tags | 6 | %s | %s | | | %s | %d meet%s%s |" % (
                len(tags), rng("steps", "%d"), rng("fraction_inside", "%.1f %%", 100), rng("time_mean_ratio", "%.3f"),
                len(tags) - len(miss) - len(unjudged),
                "; %d not judged (%s: present at too few steps)" % (len(unjudged), ", ".join(q2.get("name") for q2 in unjudged))
                if unjudged else "",
                "; misses: " + ", ".join(
                    "%s (steps %s, %s inside, mean/d %s)" % (q2.get("name"), q2.get("steps"),
                    f(q2.get("fraction_inside"), "%.1f %%", 100), f(q2.get("time_mean_ratio"), "%.3f")) for q2 in miss)
                if miss else ""))
        row(q)
    out()

mc("Monte Carlo, measurement level, table scene", "mc_table")
mc("Monte Carlo, measurement level, dense scene, config/far_tags.yaml", "mc_dense")
def image_extra(j):
    cn = j.get("corner_noise", {}) or {}
    out("Filter corner model (single-view sigma %s px): %s; calibration on %s rendered frames: corner rms u/v %s / %s px, lag-1 correlation "
        "%s / %s; detection rate %s." % (
            f(j.get("filter_sigma_px"), "%.4f"), j.get("sigma_px_source", "n/a"), cn.get("frames", "n/a"),
            *(f(x, "%.4f") for x in (cn.get("rms_px") or [nan, nan])), *(f(x, "%.2f") for x in (cn.get("lag1_corr") or [nan, nan])),
            f(j.get("detection_rate"), "%.1f %%", 100)))
mc("Monte Carlo, image level, table scene (rendered, AprilTag)", "mc_image", image_extra)

# ---- real data
section("Real data: EuRoC imu_april (VI-Sensor IMU, AprilGrid corners), map unknown at start", ["euroc"])
failed(["euroc"])
p = os.path.join(stage, "euroc_validate.txt")
if os.path.exists(p):
    txt = open(p, errors="replace").read()
    def g(pat, n=1):
        r = re.search(pat, txt)
        return r.groups()[:n] if r else ("n/a",) * n
    rows = [
        ("frames, estimates, tags", "%s, %s, %s" % g(r"(\d+) frames, (\d+) estimates, (\d+) tags", 3), "36 tags"),
        ("tag position RMS (max), one SE(3) alignment to the board", "%s mm (%s mm)" % g(r"tag position RMS\s+([\d.]+) mm\s+\(max ([\d.]+)", 2), "<= 2 mm"),
        ("tag rotation RMS (max)", "%s deg (%s deg)" % g(r"tag rotation RMS\s+([\d.]+) deg\s+\(max ([\d.]+)", 2), "<= 0.3 deg"),
        ("map scale / board", "%s" % g(r"map scale / board\s+([\d.]+)"), "diagnostic"),
        ("mean NIS of accepted updates (d = 8), accepted, gated", "%s, %s, %s" % g(r"NIS.*?mean ([\d.]+) over (\d+) accepted.*?(\d+) gated", 3), "[4, 16]"),
        ("camera vs board PnP, position RMS (rotation RMS)", "%s mm (%s deg)" % g(r"camera vs board PnP:\s+([\d.]+) mm RMS.*?rotation ([\d.]+) deg", 2), "<= 10 mm"),
        ("board-PnP corner noise per coordinate", "%s px" % g(r"board-PnP corner noise: sigma ([\d.]+) px"), "diagnostic"),
        ("final gyro bias", "[%s] rad/s" % g(r"gyro \[([^\]]+)\]"), "diagnostic"),
    ]
    if all("n/a" in r[1] for r in rows):  # the report's format changed: show it as printed
        for l in txt.splitlines():
            out("    " + l)
    else:
        out("| figure | value | target |")
        out("|---|---|---|")
        for r in rows:
            out("| %s | %s | %s |" % r)
    out()
    out("Report: `euroc_validate.txt` (the command's output; `MISSED` marks each target it misses).")
    out()

# ---- scene x motion matrix
if "matrix" in steps:
    section("Every scene with every motion, rendered images, the recommended configuration", ["matrix"])
    failed(["matrix"])
    t = os.path.join(work, "matrix", "matrix_table.md")
    if os.path.exists(t):
        for l in open(t).read().splitlines():
            out(l)
        out()
else:
    out("## Every scene with every motion")
    out()
    out("Not regenerated in this run (`SKIP_MATRIX=1`); `sh tools/scene_matrix.sh build` runs it (about 15 min on 2 "
        "cores).")
    out()

# ---- stress study
if "stress" in steps:
    section("Stress study: image level, table / handheld, exposure, occluders, read noise", ["stress"])
    failed(["stress"])
    t = os.path.join(work, "stress", "stress_table.md")
    if os.path.exists(t):
        for l in open(t).read().splitlines():
            if l.startswith("#") or l.startswith("Command") or (not l and L and not L[-1]):
                continue
            out(l)
        out()
        out("Plot: `stress.png`.")
        out()
else:
    out("## Stress study")
    out()
    out("Not regenerated in this run (`SKIP_STRESS=1`); `bash tools/results.sh` runs it (about 60 min on 2 cores).")
    out()

# ---- the twin of the real recording
out("## The twin of the real recording")
out()
if "twin" in steps:
    failed(["twin"])
    out("`twin_table.md` (the table, with the command), `twin.png` (board-PnP residual and tags per frame over time, "
        "real and twin), `docs/images/vi_sensor_real_vs_render.png` (the real image next to a twin render).")
else:
    out("Not regenerated in this run (`SKIP_TWIN=1` or no real recording); `sh tools/twin_study.sh build` runs it "
        "(about 19 min on 2 cores).")
out()

# ---- the batch refinement
out("## The batch refinement against the filter")
out()
if "refine" in steps:
    failed(["refine"])
    out("`refine_table.md`: `tagvio refine` against the filter it starts from, on the real recording (against the "
        "board) and in simulation (20 seeds per scene at measurement level, 3 at image level, against the truth); "
        "`refine.png`: the real recording, filter and refined.")
else:
    out("Not regenerated in this run (`SKIP_REFINE=1` or no real recording); `sh tools/refine_study.sh build` runs it "
        "(about 16 min on 2 cores).")
out()

while L and not L[-1]:
    L.pop()
open(os.path.join(stage, "README.md"), "w").write("\n".join(L) + "\n")
bad = [n for n, s in steps.items() if s["rc"] not in ("0",) and not (n.startswith("mc_") and s["rc"] == "1")]
sys.exit(1 if bad else 0)
PY
mkdir -p "$OUT"
find "$OUT" -mindepth 1 -delete
cp -a "$STAGE"/. "$OUT"/
echo "wrote $OUT ($(ls "$OUT" | wc -l) files, $(du -sh "$OUT" | cut -f1)) in $(((SECONDS - T0) / 60)) min; full outputs and logs in $WORK"
exit $rc
