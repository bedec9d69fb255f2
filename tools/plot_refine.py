#!/usr/bin/env python3
"""The batch refinement against the filter on the real AprilGrid recording, as pictures (tools/refine_study.sh).

usage: plot_refine.py RUN_DIR REFINE_DIR OUT.png
  RUN_DIR     `tagvio validate REAL --out RUN_DIR` (trajectory.tum, tags.yaml, board_pnp.csv)
  REFINE_DIR  `tagvio refine REAL --init RUN_DIR --out REFINE_DIR` (trajectory.tum, tags.yaml)
Top: the camera's distance from the per-frame board PnP over time; bottom: each tag's rotation error against the
board. Both after one SE(3) alignment of each map's tag centres to the board (as `tagvio validate`), the board's
tag centres from the recording's 6x6 AprilGrid (0.088 m, spacing 0.3; tag 0's bottom-left corner at the origin).
"""
import sys

import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import yaml
from scipy.spatial.transform import Rotation

# EuRoC cam0 in the IMU frame (T_BS of mav0/cam0/sensor.yaml)
T_IMU_CAM = np.array([[0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
                      [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
                      [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
                      [0.0, 0.0, 0.0, 1.0]])
ROWS, COLS, SIZE, SPACING = 6, 6, 0.088, 0.3


def board_centre(tag_id):
    r, c = divmod(tag_id, COLS)
    pitch = SIZE * (1 + SPACING)
    return np.array([c * pitch + SIZE / 2, r * pitch + SIZE / 2, 0.0])


def load_map(path):
    m = yaml.safe_load(open(path))
    out = {}
    for t in m["tags"]:
        w, x, y, z = t["q_wxyz"]
        out[t["id"]] = (np.array(t["p"]), Rotation.from_quat([x, y, z, w]).as_matrix())
    return out


def align(tags):
    ids = sorted(tags)
    E = np.array([tags[i][0] for i in ids])
    B = np.array([board_centre(i) for i in ids])
    me, mb = E.mean(0), B.mean(0)
    U, _, Vt = np.linalg.svd((E - me).T @ (B - mb))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ D @ U.T
    return R, mb - R @ me


def rotation_errors(tags, R):
    # the board's tags have the board's axes
    return {i: np.degrees(np.linalg.norm(Rotation.from_matrix(R @ Rt).as_rotvec())) for i, (_, Rt) in tags.items()}


def camera_distances(tum_path, R, p, pnp):
    tr = np.loadtxt(tum_path)
    by_t = {int(round(row[0] * 1e9)): row for row in tr}
    t, d = [], []
    for row in pnp:
        s = by_t.get(int(row[0]))
        if s is None:
            continue
        R_ref_imu = Rotation.from_quat(s[4:8]).as_matrix()
        p_cam_ref = R_ref_imu @ T_IMU_CAM[:3, 3] + s[1:4]
        t.append(row[0] * 1e-9)
        d.append(np.linalg.norm(R @ p_cam_ref + p - row[3:6]))
    return np.array(t), np.array(d) * 1e3


def main():
    run, ref, out = sys.argv[1:4]
    pnp = np.loadtxt(run + "/board_pnp.csv", delimiter=",", comments="#")
    fig, ax = plt.subplots(2, 1, figsize=(10, 7))
    for name, folder, colour in [("filter", run, "tab:red"), ("refined", ref, "tab:blue")]:
        tags = load_map(folder + "/tags.yaml")
        R, p = align(tags)
        t, d = camera_distances(folder + "/trajectory.tum", R, p, pnp)
        ax[0].plot(t - pnp[0, 0] * 1e-9, d, lw=0.7, color=colour,
                   label=f"{name}: RMS {np.sqrt(np.mean(d ** 2)):.1f} mm, max {d.max():.0f} mm")
        e = rotation_errors(tags, R)
        ids = sorted(e)
        off = -0.2 if name == "filter" else 0.2
        ax[1].bar(np.array(ids) + off, [e[i] for i in ids], width=0.4, color=colour,
                  label=f"{name}: RMS {np.sqrt(np.mean(np.square(list(e.values())))):.3f} deg")
    ax[0].set_xlabel("time [s]")
    ax[0].set_ylabel("camera vs board PnP [mm]")
    ax[0].set_ylim(0, 40)
    ax[0].legend(loc="upper left")
    ax[0].set_title("the real recording: camera against the per-frame board PnP (values above 40 mm clipped)")
    ax[1].set_xlabel("tag id")
    ax[1].set_ylabel("rotation error vs board [deg]")
    ax[1].legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main()
