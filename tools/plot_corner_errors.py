#!/usr/bin/python3
"""The corner errors of a corner-noise calibration: histograms per axis with the fitted normal, and the error of
every corner of one tag over time. (`tagvio montecarlo` draws its own ANEES plot, anees.png.)

usage: /usr/bin/python3 tools/plot_corner_errors.py corner_errors.csv out.png [title]

corner_errors.csv is written by `tagvio montecarlo calibrate-noise --out DIR`
(#sequence,frame,tag_id,corner,error_u_px,error_v_px,radial_u,radial_v).
"""
import textwrap
import sys

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt


def corners(path, out, title):
    import math
    rows = [l.strip().split(",") for l in open(path) if l.strip() and not l.startswith("#")]
    seq0 = [r for r in rows if r[0] == rows[0][0]]
    fig, ax = plt.subplots(1, 3, figsize=(11, 3.2))
    for a, k, name in ((ax[0], 4, "u"), (ax[1], 5, "v")):
        e = [float(r[k]) for r in rows]
        n = len(e)
        m = sum(e) / n
        sd = math.sqrt(sum((x - m) ** 2 for x in e) / max(1, n - 1))
        lo, hi = min(e), max(e)
        a.hist(e, bins=60, density=True, alpha=0.6, label="detected - projected")
        xs = [lo + (hi - lo) * i / 200 for i in range(201)]
        a.plot(xs, [math.exp(-0.5 * ((x - m) / sd) ** 2) / (sd * math.sqrt(2 * math.pi)) for x in xs], "k-", lw=0.8,
               label="normal(%.3f, %.3f)" % (m, sd))
        a.axvline(0, color="r", lw=0.6)
        a.set_xlabel("corner error %s [px]" % name)
        a.legend(fontsize=7)
    for c in range(4):
        pts = [(int(r[1]) / 20.0, float(r[4])) for r in seq0 if int(r[3]) == c and r[2] == seq0[0][2]]
        ax[2].plot([p[0] for p in pts], [p[1] for p in pts], lw=0.6, label="corner %d" % c)
    ax[2].set_xlabel("frame / 20 Hz [s]")
    ax[2].set_ylabel("u error of tag %s [px]" % seq0[0][2])
    ax[2].legend(fontsize=7, ncol=2)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(textwrap.fill(title, 110), fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=70)


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    corners(sys.argv[1], sys.argv[2], sys.argv[3] if len(sys.argv) > 3 else "")


if __name__ == "__main__":
    main()
