"""granmri.excavation.profiles on labels built in the test (no renderer): boundary
reading at sub-pixel accuracy, flags, zone fits, the x0 and shear estimates."""

import numpy as np
import pytest
from scipy.special import erf

from granmri.excavation import (Classification, ExcavationError, Palette, bin_profile, estimate_shear, estimate_x0,
                                layer_profile, layer_zones)


def _grid(nx=600, ny=100, pixel_size=0.1, x_lo=0.0):
    x = x_lo + (np.arange(nx) + 0.5) * pixel_size
    y = (np.arange(ny) + 0.5) * pixel_size
    return x, y


def _soft_step(x, y, xb_of_y):
    """Exact area fraction of upstream colour in each pixel for a boundary x_b(y)."""
    pixel_size = x[1] - x[0]
    left = x[None, :] - pixel_size / 2
    return np.clip((xb_of_y(y)[:, None] - left) / pixel_size, 0.0, 1.0)


def _classification(up):
    side = np.where(up >= 0.5, 0, 1).astype(np.int8)
    vis = np.ones(up.shape, bool)
    pal = Palette(centers=np.array([[0.0, 0.0], [0.33, 0.33]]), side=(0, 1), names=("a", "b"))
    return Classification(labels=side.astype(np.int16), side=side, palette=pal, unknown_fraction=0.0,
                          visible=vis, up=up.astype(np.float32))


def test_layer_profile_sub_pixel_on_exact_area_fractions():
    x, y = _grid()
    xb = lambda yy: 23.0 + 0.037 * yy + 0.013  # noqa: E731  (not on the pixel grid)
    c = _classification(_soft_step(x, y, xb))
    p = layer_profile(c, x, y, x0=20.0, S=10.0)
    assert (p["flag"] == "ok").all()
    np.testing.assert_allclose(p["x_b"], xb(y), atol=1e-6)
    np.testing.assert_allclose(p["D"], (xb(y) - 20.0) / 10.0, atol=1e-7)


def smeared_boundary_bias(seed):
    """Grains of 0.4 mm decide their colour against x_b = 41.3 mm + N(0, 0.6 grain), rng
    seed ``seed``: ``bias`` the mean of the row estimates - 41.3 (mm), ``err`` its standard
    error (the rows' sd / sqrt(100 independent grain rows), mm) and ``pull`` = bias / err.
    Also used by benchmarks/bench_test_tolerances.py."""
    rng = np.random.default_rng(seed)
    x, y = _grid(nx=800, ny=400, pixel_size=0.1)
    a = 0.4
    gx = np.arange(0, 80, a) + a / 2
    gy = np.arange(0, 40, a) + a / 2
    GX, GY = np.meshgrid(gx, gy)
    up_grain = (GX + rng.normal(0, 0.6 * a, GX.shape)) < 41.3
    ix = np.clip((x / a).astype(int), 0, len(gx) - 1)
    iy = np.clip((y / a).astype(int), 0, len(gy) - 1)
    side = np.where(up_grain[np.ix_(iy, ix)], 0, 1).astype(np.int8)
    p = layer_profile(side, x, y, x0=30.0, S=20.0)
    # 100 independent grain rows, each with ~sqrt(#mixed grains) * a scatter
    err = float(p["x_b"].std() / np.sqrt(len(gy)))
    bias = float(p["x_b"].mean() - 41.3)
    return dict(bias=bias, err=err, pull=bias / err)


SMEARED_SEED = 1  # the smear seed of the test below; the benchmark varies it over 0..9


def test_layer_profile_unbiased_for_a_randomly_smeared_boundary():
    """The mean of the row estimates must be x_b within its statistical error (4 standard
    errors; docs/test-tolerances.md rows "smeared grain boundary ...")."""
    e = smeared_boundary_bias(SMEARED_SEED)
    assert abs(e["bias"]) < max(4 * e["err"], 0.02)


def test_layer_profile_two_steps_and_unknown_pixels():
    # a closed-cell layer below the apex: D = 1 in the middle, 0 at both walls
    x, y = _grid(nx=1000, ny=450, pixel_size=0.1)
    D = lambda yy: 0.5 * (erf((yy - 8.0) / 2.0) - erf((yy - 37.0) / 2.0))  # noqa: E731
    up = _soft_step(x, y, lambda yy: 30.0 + 55.0 * D(yy))
    up[:, ::7] = np.nan  # every 7th column unusable (dark gaps): imputed by the coarse split
    c = _classification(np.nan_to_num(up, nan=0.5))
    c = Classification(labels=c.labels, side=np.where(np.isnan(up), -1, c.side).astype(np.int8),
                       palette=c.palette, unknown_fraction=0.14, visible=c.visible, up=up.astype(np.float32))
    p = layer_profile(c, x, y, x0=30.0, S=55.0)
    ok = p["flag"] == "ok"
    assert ok.mean() > 0.99
    # an unusable column shifts a row's estimate by at most its share of one pixel
    assert np.max(np.abs(p.loc[ok, "D"] - D(p.loc[ok, "y"]))) < 0.1 / 55.0 + 1e-6
    z = layer_zones(bin_profile(p, np.linspace(0, 45, 91)), width=45.0)
    assert list(z["part"]) == ["left", "right"]
    assert z["ok"].all()
    assert abs(z["center"].iloc[0] - 8.0) < 0.05 and abs(z["center"].iloc[1] - 37.0) < 0.05
    assert abs(z["width"].iloc[0] - 2.0) < 0.1


def test_boundary_leaving_the_view_is_flagged_not_guessed():
    x, y = _grid(nx=600, ny=200)  # view 0..60 mm
    xb = lambda yy: np.where(yy < 10, 40.0, 75.0)  # noqa: E731  second half beyond the view
    c = _classification(_soft_step(x, y, xb))
    p = layer_profile(c, x, y, x0=30.0, S=50.0)
    inside = p["y"] < 9.5
    assert (p.loc[inside, "flag"] == "ok").all()
    np.testing.assert_allclose(p.loc[inside, "D"], 0.2, atol=1e-6)
    far = p["y"] > 10.5
    assert (p.loc[far, "flag"] == "beyond_right").all()
    assert p.loc[far, "x_b"].isna().all()


def test_hidden_rows():
    x, y = _grid(nx=300, ny=100)
    side = np.where(x[None, :] < 12.0, 0, 1).astype(np.int8).repeat(100, 0)
    side[:30] = -1  # behind the wall
    p = layer_profile(side, x, y, x0=10.0, S=10.0)
    assert (p["flag"][:30] == "hidden").all() and p["x_b"][:30].isna().all()
    np.testing.assert_allclose(p["D"][30:], 0.2, atol=1e-9)


def x0_shear_errors(seed):
    """estimate_x0 - 30 mm and estimate_shear - 55 mm (both mm) on 500 boundaries at x0 = 30,
    500 at x0 + S = 85 (each scattered by 0.2 mm) and 300 spread uniformly between, rng seed
    ``seed``.  Also used by benchmarks/bench_test_tolerances.py."""
    rng = np.random.default_rng(seed)
    xb = np.concatenate([30 + rng.normal(0, 0.2, 500), 85 + rng.normal(0, 0.2, 500), rng.uniform(30, 85, 300)])
    x0 = estimate_x0(xb)
    return dict(x0=float(x0 - 30.0), shear=float(estimate_shear(xb, x0) - 55.0))


X0_SEED = 0  # the noise seed of the test below; the benchmark varies it over 0..9


def test_x0_and_shear_estimates():
    """Bars: docs/test-tolerances.md rows "x0 from noisy boundaries" and "shear from noisy
    boundaries"."""
    e = x0_shear_errors(X0_SEED)
    assert abs(e["x0"]) < 0.039  # was 0.1
    assert abs(e["shear"]) < 0.053  # was 0.2
    with pytest.raises(ExcavationError, match="S_mm"):
        estimate_shear(np.full(10, 30.0), 30.0)


def oblique_boundary_rms(seed, slope=4.0, smear=0.5, pixel_size=0.1):
    """Per-row RMS error (mm) of x_b for an oblique boundary x_b = 10 + slope * y smeared
    along its normal by ``smear`` mm (standard deviation): every pixel is upstream with
    probability 1 - Phi(d / (smear sqrt(1 + slope**2))), d its x-distance to the boundary
    (grains as small as a pixel).  Also used by benchmarks/bench_test_tolerances.py."""
    from scipy.special import ndtr

    rng = np.random.default_rng(seed)
    x, y = _grid(nx=1000, ny=200, pixel_size=pixel_size)
    xb = 10.0 + slope * y
    sx = smear * np.hypot(1.0, slope)
    p_up = 1.0 - ndtr((x[None, :] - xb[:, None]) / sx)
    side = np.where(rng.random(p_up.shape) < p_up, 0, 1).astype(np.int8)
    p = layer_profile(side, x, y, x0=10.0, S=20.0)
    ok = (p["flag"] == "ok").to_numpy()
    assert ok.all()
    return float(np.sqrt(np.mean((p["x_b"].to_numpy() - xb) ** 2)))


@pytest.mark.parametrize("seed", [0, 7])
def test_oblique_boundary_read_at_the_counting_noise_floor(seed):
    """The second pass widens the integration window with the boundary's slope.  A
    boundary at slope 4 smeared by 0.5 mm along its normal is smeared over 2.06 mm in x,
    beyond the 2 mm half-window: without the widening each row is pulled towards its
    noisy coarse split (RMS 0.439 +- 0.018 mm over 10 seeds with the widening dropped).
    With it, the reading sits at the Bernoulli floor of summed area fractions,
    sqrt(pixel_size * sx / sqrt(pi)) = 0.341 mm (measured 0.348 +- 0.012 mm over 10
    seeds).  Bar: docs/test-tolerances.md row "excavation oblique boundary RMS"."""
    sx = 0.5 * np.hypot(1.0, 4.0)
    floor = np.sqrt(0.1 * sx / np.sqrt(np.pi))
    rms = oblique_boundary_rms(seed)
    assert 0.85 * floor < rms < 0.396, (rms, floor)
