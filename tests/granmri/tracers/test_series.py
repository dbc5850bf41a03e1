"""A whole series in the cell frame (granmri.tracers.series)."""

import numpy as np
import pytest
from scipy.special import erf

from data_synthetic.mri import render_series
from granmri.fields import make_field
from granmri.tracers import LocatedSeries, XYScan, estimate_walls, frame_numbers, locate_series, xy_view
from model import load_scene


@pytest.fixture(scope="module")
def series():
    y = np.linspace(0, 40, 81)
    z = np.linspace(0, 34, 35)
    Y, Z = np.meshgrid(y, z)
    f = make_field(y, z, 0.5 * (1 + erf((Y - (20 + 0.3 * Z)) / 1.5)), source="toy")
    return render_series(f, load_scene("open_y066"), seed=4, n_scans=2, z_range=(10.0, 10.8), fov_x=8.0,
                         x_axis="rows")[0]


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
    assert res.cell_width == pytest.approx(40.0, abs=0.2)
    assert res.frames == (0, 1) and sum(res.n_per_scan) == len(tr) and min(res.n_per_scan) > 20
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
