#!/usr/bin/env python3
"""Twin trajectory: the motion of a real AprilGrid recording, as TUM waypoints for `tagvio simulate --tum`.

What: reads the outputs of `tagvio run` on a real corner-CSV recording of the Kalibr AprilGrid (e.g.
../shared/data/euroc_imu_april) and writes, in --out (default RUN/twin):
  twin.tum          T_world_imu waypoints `t x y z qx qy qz qw` (t [s] from the first waypoint, which is the first
                    filter estimate; `# ...` header lines), at the IMU rate (default, --imu-aided) or one per filter
                    estimate (--imu-aided 0);
  tags_board.yaml   the run's map in the board frame (T_board_tag per board tag), for make_scenes.py --tag-poses;
  board_pose.yaml   T_world_board for `tools/make_scenes.py --aprilgrid-twin OUT.xml --board-pose x y z qw qx qy qz`,
                    T_world_ref, T_ref_board, the recording time of t = 0 and the span;
  twin_report.json  the twin's IMU against the real one, the reprojection check.

Inputs (RUN = the --out folder of `tagvio run` on the recording):
  RUN/states.csv     per-frame IMU pose T_ref_imu, velocity, biases and gravity in `ref` (columns by header name);
  RUN/frames.csv     detections and accepted updates per frame (stretches without updates);
  RUN/tags.yaml      the estimated map T_ref_tag;    RUN/summary.json  the reference tag and the source folder;
  RECORDING/imu0.csv the real IMU (`#ts,wx,wy,wz,ax,ay,az`: ns, rad/s, m/s^2); RECORDING/cam0/<ts>.csv the real
                     corners and RECORDING/cam0_sensor.yaml cam0 (for the reprojection check; --camera another
                     one). RECORDING defaults to the source named in summary.json (--recording overrides).

Conventions (docs/architecture.md): T_a_b maps b into a; Hamilton quaternions; files `w x y z`, TUM `x y z w`.
  - ref: the reference tag's frame; a tag frame: centre of its black square, x right, y up, z out of the face.
  - board frame (the corner CSVs' p_x p_y p_z): origin at tag 0's bottom-left corner, x right, y up, z out of the
    board; tag id = r * cols + c has T_board_tag = ((c + 1/2) s + c gap, (r + 1/2) s + r gap, 0), identity rotation,
    s = tag size, pitch s + gap (as eval/src/real_eval.cpp compares the map with the board). T_ref_board: the
    least-squares rigid fit (Kabsch) of the board's tag corners to the estimated map's corners.
  - world: z up, gravity (0, 0, -g), floor z = 0. T_world_ref turns the filter's last gravity estimate (states.csv
    g_x..g_z, in ref) to -z, the horizontal projection of the board's x axis to world x, and puts the board centre
    at (0, 0, --board-height); the board then faces about -y. T_world_imu = T_world_ref T_ref_imu.
Processing:
  1. Gaps: a stretch of >= --min-gap estimates without an accepted update (the filter only predicts there) ends in
     a correction jump at the first update. The jump (posterior vs the prior propagated with the real IMU from the
     last estimate, position, velocity and rotation) is spread over the stretch by a cubic blend that starts flat.
  2. IMU-aided detail (--imu-aided FC, default 2 Hz; 0: off): the 20 Hz estimates cannot carry the motion above
     ~6 Hz that the real IMU sees. On a grid at the IMU rate the twin adds to the spline through the estimates
     the high-passed (above FC, complementary to a squared Butterworth low-pass of order AIDED_ORDER = 4) integral
     of the real gyro's difference from the spline's body rate (rotation, on the right) and the double integral of
     the real specific force's difference (position, in the world), twice. Below FC the motion is the filter's,
     above it the real IMU's (bias-corrected with the filter's estimates, including its white noise: above FC the
     twin's measurements carry the real sensor noise and `tagvio simulate` adds its own). It moves the poses by a
     few mm. (Measured on euroc_imu_april: low-passing the 20 Hz estimates instead, zero-phase at any cut-off from
     1 to 8 Hz, made the twin's IMU further from the real IMU than no low-pass, gyro |dw| RMS 0.042 to 0.56 rad/s
     and accel |df| 0.44 to 1.22 m/s^2 against 0.033 and 0.41.)
  3. The twin's IMU is computed as `tagvio simulate` makes it (sim/src/trajectory_tum.cpp: interpolating natural
     quintic spline through every waypoint, on x y z and on the quaternion components, normalised; checked against
     simulate's body_rates.csv to 1e-5) at the real IMU's sample times and compared with the real IMU minus the
     filter's bias estimates: RMS of |w_twin - w_real| and of |w_twin| - |w_real| (gyro), likewise the specific
     force.
  4. Reprojection check: the real corners (board points) projected through the twin's camera (cam0_sensor.yaml,
     pinhole + radtan) at the real frame times, against the real pixels; and the number of tags wholly in the image
     in the twin against the number the real detector found.

Usage:
  tools/analysis/twin_trajectory.py RUN [--recording DIR] [--out DIR] [--imu-aided 2]
then
  python3 tools/make_scenes.py --aprilgrid-twin OUT/twin.xml --board-pose <the printed pose>
  build2/tools/cli/tagvio simulate --scene OUT/twin.xml --tum OUT/twin.tum --distortion radtan \\
      --start-ns <t0_ns> --out SIM      (--start-ns: simulated stamps on the recording's clock)
Needs numpy, scipy (interpolate, spatial.transform) and PyYAML.
"""
import argparse
import glob
import json
import os
import sys

import numpy as np

try:
    import yaml
    from scipy.interpolate import make_interp_spline
    from scipy.spatial.transform import Rotation
except ImportError as e:  # pragma: no cover
    sys.exit("twin_trajectory.py needs scipy and PyYAML (%s)" % e)

G_DEFAULT = 9.81007  # tagvio simulate --gravity default [m/s^2]
AIDED_ORDER = 4  # Butterworth order of the --imu-aided complement (highpass_integral)


# ---------------------------------------------------------------------------------------------------- readers
def fail(msg):
    sys.exit("twin_trajectory.py: error: " + msg)


def need(path, what):
    if not os.path.isfile(path):
        fail("%s not found: %s" % (what, path))
    return path


def read_states(path):
    with open(path) as f:
        names = f.readline().lstrip("#").strip().split(",")
    col = {n: i for i, n in enumerate(names)}
    for n in ("t_ns", "p_x", "q_w", "v_x", "bg_x", "ba_x", "g_x"):
        if n not in col:
            fail("%s has no column %s (columns: %s)" % (path, n, ",".join(names)))
    a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, usecols=range(len(names)))
    t_ns = np.loadtxt(path, delimiter=",", skiprows=1, usecols=[col["t_ns"]], dtype=np.int64, ndmin=1)

    def block(first, n=3):
        return a[:, col[first]:col[first] + n]
    return dict(t_ns=t_ns, p=block("p_x"), q_wxyz=block("q_w", 4), v=block("v_x"), bg=block("bg_x"),
                ba=block("ba_x"), g=block("g_x"))


def read_frames(path):
    """frames.csv -> t_ns, detections, accepted updates."""
    rows = []
    with open(path) as f:
        f.readline()
        for line in f:
            tok = line.strip().split(",")
            if len(tok) >= 3:
                rows.append((int(tok[0]), int(tok[1]), int(tok[2])))
    if not rows:
        fail("%s has no rows" % path)
    a = np.array(rows, dtype=np.int64)
    return a[:, 0], a[:, 1], a[:, 2]


def read_tag_map(path):
    with open(path) as f:
        y = yaml.safe_load(f)
    tags = {}
    for t in y.get("tags", []) or []:
        tags[int(t["id"])] = (float(t["size"]), np.array(t["p"], float), np.array(t["q_wxyz"], float))
    return tags, y.get("reference_tag")


def read_imu(path):
    t_ns = np.loadtxt(path, delimiter=",", comments="#", usecols=[0], dtype=np.int64)
    a = np.loadtxt(path, delimiter=",", comments="#", usecols=range(1, 7))
    return t_ns, a[:, 0:3], a[:, 3:6]


def read_corner_frames(folder):
    """cam0/<ts>.csv -> list of (t_ns, array of kp_x kp_y p_x p_y p_z tag_id) of the frames with corners."""
    out = []
    for f in sorted(glob.glob(os.path.join(folder, "*.csv"))):
        with open(f) as fh:
            lines = fh.readlines()[1:]
        if not lines:
            continue
        a = np.array([[float(x) for x in ln.split(",")] for ln in lines if ln.strip()])
        out.append((int(os.path.basename(f)[:-4]), a[:, [5, 6, 7, 8, 9, 10]]))
    return out


# ---------------------------------------------------------------------------------------------------- geometry
def rot_wxyz(q):
    q = np.atleast_2d(q)
    return Rotation.from_quat(np.column_stack([q[:, 1], q[:, 2], q[:, 3], q[:, 0]]))


def wxyz(rot):
    q = np.atleast_2d(rot.as_quat())
    return np.column_stack([q[:, 3], q[:, 0], q[:, 1], q[:, 2]])


def continuous_signs(q):
    q = q.copy()
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q


def board_tag_centres(rows, cols, size, pitch):
    return {r * cols + c: np.array([c * pitch + size / 2, r * pitch + size / 2, 0.0])
            for r in range(rows) for c in range(cols)}


CORNERS = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)  # AprilTag p[0..3], times s/2


def kabsch(a, b):
    """R, t minimising sum |R b_i + t - a_i|^2."""
    ca, cb = a.mean(0), b.mean(0)
    U, _, Vt = np.linalg.svd((b - cb).T @ (a - ca))
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, ca - R @ cb


def project_radtan(X, fx, fy, cx, cy, k1, k2, p1, p2):
    x, y = X[:, 0] / X[:, 2], X[:, 1] / X[:, 2]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([fx * xd + cx, fy * yd + cy])


def project_equidistant(X, fx, fy, cx, cy, k1, k2, k3, k4):
    x, y = X[:, 0] / X[:, 2], X[:, 1] / X[:, 2]
    r = np.maximum(np.hypot(x, y), 1e-12)
    th = np.arctan(r)
    t2 = th * th
    s = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) / r
    return np.column_stack([fx * s * x + cx, fy * s * y + cy])


def project(X, model, K):
    return project_equidistant(X, *K) if model == "equidistant" else project_radtan(X, *K)


# ---------------------------------------------------------------------------------------------------- gaps
def spread_gap_jumps(t, p, rot, v, bg, ba, g, imu_t, imu_w, imu_a, upd, min_gap):
    """Spread the correction at the end of each stretch of >= min_gap states without an update over the stretch.

    The prior at the first update k after the stretch is propagated with the real IMU from state k-1 (as the
    filter does: zero-order hold, bias-corrected); the jump dp = p_k - p_prior, dv = v_k - v_prior,
    dth = Log(R_prior^T R_k) is distributed as c(tau) = dp (3 tau^2 - 2 tau^3) + dv T (tau^3 - tau^2) over the
    stretch (tau = 0 at the last update before it: c(0) = c'(0) = 0, c(1) = dp, c'(1) = dv) and the rotation
    by Exp(tau^2 (3 - 2 tau) dth) on the right."""
    p, out = p.copy(), []
    rots = rot.as_matrix().copy()
    n, k = len(t), 0
    while k < n:
        if upd[k] > 0:
            k += 1
            continue
        a = k
        while k < n and upd[k] == 0:
            k += 1
        if k >= n or a == 0 or k - a < min_gap:
            continue
        R, pp, vv = rots[k - 1].copy(), p[k - 1].copy(), v[k - 1].copy()
        times = np.concatenate([[t[k - 1]], imu_t[(imu_t > t[k - 1]) & (imu_t < t[k])], [t[k]]])
        for i in range(len(times) - 1):
            dt = times[i + 1] - times[i]
            j = max(np.searchsorted(imu_t, times[i], side="right") - 1, 0)
            acc = R @ (imu_a[j] - ba[k - 1]) + g[k - 1]
            pp = pp + vv * dt + 0.5 * acc * dt * dt
            vv = vv + acc * dt
            R = R @ Rotation.from_rotvec((imu_w[j] - bg[k - 1]) * dt).as_matrix()
        dp, dv = p[k] - pp, v[k] - vv
        dth = Rotation.from_matrix(R.T @ rots[k]).as_rotvec()
        T = t[k] - t[a - 1]
        for j in range(a, k):
            tau = (t[j] - t[a - 1]) / T
            p[j] = p[j] + dp * (3 * tau ** 2 - 2 * tau ** 3) + dv * T * (tau ** 3 - tau ** 2)
            rots[j] = rots[j] @ Rotation.from_rotvec(dth * tau ** 2 * (3 - 2 * tau)).as_matrix()
        out.append(dict(start_s=float(t[a - 1] - t[0]), end_s=float(t[k] - t[0]), states=int(k - a),
                        jump_mm=float(np.linalg.norm(dp) * 1e3), jump_deg=float(np.degrees(np.linalg.norm(dth))),
                        dv_mps=float(np.linalg.norm(dv))))
    return p, Rotation.from_matrix(rots), out


# ---------------------------------------------------------------------------------------------------- IMU-aided detail
def highpass_integral(x, dt, k, fc, order=AIDED_ORDER):
    """k-fold time integral of x (rows = samples) above fc: FFT with reflected padding, weight u/(1+u),
    u = (f/fc)^(2 order) (1 - the squared Butterworth low-pass), divided by (j 2 pi f)^k."""
    n = len(x)
    pad = min(n - 1, max(64, n // 4))
    xp = np.pad(x, ((pad, pad), (0, 0)), mode="reflect")
    F = np.fft.rfft(xp, axis=0)
    fq = np.fft.rfftfreq(len(xp), dt)
    H = np.zeros(len(fq), complex)
    u = (fq[1:] / fc) ** (2 * order)
    H[1:] = u / (1 + u) / (2j * np.pi * fq[1:]) ** k
    return np.fft.irfft(F * H[:, None], n=len(xp), axis=0)[pad:pad + n]


# ---------------------------------------------------------------------------------------------------- the twin's IMU
def spline(tw, pw, qw_wxyz):
    y = np.column_stack([pw, continuous_signs(qw_wxyz)])
    z = np.zeros(y.shape[1])
    return make_interp_spline(tw, y, k=5, bc_type=([(3, z), (4, z)], [(3, z), (4, z)]))  # natural quintic


def spline_imu(tw, pw, qw_wxyz, te, g):
    """Body rate, specific force, position and rotation at te of tagvio simulate's spline through the waypoints."""
    sp = spline(tw, pw, qw_wxyz)
    y0, y1, y2 = sp(te), sp(te, 1), sp(te, 2)
    q, qd = y0[:, 3:7], y1[:, 3:7]
    n2 = (q ** 2).sum(1)
    w, v, wd, vd = q[:, 0], q[:, 1:4], qd[:, 0], qd[:, 1:4]
    omega = 2 * (w[:, None] * vd - wd[:, None] * v - np.cross(v, vd)) / n2[:, None]  # 2 vec(q* qdot) / |q|^2
    R = rot_wxyz(q / np.sqrt(n2)[:, None])
    f = R.inv().apply(y2[:, 0:3] + np.array([0, 0, g]))
    return omega, f, y0[:, 0:3], R


def imu_aided(tw, pw, qw, tg, w_real, f_real, valid, g, fc, iterations=2):
    """Waypoints on the grid tg: the spline through (tw, pw, qw) plus the real IMU's content above fc."""
    _, _, P, R = spline_imu(tw, pw, qw, tg, g)
    dt = float(np.median(np.diff(tg)))
    for _ in range(iterations):
        om, f, _, _ = spline_imu(tg, P, wxyz(R), tg, g)
        rw = np.where(valid[:, None], w_real - om, 0.0)
        ra = np.where(valid[:, None], R.apply(f_real - f), 0.0)
        R = R * Rotation.from_rotvec(highpass_integral(rw, dt, 1, fc))
        P = P + highpass_integral(ra, dt, 2, fc)
    return P, continuous_signs(wxyz(R))


def rms(x):
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def compare(om_t, f_t, om_r, f_r):
    return dict(gyro_vec_rms=rms(np.linalg.norm(om_t - om_r, axis=1)),
                gyro_axis_rms=[rms(om_t[:, i] - om_r[:, i]) for i in range(3)],
                gyro_mag_rms=rms(np.linalg.norm(om_t, axis=1) - np.linalg.norm(om_r, axis=1)),
                accel_vec_rms=rms(np.linalg.norm(f_t - f_r, axis=1)),
                accel_axis_rms=[rms(f_t[:, i] - f_r[:, i]) for i in range(3)],
                accel_mag_rms=rms(np.linalg.norm(f_t, axis=1) - np.linalg.norm(f_r, axis=1)))


def fmt_cmp(c):
    return ("gyro |dw| %.4f (x %.4f y %.4f z %.4f), ||w|-|w_r|| %.4f rad/s; accel |df| %.3f (x %.3f y %.3f z %.3f), "
            "||f|-|f_r|| %.3f m/s^2" % (c["gyro_vec_rms"], *c["gyro_axis_rms"], c["gyro_mag_rms"],
                                        c["accel_vec_rms"], *c["accel_axis_rms"], c["accel_mag_rms"]))


def reprojection_check(frames, t0_ns, tw, pw, qw, R_wb, p_wb, cam, centres, size, g):
    """Real corners through the twin's camera; visible tags in the twin vs real detections per frame."""
    T_ic, model, K, (W, H) = cam
    ft = np.array([(ts - t0_ns) * 1e-9 for ts, _ in frames])
    keep = (ft >= tw[0]) & (ft <= tw[-1])
    idx = np.where(keep)[0]
    _, _, P, R = spline_imu(tw, pw, qw, ft[idx], g)
    Rm = R.as_matrix()
    all_tags = np.array([centres[i] + c * size / 2 for i in sorted(centres) for c in CORNERS])
    err, per_med, n_real, n_vis = [], [], [], []
    for m, i in enumerate(idx):
        a = frames[i][1]

        def to_cam(Xb):
            Xi = (Xb @ R_wb.T + p_wb - P[m]) @ Rm[m]
            return (Xi - T_ic[:3, 3]) @ T_ic[:3, :3]
        uv = project(to_cam(a[:, 2:5]), model, K)
        e = np.hypot(uv[:, 0] - a[:, 0], uv[:, 1] - a[:, 1])
        err.append(e)
        per_med.append(np.median(e))
        n_real.append(len(np.unique(a[:, 5])))
        Xc = to_cam(all_tags)
        uv = project(Xc, model, K)
        inside = (Xc[:, 2] > 0.05) & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
        n_vis.append(int(inside.reshape(-1, 4).all(1).sum()))
    e = np.concatenate(err)
    n_real, n_vis = np.array(n_real), np.array(n_vis)
    return dict(frames=int(len(idx)), corners=int(len(e)), median_px=float(np.median(e)), rms_px=rms(e),
                p95_px=float(np.percentile(e, 95)), max_px=float(e.max()),
                frame_median_px_p95=float(np.percentile(per_med, 95)),
                real_tags_mean=float(n_real.mean()), twin_visible_tags_mean=float(n_vis.mean()),
                frames_real_more_than_visible=int((n_real > n_vis).sum()),
                twin_visible_min=int(n_vis.min()))


# ---------------------------------------------------------------------------------------------------- main
def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 epilog="Conventions, inputs and outputs: see the header of this file.")
    ap.add_argument("run", help="output folder of `tagvio run` on the real recording")
    ap.add_argument("--recording", help="recording folder with imu0.csv (default: the source in RUN/summary.json)")
    ap.add_argument("--out", help="output folder (default: RUN/twin)")
    ap.add_argument("--camera", help="cam0 sensor.yaml of the run (EuRoC format, radtan or equidistant) for the "
                    "reprojection check (default: RECORDING/cam0_sensor.yaml)")
    ap.add_argument("--imu-aided", type=float, default=2.0, metavar="HZ",
                    help="add the real IMU's motion above HZ, waypoints at the IMU rate (0: the filter's estimates "
                    "alone, one waypoint each) [2]")
    ap.add_argument("--board-height", type=float, default=1.2, help="board centre above the floor [m] [1.2]")
    ap.add_argument("--min-gap", type=int, default=3, help="estimates without an update that make a gap [3]")
    ap.add_argument("--rows", type=int, default=6, help="board rows [6]")
    ap.add_argument("--cols", type=int, default=6, help="board columns [6]")
    ap.add_argument("--tag-size", type=float, default=0.088, help="tag size [m] [0.088]")
    ap.add_argument("--tag-spacing", type=float, default=0.3, help="Kalibr spacing ratio [0.3]")
    ap.add_argument("--gravity", type=float, default=G_DEFAULT, help="gravity of the simulation [m/s^2] [9.81007]")
    a = ap.parse_args()

    if not os.path.isdir(a.run):
        ap.error("run folder not found: %s" % a.run)
    if a.imu_aided < 0 or a.min_gap < 1 or a.board_height <= 0:
        ap.error("need --imu-aided >= 0, --min-gap >= 1, --board-height > 0")
    summary = json.load(open(need(os.path.join(a.run, "summary.json"), "summary.json of the run")))
    rec = a.recording
    if rec is None:
        src = summary.get("source", "")
        if src.startswith("corner CSV folder "):
            rec = src[len("corner CSV folder "):].split(" (")[0]
        else:
            ap.error("cannot tell the recording from summary.json's source '%s': pass --recording" % src)
    if not os.path.isdir(rec):
        ap.error("recording folder not found: %s" % rec)
    st = read_states(need(os.path.join(a.run, "states.csv"), "states.csv of the run"))
    fr_t, fr_det, fr_upd = read_frames(need(os.path.join(a.run, "frames.csv"), "frames.csv of the run"))
    tags, ref_tag = read_tag_map(need(os.path.join(a.run, "tags.yaml"), "tags.yaml of the run"))
    imu_tns, imu_w, imu_a = read_imu(need(os.path.join(rec, "imu0.csv"), "imu0.csv of the recording"))
    out = a.out or os.path.join(a.run, "twin")
    os.makedirs(out, exist_ok=True)
    if len(st["t_ns"]) < 10:
        fail("states.csv has %d rows: too few for a twin" % len(st["t_ns"]))

    t0_ns = int(st["t_ns"][0])
    t = (st["t_ns"] - t0_ns) * 1e-9
    imu_t = (imu_tns - t0_ns) * 1e-9
    dts = np.diff(t)
    if dts.min() <= 0:
        fail("states.csv times are not increasing")
    fs = 1.0 / np.median(dts)
    imu_dt = float(np.median(np.diff(imu_t)))
    if a.imu_aided >= 0.5 / imu_dt:
        ap.error("--imu-aided must be below the IMU's Nyquist frequency")
    upd_by_t = dict(zip(fr_t.tolist(), fr_upd.tolist()))
    upd = np.array([upd_by_t.get(int(x), 0) for x in st["t_ns"]])

    print("recording %s: IMU %.3f s (%d samples), %d frames (first %+.3f s after the first IMU sample); the filter "
          "has %d estimates" % (rec, (imu_tns[-1] - imu_tns[0]) * 1e-9, len(imu_tns), len(fr_t),
                                (fr_t[0] - imu_tns[0]) * 1e-9, len(t)))
    print("twin span %.3f s: t = 0 is recording time %d ns, %.3f s after the first IMU sample and %.3f s after the "
          "first frame; the IMU ends %.3f s %s the last estimate" % (
              t[-1], t0_ns, (t0_ns - imu_tns[0]) * 1e-9, (t0_ns - fr_t[0]) * 1e-9,
              abs(imu_tns[-1] - st["t_ns"][-1]) * 1e-9, "after" if imu_tns[-1] >= st["t_ns"][-1] else "before"))
    nodet = fr_det == 0
    if nodet.any():
        runs = "".join("1" if z else "0" for z in nodet).split("0")
        print("frames without detections: %d, %.3f..%.3f s on the twin clock (longest run %d frames)" % (
            nodet.sum(), (fr_t[nodet][0] - t0_ns) * 1e-9, (fr_t[nodet][-1] - t0_ns) * 1e-9, max(map(len, runs))))

    # ---- the board in ref: Kabsch over every corner of every board tag in the map
    size, pitch = a.tag_size, a.tag_size * (1 + a.tag_spacing)
    centres = board_tag_centres(a.rows, a.cols, size, pitch)
    A, B = [], []
    for tid, (s_est, p_rt, q_rt) in sorted(tags.items()):
        if tid in centres:
            R_rt = rot_wxyz(q_rt).as_matrix()[0]
            for c in CORNERS:
                A.append(p_rt + R_rt @ (c * s_est / 2))
                B.append(centres[tid] + c * size / 2)
    if len(A) < 12:
        fail("tags.yaml has fewer than 3 tags of the %dx%d board" % (a.rows, a.cols))
    A, B = np.array(A), np.array(B)
    R_rb, p_rb = kabsch(A, B)
    fit = np.linalg.norm(A - (B @ R_rb.T + p_rb), axis=1)
    print("T_ref_board: rigid fit of %d map corners to the board, RMS %.2f mm (max %.2f mm); reference tag %s" % (
        len(A), rms(fit) * 1e3, fit.max() * 1e3, summary.get("reference_tag", ref_tag)))
    if ref_tag is not None and int(ref_tag) in centres:
        # with the reference tag alone: T_ref_board = T_board_tag^-1 = (identity, -centre)
        print("  differs from the reference tag's own placement by %.2f mm, %.3f deg" % (
            np.linalg.norm(p_rb + centres[int(ref_tag)]) * 1e3, np.degrees(Rotation.from_matrix(R_rb).magnitude())))

    # ---- the board's shape as the run mapped it: each board tag's T_board_tag = T_ref_board^-1 T_ref_tag
    # (make_scenes.py --tag-poses: the twin's tags where the real ones are, not on the nominal flat grid)
    with open(os.path.join(out, "tags_board.yaml"), "w") as fo:
        fo.write("# tools/analysis/twin_trajectory.py: the run's map in the board frame, T_board_tag (p [m], q_wxyz)\n")
        fo.write("tags:\n")
        for tid, (s_est, p_rt, q_rt) in sorted(tags.items()):
            if tid not in centres:
                continue
            R_bt = R_rb.T @ rot_wxyz(q_rt).as_matrix()[0]
            p_bt = R_rb.T @ (p_rt - p_rb)
            q_bt = wxyz(Rotation.from_matrix(R_bt))[0]
            fo.write("  - {id: %d, p: [%.9f, %.9f, %.9f], q_wxyz: [%.12f, %.12f, %.12f, %.12f]}\n" % (tid, *p_bt, *q_bt))

    # ---- world: last gravity estimate along -z, board x horizontal, board centre at board_height
    g_ref = st["g"][-1]
    gn = st["g"] / np.linalg.norm(st["g"], axis=1)[:, None]
    drift = np.degrees(np.arccos(np.clip(gn @ gn[-1], -1, 1)))
    up = -g_ref / np.linalg.norm(g_ref)
    xw = R_rb[:, 0] - up * (R_rb[:, 0] @ up)
    xw /= np.linalg.norm(xw)
    R_wr = np.vstack([xw, np.cross(up, xw), up])  # rows: the world axes in ref
    ext_x = a.cols * size + (a.cols - 1) * size * a.tag_spacing
    ext_y = a.rows * size + (a.rows - 1) * size * a.tag_spacing
    p_wr = np.array([0, 0, a.board_height]) - R_wr @ (R_rb @ np.array([ext_x / 2, ext_y / 2, 0]) + p_rb)
    R_wb, p_wb = R_wr @ R_rb, R_wr @ p_rb + p_wr
    q_wb = wxyz(Rotation.from_matrix(R_wb))[0]
    q_wb = -q_wb if q_wb[0] < 0 else q_wb
    print("gravity in ref (last estimate) [%.4f %.4f %.4f] m/s^2; its direction moved %.2f deg over the run, "
          "%.2f deg after the first 10 s" % (*g_ref, drift.max(), drift[t > 10].max() if (t > 10).any() else 0))
    print("board: faces %.1f deg above horizontal (leans back); its x axis %.2f deg off horizontal (the real roll)"
          % (np.degrees(np.arcsin(np.clip(R_wb[2, 2], -1, 1))), np.degrees(np.arcsin(np.clip(R_wb[2, 0], -1, 1)))))

    # ---- the estimates in ref: gaps; in the world
    p_fixed, rot_fixed, gaps = spread_gap_jumps(t, st["p"], rot_wxyz(st["q_wxyz"]), st["v"], st["bg"], st["ba"],
                                                st["g"], imu_t, imu_w, imu_a, upd, a.min_gap)
    for gp in gaps:
        print("gap without updates %.2f..%.2f s (%d estimates): the end jump %.1f mm, %.2f deg, dv %.3f m/s spread "
              "over it" % (gp["start_s"], gp["end_s"], gp["states"], gp["jump_mm"], gp["jump_deg"], gp["dv_mps"]))
    R_wr_rot = Rotation.from_matrix(R_wr)
    imu_bg = np.column_stack([np.interp(imu_t, t, st["bg"][:, i]) for i in range(3)])
    imu_ba = np.column_stack([np.interp(imu_t, t, st["ba"][:, i]) for i in range(3)])
    w_corr, f_corr = imu_w - imu_bg, imu_a - imu_ba
    inside = (imu_t >= 0) & (imu_t <= t[-1])
    te, om_real, f_real = imu_t[inside], w_corr[inside], f_corr[inside]
    # IMU-rate grid of the twin (the simulator's sample times), real samples matched by nearest time
    tg = np.arange(int(np.floor(t[-1] / imu_dt + 1e-9)) + 1) * imu_dt
    near = np.clip(np.searchsorted(imu_t, tg), 1, len(imu_t) - 1)
    near = np.where(np.abs(imu_t[near - 1] - tg) < np.abs(imu_t[near] - tg), near - 1, near)
    valid = np.abs(imu_t[near] - tg) < imu_dt / 2

    def make_twin(aided):
        pw, qw = p_fixed @ R_wr.T + p_wr, continuous_signs(wxyz(R_wr_rot * rot_fixed))
        if aided > 0:
            P, Q = imu_aided(t, pw, qw, tg, w_corr[near], f_corr[near], valid, a.gravity, aided)
            return tg, P, Q
        return t, pw, qw

    def evaluate(tw, pw, qw):
        om, f, _, _ = spline_imu(tw, pw, qw, te, a.gravity)
        return om, f, compare(om, f, om_real, f_real)

    report = dict(recording=rec, run=os.path.abspath(a.run), span_s=float(t[-1]), t0_ns=t0_ns,
                  t0_after_first_imu_s=float((t0_ns - imu_tns[0]) * 1e-9),
                  t0_after_first_frame_s=float((t0_ns - fr_t[0]) * 1e-9), estimates=int(len(t)),
                  estimate_rate_hz=float(fs), imu_aided_hz=a.imu_aided, gaps=gaps,
                  board_fit_rms_mm=rms(fit) * 1e3, gravity_direction_drift_deg=float(drift.max()))
    report["real"] = dict(gyro_rms=rms(np.linalg.norm(om_real, axis=1)),
                          accel_dyn_rms=rms(np.linalg.norm(f_real, axis=1) - a.gravity))
    print("real IMU (bias-corrected) over the span: |w| RMS %.3f rad/s, |f| - g RMS %.3f m/s^2" % (
        report["real"]["gyro_rms"], report["real"]["accel_dyn_rms"]))
    tw, pw, qw = make_twin(a.imu_aided)
    om, f, c = evaluate(tw, pw, qw)
    mid = (te > 1.0) & (te < t[-1] - 1.0)
    c_mid = compare(om[mid], f[mid], om_real[mid], f_real[mid])
    report.update(waypoints=int(len(tw)), twin_vs_real=c, twin_vs_real_without_1s_edges=c_mid)
    what = "estimates" + (" + real IMU above %.1f Hz, %d waypoints at %.0f Hz" % (a.imu_aided, len(tw), 1 / imu_dt)
                          if a.imu_aided > 0 else ", one waypoint each (%d at %.0f Hz)" % (len(tw), fs))
    print("twin (%s) vs the real IMU (bias-corrected), %d samples:" % (what, len(te)))
    print("  all                : " + fmt_cmp(c))
    print("  without 1 s at ends: " + fmt_cmp(c_mid))
    sec = np.floor(te).astype(int)
    da = np.linalg.norm(f - f_real, axis=1)
    per = np.array([rms(da[sec == s]) for s in range(sec.max() + 1)])
    print("  worst seconds (accel |df| RMS): " + ", ".join("%d s: %.2f" % (s, per[s]) for s in np.argsort(per)[-3:][
        ::-1]) + " m/s^2")
    report["accel_vec_rms_per_second"] = per.tolist()
    if a.imu_aided > 0:
        _, _, p0, r0 = spline_imu(*make_twin(0.0), tg, a.gravity)
        dpos = np.linalg.norm(pw - p0, axis=1)
        drot = np.degrees((r0.inv() * rot_wxyz(qw)).magnitude())
        print("  the IMU-aided detail moves the poses by %.2f mm RMS (max %.2f mm), %.3f deg RMS (max %.3f deg)" % (
            rms(dpos) * 1e3, dpos.max() * 1e3, rms(drot), drot.max()))
        report["imu_aided_pose_change"] = dict(rms_mm=rms(dpos) * 1e3, max_mm=float(dpos.max() * 1e3),
                                               rms_deg=rms(drot), max_deg=float(drot.max()))

    # ---- camera geometry: against the real corners and the real camera-board distances
    cal_path = a.camera or os.path.join(rec, "cam0_sensor.yaml")
    if os.path.isfile(cal_path) and os.path.isdir(os.path.join(rec, "cam0")):
        cal = yaml.safe_load(open(cal_path))
        T_ic = np.array(cal["T_BS"]["data"], float).reshape(4, 4)
        model = {"radial-tangential": "radtan", "radtan": "radtan", "equidistant": "equidistant"}.get(
            cal.get("distortion_model", "radial-tangential"))
        if model:
            K = list(cal["intrinsics"]) + list(cal["distortion_coefficients"])[:4]
            chk = reprojection_check(read_corner_frames(os.path.join(rec, "cam0")), t0_ns, tw, pw, qw, R_wb, p_wb,
                                     (T_ic, model, K, cal.get("resolution", [752, 480])), centres, size, a.gravity)
            report["reprojection"] = chk
            print("real corners through the twin's camera: %d frames, %d corners, error median %.2f px, RMS %.2f, "
                  "95 %% %.2f, max %.1f px" % (chk["frames"], chk["corners"], chk["median_px"], chk["rms_px"],
                                               chk["p95_px"], chk["max_px"]))
            print("tags per frame: real detections %.1f, wholly in the twin's image %.1f (min %d); frames where the "
                  "real detector found more than the twin shows: %d" % (
                      chk["real_tags_mean"], chk["twin_visible_tags_mean"], chk["twin_visible_min"],
                      chk["frames_real_more_than_visible"]))
        else:
            print("reprojection check skipped: distortion model %s" % cal.get("distortion_model"))
        _, _, P, R = spline_imu(tw, pw, qw, te, a.gravity)
        camw = P + R.apply(T_ic[:3, 3])
    else:
        T_ic = None
        print("reprojection check skipped: no %s or cam0/" % cal_path)
        _, _, camw, _ = spline_imu(tw, pw, qw, te, a.gravity)
    dist = np.linalg.norm(camw - np.array([0, 0, a.board_height]), axis=1)
    above = (camw - p_wb) @ R_wb[:, 2]
    print("camera%s in the world: x %.2f..%.2f, y %.2f..%.2f, z %.2f..%.2f m; to the board centre %.2f..%.2f m "
          "(median %.2f), in front of the board plane %.2f..%.2f m" % (
              "" if T_ic is not None else " (the IMU: no cam0_sensor.yaml)", camw[:, 0].min(), camw[:, 0].max(),
              camw[:, 1].min(), camw[:, 1].max(), camw[:, 2].min(), camw[:, 2].max(), dist.min(), dist.max(),
              np.median(dist), above.min(), above.max()))
    report["camera_world_box_m"] = [camw.min(0).tolist(), camw.max(0).tolist()]
    report["camera_board_centre_distance_m"] = [float(dist.min()), float(dist.max())]

    # ---- write
    tum = os.path.join(out, "twin.tum")
    with open(tum, "w") as fo:
        fo.write("# twin of %s (tagvio run %s): T_world_imu; t [s] from recording time %d ns\n" % (
            rec, os.path.abspath(a.run), t0_ns))
        fo.write("# %s; tools/analysis/twin_trajectory.py\n# t x y z qx qy qz qw\n" % what)
        for i in range(len(tw)):
            fo.write("%.9f %.9f %.9f %.9f %.12f %.12f %.12f %.12f\n" % (tw[i], *pw[i], qw[i, 1], qw[i, 2], qw[i, 3],
                                                                         qw[i, 0]))
    pose = [*p_wb, *q_wb]
    q_wr, q_rb = wxyz(R_wr_rot)[0], wxyz(Rotation.from_matrix(R_rb))[0]
    yml = os.path.join(out, "board_pose.yaml")
    with open(yml, "w") as fo:
        fo.write("# tools/analysis/twin_trajectory.py: poses T_a_b (b in a), p [m], q_wxyz Hamilton\n")
        fo.write("# board frame: origin at tag 0's bottom-left corner, x right, y up, z out of the board; world z up\n")
        for name, (pp, qq) in (("T_world_board", (p_wb, q_wb)), ("T_world_ref", (p_wr, q_wr)),
                               ("T_ref_board", (p_rb, q_rb))):
            fo.write("%s: {p: [%.9f, %.9f, %.9f], q_wxyz: [%.12f, %.12f, %.12f, %.12f]}\n" % (name, *pp, *qq))
        fo.write("reference_tag: %s\n" % summary.get("reference_tag", ref_tag))
        fo.write("t0_ns: %d  # recording time of t = 0 in twin.tum (tagvio simulate --start-ns)\n" % t0_ns)
        fo.write("span_s: %.6f\n" % t[-1])
        fo.write("make_scenes_args: \"--board-pose %s\"\n" % " ".join("%.9f" % x for x in pose))
    report["T_world_board"] = dict(p=[float(x) for x in p_wb], q_wxyz=[float(x) for x in q_wb])
    with open(os.path.join(out, "twin_report.json"), "w") as fo:
        json.dump(report, fo, indent=1)
    print("T_world_board (x y z qw qx qy qz): %s" % " ".join("%.6f" % x for x in pose))
    print("wrote %s (%d waypoints, %.2f s), %s, %s" % (tum, len(tw), tw[-1], yml,
                                                       os.path.join(out, "twin_report.json")))
    print("next: python3 tools/make_scenes.py --aprilgrid-twin %s --board-pose %s" % (
        os.path.join(out, "twin.xml"), " ".join("%.9f" % x for x in pose)))
    print("      tagvio simulate --scene %s --tum %s --distortion radtan --start-ns %d --out SIM" % (
        os.path.join(out, "twin.xml"), tum, t0_ns))


if __name__ == "__main__":
    main()
