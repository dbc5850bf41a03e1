"""From a series of MRI scans of a sheared cell to the displacement field D(y, z).

:func:`analyze` runs the whole chain: locate the tracers of every scan
(:func:`granmri.tracers.locate_series`), link them between successive scans with
a displacement prediction (:func:`granmri.tracers.link`) and bin the
x-displacements of the links divided by the slider step on a (y, z) grid in the
cell frame (:func:`displacement_field`).  Each cell's value is a clipped mean: values
farther than ``clip`` robust standard deviations (1.4826 MAD, at least
``min_spread``) from the cell's median are dropped before averaging, so a
mislinked tracer does not drag a cell's mean; ``D_sem`` is the standard deviation of
the kept values over sqrt(n).
"""

from __future__ import annotations

from dataclasses import dataclass, field as dc_field

import numpy as np
import pandas as pd

from granmri.fields import make_field
from granmri.profiles import plot_profiles, zone_table
from granmri.report import save_figure, write_json
from granmri.tracers import PAPER_TRACER_MM, _fill_table, link, locate_series

__all__ = ["Grid", "link_displacements", "displacement_field", "MRIResult", "analyze", "save_analysis",
           "zone_summary", "plot_slice_tracks", "plot_subpixel_histogram"]


@dataclass(frozen=True)
class Grid:
    """Binning of D(y, z): cell sizes in mm and the extent (None: from the data).

    Attributes
    ----------
    dy : float
        Cell size across the cell, mm.
    dz : float or None
        Cell size in height, mm (None: the slice spacing, one layer per slice).
    y_range : (float, float) or None
        Edges of the outermost cells in y, mm (None: 0..cell width).
    z_range : (float, float) or None
        Edges in z, mm (None: half a layer below the lowest and above the highest
        slice).
    """

    dy: float = 1.0
    dz: float | None = None
    y_range: tuple | None = None
    z_range: tuple | None = None


def link_displacements(tracks, step):
    """One row per link: the x-displacement divided by the slider displacement.

    Parameters
    ----------
    tracks : pandas.DataFrame
        Linked tracers (:func:`granmri.tracers.link`): ``x, y, z`` (mm),
        ``frame``, ``particle``.
    step : float
        Slider displacement per frame, mm (non-zero).

    Returns
    -------
    pandas.DataFrame
        ``y, z`` (mm, link midpoint), ``dx`` (mm), ``D`` (= dx / (step * frames
        between the two scans)), ``frame`` (of the first scan), ``particle``.
    """
    if step is None or not np.isfinite(step) or step == 0:
        raise ValueError(f"slider step must be a non-zero displacement in mm, got {step!r}: D = dx / step is undefined")
    t = tracks[tracks["particle"] >= 0].sort_values(["particle", "frame"], kind="stable")
    p = t["particle"].to_numpy()
    same = p[1:] == p[:-1]
    x, y, z, f = (t[c].to_numpy(float) for c in ("x", "y", "z", "frame"))
    dfr = (f[1:] - f[:-1])[same]
    dx = (x[1:] - x[:-1])[same]
    return pd.DataFrame({
        "y": 0.5 * (y[1:] + y[:-1])[same], "z": 0.5 * (z[1:] + z[:-1])[same],
        "dx": dx, "D": dx / (step * dfr), "frame": f[:-1][same].astype(int), "particle": p[:-1][same],
    })


def _clipped_stats(v, clip, min_spread):
    med = np.median(v)
    s = max(1.4826 * np.median(np.abs(v - med)), min_spread)
    keep = np.abs(v - med) <= clip * s
    k = v[keep]
    n = k.size
    mean = float(k.mean())
    sd = float(k.std(ddof=1)) if n > 1 else np.nan
    return mean, sd / np.sqrt(n) if n > 1 else np.nan, n, int(v.size - n)


def displacement_field(
    series_or_tracks,
    *,
    grid=Grid(),
    step=None,
    cell_width=None,
    slice_z=None,
    min_count=5,
    clip=3.0,
    min_spread=0.02,
    gradient_correction=True,
    scene=None,
    source="granmri.mri.displacement_field",
    **analyze_kw,
):
    """D(y, z) from the linked tracers of a scan series.

    Parameters
    ----------
    series_or_tracks : granmri.io.ScanSeries or pandas.DataFrame
        A series (located and linked here with :func:`analyze`) or an already
        linked tracer table in the cell frame (``x, y, z, frame, particle``).
    grid : Grid
        Cell sizes and extent.
    step : float, optional
        Slider displacement per frame, mm (default: the series' ``step``; required
        with a table).
    cell_width : float, optional
        Cell width W, mm: the default y extent 0..W (default: from the series'
        walls or the tracers' extent).
    slice_z : array_like, optional
        Slice heights, mm: the default z layers (default: the series' slice
        heights, or the distinct tracer heights rounded to 0.1 mm).
    min_count : int
        Cells with fewer kept samples get D = NaN.
    clip : float
        Outlier rejection: values farther than ``clip`` robust standard
        deviations from the cell median are dropped.
    min_spread : float
        Floor of the robust standard deviation, in units of D.
    gradient_correction : bool
        Move every sample to its cell centre along the local gradient of D (from a
        first pass) before averaging, so that tracers sitting off-centre in a cell
        of the shear zone do not bias it.
    scene : dict or object with ``to_dict()``, optional
        Stored in the field's ``scene`` attribute.
    source : str
        The field's ``source`` attribute.
    **analyze_kw
        Passed to :func:`analyze` when a series is given (``cell_width``,
        ``slice_z`` and ``source`` then come from the series).

    Returns
    -------
    xarray.Dataset
        A field (:func:`granmri.fields.make_field`) with ``D``, ``D_sem``,
        ``count`` (kept samples) and ``outliers`` (rejected samples) per cell.
    """
    if not isinstance(series_or_tracks, pd.DataFrame):
        res = analyze(series_or_tracks, grid=grid, step=step, min_count=min_count, clip=clip,
                      min_spread=min_spread, gradient_correction=gradient_correction, scene=scene, **analyze_kw)
        return res.field
    tracks = series_or_tracks
    if step is None:
        raise ValueError("displacement_field: give step= (slider displacement per scan, mm) with a tracer table")
    return _bin_links(link_displacements(tracks, step), tracks, grid=grid, cell_width=cell_width, slice_z=slice_z,
                      min_count=min_count, clip=clip, min_spread=min_spread, gradient_correction=gradient_correction,
                      scene=scene, source=source)


def _bin_links(links, tracks, *, grid, cell_width, slice_z, min_count, clip, min_spread, gradient_correction,
               scene, source):
    """The field of :func:`displacement_field` from its links (:func:`link_displacements`
    of ``tracks``; ``tracks`` gives the default extent)."""
    if cell_width is None:
        cell_width = float(np.ceil(tracks["y"].max())) if len(tracks) else 1.0
    y0, y1 = grid.y_range if grid.y_range is not None else (0.0, float(cell_width))
    if grid.z_range is not None:
        z0, z1 = grid.z_range
        dz = grid.dz or 0.8
    else:
        if slice_z is None:
            slice_z = np.unique(np.round(tracks["z"].to_numpy(), 1)) if len(tracks) else np.array([0.0])
        sz = np.sort(np.asarray(slice_z, float))
        dz = grid.dz or (float(np.median(np.diff(sz))) if sz.size > 1 else 0.8)
        z0, z1 = sz[0] - 0.5 * dz, sz[-1] + 0.5 * dz
    ny = max(1, int(round((y1 - y0) / grid.dy)))
    nz = max(1, int(round((z1 - z0) / dz)))
    ye = np.linspace(y0, y1, ny + 1)
    ze = np.linspace(z0, z1, nz + 1)
    yc = 0.5 * (ye[1:] + ye[:-1])
    zc = 0.5 * (ze[1:] + ze[:-1])
    D = np.full((nz, ny), np.nan)
    S = np.full((nz, ny), np.nan)
    C = np.zeros((nz, ny), dtype=np.int64)
    O = np.zeros((nz, ny), dtype=np.int64)
    if len(links):
        ly = links["y"].to_numpy()
        lz = links["z"].to_numpy()
        iy = np.searchsorted(ye, ly, side="right") - 1
        iz = np.searchsorted(ze, lz, side="right") - 1
        ok = (iy >= 0) & (iy < ny) & (iz >= 0) & (iz < nz)
        key = (iz * ny + iy)[ok]
        raw = links["D"].to_numpy()[ok]
        dyc = (yc[iy[ok]] - ly[ok])
        dzc = (zc[iz[ok]] - lz[ok])
        order = np.argsort(key, kind="stable")
        key, raw, dyc, dzc = key[order], raw[order], dyc[order], dzc[order]
        starts = np.r_[0, np.nonzero(np.diff(key))[0] + 1] if key.size else np.zeros(0, int)
        ends = np.r_[starts[1:], key.size] if key.size else np.zeros(0, int)
        vals = raw
        # pass 1: plain cell statistics; pass 2 (gradient_correction): every sample is
        # moved to its cell centre along the local gradient of pass 1, so that where
        # D is steep (the shear zone) a cell's few tracers sitting off-centre do not
        # shift its value
        for npass in range(2 if gradient_correction else 1):
            if npass == 1:
                F = _fill_table(D)
                gz = np.gradient(F, zc, axis=0) if nz > 1 else np.zeros_like(F)
                gy = np.gradient(F, yc, axis=1) if ny > 1 else np.zeros_like(F)
                vals = raw + gy.flat[key] * dyc + gz.flat[key] * dzc
            for s, e in zip(starts, ends):
                k = key[s]
                m, se, n, nout = _clipped_stats(vals[s:e], clip, min_spread)
                C.flat[k] = n
                O.flat[k] = nout
                D.flat[k] = m if n >= min_count else np.nan
                S.flat[k] = se if n >= min_count else np.nan
    return make_field(yc, zc, D, S, C, source=source,
                      history=f"binned from a linked tracer table; {len(links)} links; "
                              f"clipped mean (clip={clip}, min_count={min_count})",
                      scene=scene, outliers=O)


@dataclass(frozen=True)
class MRIResult:
    """Everything :func:`analyze` produced.

    Attributes
    ----------
    field : xarray.Dataset
        D(y, z).
    tracks : pandas.DataFrame
        Located and linked tracers (cell frame, mm).
    links : pandas.DataFrame
        One row per link (:func:`link_displacements`).
    summary : dict
        JSON-able numbers: tracers per scan, links and rejections per scan pair,
        walls, timings.
    link_report : granmri.tracers.LinkReport
    """

    field: object
    tracks: pd.DataFrame
    links: pd.DataFrame
    summary: dict
    link_report: object = dc_field(default=None)


def analyze(
    series,
    *,
    grid=Grid(),
    step=None,
    diameter=PAPER_TRACER_MM,
    min_count=5,
    clip=3.0,
    min_spread=0.02,
    gradient_correction=True,
    scene=None,
    locate_kw=None,
    link_kw=None,
    progress=False,
):
    """Locate, link and bin: the displacement field of a scan series.

    Parameters
    ----------
    series : granmri.io.ScanSeries
        The scans with the experiment metadata (slider step, x axis, walls, slice
        heights).
    grid : Grid
        Binning of the field.
    step : float, optional
        Slider displacement per scan, mm (default ``series.step``).
    diameter : float
        Tracer diameter, mm.
    min_count, clip, min_spread, gradient_correction
        See :func:`displacement_field`.
    scene : optional
        Stored in the field's ``scene`` attribute (default: ``series.meta["scene"]``
        when it is a dict).
    locate_kw, link_kw : dict, optional
        Extra arguments of :func:`granmri.tracers.locate_series` and
        :func:`granmri.tracers.link`.
    progress : bool
        Show progress bars.

    Returns
    -------
    MRIResult
    """
    import time

    step = float(series.step if step is None else step)
    if not np.isfinite(step) or step == 0:
        raise ValueError(f"slider step must be a non-zero displacement in mm, got {step!r}")
    t0 = time.perf_counter()
    tracers, info = locate_series(series, diameter, progress=progress, **(locate_kw or {}))
    t1 = time.perf_counter()
    if len(series) < 2:
        tracks = tracers.copy()
        tracks["particle"] = -1
        tracks["link_cost"] = np.nan
        tracks["dx_pred"] = np.nan
        report = None
        pairs = []
    else:
        kw = dict(step=step)
        kw.update(link_kw or {})
        tracks, report = link(tracers, return_report=True, **kw)
        pairs = report.pairs.to_dict(orient="records")
    t2 = time.perf_counter()
    if scene is None and isinstance(series.meta.get("scene"), dict):
        scene = series.meta["scene"]
    links = link_displacements(tracks, step)
    fld = _bin_links(links, tracks, grid=grid, cell_width=info["cell_width_mm"], slice_z=series.slice_z,
                     min_count=min_count, clip=clip, min_spread=min_spread, gradient_correction=gradient_correction,
                     scene=scene, source=f"granmri.mri.analyze({series.path or 'in-memory series'})")
    t3 = time.perf_counter()
    summary = dict(
        n_scans=len(series), step_mm=step, frames=info["frames"], walls_px=info["walls_px"],
        walls_estimated=info["walls_estimated"], cell_width_mm=info["cell_width_mm"],
        pixel_size_mm=info["pixel_size_mm"], slices=int(len(series.slice_z)),
        tracers_per_scan=info["n_per_scan"], link_pairs=pairs, n_links=int(len(links)),
        links_rejected=int(sum(p["rejected"] for p in pairs)),
        outliers_clipped=int(fld["outliers"].values.sum()),
        cells_with_data=int(np.isfinite(fld["D"].values).sum()),
        seconds=dict(locate=round(t1 - t0, 3), link=round(t2 - t1, 3), field=round(t3 - t2, 3),
                     total=round(t3 - t0, 3)),
    )
    if len(series) < 2:
        summary["warning"] = "a single scan: nothing to link, D(y,z) is empty"
    return MRIResult(field=fld, tracks=tracks, links=links, summary=summary, link_report=report)


# --------------------------------------------------------------------------------------
# Outputs: files and figures
# --------------------------------------------------------------------------------------


def zone_summary(fld):
    """Zone centre and width per height from erf fits of D(y) (``granmri.profiles.zone_table``),
    as a list of dicts (mm)."""
    zt = zone_table(fld, along="y", min_count=1)
    return [dict(z=r.z, center=r.center, width=r.width, center_err=r.center_err, width_err=r.width_err,
                 ok=bool(r.ok)) for r in zt.itertuples()]


def plot_slice_tracks(series, tracks, *, scan=None, slice_index=None, ax=None, pixel_size=None):
    """One slice with the tracers located in it: linked ones (green, with the arrow to
    their position in the next scan) and unlinked ones (red)."""
    import matplotlib.pyplot as plt

    from granmri.tracers import _XYScan

    n = len(series)
    scan = n // 2 if scan is None else scan
    scan = min(scan, max(0, n - 2))
    sc = _XYScan(series.load(scan), series)
    if slice_index is None:
        slice_index = sc.data.shape[0] // 2
    img = np.asarray(sc.data[slice_index])
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 7))
    ax.imshow(img, cmap="gray", origin="upper", interpolation="nearest")
    t = tracks[(tracks["scan"] == scan) & (tracks["slice"] == slice_index)]
    linked = t["particle"] >= 0
    ax.scatter(t.loc[~linked, "x_px"], t.loc[~linked, "y_px"], s=40, facecolors="none", edgecolors="r",
               lw=0.8, label=f"unlinked ({int((~linked).sum())})")
    ax.scatter(t.loc[linked, "x_px"], t.loc[linked, "y_px"], s=40, facecolors="none", edgecolors="lime",
               lw=0.8, label=f"linked ({int(linked.sum())})")
    nxt = tracks[tracks["scan"] == scan + 1].set_index("particle")
    pl = t[linked]
    pl = pl[pl["particle"].isin(nxt.index)]
    if len(pl):
        b = nxt.loc[pl["particle"].to_numpy()]
        ax.quiver(pl["x_px"].to_numpy(), pl["y_px"].to_numpy(), b["x_px"].to_numpy() - pl["x_px"].to_numpy(),
                  b["y_px"].to_numpy() - pl["y_px"].to_numpy(), angles="xy", scale_units="xy", scale=1,
                  color="yellow", width=0.002, label="to next scan")
    ax.set_xlabel("x (px, along the shear)")
    ax.set_ylabel("y (px, across)")
    zc = float(sc.slice_z[slice_index])
    ax.set_title(f"scan {scan}, slice {slice_index} (z = {zc:.1f} mm): tracers centred in this slice\n"
                 "(uncircled spots: caps of seeds centred in the slices above or below)", fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    return ax


def plot_subpixel_histogram(tracks, ax=None, bins=20):
    """Histogram of the fractional pixel positions (flat = no sub-pixel bias) with the
    Poisson band of a flat histogram."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 3.8))
    fx = tracks["x_px"].to_numpy() % 1.0
    fy = tracks["y_px"].to_numpy() % 1.0
    edges = np.linspace(0, 1, bins + 1)
    ax.hist([fx, fy], bins=edges, label=["x", "y"], histtype="step", lw=1.2)
    mean = fx.size / bins
    ax.axhspan(mean - 2 * np.sqrt(mean), mean + 2 * np.sqrt(mean), color="0.85", zorder=0,
               label="flat +- 2 sqrt(N)")
    ax.set_xlabel("fractional pixel position")
    ax.set_ylabel("tracers")
    ax.set_title("sub-pixel bias check")
    ax.legend(fontsize=7)
    return ax


def save_analysis(result, series, out, *, scene=None):
    """Write the outputs of :func:`analyze` into the folder ``out``.

    Files: ``field.nc`` (D, D_sem, count, outliers), ``tracks.csv`` (one row per
    located tracer, with ``particle``), ``summary.json`` (tracers per scan, links and
    rejections per scan pair, zone centre and width per height, timings) and the
    figures ``field.png`` (D(y, z)), ``profiles.png`` (D(y) with erf fits),
    ``slice_tracks.png`` (a slice with the located and linked tracers) and
    ``subpixel.png`` (the bias check).  Every file is written under a temporary
    name and renamed.

    Returns
    -------
    dict
        The summary as written.
    """
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from granmri.fields import plot_field, save_field
    from granmri.report import atomic_write

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fld = result.field
    save_field(fld, out / "field.nc")
    cols = [c for c in ("scan", "frame", "particle", "x", "y", "z", "x_px", "y_px", "slice", "n_slices", "mass",
                        "size", "signal", "link_cost", "dx_pred") if c in result.tracks.columns]
    atomic_write(out / "tracks.csv", lambda tmp: result.tracks[cols].to_csv(tmp, index=False, float_format="%.5g"))
    summary = dict(result.summary)
    tk = result.tracks
    per_scan = tk.groupby("scan").agg(located=("x", "size"), linked=("particle", lambda p: int((p >= 0).sum())))
    summary["per_scan"] = [dict(scan=int(s), located=int(r.located), in_a_track=int(r.linked))
                           for s, r in per_scan.iterrows()]
    summary["zones"] = zone_summary(fld)
    fr = np.r_[tk["x_px"].to_numpy() % 1, tk["y_px"].to_numpy() % 1]
    if fr.size >= 50:
        from scipy.stats import chisquare

        cnt = np.histogram(fr, bins=10, range=(0, 1))[0]
        summary["subpixel_flatness_pvalue"] = float(chisquare(cnt).pvalue)
    write_json(out / "summary.json", summary)
    fig, ax = plt.subplots(figsize=(6.5, 5))
    plot_field(fld, ax=ax, scene=scene, title="measured D(y, z)")
    zs = summary["zones"]
    zz = [r["z"] for r in zs if r["ok"]]
    cc = [r["center"] for r in zs if r["ok"]]
    ax.plot(cc, zz, "w.", ms=3, label="zone centre (erf fit)")
    ax.legend(loc="upper left", fontsize=7)
    save_figure(fig, out / "field.png")
    save_figure(plot_profiles(fld).figure, out / "profiles.png")
    if len(series) >= 1 and len(tk):
        save_figure(plot_slice_tracks(series, tk).figure, out / "slice_tracks.png")
        save_figure(plot_subpixel_histogram(tk).figure, out / "subpixel.png")
    return summary
