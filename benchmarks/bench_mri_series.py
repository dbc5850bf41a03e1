#!/usr/bin/env python3
"""The MRI pipeline on the realistic renderer's full-height 20-scan series (issue 12, item 4).

Renders the open_y066 scene at the paper's acquisition with the realistic seeds of
``data_synthetic.mri.Acquisition`` (tilted ellipsoids of aspect ratio 1 .. 1.5, size and
oil-content spread, coil sensitivity +-30 %, k-space truncation beside the PSF, Rician
noise): 20 scans x 42 slices x 263 x 256 px.  The field is
``data_synthetic.mri.smooth_band_field(scene)`` (default; an erf step across the
narrow band) or a field file given with ``--field`` (for example the Monte Carlo field
``data_synthetic/reference/mri_open_y066/field.nc``).  Prints and writes to
docs/mri-series-realistic.md:

1. the time to render the 20 scans;
2. the series accuracy of ``granmri.mri.analyze`` at its defaults against the truth:
   wrong links (links joining two different true seeds, of the links whose two ends
   match a true seed within 0.5 mm), links found, D RMS against the field the tracers
   moved with, the largest |zone-centre difference| over the heights, tracer position
   errors (in-plane RMS, height RMS) -- for the realistic seeds and, for comparison,
   the idealised spheres of ``Acquisition.ideal()`` (the renderer before issue 12);
   bars: <= 1 % wrong links, D RMS <= 0.01, zone centre within 0.1 mm at every height;
3. the partial-volume height fit of ``locate_scan`` on one scan of the realistic
   renderer (16 slices, 25 mm field of view, two seeds): height RMS for the fit with
   an effective diameter per seed (``z_method="fit"``, default), the fixed-diameter
   sphere fit and the plain centroid, at slice thickness 0.8 (= spacing), 1.2 and
   0.6 mm with 0.8 mm spacing; bar: a quarter of the spacing (0.2 mm).

4. the bottom row in detail (tracer centres reach it only from half a diameter, 0.375 mm,
   up): its zone centre measured, by the model over the part of the cells tracer centres
   reach (the comparison's default) and over the whole cells, and by the binned truth;
   the largest difference above it either way;
5. the bottom row's sampling by the seeds alone (``--sampling N`` seeds, default 30: the
   true tracks of ``data_synthetic.mri.true_tracks`` binned as ``analyze`` bins): the
   mean and spread over seeds of its zone-centre difference against the model over the
   reach and over the whole cells.

Run: python3 run.py bench benchmarks/bench_mri_series.py [--quick] [--field FIELD.nc]
[--sampling N] [--no-ideal] [--no-heights] (``--quick``: 8 scans, no idealised-seed row
and no sampling study; the docs are written only by a full run).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _doc import recorder, write_doc_section  # noqa: E402
from bench_tracers import link_quality, truth_ids  # noqa: E402

DOC = ROOT / "docs" / "mri-series-realistic.md"


def position_errors(tracks, truth, tol=0.5):
    """In-plane and height RMS (mm) of located tracers matched to the truth of their scan."""
    dxy, dz = [], []
    for s in np.unique(tracks["scan"]):
        a = tracks[tracks["scan"] == s]
        b = truth[truth["scan"] == s]
        d, i = cKDTree(b[["x", "y", "z"]].to_numpy()).query(a[["x", "y", "z"]].to_numpy())
        ok = d < tol
        bb = b.iloc[i[ok]]
        dxy.append(np.hypot(a["x"].to_numpy()[ok] - bb["x"].to_numpy(), a["y"].to_numpy()[ok] - bb["y"].to_numpy()))
        dz.append(a["z"].to_numpy()[ok] - bb["z"].to_numpy())
    dxy, dz = np.concatenate(dxy), np.concatenate(dz)
    return float(np.sqrt(np.mean(dxy ** 2))), float(np.sqrt(np.mean(dz ** 2)))


def seed_sem(links, fld):
    """D_sem of each cell with the seeds, not the links, as the independent samples: a seed
    stays at its (y, z) and gives up to n_scans - 1 links in one cell, so the spread of its
    links measures the location noise but not the sampling of D by the seeds' positions.
    Each link is moved to its cell centre along the field's gradient (as
    ``granmri.mri.analyze`` bins), each seed's links in a cell averaged, and the cell's
    standard error is the spread of those seed means over sqrt(seeds), at least the
    field's D_sem.  Returns (the D_sem array, the median number of links per seed in a cell)."""
    from granmri.fields import cell_edges
    from granmri.tracers import fill_table

    yc, zc = fld["y"].values, fld["z"].values
    ey, ez = cell_edges(yc), cell_edges(zc)
    iy = np.searchsorted(ey, links["y"].to_numpy(), side="right") - 1
    iz = np.searchsorted(ez, links["z"].to_numpy(), side="right") - 1
    ok = (iy >= 0) & (iy < yc.size) & (iz >= 0) & (iz < zc.size)
    iy, iz = iy[ok], iz[ok]
    F = fill_table(fld["D"].values)
    gz, gy = np.gradient(F, zc, axis=0), np.gradient(F, yc, axis=1)
    v = (links["D"].to_numpy()[ok] + gy[iz, iy] * (yc[iy] - links["y"].to_numpy()[ok])
         + gz[iz, iy] * (zc[iz] - links["z"].to_numpy()[ok]))
    import pandas as pd

    t = pd.DataFrame({"iz": iz, "iy": iy, "p": links["particle"].to_numpy()[ok], "v": v})
    per_seed = t.groupby(["iz", "iy", "p"]).v.agg(["mean", "size"]).reset_index()
    cell = per_seed.groupby(["iz", "iy"]).agg(sd=("mean", "std"), n=("mean", "size"), links=("size", "sum")).reset_index()
    sem = np.full(fld["D"].shape, np.nan)
    sem[cell.iz, cell.iy] = (cell.sd / np.sqrt(cell.n)).to_numpy()
    S = fld["D_sem"].transpose("z", "y").values
    sem = np.where(np.isfinite(sem), np.fmax(sem, S), S)
    return sem, float(np.median(cell.links / cell.n))


def series_accuracy(field, scene, acq, seed, label, print):
    from data_synthetic.mri import render_series
    from granmri.compare import compare_fields
    from granmri.mri import analyze, displacement_field

    t0 = time.perf_counter()
    rendered = render_series(field, scene, seed=seed, acquisition=acq)
    t_render = time.perf_counter() - t0
    series, truth = rendered.series, rendered.truth
    t0 = time.perf_counter()
    res = analyze(series)
    t_an = time.perf_counter() - t0
    q = link_quality(res.tracks, "particle", truth_ids(res.tracks, truth), truth)
    # the zone centres fitted to the tracers at their own positions (the default since
    # 2026-12-20, granmri.profiles.tracer_zone_table) and, beside them, the cell fits (before)
    cmp = compare_fields(res.field, field)
    cells = compare_fields(res.field, field, tracers=False)
    dcl = np.array([r["diff"] for r in cells["zone_center_diff"]])
    zcl = np.array([r["z_score"] for r in cells["zone_center_diff"]])
    zs_c = np.array([r["z"] for r in cells["zone_center_diff"]])
    mc = model_centres(field, res.field)
    own = res.field["zone_centre"].values - mc
    own_ok = np.isfinite(own)
    dc = np.array([r["diff"] for r in cmp["zone_center_diff"]])
    zs = np.array([r["z"] for r in cmp["zone_center_diff"]])
    zsc = np.array([r["z_score"] for r in cmp["zone_center_diff"]])
    # the truth measured by the same estimator at the same cells: every true seed's true
    # displacement binned as analyze bins the measured links (perfect location, heights and
    # linking); measured - this is the pipeline's own error, this - the field the sampling's
    t_bin = displacement_field(truth, step=series.step, cell_width=res.summary["cell_width_mm"],
                               slice_z=series.slice_z, scene=series.meta["scene"] if isinstance(series.meta.get("scene"), dict) else None)
    assert np.allclose(t_bin["y"], res.field["y"]) and np.allclose(t_bin["z"], res.field["z"])
    vs_truth = compare_fields(res.field, t_bin)
    vs_truth_cells = compare_fields(res.field, t_bin, tracers=False)
    # the centre differences over the measured fit's error alone (the tracers moved with the
    # field itself, so the field's own Monte Carlo noise is not a difference), with the
    # links as the independent samples (D_sem of analyze) and with the seeds
    zm = np.array([r["diff"] / r["measured_err"] for r in cells["zone_center_diff"]])
    zmt = np.array([r["diff"] / r["measured_err"] for r in cmp["zone_center_diff"]])
    sem, links_per_seed = seed_sem(res.links, res.field)
    by_seed = compare_fields(res.field.assign(D_sem=(("z", "y"), sem)), field, tracers=False)
    zsd = np.array([r["diff"] / r["measured_err"] for r in by_seed["zone_center_diff"]])
    dsd = np.array([r["diff"] for r in by_seed["zone_center_diff"]])
    dt = np.array([r["diff"] for r in vs_truth["zone_center_diff"]])
    zt = np.array([r["diff"] / r["measured_err"] for r in vs_truth["zone_center_diff"]])
    samp = compare_fields(t_bin, field)
    ds_ = np.array([r["diff"] for r in samp["zone_center_diff"]])
    # the same with unweighted erf fits on both sides (without D_sem): where the field is not
    # an erf (the Monte Carlo band in the upper half) the centre depends on the fit's weights
    plain = compare_fields(res.field.drop_vars("D_sem", errors="ignore"), field.drop_vars("D_sem", errors="ignore"),
                           tracers=False)
    du = np.array([r["diff"] for r in plain["zone_center_diff"]])
    n_heights = res.field["z"].size
    # the model over the whole cells (the comparison before 2026-12-20) beside the model over
    # the part of each cell that tracer centres reach (the default): the bottom row in detail
    whole = compare_fields(res.field, field, reach=False, tracers=False)
    dw = np.array([r["diff"] for r in whole["zone_center_diff"]])
    bottom = bottom_row(res.field, field, t_bin, cells, whole, vs_truth_cells)
    b0 = cmp["zone_center_diff"][0]
    bottom["text_tracers"] = (f"the tracer fits: measured {b0['measured']:.3f} (s.e. {b0['measured_err']:.3f}), the model at "
                              f"the same tracers {b0['reference']:.3f} (diff {b0['diff']:+.3f}, {b0['z_score']:+.1f} s.e.), "
                              f"the model's own centre {mc[0]:.3f} (diff {own[0]:+.3f}), the "
                              f"true tracks' tracer fit {vs_truth['zone_center_diff'][0]['reference']:.3f} (the pipeline's "
                              f"own error {vs_truth['zone_center_diff'][0]['diff']:+.3f})")
    xy, zr = position_errors(res.tracks, truth)
    row = dict(label=label, render_s=t_render, analysis_s=t_an, wrong_pct=q["wrong_pct"], found_pct=q["found_pct"],
               links=q["links"], rms=cmp["rms"], n_cells=cmp["n_cells"], zone_max=float(np.abs(dc).max()),
               zone_at=float(zs[np.argmax(np.abs(dc))]), n_zone=int(dc.size), n_heights=int(n_heights),
               zone_max_unweighted=float(np.abs(du).max()), n_zone_unweighted=int(du.size),
               xy_rms=xy, z_rms=zr, shape=series.load(0).shape, n_scans=len(series), slice_z=series.slice_z,
               z_max=float(np.nanmax(np.abs(zsc))), z_rms_score=float(np.sqrt(np.nanmean(zsc ** 2))),
               rms_truth=vs_truth["rms"], zone_max_truth=float(np.abs(dt).max()), n_zone_truth=int(dt.size),
               rms_sampling=samp["rms"], zone_max_sampling=float(np.abs(ds_).max()),
               zm_max=float(np.nanmax(np.abs(zm))), zm_rms=float(np.sqrt(np.nanmean(zm ** 2))),
               zmt_max=float(np.nanmax(np.abs(zmt))), zmt_rms=float(np.sqrt(np.nanmean(zmt ** 2))),
               zmt_sd=float(np.nanstd(zmt, ddof=1)),
               zsd_max=float(np.nanmax(np.abs(zsd))), zsd_rms=float(np.sqrt(np.nanmean(zsd ** 2))),
               zone_max_seed_weights=float(np.abs(dsd).max()), links_per_seed=links_per_seed,
               zt_rms=float(np.sqrt(np.nanmean(zt ** 2))), zt_max=float(np.nanmax(np.abs(zt))),
               per_height=list(zip(zs.tolist(), dc.tolist(), zsc.tolist())),
               rms_whole=whole["rms"], zone_max_whole=float(np.abs(dw).max()),
               zone_at_whole=float(np.array([r["z"] for r in whole["zone_center_diff"]])[np.argmax(np.abs(dw))]),
               others_max=float(np.abs(dcl[1:]).max()), others_max_whole=float(np.abs(dw[1:]).max()),
               worse_heights=int(np.sum(np.abs(dcl[1:]) > np.abs(dw[1:]) + 1e-9)), bottom=bottom,
               pull_sd=float(np.nanstd(zsc, ddof=1)),
               zone_max_cells=float(np.abs(dcl).max()), zone_at_cells=float(zs_c[np.argmax(np.abs(dcl))]),
               n_zone_cells=int(dcl.size), z_max_cells=float(np.nanmax(np.abs(zcl))),
               z_rms_cells=float(np.sqrt(np.nanmean(zcl ** 2))), pull_sd_cells=float(np.nanstd(zcl, ddof=1)),
               own_max=float(np.nanmax(np.abs(own))), own_at=float(res.field["z"].values[own_ok][np.argmax(np.abs(own[own_ok]))]),
               n_own=int(own_ok.sum()), estimator=cmp["zone_estimator"],
               per_height_cells=list(zip(zs_c.tolist(), dcl.tolist(), zcl.tolist())))
    print(f"{label}: {row['n_scans']} scans of {row['shape']} rendered in {t_render:.1f} s; analysis {t_an:.1f} s")
    print(f"  wrong links {q['wrong_pct']:.2f} % of {q['links']} (bar <= 1 %: {'PASS' if q['wrong_pct'] <= 1 else 'FAIL'}), "
          f"links found {q['found_pct']:.1f} %")
    print(f"  D RMS vs truth {cmp['rms']:.4f} over {cmp['n_cells']} cells (bar <= 0.01: "
          f"{'PASS' if cmp['rms'] <= 0.01 else 'FAIL'})")
    print(f"  zone centre ({cmp['zone_estimator']} fits, the model at the same tracers) max |diff| {row['zone_max']:.3f} mm "
          f"at z = {row['zone_at']:.2f} mm over {dc.size} of {n_heights} heights (bar <= 0.1 mm at every height: "
          f"{'PASS' if row['zone_max'] <= 0.1 and dc.size == n_heights else 'FAIL'})")
    print(f"  zone centre / its standard error (measured and model fits): max |z| {row['z_max']:.2f}, "
          f"RMS {row['z_rms_score']:.2f}, sd {row['pull_sd']:.2f} over {zsc.size} heights")
    print(f"  the tracer fits against the model's own centre (its D over each row's reach, erf fit on a fine grid): "
          f"max |diff| {row['own_max']:.3f} mm at z = {row['own_at']:.2f} mm over {row['n_own']} heights")
    print(f"  the cell fits (before 2026-12-20): zone centre max |diff| {row['zone_max_cells']:.3f} mm at z = "
          f"{row['zone_at_cells']:.2f} mm over {dcl.size} heights; diff / s.e. max |z| {row['z_max_cells']:.2f}, "
          f"RMS {row['z_rms_cells']:.2f}, sd {row['pull_sd_cells']:.2f}")
    print(f"  the tracer fits over the measured fit's error alone (the tracers moved with this very field): max |z| "
          f"{row['zmt_max']:.2f}, RMS {row['zmt_rms']:.2f}, sd {row['zmt_sd']:.2f}")
    print(f"  the cell fits over the measured fit's error alone: max |z| {row['zm_max']:.1f}, RMS {row['zm_rms']:.2f}; "
          f"with the seeds as the independent samples of D_sem ({links_per_seed:.0f} links per seed in a cell): "
          f"max |z| {row['zsd_max']:.1f}, RMS {row['zsd_rms']:.2f} (zone centre max |diff| with these weights "
          f"{row['zone_max_seed_weights']:.3f} mm)")
    print(f"  zone centre max |diff| with unweighted erf fits on both sides: {row['zone_max_unweighted']:.3f} mm "
          f"over {du.size} heights")
    print(f"  against the truth binned by the same estimator (true seeds, true displacements): D RMS "
          f"{row['rms_truth']:.4f}, zone centre max |diff| {row['zone_max_truth']:.3f} mm over {dt.size} heights "
          f"(over the measured fit's error: max |z| {row['zt_max']:.1f}, RMS {row['zt_rms']:.2f}); "
          f"that binned truth against the field: D RMS {row['rms_sampling']:.4f}, zone centre max |diff| "
          f"{row['zone_max_sampling']:.3f} mm")
    print(f"  tracer position RMS: in-plane {xy * 1000:.1f} um, height {zr * 1000:.1f} um")
    print(f"  the model over the whole cells instead of the part tracer centres reach: D RMS {whole['rms']:.4f}, "
          f"zone centre max |diff| {row['zone_max_whole']:.3f} mm at z = {row['zone_at_whole']:.2f} mm; above the "
          f"bottom row max |diff| {row['others_max']:.3f} (reach) / {row['others_max_whole']:.3f} (whole) mm, "
          f"{row['worse_heights']} heights worse with the reach")
    print("  " + bottom["text"])
    print("  bottom row, " + bottom["text_tracers"])
    return row


def model_centres(field, like, *, step=0.02):
    """The model's own zone centre at each profile (row) of ``like``: the erf fit
    (:func:`granmri.profiles.fit_erf`, unweighted) of the model's D averaged over the part
    of the row that tracer centres reach (nine heights), on a ``step`` mm grid of y inside
    the reach; independent of where any tracer sits (the "truth" of a single realization's
    estimate; the paired comparison of ``compare_fields`` reads the model at the tracers)."""
    from granmri.fields import cell_reach, values_at
    from granmri.profiles import fit_erf

    ylo, yhi, _ = cell_reach(like, "y")
    yy = np.arange(ylo.min(), yhi.max() + 1e-9, step)
    out = []
    for a, b in zip(*cell_reach(like, "z")[:2]):
        # the model read as compare_fields reads it at the tracers
        D = np.mean([values_at(field, yy, np.full_like(yy, z)) for z in np.linspace(a, b, 9)], axis=0)
        fit = fit_erf(yy, D)
        out.append(fit.center if fit.ok else np.nan)
    return np.array(out)


def bottom_row(measured, field, t_bin, cmp, whole, vs_truth):
    """The bottom row in detail: its zone centre measured, by the model over the part of the
    cells tracer centres reach and over the whole cells, and by the binned truth; D of the
    cells where the model's reach mean is neither plateau (0.05 .. 0.95).  Returns a dict
    (numbers in mm and D) with a one-line ``text``."""
    from granmri.fields import cell_means

    def first(c, key):
        r = c["zone_center_diff"]
        return r[0][key] if r and abs(r[0]["z"] - float(measured["z"][0])) < 1e-9 else float("nan")

    lo, hi = float(measured["z_reach_lo"][0]), float(measured["z_reach_hi"][0])
    reach = cell_means(field["D"], measured).values[0]
    wholeD = cell_means(field["D"], measured, reach=False).values[0]
    cols = np.nonzero((reach > 0.05) & (reach < 0.95))[0]
    out = dict(z=float(measured["z"][0]), reach=(lo, hi), measured=first(cmp, "measured"),
               model_reach=first(cmp, "reference"), model_whole=first(whole, "reference"),
               binned_truth=first(vs_truth, "reference"), err=first(cmp, "measured_err"),
               y=measured["y"].values[cols].tolist(), D=measured["D"].values[0, cols].tolist(),
               D_truth=t_bin["D"].values[0, cols].tolist(), D_reach=reach[cols].tolist(),
               D_whole=wholeD[cols].tolist(), n_tracks=measured["n_tracks"].values[0, cols].tolist())
    f = lambda v: ", ".join(f"{x:.3f}" for x in v)  # noqa: E731
    out["text"] = (f"bottom row z = {out['z']:.1f} mm (tracer centres reach z {lo:.3f} .. {hi:.3f} mm): zone centre "
                   f"measured {out['measured']:.3f} (fit s.e. {out['err']:.3f}), model over the reach "
                   f"{out['model_reach']:.3f} (diff {out['measured'] - out['model_reach']:+.3f}), over the whole cell "
                   f"{out['model_whole']:.3f} (diff {out['measured'] - out['model_whole']:+.3f}), binned truth "
                   f"{out['binned_truth']:.3f} (the pipeline's own error {out['measured'] - out['binned_truth']:+.3f}); "
                   f"cells y {f(out['y'])} mm: D measured {f(out['D'])}, binned truth {f(out['D_truth'])}, model over "
                   f"the reach {f(out['D_reach'])}, over the whole cell {f(out['D_whole'])}, tracers "
                   f"{', '.join(str(int(n)) for n in out['n_tracks'])}")
    return out


def bottom_row_sampling(field, scene, acq, slice_z, seeds, print):
    """The sampling of the zone centre by the seeds alone: for each seed the true tracks of
    the series (``data_synthetic.mri.true_tracks``: perfect location, heights and linking)
    binned as ``analyze`` bins, with four estimators of the zone-centre difference at every
    height: the cell fits against the model over the part of the cells tracer centres reach
    (``reach``, the comparison before 2026-12-20) and over the whole cells (``whole``), the
    tracer fits against the model read at the same tracers (``tracers``, the comparison
    since), and the tracer fits against the model's own centre (``own``,
    :func:`model_centres`: what a single realization's centre scatters by around the
    model's).  Prints and returns per estimator the bottom row's mean and standard
    deviation over the seeds, its fraction within 0.1 mm, the fraction of seeds with every
    height within 0.1 mm, the worst height's fraction, the pulls (difference over the
    measured fit's standard error: the tracers moved with this very field, so its own Monte
    Carlo noise is no difference; sd at the bottom row and over all heights), the mean measured D of the
    bottom-row cells where the model is neither plateau beside the model's two means, and
    the median standard deviation above the bottom row."""
    from data_synthetic.mri import true_tracks
    from granmri.compare import compare_fields
    from granmri.fields import cell_means
    from granmri.mri import displacement_field

    keys = ("reach", "whole", "tracers", "own")
    diffs = {k: [] for k in keys}
    pulls = {k: [] for k in keys}
    Ds = []
    own_c = None
    nz = None
    for s in seeds:
        tr = true_tracks(field, scene, seed=int(s), acquisition=acq)
        fld = displacement_field(tr, step=acq.step, cell_width=float(scene.width), slice_z=slice_z,
                                 scene=scene.to_dict())
        nz = fld["z"].size
        if own_c is None:
            own_c = model_centres(field, fld)
        for key, kw in (("reach", dict(tracers=False)), ("whole", dict(tracers=False, reach=False)), ("tracers", {})):
            c = compare_fields(fld, field, **kw)
            d, p = np.full(nz, np.nan), np.full(nz, np.nan)
            idx = np.searchsorted(fld["z"].values, [r["z"] for r in c["zone_center_diff"]])
            d[idx] = [r["diff"] for r in c["zone_center_diff"]]
            p[idx] = [r["diff"] / r["measured_err"] for r in c["zone_center_diff"]]
            diffs[key].append(d)
            pulls[key].append(p)
        d = fld["zone_centre"].values - own_c
        diffs["own"].append(d)
        pulls["own"].append(d / fld["zone_centre_err"].values)
        Ds.append(fld["D"].values[0])
    reachD = cell_means(field["D"], fld).values[0]
    wholeD = cell_means(field["D"], fld, reach=False).values[0]
    cols = np.nonzero((reachD > 0.05) & (reachD < 0.95))[0]
    Ds = np.array(Ds)[:, cols]
    out = dict(n=len(seeds), cols=fld["y"].values[cols].tolist(), D_mean=np.nanmean(Ds, 0).tolist(),
               D_se=(np.nanstd(Ds, 0, ddof=1) / np.sqrt(np.isfinite(Ds).sum(0))).tolist(),
               D_reach=reachD[cols].tolist(), D_whole=wholeD[cols].tolist(), z=fld["z"].values.tolist())
    for key in keys:
        d = np.array(diffs[key])
        p = np.array(pulls[key])
        ok = np.isfinite(d[:, 0])
        within = np.where(np.isfinite(d), np.abs(d) <= 0.1, False)
        per_h = within.mean(0)
        out[key] = dict(mean=float(d[ok, 0].mean()), sd=float(d[ok, 0].std(ddof=1)), within=float(within[:, 0].mean()),
                        n=int(ok.sum()), above_sd=float(np.median(np.nanstd(d[:, 1:], 0, ddof=1))),
                        above_mean_max=float(np.nanmax(np.abs(np.nanmean(d[:, 1:], 0)))),
                        all_within=float(within.all(1).mean()), worst_within=float(per_h.min()),
                        worst_at=float(fld["z"].values[np.argmin(per_h)]),
                        pull_sd_bottom=float(np.nanstd(p[:, 0], ddof=1)),
                        pull_sd=float(np.nanstd(p[np.isfinite(p)], ddof=1)),
                        pull_rms=float(np.sqrt(np.nanmean(p ** 2))),
                        max_abs=float(np.nanmax(np.abs(d))), per_height_within=per_h.tolist())
    f = lambda v: ", ".join(f"{x:.3f}" for x in v)  # noqa: E731
    print(f"zone-centre sampling by the seeds alone (true tracks of {out['n']} seeds {seeds[0]}..{seeds[-1]}, binned as "
          f"analyze bins): bottom-row cells y {f(out['cols'])} mm: mean measured D {f(out['D_mean'])} (s.e. "
          f"{f(out['D_se'])}); model over the reach {f(out['D_reach'])}, over the whole cell {f(out['D_whole'])}")
    names = {"reach": "cell fits, the model over the reach", "whole": "cell fits, the model over the whole cells",
             "tracers": "tracer fits, the model at the same tracers", "own": "tracer fits, the model's own centre"}
    for key in keys:
        o = out[key]
        print(f"  {names[key]}: bottom-row diff {o['mean']:+.3f} +- {o['sd']:.3f} mm (mean, sd over {o['n']} seeds; "
              f"s.e. of the mean {o['sd'] / np.sqrt(o['n']):.3f}), within 0.1 mm in {100 * o['within']:.0f} %; every height "
              f"within 0.1 mm in {100 * o['all_within']:.0f} % of seeds (worst height z {o['worst_at']:.1f}: "
              f"{100 * o['worst_within']:.0f} %; largest |diff| {o['max_abs']:.3f} mm); pull sd {o['pull_sd_bottom']:.2f} "
              f"(bottom row), {o['pull_sd']:.2f} (all heights, RMS {o['pull_rms']:.2f}); above the bottom row: median sd "
              f"{o['above_sd']:.3f} mm, largest |mean| {o['above_mean_max']:.3f} mm")
    return out


def height_fit_table(print, seeds=(0, 1)):
    from data_synthetic.mri import render_series, smooth_band_field
    from granmri.tracers import locate_scan
    from model import load_scene

    scene = load_scene("open_y066")
    f = smooth_band_field(scene)
    zr = (6.0, 18.0)
    rows = []
    print(f"{'thickness / spacing mm':<24} {'z_method':<10} {'height RMS mm':>14} {'bias mm':>8} {'found %':>8} "
          f"{'bar 0.2 mm':>10}")
    for th in (0.8, 1.2, 0.6):
        for zm in ("fit", "sphere", "centroid"):
            dz_all, found = [], []
            for s in seeds:
                r = render_series(f, scene, seed=s, n_scans=2, z_range=zr, fov_x=25.0, slice_thickness=th)
                scan = r.series.load(0)
                t = r.truth[r.truth.scan == 0]
                t = t[(t.z > zr[0] + 0.5) & (t.z < zr[1] - 0.5) & (t.x_px > 5) & (t.x_px < scan.data.shape[2] - 5)]
                df = locate_scan(scan, z_method=zm)
                P = np.column_stack([t.x_px * 0.156, t.y_px * 0.156, t.z])
                d, i = cKDTree(df[["x_image", "y_image", "z"]].to_numpy()).query(P)
                ok = d < 0.5
                dz_all.append(df.z.to_numpy()[i[ok]] - t.z.to_numpy()[ok])
                found.append(ok.mean())
            dz = np.concatenate(dz_all)
            rms = float(np.sqrt(np.mean(dz ** 2)))
            rows.append((th, zm, rms, float(dz.mean()), 100 * float(np.mean(found))))
            print(f"{f'{th:.1f} / 0.8':<24} {zm:<10} {rms:>14.4f} {dz.mean():>8.4f} {100 * np.mean(found):>8.1f} "
                  f"{'PASS' if rms <= 0.2 else 'FAIL':>10}")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--field", default=None, help="field .nc of the open_y066 cell (default: smooth_band_field)")
    ap.add_argument("--seed", type=int, default=9)
    ap.add_argument("--sampling", type=int, default=None,
                    help="seeds of the bottom-row sampling study (true tracks only; default 30, 0 with --quick)")
    ap.add_argument("--no-ideal", action="store_true", help="skip the idealised-sphere row")
    ap.add_argument("--no-heights", action="store_true", help="skip the partial-volume height table")
    args = ap.parse_args(argv)
    from data_synthetic.mri import Acquisition, smooth_band_field
    from granmri.fields import load_field
    from model import load_scene

    lines = []
    pr = recorder(lines)
    scene = load_scene("open_y066")
    if args.field:
        fp = Path(args.field).resolve()
        field, fname = load_field(fp), f"the field {fp.relative_to(ROOT) if fp.is_relative_to(ROOT) else fp}"
    else:
        field, fname = smooth_band_field(scene), "data_synthetic.mri.smooth_band_field(open_y066)"
    n = 8 if args.quick else 20
    load = os.getloadavg()[0]
    pr(f"open_y066, {fname}, seed {args.seed}, {n} scans, full height and field of view; "
       f"{os.cpu_count()} cores, load average {load:.1f}")
    rows = [series_accuracy(field, scene, Acquisition(n_scans=n), args.seed, "realistic seeds (Acquisition())", pr)]
    if not (args.quick or args.no_ideal):
        rows.append(series_accuracy(field, scene, Acquisition.ideal(n_scans=n), args.seed,
                                    "idealised spheres (Acquisition.ideal())", pr))
    pr("")
    pr("zone centre difference per height (realistic seeds), mm:")
    pr("  " + ", ".join(f"z {z:.1f}: {d:+.3f} ({zz:+.1f} se)" for z, d, zz in rows[0]["per_height"]))
    n_samp = (0 if args.quick else 30) if args.sampling is None else args.sampling
    samp = None
    if n_samp > 0:
        pr("")
        acq = Acquisition(n_scans=n)
        samp = bottom_row_sampling(field, scene, acq, rows[0]["slice_z"], list(range(1000, 1000 + n_samp)), pr)
    hrows = []
    if not args.no_heights:
        pr("")
        pr("partial-volume heights of locate_scan on one scan (realistic seeds, z 6 .. 18 mm, 25 mm FOV, seeds 0, 1):")
        hrows = height_fit_table(pr)
    if args.quick or args.no_ideal or args.no_heights or n_samp == 0:
        print("(a partial run: docs not written)")
        return 0
    md = [f"Command: `python3 run.py bench benchmarks/bench_mri_series.py{' --field ' + args.field if args.field else ''}` "
          f"({fname}; seed {args.seed}; {os.cpu_count()} cores, load average {load:.1f}).", "",
          "Full-height 20-scan series of open_y066 (42 slices x 263 x 256 px), `granmri.mri.analyze` at its "
          "defaults against the truth.  Bars (issue 12): wrong links <= 1 %, D RMS <= 0.01, zone centre within "
          "0.1 mm at every height.", "",
          "| seeds | render s | analysis s | wrong links % | links found % | D RMS | cells | zone centre max mm, "
          "tracer fits (heights) | max (RMS; sd) of centre diff / its s.e. | the same over the measured s.e. only | "
          "cell fits (before): zone centre max mm "
          "(heights), max (RMS; sd) of diff / s.e. | tracer fits vs the model's own centre: max mm (heights) | "
          "cell fits, measured s.e. only: D_sem, seed_sem | cell fits, unweighted | vs the binned truth: D RMS, "
          "zone centre max mm, max (RMS) of diff / measured s.e. | binned truth vs field: D RMS, zone centre max mm | in-plane RMS um | height RMS um |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['label']} | {r['render_s']:.1f} | {r['analysis_s']:.1f} | {r['wrong_pct']:.2f} | "
                  f"{r['found_pct']:.1f} | {r['rms']:.4f} | {r['n_cells']} | {r['zone_max']:.3f} at z {r['zone_at']:.1f} "
                  f"({r['n_zone']}/{r['n_heights']}) | {r['z_max']:.1f} ({r['z_rms_score']:.2f}; {r['pull_sd']:.2f}) | "
                  f"{r['zmt_max']:.1f} ({r['zmt_rms']:.2f}; {r['zmt_sd']:.2f}) | "
                  f"{r['zone_max_cells']:.3f} at z {r['zone_at_cells']:.1f} ({r['n_zone_cells']}), {r['z_max_cells']:.1f} "
                  f"({r['z_rms_cells']:.2f}; {r['pull_sd_cells']:.2f}) | {r['own_max']:.3f} at z {r['own_at']:.1f} "
                  f"({r['n_own']}) | "
                  f"{r['zm_max']:.1f} ({r['zm_rms']:.2f}); {r['zsd_max']:.1f} ({r['zsd_rms']:.2f}) | "
                  f"{r['zone_max_unweighted']:.3f} ({r['n_zone_unweighted']}) | "
                  f"{r['rms_truth']:.4f}, {r['zone_max_truth']:.3f} ({r['n_zone_truth']}), {r['zt_max']:.1f} "
                  f"({r['zt_rms']:.2f}) | "
                  f"{r['rms_sampling']:.4f}, {r['zone_max_sampling']:.3f} | "
                  f"{r['xy_rms'] * 1000:.1f} | {r['z_rms'] * 1000:.1f} |")
    md += ["", "The zone centres (since 2026-12-20) are erf fits to the tracers themselves: one point per tracer and "
           "height row, its links' mean D at its own mean (y, z), weighted by that mean's error, the tracers' y moved "
           "along the centre line's slope to the row's height (`granmri.profiles.tracer_points`, "
           "`tracer_zone_table`; `analyze` stores them in the field: `zone_centre`, `zone_centre_err`, ..., and the "
           "points, `granmri.profiles.add_tracer_zones`), and `compare_fields` reads the model at the same tracers "
           "(bilinear, as the renderer moves them) and fits it with the same weights; the error of a difference is the "
           "larger of the measured fit's own (from the tracers' D and position errors) and the sandwich (HC2) error of "
           "the paired residuals, measured minus model at each tracer less the two fits (the model's shape, erf or not, "
           "is shared by both fits).  A cell mean at a step narrower than a cell depends on where in the cell its few "
           "tracers sit; a fit at the tracers' positions does not.  The model's own centre (its D averaged over each "
           "row's reach, erf fit on a 0.02 mm grid; `model_centres`) does not depend on the tracers: the tracer fits "
           "against it scatter by the sampling of a profile that is not an erf.  The cell fits (the comparison before): "
           "`compare_fields(..., tracers=False)`, described next; the D_sem, seed_sem, unweighted and whole-cell "
           "columns and the bottom-row detail are of the cell fits.", "",
           "The cell fits of `granmri.compare.compare_fields(tracers=False)`: the field averaged over each measured cell "
           "(`granmri.fields.cell_means`) and its zone centre measured by the same estimator as the measured "
           "field's (erf fits at the measured cells, weighted by the measured D_sem); the standard error of a "
           "centre difference combines the measured fit's (from its D_sem) and the field's own (from the Monte "
           "Carlo field's D_sem; 0 for the smooth field).  Before (to 2026-12-19) the field was taken at the cell "
           "centres and fitted with its own D_sem as weights: on the Monte Carlo band, wide and not erf-shaped "
           "above z ~ 11 mm, the centre depends on the weights by up to 0.25 mm, which was most of the old "
           "0.23 mm.  The tracers moved with this very field, so its own Monte Carlo noise is no difference "
           "between the two: the next column divides by the measured fit's error alone, once with `analyze`'s "
           "D_sem (since 2026-12-19 cluster-robust with the seed as the cluster, at least the links' sd / "
           "sqrt(n); before, every link an independent sample: 10.2 (3.54) on the realistic seeds) and once with "
           "`seed_sem` (the unweighted seed means' spread over sqrt(seeds), at least D_sem; larger than the "
           "cluster-robust error of the link-weighted D where the seeds' link counts differ; a seed stays at its (y, z) and gives about a dozen links in one cell, so the spread of "
           "its links measures the location noise, not the sampling of D by where the seeds sit; with the "
           "paper's 1 seed / 8 mm^3 a 1 x 0.8 mm cell holds about 6 seeds (median; about 70 links), so this "
           "standard error is itself uncertain).  Beside it: unweighted fits on both sides, and the truth "
           "binned by the same estimator (every true seed's true displacement, binned as `analyze` bins the "
           "links: measured minus this is the pipeline's own error; and that binned truth against the field, "
           "fitted with its own weights: the sampling by the seeds).", "",
           "Beside the walls (since 2026-12-20) a tracer's centre stays half a diameter (0.375 mm) from the "
           "bottom, the side walls and the top: the bottom row of 0.8 mm is sampled only from 0.375 mm up.  "
           "`analyze` records that reach per cell (`granmri.fields.add_reach`), its gradient correction moves the "
           "samples to the reach's centre (before: to the cell centre, an extrapolation into the strip no tracer "
           "reaches), the bottom slab's seeds rest on the bottom in the height fit (`locate_scan(bottom=0)`; "
           "before, a seed wholly inside the lowest slab was put at z = 0: 15 % of the bottom row's tracers, "
           "height RMS there 0.19 mm), and the comparison averages the model over the same part of each cell.  "
           "Bottom row (realistic seeds): " + rows[0]["bottom"]["text"] + ".  The model over the whole cells "
           f"instead: D RMS {rows[0]['rms_whole']:.4f}, zone centre max |diff| {rows[0]['zone_max_whole']:.3f} mm "
           f"at z {rows[0]['zone_at_whole']:.1f}; above the bottom row max |diff| {rows[0]['others_max']:.3f} mm "
           f"(reach) / {rows[0]['others_max_whole']:.3f} mm (whole cells), {rows[0]['worse_heights']} heights "
           "worse with the reach.  Bottom row, " + rows[0]["bottom"]["text_tracers"] + ".", ""]
    if samp is not None:
        md += [f"Zone-centre sampling by the seeds alone ({samp['n']} seeds 1000..{999 + samp['n']}, "
               "`data_synthetic.mri.true_tracks`: the true tracks binned as `analyze` bins, perfect location and "
               "linking): bottom-row cells y " + ", ".join(f"{v:.1f}" for v in samp["cols"]) + " mm: mean measured D "
               + ", ".join(f"{v:.3f} +- {e:.3f}" for v, e in zip(samp["D_mean"], samp["D_se"]))
               + "; model over the reach " + ", ".join(f"{v:.3f}" for v in samp["D_reach"])
               + ", over the whole cell " + ", ".join(f"{v:.3f}" for v in samp["D_whole"]) + ".", "",
               "| estimator, against | bottom-row zone centre diff, mean +- sd over seeds, mm | bottom row within "
               "0.1 mm | every height within 0.1 mm | worst height: within 0.1 mm | largest abs diff mm | pull sd "
               "(diff / measured s.e.): bottom row, all heights | above the bottom row: median sd, largest abs mean, mm |",
               "|---|---|---|---|---|---|---|---|"]
        names = {"reach": "cell fits, the model over the reach (before)", "whole": "cell fits, the model over the whole cells",
                 "tracers": "tracer fits, the model at the same tracers (the comparison now)",
                 "own": "tracer fits, the model's own centre"}
        md += [f"| {names[k]} | {samp[k]['mean']:+.3f} +- {samp[k]['sd']:.3f} | {100 * samp[k]['within']:.0f} % | "
               f"{100 * samp[k]['all_within']:.0f} % | z {samp[k]['worst_at']:.1f}: {100 * samp[k]['worst_within']:.0f} % | "
               f"{samp[k]['max_abs']:.3f} | {samp[k]['pull_sd_bottom']:.2f}, {samp[k]['pull_sd']:.2f} | "
               f"{samp[k]['above_sd']:.3f}, {samp[k]['above_mean_max']:.3f} |" for k in ("reach", "whole", "tracers", "own")]
        md += [""]
    md += ["Zone centre difference per height (realistic seeds, tracer fits), mm (difference over its standard error): "
           + ", ".join(f"{z:.1f}: {d:+.3f} ({zz:+.1f})" for z, d, zz in rows[0]["per_height"]), "",
           "The same with the cell fits (before): "
           + ", ".join(f"{z:.1f}: {d:+.3f} ({zz:+.1f})" for z, d, zz in rows[0]["per_height_cells"]), "",
           "Partial-volume heights of `locate_scan` on one realistic scan (z 6 .. 18 mm, 25 mm field of view, "
           "seeds 0 and 1; 0.8 mm spacing); bar a quarter of the spacing, 0.2 mm:", "",
           "| thickness mm | z_method | height RMS mm | bias mm | found % |", "|---|---|---|---|---|"]
    md += [f"| {th:.1f} | {zm} | {rms:.4f} | {b:+.4f} | {fo:.1f} |" for th, zm, rms, b, fo in hrows]
    kind = "Monte Carlo field" if args.field else "smooth_band_field"
    write_doc_section(DOC, f"Realistic seeds: the full-height series ({kind}) and the height fit", md, verbatim=True)
    print(f"wrote {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
