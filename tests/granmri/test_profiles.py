"""Erf fits of zone profiles: centre and width against known answers."""

import numpy as np
import pytest

from granmri.fields import make_field
from granmri.profiles import erf_step, fit_erf, zone_table


def test_fit_recovers_centre_and_width_within_errors():
    rng = np.random.default_rng(3)
    x = np.linspace(0, 40, 161)
    sig = 0.03
    D = erf_step(x, 23.4, 2.5) + rng.normal(0, sig, x.size)
    f = fit_erf(x, D, np.full(x.size, sig))
    assert f.ok
    assert abs(f.center - 23.4) < 4 * f.center_err
    assert abs(f.width - 2.5) < 4 * f.width_err
    assert f.center_err < 0.05
    assert f.rms == pytest.approx(sig, rel=0.2)


def test_falling_profile_and_no_step():
    x = np.linspace(0, 10, 50)
    f = fit_erf(x, 1 - erf_step(x, 4.0, 1.0))
    assert f.ok and f.center == pytest.approx(4.0, abs=1e-6) and f.high < f.low
    g = fit_erf(x, np.full(x.size, 0.5))
    assert not g.ok and np.isnan(g.center)


def test_zone_table_rows():
    y = np.linspace(0, 40, 81)
    z = np.linspace(1, 33, 9)
    D = erf_step(y[None, :], 20 + 0.2 * z[:, None], 1.0 + 0.05 * z[:, None])
    t = zone_table(make_field(y, z, D))
    assert np.allclose(t["center"], 20 + 0.2 * z, atol=1e-4)
    assert np.allclose(t["width"], 1 + 0.05 * z, atol=1e-4)


def test_erf_step_values_from_math_erf():
    """erf_step against the standard library's erf (not scipy's, not itself): the module's
    definition D = low + (high - low) (1 + erf((x - c) / w)) / 2, so D(c + w) is 92.1 % of
    the step and D(c - w) 7.9 %.  A width scaled inside erf_step fails here."""
    import math

    c, w, lo, hi = 3.7, 1.3, 0.1, 0.95
    for x in (-2.0, 2.4, 3.7, 5.0, 9.0):
        ref = lo + (hi - lo) * 0.5 * (1.0 + math.erf((x - c) / w))
        assert erf_step(x, c, w, lo, hi) == pytest.approx(ref, rel=1e-14, abs=1e-15)
    assert erf_step(c + w, c, w) == pytest.approx(0.5 * (1 + math.erf(1.0)), abs=1e-15)
    assert erf_step(c + w, c, w) == pytest.approx(0.9214, abs=1e-4)


def test_fit_erf_width_of_a_gaussian_smeared_step():
    """Data not made by erf_step: a sharp step convolved numerically with a Gaussian of
    standard deviation s (a sum over a fine grid, no erf anywhere).  Its erf width is
    s * sqrt(2) exactly; the fit must recover it to the quadrature's accuracy (1e-4)."""
    s, c = 1.1, 12.3
    u = np.linspace(-8 * s, 8 * s, 8001)
    kern = np.exp(-0.5 * (u / s) ** 2)
    kern /= kern.sum()
    x = np.linspace(0, 25, 126)
    D = np.array([kern[(xi - u) > c].sum() for xi in x])  # P(x - u > c): the smeared step
    f = fit_erf(x, D)
    assert f.ok
    assert f.width == pytest.approx(s * np.sqrt(2.0), rel=2e-4)
    assert f.center == pytest.approx(c, abs=2e-3)
    assert f.low == pytest.approx(0.0, abs=1e-3) and f.high == pytest.approx(1.0, abs=1e-3)
    fixed = fit_erf(x, D, fix_levels=True)
    assert fixed.width == pytest.approx(s * np.sqrt(2.0), rel=2e-4)


def test_fit_erf_width_of_a_logistic_profile():
    """An independent analytic profile that is not an erf: D = 1 / (1 + exp(-(x - c) / b)).
    The least-squares erf fit on a uniform grid wide enough to hold both plateaus has width
    w = b * 2.4027 (minimising the integral of (erf step - logistic)^2 over w, computed
    in the test by quadrature), so the fitted width is checked against a number derived
    independently of granmri.profiles."""
    import math

    from scipy.integrate import quad
    from scipy.optimize import minimize_scalar

    b, c = 0.8, 20.0

    def l2(w):
        g = lambda t: (0.5 * (1 + math.erf(t / w)) - 1 / (1 + math.exp(-t / b))) ** 2  # noqa: E731
        return quad(g, -40 * b, 40 * b, limit=400, points=[0.0])[0]

    w_ref = minimize_scalar(l2, bounds=(0.5 * b, 5 * b), method="bounded", options={"xatol": 1e-10}).x
    x = np.linspace(c - 40 * b, c + 40 * b, 4001)
    f = fit_erf(x, 1.0 / (1.0 + np.exp(-(x - c) / b)), fix_levels=True)
    assert f.center == pytest.approx(c, abs=1e-6)
    assert f.width == pytest.approx(w_ref, rel=1e-3)
    assert w_ref / b == pytest.approx(2.4027, rel=1e-4)
