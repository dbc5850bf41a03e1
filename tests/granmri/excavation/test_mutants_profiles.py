"""Tests killing survivors of the mutation run of granmri/excavation/profiles.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes."""

import numpy as np
import pandas as pd
import pytest

from granmri.excavation.profiles import bin_profile, layer_profile, layer_zones


def test_bin_profile_mean_sem_and_short_bins():
    """Bins of 1 mm over rows 0.1 mm apart: the mean of each bin's rows, the standard
    error sqrt(var / (n dy / corr)) with the unbiased variance, computed here directly;
    a bin with fewer than ``min_rows`` rows is NaN."""
    rng = np.random.default_rng(3)
    y = np.arange(0.05, 4.0, 0.1)
    D = 0.2 * y + rng.normal(0, 0.05, y.size)
    D[(y > 3) & (y < 3.75)] = np.nan          # bin 3..4 keeps 3 rows (3.75, 3.85, 3.95)
    D[(y > 2) & (y < 2.85)] = np.nan          # bin 2..3 keeps 2 rows: too few
    b = bin_profile(pd.DataFrame({"y": y, "D": D}), np.arange(0.0, 5.0), corr=0.5)
    np.testing.assert_array_equal(b["n"], [10, 10, 2, 3])
    for k in (0, 1, 3):
        v = D[(y > k) & (y < k + 1) & np.isfinite(D)]
        assert b["D"][k] == pytest.approx(v.mean(), abs=1e-12)
        sem = np.sqrt(v.var(ddof=1) / max(v.size * 0.1 / 0.5, 1.0))
        assert b["D_sem"][k] == pytest.approx(sem, rel=1e-9)
    assert np.isnan(b["D"][2]) and np.isnan(b["D_sem"][2])


def _two_step(y, W, c1, c2):
    """A hump: 0 at the walls, 1 in the middle (a closed cell below the band's apex)."""
    from scipy.special import erf

    return 0.5 * (1 + erf((y - c1) / 0.8)) * 0.5 * (1 - erf((y - c2) / 0.8))


def test_layer_zones_splits_a_hump_at_half_the_width():
    """Two steps are found (the middle third above both ends) and fitted on either side of
    W / 2 (W = 30 mm given; the profile only covers 2..26 mm, whose middle is 14)."""
    y = np.arange(2.25, 26.0, 0.5)
    D = _two_step(y, 30.0, 9.0, 20.0)
    t = layer_zones(pd.DataFrame({"y": y, "D": D}), width=30.0)
    assert list(t["part"]) == ["left", "right"]
    assert t["center"][0] == pytest.approx(9.0, abs=0.02) and t["center"][1] == pytest.approx(20.0, abs=0.02)
    # the split is at 15, not at the profile's middle (14): a step at 14.6 belongs left
    D2 = _two_step(y, 30.0, 14.6, 24.0)
    t2 = layer_zones(pd.DataFrame({"y": y, "D": D2}), width=30.0)
    assert t2["center"][0] == pytest.approx(14.6, abs=0.05)
    t3 = layer_zones(pd.DataFrame({"y": y, "D": D2}))
    assert not (abs(t3["center"][0] - 14.6) < 0.05)
    assert list(layer_zones(pd.DataFrame({"y": y, "D": 0.5 * (1 + np.tanh(y - 12))}))["part"]) == ["all"]


def test_layer_zones_needs_8_points_to_look_for_two_steps():
    """With 8 finite points the two-step test runs (a hump found); with 7 it does not."""
    y = np.arange(1.0, 16.5, 2.0)                    # 8 points over 1..15
    D = np.array([0, 0, 0.9, 1, 1, 0.9, 0, 0], float)
    assert list(layer_zones(pd.DataFrame({"y": y, "D": D}))["part"]) == ["left", "right"]
    D7 = D.copy()
    D7[0] = np.nan
    assert list(layer_zones(pd.DataFrame({"y": y, "D": D7}))["part"]) == ["all"]


def test_layer_profile_shape_mismatch_named():
    lab = np.zeros((4, 6), int)
    with pytest.raises(ValueError, match=r"labels are \(4, 6\) but x has 5 and y 4 values"):
        layer_profile(lab, np.arange(5.0), np.arange(4.0), S=10.0)
    with pytest.raises(ValueError, match=r"labels are \(4, 6\) but x has 7 and y 4 values"):
        layer_profile(lab, np.arange(7.0), np.arange(4.0), S=10.0)
    with pytest.raises(ValueError, match=r"labels are \(4, 6\) but x has 6 and y 3 values"):
        layer_profile(lab, np.arange(6.0), np.arange(3.0), S=10.0)


def _labels(cols, nx):
    """Rows with the downstream colour (1) from column cols[i] on, upstream (0) before."""
    lab = np.zeros((len(cols), nx), int)
    for i, c in enumerate(cols):
        lab[i, c:] = 1
    return lab


def test_boundary_within_edge_of_the_view_is_flagged():
    """0.1 mm pixels over 0..10 mm, ``edge`` 1 mm: a boundary 0.5 mm from either end of
    the view has left it (flagged, x_b NaN); one 1.5 mm from the end is read."""
    x = np.arange(0.05, 10.0, 0.1)
    y = np.arange(0.05, 3.0, 0.1)
    n = y.size
    cols = [5] * 10 + [95] * 10 + [85] * (n - 20)       # boundaries at 0.5, 9.5 and 8.5 mm
    p = layer_profile(_labels(cols, x.size), x, y, x0=0.0, S=10.0, window=0.6)
    assert set(p["flag"][:10]) == {"beyond_left"} and set(p["flag"][10:20]) == {"beyond_right"}
    assert p["x_b"][:20].isna().all()
    assert set(p["flag"][20:]) == {"ok"}
    np.testing.assert_allclose(p["x_b"][20:], 8.5, atol=1e-9)


def test_x_b_err_is_the_scatter_in_err_window():
    """x_b_err is 1.4826 x the running median absolute deviation of x_b about its running
    median over rows within ``err_window`` (2 round(err_window / dy) + 1 rows), here
    computed directly from the profile's own x_b for two windows."""
    rng = np.random.default_rng(5)
    x = np.arange(0.05, 10.0, 0.1)
    y = np.arange(0.05, 6.0, 0.1)
    cols = 50 + rng.integers(-3, 4, y.size)
    for err_window in (1.0, 0.3):
        p = layer_profile(_labels(cols, x.size), x, y, x0=0.0, S=10.0, window=1.0, err_window=err_window)
        h = int(round(err_window / 0.1))
        s = p["x_b"]
        med = s.rolling(2 * h + 1, center=True, min_periods=3).median()
        mad = (s - med).abs().rolling(2 * h + 1, center=True, min_periods=3).median()
        expect = np.maximum(1.4826 * mad.to_numpy(), 1e-3)
        good = np.isfinite(expect)
        assert good.sum() > 40
        np.testing.assert_allclose(p["x_b_err"].to_numpy()[good], expect[good], rtol=1e-9)


def test_two_steps_judged_on_the_middle_third():
    """A narrow hump (1 over 13..17 mm of 2..30): the middle third of the span (11.4..20.6
    mm, mean 0.44) lies 0.44 above both ends, so two steps, though the whole profile's
    mean is 0.14."""
    y = np.arange(2.25, 30.0, 0.5)
    D = ((y > 13) & (y < 17)).astype(float)
    assert list(layer_zones(pd.DataFrame({"y": y, "D": D}))["part"]) == ["left", "right"]
