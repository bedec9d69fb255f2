#!/usr/bin/env python3
"""Project the ground-truth tag corners of a `tagvio simulate` EuRoC folder into its images, using only the files.

Proof that the written files are self-describing: nothing from tagvio is imported; only numpy (and PIL to read
PNGs, and to draw with --draw). Run with Debian's python (python3-numpy, python3-pil):

    /usr/bin/python3 tools/project_gt.py DIR [--every N] [--draw out.png] [--verbose]

What it reads (units and conventions as documented in sim/include/tagvio/sim/euroc_writer.hpp and
docs/architecture.md):
  mav0/cam0/sensor.yaml        T_BS = T_imu_cam (row-major 4x4, p_imu = T p_cam), intrinsics [fu fv cu cv] with
                               pixel centres at integers (OpenCV), distortion model + coefficients,
                               timeshift_cam_imu [s] (t_imu = t_cam + shift)
  mav0/state_groundtruth_estimate0/data.csv  t [ns], p_world_imu [m], q_world_imu (w x y z, Hamilton), ...
  mav0/tags_groundtruth/data.csv             id, family, size [m], p_world_tag [m], q_world_tag (w x y z)
  mav0/cam0/data.csv + data/<ns>.png         camera-clock stamps and 8-bit images
Tag frame: x right, y up, z out of the face; corner i at (-s,-s), (+s,-s), (+s,+s), (-s,+s), s = size/2.
Camera frame: x right, y down, z forward.

How the image corners are measured without a tag detector: for every tag fully in view, the four outer edges of
the black border are located in the image to sub-pixel precision (the peak of the intensity gradient along the
edge normal, searched +-3 px around the projected edge at 24 points per edge), undistorted, fitted with straight
lines, and intersected. The printed error is the distance between these image corners and the projected
ground-truth corners. Last line: "median <m> px max <x> px over <n> corners".
"""
import argparse
import os
import re
import sys

import numpy as np


# ---------------------------------------------------------------------------------------------------------------
# files

def read_sensor_yaml(path):
    """The few keys of an EuRoC sensor.yaml we need; a tiny parser (flow lists may span lines)."""
    text = open(path).read()
    out = {}
    key, buf = None, ""
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].rstrip()
        if not line.strip():
            continue
        if key is not None:  # inside a multi-line [ ... ]
            buf += " " + line.strip()
            if "]" in line:
                out[key] = buf
                key = None
            continue
        m = re.match(r"^\s*([A-Za-z_]\w*)\s*:\s*(.*)$", line)
        if not m:
            continue
        k, v = m.group(1), m.group(2).strip()
        if v.startswith("[") and "]" not in v:
            key, buf = k, v
        else:
            out[k] = v
    def nums(v):
        return [float(x) for x in v.strip().strip("[]").split(",") if x.strip()]
    cam = {
        "T_BS": np.array(nums(out["data"])).reshape(4, 4),
        "resolution": [int(x) for x in nums(out["resolution"])],
        "intrinsics": nums(out["intrinsics"]),
        "model": out.get("distortion_model", "none").strip().strip('"'),
        "coeffs": nums(out.get("distortion_coefficients", "[]")),
        "timeshift": float(out.get("timeshift_cam_imu", "0")),
    }
    return cam


def quat_to_R(w, x, y, z):
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def slerp(q0, q1, a):
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9999995:
        q = q0 + a * (q1 - q0)
    else:
        th = np.arccos(d)
        q = (np.sin((1 - a) * th) * q0 + np.sin(a * th) * q1) / np.sin(th)
    return q / np.linalg.norm(q)


def read_png_gray(path):
    from PIL import Image
    img = np.asarray(Image.open(path), dtype=np.float64)
    if img.ndim == 3:
        img = img[..., :3] @ np.array([0.299, 0.587, 0.114])
    return img


# ---------------------------------------------------------------------------------------------------------------
# camera model (Kalibr / OpenCV conventions)

def distort(cam, xn):
    """Normalised (N,2) -> distorted normalised (N,2)."""
    model, c = cam["model"], cam["coeffs"]
    x, y = xn[:, 0], xn[:, 1]
    if model in ("none", "") or not c:
        return xn.copy()
    if model in ("radial-tangential", "radtan", "plumb_bob"):
        k1, k2, p1, p2 = c[:4]
        k3 = c[4] if len(c) > 4 else 0.0
        r2 = x * x + y * y
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        return np.stack([x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                         y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y], axis=1)
    if model in ("equidistant", "fisheye"):
        k1, k2, k3, k4 = c[:4]
        r = np.sqrt(x * x + y * y)
        th = np.arctan(r)
        t2 = th * th
        thd = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        s = np.where(r > 1e-12, thd / np.maximum(r, 1e-12), 1.0)
        return xn * s[:, None]
    raise ValueError("unknown distortion model " + model)


def undistort(cam, xd, iters=30):
    """Inverse of distort by Gauss-Newton with numeric Jacobians."""
    x = xd.copy()
    eps = 1e-7
    for _ in range(iters):
        f = distort(cam, x) - xd
        jx = (distort(cam, x + [eps, 0]) - distort(cam, x)) / eps
        jy = (distort(cam, x + [0, eps]) - distort(cam, x)) / eps
        det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
        dx = (jy[:, 1] * f[:, 0] - jy[:, 0] * f[:, 1]) / det
        dy = (-jx[:, 1] * f[:, 0] + jx[:, 0] * f[:, 1]) / det
        x = x - np.stack([dx, dy], axis=1)
    return x


def to_pixels(cam, xn):
    fu, fv, cu, cv = cam["intrinsics"]
    d = distort(cam, xn)
    return np.stack([fu * d[:, 0] + cu, fv * d[:, 1] + cv], axis=1)


def to_normalised(cam, px):
    fu, fv, cu, cv = cam["intrinsics"]
    return undistort(cam, np.stack([(px[:, 0] - cu) / fu, (px[:, 1] - cv) / fv], axis=1))


def project(cam, R_cw, t_cw, p_world):
    """World points (N,3) -> pixels (N,2) and depths (N,)."""
    pc = p_world @ R_cw.T + t_cw
    return to_pixels(cam, pc[:, :2] / pc[:, 2:3]), pc[:, 2]


# ---------------------------------------------------------------------------------------------------------------
# sub-pixel edges

def bilinear(img, pts):
    h, w = img.shape
    x = np.clip(pts[..., 0], 0, w - 1.000001)
    y = np.clip(pts[..., 1], 0, h - 1.000001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    ax, ay = x - x0, y - y0
    return ((1 - ax) * (1 - ay) * img[y0, x0] + ax * (1 - ay) * img[y0, x0 + 1] +
            (1 - ax) * ay * img[y0 + 1, x0] + ax * ay * img[y0 + 1, x0 + 1])


def measure_corners(img, cam, R_cw, t_cw, T_wt, s, n_pts=24, search=4.0, step=0.05):
    """Image corners of a tag's black border: edges found near the projected edges, lines fitted, intersected."""
    corners_t = np.array([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]], dtype=float)
    outward = np.array([[0, -1, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0]], dtype=float)  # edge i: corner i -> i+1
    R_wt, p_wt = T_wt
    lines = []
    offs = np.arange(-search, search + step / 2, step)
    for i in range(4):
        a, b = corners_t[i], corners_t[(i + 1) % 4]
        u = np.linspace(0.15, 0.85, n_pts)[:, None]
        pts_t = a + u * (b - a)
        px, _ = project(cam, R_cw, t_cw, pts_t @ R_wt.T + p_wt)
        px_out, _ = project(cam, R_cw, t_cw, (pts_t + 1e-3 * outward[i]) @ R_wt.T + p_wt)
        nrm = px_out - px
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        # intensity profile along the outward normal: dark border inside, white quiet zone outside
        prof = bilinear(img, px[:, None, :] + offs[None, :, None] * nrm[:, None, :])
        grad = np.gradient(prof, step, axis=1)
        k = np.argmax(grad, axis=1)
        good = (k > 0) & (k < len(offs) - 1) & (grad[np.arange(n_pts), k] > 20.0)
        if good.sum() < n_pts // 2:
            return None
        # edge = centroid of the positive gradient within +-2 px of its peak (unbiased for any symmetric blur,
        # and for the flat-topped gradient of a box-filtered, pixel-aligned edge)
        win = np.abs(offs[None, :] - offs[k][:, None]) <= 2.0
        g = np.where(win, np.clip(grad, 0.0, None), 0.0)[good]
        edge_off = (g * offs[None, :]).sum(axis=1) / g.sum(axis=1)
        edge_px = px[good] + edge_off[:, None] * nrm[good]
        # straight in undistorted normalised coordinates: total least squares line n . x = c
        xn = to_normalised(cam, edge_px)
        mu = xn.mean(axis=0)
        _, _, vt = np.linalg.svd(xn - mu)
        n = vt[1]
        lines.append((n, float(n @ mu)))
    out = []
    for i in range(4):  # corner i is on edges i-1 and i
        (n1, c1), (n2, c2) = lines[(i - 1) % 4], lines[i]
        xn = np.linalg.solve(np.stack([n1, n2]), np.array([c1, c2]))
        out.append(to_pixels(cam, xn[None, :])[0])
    return np.array(out)


# ---------------------------------------------------------------------------------------------------------------

def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dir", help="dataset folder (holding mav0/)")
    ap.add_argument("--every", type=int, default=1, help="use every N-th frame")
    ap.add_argument("--draw", help="write the first used frame with the projected corners to this PNG")
    ap.add_argument("--verbose", action="store_true", help="print every frame's errors")
    args = ap.parse_args()
    m = os.path.join(args.dir, "mav0")

    cam = read_sensor_yaml(os.path.join(m, "cam0", "sensor.yaml"))
    T_ic = cam["T_BS"]
    W, H = cam["resolution"]
    gt = np.loadtxt(os.path.join(m, "state_groundtruth_estimate0", "data.csv"), delimiter=",", comments="#",
                    ndmin=2)
    t_gt = gt[:, 0].astype(np.int64)
    tags = []
    for line in open(os.path.join(m, "tags_groundtruth", "data.csv")):
        if line.startswith("#") or not line.strip():
            continue
        f = line.strip().split(",")
        tags.append((int(f[0]), f[1], float(f[2]), np.array([float(v) for v in f[3:6]]),
                     quat_to_R(*[float(v) for v in f[6:10]])))
    frames = []
    for line in open(os.path.join(m, "cam0", "data.csv")):
        if line.startswith("#") or not line.strip():
            continue
        ts, name = line.strip().split(",")
        frames.append((int(ts), os.path.join(m, "cam0", "data", name.strip())))

    errors, drawn = [], False
    shift_ns = int(round(cam["timeshift"] * 1e9))
    for t_cam, png in frames[::max(1, args.every)]:
        # IMU pose at the frame's IMU-clock time, interpolated between ground-truth rows when needed
        t = t_cam + shift_ns
        j = int(np.searchsorted(t_gt, t))
        if j < len(t_gt) and t_gt[j] == t:
            p, q = gt[j, 1:4], gt[j, 4:8]
        else:
            if j == 0 or j >= len(t_gt):
                continue
            a = (t - t_gt[j - 1]) / float(t_gt[j] - t_gt[j - 1])
            p = (1 - a) * gt[j - 1, 1:4] + a * gt[j, 1:4]
            q = slerp(gt[j - 1, 4:8], gt[j, 4:8], a)
        T_wi = np.eye(4)
        T_wi[:3, :3], T_wi[:3, 3] = quat_to_R(*q), p
        T_wc = T_wi @ T_ic
        R_cw, t_cw = T_wc[:3, :3].T, -T_wc[:3, :3].T @ T_wc[:3, 3]
        img = read_png_gray(png)
        frame_err, canvas = [], None
        for tid, fam, size, p_wt, R_wt in tags:
            s = size / 2
            c_t = np.array([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]])
            px, z = project(cam, R_cw, t_cw, c_t @ R_wt.T + p_wt)
            cam_centre = T_wc[:3, 3]
            if np.any(z <= 0.01) or (cam_centre - p_wt) @ R_wt[:, 2] <= 0:
                continue
            if np.any(px[:, 0] < 8) or np.any(px[:, 0] > W - 9) or np.any(px[:, 1] < 8) or np.any(px[:, 1] > H - 9):
                continue
            if np.min(np.linalg.norm(px - np.roll(px, 1, axis=0), axis=1)) < 20:  # too small to fit edges
                continue
            meas = measure_corners(img, cam, R_cw, t_cw, (R_wt, p_wt), s)
            if meas is None:
                continue
            e = np.linalg.norm(meas - px, axis=1)
            frame_err += list(e)
            if args.verbose:
                print("t_cam %d tag %d: corner errors %s px" % (t_cam, tid, " ".join("%.3f" % v for v in e)))
            if args.draw and not drawn:
                from PIL import Image, ImageDraw
                if canvas is None:
                    canvas = Image.open(png).convert("RGB")
                d = ImageDraw.Draw(canvas)
                for u, v in px:  # projected ground truth (red), measured corners (green)
                    d.ellipse([u - 3, v - 3, u + 3, v + 3], outline=(255, 0, 0))
                for u, v in meas:
                    d.point([(u, v)], fill=(0, 255, 0))
        if args.draw and frame_err and not drawn:
            canvas.save(args.draw)
            drawn = True
        errors += frame_err
    if not errors:
        print("no tag fully in view in the selected frames")
        return 1
    e = np.array(errors)
    print("frames %d, tags in view %d" % (len(frames[::max(1, args.every)]), len(e) // 4))
    print("median %.4f px max %.4f px over %d corners" % (np.median(e), e.max(), len(e)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
