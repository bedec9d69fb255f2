#!/usr/bin/env python3
"""Absolute pose error of a TUM trajectory against ground truth, computed independently of tagvio (numpy only):
the check on `tagvio eval --align se3`, as evo's `evo_ape tum GT EST -a` would compute it (evo is not packaged).

    /usr/bin/python3 tools/ape.py GT EST        GT: TUM or EuRoC CSV (timestamp [ns], p xyz, q wxyz, ...); EST: TUM

Associates every estimate with the ground-truth pose of the same time (nearest within 1 ms, as evo with a small
--t_max_diff), aligns the estimated positions onto the true ones with Umeyama's method (rotation and translation,
no scale) and prints `n rmse_m max_m` of the position error after the alignment.
"""
import sys

import numpy as np


def read(path):
    """(t [s], positions Nx3) of a TUM file or an EuRoC CSV"""
    t, p = [], []
    with open(path) as f:
        for line in f:
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            if "," in s:
                v = [float(x) for x in s.split(",")]
                t.append(v[0] * 1e-9)
                p.append(v[1:4])
            else:
                v = [float(x) for x in s.split()]
                t.append(v[0])
                p.append(v[1:4])
    return np.array(t), np.array(p)


def umeyama(a, b):
    """R, t with b ~ R a + t (least squares, no scale)"""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ca).T @ (b - cb)
    u, _, vt = np.linalg.svd(h)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    r = vt.T @ d @ u.T
    return r, cb - r @ ca


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    tg, pg = read(sys.argv[1])
    te, pe = read(sys.argv[2])
    idx = np.clip(np.searchsorted(tg, te), 1, len(tg) - 1)
    idx = np.where(np.abs(tg[idx - 1] - te) < np.abs(tg[idx] - te), idx - 1, idx)
    ok = np.abs(tg[idx] - te) < 1e-3
    a, b = pe[ok], pg[idx[ok]]
    r, t = umeyama(a, b)
    err = np.linalg.norm((a @ r.T + t) - b, axis=1)
    print(len(err), np.sqrt(np.mean(err**2)), err.max())


if __name__ == "__main__":
    main()
