#!/usr/bin/env python3
"""Tracer location and linking: granmri against trackpy, and the speed-accuracy tables.

    python benchmarks/bench_tracers.py [--quick] [--location-only] [--no-table-file] [--paper-rms-sets N]

Prints, on synthetic data of known truth, and writes to docs/mri-speed-accuracy.md:

1. location on 2-D images of the spot families of issue 12 (Gaussian spots of sigma
   1-3 px, discs of 3-15 px through a PSF, ellipses of aspect 1-1.5 at random
   orientation, on flat and +-30 % backgrounds, bright and dark (invert=True), and the
   renderer's paper seeds) at SNR 3/5/10/20/50, and trackpy.artificial.draw_spots
   images at noise 400/1200/2400: radial RMS position error, detection fraction,
   false detections, the sub-pixel bias and the time per image --
   granmri.tracers.locate with no setting against trackpy.locate at its best
   (diameter swept over odd values, minmass tuned on the truth for <= 1 % false
   detections), timed on the same images after warm-up;
1b. the cost and gain of each refinement step of locate;
2. linking at the paper's density and 16 px (2.5 mm) steps on the same 3-D tracer
   tables: wrong links, missed links, links to strangers for tracers leaving the
   field of view, time -- granmri.tracers.link against trackpy.link with
   NearestVelocityPredict, without and with an oracle initial velocity field;
3. the speed-accuracy table of our own settings (heights, linking, binning);
4. the full-height series of 20 scans at the paper's acquisition, analysed end to
   end (time, RMS of D against the truth field);
5. end to end against image quality.

``--paper-rms-sets N`` runs only the noise study of the paper seeds' position RMS at
SNR 5 against trackpy's (N sets of 2 images; printed): the basis of the position bar's
paired rule.  ``--location-only`` runs 1 and 1b (about 5 minutes) and replaces only their sections
of the table file.  The machine is shared (2 cores, other engineers' jobs running), so
timings are pessimistic; location times are CPU times (time.process_time), the best of 5
runs per image, with the wall times beside them, and ratios are taken in one run on the
same inputs.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree
from scipy.special import erf
from scipy.stats import chisquare

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from data_synthetic.mri import add_rician_noise, draw_tracers, render_series  # noqa: E402
from granmri.fields import field_rms_difference, make_field  # noqa: E402
from granmri.tracers import PAPER_DIAMETER_PX, link, locate, locate_scan  # noqa: E402

PX = 0.156
PSF_PX = 0.1 / PX
SHAPE = (263, 256)

try:
    import trackpy as tp

    tp.quiet()
    TRACKPY = f"trackpy {tp.__version__}"
except Exception as exc:  # pragma: no cover - reported in the output
    tp = None
    TRACKPY = f"trackpy failed to import ({exc}); peer: scipy centre of mass + cKDTree nearest neighbour"


def isolated_image(rng, n=220, sep=9.0, margin=8.0, snr=10.0, shape=SHAPE):
    """The renderer's isolated paper seeds (0.75 mm at 0.156 mm/px, PSF 0.1 mm) with Rician noise, peak / sigma = snr."""
    cand = rng.uniform(margin, np.array(shape) - margin, (6 * n, 2))
    tree_pts = []
    for p in cand:
        if not tree_pts or np.min(np.sum((np.asarray(tree_pts) - p) ** 2, axis=1)) > sep * sep:
            tree_pts.append(p)
        if len(tree_pts) == n:
            break
    pts = np.asarray(tree_pts)
    clean = draw_tracers(shape, pts[:, 0], pts[:, 1], 0.5 * PAPER_DIAMETER_PX, 1.0, psf_sigma_px=PSF_PX)
    peak = 1.0 - np.exp(-(0.5 * PAPER_DIAMETER_PX) ** 2 / (2 * PSF_PX ** 2))
    return add_rician_noise(clean, peak / snr, rng), pts[:, 0], pts[:, 1]


# ---------------------------------------------------------------------------------------
# 1. location: the spot families of issue 12 and trackpy.artificial images
# ---------------------------------------------------------------------------------------

FAMILIES = {  # name: (kind, size px: Gaussian sigma or disc / ellipse mean diameter, PSF sigma px, background, invert)
    "Gaussian sigma 1": ("gauss", 1.0, 0.0, "flat", False),
    "Gaussian sigma 2": ("gauss", 2.0, 0.0, "flat", False),
    "Gaussian sigma 3": ("gauss", 3.0, 0.0, "flat", False),
    "disc d 3 + PSF": ("disc", 3.0, 0.64, "flat", False),
    "disc d 7 + PSF": ("disc", 7.0, 0.64, "flat", False),
    "disc d 15 + PSF": ("disc", 15.0, 0.64, "flat", False),
    "ellipse d 6, aspect 1-1.5 + PSF": ("ellipse", 6.0, 0.64, "flat", False),
    "ellipse, +-30 % background": ("ellipse", 6.0, 0.64, "varying", False),
    "ellipse, dark on +-30 % bright (invert)": ("ellipse", 6.0, 0.64, "varying", True),
    "Gaussian sigma 2, dark on +-30 % bright (invert)": ("gauss", 2.0, 0.0, "varying", True),
    "paper seeds (renderer, Rician)": ("paper", PAPER_DIAMETER_PX, PSF_PX, "flat", False),
}


def _extent(kind, size, psf):
    if kind == "gauss":
        return 3.0 * size
    return 0.5 * size * (1.25 if kind == "ellipse" else 1.0) + 3.0 * psf


def _positions(rng, shape, sep, margin, n_max=400):
    pts = np.empty((0, 2))
    for p in rng.uniform(margin, np.array(shape) - margin, (30 * n_max, 2)):
        if len(pts) == 0 or np.min(np.sum((pts - p) ** 2, axis=1)) > sep * sep:
            pts = np.vstack([pts, p])
        if len(pts) >= n_max:
            break
    return pts


def family_image(rng, family, snr, shape=(256, 256), oversample=4):
    """One image of a spot family of issue 12 and its truth (rows, cols).

    Spots are drawn on a 4x finer grid (Gaussians analytically; discs and ellipses as
    anti-aliased sharp shapes blurred by the PSF there) and averaged over each pixel;
    random positions, at least two spot extents apart.  Background 0.3 (flat) or a coil
    sensitivity of +-30 % multiplying background and spots; ``invert``: dark spots of
    depth 1 on a background of 2.  Gaussian noise of sigma 1 / snr (SNR = the drawn
    spot's peak contrast over the noise).  The paper family is the renderer's
    (draw_tracers + Rician noise, peak / sigma = snr).
    """
    kind, size, psf, bgkind, invert = FAMILIES[family]
    if kind == "paper":
        img, r, c = isolated_image(rng, snr=snr, shape=shape)
        return img, r, c
    ext = _extent(kind, size, psf)
    pts = _positions(rng, shape, max(12.0, 2.0 * ext + 4.0), ext + 5.0)
    H, W = shape
    k = int(oversample)
    fine = np.zeros((H * k, W * k), np.float32)
    f = (np.arange(k) + 0.5) / k - 0.5
    box = int(np.ceil(ext + 2))
    for py, px in pts:
        rb, cb = int(round(py)), int(round(px))
        ys = ((rb + np.arange(-box, box + 1))[:, None] + f[None, :]).ravel() - py
        xs = ((cb + np.arange(-box, box + 1))[:, None] + f[None, :]).ravel() - px
        Y, X = np.meshgrid(ys, xs, indexing="ij")
        if kind == "gauss":
            v = np.exp(-0.5 * (Y * Y + X * X) / size ** 2)
        else:
            if kind == "disc":
                a = b = 0.5 * size
                th = 0.0
            else:
                asp = rng.uniform(1.0, 1.5)
                a, b = 0.5 * size * np.sqrt(asp), 0.5 * size / np.sqrt(asp)
                th = rng.uniform(0, np.pi)
            u = np.cos(th) * X + np.sin(th) * Y
            w = -np.sin(th) * X + np.cos(th) * Y
            q = np.sqrt((u / a) ** 2 + (w / b) ** 2)
            g = np.sqrt((u / a ** 2) ** 2 + (w / b ** 2) ** 2) / np.maximum(q, 1e-9)
            v = np.clip(0.5 - (q - 1.0) / np.maximum(g, 1e-9) * k, 0.0, 1.0)  # anti-aliased edge
        r0, c0 = (rb - box) * k, (cb - box) * k
        fine[r0:r0 + v.shape[0], c0:c0 + v.shape[1]] += v.astype(np.float32)
    if psf > 0:
        from scipy import ndimage

        fine = ndimage.gaussian_filter(fine, psf * k, mode="constant")
    img = fine.reshape(H, k, W, k).mean(axis=(1, 3)).astype(np.float64)
    if bgkind == "varying":
        yy, xx = np.mgrid[0:H, 0:W]
        ph = rng.uniform(0, 2 * np.pi, 2)
        sens = 1.0 + 0.3 * np.sin(2 * np.pi * xx / (1.3 * W) + ph[0]) * np.cos(2 * np.pi * yy / (1.7 * H) + ph[1])
    else:
        sens = 1.0
    img = sens * ((2.0 - img) if invert else (0.3 + img))
    return img + rng.normal(0.0, 1.0 / snr, shape), pts[:, 0], pts[:, 1]


def artificial_image(rng, noise, n=120, shape=(256, 256), sep=14.0):
    """trackpy.artificial.draw_spots: 120 Gaussian spots of size 1.6 px at least 14 px
    apart, 12-bit, uniform noise up to ``noise`` (the peer's own generator)."""
    from trackpy.artificial import draw_spots

    pts = _positions(rng, shape, sep, 8.0, n_max=n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        img = draw_spots(shape, pts, 1.6, noise_level=int(noise), bitdepth=12)
    return img.astype(np.float64), pts[:, 0], pts[:, 1]


def _match(x, y, rows, cols, tol):
    d, i = cKDTree(np.column_stack([rows, cols])).query(np.column_stack([y, x]))
    ok = d < tol
    return d, i, ok


def score(df, rows, cols, tol=2.0):
    """RMS radial error (px), found fraction, false detections, mean error (y, x), the
    true fractional positions and errors of the matched spots, and ``e2``: per true spot
    the squared radial error of its nearest matched detection (nan: not found), the
    input of the paired comparison (:func:`paired_rms`)."""
    e2 = np.full(rows.size, np.nan)
    if len(df) == 0:
        return dict(rms=np.nan, found=0.0, false=0, ey=np.zeros(0), ex=np.zeros(0), fr=np.zeros(0), e2=e2)
    x, y = df["x_px"].to_numpy(), df["y_px"].to_numpy()
    d, i, ok = _match(x, y, rows, cols, tol)
    uniq = np.unique(i[ok]).size
    for k in np.argsort(-d[ok]):  # the nearest detection of each true spot written last
        e2[i[ok][k]] = d[ok][k] ** 2
    return dict(rms=float(np.sqrt(np.mean(d[ok] ** 2))), found=uniq / rows.size, false=int((~ok).sum()),
                ey=y[ok] - rows[i[ok]], ex=x[ok] - cols[i[ok]], fr=np.r_[cols[i[ok]] % 1, rows[i[ok]] % 1], e2=e2)


def rms_se(e2):
    """Standard error of an RMS error sqrt(mean e2) over independent spots (delta method:
    sd(e2) / (2 RMS sqrt(n))), px."""
    e2 = np.asarray(e2, float)
    e2 = e2[np.isfinite(e2)]
    if e2.size < 3:
        return np.nan
    return float(e2.std(ddof=1) / (2.0 * np.sqrt(e2.mean()) * np.sqrt(e2.size)))


def paired_rms(e2_ours, e2_peer):
    """The two RMS errors on the same spots (the true spots both found) and the standard
    error of their difference: (ours, peer, se of ours - peer, n).  The difference of the
    means of e2 over the common spots, divided by the sum of the two RMS (delta method):
    the spots' own difficulty is common to both and cancels."""
    a, b = np.asarray(e2_ours, float), np.asarray(e2_peer, float)
    both = np.isfinite(a) & np.isfinite(b)
    n = int(both.sum())
    if n < 3:
        return np.nan, np.nan, np.nan, n
    ra, rb = float(np.sqrt(a[both].mean())), float(np.sqrt(b[both].mean()))
    d = a[both] - b[both]
    return ra, rb, float(d.std(ddof=1) / np.sqrt(n) / (ra + rb)), n


def trackpy_locate(img, diameter=9, minmass=0.0, invert=False):
    """trackpy.locate (its band-pass and iterative centroid, numba engine) with a given
    odd diameter and minmass."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = tp.locate(img, int(diameter), minmass=minmass, invert=invert, engine="numba")
    return pd.DataFrame({"x_px": f["x"].to_numpy(), "y_px": f["y"].to_numpy(), "mass": f["mass"].to_numpy()})


def trackpy_best(imgs, diameters, invert=False, tol=2.0):
    """trackpy at its best on images of known truth: for each odd diameter the lowest
    minmass with at most 1 % false detections (over all images; the detection is then
    the largest it can be), and the diameter of the smallest RMS error."""
    best = None
    max_found = 0.0
    for dia in diameters:
        feats = [trackpy_locate(im, dia, 0.0, invert) for im, _, _ in imgs]
        mass = np.concatenate([f["mass"].to_numpy() for f in feats]) if feats else np.zeros(0)
        true_n = sum(r.size for _, r, _ in imgs)
        if mass.size == 0:
            continue
        # false flags, by image
        flags = []
        for f, (_, r, c) in zip(feats, imgs):
            d, i, ok = _match(f["x_px"].to_numpy(), f["y_px"].to_numpy(), r, c, tol)
            flags.append(~ok)
        false = np.concatenate(flags)
        order = np.argsort(-mass, kind="stable")
        cum_false = np.cumsum(false[order])
        allowed = np.nonzero(cum_false <= 0.01 * true_n)[0]
        mm = float(mass[order][allowed[-1]]) if allowed.size else float(mass.max()) + 1.0
        sc = [score(f[f["mass"] >= mm], r, c, tol) for f, (_, r, c) in zip(feats, imgs)]
        e2 = np.concatenate([s["ey"] ** 2 + s["ex"] ** 2 for s in sc])
        res = dict(diameter=int(dia), minmass=mm, rms=float(np.sqrt(np.mean(e2))) if e2.size else np.nan,
                   found=float(np.mean([s["found"] for s in sc])), false=float(np.mean([s["false"] for s in sc])),
                   rms_se=rms_se(e2), e2_spots=np.concatenate([s["e2"] for s in sc]))
        max_found = max(max_found, res["found"])
        if np.isfinite(res["rms"]) and (best is None or res["rms"] < best["rms"]):
            best = res
    if best is not None:
        best["max_found"] = max_found
    return best


def _timed(fn, imgs, repeats=5):
    """Mean over the images of the best of ``repeats`` runs: (wall s, CPU s), the CPU
    time being ``time.process_time`` (this process, all threads: what the run costs on
    a loaded machine, where wall times are 5-7x longer); and the last outputs."""
    fn(imgs[0][0])  # warm-up (numba compilation, caches)
    walls, cpus, outs = [], [], []
    for im, _, _ in imgs:
        best_w = best_c = np.inf
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            out = fn(im)
            best_c = min(best_c, time.process_time() - c0)
            best_w = min(best_w, time.perf_counter() - t0)
        walls.append(best_w)
        cpus.append(best_c)
        outs.append(out)
    return (float(np.mean(walls)), float(np.mean(cpus))), outs


def _timed_pair(fa, fb, imgs, repeats=5):
    """Both functions timed on the same images, their runs alternating (a, b, a, b, ...),
    so that both see the same load of the shared machine: ((wall s, CPU s) of ``fa``,
    (wall s, CPU s) of ``fb``), each the mean over the images of the best of
    ``repeats`` runs (CPU: ``time.process_time``)."""
    fa(imgs[0][0])  # warm-up (numba compilation, caches)
    fb(imgs[0][0])
    best = {0: ([], []), 1: ([], [])}
    for im, _, _ in imgs:
        bw, bc = [np.inf, np.inf], [np.inf, np.inf]
        for _ in range(repeats):
            for k, fn in enumerate((fa, fb)):
                t0, c0 = time.perf_counter(), time.process_time()
                fn(im)
                bc[k] = min(bc[k], time.process_time() - c0)
                bw[k] = min(bw[k], time.perf_counter() - t0)
        for k in (0, 1):
            best[k][0].append(bw[k])
            best[k][1].append(bc[k])
    return tuple((float(np.mean(best[k][0])), float(np.mean(best[k][1]))) for k in (0, 1))


def _paired_times(g, t, imgs, invert=False, **kw):
    """granmri's and trackpy's (at its best setting) CPU and wall ms per image, timed
    alternately (:func:`_timed_pair`), written into the result dicts ``g`` and ``t``."""
    (gw, gc), (tw, tc) = _timed_pair(lambda im: locate(im, invert=invert, **kw),
                                     lambda im: trackpy_locate(im, t["diameter"], t["minmass"], invert), imgs)
    g["ms"], g["wall_ms"], t["ms"], t["wall_ms"] = 1e3 * gc, 1e3 * gw, 1e3 * tc, 1e3 * tw


def _ours(imgs, invert=False, time_it=True, **kw):
    if time_it:
        (dt, dc), dets = _timed(lambda im: locate(im, invert=invert, **kw), imgs)
    else:
        dt = dc = np.nan
        dets = [locate(im, invert=invert, **kw) for im, _, _ in imgs]
    sc = [score(d, r, c) for d, (_, r, c) in zip(dets, imgs)]
    ey = np.concatenate([s["ey"] for s in sc])
    ex = np.concatenate([s["ex"] for s in sc])
    fr = np.concatenate([s["fr"] for s in sc])
    n = max(ey.size, 1)
    p = chisquare(np.histogram(fr, bins=10, range=(0, 1))[0]).pvalue if fr.size > 50 else np.nan
    rms = float(np.sqrt(np.mean(ey ** 2 + ex ** 2))) if ey.size else np.nan
    # the mean error (bias) against its standard error: |z| < 3 is no measurable bias
    z = max(abs(ey.mean()) / (ey.std() / np.sqrt(n) + 1e-12), abs(ex.mean()) / (ex.std() / np.sqrt(n) + 1e-12)) \
        if ey.size > 2 else np.nan
    return dict(rms=rms, rms_se=rms_se(ey ** 2 + ex ** 2), e2_spots=np.concatenate([s["e2"] for s in sc]),
                found=float(np.mean([s["found"] for s in sc])), false=float(np.mean([s["false"] for s in sc])),
                p=p, z=z, bias=(float(ey.mean()) if ey.size else np.nan, float(ex.mean()) if ex.size else np.nan),
                ms=1e3 * dc, wall_ms=1e3 * dt, n=int(np.mean([r.size for _, r, _ in imgs])))


def rms_no_worse(g, t):
    """The position bar: (passes, ours - peer on the common spots, its standard error, n).
    Ours is no worse when its RMS on the true spots both found is at most the peer's plus
    two standard errors of the paired difference (a one-sided test at about 2.3 %: the
    peer's 'best' is the smallest of its RMS over the swept diameters, itself noisy, and
    the all-spot RMS compare different spot sets, the peer's without the spots its minmass
    dropped)."""
    ra, rb, se, n = paired_rms(g["e2_spots"], t["e2_spots"])
    if not np.isfinite(se):
        return bool(g["rms"] <= t["rms"]), np.nan, np.nan, n
    return bool(ra - rb <= 2.0 * se), ra - rb, se, n


def _row_line(name, level, g, t):
    if t is None:
        return (f"| {name} | {level} | {g['n']} | {g['rms']:.3f} +- {g['rms_se']:.3f} | {g['found']:.3f} | "
                f"{g['false']:.1f} | {g['p']:.2f} | {g['z']:.1f} | {g['ms']:.1f} ({g['wall_ms']:.0f}) | - | - | - | - | - "
                f"| - | - | - |")
    err = t["rms"] / g["rms"] if g["rms"] > 0 else np.nan
    spd = t["ms"] / g["ms"] if g["ms"] > 0 else np.nan
    rms_ok, diff, se, n = rms_no_worse(g, t)
    ok = rms_ok and (g["found"] >= t["max_found"] - 1e-9) and (g["false"] <= 0.01 * g["n"]) and (spd >= 1.5)
    return (f"| {name} | {level} | {g['n']} | {g['rms']:.3f} +- {g['rms_se']:.3f} | {g['found']:.3f} | "
            f"{g['false']:.1f} | {g['p']:.2f} | {g['z']:.1f} | {g['ms']:.1f} ({g['wall_ms']:.0f}) | "
            f"{t['rms']:.3f} +- {t['rms_se']:.3f} (d={t['diameter']}) | {diff:+.4f} +- {se:.4f} ({n}) | "
            f"{t['max_found']:.3f} | {t['false']:.1f} | {t['ms']:.1f} ({t['wall_ms']:.0f}) | {err:.2f} | {spd:.2f} | "
            f"{'yes' if ok else 'NO'} |")


LOC_HEADER = ["| spots | SNR / noise | spots per image | granmri RMS px | found | false / image | bias p | bias z | "
              "CPU ms/image (wall) | trackpy best RMS px | RMS granmri - trackpy, same spots px (n) | trackpy found | "
              "false / image | CPU ms/image (wall) | error ratio | speed ratio (CPU) | all bars |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]


def bench_location(snrs, n_images, families=None):
    """Every family at every SNR (and the trackpy.artificial images): granmri.locate
    without any setting against trackpy at its best."""
    print("\n== 1. location: the spot families of issue 12, no setting given (radial RMS error in px) ==")
    print(f"peer: {TRACKPY}, diameter swept over odd values, minmass tuned on the truth (<= 1 % false)")
    lines = list(LOC_HEADER)
    print("\n".join(lines))
    rows = []
    rng = np.random.default_rng(2026)
    for fam in (families or FAMILIES):
        kind, size, psf, bgkind, invert = FAMILIES[fam]
        ext = _extent("disc" if kind == "paper" else kind, size, psf)
        diameters = list(range(3, int(2 * ext + 4), 2))
        for snr in snrs:
            imgs = [family_image(rng, fam, snr) for _ in range(n_images)]
            g = _ours(imgs, invert=invert, time_it=tp is None)
            t = None
            if tp is not None:
                t = trackpy_best(imgs, diameters, invert=invert)
                if t is not None:
                    _paired_times(g, t, imgs, invert)
                else:
                    g = _ours(imgs, invert=invert)
            line = _row_line(fam, snr, g, t)
            print(line)
            lines.append(line)
            rows.append(dict(family=fam, level=snr, granmri=g, trackpy=t))
    if tp is not None:
        for noise in (400, 1200, 2400):
            imgs = [artificial_image(rng, noise) for _ in range(n_images)]
            g = _ours(imgs, time_it=False)
            t = trackpy_best(imgs, (3, 5, 7, 9, 11))
            _paired_times(g, t, imgs)
            g7 = _ours(imgs, diameter_px=7)
            fam = "trackpy.artificial (size 1.6, 12 bit)"
            line = _row_line(fam, f"noise {noise}", g, t)
            print(line + f"   [locate(img, 7): RMS {g7['rms']:.3f}, found {g7['found']:.3f}]")
            lines.append(line)
            rows.append(dict(family=fam, level=noise, granmri=g, trackpy=t, g7=g7))
    notes = ["", "RMS: radial error of the matched spots (within 2 px of a true centre); found: true spots matched; "
             "false: detections matching none; bias p: chi-square p-value of the histogram of the true fractional "
             "positions of the matched spots (flat: p not small; it tests detection, the position bias is z); "
             "bias z: the larger of |mean error| / standard error over x and y (no measurable bias: z < 3); "
             "trackpy best: the odd diameter of the smallest RMS, minmass the lowest with <= 1 % false detections; "
             "trackpy found: the largest over the diameters; error ratio = trackpy / granmri RMS; speed ratio = "
             "trackpy / granmri CPU time (time.process_time, same images, after warm-up, best of 5, the two "
             "timed alternately so that both see the same load; wall times in brackets, 5-7x longer on the loaded "
             "machine); RMS +- its standard error (delta method over the "
             "matched spots); RMS granmri - trackpy, same spots: the two RMS over the true spots both found (trackpy "
             "at its best setting) and the standard error of the paired difference; all bars: RMS no worse than "
             "trackpy's best, found at least trackpy's, <= 1 % false, speed ratio >= 1.5, where 'no worse' is the "
             "paired difference at most 2 of its standard errors (one-sided, about 2.3 % false alarms): trackpy's best "
             "is the smallest of its noisy RMS over the swept diameters (an optimistic selection), and the all-spot "
             "RMS of the two compare different spot sets (trackpy's minmass drops faint spots). Over 15 sets of "
             "2 paper-seed images at SNR 5 (the row read 0.195 against 0.191 on main before 2026-12-20 05:00) the "
             "all-spot difference per set was +0.0001 +- 0.0044 px (sd), and on the 5325 common spots granmri was "
             "0.0024 +- 0.0006 px better (benchmarks/bench_tracers.py --paper-rms-sets 15)."]
    return rows, lines + notes


def paper_rms_study(n_sets, snr=5.0, n_images=2):
    """Item 3's position bar as noise: ``n_sets`` sets of ``n_images`` paper-seed images
    (image seeds 1000 + set) at ``snr``, granmri against trackpy at its best on each set
    (as in the table): the all-spot RMS of both per set, and the paired RMS on the spots
    both found, per set and pooled.  Prints; returns the rows."""
    fam = "paper seeds (renderer, Rician)"
    print(f"\n== position RMS of {fam} at SNR {snr:g}: {n_sets} sets of {n_images} images ==")
    rows, ours, peer = [], [], []
    for k in range(n_sets):
        rng = np.random.default_rng(1000 + k)
        imgs = [family_image(rng, fam, snr) for _ in range(n_images)]
        g = _ours(imgs)
        t = trackpy_best(imgs, [3, 5, 7, 9, 11])
        ra, rb, se, n = paired_rms(g["e2_spots"], t["e2_spots"])
        rows.append(dict(rms=g["rms"], peer=t["rms"], d=t["diameter"], same=(ra, rb, se, n)))
        ours.append(g["e2_spots"])
        peer.append(t["e2_spots"])
        print(f"set {k:2d}: granmri {g['rms']:.4f} +- {g['rms_se']:.4f}, trackpy best {t['rms']:.4f} +- "
              f"{t['rms_se']:.4f} (d={t['diameter']}); same {n} spots: {ra:.4f} against {rb:.4f}, "
              f"difference {ra - rb:+.4f} +- {se:.4f}", flush=True)
    diff = np.array([r["rms"] - r["peer"] for r in rows])
    ra, rb, se, n = paired_rms(np.concatenate(ours), np.concatenate(peer))
    print(f"all-spot RMS difference per set: {diff.mean():+.4f} +- {diff.std(ddof=1):.4f} px (sd over {n_sets} sets); "
          f"pooled on the {n} common spots: granmri {ra:.4f}, trackpy {rb:.4f}, difference {ra - rb:+.4f} +- {se:.4f}")
    return rows


SUBPIXEL_READING = [
    "Reading (2026-12-20 06:10, from the run of `bench_tracers.py --subpixel-study`; numbers of that run): the faint "
    "(SNR < 8) per-slice detections show +4.7 +- 1.2 % excess within a tenth of a pixel of the integers while the "
    "true positions of the same detections are flat (+1.3 +- 1.2 %), so it is the estimator, not a selection of "
    "seeds by their sub-pixel position; it is not a linear pull to the pixel centres (the error's slope on the "
    "true offset is +0.011, a slight push away). Ruled out: the candidates' threshold (from 2.6 instead of 3.2 "
    "sigma: +4.9 %), the fit's convergence (tolerance 1e-5 px, 100 iterations: +4.8 %), the start (the fit's "
    "fixed points from uniformly random starts on pure noise show the same excess), the tilt correction and the "
    "size factor (without both: +7.7 %, larger). The fixed points of the fit on white pixel noise depend on the "
    "template: flat within 1 % for Gaussians of 1.2 and 1.0 px and a disc with a 0.8 px edge, +6.1 % for the disc with "
    "the 0.55 px edge the reference slices measure (their band-limited seeds, Gibbs ringing, give measured edge "
    "blurs of 0.49-0.67 px), -10.9 % for a Gaussian of 0.8 px: a template with content near the pixel frequency "
    "makes the noise-driven part of the position (at SNR < 8 it dominates: 0.3 px RMS) prefer some sub-pixel "
    "offsets. Not fixed: flooring the template's blur at 0.8 px lowers the measured excess to +2.4 +- 1.3 % but "
    "not its difference from the true positions' (+3.8 +- 1.8 %), and costs accuracy where the signal is "
    "(0.141 -> 0.162 px RMS at SNR 8-15, 0.081 -> 0.088 at SNR > 15). Works, off by default "
    "(`locate(..., smooth_faint=True)`, 2026-12-20 06:10): the detected spots whose fitted amplitude is below 8 "
    "noise sigma get one Gauss-Newton step of their centre with a smoother template (the measured profile with "
    "its blur raised to 0.8 px, 1.0 px for a Gaussian profile; detection, amplitudes and the brighter spots are "
    "untouched): the faint excess falls to +1.8 +- 1.2 % against the true positions' +1.3 +- 1.2 %, RMS 0.295 px "
    "as before. Not the default: it costs 0.6 ms of ~5.5 ms CPU per 256 x 256 image where every spot is faint "
    "(paper seeds at SNR 3, 30 interleaved repeats: min 5.73 against 5.15 ms), which takes that row's speed "
    "ratio to trackpy (1.56 on main) below the 1.5 bar (1.30, 1.26, 1.37 in three `--location-only` runs); and "
    "where the sharp template is the spots' own (discs with a 0.45 px edge drawn by "
    "`data_synthetic.mri.draw_tracers`, peak SNR 4-7) it raises the faint RMS by 7.4 +- 3.2 % (paired, seeds "
    "0-9; tests/granmri/tracers/test_subpixel.py), while on the reference slices (band-limited seeds, which the "
    "measured disc does not model) it leaves the RMS unchanged."]
SUBPIXEL_TITLE = "Location: the reference dataset's sub-pixel histogram (issue 12 item 2)"
REFERENCE = ROOT / "data_synthetic" / "reference" / "mri_open_y066"


def _near_integer_excess(f):
    """Excess of positions within a tenth of a pixel of an integer, P / 0.2 - 1, and its
    binomial standard error."""
    f = np.asarray(f, float)
    near = np.abs(f - np.round(f)) < 0.1
    return float(near.mean() / 0.2 - 1.0), float(np.sqrt(0.2 * 0.8 / max(f.size, 1)) / 0.2)


def subpixel_study(n_scans=20, n_noise=30, seed=5):
    """Where the reference dataset's near-integer excess comes from: per-slice detections
    (``locate`` as ``locate_scan`` calls it) matched to the truth, by signal-to-noise bin,
    under variants that each remove one suspect; and the fixed points of the spot fit
    from uniformly random starts on white pixel noise, per template.  Prints; returns
    the lines of the doc section."""
    from granmri.io import read_series
    from granmri.tracers import SpotProfile, robust_background
    from granmri.tracers._spot_kernels import fit_spots
    from granmri.tracers.location import _template_tables

    print(f"\n== {SUBPIXEL_TITLE}: {n_scans} scans ==")
    series = read_series(REFERENCE)
    truth = pd.read_csv(REFERENCE / "truth.csv.gz")
    sz = np.asarray(series.slice_z, float)
    dpx = 0.75 / PX
    variants = {"default": {}, "candidates from 2.6 sigma (threshold)": "thr",
                "converged (tolerance 1e-5 px, 100 iterations)": dict(tolerance_px=1e-5, max_iterations=100),
                "no tilt correction, no size factor": dict(correct_tilt=False, fit_size=False),
                "template blur floored at 0.8 px": "floor",
                "faint centres refitted with a smoother template (smooth_faint=True)": dict(smooth_faint=True)}
    got = {k: [] for k in variants}
    profs = []
    for s_ in range(min(n_scans, len(series))):
        data = np.asarray(series.load(s_).data, float)
        ts = truth[truth["scan"] == s_]
        for k in range(data.shape[0]):
            img = data[k]
            tk = ts[np.abs(ts["z"] - sz[k]) < 0.8]  # seeds that reach slab k (radius 0.375 + half slab 0.4 mm)
            for name, kw in variants.items():
                if kw == "thr":
                    kw = dict(threshold=2.6 * robust_background(img).noise / (2.0 * np.sqrt(np.pi) * 0.25 * dpx))
                elif kw == "floor":
                    a = got["default"][-1][1]
                    kw = dict(profile=SpotProfile(a["profile_radius_px"], max(a["profile_sigma_px"], 0.8)))
                df = locate(img, dpx, **kw)
                if name == "default":
                    profs.append((df.attrs.get("profile_radius_px", np.nan), df.attrs.get("profile_sigma_px", np.nan)))
                snr = df["signal"].to_numpy() / df.attrs["noise"] if len(df) else np.zeros(0)
                xy = df[["x_px", "y_px"]].to_numpy()
                tr = np.full((len(df), 2), np.nan)
                if len(tk) and len(df):
                    d, i = cKDTree(tk[["x_px", "y_px"]].to_numpy()).query(xy)
                    ok = d < 1.5
                    tr[ok] = tk[["x_px", "y_px"]].to_numpy()[i[ok]]
                got[name].append((np.c_[xy, snr, tr], dict(df.attrs)))
    profs = np.array(profs)
    lines = [f"Per-slice detections of the committed reference dataset ({n_scans} scans x {len(sz)} slices, "
             f"`locate(slice, 0.75 mm / pixel)` as `locate_scan` calls it; measured profiles R "
             f"{np.nanmin(profs[:, 0]):.2f}-{np.nanmax(profs[:, 0]):.2f} px, blur s {np.nanmin(profs[:, 1]):.2f}-"
             f"{np.nanmax(profs[:, 1]):.2f} px), matched to the truth (seeds reaching the slab, nearest within 1.5 px). "
             "Excess: positions (x and y) within a tenth of a pixel of an integer, P / 0.2 - 1 (0 when flat; "
             "binomial standard error); slope: of the position error on the true offset from the pixel centre "
             "(a pull to the pixel centres is negative).", "",
             "| locate | SNR | detections | measured excess | true positions' excess | error RMS px | slope |",
             "|---|---|---|---|---|---|---|"]
    print("\n".join(lines[-2:]))
    for name in variants:
        a = np.concatenate([g[0] for g in got[name]])
        for lo, hi in ((0, 8), (8, 15), (15, np.inf)):
            m = (a[:, 2] >= lo) & (a[:, 2] < hi)
            mt = m & np.isfinite(a[:, 3])
            fm, ft = np.r_[a[m, 0], a[m, 1]], np.r_[a[mt, 3], a[mt, 4]]
            em, sm = _near_integer_excess(fm)
            et, st = _near_integer_excess(ft)
            err = np.r_[a[mt, 0] - a[mt, 3], a[mt, 1] - a[mt, 4]]
            slope = float(np.polyfit(ft - np.round(ft), err, 1)[0]) if err.size > 10 else np.nan
            line = (f"| {name} | {lo:g}-{hi:g} | {int(m.sum())} | {100 * em:+.1f} +- {100 * sm:.1f} % | "
                    f"{100 * et:+.1f} +- {100 * st:.1f} % | {np.sqrt(np.mean(err ** 2)):.3f} | {slope:+.4f} |")
            print(line)
            lines.append(line)
    # the fit's fixed points on white noise from uniformly random starts: a property of the
    # estimator and the template on the pixel grid, not of the starts or of any selection
    rng = np.random.default_rng(seed)
    lines += ["", f"Fixed points of the spot fit (`fit_spots`, fixed size, 50 iterations, tolerance 1e-5 px) from "
              f"uniformly random starts on {n_noise} images of 256 x 256 px of white Gaussian noise (3000 starts "
              "each; converged, positive amplitude): the excess within a tenth of a pixel of the integers, per "
              "template.", "", "| template | fixed points | excess |", "|---|---|---|"]
    print("\n".join(lines[-4:]))
    for R, sg in ((1.92, 0.55), (1.92, 0.8), (0.0, 1.2), (0.0, 0.8), (0.0, 1.0)):
        tabs = _template_tables(SpotProfile(R, sg))
        f = []
        for _ in range(n_noise):
            img = rng.normal(0.0, 1.0, (256, 256))
            r0, c0 = rng.uniform(10, 246, 3000), rng.uniform(10, 246, 3000)
            out = fit_spots(img, r0, c0, *tabs, False, 1.0, 1.0, 50, 1e-5, 0.0, -np.inf)
            ok = (out[:, 6] >= 0) & (out[:, 6] < 50) & (out[:, 3] > 0)
            f.append(np.r_[out[ok, 0], out[ok, 1]])
        f = np.concatenate(f)
        e, se = _near_integer_excess(f)
        kind = "Gaussian" if R == 0 else f"disc R {R}"
        line = f"| {kind}, blur {sg} px | {f.size} | {100 * e:+.1f} +- {100 * se:.1f} % |"
        print(line)
        lines.append(line)
    return lines


def bench_refinement(n_images):
    """The cost and gain of each refinement step on a few families at SNR 10."""
    print("\n== 1b. what each refinement step costs and gains (SNR 10) ==")
    steps = [("pixel maximum (refine=False)", dict(refine=False)),
             ("Gaussian-weighted centroid (kernel='gauss')", dict(kernel="gauss")),
             ("centroid + ring polish of a disc of the diameter (kernel='ring', the old default)", dict(kernel="ring")),
             ("+ least-squares fit, Gaussian of the measured rms (profile='gauss')", dict(profile="gauss")),
             ("+ fit of the measured profile, fixed size (fit_size=False)", dict(fit_size=False)),
             ("+ size factor per spot = default", {}),
             ("default, no tilt correction (correct_tilt=False)", dict(correct_tilt=False)),
             ("default, flat background (background='flat')", dict(background="flat")),
             ("default, fixed bar min_snr=4.5 (no adaptive detection bar)", dict(min_snr=4.5)),
             ("default, numpy reference kernels (engine='numpy')", dict(engine="numpy"))]
    fams = ["Gaussian sigma 1", "disc d 7 + PSF", "disc d 15 + PSF", "ellipse, +-30 % background",
            "paper seeds (renderer, Rician)"]
    rng = np.random.default_rng(77)
    lines = ["| step | " + " | ".join(fams) + " |", "|---|" + "---|" * len(fams)]
    print(lines[0])
    imgs = {f: [family_image(rng, f, 10.0) for _ in range(n_images)] for f in fams}
    for label, kw in steps:
        cells = []
        for f in fams:
            g = _ours(imgs[f], invert=FAMILIES[f][4], **kw)
            cells.append(f"{g['rms']:.3f} px, {g['found']:.3f}, {g['ms']:.1f} ms")
        line = f"| {label} | " + " | ".join(cells) + " |"
        print(line)
        lines.append(line)
    lines += ["", "Each cell: radial RMS error, found fraction, CPU time per 256 x 256 image (time.process_time, "
              "best of 5; same images in a row)."]
    return lines


def toy_field(slope=0.3, width=1.5):
    y = np.linspace(0, 40, 161)
    z = np.linspace(0, 34, 69)
    Y, Z = np.meshgrid(y, z)
    return make_field(y, z, 0.5 * (1 + erf((Y - (20 + slope * Z)) / width)), source="benchmark toy erf field")


def truth_ids(tracks, truth, tol=0.5):
    tid = np.full(len(tracks), -1)
    for s in np.unique(tracks["scan"]):
        a = np.nonzero(tracks["scan"].to_numpy() == s)[0]
        b = truth[truth["scan"] == s]
        d, i = cKDTree(b[["x", "y", "z"]].to_numpy()).query(tracks[["x", "y", "z"]].to_numpy()[a])
        tid[a] = np.where(d < tol, b["particle"].to_numpy()[i], -1)
    return tid


def link_quality(tracks, pid_col, tid, truth=None):
    t = tracks.assign(_tid=tid, _pid=tracks[pid_col].to_numpy())
    t = t[t["_pid"] >= 0].sort_values(["_pid", "frame"])
    same = t["_pid"].to_numpy()[1:] == t["_pid"].to_numpy()[:-1]
    a, b = t["_tid"].to_numpy()[:-1][same], t["_tid"].to_numpy()[1:][same]
    known = (a >= 0) & (b >= 0)
    wrong = int((known & (a != b)).sum())
    # possible links: the same truth id in successive frames
    tt = pd.DataFrame({"tid": tid, "frame": tracks["frame"].to_numpy()})
    tt = tt[tt["tid"] >= 0].sort_values(["tid", "frame"])
    possible = int(((tt["tid"].to_numpy()[1:] == tt["tid"].to_numpy()[:-1])
                    & (np.diff(tt["frame"].to_numpy()) == 1)).sum())
    right = int((known & (a == b)).sum())
    fa = t["frame"].to_numpy()[:-1][same]
    if truth is not None:  # seeds that left (or entered) the imaged volume: no truth row in the other scan
        present = set(zip(truth["particle"], truth["scan"]))
        strangers = int(sum((x, f + 1) not in present for x, f in zip(a, fa) if x >= 0)
                        + sum((y, f) not in present for y, f in zip(b, fa) if y >= 0))
    else:
        strangers = -1
    return dict(links=int(same.sum()), wrong=wrong, wrong_pct=100.0 * wrong / max(1, known.sum()),
                found_pct=100.0 * right / max(1, possible), strangers=strangers)


def bench_linking(quick, out_lines):
    print("\n== 2. linking at the paper's density (1 seed / 8 mm^3), 2.5 mm = 16 px steps ==")
    n_scans = 6 if quick else 10
    rendered = render_series(toy_field(), _scene(), seed=5, n_scans=n_scans, z_range=(10.0, 14.0))
    series = rendered.series
    truth = rendered.truth
    from granmri.tracers import locate_series

    t0 = time.perf_counter()
    located = locate_series(series, keep_views=(0,))  # scan 0's x/y view also serves the settings table
    tracers = located.tracers
    t_loc = time.perf_counter() - t0
    tid = truth_ids(tracers, truth)
    print(f"{n_scans} scans x {len(series.slice_z)} slices, {len(tracers)} located tracers "
          f"(3-D location {t_loc:.1f} s); the same table goes to both linkers")
    results = {}
    t0 = time.perf_counter()
    ours = link(tracers, step=series.step).tracks
    results["granmri link (auto prediction)"] = (link_quality(ours, "particle", tid, truth), time.perf_counter() - t0)
    if tp is not None:
        f = tracers[["x", "y", "z", "frame"]].copy()
        for name, kw in (("trackpy NearestVelocityPredict", {}),
                         ("trackpy NearestVelocityPredict + oracle v0", "oracle")):
            if kw == "oracle":
                f0 = truth[truth["scan"] == 0]
                guess_pos = f0[["x", "y", "z"]].to_numpy()
                guess_v = np.column_stack([f0["dx_true"].to_numpy(), np.zeros(len(f0)), np.zeros(len(f0))])
                pred = tp.predict.NearestVelocityPredict(initial_guess_positions=guess_pos,
                                                         initial_guess_vels=guess_v, pos_columns=["x", "y", "z"])
            else:
                pred = tp.predict.NearestVelocityPredict()
            t0 = time.perf_counter()
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    lk = pred.link_df(f, 0.7, pos_columns=["x", "y", "z"], adaptive_stop=0.1, adaptive_step=0.9)
                q = link_quality(lk.reindex(f.index), "particle", tid, truth)
                results[name] = (q, time.perf_counter() - t0)
            except Exception as exc:
                results[name] = (dict(error=str(exc)[:80]), time.perf_counter() - t0)
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                lk = tp.link(f, 2.8, pos_columns=["x", "y", "z"], adaptive_stop=0.2, adaptive_step=0.9)
            results["trackpy nearest neighbour (range 2.8 mm)"] = (link_quality(lk.reindex(f.index), "particle", tid, truth),
                                                                   time.perf_counter() - t0)
        except Exception as exc:
            results["trackpy nearest neighbour (range 2.8 mm)"] = (dict(error=str(exc)[:80]),
                                                                   time.perf_counter() - t0)
    print(f"{'linker':<44} {'links':>7} {'wrong %':>8} {'found %':>8} {'strangers':>9} {'time s':>7}")
    base_t = results["granmri link (auto prediction)"][1]
    for name, (q, dt) in results.items():
        if "error" in q:
            print(f"{name:<44} failed: {q['error']}  ({dt:.1f} s)")
            continue
        print(f"{name:<44} {q['links']:>7} {q['wrong_pct']:>8.2f} {q['found_pct']:>8.2f} {q['strangers']:>9} "
              f"{dt:>7.2f}  (time ratio {dt / base_t:.2f})")
    print("wrong % = links joining two different true seeds (of links whose ends match a true seed); "
          "found % = true links recovered; strangers = links from a seed that left the imaged volume "
          "or to one that entered it (must be 0)")
    return results, tracers, truth, series, located.views[0]


def _scene():
    from model import load_scene

    return load_scene("open_y066")


def bench_settings(quick, tracers, truth, series, scan, lines):
    print("\n== 3. speed-accuracy table of our own settings ==")
    rows = []

    tr0 = truth[truth["scan"] == 0]
    inner = tr0[(tr0["z"] > series.slice_z[0] + 0.4) & (tr0["z"] < series.slice_z[-1] - 0.4)
                & (tr0["x"] > 0.5) & (tr0["x"] < 39.5)]
    for zm in ("peak", "centroid", "fit"):
        t0 = time.perf_counter()
        df = locate_scan(scan, z_method=zm)
        dt = time.perf_counter() - t0
        d, i = cKDTree(df[["x_image", "y_image", "z"]].to_numpy()).query(inner[["x", "y", "z"]].to_numpy())
        ok = d < 0.5
        dz = df["z"].to_numpy()[i[ok]] - inner["z"].to_numpy()[ok]
        rows.append(("heights (locate_scan)", f"z_method={zm}",
                     f"z RMS {np.sqrt(np.mean(dz ** 2)):.3f} mm, {100 * np.mean(np.abs(dz) < 0.2):.1f} % within 0.2 mm",
                     f"{dt:.2f} s/scan ({len(series.slice_z)} slices)"))

    tid = truth_ids(tracers, truth)
    for label, kw in (("vote only (iterations=1)", dict(iterations=1)),
                      ("vote + 1 refinement (iterations=2)", dict(iterations=2)),
                      ("default (iterations=3)", {}),
                      ("search_range 0.5 mm", dict(search_range=0.5)),
                      ("search_range 1.0 mm", dict(search_range=1.0)),
                      ("no prediction (nearest neighbour, range 2.8 mm)", dict(predict=None, search_range=2.8))):
        t0 = time.perf_counter()
        out = link(tracers, step=series.step, **kw).tracks
        dt = time.perf_counter() - t0
        q = link_quality(out, "particle", tid, truth)
        rows.append(("link", label, f"wrong {q['wrong_pct']:.2f} %, found {q['found_pct']:.1f} %, "
                     f"strangers {q['strangers']}",
                     f"{dt:.2f} s ({len(tracers)} tracers)"))

    from granmri.fields import Grid

    fld_true = toy_field()
    for label, grid, gc in (("dy 1.0 mm (default)", Grid(dy=1.0), True), ("dy 0.5 mm", Grid(dy=0.5), True),
                            ("dy 1.0 mm, no gradient correction", Grid(dy=1.0), False)):
        from granmri.mri import displacement_field

        t0 = time.perf_counter()
        linked = link(tracers, step=series.step).tracks
        fld = displacement_field(linked, grid=grid, step=series.step, cell_width=40.0, slice_z=series.slice_z,
                                 gradient_correction=gc)
        dt = time.perf_counter() - t0
        fd = field_rms_difference(fld, fld_true)
        rms, n = fd.rms, fd.n_cells
        rows.append(("field (binning)", label, f"RMS {rms:.4f} over {n} cells", f"{dt:.2f} s (link + bin)"))
    w = max(len(r[1]) for r in rows)
    for r in rows:
        print(f"{r[0]:<22} {r[1]:<{w}}  {r[2]:<48} {r[3]}")
    return rows


def bench_full_series(quick):
    print("\n== 4. full-height series, 20 scans, paper acquisition (40 mm FOV, 0.8 mm slices, SNR 15) ==")
    from granmri.mri import analyze
    from granmri.profiles import zone_table

    f = toy_field()
    n_scans = 8 if quick else 20
    t0 = time.perf_counter()
    rendered = render_series(f, _scene(), seed=9, n_scans=n_scans)
    series = rendered.series
    truth = rendered.truth
    t_render = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = analyze(series)
    t_an = time.perf_counter() - t0
    fd = field_rms_difference(res.field, f)
    rms, n = fd.rms, fd.n_cells
    zt = zone_table(res.field)
    zr = zone_table(f.interp(z=res.field["z"]))
    ok = zt["ok"].to_numpy() & zr["ok"].to_numpy()
    dc = np.abs(zt["center"].to_numpy() - zr["center"].to_numpy())[ok]
    print(f"{n_scans} scans x {len(series.slice_z)} slices of {series.load(0).shape[1:]} px "
          f"(rendering {t_render:.1f} s, not counted)")
    print(f"analysis: {t_an:.1f} s on {os.cpu_count()} cores (loaded machine) "
          f"[locate {res.summary['seconds']['locate']:.1f} s, link {res.summary['seconds']['link']:.1f} s]; "
          f"{len(res.tracks)} tracers, {res.summary['n_links']} links")
    print(f"D RMS vs truth field {rms:.4f} over {n} cells; zone centre max |diff| {dc.max():.3f} mm "
          f"over {ok.sum()} heights; bar: <= 60 s -> {'PASS' if t_an <= 60 else 'FAIL'}")
    return dict(n_scans=n_scans, slices=len(series.slice_z), seconds=t_an, rms=rms, zone_max=float(dc.max()))


def bench_end_to_end_snr(quick):
    print("\n== 5. end to end against image quality (6 scans x 6 slices, 40 mm FOV) ==")
    from granmri.mri import analyze

    f = toy_field()
    rows = []
    cases = [("SNR 5", dict(snr=5.0)), ("SNR 10", dict(snr=10.0)), ("SNR 15 (paper default)", dict(snr=15.0)),
             ("SNR 30", dict(snr=30.0)), ("binarized at 0.3 x peak (paper Fig. 3c)", dict(binarize=0.3))]
    if quick:
        cases = cases[1:3] + cases[4:]
    print(f"{'images':<40} {'tracers/scan':>12} {'wrong %':>8} {'found %':>8} {'D RMS':>7} {'time s':>7}")
    for label, kw in cases:
        rendered = render_series(f, _scene(), seed=21, n_scans=6, z_range=(10.0, 14.0), **kw)
        series = rendered.series
        truth = rendered.truth
        t0 = time.perf_counter()
        res = analyze(series)
        dt = time.perf_counter() - t0
        tid = truth_ids(res.tracks, truth)
        q = link_quality(res.tracks, "particle", tid, truth)
        fd = field_rms_difference(res.field, f)
        rms, n = fd.rms, fd.n_cells
        nps = int(np.mean(res.summary["tracers_per_scan"]))
        print(f"{label:<40} {nps:>12} {q['wrong_pct']:>8.2f} {q['found_pct']:>8.1f} {rms:>7.4f} {dt:>7.2f}")
        rows.append((label, nps, q["wrong_pct"], q["found_pct"], rms, dt))
    return rows


LOC_TITLE = "Location: the spot families of issue 12 against trackpy at its best"
STEPS_TITLE = "Location: what each refinement step costs and gains"
METHOD = ("`granmri.tracers.locate` measures the spots before it locates them: robust background (median/MAD, "
          "then the mean of the background pixels; a surface of block medians when the image has a smooth "
          "background), the spot scale from the image's autocorrelation when no diameter is given, detection as "
          "local maxima of the image smoothed at that scale (a matched filter) above 3.2 sigma of the smoothed "
          "noise (where many candidates are faint, a second pass adds the maxima above 2.9 sigma on the level and "
          "noise of the pixels outside the candidates, which faint spots do not raise), a Gaussian-weighted centroid, the radial profile (a disc with Gaussian-blurred edges, a "
          "Gaussian for radius 0) fitted to the stacked brightest isolated spots, and a least-squares fit of that "
          "profile to every spot (centre, amplitude, local background; a size factor for spots above 10 sigma) "
          "in a tapered window centred on the current estimate, the centres corrected for the tilt of a smooth "
          "coil sensitivity (a quadratic surface of the fitted amplitudes); the background and noise are measured "
          "again outside every candidate's window; a spot is kept when its matched-filter SNR (the level: that "
          "background, or where higher a quadratic surface of the fitted local backgrounds) passes a bar and its "
          "amplitude with the local background free is within 1.5 sigma of a spot's at the bar. On a flat "
          "background the bar is the lowest (from 3.8) at which the expected noise maxima above it (the "
          "Euler-characteristic density of the matched filter's Gaussian field, skew-corrected on a Rayleigh "
          "floor) are at most 0.75 % of the detections and the spots it adds outnumber them; it is never above "
          "4.5 (5 on the skewed Rayleigh floor of a magnitude image), the fixed bar kept when a background "
          "surface was subtracted (there the free amplitude must be at least the bar minus 1.5). Every model "
          "and window is symmetric about the current estimate, so a point-symmetric spot has its fixed point at "
          "its centre (no pull to pixel centres). `locate_scan` chains "
          "the detections of adjacent slices (mutual nearest within d/2, split at brightness minima or when "
          "longer than a seed can span) and fits the sphere-in-slab volume fraction to the aperture masses "
          "in the detected slices and the slices above and below (forced photometry). `link` votes for the "
          "mode of candidate displacements in (y, z) cells, then refines the prediction with the median "
          "displacement of the 12 nearest linked tracers pooled over all scan pairs, and assigns links by "
          "minimum cost on each connected group of candidates (`scipy.optimize.linear_sum_assignment`), "
          "staying unlinked costing half the squared search range. `granmri.mri.displacement_field` bins "
          "dx / step with a clipped mean (3 robust sigma) after moving each sample to its cell centre along "
          "the local gradient.")


def write_location_sections(path, loc_lines, step_lines):
    """Replace the method paragraph and the two location sections of ``path`` (the rest
    of the file stays)."""
    from benchmarks._doc import write_doc_section

    write_doc_section(path, "Method in one paragraph", [METHOD], verbatim=True)
    write_doc_section(path, LOC_TITLE, loc_lines, verbatim=True)
    write_doc_section(path, STEPS_TITLE, step_lines, verbatim=True)


def write_table(loc_lines, step_lines, link_results, setting_rows, full, path, snr_rows=()):
    lines = ["# MRI tracer pipeline: speed and accuracy", "",
             "Written by `benchmarks/bench_tracers.py` (synthetic data of known truth: the spot families of "
             "issue 12, trackpy.artificial images, and the renderer's 0.75 mm seeds at",
             "0.156 mm pixels, 0.8 mm slices, PSF 0.1 mm, Rician noise, 1 seed per 8 mm^3, 2.5 mm steps).",
             f"Timings on a shared 2-core machine with other jobs running: pessimistic (location: CPU time, "
             f"best of 5 runs per image, ours and trackpy's alternately). Peer: {TRACKPY}.", "",
             "## Method in one paragraph", "", METHOD, "",
             "## Linking against trackpy (3-D tracer tables from locate_series, 16 px steps)", "",
             "| linker | links | wrong % | found % | strangers | time s |", "|---|---|---|---|---|---|"]
    for name, (q, dt) in link_results.items():
        if "error" in q:
            lines.append(f"| {name} | failed: {q['error']} | | | | {dt:.1f} |")
        else:
            lines.append(f"| {name} | {q['links']} | {q['wrong_pct']:.2f} | {q['found_pct']:.1f} | "
                         f"{q['strangers']} | {dt:.2f} |")
    lines += ["", "## Our settings: what each step of heights, linking and binning costs and gains", "",
              "| step | setting | accuracy | cost |", "|---|---|---|---|"]
    for r in setting_rows:
        lines.append(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} |")
    if full:
        lines += ["", "## Full-height series", "",
                  f"{full['n_scans']} scans x {full['slices']} slices at the paper's acquisition: analysed in "
                  f"{full['seconds']:.1f} s (bar 60 s); D RMS vs truth {full['rms']:.4f}; zone centre max "
                  f"|diff| {full['zone_max']:.3f} mm."]
    if snr_rows:
        lines += ["", "## End to end against image quality (6 scans x 6 slices, 40 mm FOV, toy erf field)", "",
                  "| images | tracers/scan | wrong links % | links found % | D RMS vs truth | analysis s |",
                  "|---|---|---|---|---|---|"]
        for r in snr_rows:
            lines.append(f"| {r[0]} | {r[1]} | {r[2]:.2f} | {r[3]:.1f} | {r[4]:.4f} | {r[5]:.2f} |")
    text = "\n".join(lines) + "\n"
    from granmri.report import write_text

    write_text(path, text)
    write_location_sections(path, loc_lines, step_lines)
    print(f"\nwrote {path}")


def check_artificial_copy(seeds=(0, 1, 2)):
    """The tests' own copy of trackpy.artificial.draw_spots (CI has no trackpy:
    tests/granmri/tracers/test_location.py ``artificial_style_image``) against the peer's
    function, noise-free, on the same points: prints whether they are pixel-identical."""
    from trackpy.artificial import draw_spots

    from tests.granmri.tracers.test_location import artificial_style_image

    for seed in seeds:
        img, y, x = artificial_style_image(np.random.default_rng(seed), 0)
        ref = np.asarray(draw_spots(img.shape, np.c_[y, x], 1.6, noise_level=0, bitdepth=12)).astype(np.int64)
        diff = np.abs(ref - img.astype(np.int64))
        print(f"the tests' artificial_style_image against trackpy.artificial.draw_spots, seed {seed}: "
              + ("pixel-identical" if not diff.any() else f"{np.count_nonzero(diff)} px differ, by up to {diff.max()}"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--quick", action="store_true", help="fewer images and scans")
    ap.add_argument("--location-only", action="store_true",
                    help="only the location sections (1, 1b); they replace their sections of the table file")
    ap.add_argument("--no-table-file", action="store_true", help="do not write docs/mri-speed-accuracy.md")
    ap.add_argument("--subpixel-study", action="store_true",
                    help="only the study of the reference dataset's sub-pixel histogram (issue 12 item 2); "
                         "replaces its section of the table file")
    ap.add_argument("--paper-rms-sets", type=int, default=0, metavar="N",
                    help="only the noise study of the paper seeds' position RMS at SNR 5 (N sets of 2 images); "
                         "prints, writes nothing")
    args = ap.parse_args(argv)
    if args.paper_rms_sets < 0:
        print("bench_tracers: --paper-rms-sets must be >= 0")
        return 2
    if args.paper_rms_sets:
        paper_rms_study(args.paper_rms_sets)
        return 0
    if args.subpixel_study:
        from benchmarks._doc import write_doc_section

        lines = subpixel_study()
        if not args.no_table_file:
            path = ROOT / "docs" / "mri-speed-accuracy.md"
            write_doc_section(path, SUBPIXEL_TITLE, lines + [""] + SUBPIXEL_READING, verbatim=True)
            print(f"\nwrote the sub-pixel section of {path}")
        return 0
    print("bench_tracers: timings on a shared, loaded 2-core machine (pessimistic)")
    check_artificial_copy()
    snrs = (3, 5, 10, 20, 50)
    _, loc_lines = bench_location(snrs, 2)
    step_lines = bench_refinement(2)
    path = ROOT / "docs" / "mri-speed-accuracy.md"
    if args.location_only:
        if not args.no_table_file:
            write_location_sections(path, loc_lines, step_lines)
            print(f"\nwrote the location sections of {path}")
        return 0
    link_results, tracers, truth, series, scan0 = bench_linking(args.quick, None)
    setting_rows = bench_settings(args.quick, tracers, truth, series, scan0, None)
    full = bench_full_series(args.quick)
    snr_rows = bench_end_to_end_snr(args.quick)
    if not args.no_table_file:
        write_table(loc_lines, step_lines, link_results, setting_rows, full, path, snr_rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
