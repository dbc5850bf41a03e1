"""Erf fits of zone profiles: centre and width against known answers."""

import numpy as np
import pytest

from granmri.fields import make_field
from granmri.profiles import erf_step, fit_erf, zone_table


def noisy_erf_fit(seed, sig=0.03):
    """fit_erf of an erf step (centre 23.4, width 2.5, 161 samples over 40 mm) with Gaussian
    noise ``sig`` (rng seed ``seed``)."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0, 40, 161)
    D = erf_step(x, 23.4, 2.5) + rng.normal(0, sig, x.size)
    return fit_erf(x, D, np.full(x.size, sig))


ERF_SEED = 3  # the noise seed of the test below; the benchmark varies it over 0..9


def test_fit_recovers_centre_and_width_within_errors():
    """docs/test-tolerances.md rows "erf fit of a noisy step ..." (seeds 0..9)."""
    sig = 0.03
    f = noisy_erf_fit(ERF_SEED, sig)
    assert f.ok
    assert abs(f.center - 23.4) < 4 * f.center_err
    assert abs(f.width - 2.5) < 4 * f.width_err
    assert f.center_err < 0.0439  # 0.0410 +- 0.0007 over seeds 0..9: mean + 4 sd, 0.04398 (was 0.05, then 0.044)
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


def test_fit_erf_errors_are_absolute_and_bad_sigmas_filled():
    """Survivors of the mutation run (docs/mutation-testing.md): the standard errors are
    absolute (they scale with the given sigma: three times the sigma, three times the
    error), and zero or non-finite sigmas take the median of the others (the fit with
    them equals the fit with the median put in by hand)."""
    rng = np.random.default_rng(8)
    x = np.linspace(0, 40, 161)
    D = erf_step(x, 21.0, 2.0) + rng.normal(0, 0.03, x.size)
    a = fit_erf(x, D, np.full(x.size, 0.03))
    b = fit_erf(x, D, np.full(x.size, 0.09))
    assert b.center_err == pytest.approx(3 * a.center_err, rel=1e-6)
    assert b.width_err == pytest.approx(3 * a.width_err, rel=1e-6)
    assert b.center == pytest.approx(a.center, abs=1e-9)
    s = np.linspace(0.02, 0.04, x.size)
    bad = s.copy()
    bad[[5, 80, 150]] = [0.0, np.nan, np.inf]
    filled = s.copy()
    filled[[5, 80, 150]] = np.median(s[np.isfinite(bad) & (bad > 0)])
    f, g = fit_erf(x, D, bad), fit_erf(x, D, filled)
    assert f.center == pytest.approx(g.center, abs=1e-9) and f.width == pytest.approx(g.width, abs=1e-9)
    assert f.center_err == pytest.approx(g.center_err, rel=1e-9)
    # no usable sigma at all: unit sigmas (absolute), as documented
    h, one = fit_erf(x, D, np.full(x.size, np.nan)), fit_erf(x, D, np.ones(x.size))
    assert h.center_err == pytest.approx(one.center_err, rel=1e-9)
    # sigmas below 1e-3 are floored there: a near-zero sigma cannot pin the fit to one point
    tiny = np.full(x.size, 0.03)
    tiny[60] = 1e-9
    floor = tiny.copy()
    floor[60] = 1e-3
    assert fit_erf(x, D, tiny).center == pytest.approx(fit_erf(x, D, floor).center, abs=1e-9)


def test_zone_table_weights_by_d_sem():
    """zone_table weights each cell by its D_sem: a cell far off the profile with a huge
    D_sem leaves the centre where the others put it; without its error bar it drags it."""
    y = np.linspace(0, 40, 81)
    z = np.array([5.0, 10.0])
    D = erf_step(y[None, :], 20.0, 1.5) * np.ones((2, 1))
    D[:, 36] = 1.0  # y = 18: a wrong cell on the fixed side
    sem = np.full(D.shape, 0.01)
    sem[:, 36] = 100.0
    weighted = zone_table(make_field(y, z, D, D_sem=sem))
    plain = zone_table(make_field(y, z, D))
    assert np.allclose(weighted["center"], 20.0, atol=1e-3)
    assert np.all(np.abs(plain["center"] - 20.0) > 0.05)
