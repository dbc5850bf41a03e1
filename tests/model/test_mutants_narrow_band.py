"""Tests killing the survivors of the mutation run of model/narrow_band.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes."""

import numpy as np

from model import load_scene
from model.narrow_band import _grid_graph


def test_wall_bonds_cost_wall_friction_times_the_local_pressure():
    """With friction on the left and bottom walls, a bond along a wall costs
    mu_wall * p(midpoint) * length (the hydrostatic pressure grows with depth along the
    left wall, so its bonds differ); the test scenes of test_narrow_band.py have no wall
    friction, so this is the only test of these bonds."""
    s = load_scene("closed_h10").replace(walls={"left": 0.3, "bottom": 0.5})
    pts, ia, ib, w, ids, ys, zs = _grid_graph(s, 1.0, 1)
    pa, pb = pts[ia], pts[ib]
    for mu, axis, at in ((0.3, 0, 0.0), (0.5, 1, 0.0)):
        on = (np.abs(pa[:, axis] - at) < 1e-9) & (np.abs(pb[:, axis] - at) < 1e-9)
        assert on.sum() >= 10
        mid = 0.5 * (pa[on] + pb[on])
        p = s.pressure_at(mid[:, 0], mid[:, 1])
        np.testing.assert_allclose(w[on], mu * p * np.hypot(*(pb[on] - pa[on]).T), rtol=1e-12)
        if axis == 0:
            assert np.ptp(p) > 10.0     # the pressure varies along the left wall
