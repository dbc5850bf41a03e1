"""Non-square pixels: scans whose row and column pixel sizes differ (real scans do; the
renderer of data_synthetic draws square pixels only).  The images are rendered on a fine
square grid and binned by different integer factors along rows and columns, so the
anisotropic pixel is an area average made in the test, not by the code under test."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from data_synthetic.mri import add_rician_noise, draw_tracers
from granmri.io import Scan, ScanSeries
from granmri.tracers import locate_series

FINE = 0.052  # mm, fine square render pixel
BIN = (3, 5)  # rows, cols binned: pixel (0.156, 0.26) mm
PIXEL = (FINE * BIN[0], FINE * BIN[1])
SHAPE = (60, 48)  # binned image: 9.36 mm across (y), 12.48 mm along (x)


def _binned_scan(xy, rng, snr=15.0):
    """One-slice scan of 0.75 mm seeds centred in the slice at cell-frame (x, y) mm:
    x along the columns (col = x / pixel_col), y along the rows (row = y / pixel_row)."""
    ny, nx = SHAPE[0] * BIN[0], SHAPE[1] * BIN[1]
    # binned pixel j covers fine pixels BIN*j .. BIN*j + BIN - 1: its centre is fine pixel
    # BIN*j + (BIN - 1)/2, so the fine coordinate of a point at binned coordinate u is
    # BIN*u + (BIN - 1)/2
    rows = BIN[0] * (xy[:, 1] / PIXEL[0]) + (BIN[0] - 1) / 2
    cols = BIN[1] * (xy[:, 0] / PIXEL[1]) + (BIN[1] - 1) / 2
    fine = draw_tracers((ny, nx), rows, cols, 0.375 / FINE, 1.0, psf_sigma_px=0.1 / FINE)
    img = fine.reshape(SHAPE[0], BIN[0], SHAPE[1], BIN[1]).mean(axis=(1, 3))
    img = add_rician_noise(img, 1.0 / snr, rng)
    return Scan(data=img[None].astype(np.float32), pixel_size=PIXEL, slice_z=np.array([0.0]),
                slice_thickness=0.8, meta={"source": "binned test scan"})


def _positions(rng, n=30, margin=0.8):
    lo = np.array([margin, margin])
    hi = np.array([SHAPE[1] * PIXEL[1], SHAPE[0] * PIXEL[0]]) - margin
    pts = []
    for _ in range(100 * n):
        if len(pts) == n:
            break
        p = rng.uniform(lo, hi)
        if all(np.hypot(*(p - q)) > 1.1 for q in pts):
            pts.append(p)
    return np.array(pts)


def anisotropic_errors(seed, x_axis="cols"):
    """locate_series on a two-scan series of binned non-square-pixel scans: RMS errors of
    x and y (mm) and the slopes of measured against true x and y, over the tracers of the
    first scan.  Also used by benchmarks/bench_test_tolerances.py."""
    rng = np.random.default_rng(seed)
    xy = _positions(rng)
    scans = []
    for _ in range(2):
        s = _binned_scan(xy, rng)
        if x_axis == "rows":
            s = Scan(data=np.ascontiguousarray(np.swapaxes(s.data, 1, 2)), pixel_size=s.pixel_size[::-1],
                     slice_z=s.slice_z, slice_thickness=s.slice_thickness, meta=s.meta)
        scans.append(s)
    series = ScanSeries(scans=tuple(scans), step=2.5, x_axis=x_axis, walls_px=(0.0, SHAPE[0] - 1.0),
                        slice_z=np.array([0.0]))
    res = locate_series(series)
    assert res.pixel_size == pytest.approx(PIXEL, rel=1e-12)
    assert res.cell_width == pytest.approx((SHAPE[0] - 1) * PIXEL[0], rel=1e-12)
    tr = res.tracers[res.tracers["scan"] == 0]
    d, i = cKDTree(xy).query(tr[["x", "y"]].to_numpy())
    ok = d < 0.3
    assert ok.sum() >= 0.9 * len(xy)
    x, y, xt, yt = tr["x"].to_numpy()[ok], tr["y"].to_numpy()[ok], xy[i[ok], 0], xy[i[ok], 1]
    return dict(x_rms=float(np.sqrt(np.mean((x - xt) ** 2))), y_rms=float(np.sqrt(np.mean((y - yt) ** 2))),
                x_slope=float(np.polyfit(xt, x, 1)[0]), y_slope=float(np.polyfit(yt, y, 1)[0]))


ANISO_SEED = 2  # the render seed of the test below; the benchmark varies it over 0..9


@pytest.mark.parametrize("x_axis", ["cols", "rows"])
def test_locate_series_non_square_pixels_x_and_y_in_mm(x_axis):
    """x (mm) comes from the column pixel size, y from the row pixel size; each is
    checked against the truth, and the scale of x and y (slope of measured against true
    position): over 10 seeds the RMS errors are 0.0113 +- 0.0012 mm (x) and 0.0089 +-
    0.0009 mm (y), the slopes 1 +- 0.0008 (docs/test-tolerances.md rows "non-square
    pixels ..."); bars at mean + 4 sigma.  A 2 % error in the x pixel size moves x by
    0.2 mm at x = 10 mm (slope 1.02), x computed with the row pixel size by 40 %.  With
    the shear along the image rows the scan is stored transposed and the pixel sizes swap
    with it.  Re-measured 2026-12-20 (tolC): x RMS 0.0104 +- 0.0013, y RMS 0.0098 +- 0.0012
    mm (the y RMS grew since the first row, 0.0089 +- 0.0009, with the changes to locate);
    the bars follow the 4-sigma bounds 0.01557 and 0.01458 (were 0.016 and 0.013)."""
    e = anisotropic_errors(ANISO_SEED, x_axis)
    assert e["x_rms"] < 0.0155 and e["y_rms"] < 0.0145, e
    assert e["x_slope"] == pytest.approx(1.0, abs=3.2e-3)
    assert e["y_slope"] == pytest.approx(1.0, abs=3.2e-3)
