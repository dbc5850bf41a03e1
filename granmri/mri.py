"""From a series of MRI scans of a sheared cell to the displacement field D(y, z).

:func:`analyze` runs the whole chain: locate the tracers of every scan
(:func:`granmri.tracers.locate_series`), link them between successive scans with
a displacement prediction (:func:`granmri.tracers.link`) and bin the
x-displacements of the links divided by the slider step on a (y, z) grid in the
cell frame (:func:`displacement_field`).  Each cell's value is a clipped mean: values
farther than ``clip`` robust standard deviations (1.4826 MAD, at least
``min_spread``) from the cell's median are dropped before averaging, so a
mislinked tracer does not drag a cell's mean (the robust spread is at least that of the
tracers' means and, after the gradient correction, the change of D across the cell over
sqrt(12): the clip is for mislinked links, not for tracers that differ by where they
sit).  ``D_sem`` (standard error of D, dimensionless like D) counts the tracers, not the
links, as the independent samples: a tracer stays in its cell for many scans and gives a
dozen links there that share its place in the cell (and, where D is steep, the D of that
place), so the links' spread over sqrt(links) is not the error of the cell's mean.  Three
parts:

- the cell's own estimate, the leave-one-tracer-out jackknife of the link-weighted mean
  (CR3: with equal tracers the cluster-robust sandwich; with one tracer holding most of
  the links the sandwich would be far too small, the jackknife is not);
- pooling: with G tracers the own estimate has G - 1 degrees of freedom (with two it is
  below a quarter of its mean in 38 % of the cells) and a cell of one tracer has none
  (64 of 764 cells in the demo; its links' spread is its location noise, not the error of
  its place), so the per-tracer variance is pooled over the cells of like change of D
  across the cell (the field's own plateau, flank and step cells) and mixed with the
  cell's own estimate by degrees of freedom (G - 1 against 4); a cell of one tracer gets
  the pooled variance (NaN, unknown, in a field where no cell has two tracers: nothing
  to pool);
- the gradient correction's error: the correction is the pass-1 gradient times the mean
  offset of the cell's samples from the centre; the gradient's variance is propagated from
  the pass-1 variances of the cells it is taken from (:func:`_gradient_variance`).  The
  gradient is taken between cells with a D only (:func:`_gradient`).

Measured by ``benchmarks/bench_mri_sem.py`` (docs/mri-dsem.md): the pulls
(D - truth) / D_sem of the full-height series, bottom-row step cells, single-tracer cells
and the rest, and of rendered series.  ``count`` is the kept links, ``n_tracks`` the tracers behind them.

A tracer's centre stays at least its radius (half the tracer ``diameter``, 0.375 mm for
the paper's seeds) from the side walls, the bottom and the top (the scene's height): in
the cells beside them the samples fill only the part beyond that distance (in the bottom
row of 0.8 mm the upper 0.425 mm), so such a cell measures the mean of D over that part.
The field records it (coordinates ``y_reach_lo, y_reach_hi, z_reach_lo, z_reach_hi``,
:func:`granmri.fields.add_reach`), the gradient correction moves the samples to its
centre (not to the cell centre: that would extrapolate into the strip no tracer
reaches), and :func:`granmri.fields.cell_means` averages a model over the same part.  The
fields of single steps (:func:`displacement_field_per_step`) have one link per tracer and keep
the links' sd / sqrt(n).

The user's geometry is checked against the data before a field is made
(:func:`check_motion`: the tracers' motion between successive scans, before linking,
against the x axis and the step's sign; a clear disagreement is a
:class:`GeometryError` naming the option), and the field afterwards
(:func:`field_warnings`: few links, D outside [-0.1, 1.1], profiles that do not rise
monotonically, fewer than 10 cells across), as warnings in the summary, errors with
``strict=True``.  :func:`localizer_bottom` finds the cell bottom in a localizer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import xarray as xr

from granmri._robust import median_spread
from granmri.fields import Grid, add_reach, add_steps, cell_reach, make_field
from granmri.profiles import add_tracer_zones, stored_zones, zone_table
from granmri.tracers import PAPER_TRACER_MM, LinkReport, XYScan, fill_table, link, locate_series

__all__ = ["link_displacements", "displacement_field", "MRIResult", "analyze", "zone_summary", "GeometryError",
           "MotionCheck", "check_motion", "field_warnings", "BottomEstimate", "localizer_bottom",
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


def _clipped_stats(v, clip, min_spread, groups=None, spread=0.0):
    """The clipped mean of one cell's values ``v`` and the cell's own estimate of its variance.

    Values farther than ``clip`` robust standard deviations from the median are dropped;
    the mean of the kept n values is the cell's D.  The robust standard deviation is the
    largest of 1.4826 MAD of the values, ``min_spread``, ``spread`` (the spread D has
    across the cell, given by the caller) and, with ``groups`` of three tracers or more,
    1.4826 MAD of the tracers' means (each tracer once; of two tracers either could be
    the odd one): where D varies across the cell its tracers differ by where they sit,
    and the links of the tracer with most of them must not make the other tracers' links
    outliers (the clip is for mislinked links).

    With ``groups`` (one label per value, the tracer of each link) the tracers are the
    clusters: the links of one tracer share where it sits in the cell, so they are not
    independent samples.  With G tracers of n_g kept links (n in all), mean m_g each, the
    variance of the link-weighted mean D is estimated by the leave-one-tracer-out
    jackknife (G - 1) / G * sum_g (D_(-g) - D)^2, D_(-g) - D = -n_g (m_g - D) / (n - n_g)
    (CR3; for equal n_g the CR1 sandwich G / (G - 1) * sum_g n_g^2 (m_g - D)^2 / n^2, with
    one link per tracer sd^2 / n).  The sandwich without the leverage term is far too small
    when one tracer holds most of the links (two tracers of 19 and 1 links: 2 % of the
    variance in expectation).  NaN for G = 1.  Without ``groups`` every value is its own
    cluster (sd^2 / n).

    Returns (mean, variance estimate or NaN, kept values n, dropped values, tracers G,
    sum_g n_g^2 / n^2, the kept values' mask).
    """
    med = np.median(v)
    s = max(1.4826 * np.median(np.abs(v - med)), min_spread, spread)
    if groups is not None:
        # the spread between the tracers too (each tracer's mean once): where D varies
        # across the cell the tracers differ by where they sit, and a tracer with most of
        # the links must not make the others' links outliers
        _, g0 = np.unique(np.asarray(groups), return_inverse=True)
        if g0.max() >= 2:
            tm = np.bincount(g0, weights=v) / np.bincount(g0)
            s = max(s, 1.4826 * float(np.median(np.abs(tm - np.median(tm)))))
    keep = np.abs(v - med) <= clip * s
    k = v[keep]
    n = k.size
    mean = float(k.mean())
    if groups is None:
        return mean, float(k.var(ddof=1)) / n if n > 1 else np.nan, n, int(v.size - n), n, 1.0 / n, keep
    _, g = np.unique(np.asarray(groups)[keep], return_inverse=True)
    G = int(g.max()) + 1
    ng = np.bincount(g, minlength=G)
    w = float(np.sum(ng.astype(float) ** 2)) / n ** 2
    if G < 2:
        return mean, np.nan, n, int(v.size - n), G, w, keep
    resid = np.bincount(g, weights=k - mean, minlength=G)        # n_g (m_g - D)
    # the leave-one-tracer-out means: D_(-g) - D = -n_g (m_g - D) / (n - n_g)
    cr = (G - 1) / G * float(np.sum((resid / (n - ng)) ** 2))
    return mean, cr, n, int(v.size - n), G, w, keep


def _cell_stats(key, v, groups, clip, min_spread, spread, offsets):
    """:func:`_clipped_stats` of every cell at once, with the kept samples' mean offsets.

    Parameters
    ----------
    key : numpy.ndarray
        The cell of every value (flat index into a table; sorted, each cell's values
        together).
    v : numpy.ndarray
        The values (D).
    groups : numpy.ndarray
        The tracer of every value (non-negative integers).
    clip, min_spread : float
        As :func:`_clipped_stats`.
    spread : numpy.ndarray
        Per cell (indexed by ``key``): the spread D has across the cell.
    offsets : tuple of numpy.ndarray
        Per value: arrays whose mean over each cell's kept values is returned (the
        samples' offsets from the centre).

    Returns
    -------
    tuple
        (cells: the distinct keys; per cell: mean, variance estimate (NaN for one
        tracer), kept values n, dropped values, tracers G, sum_g n_g^2 / n^2, and a
        tuple of the offsets' means).  The values of :func:`_clipped_stats` cell by cell
        (:func:`_cell_stats_loop`, the slow reference it is tested against) up to the
        round-off of summing in another order.
    """
    key = np.asarray(key)
    v = np.asarray(v, float)
    groups = np.asarray(groups, dtype=np.int64)
    cells, ci = np.unique(key, return_inverse=True)
    nc = cells.size
    dev, s = median_spread(v, ci, nc, min_spread)
    s = np.maximum(s, np.asarray(spread).flat[cells])
    # the spread between the tracers' means (each tracer once), in cells of three or more
    P = int(groups.max()) + 1 if groups.size else 1
    pairs, pl = np.unique(ci * P + groups, return_inverse=True)
    pc = pairs // P                                             # the cell of each (cell, tracer)
    tm = np.bincount(pl, weights=v) / np.bincount(pl)
    ts = median_spread(tm, pc, nc, 0.0)[1]
    three = np.bincount(pc, minlength=nc) >= 3
    s[three] = np.maximum(s[three], ts[three])
    keep = dev <= clip * s[ci]
    ck = ci[keep]
    n = np.bincount(ck, minlength=nc)
    nout = np.bincount(ci, minlength=nc) - n
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(ck, weights=v[keep], minlength=nc) / n
        ng = np.bincount(pl[keep], minlength=pairs.size)
        G = np.bincount(pc, weights=(ng > 0).astype(float), minlength=nc).astype(np.int64)
        w = np.bincount(pc, weights=ng.astype(float) ** 2, minlength=nc) / n.astype(float) ** 2
        # the leave-one-tracer-out jackknife: D_(-g) - D = -n_g (m_g - D) / (n - n_g)
        resid = np.bincount(pl[keep], weights=v[keep] - mean[ck], minlength=pairs.size)    # n_g (m_g - D)
        term = np.where(ng > 0, resid / (n[pc] - ng), 0.0) ** 2
        cr = np.where(G >= 2, (G - 1) / G * np.bincount(pc, weights=term, minlength=nc), np.nan)
        means = tuple(np.bincount(ck, weights=np.asarray(o, float)[keep], minlength=nc) / n for o in offsets)
    return cells, mean, cr, n, nout, G, w, means


def _cell_stats_loop(key, v, groups, clip, min_spread, spread, offsets):
    """:func:`_cell_stats` cell by cell with :func:`_clipped_stats`: the slow reference."""
    key = np.asarray(key)
    starts = np.r_[0, np.nonzero(np.diff(key))[0] + 1] if key.size else np.zeros(0, int)
    ends = np.r_[starts[1:], key.size] if key.size else np.zeros(0, int)
    rows = []
    for s, e in zip(starts, ends):
        m, var, n, nout, ntr, w, keep = _clipped_stats(v[s:e], clip, min_spread, groups[s:e],
                                                       np.asarray(spread).flat[key[s]])
        rows.append((key[s], m, var, n, nout, ntr, w) + tuple(np.asarray(o)[s:e][keep].mean() for o in offsets))
    cols = list(zip(*rows)) if rows else [()] * (7 + len(offsets))
    cells, mean, cr, n, nout, G, w = (np.asarray(c) for c in cols[:7])
    return (cells.astype(np.int64), mean.astype(float), cr.astype(float), n.astype(np.int64), nout.astype(np.int64),
            G.astype(np.int64), w.astype(float), tuple(np.asarray(c, float) for c in cols[7:]))


#: Classes of the change of D across a cell (|grad D| times the cell's reach, pass 1) in
#: which the per-tracer variance is pooled (:func:`_pooled_sem`).
_U_EDGES = (0.03, 0.1, 0.3)
#: Degrees of freedom a pooled class needs; smaller classes join their neighbour.
_POOL_MIN_DOF = 20
#: Prior degrees of freedom of the pooled per-tracer variance in a cell's own estimate.
_POOL_DOF = 4.0


def _pooled_sem(own, w, G, u, use):
    """Each cell's variance of D from its own estimate and the per-tracer variance pooled
    over the cells of its class.

    A cell's own estimate ``own`` (:func:`_clipped_stats`) has G - 1 degrees of freedom:
    with two tracers it is below a quarter of its mean in 38 % of the cells (chi-square, 1
    dof), with three in 22 %, and a cell of one tracer has none (its links' spread is
    not the error of its mean: the tracer's place in the cell is shared by all its
    links).  The per-tracer variance own / w (``w`` = sum_g n_g^2 / n^2, 1 / G for equal
    tracers: the random-effects variance of a link-weighted mean is w times a tracer's
    variance) is pooled over the cells of the same class of ``u`` (the change of D across
    the part of the cell tracers reach, pass 1; classes split at :data:`_U_EDGES`;
    weighted by G - 1; consecutive classes of fewer than :data:`_POOL_MIN_DOF` degrees of
    freedom joined).  A cell's variance is the mean of its own estimate and the pooled
    one times w, weighted by G - 1 and :data:`_POOL_DOF`; a cell of one tracer gets the
    pooled one.  ``use``: the cells whose estimates are pooled (those with a D).

    Returns the variance per cell (NaN where no cell of two tracers gives a pooled value).
    Measured on full-height series of true tracks and on rendered series:
    docs/mri-dsem.md (``benchmarks/bench_mri_sem.py``).
    """
    own, w, G, u = (np.asarray(a, float) for a in (own, w, G, u))
    cls = np.searchsorted(np.asarray(_U_EDGES), np.nan_to_num(u, nan=0.0), side="right")
    nc = len(_U_EDGES) + 1
    src = use & (G >= 2) & np.isfinite(own) & (w > 0)
    dof = np.bincount(cls[src], weights=G[src] - 1, minlength=nc)
    ss = np.bincount(cls[src], weights=(G[src] - 1) * own[src] / w[src], minlength=nc)
    # consecutive classes joined until each group has _POOL_MIN_DOF degrees of freedom
    # (a short remainder joins the group below)
    label = np.zeros(nc, dtype=np.int64)
    cur, acc = 0, 0.0
    for c in range(nc):
        label[c] = cur
        acc += dof[c]
        if acc >= _POOL_MIN_DOF and c < nc - 1:
            cur, acc = cur + 1, 0.0
    if acc < _POOL_MIN_DOF and cur > 0:
        label[label == cur] = cur - 1
    gdof = np.bincount(label, weights=dof)
    pooled = np.where(gdof > 0, np.bincount(label, weights=ss) / np.where(gdof > 0, gdof, 1.0), np.nan)[label]
    model = pooled[cls] * w
    k = np.where(G >= 2, G - 1, 0.0)
    own0 = np.where(np.isfinite(own), own, 0.0)
    var = np.where(np.isfinite(model), (k * own0 + _POOL_DOF * np.nan_to_num(model)) / (k + _POOL_DOF),
                   np.where(G >= 2, own, np.nan))
    return var


def _gradient(F, finite, x, axis):
    """The gradient of the table ``F`` along ``axis`` (coordinates ``x``) from the cells that
    have a value (``finite``), and its weights.

    Where both neighbours have a value it is ``numpy.gradient``'s (second order, uneven
    spacing; one-sided at the ends); where one has, the one-sided difference to it; where
    none has, 0.  A neighbour filled from a farther cell (:func:`granmri.tracers.fill_table`)
    would put that cell's D a cell away and bend the correction.  Returns (g, (a_lower,
    a_self, a_upper)) with g_i = a_lower f_(i-1) + a_self f_i + a_upper f_(i+1).
    """
    F = np.moveaxis(np.asarray(F, float), axis, -1)
    fin = np.moveaxis(np.asarray(finite, bool), axis, -1)
    x = np.asarray(x, float)
    n = x.size
    lo, me, hi = (np.zeros(F.shape) for _ in range(3))
    if n >= 2:
        h = np.diff(x)
        has_lo = np.zeros(F.shape, bool)
        has_hi = np.zeros(F.shape, bool)
        has_lo[..., 1:] = fin[..., :-1]
        has_hi[..., :-1] = fin[..., 1:]
        both = has_lo & has_hi
        h1 = np.r_[np.nan, h]          # spacing to the lower neighbour
        h2 = np.r_[h, np.nan]          # to the upper one
        with np.errstate(invalid="ignore", divide="ignore"):
            c_lo, c_me, c_hi = -h2 / (h1 * (h1 + h2)), (h2 - h1) / (h1 * h2), h1 / (h2 * (h1 + h2))
        only_hi = has_hi & ~both
        only_lo = has_lo & ~both
        lo = np.where(both, c_lo, np.where(only_lo, -1 / h1, 0.0))
        me = np.where(both, c_me, np.where(only_hi, -1 / h2, np.where(only_lo, 1 / h1, 0.0)))
        hi = np.where(both, c_hi, np.where(only_hi, 1 / h2, 0.0))
    g = me * F
    g[..., 1:] += lo[..., 1:] * F[..., :-1]
    g[..., :-1] += hi[..., :-1] * F[..., 1:]
    return np.moveaxis(g, -1, axis), tuple(np.moveaxis(a, -1, axis) for a in (lo, me, hi))


def _pass1_gradients(D, yt, zt):
    """The gradients of a (z, y) table of D along y and z (:func:`_gradient`, between the
    cells that have a D, the others filled from the nearest such cell,
    :func:`granmri.tracers.fill_table`; ``yt``, ``zt`` the cells' centres, mm).

    Returns (gy, weights of gy, gz, weights of gz), per mm.
    """
    D = np.asarray(D, float)
    F = fill_table(D)
    fin = np.isfinite(D)
    gy, wy = _gradient(F, fin, yt, 1)
    gz, wz = _gradient(F, fin, zt, 0)
    return gy, wy, gz, wz


def _gradient_variance(weights, V, axis):
    """Variance of a gradient of :func:`_gradient` (its ``weights``) of a table of
    independent cells of variance ``V`` (NaN taken as 0)."""
    lo, me, hi = (np.moveaxis(a, axis, -1) for a in weights)
    V = np.moveaxis(np.nan_to_num(np.asarray(V, float)), axis, -1)
    out = me ** 2 * V
    out[..., 1:] += lo[..., 1:] ** 2 * V[..., :-1]
    out[..., :-1] += hi[..., :-1] ** 2 * V[..., 1:]
    return np.moveaxis(out, -1, axis)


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
    diameter=PAPER_TRACER_MM,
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
        Cells with fewer kept links get D = NaN.
    clip : float
        Outlier rejection: values farther than ``clip`` robust standard
        deviations from the cell median are dropped.
    min_spread : float
        Floor of the robust standard deviation, in units of D.
    gradient_correction : bool
        Move every sample to its cell centre along the local gradient of D (from a
        first pass) before averaging, so that tracers sitting off-centre in a cell
        of the shear zone do not bias it; beside a wall, to the centre of the part of
        the cell that tracer centres reach (``diameter``).
    scene : dict or object with ``to_dict()``, optional
        Stored in the field's ``scene`` attribute; its ``height`` (mm) is the top that
        tracer centres stay half a diameter below.
    diameter : float or None
        Tracer diameter, mm: centres stay half of it from the side walls (y = 0 and
        the cell width), the bottom (z = 0) and the top; the field records the part of
        each cell they reach (:func:`granmri.fields.add_reach`).  None: every cell
        whole (no reach coordinates).
    source : str
        The field's ``source`` attribute.
    **analyze_kw
        Passed to :func:`analyze` when a series is given (``cell_width``,
        ``slice_z`` and ``source`` then come from the series).

    Returns
    -------
    xarray.Dataset
        A field (:func:`granmri.fields.make_field`) with ``D``, ``D_sem``
        (over the tracers, pooled where they are few, see the module docstring), ``count`` (kept
        links), ``n_tracks`` (tracers behind the kept links) and ``outliers``
        (rejected links) per cell, (with ``diameter``) the part of each cell that
        tracer centres reach (coordinates ``y_reach_lo, y_reach_hi`` along y,
        ``z_reach_lo, z_reach_hi`` along z, mm), and the zone centre and width of each
        profile fitted to the tracers at their own positions with the points of that fit
        (:func:`granmri.profiles.add_tracer_zones`: ``zone_centre``, ``zone_centre_err``,
        ... along the profiles' fixed coordinate, ``point_y``, ... along ``point``).
    """
    grid = Grid.of(grid)
    if not isinstance(series_or_tracks, pd.DataFrame):
        res = analyze(series_or_tracks, grid=grid, step=step, min_count=min_count, clip=clip,
                      min_spread=min_spread, gradient_correction=gradient_correction, scene=scene,
                      diameter=diameter, **analyze_kw)
        return res.field
    tracks = series_or_tracks
    if step is None:
        raise ValueError("displacement_field: give step= (slider displacement per scan, mm) with a tracer table")
    links = link_displacements(tracks, step)
    fld = _bin_links(links, tracks, grid=grid, cell_width=cell_width, slice_z=slice_z,
                     min_count=min_count, clip=clip, min_spread=min_spread, gradient_correction=gradient_correction,
                     scene=scene, source=source, diameter=diameter)
    return _with_tracer_zones(fld, links, clip, min_spread)



def _bin_links(links, tracks, *, grid, cell_width, slice_z, min_count, clip, min_spread, gradient_correction,
               scene, source, diameter=None, cell_stats=_cell_stats):
    """The field of :func:`displacement_field` from its links (:func:`link_displacements`
    of ``tracks``; ``tracks`` gives the default extent).  ``cell_stats``: the per-cell
    pass (:func:`_cell_stats`; :func:`_cell_stats_loop` is its slow reference)."""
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
    box = _reach_box(diameter, cell_width, scene)
    cells = add_reach(xr.Dataset(coords={"y": yc, "z": zc}), y=box[0], z=box[1])
    # where the samples' centres can be: the gradient correction moves each sample to the
    # centre of that part of its cell (the cell centre away from the walls)
    yt, zt = (cell_reach(cells, c)[2] for c in ("y", "z")) if diameter is not None else (yc, zc)
    # the extent of the part of each cell that tracers reach (the change of D across it)
    hy = (cell_reach(cells, "y")[1] - cell_reach(cells, "y")[0]) if diameter is not None else np.diff(ye)
    hz = (cell_reach(cells, "z")[1] - cell_reach(cells, "z")[0]) if diameter is not None else np.diff(ze)
    D = np.full((nz, ny), np.nan)
    S = np.full((nz, ny), np.nan)
    C = np.zeros((nz, ny), dtype=np.int64)
    O = np.zeros((nz, ny), dtype=np.int64)
    T = np.zeros((nz, ny), dtype=np.int64)
    if len(links):
        ly = links["y"].to_numpy()
        lz = links["z"].to_numpy()
        iy = np.searchsorted(ye, ly, side="right") - 1
        iz = np.searchsorted(ze, lz, side="right") - 1
        ok = (iy >= 0) & (iy < ny) & (iz >= 0) & (iz < nz)
        key = (iz * ny + iy)[ok]
        raw = links["D"].to_numpy()[ok]
        pid = links["particle"].to_numpy()[ok]
        dyc = (yt[iy[ok]] - ly[ok])
        dzc = (zt[iz[ok]] - lz[ok])
        order = np.argsort(key, kind="stable")
        key, raw, pid, dyc, dzc = key[order], raw[order], pid[order], dyc[order], dzc[order]
        vals = raw
        gy = gz = np.zeros((nz, ny))
        V1 = None
        # pass 1: plain cell statistics; pass 2 (gradient_correction): every sample is
        # moved to the centre of the part of its cell that tracers reach (the cell centre
        # away from the walls) along the local gradient of pass 1 (taken between those
        # centres), so that where D is steep (the shear zone) a cell's few tracers sitting
        # off-centre do not shift its value, and beside a wall no value is extrapolated
        # into the strip no tracer centre reaches
        for npass in range(2 if gradient_correction else 1):
            if npass == 1:
                vals = raw + gy.flat[key] * dyc + gz.flat[key] * dzc
            floor = U / np.sqrt(12.0) if npass == 1 else np.zeros((nz, ny))
            own = np.full((nz, ny), np.nan)
            W = np.full((nz, ny), np.nan)
            oy = np.zeros((nz, ny))
            oz = np.zeros((nz, ny))
            k, m, var, n, nout, ntr, w, (my, mz) = cell_stats(key, vals, pid, clip, min_spread, floor, (dyc, dzc))
            C.flat[k], O.flat[k], T.flat[k] = n, nout, ntr
            D.flat[k] = np.where(n >= min_count, m, np.nan)
            own.flat[k], W.flat[k] = var, w
            oy.flat[k], oz.flat[k] = my, mz
            if npass == 0:
                # the gradient of pass 1 (the correction's, and the change of D across each
                # cell that classes the pooled variance)
                gy, wy, gz, wz = _pass1_gradients(D, yt, zt)
                U = np.hypot(gy * hy[None, :], gz * hz[:, None])
            has = np.isfinite(D)
            var = _pooled_sem(own, W, T, U, has)
            if npass == 1:
                # the correction gy * oy + gz * oz (oy, oz the kept samples' mean offset to the
                # centre) with the gradient's own error from the pass-1 variances of the
                # cells it is taken from
                var = var + oy ** 2 * _gradient_variance(wy, V1, 1) + oz ** 2 * _gradient_variance(wz, V1, 0)
            V1 = var
            S = np.where(has, np.sqrt(var), np.nan)
    fld = make_field(yc, zc, D, S, C, source=source,
                     history=f"binned from a linked tracer table; {len(links)} links; "
                             f"clipped mean (clip={clip}, min_count={min_count}), D_sem tracer jackknife pooled "
                             f"with the cells of like gradient, plus the gradient correction's error",
                     scene=scene, outliers=O, n_tracks=T)
    return fld if diameter is None else add_reach(fld, y=box[0], z=box[1])


def _reach_box(diameter, cell_width, scene):
    """The y and z ranges (mm) the centres of tracers of ``diameter`` (mm; None: no
    limit) reach in the cell frame: half a diameter from the side walls (0, W), the
    bottom (z = 0) and the top (the scene's height, where the field has a scene)."""
    if diameter is None:
        return None, None
    r = 0.5 * float(diameter)
    sd = scene.to_dict() if hasattr(scene, "to_dict") else (scene if isinstance(scene, dict) else {})
    top = float(sd["height"]) - r if sd.get("height") is not None else np.inf
    return (r, float(cell_width) - r), (r, top)


def _with_tracer_zones(fld, links, clip, min_spread):
    """The field with the zone fits to its tracers at their own positions
    (:func:`granmri.profiles.add_tracer_zones`, along the field's profile direction)."""
    from granmri.compare import profile_axis

    return add_tracer_zones(fld, links, along=profile_axis(fld), clip=clip, min_spread=min_spread)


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
    check=True,
    strict=False,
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
        Tracer diameter, mm: the location's nominal size; the tracers' centres keep
        half of it from the walls (the field's reach coordinates, see
        :func:`displacement_field`).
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
    check : bool
        Check the geometry against the data (:func:`check_motion` before linking:
        a clear motion along another direction than the step's is a
        :class:`GeometryError`; :func:`field_warnings` after binning, listed in
        ``summary["warnings"]``).
    strict : bool
        The warnings are a :class:`GeometryError` too.
    progress : bool
        Show progress bars.

    Returns
    -------
    MRIResult

    Raises
    ------
    GeometryError
        If the tracers move along another axis or against the step's sign (the
        message names the option to change and what the data show), or with
        ``strict`` if a check of the field fails.
    """
    import time

    step = float(series.step if step is None else step)
    if not np.isfinite(step) or step == 0:
        raise ValueError(f"slider step must be a non-zero displacement in mm, got {step!r}")
    grid = Grid.of(grid)
    n = len(series)
    sz = np.asarray(series.slice_z, dtype=float)
    if check and sz.size and sz.min() < 0:
        raise GeometryError(f"{series.path or 'series'}: slice heights {sz.min():g} ... {sz.max():g} mm lie below "
                            "the cell bottom (z = 0): they are scanner coordinates, not heights in the cell frame; "
                            "give the heights (experiment.toml: slice_z_mm) or analyse the study with --bottom")
    if view_scan is None:
        view_scan = min(n // 2, max(0, n - 2))
    t0 = time.perf_counter()
    located = locate_series(series, diameter, progress=progress, keep_views=(view_scan,), **(locate_kw or {}))
    tracers = located.tracers
    motion = None
    if check and n > 1:
        motion = check_motion(tracers, step)
        if motion.direction is not None and not motion.agrees:
            raise GeometryError(f"{series.path or 'series'}: " + _motion_error(motion, step, series.x_axis))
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
                     scene=scene, source=f"granmri.mri.analyze({series.path or 'in-memory series'})",
                     diameter=diameter)
    fld = _with_tracer_zones(fld, links, clip, min_spread)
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
    if check and n > 1:
        linkable = int(sum(c for c, f in zip(located.n_per_scan, located.frames) if f + 1 in set(located.frames)))
        warnings = field_warnings(fld, n_links=len(links), n_linkable=linkable, motion=motion)
        summary["motion_check"] = motion.to_dict()
        summary["warnings"] = warnings
        if strict and warnings:
            raise GeometryError(f"{series.path or 'series'}: {len(warnings)} check(s) failed (strict): "
                                + "; ".join(warnings))
    return MRIResult(field=fld, tracks=tracks, links=links, summary=summary, link_report=report,
                     view=located.views.get(view_scan))


def zone_summary(fld):
    """Zone centre and width per height from erf fits of D(y), as a list of dicts (mm;
    ``resolved`` False: the width is an upper bound; ``estimator``): the fits to the tracers
    at their own positions where the field holds them (:func:`granmri.profiles.add_tracer_zones`,
    ``"tracers"``), else of the cell means (``granmri.profiles.zone_table``, ``"cells"``)."""
    zt = stored_zones(fld, "y")
    est = "tracers"
    if zt is None:
        zt, est = zone_table(fld, along="y", min_count=1), "cells"
    return [dict(z=r.z, center=r.center, width=r.width, center_err=r.center_err, width_err=r.width_err,
                 ok=bool(r.ok), resolved=bool(r.resolved), estimator=est) for r in zt.itertuples()]


class GeometryError(ValueError):
    """The user's geometry (step, x axis) disagrees with the data, or (``strict``) the
    field fails a check; the message names the option and what the data show."""


@dataclass(frozen=True)
class MotionCheck:
    """What :func:`check_motion` found.

    Attributes
    ----------
    direction : str or None
        Where the tracers that move by about one step go between successive scans,
        in the frame the user gave: ``"+x"``, ``"-x"``, ``"+y"``, ``"-y"``; None if
        no such motion stands out from the random pairs.
    expected : str
        ``"+x"`` for a positive step, ``"-x"`` for a negative one.
    counts : dict
        Tracer pairs (a tracer and one in the next scan, same slice) whose
        displacement lies in the sector of each direction (0.5 to 1.3 steps along
        it, within max(0.3 mm, 0.1 step) across it).
    displacement_mm : float or None
        Median displacement along ``direction`` of the pairs in its sector, mm.
    scan_pairs : int
        Successive scan pairs examined.
    """

    direction: str | None
    expected: str
    counts: dict
    displacement_mm: float | None
    scan_pairs: int

    @property
    def agrees(self) -> bool:
        return self.direction == self.expected

    def to_dict(self):
        return dict(direction=self.direction, expected=self.expected, counts=dict(self.counts),
                    displacement_mm=self.displacement_mm, scan_pairs=self.scan_pairs)


_DIRS = {"+x": (1.0, 0.0), "-x": (-1.0, 0.0), "+y": (0.0, 1.0), "-y": (0.0, -1.0)}


def check_motion(tracers, step, *, max_pairs=4) -> MotionCheck:
    """The direction in which tracers move by about one step between successive scans.

    For a few pairs of successive scans (consecutive ``frame``), every tracer is paired
    with every tracer of the next scan in the same slice within 1.5 steps in (x, y);
    the pairs are counted in four sectors: 0.5 to 1.3 |step| along +x, -x, +y, -y and
    within max(0.3 mm, 0.1 |step|) across.  Random pairs fill the four sectors alike;
    the tracers that move with the slider (D near 1, the moving part of a split-bottom
    or closed cell) fill one.  The linker is not used, so a wrong axis or sign cannot
    bias the answer.

    Parameters
    ----------
    tracers : pandas.DataFrame
        Located tracers in the cell frame (``x, y`` mm, ``slice``, ``frame``), as
        :func:`granmri.tracers.locate_series` gives them.
    step : float
        The slider step the user gave, mm (signed).
    max_pairs : int
        Scan pairs examined (spread over the series).

    Returns
    -------
    MotionCheck
        ``direction`` is the sector with the most pairs when its excess over the
        background (the median of the other three) is at least 30 pairs, 5 sigma
        (Poisson) and three times the runner-up's excess; else None.
    """
    from scipy.spatial import cKDTree

    s = abs(float(step))
    expected = "+x" if step > 0 else "-x"
    counts = {k: 0 for k in _DIRS}
    frames = np.unique(tracers["frame"].to_numpy()) if len(tracers) else np.zeros(0, int)
    cand = [f for f in frames[:-1] if f + 1 in set(frames.tolist())]
    if len(cand) > max_pairs:
        cand = [cand[i] for i in np.unique(np.linspace(0, len(cand) - 1, max_pairs).round().astype(int))]
    vecs = []
    by = {f: g for f, g in tracers.groupby("frame")} if len(tracers) else {}
    for f in cand:
        a, b = by[f], by[f + 1]
        for sl, ga in a.groupby("slice"):
            gb = b[b["slice"] == sl]
            if gb.empty:
                continue
            pb = gb[["x", "y"]].to_numpy(float)
            pa = ga[["x", "y"]].to_numpy(float)
            tree = cKDTree(pb)
            for i, nb in enumerate(tree.query_ball_point(pa, 1.5 * s)):
                if nb:
                    vecs.append(pb[nb] - pa[i])
    v = np.concatenate(vecs) if vecs else np.zeros((0, 2))
    across = max(0.3, 0.1 * s)
    along_of = {}
    for k, d in _DIRS.items():
        al = v @ np.asarray(d)
        ac = np.abs(v @ np.asarray((-d[1], d[0])))
        m = (al >= 0.5 * s) & (al <= 1.3 * s) & (ac <= across)
        counts[k] = int(m.sum())
        along_of[k] = al[m]
    order = sorted(counts, key=counts.get, reverse=True)
    bg = float(np.median([counts[k] for k in order[1:]]))  # random pairs: the same in every sector
    e1, e2 = counts[order[0]] - bg, counts[order[1]] - bg
    direction = order[0] if (e1 >= 30 and e1 > 5 * np.sqrt(bg + 1) and e1 > 3 * max(e2, 0.0)) else None
    disp = float(np.median(along_of[direction])) if direction else None
    return MotionCheck(direction=direction, expected=expected, counts=counts, displacement_mm=disp,
                       scan_pairs=len(cand))


def _motion_error(mc: MotionCheck, step, x_axis):
    """The GeometryError message of a disagreeing motion check."""
    shown = f"the tracers that move go {mc.direction[0]}{mc.displacement_mm:.2f} mm along " \
            f"{'x' if mc.direction[1] == 'x' else 'y'} per scan " \
            f"({mc.counts[mc.direction]} tracer pairs, {mc.counts[mc.expected]} along {mc.expected})"
    if mc.direction[1] == "x":
        return (f"the step's sign is wrong: {shown}, but the step is {step:+g} mm; "
                f"use --step {-step:g} (experiment.toml: step_mm = {-step:g})")
    other = "rows" if x_axis == "cols" else "cols"
    return (f"the x axis is wrong: {shown}, across the cell, not along x_axis = '{x_axis}' (the image "
            f"{x_axis}); use --x-axis {other} (experiment.toml: x_axis = \"{other}\")")


def field_warnings(fld, *, n_links, n_linkable, motion=None, min_cells_across=10):
    """The checks of a measured field that are warnings (errors with ``strict``).

    Parameters
    ----------
    fld : xarray.Dataset
        The field (``D``, ``D_sem``, coords ``y``, ``z``).
    n_links : int
        Links behind the field.
    n_linkable : int
        Tracers in the scans that have a next scan (the most links there could be).
    motion : MotionCheck, optional
        A check that found no motion of the step's size gives a warning.
    min_cells_across : int
        Fewest cells across the cell (y) for erf profiles to mean something.

    Returns
    -------
    list of str
        One sentence per failed check: fewer than 30 % of the tracers linked (or
        fewer than 100 links); D outside [-0.1, 1.1] in more than 5 % of the cells with
        data; heights whose D(y) profile does not rise monotonically (a fall larger than
        0.1 + 3 standard errors between neighbouring cells against the profile's trend,
        or a total rise below 0.5); fewer than ``min_cells_across`` cells across; no
        motion of the step's size.
    """
    out = []
    if motion is not None and motion.direction is None:
        out.append(f"no tracer motion of the step's size (0.5 to 1.3 steps) stands out "
                   f"between successive scans (pairs per direction {motion.counts}): the step, or the scans' "
                   "tracers, are not what the analysis assumes (scans without tracers?)")
    frac = n_links / n_linkable if n_linkable else 0.0
    if n_links < 100 or frac < 0.3:
        out.append(f"few links: {n_links} links for {n_linkable} tracers that have a next scan ({100 * frac:.0f} %); "
                   "expected most tracers linked (at least 30 % and 100 links)")
    D = fld["D"].values
    fin = np.isfinite(D)
    if fin.any():
        bad = (D[fin] < -0.1) | (D[fin] > 1.1)
        if bad.mean() > 0.05:
            out.append(f"D outside [-0.1, 1.1] in {100 * bad.mean():.0f} % of the {int(fin.sum())} cells with data "
                       "(more than 5 %): D = dx / step should lie between 0 and 1")
    ny = int(fld.sizes["y"])
    if ny < min_cells_across:
        out.append(f"only {ny} cells across the cell (fewer than {min_cells_across}): the profiles D(y) cannot "
                   "resolve a shear zone; use a smaller --dy")
    else:
        S = fld["D_sem"].values if "D_sem" in fld else np.zeros_like(D)
        bad_z = []
        for j, z in enumerate(fld["z"].values):
            row, sem = D[j], S[j]
            k = np.isfinite(row)
            if k.sum() < 5:
                continue
            r, e = row[k], np.nan_to_num(sem[k], nan=0.0)
            trend = np.mean(r[-3:]) - np.mean(r[:3])
            sgn = 1.0 if trend >= 0 else -1.0
            falls = -sgn * np.diff(r) - (0.1 + 3 * np.hypot(e[1:], e[:-1]))
            if abs(trend) < 0.5 or np.any(falls > 0):
                bad_z.append(float(z))
        if bad_z:
            out.append(f"the profiles D(y) do not rise monotonically at {len(bad_z)} of {int(fld.sizes['z'])} "
                       f"heights (z = {', '.join(f'{z:g}' for z in bad_z[:8])}{' ...' if len(bad_z) > 8 else ''} mm): "
                       "a fall against the trend beyond the noise, or a rise below 0.5")
    return out


@dataclass(frozen=True)
class BottomEstimate:
    """The cell bottom found in a localizer (:func:`localizer_bottom`).

    Attributes
    ----------
    bottom_mm : float
        Scanner coordinate of the packing's bottom edge along the slice normal, mm.
    sd_mm : float
        Its standard deviation, mm.
    n_tracers : int
        Tracers located in the localizer frames used.
    frames : tuple of int
        The localizer frames whose plane contains the normal.
    source : str
        The localizer's folder.
    """

    bottom_mm: float
    sd_mm: float
    n_tracers: int
    frames: tuple
    source: str

    def to_dict(self):
        return dict(bottom_mm=self.bottom_mm, sd_mm=self.sd_mm, n_tracers=self.n_tracers, frames=list(self.frames),
                    source=self.source)


def localizer_bottom(path, normal, *, up="+z", diameter=PAPER_TRACER_MM, k=3, window_mm=5.0) -> BottomEstimate:
    """The packing's bottom edge in a localizer (a TriPilot scan of several orientations).

    The tracers are located (:func:`granmri.tracers.locate`) in the localizer frames
    whose plane contains the slice normal ``normal`` (vertical planes for horizontal
    slices), and their centres' coordinates along the normal are pooled.  Seeds
    rest on the bottom, so the centres start one radius above it; with a density
    ``lam`` of centres per mm along the normal (counted in the lowest ``window_mm``, at
    most half the tracers' extent),
    the gap from there to the ``k``-th lowest centre is Gamma(k, lam): the bottom is
    the k-th lowest centre minus the radius minus k / lam, with standard deviation
    sqrt(k) / lam (k = 3 tolerates two spurious detections below the packing).

    Parameters
    ----------
    path : str or Path
        The localizer scan folder (ParaVision).
    normal : sequence of 3 float
        The slice normal of the image stacks (scanner coordinates).
    up : {"+z", "-z"}
        The cell's up along ``normal``; for ``"-z"`` the bottom is the highest edge.
    diameter : float
        Tracer diameter, mm.
    k : int
        Order statistic used.
    window_mm : float
        Height above the lowest centres over which the density is counted, mm.

    Returns
    -------
    BottomEstimate

    Raises
    ------
    GeometryError
        If no frame contains the normal or fewer than 10 tracers are found (the
        message names ``--bottom``).
    """
    from granmri.io import read_frame_geometry, resolve_pdata
    from granmri.io.paravision import WORD_TYPES, BYTE_ORDERS
    from granmri.io.jcamp import read_jcamp
    from granmri.tracers import locate

    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    g = read_frame_geometry(path)
    pd_ = resolve_pdata(path)
    vp = read_jcamp(pd_ / "visu_pars")
    if len(g.size) != 2:
        raise GeometryError(f"{path}: a 3-D localizer; give the cell bottom with --bottom")
    cols, rows = g.size
    dt = np.dtype(BYTE_ORDERS.get(vp.get("VisuCoreByteOrder", "littleEndian"), "<")
                  + WORD_TYPES[vp["VisuCoreWordType"]])
    raw = np.fromfile(pd_ / "2dseq", dtype=dt).reshape(g.n_frames, rows, cols)
    slope = np.broadcast_to(np.atleast_1d(np.asarray(vp.get("VisuCoreDataSlope", 1.0), float)), (g.n_frames,))
    offs = np.broadcast_to(np.atleast_1d(np.asarray(vp.get("VisuCoreDataOffs", 0.0), float)), (g.n_frames,))
    px = (g.extent[1] / rows, g.extent[0] / cols)  # (row, col)
    sgn = 1.0 if up == "+z" else -1.0
    heights, used = [], []
    for f in range(g.n_frames):
        o = g.orientation[f]
        if abs(o[2] @ n) > 0.1:  # the plane does not contain the normal
            continue
        img = raw[f].astype(float) * slope[f] + offs[f]
        found = locate(img, diameter / min(px))
        if len(found) == 0:
            continue
        c, r = found["x_px"].to_numpy(float), found["y_px"].to_numpy(float)
        P = g.position[f] + np.outer((c + 0.5) * px[1], o[0]) + np.outer((r + 0.5) * px[0], o[1])
        heights.append(sgn * (P @ n))
        used.append(f)
    h = np.sort(np.concatenate(heights)) if heights else np.zeros(0)
    if not used:
        raise GeometryError(f"{path}: no localizer frame contains the slice normal {tuple(np.round(n, 3))} (none "
                            "shows the packing's height); give the cell bottom with --bottom")
    if h.size < 10:
        raise GeometryError(f"{path}: only {h.size} tracers in the localizer frames {used}; cannot find the packing's "
                            "bottom edge: give it with --bottom")
    window = min(float(window_mm), 0.5 * float(h[-1] - h[0]))  # inside the packing's tracers
    lam = max(np.sum(h <= h[0] + window) - 1, 1) / window
    b = h[k - 1] - 0.5 * diameter - k / lam
    return BottomEstimate(bottom_mm=float(sgn * b), sd_mm=float(np.sqrt(k) / lam), n_tracers=int(h.size),
                          frames=tuple(used), source=str(path))
def displacement_field_per_step(tracks, field, *, step, min_count=3, clip=3.0, min_spread=0.02,
                                gradient_correction=True):
    """The field of every slider step beside the average: D(step, z, y).

    The links of one step (tracers seen in scans k and k + 1) are binned on the grid of
    the average field ``field`` with the links' median clip of :func:`displacement_field`
    (without its floors from the spread of the tracers' means and of D across the cell, which
    one step's few links cannot estimate);
    with ``gradient_correction`` every sample is moved to its cell centre (beside a wall
    the centre of the part tracers reach, where ``field`` records it) along the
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
            # to the centre of the part of each cell tracers reach, as the average field
            yt, zt = cell_reach(field, "y")[2], cell_reach(field, "z")[2]
            D0 = np.asarray(field["D"].values, float)
            gy, _, gz, _ = _pass1_gradients(D0, yt, zt)
            vals = vals + gy[iz, iy] * (yt[iy] - ly[ok]) + gz[iz, iy] * (zt[iz] - lz[ok])
        key = (ik * nz + iz) * ny + iy
        # the links' median clip of _clipped_stats for every cell of every step at once (not its
        # floors from the tracers' spread and the change of D across the cell)
        g = pd.DataFrame({"k": key, "v": vals})
        cells, ci = np.unique(key, return_inverse=True)
        dev, s = median_spread(vals, ci, cells.size, min_spread)
        keep = dev <= clip * s[ci]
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
