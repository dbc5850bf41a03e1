"""Tests killing the survivors of the mutation run of granmri/profiles.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes.
The profiles are analytic (scipy's erf, exact steps), not made by ``erf_step``."""

import warnings

import numpy as np
import pytest
from scipy.special import erf

from granmri.profiles import fit_erf


def _erf(x, c, w):
    return 0.5 * (1 + erf((np.asarray(x, float) - c) / w))


def test_four_points_are_enough():
    """Four samples (the least fit_erf takes) of a step with fixed levels: centre and
    width recovered exactly (two parameters, four exact values)."""
    x = np.array([0.0, 1.0, 2.0, 3.0])
    f = fit_erf(x, _erf(x, 1.4, 0.8), fix_levels=True)
    assert f.ok and f.n == 4
    assert f.center == pytest.approx(1.4, abs=1e-6) and f.width == pytest.approx(0.8, abs=1e-6)
    assert not fit_erf(x[:3], _erf(x[:3], 1.4, 0.8), fix_levels=True).ok


def test_falling_profile_with_fixed_levels():
    """A falling step with ``fix_levels``: the levels are 1 then 0, the centre and width
    those of the profile (direction from the ends' means).  docs/test-tolerances.md rows
    "falling erf step ..." (seeds 0..9: centre and width pulls -0.55 +- 0.96, -0.52 +- 0.66;
    the bars are 4 of the fit's own errors)."""
    f = falling_profile_fit(FALLING_SEED)
    assert f.ok and f.low == 1.0 and f.high == 0.0
    assert f.center == pytest.approx(FALLING_CENTRE, abs=4 * f.center_err + 1e-3)
    assert f.width == pytest.approx(FALLING_WIDTH, abs=4 * f.width_err + 1e-3)


FALLING_SEED = 1  # the noise seed of the test above; the benchmark varies it over 0..9
FALLING_CENTRE, FALLING_WIDTH = 12.3, 1.7   # the falling step's truth (mm); the benchmark's too


def falling_profile_fit(seed):
    """fit_erf with fixed levels of a falling step (centre FALLING_CENTRE, width FALLING_WIDTH,
    41 samples over 0-20 mm, normal noise 0.01, rng seed ``seed``).  Also used by
    benchmarks/bench_test_tolerances.py (rows "falling erf step ...")."""
    x = np.linspace(0, 20, 41)
    D = 1 - _erf(x, FALLING_CENTRE, FALLING_WIDTH) + np.random.default_rng(seed).normal(0, 0.01, x.size)
    return fit_erf(x, D, fix_levels=True)


@pytest.mark.parametrize("x0, c", [(5.0, 7.2), (-10.0, -6.0)])
def test_centre_bounds_contain_the_samples_range(x0, c):
    """Samples from x0 over 10 (or 20) mm: a centre anywhere among them is found (the
    bounds are the samples' range widened by its span on both sides)."""
    x = np.linspace(x0, x0 + 10 if x0 > 0 else x0 + 20, 51)
    for fix in (True, False):
        f = fit_erf(x, _erf(x, c, 1.2), fix_levels=fix)
        assert f.ok and f.center == pytest.approx(c, abs=1e-6) and f.width == pytest.approx(1.2, abs=1e-6)


def test_centre_beyond_the_last_sample_is_not_ok():
    """Only the start of a step (centre 10.8 mm, samples to 10 mm, D up to 0.29): the fit
    puts the centre beyond the samples, and says it is not ok."""
    x = np.linspace(0, 10, 41)
    f = fit_erf(x, _erf(x, 10.8, 2.0), fix_levels=True)
    assert f.center > 10.0 and not f.ok
    assert f.center == pytest.approx(10.8, abs=1e-4) and f.width == pytest.approx(2.0, abs=1e-4)


def test_all_samples_at_one_position_fail_cleanly():
    """No spread in x: no fit (ok False, NaN), not an exception."""
    f = fit_erf(np.ones(6), np.array([0.0, 0.0, 1.0, 1.0, 1.0, 0.0]))
    assert not f.ok and np.isnan(f.center) and f.n == 6


def test_exact_step_between_samples_centre_error_is_the_gap_s():
    """Point samples of an exact step between 10 and 11 mm: any centre in the gap fits
    exactly (no covariance); the centre error is then that of a centre uniform in the
    gap, 1 / sqrt(12) mm, and the width the bound 0.5 mm."""
    x = np.arange(0.0, 21.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = fit_erf(x, (x > 10.5).astype(float), fix_levels=True)
    assert f.ok and not f.resolved
    assert 10.0 <= f.center <= 11.0
    assert f.center_err == pytest.approx(1 / np.sqrt(12), rel=1e-9)
    assert f.width == 0.5 and np.isnan(f.width_err)


def test_gap_at_the_first_sample_and_with_two_positions():
    """Unequal spacing, step in the first gap (0..2 mm): the bound is half of that gap;
    with only two distinct positions (repeated samples) their gap counts."""
    x = np.array([0.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = fit_erf(x, np.array([0.0, 1, 1, 1, 1, 1]), fix_levels=True)
        two = fit_erf(np.array([0.0, 0.0, 1.5, 1.5]), np.array([0.0, 0.0, 1.0, 1.0]), fix_levels=True)
    assert f.ok and not f.resolved and 0.0 <= f.center <= 2.0 and f.width == 1.0
    assert two.ok and not two.resolved and two.width == 0.75


def test_sigma_floor_is_one_thousandth():
    """Standard errors below 1e-3 count as 1e-3 (a sigma of 5e-4 gives the fit of 1e-3),
    and the floor is no higher (2e-3 gives another fit)."""
    x = np.linspace(0, 20, 41)
    rng = np.random.default_rng(7)
    D = _erf(x, 9.6, 1.3) + rng.normal(0, 0.02, x.size)
    sig = np.full(x.size, 0.02)

    def with_point(s):
        v = sig.copy()
        v[19] = s
        return fit_erf(x, D, v)

    lo, floor, above = with_point(5e-4), with_point(1e-3), with_point(2e-3)
    assert lo.center == pytest.approx(floor.center, abs=1e-12)
    assert lo.width == pytest.approx(floor.width, abs=1e-12)
    assert abs(above.center - floor.center) > 1e-4
