#!/usr/bin/python3
"""Plots of one run against ground truth (the paper's figures 4-13), from the tables `tagvio eval` writes.

usage: /usr/bin/python3 tools/plot_eval.py EVAL_DIR [frames.csv]
reads EVAL_DIR/errors.csv, tag_pairs.csv, tag_errors.csv (and frames.csv of the run) and writes
position.png, orientation.png, velocity.png, body_rate.png, errors.png, nees.png, tags.png, detections.png.
"""
import os
import sys

import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt


def load(path, columns=None):
    """numeric CSV with a `#name,...` header; `columns`: the first n columns only (frames.csv ends in an id list)"""
    with open(path) as f:
        header = f.readline().lstrip("#").strip().split(",")[:columns]
    data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2, usecols=range(len(header)))
    return {h: data[:, i] for i, h in enumerate(header)} if data.size else {h: np.array([]) for h in header}


def triple(e, out, stem, unit, scale, title, gt_key, err_key, sig_key, axes=("x", "y", "z"), est_key=None):
    fig, ax = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    t = e["t_s"]
    for i, a in enumerate(axes):
        gt = e[gt_key + a] * scale
        est = (e[est_key + a] if est_key else e[gt_key + a] - e[err_key + a]) * scale
        ax[i].plot(t, gt, "k", lw=1.0, label="ground truth")
        ax[i].plot(t, est, "C0", lw=0.8, label="estimate")
        if sig_key:
            s = 3 * e[sig_key + a] * scale
            ax[i].fill_between(t, est - s, est + s, color="C0", alpha=0.25, label="estimate ± 3σ")
        ax[i].set_ylabel("%s %s [%s]" % (stem, a, unit))
        ax[i].grid(alpha=0.3)
    ax[0].legend(fontsize=8, loc="upper right", ncol=3)
    ax[-1].set_xlabel("time [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    d = sys.argv[1]
    frames = sys.argv[2] if len(sys.argv) > 2 and sys.argv[2] else None
    e = load(os.path.join(d, "errors.csv"))
    t = e["t_s"]
    rad2deg = 180 / np.pi
    triple(e, os.path.join(d, "position.png"), "p", "m", 1, "IMU position in the reference-tag frame", "gt_p", "e_p",
           "s_p")
    # orientation: Euler angles, band from the tangent-error sigma (small-angle)
    fig, ax = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    for i, (a, k) in enumerate((("roll", "x"), ("pitch", "y"), ("yaw", "z"))):
        est = np.unwrap(e["est_" + a]) * rad2deg
        ax[i].plot(t, np.unwrap(e["gt_" + a]) * rad2deg, "k", lw=1.0, label="ground truth")
        ax[i].plot(t, est, "C0", lw=0.8, label="estimate")
        s = 3 * e["s_r" + k] * rad2deg
        ax[i].fill_between(t, est - s, est + s, color="C0", alpha=0.25, label="estimate ± 3σ (tangent axis %s)" % k)
        ax[i].set_ylabel("%s [deg]" % a)
        ax[i].grid(alpha=0.3)
    ax[0].legend(fontsize=8, loc="upper right", ncol=3)
    ax[-1].set_xlabel("time [s]")
    fig.suptitle("IMU orientation (ZYX Euler of R_ref_imu)", fontsize=10)
    fig.tight_layout()
    fig.savefig(os.path.join(d, "orientation.png"), dpi=80)
    plt.close(fig)
    triple(e, os.path.join(d, "velocity.png"), "v", "m/s", 1, "IMU velocity in the reference-tag frame", "gt_v", "e_v",
           "s_v")
    if np.all(np.isfinite(e["gt_wx"])):
        triple(e, os.path.join(d, "body_rate.png"), "ω", "rad/s", 1, "body rate (gyro - estimated bias)", "gt_w", "e_w",
               None)
    # errors over time with ±3σ
    fig, ax = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    for row, (key, sk, unit, scale, name) in enumerate((("e_p", "s_p", "mm", 1e3, "position error"),
                                                         ("e_r", "s_r", "deg", rad2deg, "rotation error"),
                                                         ("e_v", "s_v", "cm/s", 1e2, "velocity error"))):
        for i, a in enumerate("xyz"):
            ax[row].plot(t, e[key + a] * scale, "C%d" % i, lw=0.7, label=a)
            ax[row].plot(t, 3 * e[sk + a] * scale, "C%d" % i, lw=0.5, ls="--")
            ax[row].plot(t, -3 * e[sk + a] * scale, "C%d" % i, lw=0.5, ls="--")
        ax[row].set_ylabel("%s [%s]" % (name, unit))
        # the start's wide sigmas would flatten the rest: clip the axis to what follows the first 2 s (or 5 %)
        late = t >= t[0] + max(2.0, 0.05 * (t[-1] - t[0]))
        if late.any():
            v = np.concatenate([np.abs(e[k + a][late]) * scale * f for k, f in ((key, 1), (sk, 3)) for a in "xyz"])
            v = v[np.isfinite(v)]
            whole = np.concatenate([np.abs(e[k + a]) * scale * f for k, f in ((key, 1), (sk, 3)) for a in "xyz"])
            whole = whole[np.isfinite(whole)]
            if v.size and whole.size and 3 * v.max() < whole.max():
                lim = 1.5 * v.max()
                ax[row].set_ylim(-lim, lim)
                ax[row].text(0.01, 0.95, "axis clipped: the start reaches %.3g %s" % (whole.max(), unit),
                             transform=ax[row].transAxes, fontsize=7, va="top")
        ax[row].grid(alpha=0.3)
        ax[row].legend(fontsize=8, loc="upper right", ncol=3, title="dashed: ±3σ", title_fontsize=7)
    ax[-1].set_xlabel("time [s]")
    fig.suptitle("errors (ground truth [-] estimate) with ±3σ", fontsize=10)
    fig.tight_layout()
    fig.savefig(os.path.join(d, "errors.png"), dpi=80)
    plt.close(fig)
    # nees of one run (single-run 95 % bounds chi2_d(0.975): 12.83 (d=6), 9.35 (d=3))
    fig, ax = plt.subplots(figsize=(9, 3))
    for k, dd, c in (("nees_pose", 6, "C0"), ("nees_pos", 3, "C1"), ("nees_rot", 3, "C2"), ("nees_vel", 3, "C3")):
        ax.semilogy(t, np.maximum(e[k], 1e-3), c, lw=0.6, label="%s (d=%d)" % (k[5:], dd))
    ax.axhline(12.833, color="C0", ls="--", lw=0.6, label="χ²₆(0.975)")
    ax.axhline(9.348, color="C1", ls="--", lw=0.6, label="χ²₃(0.975)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("NEES")
    ax.legend(fontsize=7, ncol=6, loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(d, "nees.png"), dpi=80)
    plt.close(fig)
    # tag map: pairwise distance and relative rotation errors (paper figs 4-6)
    pairs = load(os.path.join(d, "tag_pairs.csv"))
    if pairs["a"].size:
        fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
        ax[0].scatter(pairs["distance_gt"], pairs["distance_error"] * 1e3, s=10)
        ax[0].axhline(0, color="k", lw=0.6)
        ax[0].set_xlabel("true tag-to-tag distance [m]")
        ax[0].set_ylabel("distance error [mm]")
        ax[0].set_title("tag pair displacement error (%d pairs)" % pairs["a"].size, fontsize=9)
        ax[1].scatter(pairs["distance_gt"], pairs["rotation_error_deg"], s=10, color="C1")
        ax[1].set_xlabel("true tag-to-tag distance [m]")
        ax[1].set_ylabel("relative rotation error [deg]")
        ax[1].set_title("tag pair relative rotation error", fontsize=9)
        for a in ax:
            a.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(os.path.join(d, "tags.png"), dpi=80)
        plt.close(fig)
    # tag convergence over time: distance and relative rotation error of every pair (paper figs 4-6)
    tp = os.path.join(d, "tag_pairs_over_time.csv")
    if os.path.exists(tp):
        q = load(tp)
        if q["a"].size:
            t0 = q["t_ns"][0]
            fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
            pairs_ab = sorted(set(zip(q["a"].astype(int), q["b"].astype(int))))
            for (pa, pb) in pairs_ab[:12]:
                sel = (q["a"] == pa) & (q["b"] == pb)
                tt = (q["t_ns"][sel] - t0) * 1e-9
                ax[0].plot(tt, q["distance_error"][sel] * 1e3, lw=0.8, label="tag %d - tag %d" % (pa, pb))
                ax[1].plot(tt, q["rotation_error_deg"][sel], lw=0.8)
            ax[0].axhline(0, color="k", lw=0.5)
            ax[0].set_ylabel("distance error [mm]")
            ax[0].set_title("tag-to-tag displacement error over time" +
                            (" (first 12 of %d pairs)" % len(pairs_ab) if len(pairs_ab) > 12 else ""), fontsize=9)
            ax[0].legend(fontsize=7, ncol=3, loc="upper right")
            ax[1].set_ylabel("relative rotation error [deg]")
            ax[1].set_xlabel("time since the first estimate [s]")
            for a_ in ax:
                a_.grid(alpha=0.3)
            fig.tight_layout()
            fig.savefig(os.path.join(d, "tags_over_time.png"), dpi=80)
            plt.close(fig)
    # detection-failure timeline (paper fig 11)
    if frames and os.path.exists(frames):
        f = load(frames, columns=3)
        ft = (f["t_ns"] - f["t_ns"][0]) * 1e-9 + (t[0] if False else 0)
        fig, ax = plt.subplots(2, 1, figsize=(9, 3.6), sharex=True)
        ax[0].step(ft, f["detections"], where="mid", lw=0.7, label="detections")
        ax[0].step(ft, f["updates_accepted"], where="mid", lw=0.7, label="accepted updates")
        ax[0].set_ylabel("tags per frame")
        ax[0].legend(fontsize=8, loc="upper right")
        fail = f["detections"] == 0
        ax[1].fill_between(ft, 0, fail.astype(float), step="mid", color="C3", alpha=0.7)
        ax[1].set_yticks([0, 1])
        ax[1].set_yticklabels(["ok", "no tag"])
        ax[1].set_xlabel("time since first frame [s]")
        ax[1].set_title("detection failures: %d of %d frames (%.1f %%)" % (fail.sum(), fail.size,
                                                                        100.0 * fail.sum() / max(1, fail.size)),
                        fontsize=9)
        for a in ax:
            a.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(os.path.join(d, "detections.png"), dpi=80)
        plt.close(fig)


if __name__ == "__main__":
    main()
