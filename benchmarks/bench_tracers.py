#!/usr/bin/env python3
"""Tracer location and linking: granmri against trackpy, and the speed-accuracy table.

    python benchmarks/bench_tracers.py [--quick] [--no-table-file]

Prints, on synthetic data of known truth (data_synthetic.mri building blocks and
render_series):

1. location on 2-D images of isolated tracers (0.75 mm seeds at 0.156 mm/px, PSF
   0.1 mm, Rician noise) at SNR 3..50: radial RMS position error, detection rate,
   false detections, sub-pixel bias (chi-square p-value of the fractional-position
   histogram) and time per 263 x 256 image -- granmri.tracers.locate against
   trackpy.locate (diameter 5, its default band-pass and centroid refinement,
   minmass tuned to the data);
2. linking at the paper's density and 16 px (2.5 mm) steps on the same 3-D tracer
   tables: wrong links, missed links, links to strangers for tracers leaving the
   field of view, time -- granmri.tracers.link against trackpy.link with
   NearestVelocityPredict, without and with an oracle initial velocity field;
3. the speed-accuracy table of our own settings, also written to
   docs/mri-speed-accuracy.md;
4. the full-height series of 20 scans at the paper's acquisition, analysed end to
   end (time, RMS of D against the truth field).

The machine is shared (2 cores, other engineers' jobs running), so timings are
pessimistic; location times are the best of 3 runs per image, and ratios are taken
in one run on the same inputs.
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


def isolated_image(rng, n=220, sep=9.0, margin=8.0, snr=10.0):
    cand = rng.uniform(margin, np.array(SHAPE) - margin, (6 * n, 2))
    tree_pts = []
    for p in cand:
        if not tree_pts or np.min(np.sum((np.asarray(tree_pts) - p) ** 2, axis=1)) > sep * sep:
            tree_pts.append(p)
        if len(tree_pts) == n:
            break
    pts = np.asarray(tree_pts)
    clean = draw_tracers(SHAPE, pts[:, 0], pts[:, 1], 0.5 * PAPER_DIAMETER_PX, 1.0, psf_sigma_px=PSF_PX)
    peak = 1.0 - np.exp(-(0.5 * PAPER_DIAMETER_PX) ** 2 / (2 * PSF_PX ** 2))
    return add_rician_noise(clean, peak / snr, rng), pts[:, 0], pts[:, 1]


def score(df, rows, cols, tol=2.0):
    if len(df) == 0:
        return dict(rms=np.nan, found=0.0, false=0, pvalue=np.nan)
    d, i = cKDTree(np.column_stack([rows, cols])).query(df[["y_px", "x_px"]].to_numpy())
    ok = d < tol
    uniq = np.unique(i[ok]).size
    fr = np.r_[df["x_px"].to_numpy()[ok] % 1, df["y_px"].to_numpy()[ok] % 1]
    return dict(rms=float(np.sqrt(np.mean(d[ok] ** 2))), found=uniq / rows.size, false=int((~ok).sum()),
                frac=fr)


def trackpy_locate(img, diameter=9, minmass=0.0):
    """trackpy.locate (its band-pass and iterative centroid, numba engine) with a given
    odd diameter and minmass; the peer when trackpy does not import is a scipy
    centre of mass of thresholded blobs."""
    if tp is None:
        from scipy import ndimage

        bg = np.median(img)
        lab, n = ndimage.label(ndimage.gaussian_filter(img, 1) > bg + 3 * np.std(img))
        com = np.asarray(ndimage.center_of_mass(img - bg, lab, np.arange(1, n + 1))).reshape(-1, 2)
        return pd.DataFrame({"x_px": com[:, 1], "y_px": com[:, 0]})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = tp.locate(img, diameter, minmass=minmass, separation=PAPER_DIAMETER_PX)
    return pd.DataFrame({"x_px": f["x"].to_numpy(), "y_px": f["y"].to_numpy(), "mass": f["mass"].to_numpy()})


def tune_trackpy(img, rows, cols, diameter):
    """The minmass that maximizes (found - false) on one image of known truth: trackpy at its best."""
    f = trackpy_locate(img, diameter)
    if "mass" not in f or len(f) == 0:
        return 0.0
    best = (-np.inf, 0.0)
    for q in np.linspace(0, 0.95, 39):
        mm = float(np.quantile(f["mass"], q))
        sc = score(f[f["mass"] >= mm], rows, cols)
        val = sc["found"] * rows.size - sc["false"]
        if val > best[0]:
            best = (val, mm)
    return best[1]


def bench_location(snrs, n_images, out_lines):
    print("\n== 1. location on 2-D images (isolated tracers, radial RMS error in px) ==")
    print(f"peer: {TRACKPY}")
    hdr = (f"{'SNR':>4} | {'granmri rms':>11} {'found':>6} {'false':>5} {'bias p':>6} {'ms/img':>6} | "
           f"{'trackpy rms':>11} {'found':>6} {'false':>5} {'bias p':>6} {'ms/img':>6} | {'err ratio':>9} {'speed ratio':>11}")
    print(hdr)
    rows = []
    rng = np.random.default_rng(2026)
    for snr in snrs:
        imgs = [isolated_image(rng, snr=snr) for _ in range(n_images)]
        res = {}
        tune = isolated_image(rng, snr=snr)  # a separate image to tune trackpy's minmass on
        peers = [("granmri", lambda im: locate(im, PAPER_DIAMETER_PX))]
        for d in (5, 9):
            mm = tune_trackpy(tune[0], tune[1], tune[2], d) if tp is not None else 0.0
            peers.append((f"trackpy d={d}", lambda im, d=d, mm=mm: trackpy_locate(im, d, mm)))
        for name, fn in peers:
            fn(imgs[0][0])  # warm-up (imports, caches)
        dets = {name: [] for name, _ in peers}
        times = {name: [] for name, _ in peers}
        for im, _, _ in imgs:  # interleaved, best of 3 per image: the machine is shared
            best = {name: np.inf for name, _ in peers}
            for _ in range(3):
                for name, fn in peers:
                    t0 = time.perf_counter()
                    d = fn(im)
                    best[name] = min(best[name], time.perf_counter() - t0)
            for name, fn in peers:
                dets[name].append(fn(im))
                times[name].append(best[name])
        for name, _ in peers:
            sc = [score(d, r, c) for d, (_, r, c) in zip(dets[name], imgs)]
            frac = np.concatenate([s["frac"] for s in sc if "frac" in s])
            p = chisquare(np.histogram(frac, bins=10, range=(0, 1))[0]).pvalue if frac.size > 50 else np.nan
            rms = float(np.sqrt(np.nanmean([s["rms"] ** 2 for s in sc])))
            res[name] = dict(rms=rms, found=np.mean([s["found"] for s in sc]),
                             false=np.mean([s["false"] for s in sc]), p=p, ms=1e3 * float(np.mean(times[name])))
        # trackpy at its best: the diameter with the smaller error at this SNR
        best = min((k for k in res if k.startswith("trackpy")), key=lambda k: res[k]["rms"])
        res["trackpy"] = dict(res[best], label=best)
        t5 = res["trackpy d=5"]
        print(f"     (trackpy d=5, the comparable diameter: rms {t5['rms']:.3f}, found {t5['found']:.3f}, "
              f"bias p {t5['p']:.2f}, {t5['ms']:.1f} ms; best trackpy here: {best})")
        g, t = res["granmri"], res["trackpy"]
        line = (f"{snr:>4} | {g['rms']:>11.3f} {g['found']:>6.3f} {g['false']:>5.1f} {g['p']:>6.2f} {g['ms']:>6.1f} | "
                f"{t['rms']:>11.3f} {t['found']:>6.3f} {t['false']:>5.1f} {t['p']:>6.2f} {t['ms']:>6.1f} | "
                f"{t['rms'] / g['rms']:>9.2f} {t['ms'] / g['ms']:>11.2f}")
        print(line)
        rows.append(dict(snr=snr, granmri=g, trackpy=t))
    print("err ratio = trackpy RMS / granmri RMS (>1: granmri more accurate); "
          "speed ratio = trackpy time / granmri time (>1: granmri faster)")
    return rows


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
    rng = np.random.default_rng(7)
    imgs = [isolated_image(rng, snr=10.0) for _ in range(3 if quick else 6)]
    rows = []

    def loc_row(label, **kw):
        locate(imgs[0][0], **kw)
        dets, times = [], []
        for im, _, _ in imgs:  # best of 3 (shared machine)
            best = np.inf
            for _ in range(3):
                t0 = time.perf_counter()
                d = locate(im, **kw)
                best = min(best, time.perf_counter() - t0)
            dets.append(d)
            times.append(best)
        dt = float(np.mean(times))
        sc = [score(d, r, c) for d, (_, r, c) in zip(dets, imgs)]
        rms = float(np.sqrt(np.mean([s["rms"] ** 2 for s in sc])))
        rows.append(("locate (SNR 10, 2-D)", label, f"RMS {rms:.3f} px", f"{1e3 * dt:.1f} ms/image"))

    loc_row("pixel maximum only (refine=False)", refine=False)
    loc_row("Gaussian centroid, 1 iteration", kernel="gauss", max_iterations=1)
    loc_row("Gaussian centroid, 3 iterations", kernel="gauss", max_iterations=3)
    loc_row("Gaussian centroid, converged (tol 1e-3 px)", kernel="gauss")
    loc_row("Gaussian centroid, weight sigma 0.25 d", kernel="gauss", weight_sigma_px=0.25 * PAPER_DIAMETER_PX)
    loc_row("Gaussian centroid, weight sigma 0.45 d", kernel="gauss", weight_sigma_px=0.45 * PAPER_DIAMETER_PX)
    loc_row("+ ring (matched-filter) polish = default", kernel="ring")
    loc_row("+ ring polish, ring width 0.6 px", kernel="ring", ring_width_px=0.6)
    loc_row("+ ring polish, ring width 1.0 px", kernel="ring", ring_width_px=1.0)
    loc_row("default without detection smoothing (noise_size_px=0)", noise_size_px=0)
    loc_row("default, numpy reference kernels (engine='numpy')", engine="numpy")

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


def write_table(loc_rows, link_results, setting_rows, full, path, snr_rows=()):
    lines = ["# MRI tracer pipeline: speed and accuracy", "",
             "Written by `benchmarks/bench_tracers.py` (synthetic data of known truth: 0.75 mm seeds,",
             "0.156 mm pixels, 0.8 mm slices, PSF 0.1 mm, Rician noise, 1 seed per 8 mm^3, 2.5 mm steps).",
             f"Timings on a shared 2-core machine with other jobs running: pessimistic (location: best of 3 "
             f"runs per image). Peer: {TRACKPY}.", "",
             "## Method in one paragraph", "",
             "`granmri.tracers.locate`: robust background (median/MAD of the slice, then the mean of the "
             "background pixels), 1-px Gaussian smoothing for detection, local maxima above 5 sigma of the "
             "smoothed noise (separation = one diameter), an iterative Gaussian-weighted centroid (mean shift, "
             "sigma 0.35 d) polished with the mean-shift kernel of the disc template (a ring at the disc edge: "
             "the matched-filter maximum); both kernels are centred on the current sub-pixel estimate, so the "
             "fixed point of a symmetric spot is its centre (no pull to pixel centres). `locate_scan` chains "
             "the detections of adjacent slices (mutual nearest within d/2, split at brightness minima or when "
             "longer than a seed can span) and fits the sphere-in-slab volume fraction to the aperture masses "
             "in the detected slices and the slices above and below (forced photometry). `link` votes for the "
             "mode of candidate displacements in (y, z) cells, then refines the prediction with the median "
             "displacement of the 12 nearest linked tracers pooled over all scan pairs, and assigns links by "
             "minimum cost on each connected group of candidates (`scipy.optimize.linear_sum_assignment`), "
             "staying unlinked costing half the squared search range. `granmri.mri.displacement_field` bins "
             "dx / step with a clipped mean (3 robust sigma) after moving each sample to its cell centre along "
             "the local gradient.", "",
             "## Location against trackpy (2-D, isolated tracers; radial RMS error, px)", "",
             "| SNR | granmri RMS | found | bias p | ms/image | trackpy RMS | found | bias p | ms/image | error ratio | speed ratio |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in loc_rows:
        g, t = r["granmri"], r["trackpy"]
        lines.append(f"| {r['snr']} | {g['rms']:.3f} | {g['found']:.3f} | {g['p']:.2f} | {g['ms']:.1f} | "
                     f"{t['rms']:.3f} | {t['found']:.3f} | {t['p']:.2f} | {t['ms']:.1f} | "
                     f"{t['rms'] / g['rms']:.2f} | {t['ms'] / g['ms']:.2f} |")
    lines += ["", "error ratio = trackpy / granmri RMS; speed ratio = trackpy / granmri time (both > 1: granmri "
              "better); bias p = chi-square p-value of the fractional-position histogram (flat: p not small).", "",
              "## Linking against trackpy (3-D tracer tables from locate_series, 16 px steps)", "",
              "| linker | links | wrong % | found % | strangers | time s |", "|---|---|---|---|---|---|"]
    for name, (q, dt) in link_results.items():
        if "error" in q:
            lines.append(f"| {name} | failed: {q['error']} | | | | {dt:.1f} |")
        else:
            lines.append(f"| {name} | {q['links']} | {q['wrong_pct']:.2f} | {q['found_pct']:.1f} | "
                         f"{q['strangers']} | {dt:.2f} |")
    lines += ["", "## Our settings: what each refinement step costs and gains", "",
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
    print(f"\nwrote {path}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--quick", action="store_true", help="fewer images and scans")
    ap.add_argument("--no-table-file", action="store_true", help="do not write docs/mri-speed-accuracy.md")
    args = ap.parse_args(argv)
    print("bench_tracers: timings on a shared, loaded 2-core machine (pessimistic)")
    snrs = (3, 5, 10, 20, 50)
    loc_rows = bench_location(snrs, 2 if args.quick else 4, None)
    link_results, tracers, truth, series, scan0 = bench_linking(args.quick, None)
    setting_rows = bench_settings(args.quick, tracers, truth, series, scan0, None)
    full = bench_full_series(args.quick)
    snr_rows = bench_end_to_end_snr(args.quick)
    if not args.no_table_file:
        write_table(loc_rows, link_results, setting_rows, full, ROOT / "docs" / "mri-speed-accuracy.md", snr_rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
