"""A synthetic MRI series written as the ParaVision study a scanner would have written.

:func:`write_reference_study` takes a series folder of :mod:`data_synthetic.mri`
(for example the committed ``reference/mri_open_y066``) and writes it with
:func:`granmri.io.write_study` as a study: a TriPilot localizer (three orientations,
the tracers of the series' first step rendered in its vertical and horizontal planes),
the series' scans at scanner coordinates (an in-plane field-of-view offset and a
slice offset that are not round numbers; int16 with a per-frame slope; realistic
protocol names and acquisition times) and, between two steps, one scan of another
geometry (fewer slices, coarser pixels) that an analysis must skip.

Scanner frame: the shear direction x (image columns) along the bore (scanner z), the
across-cell direction y (image rows) along scanner x and the cell's up along scanner
y, the slice normal; a slice at cell height z lies at ``bottom_mm + z`` along it.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from data_synthetic.mri import add_rician_noise, draw_tracers, slab_profile
from granmri.io import ParaVisionHeader, Scan, StudyScan, read_experiment, read_series, write_study

__all__ = ["STACK_ORIENTATION", "TRIPILOT_ORIENTATIONS", "ReferenceStudy", "write_reference_study"]

# rows: image column axis, row axis, slice normal (scanner coordinates)
STACK_ORIENTATION = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# the three frames of a ParaVision TriPilot (as in tests/data/brukerMRI/100, PV 5.1): axial, sagittal, coronal
TRIPILOT_ORIENTATIONS = np.array([
    [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
    [[0, 1, 0], [0, 0, -1], [-1, 0, 0]],
    [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
], dtype=float)


@dataclass(frozen=True)
class ReferenceStudy:
    """What :func:`write_reference_study` wrote.

    Attributes
    ----------
    path : Path
        The study folder.
    bottom_mm : float
        Scanner coordinate of the cell bottom along the slice normal, mm (what
        ``analyze_mri.py --bottom`` needs).
    corner_mm : (float, float)
        In-plane scanner coordinates of the first pixel's corner of the tracer scans.
    scans : tuple of int
        Scan numbers of the series' scans, in order.
    localizer : int
        Scan number of the localizer.
    other : int
        Scan number of the scan of another geometry.
    """

    path: Path
    bottom_mm: float
    corner_mm: tuple
    scans: tuple
    localizer: int
    other: int


def _localizer(truth0, series_scan, corner, bottom, *, meta, rng, n=128, fov=50.0, thickness=2.0):
    """The three TriPilot frames: the tracers of ``truth0`` (cell frame, pixel positions
    of the stack) rendered in planes through the cell's centre."""
    px_s = series_scan.pixel_size[0]
    o = STACK_ORIENTATION
    # scanner coordinates of each tracer (pixel centres at integer positions)
    a = corner[0] + (truth0["x_px"].to_numpy() + 0.5) * px_s
    b = corner[1] + (truth0["y_px"].to_numpy() + 0.5) * px_s
    c = bottom + truth0["z"].to_numpy()
    P = a[:, None] * o[0] + b[:, None] * o[1] + c[:, None] * o[2]
    diam = truth0["diameter"].to_numpy()
    rows, cols = series_scan.data.shape[1:]
    centre = ((corner[0] + 0.5 * cols * px_s) * o[0] + (corner[1] + 0.5 * rows * px_s) * o[1]
              + (bottom + 8.0) * o[2])
    pxl = fov / n
    acq = meta.get("acquisition", {})
    signal, psf = float(acq.get("signal", 1000.0)), float(acq.get("psf_sigma", 0.1))
    sigma = float(meta.get("noise_sigma", 60.0))
    frames, pos = [], []
    for ol in TRIPILOT_ORIENTATIONS:
        corner_l = centre - 0.5 * fov * ol[0] - 0.5 * fov * ol[1]
        d = P - corner_l
        u, v, w = d @ ol[0], d @ ol[1], d @ ol[2]
        fill, rad = slab_profile(w, diam, thickness)
        keep = fill > 0
        img = draw_tracers((n, n), v[keep] / pxl - 0.5, u[keep] / pxl - 0.5, rad[keep] / pxl, signal * fill[keep],
                           psf_sigma_px=psf / pxl)
        frames.append(add_rician_noise(img, sigma, rng))
        pos.append(corner_l)
    return np.stack(frames), (pxl, pxl), np.stack(pos), thickness


def write_reference_study(dataset, out, *, bottom_mm=-8.8137, corner_mm=(-12.4837, -20.9561), seed=0,
                          start=dt.datetime(2011, 3, 14, 9, 12, 5), other_after=10, progress=False) -> ReferenceStudy:
    """Write the series folder ``dataset`` (with ``truth.csv.gz``) as a ParaVision study.

    Parameters
    ----------
    dataset : str or Path
        A synthetic MRI series folder (experiment.toml, scans, truth.csv[.gz]).
    out : str or Path
        The study folder to write.
    bottom_mm : float
        Scanner coordinate of the cell bottom along the slice normal, mm.
    corner_mm : (float, float)
        In-plane scanner coordinates of the tracer scans' first pixel corner, mm.
    seed : int
        Seed of the localizer's noise.
    start : datetime.datetime
        Acquisition time of the localizer; each tracer scan takes its
        VisuAcqScanTime plus a pause for the slider's move.
    other_after : int
        The scan of another geometry is acquired after this many tracer scans.
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    ReferenceStudy
    """
    ds = Path(dataset)
    exp = read_experiment(ds)
    series = read_series(ds)
    truth_path = ds / "truth.csv.gz" if (ds / "truth.csv.gz").is_file() else ds / "truth.csv"
    truth = pd.read_csv(truth_path)
    rng = np.random.default_rng(seed)
    first = series.load(0)
    loc, loc_px, loc_pos, loc_t = _localizer(truth[truth["scan"] == 0], first, corner_mm, bottom_mm,
                                             meta=exp.meta, rng=rng)
    t = start
    scans = [StudyScan(data=loc, pixel_size=loc_px, orientation=TRIPILOT_ORIENTATIONS, position=loc_pos,
                       thickness=loc_t, header=ParaVisionHeader(protocol="1_Tripilot", method="FLASH", acq_time=t,
                                                                scan_time_s=32.0, echo_time_ms=3.0,
                                                                repetition_time_ms=100.0))]
    t += dt.timedelta(seconds=32 + 95)
    numbers, other = [], None
    scan_time, pause = 192.0, 41.0  # 3 min 12 s per tracer scan; the slider is moved in between
    for i in range(len(series)):
        s = series.load(i)
        z_scanner = np.round(bottom_mm + np.asarray(series.slice_z, dtype=float), 6)
        stack = Scan(s.data, s.pixel_size, z_scanner, s.slice_thickness)
        h = ParaVisionHeader(protocol="FLASH_tracers_20sl", method="FLASH", acq_time=t, scan_time_s=scan_time,
                             echo_time_ms=2.8, repetition_time_ms=480.0)
        scans.append(StudyScan.from_scan(stack, orientation=STACK_ORIENTATION, corner=corner_mm, header=h))
        numbers.append(len(scans))
        t += dt.timedelta(seconds=scan_time + pause)
        if i + 1 == other_after:
            # a quick overview at the same step: 11 slices, 2 x 2 binned pixels (another geometry)
            d = s.data[:11, : s.data.shape[1] // 2 * 2, : s.data.shape[2] // 2 * 2]
            d = d.reshape(d.shape[0], d.shape[1] // 2, 2, d.shape[2] // 2, 2).mean(axis=(2, 4))
            ov = Scan(d, (2 * s.pixel_size[0], 2 * s.pixel_size[1]), z_scanner[:11], s.slice_thickness)
            h = ParaVisionHeader(protocol="FLASH_overview_11sl", method="FLASH", acq_time=t, scan_time_s=48.0,
                                 echo_time_ms=2.8, repetition_time_ms=240.0)
            scans.append(StudyScan.from_scan(ov, orientation=STACK_ORIENTATION, corner=corner_mm, header=h))
            other = len(scans)
            t += dt.timedelta(seconds=48.0 + 20)
    path = write_study(Path(out), scans, subject_id="open_y066_poppy", study_id=f"granmri_{ds.name}",
                       progress=progress)
    return ReferenceStudy(path=path, bottom_mm=float(bottom_mm), corner_mm=tuple(corner_mm), scans=tuple(numbers),
                          localizer=1, other=int(other) if other else -1)
