"""The displacement prediction of the linker: (y, z) tables of x-displacements.

Two tables predict where a tracer goes between two scans: :func:`vote_table` (the
first estimate: in each (y, z) cell, the mode of all candidate displacements
between tracers close in y and z) and :func:`predict_table` (the median of measured
displacements per cell).  Both are :class:`DisplacementTable`; cells without a value
are filled from the nearest cell with one (:func:`fill_table`) and a table is read
at tracer positions by bilinear interpolation, clamped at the edges
(:func:`table_interpolator`, also the renderer's sampler of a field's D).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

__all__ = ["DisplacementTable", "fill_table", "table_interpolator", "predict_table", "vote_table"]


@dataclass(frozen=True)
class DisplacementTable:
    """x-displacements per unit frame on a (y, z) grid of cells.

    Attributes
    ----------
    y, z : numpy.ndarray
        Cell centres, mm, ascending.
    dx : numpy.ndarray, shape (len(z), len(y))
        Displacement per unit frame, mm, filled (no NaN).
    n : numpy.ndarray or None
        Values behind each cell (None for the vote, which counts candidate pairs,
        not displacements).
    """

    y: np.ndarray
    z: np.ndarray
    dx: np.ndarray
    n: np.ndarray | None = None

    def interpolator(self):
        """``f(y, z) -> dx`` at tracer positions (:func:`table_interpolator` of this table)."""
        return table_interpolator(self.y, self.z, self.dx)


def _bin_edges(v, width):
    lo, hi = float(np.min(v)), float(np.max(v))
    n = max(1, int(np.ceil((hi - lo) / width - 1e-9)))   # a span of exactly k widths is k bins
    return lo + np.arange(n + 1) * ((hi - lo) / n if hi > lo else width) - (0 if hi > lo else width / 2)


def fill_table(T):
    """Fill the NaN cells of a 2-D table from the nearest filled cell.

    Parameters
    ----------
    T : numpy.ndarray
        A 2-D table (for example (z, y) cells of a field).

    Returns
    -------
    numpy.ndarray
        ``T`` itself when it has no NaN, zeros when it has nothing else, else a copy
        with every NaN cell taking the value of the nearest (Euclidean, in cells)
        finite one.
    """
    bad = ~np.isfinite(T)
    if not bad.any():
        return T
    if bad.all():
        return np.zeros_like(T)
    idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
    return T[tuple(idx)]


def table_interpolator(yc, zc, T):
    """Bilinear interpolation of a filled (z, y) table, clamped at the table's edges.

    The one (y, z) interpolator of the project: the linker reads its vote table
    with it and the synthetic renderer samples a field's D with it
    (:func:`data_synthetic.mri.field_sampler`).

    Parameters
    ----------
    yc, zc : numpy.ndarray
        Cell centres, mm, ascending (a single cell is extended as a constant).
    T : numpy.ndarray, shape (len(zc), len(yc))
        Values, without NaN (see :func:`fill_table`).

    Returns
    -------
    callable
        ``f(y, z)`` for 1-D arrays of positions (mm): the interpolated values, with
        positions outside the table clamped to its edge cells' centres.
    """
    from scipy.interpolate import RegularGridInterpolator

    if yc.size == 1 or zc.size == 1:
        yy = yc if yc.size > 1 else np.array([yc[0] - 1, yc[0] + 1])
        zz = zc if zc.size > 1 else np.array([zc[0] - 1, zc[0] + 1])
        TT = np.broadcast_to(T, (zz.size if zc.size == 1 else T.shape[0], yy.size if yc.size == 1 else T.shape[1]))
        yc, zc, T = yy, zz, np.array(TT)
    f = RegularGridInterpolator((zc, yc), T, bounds_error=False, fill_value=None)

    def predict(y, z):
        y = np.clip(np.asarray(y, float), yc[0], yc[-1])
        z = np.clip(np.asarray(z, float), zc[0], zc[-1])
        return f(np.column_stack([z, y]))

    return predict


def predict_table(dx, y, z, *, bin_y=0.5, bin_z=1.6, yz_range=None, min_count=3, smooth=0.0):
    """Bin displacements per unit frame on a (y, z) grid: the median per cell.

    Parameters
    ----------
    dx : array_like
        x-displacements per unit frame, mm.
    y, z : array_like
        Positions, mm.
    bin_y, bin_z : float
        Bin sizes, mm.
    yz_range : ((y0, y1), (z0, z1)), optional
        Grid extent (default: the data's).
    min_count : int
        Cells with fewer values are filled from their nearest neighbour.
    smooth : float
        Optional Gaussian smoothing of the table, in bins.

    Returns
    -------
    DisplacementTable
        Bin centres ``y, z`` (mm), the median displacement per cell ``dx`` (filled,
        mm) and the values per cell ``n``.
    """
    dx = np.asarray(dx, float)
    y = np.asarray(y, float)
    z = np.asarray(z, float)
    if yz_range is None:
        yz_range = ((y.min(), y.max()), (z.min(), z.max())) if dx.size else ((0, 1), (0, 1))
    ye = _bin_edges(np.asarray(yz_range[0], float), bin_y)
    ze = _bin_edges(np.asarray(yz_range[1], float), bin_z)
    iy = np.clip(np.searchsorted(ye, y, side="right") - 1, 0, ye.size - 2)
    iz = np.clip(np.searchsorted(ze, z, side="right") - 1, 0, ze.size - 2)
    ny, nz = ye.size - 1, ze.size - 1
    T = np.full((nz, ny), np.nan)
    N = np.zeros((nz, ny), dtype=np.int64)
    if dx.size:
        key = iz * ny + iy
        order = np.argsort(key, kind="stable")
        ks = key[order]
        vs = dx[order]
        starts = np.r_[0, np.nonzero(np.diff(ks))[0] + 1]
        ends = np.r_[starts[1:], ks.size]
        for s, e in zip(starts, ends):
            k = ks[s]
            N.flat[k] = e - s
            if e - s >= min_count:
                T.flat[k] = np.median(vs[s:e])
    T = fill_table(T)
    if smooth > 0:
        T = ndimage.gaussian_filter(T, smooth, mode="nearest")
    return DisplacementTable(y=0.5 * (ye[1:] + ye[:-1]), z=0.5 * (ze[1:] + ze[:-1]), dx=T, n=N)


def vote_table(A, B, dframe, *, dx_range, r_y, r_z, bin_y, bin_z, yz_range, dx_bin=0.05):
    """First displacement estimate: in each (y, z) cell, the mode of all candidate
    displacements x_b - x_a of tracer pairs close in y and z (per unit frame).

    Parameters
    ----------
    A, B : numpy.ndarray, shape (n, 3)
        Tracer positions (x, y, z), mm, in two frames ``dframe`` apart.
    dframe : float
        Frames between A and B.
    dx_range : (float, float)
        Displacements per frame considered, mm.
    r_y, r_z : float
        Largest |dy|, |dz| of a candidate pair, mm.
    bin_y, bin_z : float
        Cell sizes, mm.
    yz_range : ((y0, y1), (z0, z1))
        Extent of the table, mm.
    dx_bin : float
        Histogram bin of the displacements, mm.

    Returns
    -------
    DisplacementTable
        The mode per cell (filled), ``n`` None.
    """
    lo, hi = dx_range
    lo, hi = lo * dframe, hi * dframe
    cx = 0.5 * (hi - lo)
    # Chebyshev box search in scaled coordinates
    sa = np.column_stack([(A[:, 0] + 0.5 * (hi + lo)) / cx, A[:, 1] / r_y, A[:, 2] / r_z])
    sb = np.column_stack([B[:, 0] / cx, B[:, 1] / r_y, B[:, 2] / r_z])
    tree = cKDTree(sb)
    pairs = tree.query_ball_point(sa, 1.0, p=np.inf)
    ia = np.repeat(np.arange(len(A)), [len(p) for p in pairs])
    ib = np.fromiter((j for p in pairs for j in p), dtype=np.int64, count=ia.size)
    d = (B[ib, 0] - A[ia, 0]) / dframe
    ym = 0.5 * (A[ia, 1] + B[ib, 1])
    zm = 0.5 * (A[ia, 2] + B[ib, 2])
    ye = _bin_edges(np.asarray(yz_range[0], float), bin_y)
    ze = _bin_edges(np.asarray(yz_range[1], float), bin_z)
    ny, nz = ye.size - 1, ze.size - 1
    nd = int(np.ceil((hi - lo) / dframe / dx_bin)) + 1
    H = np.zeros((nz, ny, nd))
    if d.size:
        iy = np.clip(np.searchsorted(ye, ym, side="right") - 1, 0, ny - 1)
        iz = np.clip(np.searchsorted(ze, zm, side="right") - 1, 0, nz - 1)
        idd = np.clip(np.rint((d - lo / dframe) / dx_bin).astype(np.int64), 0, nd - 1)
        np.add.at(H, (iz, iy, idd), 1.0)
    # smooth along dx (histogram kernel) and a little in y, z
    H = ndimage.gaussian_filter(H, (0.7, 0.7, 2.0), mode="constant")
    T = lo / dframe + np.argmax(H, axis=2) * dx_bin
    T[H.max(axis=2) <= 0] = np.nan
    return DisplacementTable(y=0.5 * (ye[1:] + ye[:-1]), z=0.5 * (ze[1:] + ze[:-1]), dx=fill_table(T))


