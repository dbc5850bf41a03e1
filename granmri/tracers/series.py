"""Tracers of a whole scan series, in the cell frame.

:func:`locate_series` runs :func:`granmri.tracers.locate_scan` on the x/y view
(:class:`XYScan`: rows = y across the cell, columns = x along the shear) of every
scan and converts the positions to the cell frame (x along the shear, y across from
the wall y = 0, z up; mm), with the walls from the series or from the tracer cloud
(:func:`estimate_walls`) and the slider step number of each scan
(:func:`frame_numbers`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from granmri.tracers.location import PAPER_TRACER_MM
from granmri.tracers.scan import locate_scan

__all__ = ["XYScan", "xy_view", "frame_numbers", "estimate_walls", "LocatedSeries", "locate_series"]


@dataclass(frozen=True)
class XYScan:
    """A scan of a series seen with rows = y (across the cell) and columns = x (along
    the shear), with the series' slice heights; what :func:`locate_scan` locates and
    the slice figure draws.

    Attributes
    ----------
    index : int
        The scan's index in the series.
    data : numpy.ndarray, shape (slices, y, x)
        The images.
    pixel_size : (float, float)
        (row, col) = (y, x) pixel size, mm per pixel.
    slice_z : numpy.ndarray
        Slice heights, mm (the series' cell-frame heights when it has one per slice,
        else the scan's own).
    slice_thickness : float
        Slice thickness, mm.
    """

    index: int
    data: np.ndarray
    pixel_size: tuple[float, float]
    slice_z: np.ndarray
    slice_thickness: float


def xy_view(series, index):
    """The :class:`XYScan` of scan ``index`` of ``series`` (loaded once).

    Parameters
    ----------
    series : granmri.io.ScanSeries
    index : int

    Returns
    -------
    XYScan
    """
    scan = series.load(index)
    ps = tuple(scan.pixel_size)
    slice_z = series.slice_z if series.slice_z is not None and len(series.slice_z) == scan.data.shape[0] \
        else scan.slice_z
    return XYScan(index=int(index), data=series.image_xy(scan.data),
                  pixel_size=ps if series.x_axis == "cols" else (ps[1], ps[0]), slice_z=slice_z,
                  slice_thickness=scan.slice_thickness)


def frame_numbers(series):
    """Slider step number of each scan.

    ``series.frames`` when given (a study's scans), else ``meta["scan"]`` of
    in-memory scans or the trailing integers of the scan file
    names, when they are increasing (so a missing scan leaves a gap), else 0..n-1;
    shifted so that the first is 0.

    Parameters
    ----------
    series : granmri.io.ScanSeries

    Returns
    -------
    numpy.ndarray of int
    """
    n = len(series.scans)
    if getattr(series, "frames", None) is not None:
        f = np.asarray(series.frames, dtype=int)
        return f - f.min()
    nums = []
    for s in series.scans:
        meta = getattr(s, "meta", None)
        if isinstance(meta, dict) and isinstance(meta.get("scan"), (int, np.integer)):
            nums.append(int(meta["scan"]))  # in-memory scan that knows its step
            continue
        if not hasattr(s, "name"):
            return np.arange(n)
        m = re.findall(r"(\d+)", s.name)
        if not m:
            return np.arange(n)
        nums.append(int(m[-1]))
    nums = np.asarray(nums)
    if n > 1 and not np.all(np.diff(nums) > 0):
        return np.arange(n)
    return nums - nums.min() if n else nums


def estimate_walls(y_px, radius_px):
    """Cell walls (pixel coordinates across the cell) from the tracer cloud's extent.

    Parameters
    ----------
    y_px : array_like
        Across-cell pixel coordinates of all tracers of a scan (or a series).
    radius_px : float
        Tracer radius, pixels: a centre cannot come closer to a wall.

    Returns
    -------
    numpy.ndarray
        Shape (2,): the pixel coordinates of y = 0 and y = W (the pair a
        ``ScanSeries.walls_px`` holds).
    """
    y = np.asarray(y_px, float)
    if y.size < 20:
        raise ValueError(f"too few tracers to find the cell walls: {y.size} located, need at least 20 tracers "
                         "(blank or saturated images? else give walls_px in experiment.toml)")
    q = min(0.5, 2.0 / y.size)
    return np.array([float(np.quantile(y, q) - radius_px), float(np.quantile(y, 1 - q) + radius_px)])


@dataclass(frozen=True)
class LocatedSeries:
    """What :func:`locate_series` returns.

    Attributes
    ----------
    tracers : pandas.DataFrame
        One row per tracer of every scan: ``x`` (mm, along the shear, from the first
        image column), ``y`` (mm, across the cell from the wall y = 0), ``z`` (mm,
        cell frame), ``x_px, y_px`` (pixels of the x/y view: column, row),
        ``mass, size, signal, slice, n_slices`` (:func:`locate_scan`), ``scan``
        (index in the series) and ``frame`` (slider step number,
        :func:`frame_numbers`).
    walls_px : (float, float)
        Pixel rows (of the x/y view) of the walls y = 0 and y = W.
    walls_estimated : bool
        The walls came from the tracer cloud (:func:`estimate_walls`).
    cell_width : float
        W, mm.
    frames : tuple of int
        Slider step number of each scan.
    n_per_scan : tuple of int
        Tracers located in each scan.
    pixel_size : (float, float)
        (y, x) pixel size of the x/y view, mm per pixel.
    views : dict of int to XYScan
        The x/y views kept (``keep_views`` of :func:`locate_series`), by scan index.
    """

    tracers: pd.DataFrame
    walls_px: tuple[float, float]
    walls_estimated: bool
    cell_width: float
    frames: tuple[int, ...]
    n_per_scan: tuple[int, ...]
    pixel_size: tuple[float, float]
    views: dict[int, XYScan] = field(default_factory=dict)


def locate_series(series, diameter=PAPER_TRACER_MM, *, progress=False, keep_views=(), **kw):
    """Locate the tracers of every scan of a series, in the cell frame.

    Parameters
    ----------
    series : granmri.io.ScanSeries
        The scans, the shear axis (``x_axis``), the walls (``walls_px``; None:
        estimated from the tracer cloud, see :func:`estimate_walls`) and the slice
        heights in the cell frame (``slice_z``).
    diameter : float
        Tracer diameter, mm.
    progress : bool
        Show a tqdm bar over the scans.
    keep_views : iterable of int
        Scans whose :class:`XYScan` is kept in the result (for figures), so that no
        scan is loaded twice.
    **kw
        Passed to :func:`locate_scan` and :func:`granmri.tracers.locate` (``bottom``
        defaults to 0: the heights are in the cell frame, the bottom at z = 0, so no
        seed is placed less than its radius above it).

    Returns
    -------
    LocatedSeries
    """
    frames = frame_numbers(series)
    keep = {int(k) for k in keep_views}
    it = range(len(series))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="locating tracers", unit="scan")
    out = []
    views = {}
    pix = None
    for i in it:
        scan = xy_view(series, i)
        if i in keep:
            views[i] = scan
        pix = scan.pixel_size
        df = locate_scan(scan, diameter, **{"bottom": 0.0, **kw})
        df["scan"] = i
        df["frame"] = int(frames[i])
        out.append(df)
    tr = pd.concat(out, ignore_index=True)
    walls = series.walls_px
    estimated = walls is None
    if estimated:
        walls = estimate_walls(tr["y_px"].to_numpy(), 0.5 * diameter / pix[0])
    w0, w1 = walls
    sign = 1.0 if w1 > w0 else -1.0
    # the cell frame replaces the image frame of locate_scan: x, y (mm) first
    y = sign * (tr["y_px"] - w0) * pix[0]
    x = tr["x_px"] * pix[1]
    tr = tr.drop(columns=["x_image", "y_image"])
    tr.insert(0, "x", x)
    tr.insert(1, "y", y)
    return LocatedSeries(
        tracers=tr, walls_px=(float(w0), float(w1)), walls_estimated=bool(estimated),
        cell_width=float(abs(w1 - w0) * pix[0]), frames=tuple(int(f) for f in frames),
        n_per_scan=tuple(int(v) for v in tr.groupby("scan").size().reindex(range(len(series)), fill_value=0)),
        pixel_size=(float(pix[0]), float(pix[1])), views=views)
