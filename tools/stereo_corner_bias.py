#!/usr/bin/env python3
"""How much of the detector's corner error two cameras of a rig share: the source of the corner-noise model's
`camera_offset_correlation` (docs/filter.md, "Tag measurement").

    tagvio simulate --scene scenes/room.xml --motion fast --duration 30 --stereo --optics-blur 0.4 \
        --exposure 0.01 --blur-subframes 4 --out D
    tagvio detect D --quiet --out C
    /usr/bin/python3 tools/stereo_corner_bias.py D C

For every tag that cam0 and cam1 both detect at one instant, each corner's error is the detected corner (C/camK/<t>.csv)
minus the ground-truth corner projected with that camera's sensor.yaml (the projection of tools/project_gt.py). Per
tag, the bias of a camera is the mean of its corner errors over the recording (8 numbers); printed: the per-view
corner-error correlation between the cameras, and per tag the two biases' RMS and their correlation (the slowly
varying part the Gauss-Markov offsets model), then the mean of those correlations over the tags.
"""
import glob
import os
import sys
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import project_gt as P  # noqa: E402


def main():
    if len(sys.argv) != 3:
        print(__doc__)
        return 2
    m, corners = os.path.join(sys.argv[1], "mav0"), sys.argv[2]
    gt = np.loadtxt(os.path.join(m, "state_groundtruth_estimate0", "data.csv"), delimiter=",", comments="#", ndmin=2)
    t_gt = gt[:, 0].astype(np.int64)
    tags = {}
    for line in open(os.path.join(m, "tags_groundtruth", "data.csv")):
        if line.startswith("#") or not line.strip():
            continue
        f = line.strip().split(",")
        tags[int(f[0])] = (float(f[2]), np.array([float(v) for v in f[3:6]]),
                           P.quat_to_R(*[float(v) for v in f[6:10]]))

    def imu_pose(t):
        j = int(np.searchsorted(t_gt, t))
        if j < len(t_gt) and t_gt[j] == t:
            p, q = gt[j, 1:4], gt[j, 4:8]
        else:
            a = (t - t_gt[j - 1]) / float(t_gt[j] - t_gt[j - 1])
            p, q = (1 - a) * gt[j - 1, 1:4] + a * gt[j, 1:4], P.slerp(gt[j - 1, 4:8], gt[j, 4:8], a)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = P.quat_to_R(*q), p
        return T

    def errors(k):
        cam = P.read_sensor_yaml(os.path.join(m, "cam%d" % k, "sensor.yaml"))
        shift = int(round(cam["timeshift"] * 1e9))
        out = {}
        for path in glob.glob(os.path.join(corners, "cam%d" % k, "*.csv")):
            t = int(os.path.basename(path)[:-4])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a frame without detections has only the header
                rows = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
            if rows.size == 0:
                continue
            T_wc = imu_pose(t + shift) @ cam["T_BS"]
            R_cw, t_cw = T_wc[:3, :3].T, -T_wc[:3, :3].T @ T_wc[:3, 3]
            for tid in set(rows[:, 10].astype(int)):
                r = rows[rows[:, 10] == tid]
                r = r[np.argsort(r[:, 11])]
                if len(r) != 4 or tid not in tags:
                    continue
                size, p_wt, R_wt = tags[tid]
                s = size / 2
                c_t = np.array([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]])
                px, _ = P.project(cam, R_cw, t_cw, c_t @ R_wt.T + p_wt)
                out[(t + shift, tid)] = (r[:, 5:7] - px).ravel()
        return out

    e0, e1 = errors(0), errors(1)
    keys = sorted(set(e0) & set(e1))
    if not keys:
        print("no tag detected by both cameras at one instant")
        return 1
    A, B = np.array([e0[k] for k in keys]), np.array([e1[k] for k in keys])

    def corr(a, b):
        return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))

    print("%d views in both cameras: corner error RMS cam0 %.3f px, cam1 %.3f px, correlation %.2f"
          % (len(keys), np.sqrt((A ** 2).mean()), np.sqrt((B ** 2).mean()), corr(A.ravel(), B.ravel())))
    cs = []
    for tid in sorted(set(k[1] for k in keys)):
        sel = np.array([k[1] == tid for k in keys])
        b0, b1 = A[sel].mean(0), B[sel].mean(0)
        cs.append(corr(b0, b1))
        print("tag %d: %d views, bias RMS cam0 %.3f px, cam1 %.3f px, bias correlation %.2f"
              % (tid, sel.sum(), np.sqrt((b0 ** 2).mean()), np.sqrt((b1 ** 2).mean()), cs[-1]))
    print("mean bias correlation over %d tags: %.2f" % (len(cs), float(np.mean(cs))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
