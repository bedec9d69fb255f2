#!/bin/sh
# The twin of the real recording: the real VI-Sensor's AprilGrid recording (shared/data/euroc_imu_april) and a
# simulation of it, side by side, through the same estimator with the same configuration.
#  1. tagvio validate on the real recording (its estimated trajectory, map, NIS, board PnP): the real column;
#  2. tagvio calibrate on the real recording: the camera as this recording measures it (its lens model, intrinsics,
#     camera-IMU pose and time offset), and tagvio validate once more with it, the best estimate of the real motion
#     and board; tools/analysis/twin_trajectory.py: that trajectory in a gravity-aligned world, with the real IMU's
#     motion above 2 Hz, as TUM waypoints, and the board's pose; tools/make_scenes.py --aprilgrid-twin: the board
#     there, each tag where that run maps it (TWIN_BOARD=map: the real board is not flat) or on the nominal grid;
#  3. tagvio simulate renders along the motion with the calibrated camera and writes the
#     recording's own calibration (EuRoC cam0 with radtan, the ADIS16448 densities), so the twin's calibration is
#     wrong the way the real one is (--true-camera); with the real run's final biases, the `vi_sensor` camera
#     profile and, if asked, a Kalibr-typical calibration error on top (TWIN_CALIB_ERROR, default 0);
#  4. tagvio detect --board on the renders (corner CSVs with board positions, like the real ones), tagvio validate;
#  5. the table (TWIN_TABLE) and the plot (TWIN_PLOT): board-PnP residual per frame, tags per frame, the
#     estimator's figures.
#
# usage: tools/twin_study.sh [BUILD_DIR]   (from the repository root)
#   TWIN_OUT (default out/twin), TWIN_TABLE (default $TWIN_OUT/twin_table.md), TWIN_PLOT ($TWIN_OUT/twin.png),
#   TWIN_CONFIG (a YAML config for both runs; default: none, the recommended defaults), TWIN_CALIB_ERROR (0),
#   TWIN_BOARD (map: the tags where the real run maps them, i.e. the real board's shape; nominal: the flat grid),
#   TWIN_SEED (1), TWIN_SIM_ARGS (more `tagvio simulate` options, e.g. "--camera-profile ideal"),
#   TWIN_REUSE=1 (keep $OUT/real and $OUT/sim from an earlier run: detect, validate and the table only),
#   TWIN_SIDE_BY_SIDE (default $TWIN_OUT/vi_sensor_real_vs_render.png: the real image next to a twin render).
# Cost: about 19 min on 2 cores (the render of 1437 frames, 4 sub-frames each at twice the resolution, is 18 of them).
set -eu
BUILD=${1:-build}
TAGVIO="$BUILD/tools/cli/tagvio"
REAL=${TWIN_REAL:-../shared/data/euroc_imu_april}
TARGET=${TWIN_TARGET:-../shared/data/euroc_aprilgrid_image/target.yaml}
export TWIN_REAL_IMAGE=${TWIN_REAL_IMAGE:-../shared/data/euroc_aprilgrid_image/cam0_1403709395937837056.png}
OUT=${TWIN_OUT:-out/twin}
TABLE=${TWIN_TABLE:-$OUT/twin_table.md}
PLOT=${TWIN_PLOT:-$OUT/twin.png}
CALIB_ERROR=${TWIN_CALIB_ERROR:-0}
SEED=${TWIN_SEED:-1}
BOARD=${TWIN_BOARD:-map}
case $BOARD in map|nominal) ;; *) echo "twin_study.sh: TWIN_BOARD must be map or nominal" >&2; exit 2 ;; esac
PY=/usr/bin/python3
if [ ! -x "$TAGVIO" ]; then
  echo "twin_study.sh: $TAGVIO not found; build it first: cmake --build $BUILD -j2 --target tagvio" >&2
  exit 2
fi
for f in "$REAL/imu0.csv" "$TARGET"; do
  if [ ! -e "$f" ]; then echo "twin_study.sh: $f not found" >&2; exit 2; fi
done
CONFIG_ARGS=""
if [ -n "${TWIN_CONFIG:-}" ]; then CONFIG_ARGS="--config $TWIN_CONFIG"; fi
mkdir -p "$OUT" "$(dirname "$TABLE")" "$(dirname "$PLOT")"
start=$(date +%s)
REUSED=0
rm -rf "$OUT/twin_corners" "$OUT/twin" "$OUT/twin_eval"
if [ "${TWIN_REUSE:-0}" = 1 ] && [ -d "$OUT/sim/mav0" ] && [ -f "$OUT/real/states.csv" ] && [ -f "$OUT/real_calibrated.txt" ]; then
  echo "== reusing $OUT/real and $OUT/sim (TWIN_REUSE=1)"
  REUSED=1
else
rm -rf "$OUT/real" "$OUT/real_calibrated" "$OUT/traj" "$OUT/sim" "$OUT/calib"
echo "== real recording: tagvio validate ($(date +%T))"
# shellcheck disable=SC2086
"$TAGVIO" validate "$REAL" $CONFIG_ARGS --out "$OUT/real" > "$OUT/real.txt" 2> "$OUT/real.log" || true
echo "== real recording: tagvio calibrate, the camera the twin renders with ($(date +%T))"
"$TAGVIO" calibrate "$REAL" --board "$TARGET" --out "$OUT/calib" > "$OUT/calib.log"
tail -4 "$OUT/calib.log"
echo "== real recording with that camera: tagvio validate --calib, the twin's motion and board ($(date +%T))"
# shellcheck disable=SC2086
"$TAGVIO" validate "$REAL" $CONFIG_ARGS --calib "$OUT/calib/camchain-imucam.yaml" --no-refine --out "$OUT/real_calibrated" \
  > "$OUT/real_calibrated.txt" 2> "$OUT/real_calibrated.log" || true
echo "== twin trajectory and scene ($(date +%T))"
"$PY" tools/analysis/twin_trajectory.py "$OUT/real_calibrated" --recording "$REAL" --camera "$OUT/calib/cam0_sensor.yaml" \
  --out "$OUT/traj" > "$OUT/traj.log"
POSE=$("$PY" -c "import sys,yaml; d=yaml.safe_load(open(sys.argv[1])); print(d['make_scenes_args'])" "$OUT/traj/board_pose.yaml")
T0=$("$PY" -c "import sys,yaml; print(yaml.safe_load(open(sys.argv[1]))['t0_ns'])" "$OUT/traj/board_pose.yaml")
SHAPE=""
if [ "$BOARD" = map ]; then SHAPE="--tag-poses $OUT/traj/tags_board.yaml"; fi
# shellcheck disable=SC2086
"$PY" tools/make_scenes.py --aprilgrid-twin "$OUT/twin.xml" $POSE $SHAPE
BIAS=$("$PY" - "$OUT/real_calibrated/states.csv" <<'PY'
import sys
last = [l for l in open(sys.argv[1]) if not l.startswith("#")][-1].split(",")
print("--gyro-bias %s %s %s --accel-bias %s %s %s" % tuple(last[14:20]))
PY
)
echo "== twin: tagvio simulate ($(date +%T)): $BIAS"
# shellcheck disable=SC2086
"$TAGVIO" simulate --scene "$OUT/twin.xml" --tum "$OUT/traj/twin.tum" --duration 0 --distortion radtan --start-ns "$T0" \
  --true-camera "$OUT/calib/camchain-imucam.yaml" --camera-profile vi_sensor --calib-error "$CALIB_ERROR" --seed "$SEED" $BIAS ${TWIN_SIM_ARGS:-} \
  --out "$OUT/sim" --force --quiet
fi
echo "== twin: tagvio detect --board ($(date +%T))"
# shellcheck disable=SC2086
"$TAGVIO" detect "$OUT/sim" --board "$TARGET" $CONFIG_ARGS --out "$OUT/twin_corners" --force --quiet > "$OUT/detect.log"
echo "== twin: tagvio validate ($(date +%T))"
# shellcheck disable=SC2086
"$TAGVIO" validate "$OUT/twin_corners" $CONFIG_ARGS --out "$OUT/twin" > "$OUT/twin.txt" 2> "$OUT/twin.log" || true
echo "== twin: tagvio eval against its ground truth ($(date +%T))"
"$TAGVIO" eval --gt "$OUT/sim" --est "$OUT/twin" --out "$OUT/twin_eval" > "$OUT/twin_eval.log" 2>&1 || true
elapsed=$(( $(date +%s) - start ))

"$PY" - "$OUT" "$TABLE" "$PLOT" "$elapsed" "$CALIB_ERROR" "$SEED" "${TWIN_CONFIG:-}" "$REUSED" "$BOARD" <<'PY'
import csv, json, os, re, sys
import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

out, table, plot, elapsed, calib_error, seed, config, reused, board = sys.argv[1:10]

def report(name):
    t = open(os.path.join(out, name + ".txt")).read()
    g = lambda pat, k=1: float(re.search(pat, t).group(k)) if re.search(pat, t) else float("nan")
    s = json.load(open(os.path.join(out, name, "summary.json")))
    c = s.get("counters", s)
    nis_gated, nis_att = g(r"(\d+) gated of (\d+)"), g(r"(\d+) gated of (\d+)", 2)
    return dict(
        pnp_median=g(r"median ([\d.]+), p90"), pnp_p90=g(r"p90 ([\d.]+), max"), pnp_max=g(r"p90 [\d.]+, max ([\d.]+)"),
        sigma=g(r"sigma ([\d.]+) px per coordinate"), sigma0=g(r"sigma\^2 = ([\d.]+)\^2"),
        per_radps=g(r"\+ \(([\d.]+) \|w\|\)"),
        gated=100.0 * nis_gated / nis_att if nis_att else float("nan"),
        reinit=g(r"tag re-initialisations: (\d+)"),
        map_pos=g(r"tag position RMS\s+([\d.]+) mm"), map_rot=g(r"tag rotation RMS\s+([\d.]+) deg"),
        nis=g(r"NIS \(8 rows\):\s+mean ([\d.]+)"),
        traj_rms=g(r"camera vs board PnP:\s+([\d.]+) mm RMS"), traj_max=g(r"mm RMS \(max ([\d.]+) mm\)"),
        text=t)

def frames_csv(name):
    # frames.csv of the run: t_ns and detections per frame
    rows = list(csv.reader(open(os.path.join(out, name, "frames.csv"))))
    h = [x.lstrip("#") for x in rows[0]]
    it, idet = h.index("t_ns"), h.index("detections")
    return np.array([[float(r[it]), float(r[idet])] for r in rows[1:] if r])

def pnp_csv(name):
    a = np.loadtxt(os.path.join(out, name, "board_pnp.csv"), delimiter=",", comments="#", ndmin=2)
    return a[:, 0], a[:, 2]

R, C, T = report("real"), report("real_calibrated"), report("twin")
fr, ft = frames_csv("real"), frames_csv("twin")
R["tags"], T["tags"] = fr[:, 1].mean(), ft[:, 1].mean()
C["tags"] = frames_csv("real_calibrated")[:, 1].mean()
meta = open(os.path.join(out, "sim", "mav0", "sim_metadata.yaml")).read()

rows = [  # label, key, format, check: ("ratio", bound) within a factor, ("rel", bound) within a fraction
    ("board-PnP residual per frame, median [px]", "pnp_median", "%.3f", ("rel", 0.25)),
    ("board-PnP residual per frame, p90 [px]", "pnp_p90", "%.3f", ("rel", 0.25)),
    ("board-PnP residual per frame, max [px]", "pnp_max", "%.2f", None),
    ("corner noise vs body rate: sigma0 [px]", "sigma0", "%.3f", None),
    ("corner noise vs body rate: per rad/s [px]", "per_radps", "%.3f", None),
    ("tags per frame (real: yac, twin: tagvio's detector)", "tags", "%.1f", None),
    ("gated updates [%]", "gated", "%.2f", ("ratio", 1.5)),
    ("tag re-initialisations", "reinit", "%.0f", ("ratio", 1.5)),
    ("map position error RMS [mm]", "map_pos", "%.3f", ("ratio", 1.5)),
    ("map rotation error RMS [deg]", "map_rot", "%.3f", ("ratio", 1.5)),
    ("mean NIS (8 rows)", "nis", "%.2f", ("ratio", 1.5)),
    ("camera vs board PnP, RMS [mm]", "traj_rms", "%.2f", ("ratio", 1.5)),
    ("camera vs board PnP, max [mm]", "traj_max", "%.1f", ("ratio", 1.5)),
]
def verdict(r, t, chk):
    if chk is None or not (r == r and t == t):
        return ""
    kind, b = chk
    if kind == "rel":
        ok = abs(t - r) <= b * r
        return ("within %d %%" % round(100 * b)) if ok else ("OUTSIDE %d %%" % round(100 * b))
    if r == 0 and t == 0:
        return "equal"
    if min(r, t) == 0:
        return "one is 0, OUTSIDE %.1f" % b
    ratio = max(r, t) / max(min(r, t), 1e-12)
    return ("x%.2f, within %.1f" % (ratio, b)) if ratio <= b else ("x%.2f, OUTSIDE %.1f" % (ratio, b))

with open(table, "w") as f:
    f.write("# The twin of the real recording\n\n")
    took = ("%d min %02d s on 2 cores" % (int(elapsed) // 60, int(elapsed) % 60)) if reused != "1" else \
        "the table regenerated with TWIN_REUSE=1; the full run takes about 19 min on 2 cores"
    f.write("Command (from the repository root): `%s%ssh tools/twin_study.sh BUILD` (%s). "
            "Real: `shared/data/euroc_imu_april` (yac's AprilGrid corners of the real VI-Sensor). Twin: its estimated "
            "motion (with the real IMU above 2 Hz) rendered in an AprilGrid scene with the board where the estimate "
            "puts it (%s), rendered with the camera `tagvio calibrate` measures on the real recording and written "
            "with the recording's own calibration (EuRoC cam0 with radtan), the ADIS16448 densities and the real run's "
            "final biases, camera profile `vi_sensor`, a Kalibr-typical calibration error x %s on top (seed %s), "
            "corners by `tagvio detect --board`. Both "
            "through `tagvio validate` with %s.\n\n"
            % (("TWIN_CONFIG=%s " % config) if config else "", "" if board == "map" else "TWIN_BOARD=nominal ", took,
               "TWIN_BOARD=map: each tag where the real run maps it" if board == "map" else
               "TWIN_BOARD=nominal: the flat, nominal grid", calib_error,
               seed, ("`%s`" % config) if config else "the recommended defaults"))
    f.write("The twin is judged against the real column. The middle column is the real recording once more with the "
            "camera `tagvio calibrate` measures on it (`tagvio validate --calib`): what the recording's own "
            "calibration costs on real data.\n\n")
    f.write("| | real | real, calibrated camera | twin | twin vs real |\n|---|---|---|---|---|\n")
    for label, k, fmt, chk in rows:
        f.write("| %s | %s | %s | %s | %s |\n" % (label, fmt % R[k], fmt % C[k], fmt % T[k], verdict(R[k], T[k], chk)))
    ev = os.path.join(out, "twin_eval", "metrics.json")
    if os.path.exists(ev):
        e = json.load(open(ev))
        nees, tg = e.get("mean_nees", {}), e.get("tags", {})
        f.write("\nWhat only the twin can tell (its estimate against its ground truth, `tagvio eval`): position error "
                "RMS %.2f mm (max %.1f mm), rotation %.3f deg, velocity %.1f mm/s; mean NEES pose %.1f (6), position "
                "%.1f (3), orientation %.1f (3), velocity %.1f (3); tag map against the true tags: position %.2f mm, "
                "rotation %.3f deg RMS.\n" % (
                    1e3 * e["ate_position_rmse_m"], 1e3 * e["position_max_m"], e["ate_rotation_rmse_deg"],
                    1e3 * e["velocity_rmse_mps"], nees.get("pose", float("nan")), nees.get("position", float("nan")),
                    nees.get("orientation", float("nan")), nees.get("velocity", float("nan")),
                    1e3 * tg.get("distance_rmse_m", float("nan")), tg.get("rotation_rmse_deg", float("nan"))))
    cam = re.search(r"\ncamera:.*?\n((?:  .*\n)+)", meta)
    if cam:
        f.write("\nThe camera the twin renders with (`sim_metadata.yaml`, camera: from `tagvio calibrate`):\n\n```\n%s```\n"
                % cam.group(1))
    m = re.search(r"calibration_error:.*?\n((?:  .*\n)+)", meta)
    if m:
        f.write("\nThe calibration error on top of the written camera (`sim_metadata.yaml`):\n\n```\n%s```\n" % m.group(1))

# the plot: residual per frame and tags per frame over time, real and twin
tr, rr = pnp_csv("real")
tt, rt = pnp_csv("twin")
t0 = min(tr.min(), tt.min())
fig, ax = plt.subplots(3, 1, figsize=(10, 8.5))
ax[0].plot((tr - t0) * 1e-9, rr, ".", ms=2, label="real (yac corners)")
ax[0].plot((tt - t0) * 1e-9, rt, ".", ms=2, label="twin (tagvio detect on renders)")
ax[0].set_ylabel("board-PnP RMS per frame [px]")
ax[0].set_ylim(0, max(2.0, float(np.percentile(np.r_[rr, rt], 99.5))))
ax[0].legend(fontsize=8)
ax[1].plot((fr[:, 0] - t0) * 1e-9, fr[:, 1], "-", lw=0.8, label="real")
ax[1].plot((ft[:, 0] - t0) * 1e-9, ft[:, 1], "-", lw=0.8, label="twin")
ax[1].set_ylabel("tags detected per frame")
ax[1].set_xlabel("time [s]")
ax[1].legend(fontsize=8)
bins = np.linspace(0, 2.0, 41)
ax[2].hist(rr, bins, alpha=0.5, density=True, label="real: median %.3f, p90 %.3f px" % (R["pnp_median"], R["pnp_p90"]))
ax[2].hist(rt, bins, alpha=0.5, density=True, label="twin: median %.3f, p90 %.3f px" % (T["pnp_median"], T["pnp_p90"]))
ax[2].set_xlabel("board-PnP RMS per frame [px]")
ax[2].legend(fontsize=8)
for a in ax:
    a.grid(alpha=0.3)
fig.suptitle("the real recording and its twin", fontsize=10)
fig.tight_layout()
fig.savefig(plot, dpi=80)

# a render of the twin next to the real VI-Sensor image: the twin frame with the whole board nearest 1 m away
pn = np.loadtxt(os.path.join(out, "twin", "board_pnp.csv"), delimiter=",", comments="#", ndmin=2)
pn_t = np.loadtxt(os.path.join(out, "twin", "board_pnp.csv"), delimiter=",", comments="#", usecols=[0], dtype=np.int64,
                  ndmin=1)  # the stamps exactly (a float loses the last digits of an ns stamp)
sel = pn[:, 1] >= pn[:, 1].max() - 1e-9
full, full_t = pn[sel], pn_t[sel]
k = int(np.argmin(np.abs(np.linalg.norm(full[:, 3:6], axis=1) - 1.0)))
png = os.path.join(out, "sim", "mav0", "cam0", "data", "%d.png" % full_t[k])
real_png = os.environ.get("TWIN_REAL_IMAGE", "")
if os.path.exists(png) and os.path.exists(real_png):
    fig, ax = plt.subplots(1, 2, figsize=(15.04, 5.2))
    for a_, (img, title) in zip(ax, [(plt.imread(real_png), "real VI-Sensor cam0 (shared/data/euroc_aprilgrid_image)"),
                                      (plt.imread(png), "twin render, camera profile vi_sensor (t = %.2f s)" %
                                       ((full[k, 0] - t0) * 1e-9))]):
        a_.imshow(img, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        a_.set_title(title, fontsize=10)
        a_.axis("off")
    fig.tight_layout()
    side = os.environ.get("TWIN_SIDE_BY_SIDE", os.path.join(out, "vi_sensor_real_vs_render.png"))
    fig.savefig(side, dpi=100)
    print("wrote", side, "from", png)
print(open(table).read())
PY
echo "wrote $TABLE and $PLOT"
