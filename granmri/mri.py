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
from granmri.tracers import PAPER_TRACER_MM, _fill_table, link, locate_series

__all__ = ["Grid", "link_displacements", "displacement_field", "MRIResult", "analyze", "save_analysis",
           "zone_summary", "plot_profiles", "plot_slice_tracks", "plot_subpixel_histogram", "compare_fields",
           "plot_comparison", "write_comparison", "write_json", "save_figure"]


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
        Passed to :func:`analyze` when a series is given.

    Returns
    -------
    xarray.Dataset
        A field (:func:`granmri.fields.make_field`) with ``D``, ``D_sem``,
        ``count`` (kept samples) and ``outliers`` (rejected samples) per cell.
    """
    if isinstance(series_or_tracks, pd.DataFrame):
        tracks = series_or_tracks
        if step is None:
            raise ValueError("displacement_field: give step= (slider displacement per scan, mm) with a tracer table")
        history = "binned from a linked tracer table"
    else:
        res = analyze(series_or_tracks, grid=grid, step=step, min_count=min_count, clip=clip,
                      min_spread=min_spread, scene=scene, **analyze_kw)
        return res.field
    links = link_displacements(tracks, step)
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
                gz, gy = np.gradient(F, zc, yc) if (nz > 1 and ny > 1) else (np.zeros_like(F), np.zeros_like(F))
                if ny > 1 and nz == 1:
                    gy = np.gradient(F[0], yc)[None, :]
                vals = raw + gy.flat[key] * dyc + gz.flat[key] * dzc
            for s, e in zip(starts, ends):
                k = key[s]
                m, se, n, nout = _clipped_stats(vals[s:e], clip, min_spread)
                C.flat[k] = n
                O.flat[k] = nout
                D.flat[k] = m if n >= min_count else np.nan
                S.flat[k] = se if n >= min_count else np.nan
    return make_field(yc, zc, D, S, C, source=source,
                      history=f"{history}; {len(links)} links; clipped mean (clip={clip}, min_count={min_count})",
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
    min_count, clip, min_spread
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
    fld = displacement_field(tracks, grid=grid, step=step, cell_width=info["cell_width_mm"],
                             slice_z=series.slice_z, min_count=min_count, clip=clip, min_spread=min_spread,
                             scene=scene, source=f"granmri.mri.analyze({series.path or 'in-memory series'})")
    t3 = time.perf_counter()
    links = link_displacements(tracks, step)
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


def _json_ready(o):
    if isinstance(o, dict):
        return {str(k): _json_ready(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_json_ready(v) for v in o]
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating, float)):
        v = float(o)
        return v if np.isfinite(v) else None
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return _json_ready(o.tolist())
    return o


def write_json(path, obj):
    """Write ``obj`` as indented JSON atomically (NaN written as null)."""
    import json

    from granmri.fields import atomic_write

    text = json.dumps(_json_ready(obj), indent=2, sort_keys=False)
    return atomic_write(path, lambda tmp: open(tmp, "w").write(text + "\n"))


def save_figure(fig, path, dpi=110):
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    from granmri.fields import atomic_write

    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight"))
    plt.close(fig)
    return path


def zone_summary(fld):
    """Zone centre and width per height from erf fits of D(y) (``granmri.profiles.zone_table``),
    as a list of dicts (mm)."""
    from granmri.profiles import zone_table

    zt = zone_table(fld, along="y", min_count=1)
    return [dict(z=r.z, center=r.center, width=r.width, center_err=r.center_err, width_err=r.width_err,
                 ok=bool(r.ok)) for r in zt.itertuples()]


def plot_profiles(fld, ax=None, n=6, truth=None):
    """D(y) at ``n`` heights with their erf fits (and a reference field's D(y) dashed)."""
    import matplotlib.pyplot as plt

    from granmri.profiles import fit_erf

    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 4.5))
    z = fld["z"].values
    rows = np.unique(np.linspace(0, z.size - 1, min(n, z.size)).round().astype(int))
    y = fld["y"].values
    yy = np.linspace(y[0], y[-1], 400)
    colors = plt.cm.viridis(np.linspace(0, 0.9, rows.size))
    for c, i in zip(colors, rows):
        D = fld["D"].values[i]
        S = fld["D_sem"].values[i]
        ax.errorbar(y, D, yerr=S, fmt="o", ms=3, color=c, label=f"z = {z[i]:.1f} mm")
        fit = fit_erf(y, D, S)
        if fit.ok:
            ax.plot(yy, fit(yy), "-", color=c, lw=1)
        if truth is not None:
            ax.plot(truth["y"].values, truth["D"].interp(z=z[i]).values, "--", color=c, lw=0.8)
    ax.set_xlabel("y (mm)")
    ax.set_ylabel("D")
    ax.set_ylim(-0.1, 1.15)
    ax.legend(fontsize=7, loc="best")
    ax.set_title("D(y) profiles, erf fits" + (" (dashed: model)" if truth is not None else ""))
    return ax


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

    from granmri.fields import atomic_write, plot_field, save_field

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


# --------------------------------------------------------------------------------------
# Comparison with a reference (model) field
# --------------------------------------------------------------------------------------


def compare_fields(measured, reference):
    """RMS difference and zone-centre differences of a measured field from a reference field.

    Parameters
    ----------
    measured, reference : xarray.Dataset
        Fields; the reference is interpolated onto the measured grid.

    Returns
    -------
    dict
        ``rms`` (over cells with data in both), ``n_cells``, ``max_abs``,
        ``zone_center_diff`` (per height where both erf fits converged: ``z``,
        ``measured``, ``reference``, ``diff``, mm), ``zone_center_max_abs_diff``
        and ``zone_center_rms_diff`` (mm).
    """
    from granmri.fields import field_rms_difference
    from granmri.profiles import zone_table

    rms, n = field_rms_difference(measured, reference)
    ref_i = reference["D"].interp(y=measured["y"], z=measured["z"])
    diff = (measured["D"] - ref_i).values
    zm = zone_table(measured)
    zr = zone_table(reference.interp(z=measured["z"]))
    rows = []
    for a, b in zip(zm.itertuples(), zr.itertuples()):
        if a.ok and b.ok:
            rows.append(dict(z=a.z, measured=a.center, reference=b.center, diff=a.center - b.center,
                             width_measured=a.width, width_reference=b.width))
    dc = np.array([r["diff"] for r in rows])
    return dict(rms=rms, n_cells=n, max_abs=float(np.nanmax(np.abs(diff))) if n else float("nan"),
                zone_center_diff=rows,
                zone_center_max_abs_diff=float(np.max(np.abs(dc))) if dc.size else float("nan"),
                zone_center_rms_diff=float(np.sqrt(np.mean(dc ** 2))) if dc.size else float("nan"))


def plot_comparison(measured, reference, *, scene=None, title=None):
    """Measured, reference and difference maps side by side, on the measured grid.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    from granmri.fields import plot_field

    ref_i = reference.interp(y=measured["y"], z=measured["z"])
    diff = measured.copy()
    diff["D"] = measured["D"] - ref_i["D"]
    lim = float(np.nanmax(np.abs(diff["D"].values))) if np.isfinite(diff["D"].values).any() else 0.1
    lim = max(lim, 0.02)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    plot_field(measured, ax=axes[0], scene=scene, title="measured D(y, z)")
    plot_field(ref_i, ax=axes[1], scene=scene, title="model D(y, z)")
    plot_field(diff, ax=axes[2], scene=scene, cmap="RdBu_r", vmin=-lim, vmax=lim, title="measured - model")
    cmp = compare_fields(measured, reference)
    zz = [r["z"] for r in cmp["zone_center_diff"]]
    for ax, key, lab in ((axes[0], "measured", "zone centre"), (axes[1], "reference", "zone centre")):
        ax.plot([r[key] for r in cmp["zone_center_diff"]], zz, "w.", ms=3, label=lab)
        ax.legend(loc="upper left", fontsize=7)
    if title:
        fig.suptitle(title)
    return fig


def write_comparison(measured, reference, out, *, scene=None, analysis_summary=None, dataset="",
                     reference_name="model field"):
    """Compare a measured field with its reference and write the one-page report.

    Writes into ``out``: ``comparison.png`` (measured, reference and difference side
    by side), ``comparison.json`` (:func:`compare_fields`), ``summary.md`` and
    ``summary.png`` (one page: the numbers, the three maps, zone centre and width
    against height, D(y) profiles).

    Returns
    -------
    dict
        The comparison numbers.
    """
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from granmri.fields import atomic_write, plot_field

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cmp = compare_fields(measured, reference)
    write_json(out / "comparison.json", cmp)
    save_figure(plot_comparison(measured, reference, scene=scene,
                                title=f"{dataset}: measured vs {reference_name}"), out / "comparison.png")
    s = analysis_summary or {}
    lines = [
        f"# MRI demo: {dataset}", "",
        f"Measured D(y, z) from {s.get('n_scans', '?')} synthetic MRI scans "
        f"({s.get('slices', '?')} slices each) against the {reference_name} they were rendered from.", "",
        "| quantity | value |", "|---|---|",
        f"| RMS difference of D (cells with data) | **{cmp['rms']:.4f}** over {cmp['n_cells']} cells (bar 0.03) |",
        f"| largest difference of D in a cell | {cmp['max_abs']:.3f} |",
        f"| zone centre, largest difference over heights | {cmp['zone_center_max_abs_diff']:.3f} mm (bar 0.3 mm) |",
        f"| zone centre, RMS difference over heights | {cmp['zone_center_rms_diff']:.3f} mm |",
    ]
    if s:
        tps = s.get("tracers_per_scan", [])
        lines += [
            f"| tracers located per scan | {min(tps) if tps else 0} - {max(tps) if tps else 0} |",
            f"| links | {s.get('n_links', 0)} ({s.get('links_rejected', 0)} rejected candidates, "
            f"{s.get('outliers_clipped', 0)} outliers clipped in cells) |",
            f"| analysis time | {s.get('seconds', {}).get('total', float('nan')):.1f} s "
            f"(locate {s.get('seconds', {}).get('locate', float('nan')):.1f} s, "
            f"link {s.get('seconds', {}).get('link', float('nan')):.1f} s) |",
        ]
    lines += ["", "Zone centre per height (erf fits of D(y)):", "",
              "| z (mm) | measured (mm) | model (mm) | difference (mm) | width measured (mm) | width model (mm) |",
              "|---|---|---|---|---|---|"]
    for r in cmp["zone_center_diff"]:
        lines.append(f"| {r['z']:.1f} | {r['measured']:.2f} | {r['reference']:.2f} | {r['diff']:+.3f} | "
                     f"{r['width_measured']:.2f} | {r['width_reference']:.2f} |")
    lines += ["", "Measured widths include the broadening by the binning (cells of "
              f"{float(np.median(np.diff(measured['y'].values))) if measured['y'].size > 1 else float('nan'):.2f} mm "
              "in y, one slice in z) and by the tracers' height errors; they are upper bounds where the model "
              "zone is narrower than a cell.", "", "Figures: `comparison.png` (measured, model, difference), `summary.png` (this page), and in "
              "`analysis/`: `field.png`, `profiles.png`, `slice_tracks.png`, `subpixel.png`."]
    text = "\n".join(lines) + "\n"
    atomic_write(out / "summary.md", lambda tmp: open(tmp, "w").write(text))

    # the one-page PNG
    ref_i = reference.interp(y=measured["y"], z=measured["z"])
    diff = measured.copy()
    diff["D"] = measured["D"] - ref_i["D"]
    lim = max(0.02, float(np.nanmax(np.abs(diff["D"].values))) if cmp["n_cells"] else 0.1)
    fig = plt.figure(figsize=(11.7, 7.2))
    gs = fig.add_gridspec(3, 3, height_ratios=[0.22, 0.75, 1.0], hspace=0.4, wspace=0.3)
    axt = fig.add_subplot(gs[0, :])
    axt.axis("off")
    txt = (f"MRI demo - {dataset}\n"
           f"RMS difference of D: {cmp['rms']:.4f} over {cmp['n_cells']} cells (bar 0.03);   "
           f"zone centre: max |diff| {cmp['zone_center_max_abs_diff']:.3f} mm, "
           f"RMS {cmp['zone_center_rms_diff']:.3f} mm (bar 0.3 mm)\n")
    if s:
        txt += (f"{s.get('n_scans', '?')} scans x {s.get('slices', '?')} slices; {s.get('n_links', 0)} links; "
                f"analysis {s.get('seconds', {}).get('total', float('nan')):.1f} s")
    axt.text(0.0, 1.0, txt, va="top", ha="left", fontsize=11, family="monospace")
    a1, a2, a3 = (fig.add_subplot(gs[1, i]) for i in range(3))
    plot_field(measured, ax=a1, scene=scene, title="measured D")
    plot_field(ref_i, ax=a2, scene=scene, title=reference_name)
    plot_field(diff, ax=a3, scene=scene, cmap="RdBu_r", vmin=-lim, vmax=lim, title="measured - model")
    b1 = fig.add_subplot(gs[2, 0])
    zz = [r["z"] for r in cmp["zone_center_diff"]]
    b1.plot([r["measured"] for r in cmp["zone_center_diff"]], zz, "o", ms=3, label="measured")
    b1.plot([r["reference"] for r in cmp["zone_center_diff"]], zz, "-", label="model")
    b1.set_xlabel("zone centre y (mm)")
    b1.set_ylabel("z (mm)")
    b1.legend(fontsize=7)
    b1.set_title("zone centre vs height")
    b2 = fig.add_subplot(gs[2, 1])
    b2.plot([r["width_measured"] for r in cmp["zone_center_diff"]], zz, "o", ms=3, label="measured")
    b2.plot([r["width_reference"] for r in cmp["zone_center_diff"]], zz, "-", label="model")
    b2.set_xlabel("zone width (mm, erf)")
    b2.set_ylabel("z (mm)")
    b2.legend(fontsize=7)
    b2.set_title("zone width vs height")
    b3 = fig.add_subplot(gs[2, 2])
    plot_profiles(measured, ax=b3, n=4, truth=reference)
    b3.legend(fontsize=6)
    save_figure(fig, out / "summary.png", dpi=100)
    return cmp
