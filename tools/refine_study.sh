#!/bin/sh
# The batch refinement (tagvio refine) against the filter it starts from: on the real VI-Sensor AprilGrid recording
# (shared/data/euroc_imu_april, map and trajectory against the board) and in measurement-level simulation (aprilgrid
# and dense scenes, handheld, 60 s, REFINE_SEEDS seeds: map error against the truth, and the tag NEES of the refined
# map's marginal covariances over the seeds). Writes the table REFINE_TABLE.
#
# usage: tools/refine_study.sh [BUILD_DIR]   (from the repository root)
#   REFINE_OUT (default out/refine), REFINE_TABLE (default $REFINE_OUT/refine_table.md), REFINE_PLOT (default
#   $REFINE_OUT/refine.png: the real recording, filter and refined, tools/plot_refine.py), REFINE_SEEDS (20),
#   REFINE_IMAGE_SEEDS (3: image level, rendered frames through the detector), REFINE_DURATION (60 s),
#   REFINE_REUSE=1 (keep the runs of an earlier study in REFINE_OUT: the table and the plot only).
# Cost: about 16 min on 2 cores.
set -eu
BUILD=${1:-build}
TAGVIO="$BUILD/tools/cli/tagvio"
REAL=${REFINE_REAL:-../shared/data/euroc_imu_april}
OUT=${REFINE_OUT:-out/refine}
TABLE=${REFINE_TABLE:-$OUT/refine_table.md}
PLOT=${REFINE_PLOT:-$OUT/refine.png}
SEEDS=${REFINE_SEEDS:-20}
IMAGE_SEEDS=${REFINE_IMAGE_SEEDS:-3}
DUR=${REFINE_DURATION:-60}
PY=/usr/bin/python3
if [ ! -x "$TAGVIO" ]; then
  echo "refine_study.sh: $TAGVIO not found; build it first: cmake --build $BUILD -j2 --target tagvio" >&2
  exit 2
fi
mkdir -p "$OUT"
start=$(date +%s)
REUSE=${REFINE_REUSE:-0}
if [ "$REUSE" != 1 ]; then
# real: the recommended defaults, and the recording's measured configuration
for cfg in defaults euroc_aprilgrid; do
  args=""
  [ "$cfg" = euroc_aprilgrid ] && args="--config config/euroc_aprilgrid.yaml"
  rm -rf "$OUT/real_$cfg"
  mkdir -p "$OUT/real_$cfg"
  # shellcheck disable=SC2086
  "$TAGVIO" validate "$REAL" $args --no-refine --out "$OUT/real_$cfg/run" > "$OUT/real_$cfg/run.txt" 2>&1
  # shellcheck disable=SC2086
  "$TAGVIO" refine "$REAL" $args --init "$OUT/real_$cfg/run" --out "$OUT/real_$cfg/refine" > "$OUT/real_$cfg/refine.txt" 2>&1
  echo "refine_study: real, $cfg: done"
done
$PY tools/plot_refine.py "$OUT/real_euroc_aprilgrid/run" "$OUT/real_euroc_aprilgrid/refine" "$PLOT"
# one simulated run and its refinement: pair NAME SEEDS SPEC_EXTRA [CONFIG], for scenes aprilgrid and dense
pair() {
  for scene in aprilgrid dense; do
    s=1
    while [ "$s" -le "$2" ]; do
      d="$OUT/${1}_${scene}_$s"
      src="sim:scene=scenes/$scene.xml,motion=handheld,duration=$DUR,seed=$s$3"
      cfg=""
      [ -n "${4:-}" ] && cfg="--config $4"
      rm -rf "$d"
      mkdir -p "$d"
      # shellcheck disable=SC2086
      "$TAGVIO" run "$src" $cfg --no-extrinsic-check --out "$d/run" > "$d/run.txt" 2>&1
      # shellcheck disable=SC2086
      "$TAGVIO" refine "$src" $cfg --init "$d/run" --out "$d/refine" > "$d/refine.txt" 2>&1
      s=$((s + 1))
    done
    echo "refine_study: $1, $scene, $2 seeds: done"
  done
}
# simulation, measurement level: white corners of 0.5 px, and both estimators told so (as `tagvio montecarlo` does)
WHITE="$OUT/white_0.5px.yaml"
printf 'filter:\n  update: {sigma_px: 0.5, chi2_threshold: 26.12}\n  corner_noise: {model: white, scale: 1}\n' > "$WHITE"
pair sim "$SEEDS" ",measurement=1,noise_px=0.5" "$WHITE"
# simulation, image level, the recommended defaults
pair img "$IMAGE_SEEDS" ""
else
  WHITE="$OUT/white_0.5px.yaml"
  $PY tools/plot_refine.py "$OUT/real_euroc_aprilgrid/run" "$OUT/real_euroc_aprilgrid/refine" "$PLOT"
fi
end=$(date +%s)
$PY - "$OUT" "$TABLE" "$SEEDS" "$DUR" $((end - start)) "$IMAGE_SEEDS" <<'PYEOF'
import json, sys, statistics
from scipy.stats import chi2
out, table, seeds, dur, elapsed = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4], int(sys.argv[5])
image_seeds = int(sys.argv[6])
L = ["# tagvio refine against the filter", "",
     "Command: `sh tools/refine_study.sh BUILD` (about 13 min on 2 cores; the plot: refine.png). Each run: the filter "
     "(`tagvio validate REAL --no-refine --out RUN` on the real recording, `tagvio run SOURCE --out RUN` in simulation), "
     "then `tagvio refine SOURCE --init RUN --out REFINED` with the same configuration.", "",
     "## The real recording (shared/data/euroc_imu_april), against the board", "",
     "| configuration | | tag position RMS [mm] | tag rotation RMS [deg] | camera vs board PnP RMS (max) [mm] | refine time [s] |",
     "|---|---|---|---|---|---|"]
for cfg, name in [("defaults", "recommended defaults"), ("euroc_aprilgrid", "config/euroc_aprilgrid.yaml")]:
    d = json.load(open(f"{out}/real_{cfg}/refine/summary.json"))
    b = d["board"]
    L.append(f"| {name} | filter | {b['filter_tag_pos_rms_m']*1e3:.3f} | {b['filter_tag_rot_rms_deg']:.3f} | "
             f"{b['filter_trajectory_pnp_rms_m']*1e3:.2f} | |")
    L.append(f"| | refined | {b['tag_pos_rms_m']*1e3:.3f} | {b['tag_rot_rms_deg']:.3f} | "
             f"{b['trajectory_pnp_rms_m']*1e3:.2f} ({b['trajectory_pnp_max_m']*1e3:.1f}) | {d['time_s']['total']:.1f} |")
    L.append(f"| | refine's solve | {d['keyframes']} keyframes, corner sigma {d['sigma_px']:.3f} px, IMU chi2 "
             f"{d['imu_chi2_per_factor']:.1f} per 15-row factor | | | |")
L += ["", "Targets: tag rotation <= 0.70 deg (the vision-only bundle adjustment of tools/analysis/euroc_ba_study), "
      "position <= 1.0 mm, camera vs board PnP <= 5 mm RMS, refine <= 60 s.", ""]
band = (chi2.ppf(0.025, 6 * seeds) / seeds, chi2.ppf(0.975, 6 * seeds) / seeds)
L += [f"## Simulation, measurement level (handheld, {dur} s, seeds 1-{seeds}), against the truth", "",
      "White corners of 0.5 px; the filter and the refinement both configured with it (white model, 0.5 px, the gate "
      "chi2_8(0.999)), as `tagvio montecarlo` does at measurement level.", "",
      f"Map error: RMS over the tags of the tag position / rotation error in the reference tag's frame, median over the seeds. "
      f"Tag NEES: per tag, the mean over the {seeds} seeds of its 6-dof NEES with the refined marginal covariance; "
      f"the 95 % band of such a mean is [{band[0]:.2f}, {band[1]:.2f}].", "",
      "| scene | filter position [mm] | refined position [mm] | ratio | filter rotation [deg] | refined rotation [deg] | ratio | "
      "tag NEES: mean (median) over tags | tags in the band | refine time [s] |",
      "|---|---|---|---|---|---|---|---|---|---|"]
for scene in ["aprilgrid", "dense"]:
    fp, rp, fr, rr, tt = [], [], [], [], []
    per_tag = {}
    for s in range(1, seeds + 1):
        d = json.load(open(f"{out}/sim_{scene}_{s}/refine/summary.json"))
        t = d["truth"]
        fp.append(t["filter_tag_pos_rms_m"] * 1e3); rp.append(t["tag_pos_rms_m"] * 1e3)
        fr.append(t["filter_tag_rot_rms_deg"]); rr.append(t["tag_rot_rms_deg"]); tt.append(d["time_s"]["total"])
        for k, v in t["tag_nees_per_tag"].items():
            per_tag.setdefault(k, []).append(v)
    means = [statistics.mean(v) for v in per_tag.values() if len(v) == seeds]
    inband = sum(band[0] <= m <= band[1] for m in means)
    med = statistics.median
    L.append(f"| {scene} | {med(fp):.3f} | {med(rp):.3f} | {med(rp)/med(fp):.2f} | {med(fr):.4f} | {med(rr):.4f} | "
             f"{med(rr)/med(fr):.2f} | {statistics.mean(means):.2f} ({med(means):.2f}) | {inband} of {len(means)} | {med(tt):.1f} |")
L += ["", "Target: refined map error <= 0.5 x the filter's; the tag NEES in the 95 % band.", "",
      f"## Simulation, image level (rendered, the `ideal` camera profile, AprilTag's corners; handheld, {dur} s), against the truth", "",
      "Per seed. Tag NEES: the mean over the tags of one run (6 dof); map errors as above.", "",
      "| scene | seed | filter position [mm] | refined position [mm] | ratio | filter rotation [deg] | refined rotation [deg] | "
      "ratio | filter tag NEES | refined tag NEES | trajectory filter / refined [mm] | refine time [s] |",
      "|---|---|---|---|---|---|---|---|---|---|---|---|"]
for scene in ["aprilgrid", "dense"]:
    for s in range(1, image_seeds + 1):
        d = json.load(open(f"{out}/img_{scene}_{s}/refine/summary.json"))
        t = d["truth"]
        L.append(f"| {scene} | {s} | {t['filter_tag_pos_rms_m']*1e3:.3f} | {t['tag_pos_rms_m']*1e3:.3f} | "
                 f"{t['tag_pos_rms_m']/t['filter_tag_pos_rms_m']:.2f} | {t['filter_tag_rot_rms_deg']:.4f} | "
                 f"{t['tag_rot_rms_deg']:.4f} | {t['tag_rot_rms_deg']/t['filter_tag_rot_rms_deg']:.2f} | "
                 f"{t['filter_tag_nees']:.1f} | {t['tag_nees']:.1f} | {t['filter_trajectory_pos_rms_m']*1e3:.2f} / "
                 f"{t['trajectory_pos_rms_m']*1e3:.2f} | {d['time_s']['total']:.1f} |")
open(table, "w").write("\n".join(L) + "\n")
print("\n".join(L))
PYEOF
