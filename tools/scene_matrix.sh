#!/bin/sh
# Scene x motion matrix: every shipped scene (table, room, dense, aprilgrid) with every motion preset (handheld,
# fast, orbit), rendered images (optics blur 0.4 px; the fast motion also with 10 ms of motion blur), AprilTag and
# the EKF with the recommended configuration (config/vi_sensor.yaml, tag family and sizes from the scene), seed 1.
# Per cell: when the filter starts after the first detection of a tag at most 2 m away (ground truth), which tags
# seen for at least 1 s entered the map, position and rotation RMSE and worst position error against ground truth,
# mean pose NEES (d = 6), mean NIS (d = 8), re-initialisations and gated updates. Writes $MATRIX_OUT/<scene>_<motion>/{D,E,F} (dataset, run, eval) and the
# table $MATRIX_TABLE.
#
# usage: tools/scene_matrix.sh [BUILD_DIR] [DURATION_S]        defaults: build, 20 s; run from the repository root
#   MATRIX_OUT (default out/matrix), MATRIX_TABLE (default $MATRIX_OUT/matrix_table.md)
# Cost with the defaults: about 15 min on 2 cores (the blurred fast cells render 4 sub-frames per frame).
set -eu
BUILD=${1:-build}
DUR=${2:-20}
TAGVIO="$BUILD/tools/cli/tagvio"
OUT=${MATRIX_OUT:-out/matrix}
TABLE=${MATRIX_TABLE:-$OUT/matrix_table.md}
if [ ! -x "$TAGVIO" ]; then
  echo "scene_matrix.sh: $TAGVIO not found; build it first: cmake --build $BUILD -j2 --target tagvio" >&2
  exit 2
fi
mkdir -p "$OUT" "$(dirname "$TABLE")"

for scene in table room dense aprilgrid; do
  for motion in handheld fast orbit; do
    cell="$OUT/${scene}_$motion"
    blur=""
    if [ "$motion" = fast ]; then blur="--exposure 0.01 --blur-subframes 4"; fi
    echo "== $scene / $motion ($(date +%T))"
    rm -rf "$cell"
    mkdir -p "$cell"
    # shellcheck disable=SC2086
    if "$TAGVIO" simulate --scene "scenes/$scene.xml" --motion "$motion" --duration "$DUR" --seed 1 \
         --optics-blur 0.4 $blur --out "$cell/D" --force > "$cell/log.txt" 2>&1 &&
       "$TAGVIO" run "$cell/D" --config config/vi_sensor.yaml --out "$cell/E" --force >> "$cell/log.txt" 2>&1; then
      "$TAGVIO" eval --gt "$cell/D" --est "$cell/E" --out "$cell/F" --no-plot >> "$cell/log.txt" 2>&1 ||
        echo "   eval failed (see $cell/log.txt)"
    else
      echo "   failed (see $cell/log.txt)"
    fi
  done
done

/usr/bin/python3 - "$OUT" "$TABLE" "$DUR" <<'PY'
import json, os, re, sys

out, table, dur = sys.argv[1:4]
rows = []
misses = []
for scene in ("table", "room", "dense", "aprilgrid"):
    for motion in ("handheld", "fast", "orbit"):
        cell = os.path.join(out, "%s_%s" % (scene, motion))
        name = "%s / %s" % (scene, motion)
        try:
            s = json.load(open(os.path.join(cell, "E", "summary.json")))
        except (OSError, ValueError):
            rows.append("| %s | run failed | | | | | | | | | |" % name)
            misses.append(name + ": run failed")
            continue
        m = {}
        try:
            m = json.load(open(os.path.join(cell, "F", "metrics.json")))
        except (OSError, ValueError):
            pass
        # first detection and the ids seen in >= 1 s of frames
        # ground truth: camera position per frame (IMU clock) and tag positions, for the first view within 2 m
        mav = os.path.join(cell, "D", "mav0")
        cam_at, tag_at = {}, {}
        for line in open(os.path.join(mav, "cam0", "groundtruth.csv")):
            if not line.startswith("#"):
                g = line.split(",")
                cam_at[int(g[1])] = [float(x) for x in g[2:5]]
        for line in open(os.path.join(mav, "tags_groundtruth", "data.csv")):
            if not line.startswith("#"):
                g = line.split(",")
                tag_at[int(g[0])] = [float(x) for x in g[3:6]]
        dist = lambda a, b: sum((x - y) ** 2 for x, y in zip(a, b)) ** 0.5
        first, near, seen = None, None, {}
        t0 = None
        for line in open(os.path.join(cell, "E", "frames.csv")):
            if line.startswith("#"):
                continue
            f = line.rstrip("\n").split(",")
            t = int(f[0]) * 1e-9
            t0 = t if t0 is None else t0
            if int(f[1]) > 0 and first is None:
                first = t - t0
            ids = [int(i) for i in f[3].split()] if len(f) > 3 else []
            if near is None and int(f[0]) in cam_at and any(
                    i in tag_at and dist(cam_at[int(f[0])], tag_at[i]) <= 2.0 for i in ids):
                near = t - t0
            for i in ids:
                seen[i] = seen.get(i, 0) + 1
        rate = 20.0
        seen1 = sorted(i for i, n in seen.items() if n >= rate)
        mapped = [int(x) for x in re.findall(r"^  - id: (-?\d+)", open(os.path.join(cell, "E", "tags.yaml")).read(), re.M)] \
            if os.path.exists(os.path.join(cell, "E", "tags.yaml")) else []
        missing = [i for i in seen1 if i not in mapped]
        start = s.get("start_time_s")
        # the bound counts from the first detection of a tag at most 2 m away (none: no bound)
        started = start is not None and start >= 0
        delay = (start - near) if (started and near is not None) else None
        pos = m.get("ate_position_rmse_m")
        bound = 0.02 if (scene, motion) == ("room", "fast") else (0.005 if motion == "handheld" and scene != "room" else None)
        verdict = []
        if not started or (delay is not None and delay > 0.5):
            verdict.append("start")
        if missing:
            verdict.append("map")
        if bound is not None and (pos is None or pos > bound):
            verdict.append("RMSE")
        if s.get("failure"):
            verdict.append("failure")
        if verdict:
            misses.append("%s: %s" % (name, ", ".join(verdict)))
        fmt = lambda x, f, k=1.0: (f % (x * k)) if isinstance(x, (int, float)) else "n/a"
        rows.append("| %s | %s / %s | %s | %d of %d%s | %s | %s | %s | %s | %s | %s / %s | %s |" % (
            name, fmt(first, "%.2f s"), fmt(near, "%.2f s"), fmt(start if started else None, "%.2f s") +
            ("" if delay is None else " (%+.2f)" % delay), len(seen1) - len(missing), len(seen1),
            (" (missing %s)" % " ".join(map(str, missing))) if missing else "",
            fmt(pos, "%.1f mm", 1e3) + ("" if bound is None else " (<= %g)" % (bound * 1e3)),
            fmt(m.get("ate_rotation_rmse_deg"), "%.2f deg"), fmt(m.get("position_max_m"), "%.1f mm", 1e3),
            fmt((m.get("mean_nees") or {}).get("pose"), "%.2f"), fmt(s.get("mean_nis"), "%.2f"),
            s.get("reinitialisations", "n/a"), s.get("outliers_gated", "n/a"), "ok" if not verdict else "**" + ", ".join(verdict) + "**"))
with open(table, "w") as f:
    f.write("%s s per cell, seed 1, rendered images (optics blur 0.4 px; fast: 10 ms exposure, 4 sub-frames), "
            "config/vi_sensor.yaml with the scene's tag family and sizes. Times from the first frame: first detection, "
            "first detection of a tag at most 2 m away (ground truth), and the filter start (bound: 0.5 s after that "
            "near view; n/a: no tag seen within 2 m). Map: tags in the map of those detected in >= 1 s of frames. RMSE bounds: "
            "5 mm on table, dense and aprilgrid handheld, 2 cm on room fast.\n\n" % dur)
    f.write("| scene / motion | first detection / within 2 m | start | map | position RMSE | rotation RMSE | "
            "worst position | pose NEES | NIS | re-init / gated | verdict |\n|---|---|---|---|---|---|---|---|---|---|---|\n")
    f.write("\n".join(rows) + "\n\n")
    f.write(("Misses: " + "; ".join(misses) + ".\n") if misses else "Every cell meets its bounds.\n")
print(open(table).read())
PY
