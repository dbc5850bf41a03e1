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
