"""A whole series in the cell frame (granmri.tracers.series)."""

import numpy as np
import pytest
from scipy.special import erf

from data_synthetic.mri import render_series
from granmri.fields import make_field
from granmri.tracers import LocatedSeries, XYScan, estimate_walls, frame_numbers, locate_series, xy_view
from model import load_scene


SERIES_SEED = 4  # the render seed of the series fixture; the benchmark varies it over 0..9


@pytest.fixture(scope="module")
def series():
    return small_series(SERIES_SEED)


def small_series(seed):
    """Two scans of one 0.8 mm slice (8 mm field of view along x, x along the image rows) of
    a toy erf field in open_y066, render seed ``seed``."""
    y = np.linspace(0, 40, 81)
    z = np.linspace(0, 34, 35)
    Y, Z = np.meshgrid(y, z)
    f = make_field(y, z, 0.5 * (1 + erf((Y - (20 + 0.3 * Z)) / 1.5)), source="toy")
    return render_series(f, load_scene("open_y066"), seed=seed, n_scans=2, z_range=(10.0, 10.8), fov_x=8.0,
                         x_axis="rows").series


def series_checks(series):
    """locate_series on ``series``: dict of width (cell width - 40 mm) and least (fewest
    tracers in a scan).  Also used by benchmarks/bench_test_tolerances.py."""
    res = locate_series(series)
    return dict(width=res.cell_width - 40.0, least=min(res.n_per_scan))


def test_locate_series_cell_frame_columns_and_views(series):
    res = locate_series(series, keep_views=(1,))
    assert isinstance(res, LocatedSeries)
    tr = res.tracers
    # cell-frame mm first, no image-frame columns left (a column name means one thing)
    assert list(tr.columns[:5]) == ["x", "y", "z", "x_px", "y_px"]
    assert "x_image" not in tr.columns and "y_image" not in tr.columns
    w0, w1 = res.walls_px
    assert w1 > w0 and not res.walls_estimated
    np.testing.assert_allclose(tr["y"], (tr["y_px"] - w0) * res.pixel_size[0])
    np.testing.assert_allclose(tr["x"], tr["x_px"] * res.pixel_size[1])
    # rows "small series (2 scans, one slice): ..." of docs/test-tolerances.md (render seeds 0-9)
    assert res.cell_width == pytest.approx(40.0, abs=1e-9)  # walls given: exact (was 0.2)
    assert res.frames == (0, 1) and sum(res.n_per_scan) == len(tr) and min(res.n_per_scan) > 43.4  # 4-sigma bound 43.32 (was 20, then 43)
    assert set(res.views) == {1}
    v = res.views[1]
    assert isinstance(v, XYScan) and v.index == 1
    ref = xy_view(series, 1)
    np.testing.assert_array_equal(v.data, ref.data)
    assert v.pixel_size == ref.pixel_size and v.data.shape[1:] == (series.load(1).shape[2], series.load(1).shape[1])
    np.testing.assert_array_equal(frame_numbers(series), [0, 1])


def test_estimate_walls_needs_tracers():
    lo, hi = estimate_walls(np.linspace(10.0, 200.0, 400), 2.0)
    assert lo < 10.0 and hi > 200.0
    with pytest.raises(ValueError, match="20 tracers"):
        estimate_walls(np.arange(5.0), 2.0)


def test_frame_numbers_walls_and_reversed_walls(tmp_path):
    """Survivors of the mutation run (docs/mutation-testing.md): frame numbers from the
    trailing integers of increasing file names keep a missing scan's gap, non-increasing
    names fall back to 0..n-1, in-memory scans use meta["scan"]; estimate_walls is the
    2/n and 1 - 2/n quantiles widened by the radius; walls given high-to-low flip y."""
    from granmri.io import Scan, ScanSeries

    names = lambda *ns: tuple(tmp_path / f"scan_{k:03d}.npz" for k in ns)  # noqa: E731  never read
    z = np.array([0.0])
    np.testing.assert_array_equal(frame_numbers(ScanSeries(scans=names(2, 3, 5), step=2.5, slice_z=z)), [0, 1, 3])
    np.testing.assert_array_equal(frame_numbers(ScanSeries(scans=names(5, 3), step=2.5, slice_z=z)), [0, 1])
    np.testing.assert_array_equal(frame_numbers(ScanSeries(scans=names(4, 4), step=2.5, slice_z=z)), [0, 1])
    mem = [Scan(data=np.zeros((1, 4, 4), np.float32), pixel_size=(0.2, 0.2), slice_z=z, slice_thickness=0.8,
                meta={"scan": k}) for k in (4, 6, 7)]
    np.testing.assert_array_equal(frame_numbers(ScanSeries(scans=tuple(mem), step=2.5)), [0, 2, 3])
    y = np.linspace(10.0, 200.0, 400)
    lo, hi = estimate_walls(y, 2.0)
    assert lo == pytest.approx(np.quantile(y, 2 / 400) - 2.0, abs=1e-12)
    assert hi == pytest.approx(np.quantile(y, 1 - 2 / 400) + 2.0, abs=1e-12)


def test_walls_high_to_low_flip_y_and_estimated_walls_use_the_row_pixel(series):
    """walls_px = (w1, w0) reversed gives y = (w0' - y_px) * pixel_size: the same tracers at
    W - y; walls estimated from the cloud are widened by the seed radius in row pixels."""
    import dataclasses

    res = locate_series(series)
    w0, w1 = res.walls_px
    flipped = locate_series(dataclasses.replace(series, walls_px=(w1, w0)))
    np.testing.assert_allclose(flipped.tracers["y"], res.cell_width - res.tracers["y"], atol=1e-9)
    est = locate_series(dataclasses.replace(series, walls_px=None))
    assert est.walls_estimated
    ref = estimate_walls(res.tracers["y_px"].to_numpy(), 0.5 * 0.75 / res.pixel_size[0])
    np.testing.assert_allclose(est.walls_px, ref, atol=1e-9)
