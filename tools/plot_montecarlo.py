#!/usr/bin/python3
"""ANEES over time with the exact chi-square 95 % band, one panel per quantity group.

usage: /usr/bin/python3 tools/plot_montecarlo.py anees.csv out.png [title]
       /usr/bin/python3 tools/plot_montecarlo.py --corners corner_errors.csv out.png [title]
       /usr/bin/python3 tools/plot_montecarlo.py --args-on-stdin     (the arguments, one per line, on stdin once
                                                                      matplotlib has loaded; none: exit)
anees.csv is written by `tagvio montecarlo` (#quantity,dim,t_s,anees,count,band_lo,band_hi); corner_errors.csv by
`tagvio montecarlo calibrate-noise --out DIR` (#sequence,frame,tag_id,corner,error_u_px,error_v_px,radial_u,radial_v):
histograms of the corner errors per axis with the fitted normal, and the error of every corner over time.
"""
import textwrap
import sys
from collections import defaultdict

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
    if len(sys.argv) >= 4 and sys.argv[1] == "--corners":
        return corners(sys.argv[2], sys.argv[3], sys.argv[4] if len(sys.argv) > 4 else "")
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    rows = defaultdict(list)
    for line in open(sys.argv[1]):
        if line.startswith("#") or not line.strip():
            continue
        q, d, t, a, n, lo, hi = line.strip().split(",")
        rows[q].append((float(t), float(a), int(n), float(lo), float(hi), int(d)))
    title = sys.argv[3] if len(sys.argv) > 3 else ""
    tags = sorted([q for q in rows if q.startswith("tag")], key=lambda s: int(s[3:]))
    panels = [("pose", ["pose"]), ("position / orientation", ["position", "orientation"]), ("velocity", ["velocity"]),
              ("tag poses (each vs reference tag)", tags), ("NIS of tag updates", ["nis"])]
    panels = [(n, [q for q in qs if q in rows]) for n, qs in panels]
    panels = [p for p in panels if p[1]]
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.3 * len(panels)), sharex=True, squeeze=False)
    for ax, (name, qs) in zip(axes[:, 0], panels):
        for i, q in enumerate(qs):
            r = rows[q]
            t = [x[0] for x in r]
            ax.plot(t, [x[1] for x in r], lw=0.8, label=q if len(qs) <= 6 else None)
            if i == 0 or len(qs) <= 2:
                # the band of this quantity's per-step count (shaded once per panel for tags)
                ax.fill_between(t, [x[3] for x in r], [x[4] for x in r], alpha=0.2, step="mid",
                                label="95 % band" if i == 0 else None)
        d = rows[qs[0]][0][5]
        ax.axhline(d, color="k", lw=0.6, ls="--")
        ax.set_ylabel("ANEES (d=%d)" % d if name != "NIS of tag updates" else "ANIS (d=8)")
        ax.set_title(name, fontsize=9)
        peak = max(x[1] for q in qs for x in rows[q])
        if peak > 20 * d:
            # far off the band: log scale so the whole curve stays visible
            ax.set_yscale("log")
            ax.set_ylim(0.3 * d, peak * 2)
        else:
            ax.set_ylim(0, max(3.0 * d, peak * 1.05))
        ax.legend(fontsize=7, loc="upper right", ncol=4)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(textwrap.fill(title, 110), fontsize=9)
    fig.tight_layout()
    fig.savefig(sys.argv[2], dpi=80)


if __name__ == "__main__":
    if sys.argv[1:] == ["--args-on-stdin"]:
        # started ahead by `tagvio montecarlo` (matplotlib is loaded by now): the arguments arrive when the data does
        args = sys.stdin.read().splitlines()
        if not args:
            sys.exit(0)
        sys.argv = sys.argv[:1] + args
    main()
