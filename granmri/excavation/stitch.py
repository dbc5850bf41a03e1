"""Stitching: the layers' profiles, placed at their heights, into a field D(y, z)
(:mod:`granmri.fields`), interpolated in z between neighbouring layers only."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from granmri.excavation.profiles import bin_profile
from granmri.fields import Grid, make_field

__all__ = ["stitch"]


def stitch(profiles, layers, *, grid=0.5, width=None, max_gap=None, method="pchip", source="excavation"):
    """D(y, z) from layer profiles at their heights, interpolated in z between
    neighbouring layers only (NaN outside, never extrapolated).

    Parameters
    ----------
    profiles : sequence of pandas.DataFrame
        Per-row profiles (:func:`layer_profile`), one per layer.
    layers : pandas.DataFrame or sequence of float
        The layer table (column ``z_mm``) in the same order, or the heights, mm.
    grid : granmri.fields.Grid or float
        The output grid (a float ``g`` is ``Grid(dy=g, dz=g)``).  In y: cells of about
        ``grid.dy`` (:meth:`~granmri.fields.Grid.edges`) over ``grid.y_range``, default
        0..``width``.  In z the field's points are *nodes* (layer heights lie on them, no
        cells in z): ``ceil((z_high - z_low) / grid.dz) + 1`` equally spaced heights from
        ``z_low`` to ``z_high`` inclusive, so at most ``grid.dz`` apart, where
        ``(z_low, z_high)`` is ``grid.z_range``, default the lowest and the highest layer;
        ``grid.dz`` None means 0.5 mm.
    width : float, optional
        Cell width W, mm, the default y range 0..W (default: the profiles' y range, to
        the edge of their last row).
    max_gap : float, optional
        Do not interpolate across layers (with data at that y) farther apart than this,
        mm.
    method : {"pchip", "linear"}
        Interpolation in z at each y: monotone piecewise-cubic (PCHIP: follows an erf
        step between layers better than straight lines, never overshoots the data) or
        linear.  ``D_sem`` is propagated with the linear weights in both cases.
    source : str

    Returns
    -------
    xarray.Dataset
        A field (:func:`granmri.fields.make_field`) with ``D``, ``D_sem`` and ``count``
        (image rows behind each cell, from the one or two layers used).
    """
    zs = np.asarray(layers["z_mm"] if isinstance(layers, pd.DataFrame) else layers, float)
    if len(zs) != len(profiles):
        raise ValueError(f"stitch: {len(profiles)} profiles but {len(zs)} layer heights")
    if len(zs) < 2:
        raise ValueError("stitch: need at least 2 layers")
    if method not in ("pchip", "linear"):
        raise ValueError(f"stitch: method must be 'pchip' or 'linear', got {method!r}")
    if len(np.unique(zs)) != len(zs):
        raise ValueError("stitch: repeated layer height")
    order = np.argsort(zs)
    zs = zs[order]
    profiles = [profiles[i] for i in order]
    grid = Grid.of(grid, name="stitch: grid")
    if grid.y_range is None and width is None:
        width = max(float(p["y"].max()) for p in profiles) + 0.5 * float(np.median(np.diff(profiles[0]["y"])))
    edges = grid.edges("y", (0.0, width))
    z_lo, z_hi = grid.extent("z", (zs[0], zs[-1]))
    nz = int(math.ceil((z_hi - z_lo) / grid.step("z", 0.5))) + 1
    zg = np.linspace(z_lo, z_hi, nz)
    binned = [bin_profile(p, edges) for p in profiles]
    yc = binned[0]["y"].to_numpy()
    Dk = np.stack([b["D"].to_numpy() for b in binned])       # (L, ny)
    Sk = np.stack([b["D_sem"].to_numpy() for b in binned])
    Nk = np.stack([b["n"].to_numpy() for b in binned])
    D = np.full((len(zg), len(yc)), np.nan)
    Se = np.full_like(D, np.nan)
    Ct = np.zeros(D.shape, np.int64)
    for j in range(len(yc)):
        ok = np.isfinite(Dk[:, j])
        if not ok.any():
            continue
        zk, dk, sk, nk = zs[ok], Dk[ok, j], Sk[ok, j], Nk[ok, j]
        inside = (zg >= zk[0] - 1e-9) & (zg <= zk[-1] + 1e-9)
        if not inside.any():
            continue
        zi = zg[inside]
        hi = np.clip(np.searchsorted(zk, zi, side="left"), 0, len(zk) - 1)
        lo = np.clip(hi - 1, 0, len(zk) - 1)
        exact = np.abs(zk[hi] - zi) < 1e-9
        lo = np.where(exact, hi, lo)
        gap = zk[hi] - zk[lo]
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(gap > 0, (zi - zk[lo]) / gap, 0.0)
        if method == "pchip" and len(zk) >= 3:
            from scipy.interpolate import PchipInterpolator

            d = PchipInterpolator(zk, dk, extrapolate=False)(zi)
        else:
            d = (1 - t) * dk[lo] + t * dk[hi]
        s = np.sqrt(((1 - t) * np.nan_to_num(sk[lo])) ** 2 + (t * np.nan_to_num(sk[hi])) ** 2)
        c = np.where(lo == hi, nk[hi], nk[lo] + nk[hi])
        if max_gap is not None:
            far = gap > max_gap
            d[far] = np.nan
            s[far] = np.nan
            c[far] = 0
        D[inside, j] = d
        Se[inside, j] = s
        Ct[inside, j] = c
    hist = (f"stitched {len(zs)} layers z = {zs[0]:.2f}..{zs[-1]:.2f} mm, {method} in z between layers, "
            f"dy = {np.median(np.diff(yc)) if len(yc) > 1 else grid.dy:.3g} mm")
    return make_field(yc, zg, D, Se, Ct, source=source, history=hist)
