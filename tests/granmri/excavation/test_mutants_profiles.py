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


# ---------------------------------------------------------------------------------------------
# _local_fractions: sub-pixel boundaries from the two-colour mixture in linear light
# ---------------------------------------------------------------------------------------------

_UP_RGB = np.array([0.60, 0.15, 0.10])      # linear light: a red upstream grain
_DN_RGB = np.array([0.45, 0.45, 0.42])      # a grey-white downstream grain
_GREEN = np.array([0.02, 0.15, 0.02])       # a speck neither mixture explains


@pytest.fixture(scope="module")
def mixed_layer():
    """20 rows (0.1 mm) x 150 columns (0.1 mm): upstream colour left of column 70,
    downstream right of it; column 70 is shared, upstream over a fraction f of its area
    (0.15 ... 0.85, a different f per row) and shaded to 70 % (a pixel in the gap between
    two grains), and unclassified (-1).  So the boundary lies at x = 7.0 + 0.1 f mm.
    In the odd rows the classifier named only 5 upstream pixels (columns 65-69; the rest
    of the upstream grain is unclassified though its colour is pure): alone such a row has
    too few pure pixels for its end members (10), its band of 5 rows has enough.  In the
    even rows an unclassified green speck sits at column 62, upstream of the boundary."""
    from granmri.excavation.colours import SIDE_DOWN, SIDE_UP, Classification

    ny, nx = 20, 150
    f = 0.15 + 0.7 * (np.arange(ny) % 7) / 6
    lin = np.empty((ny, nx, 3))
    lin[:, :70] = _UP_RGB
    lin[:, 71:] = _DN_RGB
    lin[:, 70] = 0.7 * (f[:, None] * _UP_RGB + (1 - f[:, None]) * _DN_RGB)
    side = np.full((ny, nx), SIDE_DOWN)
    side[:, :70] = SIDE_UP
    side[:, 70] = -1
    side[1::2, :65] = -1
    lin[0::2, 62] = _GREEN
    side[0::2, 62] = -1
    cls = Classification(labels=side.copy(), side=side, palette=None, unknown_fraction=float((side < 0).mean()),
                         visible=np.ones((ny, nx), bool), linear=lin.astype(np.float32), band_mm=0.5)
    x = 0.05 + 0.1 * np.arange(nx)
    y = 0.05 + 0.1 * np.arange(ny)
    return cls, x, y, 7.0 + 0.1 * f


def test_mixed_pixels_give_the_boundary_to_a_hundredth_of_a_pixel(mixed_layer):
    """Each row's x_b is 7.0 + 0.1 f mm to 1e-4 mm: the shared pixel counts f (A / (A + B)
    of the least-squares weights of the two local end members, shading cancels), the
    rows with few classified pixels borrow their band's end members, the green speck
    (its mixture residual above 0.25 of its colour) takes the side of the split it lies
    on.  Hard labels would put x_b on a pixel edge (errors up to 0.085 mm)."""
    cls, x, y, truth = mixed_layer
    p = layer_profile(cls, x, y, x0=0.0, S=10.0, window=4.0)
    assert set(p["flag"]) == {"ok"}
    np.testing.assert_allclose(p["x_b"], truth, atol=1e-4)


def test_end_members_are_taken_within_12_mm_of_the_boundary():
    """The upstream end member is the mean colour of the upstream pixels 0-12 mm before
    the split: a wall's shadow (upstream grains at 40 % light) from 12 to 20 mm before it
    does not enter, so the shared pixel still counts its fraction f (a far, darker end member
    would scale A and move x_b by up to 0.005 mm, 0.05 pixel)."""
    from granmri.excavation.colours import SIDE_DOWN, SIDE_UP, Classification

    ny, nx, jb = 10, 300, 200
    f = 0.2 + 0.6 * np.arange(ny) / (ny - 1)
    lin = np.empty((ny, nx, 3))
    lin[:, :jb] = _UP_RGB
    lin[:, :jb - 120] *= 0.4
    lin[:, jb + 1:] = _DN_RGB
    lin[:, jb] = 0.7 * (f[:, None] * _UP_RGB + (1 - f[:, None]) * _DN_RGB)
    side = np.full((ny, nx), SIDE_DOWN)
    side[:, :jb] = SIDE_UP
    side[:, jb] = -1
    cls = Classification(labels=side.copy(), side=side, palette=None, unknown_fraction=0.0,
                         visible=np.ones((ny, nx), bool), linear=lin.astype(np.float32), band_mm=0.5)
    x = 0.05 + 0.1 * np.arange(nx)
    y = 0.05 + 0.1 * np.arange(ny)
    p = layer_profile(cls, x, y, x0=0.0, S=10.0, window=4.0)
    np.testing.assert_allclose(p["x_b"], 20.0 + 0.1 * f, atol=1e-4)


def test_one_column_has_no_boundary_to_read():
    """A layer one pixel wide: every row's boundary lies within ``edge`` of the view's
    ends (its pixel, 1 mm wide by the fallback pixel size), so every row is flagged and
    no x_b is guessed (and no division by a zero pixel size)."""
    lab = np.zeros((6, 1), int)
    lab[3:] = 1
    p = layer_profile(lab, np.array([4.0]), np.arange(6) * 0.1, x0=0.0, S=10.0)
    assert p["x_b"].isna().all()
    assert set(p["flag"]) <= {"beyond_left", "beyond_right"}


def test_the_view_ends_at_the_outer_pixel_edges():
    """The view spans x[0] - px / 2 ... x[-1] + px / 2 (0 ... 10 mm for 0.1 mm pixels):
    with ``edge`` 0.93 mm a boundary at 9.1 mm (0.9 mm from the right end) or at 0.9 mm
    has left the view, one at 8.9 or 1.1 mm has not."""
    x = np.arange(0.05, 10.0, 0.1)
    y = np.arange(0.05, 4.0, 0.1)
    cols = [91] * 10 + [89] * 10 + [9] * 10 + [11] * (y.size - 30)
    p = layer_profile(_labels(cols, x.size), x, y, x0=0.0, S=10.0, window=0.6, edge=0.93)
    assert set(p["flag"][:10]) == {"beyond_right"} and set(p["flag"][20:30]) == {"beyond_left"}
    assert set(p["flag"][10:20]) == {"ok"} and set(p["flag"][30:]) == {"ok"}
    np.testing.assert_allclose(p["x_b"][10:20], 8.9, atol=1e-9)
    np.testing.assert_allclose(p["x_b"][30:], 1.1, atol=1e-9)


def test_a_row_behind_a_wall_near_the_end_is_hidden_not_beyond():
    """A boundary at 0.8 mm, within ``edge`` (1 mm) of the view's left end: rows where a
    wall hides the first 0.6 mm (visible fraction of the window 0.79 < ``min_valid`` 0.9)
    are ``hidden``, rows where those pixels are visible but of no known colour are
    ``unclassified``, only the clear rows are ``beyond_left`` (``rows_hidden`` of the
    excavation analysis counts the hidden ones)."""
    from granmri.excavation.colours import Classification

    x = np.arange(0.05, 10.0, 0.1)
    y = np.arange(0.05, 3.0, 0.1)
    side = _labels([8] * y.size, x.size)
    vis = np.ones(side.shape, bool)
    side[:20, :6] = -1
    vis[:10, :6] = False
    cls = Classification(labels=side.copy(), side=side, palette=None, unknown_fraction=0.05, visible=vis)
    p = layer_profile(cls, x, y, x0=0.0, S=10.0, window=4.0, min_valid=0.9)
    assert set(p["flag"][:10]) == {"hidden"}
    assert set(p["flag"][10:20]) == {"unclassified"}
    assert set(p["flag"][20:]) == {"beyond_left"}


def test_the_widened_window_of_an_oblique_boundary():
    """A boundary at 45 degrees (x_b = 3 + y, slope 1, measured over 1 mm of rows: 11
    rows): the second pass integrates window / 2 + ceil(0.8 slope / px) px = 2.8 mm
    either side.  An upstream grain (3 pixels) 3.4 mm downstream of the boundary lies
    outside and does not move it (a window widened by 1.8 slope would count it: +0.3 mm);
    a one-pixel grain 2.6 mm downstream in rows 6-9 lies inside and counts (+0.1 mm)
    there: from the 6th row on the slope is measured over full 11-row windows (over 20
    rows it would still be half the slope, the window 2.4 mm)."""
    x = np.arange(0.05, 15.0, 0.1)
    y = np.arange(0.05, 6.0, 0.1)
    b = 30 + np.arange(y.size)                       # the boundary on pixel edges, 3 + y mm
    lab = _labels(b, x.size)
    for i in range(20, 40, 3):                       # stray grains in interior rows, 3.4-3.6 mm away
        lab[i, b[i] + 34:b[i] + 37] = 0
    for i in range(6, 10):
        lab[i, b[i] + 26] = 0
    p = layer_profile(lab, x, y, x0=0.0, S=10.0, window=4.0)
    expect = b * 0.1 + np.where((np.arange(y.size) >= 6) & (np.arange(y.size) < 10), 0.1, 0.0)
    inner = slice(6, y.size - 8)
    np.testing.assert_allclose(p["x_b"][inner], expect[inner], atol=1e-9)


def test_the_second_pass_is_centred_on_the_pixel_of_the_first_estimate():
    """Soft fractions (``Classification.up``): the boundary 0.4 of the way into pixel 51
    (x_b = 5.14 mm); the second window (+-2 mm, no slope) is centred on pixel 51, where the
    first estimate lies, so a downstream-coloured pixel at column 30 (2.1 mm before the
    boundary) is outside it; a window centred a pixel lower would count it (-0.1 mm)."""
    from granmri.excavation.colours import Classification

    ny, nx = 5, 100
    up = np.zeros((ny, nx))
    up[:, :51] = 1.0
    up[:, 51] = 0.4
    up[:, 30] = 0.0
    side = np.where(up > 0.5, 0, 1)
    cls = Classification(labels=side.copy(), side=side, palette=None, unknown_fraction=0.0,
                         visible=np.ones((ny, nx), bool), up=up)
    x = 0.05 + 0.1 * np.arange(nx)
    p = layer_profile(cls, x, 0.05 + 0.1 * np.arange(ny), x0=0.0, S=10.0, window=4.0)
    np.testing.assert_allclose(p["x_b"], 5.14, atol=1e-9)
