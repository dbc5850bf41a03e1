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

from dataclasses import dataclass

import numpy as np
import pandas as pd
import xarray as xr

from granmri.fields import Grid, add_steps, make_field
from granmri.profiles import zone_table
from granmri.tracers import PAPER_TRACER_MM, LinkReport, XYScan, fill_table, link, locate_series

__all__ = ["link_displacements", "displacement_field", "MRIResult", "analyze", "zone_summary",
           "displacement_field_per_step"]


def link_displacements(tracks, step):
    """One row per link: the x-displacement divided by the slider displacement.

    Parameters
    ----------
    tracks : pandas.DataFrame
        Linked tracers (``tracks`` of :func:`granmri.tracers.link`): ``x, y, z`` (mm),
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
    grid : granmri.fields.Grid or float
        Cell sizes and extent (a float ``g``: ``Grid(dy=g, dz=g)``).  Unset: ``dz``
        the slice spacing (one layer per slice), ``y_range`` 0..W, ``z_range`` half a
        layer below the lowest and above the highest slice.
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
    grid = Grid.of(grid)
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
    ye = grid.edges("y", (0.0, float(cell_width)))
    if grid.z_range is not None:
        ze = grid.edges("z", grid.z_range, 0.8)
    else:
        if slice_z is None:
            slice_z = np.unique(np.round(tracks["z"].to_numpy(), 1)) if len(tracks) else np.array([0.0])
        sz = np.sort(np.asarray(slice_z, float))
        dz = grid.step("z", float(np.median(np.diff(sz))) if sz.size > 1 else 0.8)
        ze = grid.edges("z", (sz[0] - 0.5 * dz, sz[-1] + 0.5 * dz), dz)
    ny, nz = ye.size - 1, ze.size - 1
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
                F = fill_table(D)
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
    link_report : granmri.tracers.LinkReport or None
        None for a single scan (nothing to link).
    view : granmri.tracers.XYScan or None
        The x/y view of the scan shown by the slice figure (``view_scan`` of
        :func:`analyze`), kept from the location so no scan is loaded twice.
    """

    field: xr.Dataset
    tracks: pd.DataFrame
    links: pd.DataFrame
    summary: dict
    link_report: LinkReport | None = None
    view: XYScan | None = None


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
    view_scan=None,
    progress=False,
):
    """Locate, link and bin: the displacement field of a scan series.

    Parameters
    ----------
    series : granmri.io.ScanSeries
        The scans with the experiment metadata (slider step, x axis, walls, slice
        heights).
    grid : granmri.fields.Grid or float
        Binning of the field (see :func:`displacement_field`).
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
    view_scan : int, optional
        The scan whose x/y view is kept in the result for the slice figure (default:
        the middle scan that has a next one, ``min(n // 2, n - 2)``).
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
    grid = Grid.of(grid)
    n = len(series)
    if view_scan is None:
        view_scan = min(n // 2, max(0, n - 2))
    t0 = time.perf_counter()
    located = locate_series(series, diameter, progress=progress, keep_views=(view_scan,), **(locate_kw or {}))
    tracers = located.tracers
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
        linked = link(tracers, **kw)
        tracks, report = linked.tracks, linked.report
        pairs = report.pairs.to_dict(orient="records")
    t2 = time.perf_counter()
    if scene is None and isinstance(series.meta.get("scene"), dict):
        scene = series.meta["scene"]
    links = link_displacements(tracks, step)
    fld = _bin_links(links, tracks, grid=grid, cell_width=located.cell_width, slice_z=series.slice_z,
                     min_count=min_count, clip=clip, min_spread=min_spread, gradient_correction=gradient_correction,
                     scene=scene, source=f"granmri.mri.analyze({series.path or 'in-memory series'})")
    t3 = time.perf_counter()
    summary = dict(
        n_scans=len(series), step_mm=step, frames=list(located.frames), walls_px=list(located.walls_px),
        walls_estimated=located.walls_estimated, cell_width_mm=located.cell_width,
        pixel_size_mm=list(located.pixel_size), slices=int(len(series.slice_z)),
        tracers_per_scan=list(located.n_per_scan), link_pairs=pairs, n_links=int(len(links)),
        links_rejected=int(sum(p["rejected"] for p in pairs)),
        outliers_clipped=int(fld["outliers"].values.sum()),
        cells_with_data=int(np.isfinite(fld["D"].values).sum()),
        seconds=dict(locate=round(t1 - t0, 3), link=round(t2 - t1, 3), field=round(t3 - t2, 3),
                     total=round(t3 - t0, 3)),
    )
    if len(series) < 2:
        summary["warning"] = "a single scan: nothing to link, D(y,z) is empty"
    return MRIResult(field=fld, tracks=tracks, links=links, summary=summary, link_report=report,
                     view=located.views.get(view_scan))


def zone_summary(fld):
    """Zone centre and width per height from erf fits of D(y) (``granmri.profiles.zone_table``),
    as a list of dicts (mm)."""
    zt = zone_table(fld, along="y", min_count=1)
    return [dict(z=r.z, center=r.center, width=r.width, center_err=r.center_err, width_err=r.width_err,
                 ok=bool(r.ok)) for r in zt.itertuples()]


def displacement_field_per_step(tracks, field, *, step, min_count=3, clip=3.0, min_spread=0.02,
                                gradient_correction=True):
    """The field of every slider step beside the average: D(step, z, y).

    The links of one step (tracers seen in scans k and k + 1) are binned on the grid of
    the average field ``field`` with the same clipped mean as :func:`displacement_field`;
    with ``gradient_correction`` every sample is moved to its cell centre along the
    gradient of the average field (a step has too few tracers per cell for its own
    gradient).  Links across a missing scan (two steps at once) are left out of the
    per-step fields (they stay in the average).

    Parameters
    ----------
    tracks : pandas.DataFrame
        Linked tracers (``MRIResult.tracks``): ``x, y, z`` (mm), ``frame``, ``particle``.
    field : xarray.Dataset
        The average field of the same tracks (``MRIResult.field``): its grid is used,
        its ``D``, ``D_sem``, ``count`` stay the average.
    step : float
        Slider displacement per scan, mm (non-zero).
    min_count : int
        Cells of a step with fewer kept samples get D = NaN (a step has about 1 / (n - 1)
        of the average's samples, hence the lower default than the average's 5).
    clip, min_spread, gradient_correction
        See :func:`displacement_field`.

    Returns
    -------
    xarray.Dataset
        ``field`` with ``D_step``, ``D_sem_step``, ``count_step`` (dims ``(step, z, y)``)
        and the integer coordinate ``step`` (:func:`granmri.fields.add_steps`); steps
        with no link across one scan are absent.
    """
    if min_count < 1:
        raise ValueError(f"min_count must be >= 1, got {min_count}")
    links = link_displacements(tracks, step)
    t = tracks[tracks["particle"] >= 0].sort_values(["particle", "frame"], kind="stable")
    p = t["particle"].to_numpy()
    f = t["frame"].to_numpy(float)
    gap = (f[1:] - f[:-1])[p[1:] == p[:-1]]
    links = links[gap == 1]
    yc, zc = field["y"].values, field["z"].values
    ny, nz = yc.size, zc.size
    ye = np.r_[yc[0] - 0.5 * (yc[1] - yc[0]) if ny > 1 else yc[0] - 0.5, 0.5 * (yc[1:] + yc[:-1]),
               yc[-1] + 0.5 * (yc[-1] - yc[-2]) if ny > 1 else yc[0] + 0.5]
    dz0 = (zc[1] - zc[0]) if nz > 1 else 0.8
    ze = np.r_[zc[0] - 0.5 * dz0, 0.5 * (zc[1:] + zc[:-1]), zc[-1] + 0.5 * ((zc[-1] - zc[-2]) if nz > 1 else dz0)]
    steps = np.unique(links["frame"].to_numpy()).astype(np.int64)
    ns = steps.size
    D = np.full((ns, nz, ny), np.nan)
    S = np.full((ns, nz, ny), np.nan)
    C = np.zeros((ns, nz, ny), dtype=np.int64)
    if len(links):
        ly, lz = links["y"].to_numpy(), links["z"].to_numpy()
        iy = np.searchsorted(ye, ly, side="right") - 1
        iz = np.searchsorted(ze, lz, side="right") - 1
        ik = np.searchsorted(steps, links["frame"].to_numpy())
        ok = (iy >= 0) & (iy < ny) & (iz >= 0) & (iz < nz)
        iy, iz, ik = iy[ok], iz[ok], ik[ok]
        vals = links["D"].to_numpy()[ok]
        if gradient_correction:
            F = fill_table(np.asarray(field["D"].values, float))
            gz = np.gradient(F, zc, axis=0) if nz > 1 else np.zeros_like(F)
            gy = np.gradient(F, yc, axis=1) if ny > 1 else np.zeros_like(F)
            vals = vals + gy[iz, iy] * (yc[iy] - ly[ok]) + gz[iz, iy] * (zc[iz] - lz[ok])
        key = (ik * nz + iz) * ny + iy
        # the clipped mean of _clipped_stats for every cell of every step at once
        g = pd.DataFrame({"k": key, "v": vals})
        med = g.groupby("k")["v"].transform("median").to_numpy()
        dev = np.abs(vals - med)
        mad = pd.Series(dev).groupby(key).transform("median").to_numpy()
        keep = dev <= clip * np.maximum(1.4826 * mad, min_spread)
        st = g[keep].groupby("k")["v"].agg(["count", "mean", "std"])
        k = st.index.to_numpy()
        n = st["count"].to_numpy()
        C.flat[k] = n
        good = n >= min_count
        D.flat[k[good]] = st["mean"].to_numpy()[good]
        S.flat[k[good]] = (st["std"].to_numpy() / np.sqrt(n))[good]
    if ns == 0:
        raise ValueError("displacement_field_per_step: no link between two successive scans; no step has a field")
    out = add_steps(field, steps, D, S, C)
    out.attrs["history"] = (field.attrs.get("history", "") + f"; per step: {len(links)} single-step links in "
                            f"{ns} steps, clipped mean (clip={clip}, min_count={min_count})")
    return out
