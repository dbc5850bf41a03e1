"""fit_erf's ``resolved`` flag: a width below half the gap between the samples around the
centre is an upper bound, not a measurement; zone_table and the callers that average
widths carry / skip it.  The profiles are analytic (a box-averaged step, a point-sampled
erf and logistic), not made by the fitting code's own model where it matters."""

import numpy as np
import pytest
from scipy.special import erf

from granmri.profiles import fit_erf, zone_table
from granmri.fields import make_field


def _box_averaged_erf(edges, c, w):
    """Mean over each cell [a, b] of the erf step (c, w): the exact antiderivative
    F(x) = ((x - c) erf((x - c)/w) + w exp(-((x - c)/w)^2)/sqrt(pi) + x) / 2."""
    def F(x):
        u = (x - c) / w
        return 0.5 * (x + (x - c) * erf(u) + w * np.exp(-u * u) / np.sqrt(np.pi))
    a, b = edges[:-1], edges[1:]
    return (F(b) - F(a)) / (b - a)


def test_a_sharp_step_in_1mm_cells_is_not_resolved():
    """An exact step (w = 0.01 mm) averaged over 1 mm cells: a point erf fits it with a
    width of 1/sqrt(6) = 0.41 mm at most (a box adds dy^2/12 to the variance), below half
    a cell: reported as the bound 0.5 mm, unresolved, with the centre still in its cell."""
    edges = np.arange(0.0, 21.0)
    D = _box_averaged_erf(edges, 10.3, 0.01)
    f = fit_erf(0.5 * (edges[1:] + edges[:-1]), D)
    assert f.ok and not f.resolved
    assert f.width == 0.5 and np.isnan(f.width_err)
    assert 10.0 <= f.center <= 11.0 and f.center_err >= 1 / np.sqrt(12) - 1e-12


def test_empty_centre_cell_widens_the_gap_and_unresolves_the_width():
    """The hand-back's case: the cell at the zone centre is empty, the step between its
    neighbours (2 mm apart) is sharper than the gap: width <= 1 mm is all the data say,
    and the centre is known to within that gap (error >= 2 / sqrt(12) = 0.577 mm)."""
    x = np.arange(0.5, 20.5)
    D = _box_averaged_erf(np.arange(0.0, 21.0), 10.2, 0.3)
    D[10] = np.nan                      # the cell 10..11 mm, where the step is
    sem = np.full(x.size, 0.003)
    f = fit_erf(x, D, sem)
    assert f.ok and not f.resolved
    assert f.width == pytest.approx(1.0) and np.isnan(f.width_err)
    assert 9.5 <= f.center <= 11.5
    assert f.center_err >= 2 / np.sqrt(12) - 1e-12


@pytest.mark.parametrize("w, resolved", [(0.56, True), (0.44, False)])
def test_threshold_is_half_the_sample_spacing(w, resolved):
    """Point samples of an erf 1 mm apart, no noise: the fit recovers w exactly; w = 0.56
    is a measurement, w = 0.44 (below half the spacing) is reported as the bound 0.5."""
    x = np.arange(0.0, 20.0)
    D = 0.5 * (1 + erf((x - 9.7) / w))
    f = fit_erf(x, D)
    assert f.ok and f.resolved is resolved
    if resolved:
        assert f.width == pytest.approx(w, rel=1e-4) and f.width_err < 1e-3
        assert f.center == pytest.approx(9.7, abs=1e-4)
    else:
        assert f.width == 0.5 and np.isnan(f.width_err)
        assert f.center == pytest.approx(9.7, abs=0.01) and f.center_err >= 1 / np.sqrt(12) - 1e-12


def test_zone_table_carries_the_flag_and_mean_zone_width_skips_unresolved():
    """Rows whose centre cell is empty are flagged unresolved; the calibration's mean
    width averages only the resolved rows (sqrt(1 + 1/6) mm for a 1 mm erf in 1 mm cells;
    not dragged down by the 0.002 mm the unresolved rows used to report)."""
    from model.montecarlo.calibrate import mean_zone_width

    y = np.arange(0.5, 20.5)
    z = np.arange(0.5, 8.5)
    D = np.array([_box_averaged_erf(np.arange(0.0, 21.0), 10.2, 1.0) for _ in z])
    D[[2, 5], 10] = np.nan
    D[[2, 5]] = np.array([_box_averaged_erf(np.arange(0.0, 21.0), 10.2, 0.2)] * 2)
    D[[2, 5], 10] = np.nan
    count = np.where(np.isfinite(D), 10, 0)
    ds = make_field(y, z, np.nan_to_num(D), count=count)
    t = zone_table(ds, min_count=1)
    assert list(t["resolved"]) == [True, True, False, True, True, False, True, True]
    assert np.allclose(t.loc[t["resolved"], "width"], np.sqrt(1.0 + 2 / 12), rtol=0.02)
    zw = mean_zone_width(ds, (0.0, 10.0))
    tf = zone_table(ds, fix_levels=True)     # what mean_zone_width fits
    assert list(tf["resolved"]) == list(t["resolved"])
    expect = tf.loc[tf["resolved"] & tf["ok"], "width"].mean()
    assert zw.width == pytest.approx(expect, rel=1e-12)
