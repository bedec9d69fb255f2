#!/usr/bin/python3
"""Fit the corner-noise model's small-tag term to AprilTag's corners on rendered datasets.

AprilTag's corners move inward and scatter once a tag is only a few pixels per cell wide. This script measures
that on `tagvio simulate` datasets (which carry the exact camera and tag poses): it runs `tagvio detect` on each,
projects every detected tag's true corners, and per bin of the quad's mean edge length ("side") splits the corner
error into its scale mode (the mean radial shift of the four corners, amplitude 2x that shift) and the rest (per
coordinate). Over the large tags (side > 30 px) both are the model's existing terms; the excess below is fitted as

    g(side) = 1 / (1 + (side / small_tag_side_px)^small_tag_exponent)
    scale-mode sigma = small_tag_scale_px * g,   white sigma per coordinate = small_tag_white_px * g

and printed as the `filter: corner_noise:` keys (docs/filter.md, "Corner noise"). Views within 3 px of the image
border and each bin's worst 2 % (misdetections, which the update's gate handles) are left out.

usage: tools/small_tag_noise.py BUILD_DIR DATASET [DATASET ...]
  DATASET: a `tagvio simulate --out` folder (with mav0/); use scenes with small tags, e.g.
    tagvio simulate --scene scenes/dense.xml --motion handheld --duration 20 --seed 1 --optics-blur 0.4 --out D
"""
import os
import subprocess
import sys
import tempfile

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation


def fail(msg):
    sys.exit("small_tag_noise.py: " + msg)


def read_camera(mav):
    """Intrinsics and radial-tangential distortion of cam0/sensor.yaml (the simulator's own writer)."""
    path = os.path.join(mav, "cam0", "sensor.yaml")
    vals = {}
    for line in open(path):
        line = line.split("#")[0]
        if ":" in line:
            k, v = line.split(":", 1)
            vals[k.strip()] = v.strip()
    if vals.get("camera_model") != "pinhole":
        fail("%s: camera_model %s (pinhole only)" % (path, vals.get("camera_model")))
    if vals.get("distortion_model") not in ("radial-tangential", "radtan"):
        fail("%s: distortion_model %s (radial-tangential only)" % (path, vals.get("distortion_model")))
    k = [float(x) for x in vals["intrinsics"].strip("[]").split(",")]
    d = [float(x) for x in vals["distortion_coefficients"].strip("[]").split(",")]
    w, h = [int(x) for x in vals["resolution"].strip("[]").split(",")]
    return k, d, w, h


def project(cam, pc):
    (fu, fv, cu, cv), (k1, k2, p1, p2), _, _ = cam
    x, y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([fu * xd + cu, fv * yd + cv], axis=1)


def views(dataset, corners_dir):
    mav = os.path.join(dataset, "mav0")
    cam = read_camera(mav)
    poses = {}
    for line in open(os.path.join(mav, "cam0", "groundtruth.csv")):
        if line.startswith("#"):
            continue
        g = [float(x) for x in line.split(",")]
        poses[int(g[0])] = (np.array(g[2:5]), Rotation.from_quat([g[6], g[7], g[8], g[5]]))
    tags = {}
    for line in open(os.path.join(mav, "tags_groundtruth", "data.csv")):
        if line.startswith("#"):
            continue
        g = line.split(",")
        tags[int(g[0])] = (float(g[2]), np.array([float(x) for x in g[3:6]]),
                           Rotation.from_quat([float(g[7]), float(g[8]), float(g[9]), float(g[6])]))
    out = []
    for name in os.listdir(corners_dir):
        if not name.endswith(".csv"):
            continue
        t = int(name[:-4])
        if t not in poses:
            continue
        p_wc, q_wc = poses[t]
        by_tag = {}
        for line in open(os.path.join(corners_dir, name)):
            if line.startswith("#"):
                continue
            r = line.split(",")
            by_tag.setdefault(int(r[10]), {})[int(r[11])] = (float(r[5]), float(r[6]))
        for tag_id, c in by_tag.items():
            if len(c) != 4 or tag_id not in tags:
                continue
            size, p_wt, q_wt = tags[tag_id]
            h = size / 2
            corners_tag = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]])
            pc = q_wc.inv().apply(q_wt.apply(corners_tag) + p_wt - p_wc)
            if (pc[:, 2] <= 0).any():
                continue
            uv = project(cam, pc)
            det = np.array([c[i] for i in range(4)])
            e = det - uv
            side = np.mean(np.linalg.norm(np.roll(det, 1, 0) - det, axis=1))
            border = min(det[:, 0].min(), det[:, 1].min(), cam[2] - 1 - det[:, 0].max(), cam[3] - 1 - det[:, 1].max())
            centre = uv.mean(0)
            radial_dir = (uv - centre) / np.linalg.norm(uv - centre, axis=1)[:, None]
            out.append((side, np.sqrt((e ** 2).mean()), border, (e * radial_dir).sum(1).mean()))
    return np.array(out)


def main():
    if len(sys.argv) < 3:
        fail("usage: tools/small_tag_noise.py BUILD_DIR DATASET [DATASET ...]")
    tagvio = os.path.join(sys.argv[1], "tools", "cli", "tagvio")
    if not os.access(tagvio, os.X_OK):
        fail("%s not found; build it first" % tagvio)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, d in enumerate(sys.argv[2:]):
            if not os.path.isdir(os.path.join(d, "mav0", "tags_groundtruth")):
                fail("%s: not a tagvio simulate dataset (no mav0/tags_groundtruth)" % d)
            out = os.path.join(tmp, str(i))
            r = subprocess.run([tagvio, "detect", d, "--out", out, "--quiet"], capture_output=True, text=True)
            if r.returncode != 0:
                fail("tagvio detect %s failed:\n%s" % (d, r.stderr))
            rows.append(views(d, os.path.join(out, "cam0")))
    a = np.vstack(rows)
    a = a[a[:, 2] >= 3]
    edges = [0, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 25, 27, 30, 35, 40, 60, 90, 1e9]
    side, radial, white, count = [], [], [], []
    print("| side [px] | views | inward shift [px] | scale mode [px] | rest per coordinate [px] |")
    print("|---|---|---|---|---|")
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (a[:, 0] >= lo) & (a[:, 0] < hi)
        if m.sum() < 10:
            continue
        v = a[m]
        v = v[v[:, 1] <= np.quantile(v[:, 1], 0.98)]
        r = np.sqrt((v[:, 3] ** 2).mean())
        w = np.sqrt(max(0.0, (v[:, 1] ** 2).mean() - r * r / 2))
        side.append(np.median(v[:, 0]))
        radial.append(r)
        white.append(w)
        count.append(len(v))
        print("| %.1f | %d | %+.3f | %.3f | %.3f |" % (side[-1], len(v), -v[:, 3].mean(), 2 * r, w))
    side, radial, white = np.array(side), np.array(radial), np.array(white)
    large = side > 30
    if large.sum() == 0 or (~large).sum() < 3:
        fail("need views of tags both below 25 px and above 30 px wide")
    base_r, base_w = np.sqrt(np.mean(radial[large] ** 2)), np.sqrt(np.mean(white[large] ** 2))
    excess_mode = 2 * np.sqrt(np.maximum(0, radial ** 2 - base_r ** 2))
    excess_white = np.sqrt(np.maximum(0, white ** 2 - base_w ** 2))

    def g(p, s):
        return 1 / (1 + (s / p[0]) ** p[1])

    fit = least_squares(lambda p: np.concatenate([p[2] * g(p, side) - excess_mode, p[3] * g(p, side) - excess_white]),
                        [18.0, 8.0, 0.8, 0.3], bounds=([5, 1, 0, 0], [100, 50, 10, 10]))
    s0, expo, scale_px, white_px = fit.x
    print("\n%d views of %d datasets; large tags (> 30 px): scale mode %.3f px, rest %.3f px per coordinate" %
          (len(a), len(sys.argv) - 2, 2 * base_r, base_w))
    print("filter:\n  corner_noise:")
    print("    small_tag_side_px: %.1f\n    small_tag_exponent: %.1f\n    small_tag_white_px: %.2f\n"
          "    small_tag_scale_px: %.2f" % (s0, expo, white_px, scale_px))


if __name__ == "__main__":
    main()
