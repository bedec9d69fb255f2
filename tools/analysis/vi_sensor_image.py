#!/usr/bin/env python3
"""Image-formation parameters of one 8-bit grayscale image of a Kalibr AprilGrid (real VI-Sensor frame or a render).

    /usr/bin/python3 tools/analysis/vi_sensor_image.py IMAGE.png [--spacing 0.3] [--pp 367.215 248.375]

Needs numpy, scipy and Pillow (cv2 is used to read the image only if importable). Everything is found from the image:
tags = dark blobs with white holes whose neighbours sit one pitch (= side*(1+spacing)) away; gap = white strip between
two neighbouring tags, square = the black corner square beside that gap (both spacing*tag wide on the board).
 levels   black / white: board pixels below / above the geometric mid level T*, >= 3 px from the other class.
 T*       the level at which gap width == square width (their design widths are equal, so with a symmetric PSF and a
          linear response T* = (B+W)/2 at the true edge): W_eff = 2T*-B is the paper level even where it is clipped.
 vignet.  V(r) = V0(1 + a2 rho^2 + a4 rho^4), rho = |x - pp| / r_max (r_max = farthest image corner), least squares on
          the black interior pixels and on the per-gap W_eff; '+plane' adds a linear illumination gradient.
 noise    5x5 plane-fit residual variance RSS/22 per window (chi2 median corrected); black/white interiors, and the
          25% quantile per 16-DN bin of flat scene windows; sigma^2 = read^2 + gain*S fitted to the bins.
          Row/column pattern: mean over flat pixels of I - (upper+lower)/2 (resp. left+right) per row, noise removed.
 ESF      per tag edge beside a gap, all pixels within +-0.3 pitch along it: I = min(255, B + (W-B)*Phi((u-u0-k t)/s))
          with W = the local W_eff when the edge's white side is clipped (else free); s includes the 1-px pixel box,
          s_optics = sqrt(s^2 - 1/12).
 response (T*-B)/(W-B) at unclipped gaps: 0.5 for a linear sensor, > 0.5 for a concave (gamma < 1) curve; read low
          by ~0.04 for sharp edges (a 1/2.2 gamma on 45..230 DN, sigma 0.4 px: 0.565 measured vs 0.61 exact).
 other    histogram missing codes / even-odd comb (LUTs), 8x8 block-edge steps (JPEG), isolated hot/dead pixels.
Validated on synthetic boards (tmp renders, Gaussian optics + pixel box, Poisson-Gaussian noise): optics sigma 0.45 ->
0.453, W 280 clipped -> W_eff 279.6, read 0.70 / gain 0.018 -> 0.70 / 0.0176.
"""
import argparse, os, sys
try:
    import numpy as np
    from scipy import ndimage as ndi
    from scipy.optimize import least_squares
    from scipy.spatial import ConvexHull, Delaunay
    from scipy.special import ndtr
    from scipy.stats import chi2
except ImportError as e:
    sys.exit('error: %s; needs numpy and scipy (Debian: /usr/bin/python3 has them)' % e)

P = lambda v, q: np.percentile(v, q) if len(v) else np.full(np.shape(q), np.nan)
row = lambda name, val, note='': print('%-34s %-40s %s' % (name, val, note))
fmt = lambda v, f='%.1f': ' '.join(f % x for x in np.atleast_1d(v))


def load(path):
    if not os.path.isfile(path):
        sys.exit('error: no such image file: %s' % path)
    try:
        import cv2
        img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    except ImportError:
        from PIL import Image
        img = np.array(Image.open(path))
    if img is None or img.ndim != 2 or img.dtype != np.uint8:
        sys.exit('error: %s is not an 8-bit single-channel image' % path)
    return img.astype(float)


def find_tags(a, spacing):
    """Tag blobs (filled area, centroid) for the threshold/opening that gives the most lattice-consistent tags."""
    lo, hi = np.percentile(a, [2, 98]); best = np.zeros((0, 3))
    for f in (0.25, 0.35, 0.45, 0.55):
        for op in (0, 1, 2):
            d = a < lo + f * (hi - lo)
            if op:
                d = ndi.binary_opening(d, structure=np.add.outer(np.arange(-op, op + 1)**2, np.arange(-op, op + 1)**2) <= op * op + op)
            lab, _ = ndi.label(d); c = []
            for i, sl in enumerate(ndi.find_objects(lab)):
                m = lab[sl] == i + 1; fl = ndi.binary_fill_holes(m); A = fl.sum()
                if A < 64 or (A - m.sum()) / A < 0.05 or (A - m.sum()) / A > 0.7: continue
                ys, xs = np.nonzero(fl); pts = np.c_[xs, ys]
                pts = np.r_[pts + [-.5, -.5], pts + [.5, -.5], pts + [-.5, .5], pts + [.5, .5]]
                if A / ConvexHull(pts).volume > 0.85: c.append((A, xs.mean() + sl[1].start, ys.mean() + sl[0].start))
            c = np.array(c).reshape(-1, 3)
            if len(c) < 2: continue
            pitch = np.sqrt(c[:, 0]) * (1 + spacing); D = np.hypot(*(c[:, None, 1:] - c[None, :, 1:]).T).T
            ok = ((D > 0.75 * pitch[:, None]) & (D < 1.3 * pitch[:, None])).any(1)
            if ok.sum() > len(best): best = c[ok]
    return best


def crossings_width(s, p, T, white):
    """Width of the run (p >= T if white else p < T) through the profile centre, linearly interpolated; nan if open."""
    w = (p >= T) if white else (p < T); c = len(s) // 2
    if not w[c]: return np.nan
    k0 = c - np.argmin(w[c::-1]) + 1 if not w[:c + 1].all() else 0
    k1 = c + np.argmin(w[c:]) - 1 if not w[c:].all() else len(s) - 1
    if k0 == 0 or k1 == len(s) - 1: return np.nan
    x = lambda i, j: s[i] + (T - p[i]) / (p[j] - p[i]) * (s[j] - s[i])
    return x(k1, k1 + 1) - x(k0 - 1, k0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('image'); ap.add_argument('--spacing', type=float, default=0.3, help='tag spacing / tag size')
    ap.add_argument('--pp', type=float, nargs=2, default=[367.215, 248.375], help='principal point cx cy [px]')
    args = ap.parse_args(); np.seterr(all='ignore'); import warnings; warnings.simplefilter('ignore')
    a = load(args.image); H, W = a.shape; yy, xx = np.mgrid[0:H, 0:W]; sp = args.spacing
    print('image %s  %dx%d' % (args.image, W, H))
    row('whole image min / max [DN]', '%d / %d' % (a.min(), a.max()),
        'pixels at 0: %d, at 255: %d (%.2f%%)' % ((a == 0).sum(), (a == 255).sum(), 100 * (a == 255).mean()))
    row('whole image percentiles 0.1/1/50/99/99.9', fmt(P(a.ravel(), [0.1, 1, 50, 99, 99.9]), '%.0f'))

    tags = find_tags(a, sp)
    if len(tags) < 4: sys.exit('error: fewer than 4 AprilGrid tags found (%d)' % len(tags))
    C = tags[:, 1:]; side = np.sqrt(tags[:, 0]); pitch = np.median(side) * (1 + sp)
    D = np.hypot(*(C[:, None] - C[None]).T).T; nb = (D > 0.75 * pitch) & (D < 1.3 * pitch)
    pairs = [(i, j) for i, j in zip(*np.nonzero(np.triu(nb)))]
    cen = C.mean(0); V = C[ConvexHull(C).vertices]; rad = np.linalg.norm(V - cen, axis=1)
    V = cen + (V - cen) * (1 + (0.5 + 0.45) * np.median(side) / rad)[:, None]
    board = Delaunay(V).find_simplex(np.c_[xx.ravel(), yy.ravel()]).reshape(H, W) >= 0
    row('tags / neighbour pairs / pitch', '%d / %d / %.1f px' % (len(C), len(pairs), pitch), 'board %d px' % board.sum())

    # ---- geometric mid level T*: gap (white) width == corner square (black) width
    prof = lambda Pt, e, half, wid: np.mean([ndi.map_coordinates(a, [(Pt[1] + s_ * e[1] - o * e[0]), (Pt[0] + s_ * e[0] + o * e[1])], order=1)
                                              for s_ in [np.arange(-half, half, 0.05)] for o in np.linspace(-wid, wid, 7)], 0)
    Ts = np.arange(max(a[board].min() + 5, 20), 254.5, 1.0); recs = []
    for i, j in pairs:
        p, q = C[i], C[j]; L = np.linalg.norm(q - p); e = (q - p) / L; mid = (p + q) / 2; s = np.arange(-0.3 * L, 0.3 * L, 0.05)
        pg = prof(mid, e, 0.3 * L, 0.1 * L); dd = []
        for k in np.nonzero(nb[i])[0]:
            v = C[k] - p
            if abs(np.dot(v, e)) > 0.5 * np.linalg.norm(v) * 1.0 or k == j: continue
            psq = prof(mid + v / 2, e, 0.3 * L, 0.08 * L)
            if psq[len(s) // 2] < pg.max() - 0.5 * (pg.max() - pg.min()):
                dd.append([crossings_width(s, pg, T, True) - crossings_width(s, psq, T, False) for T in Ts])
        if not dd: continue
        dd = np.nanmean(dd, 0); k = np.nonzero((dd[:-1] > 0) & (dd[1:] <= 0))[0]
        Tst = Ts[k[0]] + dd[k[0]] / (dd[k[0]] - dd[k[0] + 1]) if len(k) else np.nan
        recs.append([i, j, mid[0], mid[1], L, Tst, pg.max()])
    recs = np.array(recs).reshape(-1, 7)
    Tstar = np.nanmedian(recs[:, 5]) if np.isfinite(recs[:, 5]).any() else np.nan
    thr = Tstar if np.isfinite(Tstar) else 0.5 * (P(a[board], 5) + P(a[board], 95))

    # ---- black / white levels
    blk, wht = board & (a < thr), board & (a >= thr)
    db, dw = ndi.distance_transform_edt(blk), ndi.distance_transform_edt(wht); bi, wi = db >= 3, dw >= 3
    B0 = np.median(a[bi]); q = [1, 5, 25, 50, 75, 95, 99]
    row('black interior p1/5/25/50/75/95/99', fmt(P(a[bi], q), '%.0f'), 'n=%d, >=3 px from white' % bi.sum())
    row('white interior p1/5/25/50/75/95/99', fmt(P(a[wi], q), '%.0f'), 'n=%d, %.1f%% at 255' % (wi.sum(), 100 * (a[wi] == 255).mean()))
    row('black median vs dist 1/2/3/4/5+ px', fmt([np.median(a[(db >= d) & (db < (d + 1 if d < 5 else 99))]) for d in range(1, 6)]), 'halo/flare into black')
    Bloc = np.array([np.median(a[bi & (np.hypot(xx - r[2], yy - r[3]) < r[4])]) for r in recs]) if len(recs) else np.zeros(0)
    Weff = 2 * recs[:, 5] - Bloc
    row('geometric mid level T* med (IQR)', '%.1f (%.1f..%.1f) DN' % (Tstar, *P(recs[:, 5][np.isfinite(recs[:, 5])], [25, 75])),
        '%d of %d gaps; linear: T*=(B+W)/2' % (np.isfinite(recs[:, 5]).sum(), len(recs)))
    row('paper level W_eff=2T*-B med (p5..p95)', '%.1f (%.1f..%.1f) DN' % (np.nanmedian(Weff), *P(Weff[np.isfinite(Weff)], [5, 95])),
        '> 255 = clipped white')
    row('contrast W_eff/B (255/B)', '%.2f (%.2f)' % (np.nanmedian(Weff) / B0, 255 / B0),
        'B/W_eff per gap p5/50/95 %s (constant = no veiling flare)' % fmt(P((Bloc / Weff)[np.isfinite(Weff)], [5, 50, 95]), '%.3f'))
    unc = np.isfinite(recs[:, 5]) & (recs[:, 6] < 250)
    mr = (recs[unc, 5] - Bloc[unc]) / (recs[unc, 6] - Bloc[unc])
    row('response: (T*-B)/(Wgap-B) unclipped', '%.3f (IQR %.3f..%.3f)' % (np.median(mr), *P(mr, [25, 75])) if unc.any() else 'n/a',
        '%d gaps with gap max < 250; linear=0.5' % unc.sum())

    # ---- vignetting / illumination
    rmax = np.max(np.hypot(np.array([0, W - 1, 0, W - 1]) - args.pp[0], np.array([0, 0, H - 1, H - 1]) - args.pp[1]))
    rho = lambda x, y: np.hypot(x - args.pp[0], y - args.pp[1]) / rmax
    bx, by = xx[board], yy[board]; corners = [np.argmin(bx + by), np.argmin(-bx + by), np.argmax(bx + by), np.argmax(-bx + by)]
    rc = rho(bx[corners], by[corners])

    def vfit(x, y, v, name):
        ok = np.isfinite(v); x, y, v = x[ok], y[ok], v[ok]; r2 = rho(x, y)**2; X, Y, one = (x - W / 2) / rmax, (y - H / 2) / rmax, np.ones(len(v))
        fit = lambda M: (lambda c: (c / c[0], np.std(v - M @ c), c[0]))(np.linalg.lstsq(M, v, rcond=None)[0])
        (c, e, v0), (cp, ep, _), (_, e1, _), (_, e0, _) = fit(np.c_[one, r2, r2**2]), fit(np.c_[one, r2, X, Y]), fit(np.c_[one, X, Y]), fit(one[:, None])
        row(name + ' radial', 'V0 %.1f a2 %+.3f a4 %+.3f' % (v0, c[1], c[2]), 'V(board corners)/V0 %s; rho %.2f..%.2f' % (
            fmt(1 + c[1] * rc**2 + c[2] * rc**4, '%.3f'), np.sqrt(r2.min()), np.sqrt(r2.max())))
        row(name + ' a2+plane', 'a2 %+.3f gx %+.3f gy %+.3f' % tuple(cp[1:]), 'rho=0.5: %.3f; rms const/plane/radial/a2+plane %.1f/%.1f/%.1f/%.1f' % (
            1 + cp[1] / 4, e0, e1, e, ep))
    vfit(xx[bi], yy[bi], a[bi], 'vignet. black')
    if np.isfinite(Weff).sum() >= 6: vfit(recs[:, 2], recs[:, 3], Weff, 'vignet. W_eff per gap')
    wu = wi & (a < 255)
    if wu.sum() > 0.5 * wi.sum(): vfit(xx[wu], yy[wu], a[wu], 'vignet. white (unclipped)')

    # ---- noise: 5x5 plane-fit residual variance per window
    k5 = np.ones((5, 5)); xk = np.tile(np.arange(-2, 3), (5, 1))
    S1 = ndi.correlate(a, k5, mode='reflect'); S2 = ndi.correlate(a * a, k5, mode='reflect')
    Sx = ndi.correlate(a, xk, mode='reflect'); Sy = ndi.correlate(a, xk.T, mode='reflect')
    var = np.maximum(S2 - S1**2 / 25 - Sx**2 / 50 - Sy**2 / 50, 0) / 22; mean = S1 / 25
    nclip = ndi.correlate(((a >= 255) | (a <= 0)).astype(float), k5, mode='constant')
    cf = chi2.median(22) / 22; q25 = chi2.ppf(0.25, 22) / 22

    def sig(m):
        m = m & (nclip == 0)
        return (np.sqrt(np.median(var[m]) / cf), np.median(mean[m]), m.sum()) if m.sum() > 50 else (np.nan, np.nan, m.sum())
    sb, sw = sig(db >= 4.5), sig(dw >= 4.5)
    row('noise sigma black interior', '%.2f DN at %.1f DN' % sb[:2], 'n=%d windows (quant. corr. %.2f)' % (sb[2], np.sqrt(max(sb[0]**2 - 1 / 12, 0))))
    row('noise sigma white interior', '%.2f DN at %.1f DN' % sw[:2] if np.isfinite(sw[0]) else 'n/a: white clipped',
        'n=%d unclipped windows' % sw[2])
    g = np.hypot(ndi.gaussian_filter(a, 2, order=(0, 1)), ndi.gaussian_filter(a, 2, order=(1, 0)))
    flat = (g < 1.0) & (nclip == 0); bins = []
    for lo in range(0, 256, 16):
        m = flat & (mean >= lo) & (mean < lo + 16)
        if m.sum() >= 200: bins.append((np.median(mean[m]), np.percentile(var[m], 25) / q25, m.sum()))
    bins = np.array(bins).reshape(-1, 3)
    row('noise vs level (flat scene, q25)', ' '.join('%.0f:%.2f' % (s_, np.sqrt(v)) for s_, v, _ in bins), 'level:sigma [DN]')
    fits = [('board black+white', np.array([[sb[1], sb[0]**2, 1], [sw[1], sw[0]**2, 1]]))] if np.isfinite(sw[0]) else []
    fits += [('flat scene bins', bins)] if len(bins) >= 2 else []
    for name, pts in fits:
        c = np.linalg.lstsq(np.c_[np.ones(len(pts)), pts[:, 0]], pts[:, 1], rcond=None)[0]
        row('sigma^2=read^2+gain*S, ' + name, 'read %.2f DN, gain %.4f DN/DN' % (np.sqrt(max(c[0], 0)), c[1]),
            'S from 0 DN; read w/o 1/12 quantisation %.2f' % np.sqrt(max(c[0] - 1 / 12, 0)))
    fm = flat & (g < 0.5); fm[:2] = fm[-2:] = fm[:, :2] = fm[:, -2:] = False   # no wrap-around of np.roll
    for name, hp, ax in (('row', a - 0.5 * (np.roll(a, 1, 0) + np.roll(a, -1, 0)), 1), ('column', a - 0.5 * (np.roll(a, 1, 1) + np.roll(a, -1, 1)), 0)):
        n = fm.sum(ax); mm = np.where(n > 30, (hp * fm).sum(ax) / np.maximum(n, 1), np.nan); ok = np.isfinite(mm)
        ex = np.nanvar(mm) - np.mean(np.var(hp[fm]) / n[ok])   # offsets d: var(mean hp) = 1.5 d^2 + var(hp)/n
        row('%s pattern sigma' % name, '%.3f DN' % np.sqrt(max(ex / 1.5, 0)), '%d %ss, std of %s means %.3f, noise part %.3f' % (
            ok.sum(), name, name, np.nanstd(mm), np.sqrt(np.mean(np.var(hp[fm]) / n[ok]))))

    # ---- ESF: per tag edge beside a gap, pixel scatter (no resampling)
    Wg = np.nanmedian(Weff) if np.isfinite(Weff).any() else 255.0; out = []
    for r, Wl in zip(recs, Weff):
        i, j, L = int(r[0]), int(r[1]), r[4]; e = (C[j] - C[i]) / L; Wl = Wl if np.isfinite(Wl) else Wg
        for Pt, E in ((C[i], e), (C[j], -e)):
            d = np.c_[xx.ravel() - Pt[0], yy.ravel() - Pt[1]]; u = d @ E - L * 0.5 / (1 + sp); t = d @ [-E[1], E[0]]
            m = (np.abs(t) < 0.3 * L) & (u > -4.5) & (u < 0.45 * L * sp / (1 + sp)); u, t, v = u[m], t[m], a.ravel()[m]
            if len(v) < 30: continue
            free = (v >= 254.5).mean() < 0.02
            for Wx in ((None,) if free else (Wl, 255.0)):
                f = (lambda p_: np.minimum(255, p_[0] + (p_[4] - p_[0]) * ndtr((u - p_[1] - p_[2] * t) / p_[3])) - v) if Wx is None else \
                    (lambda p_, Wx=Wx: np.minimum(255, p_[0] + (Wx - p_[0]) * ndtr((u - p_[1] - p_[2] * t) / p_[3])) - v)
                p0 = [np.percentile(v, 5), 0, 0, 0.7] + ([np.percentile(v, 95)] if Wx is None else [])
                lb, ub = [0, -3, -.3, .1] + ([0] if Wx is None else []), [254, 3, .3, 5] + ([2000] if Wx is None else [])
                res = least_squares(f, p0, bounds=(lb, ub))
                out.append((abs(E[0]) > abs(E[1]), Wx is None or Wx != 255.0, res.x[3], np.sqrt(np.mean(res.fun**2)), free))
    out = np.array(out).reshape(-1, 5); main_ = out[out[:, 1] == 1]
    for name, m in (('all', np.ones(len(main_), bool)), ('profile along x', main_[:, 0] == 1), ('profile along y', main_[:, 0] == 0)):
        s_ = main_[m, 2]
        if len(s_): row('ESF sigma total, %s' % name, 'med %.3f IQR %.3f..%.3f px' % (np.median(s_), *P(s_, [25, 75])),
                        'n=%d; optics sqrt(s^2-1/12) = %.3f' % (len(s_), np.sqrt(max(np.median(s_)**2 - 1 / 12, 0))))
    fr = out[out[:, 4] == 1, 2]
    if len(fr): row('ESF sigma, unclipped edges (W free)', 'med %.3f IQR %.3f..%.3f px' % (np.median(fr), *P(fr, [25, 75])), 'n=%d, independent of W_eff' % len(fr))
    alt = out[out[:, 1] == 0, 2]
    if len(alt): row('ESF sigma if W=255 assumed', 'med %.3f IQR %.3f..%.3f px' % (np.median(alt), *P(alt, [25, 75])), 'sensitivity to clipping')
    row('ESF fit rms residual', '%.2f DN' % np.median(main_[:, 3]))

    # ---- other: histogram codes, JPEG blockiness, hot / dead pixels
    h = np.bincount(a.astype(int).ravel(), minlength=256); lo_, hi_ = int(P(a.ravel(), 0.5)), int(P(a.ravel(), 99.5))
    lo_, hi_ = max(lo_, 1), min(hi_, 254) - (min(hi_, 254) - max(lo_, 1) + 1) % 2
    row('missing codes in p0.5..p99.5', '%d of %d' % ((h[lo_:hi_ + 1] == 0).sum(), hi_ - lo_ + 1),
        'even/odd count ratio %.3f (codes %d..%d; 1 = no comb)' % (h[lo_:hi_ + 1:2].sum() / h[lo_ + 1:hi_ + 1:2].sum(), lo_, hi_))
    dx, dy = np.abs(np.diff(a, axis=1)), np.abs(np.diff(a, axis=0))
    bl = [dx[:, 7::8].mean() / dx.mean(), dy[7::8].mean() / dy.mean()]
    row('8x8 blockiness (x, y)', fmt(bl, '%.3f'), '~1.0 = no JPEG block edges')
    ring = np.ones((3, 3), bool); ring[1, 1] = False; thr_h = max(20, 8 * (sb[0] if np.isfinite(sb[0]) else 1))
    mx, mn = ndi.maximum_filter(a, footprint=ring, mode='nearest'), ndi.minimum_filter(a, footprint=ring, mode='nearest')
    hot, dead = (a > mx + thr_h) & (mx - mn < thr_h / 2), (a < mn - thr_h) & (mx - mn < thr_h / 2)
    row('hot / dead pixels', '%d / %d' % (hot.sum(), dead.sum()), '> %.0f DN beyond 8 neighbours that agree within half of it' % thr_h)
    if 0 < hot.sum() <= 5: row('  hot at (x,y)', ' '.join('(%d,%d)' % (x_, y_) for y_, x_ in zip(*np.nonzero(hot))))


if __name__ == '__main__':
    main()
