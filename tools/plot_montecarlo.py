#!/usr/bin/python3
"""ANEES over time with the exact chi-square 95 % band, one panel per quantity group.

usage: /usr/bin/python3 tools/plot_montecarlo.py anees.csv out.png [title]
anees.csv is written by `tagvio montecarlo` (#quantity,dim,t_s,anees,count,band_lo,band_hi).
"""
import sys
from collections import defaultdict

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt


def main():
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
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(sys.argv[2], dpi=80)


if __name__ == "__main__":
    main()
