#!/usr/bin/env bash
# The bad-input matrix: tagvio given each kind of wrong input a user can hand it, with the exit code, the message and
# what it left in --out. Prints a markdown table. Every row should be exit 2 (bad input) or 3 (runtime failure), with
# a message naming the file (and line, where there is one), and outputs either absent or marked incomplete.
#
#   bash tools/bad_inputs.sh [BUILD_DIR]      run from the repository root; BUILD_DIR defaults to build
#   (about 1 min; scratch in BAD_INPUTS_WORK, default out/bad-inputs; the full-disk row needs root for a tmpfs)
set -uo pipefail
BUILD=${1:-build}
T="$BUILD/tools/cli/tagvio"
[ -x "$T" ] || { echo "bad_inputs.sh: $T not found; build it first" >&2; exit 2; }
W=${BAD_INPUTS_WORK:-out/bad-inputs}
rm -rf "$W"
mkdir -p "$W"
SCENE=scenes/table.xml
SIM="sim:scene=$SCENE,motion=handheld,duration=2,seed=1,measurement=1"

# a small rendered EuRoC folder every dataset row starts from (a fresh copy per row)
"$T" simulate --scene "$SCENE" --motion handheld --duration 2 --seed 1 --out "$W/base" --quiet > "$W/base.log" 2>&1 ||
  { echo "bad_inputs.sh: simulate failed (see $W/base.log)" >&2; exit 3; }
fresh() { rm -rf "$W/$1"; cp -r "$W/base" "$W/$1"; echo "$W/$1"; }
IMU=mav0/imu0/data.csv

echo "| input | exit | message | outputs |"
echo "|---|---|---|---|"
# row NAME OUT_DIR_OR_- COMMAND...: runs it, prints one table row
row() {
  local name=$1 out=$2
  shift 2
  "$@" > "$W/row.log" 2>&1
  local rc=$?
  local msg
  msg=$(grep -m1 -E "error|failure|interrupted|unknown|refuse|cannot" "$W/row.log" | cut -c1-170 | sed 's/|/\\|/g')
  [ -n "$msg" ] || msg=$(head -1 "$W/row.log" | cut -c1-170 | sed 's/|/\\|/g')
  local outs="-"
  if [ "$out" != "-" ]; then
    if [ -f "$out/summary.json" ]; then
      outs="summary.json complete: $(/usr/bin/python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(str(d.get('complete')).lower())" "$out/summary.json" 2>/dev/null || echo 'INVALID JSON')"
    elif [ -d "$out" ] && [ -n "$(ls -A "$out" 2>/dev/null)" ]; then
      outs="files without summary.json"
    else
      outs="none written"
    fi
  fi
  echo "| $name | $rc | ${msg:-(no message)} | $outs |"
}

row "source folder does not exist" - "$T" run "$W/nothing"
printf 'filter:\n  update: [1\n' > "$W/malformed.yaml"
row "malformed YAML config" - "$T" run "$SIM" --config "$W/malformed.yaml"
printf 'detector:\n  family: tag99h9\n' > "$W/family.yaml"
row "unknown tag family" - "$T" run "$SIM" --config "$W/family.yaml"
printf 'filter:\n  update:\n    chi2_threshold: 30\n    chi2_threshold: 40\n' > "$W/dup.yaml"
row "duplicate YAML key" - "$T" run "$SIM" --config "$W/dup.yaml"
printf 'filter:\n  update:\n    chi2_threshold: 30\ndetecter:\n  threads: 2\n' > "$W/section.yaml"
row "unknown config section (detecter:)" - "$T" run "$SIM" --config "$W/section.yaml"
printf 'filter:\n  tags:\n    default_size: .inf\n' > "$W/inf.yaml"
row "tag size .inf" - "$T" run "$SIM" --config "$W/inf.yaml"
printf 'filter:\n  tags:\n    default_size: 0\n' > "$W/zero.yaml"
row "tag size 0" - "$T" run "$SIM" --config "$W/zero.yaml"

D=$(fresh ms)
/usr/bin/python3 - "$D/$IMU" <<'PY'
import sys
p = sys.argv[1]; lines = open(p).read().splitlines()
out = [lines[0]] + [str(int(l.split(",")[0]) // 1000000) + "," + l.split(",", 1)[1] for l in lines[1:]]
open(p, "w").write("\n".join(out) + "\n")
PY
row "IMU timestamps in ms" "$D/E" "$T" run "$D" --out "$D/E"
D=$(fresh gap)
/usr/bin/python3 - "$D/$IMU" <<'PY'
import sys
p = sys.argv[1]; lines = open(p).read().splitlines()
open(p, "w").write("\n".join(lines[:101] + lines[181:]) + "\n")  # 80 samples (0.4 s) removed
PY
row "a 0.4 s IMU gap" "$D/E" "$T" run "$D" --out "$D/E"
D=$(fresh short)
/usr/bin/python3 - "$D/$IMU" <<'PY'
import sys
p = sys.argv[1]; lines = open(p).read().splitlines()
open(p, "w").write("\n".join(lines[:60]) + "\n")  # 0.3 s of IMU, 2 s of images
PY
row "IMU ends 1.7 s before the images" "$D/E" "$T" run "$D" --out "$D/E"
D=$(fresh header)
head -1 "$D/$IMU" > "$D/imu.tmp" && mv "$D/imu.tmp" "$D/$IMU"
row "header-only IMU" "$D/E" "$T" run "$D" --out "$D/E"
D=$(fresh nan)
sed -i '50s/^\([0-9]*\),[^,]*,/\1,nan,/' "$D/$IMU"
row "NaN in an IMU sample" "$D/E" "$T" run "$D" --out "$D/E"
D=$(fresh order)
sed -i '40{h;d};41{G}' "$D/$IMU"
row "IMU timestamps out of order" "$D/E" "$T" run "$D" --out "$D/E"
D=$(fresh gravity)
sed -i "s/^gravity:.*/gravity: 1.0/" "$D/mav0/imu0/sensor.yaml"
row "gravity 1.0 in sensor.yaml" "$D/E" "$T" run "$D" --out "$D/E"
D=$(fresh rate)
sed -i 's/^rate_hz:.*/rate_hz: 1.0e8/' "$D/mav0/imu0/sensor.yaml"
row "IMU rate_hz 1e8" "$D/E" "$T" run "$D" --out "$D/E"
D=$(fresh shift)
sed -i "s/^timeshift_cam_imu:.*/timeshift_cam_imu: 1.0e10/" "$D/mav0/cam0/sensor.yaml"
row "timeshift_cam_imu 1e10" "$D/E" "$T" run "$D" --out "$D/E"
D=$(fresh cx)
sed -i 's/^intrinsics: \[\([^,]*\), \([^,]*\), [^,]*,/intrinsics: [\1, \2, 1.0e9,/' "$D/mav0/cam0/sensor.yaml"
row "principal point cx 1e9" "$D/E" "$T" run "$D" --out "$D/E"
D=$(fresh png)
f=$(ls "$D/mav0/cam0/data" | sort | sed -n 20p)
echo "not a png" > "$D/mav0/cam0/data/$f"
row "unreadable PNG at frame 20" "$D/E" "$T" run "$D" --out "$D/E"

row "unknown command (tagvio refine --help)" - "$T" refine --help
row "unknown option" - "$T" run "$SIM" --no-such-option
row "missing required argument" - "$T" run
row "sim: seed -1" - "$T" run "sim:scene=$SCENE,duration=1,seed=-1,measurement=1"
row "sim: duration 1e7" - "$T" run "sim:scene=$SCENE,duration=1e7,measurement=1"
echo x > "$W/afile"
row "run --out under a file" - "$T" run "$SIM" --out "$W/afile/E"
row "simulate --out under a file" - "$T" simulate --scene "$SCENE" --duration 1 --out "$W/afile/D"
"$T" run "$SIM" --out "$W/again" > /dev/null 2>&1
row "run --out over an earlier run, no --force" "$W/again" "$T" run "$SIM" --out "$W/again"

# SIGINT after 1 s of a long run
( "$T" run "sim:scene=$SCENE,motion=handheld,duration=3000,seed=1,measurement=1" --no-eval --out "$W/sigint" \
    > "$W/sigint.log" 2>&1 & pid=$!; sleep 1; kill -INT $pid; wait $pid; echo $? > "$W/sigint.rc" )
echo "| SIGINT after 1 s | $(cat "$W/sigint.rc") | $(grep -m1 interrupted "$W/sigint.log" | cut -c1-170) | summary.json complete: $(/usr/bin/python3 -c "import json,sys; print(str(json.load(open(sys.argv[1]))['complete']).lower())" "$W/sigint/summary.json" 2>/dev/null || echo none) |"

# a full disk: a 64 KiB tmpfs (root only)
if [ "$(id -u)" = 0 ] && mkdir -p "$W/full" && mount -t tmpfs -o size=64k tmpfs "$W/full" 2> /dev/null; then
  row "full disk (64 KiB tmpfs)" "$W/full/E" "$T" run "sim:scene=$SCENE,motion=handheld,duration=20,seed=1,measurement=1" --no-eval --out "$W/full/E"
  rm -rf "${W:?}/full/"*
  row "simulate, full disk" - "$T" simulate --scene "$SCENE" --duration 2 --out "$W/full/D"
  echo "| (simulate, full disk: what it left) | | $(ls "$W/full/D") | |"
  rm -rf "${W:?}/full/"*
  "$T" run "sim:scene=$SCENE,motion=handheld,duration=2,seed=1" --out "$W/est" --no-eval > /dev/null 2>&1
  row "eval, full disk (plots)" - "$T" eval --gt "$W/base" --est "$W/est" --out "$W/full/V"
  rm -rf "${W:?}/full/"*
  row "montecarlo, full disk" - "$T" montecarlo --runs 2 --duration 3 --out "$W/full/M"
  umount "$W/full"
else
  echo "| full disk (64 KiB tmpfs) | - | not run (needs root to mount a tmpfs) | - |"
fi
