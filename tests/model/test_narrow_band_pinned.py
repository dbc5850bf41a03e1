"""Narrow-band results pinned to the solver's own accuracy (issue 18 item 3), beside the
looser checks against the paper in test_narrow_band.py.

Only scenes whose results do not depend on the open cell's pressure model are pinned:
closed cells with horizontal layers (hydrostatic plus load) and a uniform-pressure open
cell.  The pinned values were computed with this solver at resolution 0.5 mm, stencil 8.
Tolerances come from the convergence table (docs/narrow-band-speed-accuracy.md and
benchmarks/bench_narrow_band.py): the polished strength at 0.5 mm differs from the
default resolution (0.281 mm) by at most 3e-6 relative and from the 0.1 mm / stencil 12
reference by at most 3e-6 (closed_h05: 5.8e-7, closed_h14: 3.1e-6), so PIN = 5e-6.  Dropping the
fine polish stage (vertex spacing 2 h) raises these strengths by 1.6e-5 (closed_h05) and
2.8e-5 (closed_h14): a tolerance at the paper's precision would not notice.
"""

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from model import Scene, load_scene
from model.narrow_band import narrow_band

PIN = 5e-6

PINNED = {  # scene: polished strength at resolution 0.5 mm, stencil 8 (integral of mu p ds)
    "closed_h05": 5613.70170705,  # escapes the 5 mm corundum layer, arch apex 6.1 mm
    "closed_h14": 7854.6361221,  # stays in the corundum, arch apex 1.9 mm
}


@pytest.mark.parametrize("name", sorted(PINNED))
def test_closed_cell_strength_pinned(name):
    band = narrow_band(load_scene(name), 0.5)
    assert band.strength == pytest.approx(PINNED[name], rel=PIN)
    # the polish must have done its work: the grid path is 3e-4 .. 5e-4 above
    assert band.grid_strength > band.strength * (1 + 1e-4)


MU_L, MU_H = 0.4020, 0.6544


def open_uniform_tilted():
    """Open cell with uniform pressure (independent of the open cell's pressure model):
    corundum below the line from (0, 10) to (40, 20), glass above; the band runs from the
    split (20, 0) to the free surface z = 34, its end free along the surface."""
    return Scene.from_dict({
        "name": "open_uniform_tilted", "cell": "open", "width": 40.0, "height": 34.0, "split": 20.0,
        "pressure": "uniform", "load": 0.0,
        "materials": {"hi": {"mu": MU_H, "density": 2.0}, "lo": {"mu": MU_L, "density": 1.5}},
        "layers": [{"material": "hi", "polygon": [[0.0, 0.0], [40.0, 0.0], [40.0, 20.0], [0.0, 10.0]]},
                   {"material": "lo"}],
    })


def test_open_cell_free_end_polished():
    """The exact optimum: a straight leg in the corundum from the split to a point Q of
    the interface, then vertically up through the glass (the shortest way to the surface),
    minimised over Q (1-D): strength 17.409336, end at y = 18.5977 mm.

    The solver at 0.5 mm reaches 17.410721 (8.0e-5 above the optimum) with its end at
    y = 18.3516 mm; with the free-end polish dropped it stays at the grid's end, y = 18.0,
    and 1.5e-4 above.  Pinned: the end to 0.02 mm, the strength to PIN.  The gap to the
    exact optimum (the pattern search moves one vertex at a time and stalls on the
    sideways shift of the whole vertical leg) is the solver's accuracy for a free end,
    checked here at 1e-4."""
    f = lambda yq: MU_H * math.hypot(yq - 20.0, 10 + 0.25 * yq) + MU_L * (34.0 - (10 + 0.25 * yq))  # noqa: E731
    opt = minimize_scalar(f, bounds=(0.0, 40.0), method="bounded", options={"xatol": 1e-12})
    band = narrow_band(open_uniform_tilted(), 0.5)
    assert band.path[-1, 1] == 34.0
    assert band.strength == pytest.approx(opt.fun, rel=1e-4)
    assert band.strength >= opt.fun * (1 - 1e-12)
    assert band.strength == pytest.approx(17.410720732402062, rel=PIN)
    assert band.path[-1, 0] == pytest.approx(18.3515625, abs=0.02)
    assert abs(band.path[-1, 0] - opt.x) < 0.3


def _escapes(h, resolution=0.5):
    """The switch criterion of critical_thickness at one thickness: the least-strength
    band of the two branches (solved and polished separately) runs more than a tenth of
    the width in the glass."""
    from model.narrow_band import _branch_band

    d = load_scene("closed_h10").to_dict()
    scene = Scene.from_dict({**d, "layers": [{**d["layers"][0], "below": float(h)}] + d["layers"][1:]})
    band = _branch_band(scene, resolution, 8, lambda y, z: z >= h)
    return band.length_in("glass") > 0.1 * scene.width


def test_critical_thickness_closed_h10_pinned():
    """critical_thickness(closed_h10, resolution=0.5) is 12.83 mm (bisection to 0.05 mm;
    the paper says "about 1.3 cm", tested in test_narrow_band.py).  Pinned here without
    the bisection (issue 18 item 7): the band escapes the corundum at 12.83 - 0.1 mm and
    stays in it at 12.83 + 0.1 mm, so the switch lies within 0.1 mm of the pinned value
    (two thicknesses, four polished solves, instead of about 20)."""
    assert _escapes(12.73)
    assert not _escapes(12.93)
    # the switch therefore lies in (12.73, 12.93) mm, inside the paper's "about 1.3 cm" (12.5-13.5);
    # the bisection itself is tested by test_critical_thickness_uniform_matches_closed_form
