"""The numerical narrow-band model (model.narrow_band) against exact answers, critical
geometries, and the numerical extremes; the band's angles (model.measure)."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from model import Scene, SceneError, load_scene
from model.analytic import critical_angle, critical_distance_open, critical_thickness_closed
from model.measure import interface_angles
from model.narrow_band import critical_distance, critical_thickness, narrow_band

MU_L, MU_H = 0.4020, 0.6544
# Polished strengths against exact optima (uniform pressure): the polish (pattern
# search down to 1/100 of the grid step) lands 2e-9 .. 4e-9 (relative) from them in the
# tests below, the grid path alone 4e-5 .. 7e-5 off (2e-3 at friction ratio 20).
# POLISHED leaves a 250x margin and fails if the polish stops working, which a
# tolerance of 1e-4 or more would not notice.
POLISHED = 1e-6


def two_layer(h, *, mu_l=MU_L, mu_h=MU_H, pressure="uniform", load=0.0, **kw):
    d = {
        "name": f"closed_{h}", "cell": "closed", "width": 45.0, "height": 40.0,
        "pressure": pressure, "load": load,
        "materials": {"hi": {"mu": mu_h, "density": 2.0}, "lo": {"mu": mu_l, "density": 1.5}},
        "layers": [{"material": "hi", "below": h}, {"material": "lo"}],
    }
    d.update(kw)
    return Scene.from_dict(d)


def open_cell(dist, *, mu_l=MU_L, mu_h=MU_H, rho_l=1.5, split=20.0):
    return Scene.from_dict({
        "name": "open", "cell": "open", "width": 40.0, "height": 34.0, "split": split,
        "pressure": "hydrostatic", "load": 0.0,
        "materials": {"hi": {"mu": mu_h, "density": 2.0}, "lo": {"mu": mu_l, "density": rho_l}},
        "layers": [{"material": "hi", "left_of": split + dist}, {"material": "lo"}],
    })


def escape_strength(h, W=45.0, mu_l=MU_L, mu_h=MU_H):
    """Uniform pressure, total reflection: two legs at the critical angle and the rest
    along the interface on the low-friction side."""
    return mu_l * W + 2 * h * math.sqrt(mu_h ** 2 - mu_l ** 2)


# ---------------------------------------------------- solver, uniform pressure
def test_total_reflection_strength_and_critical_angle():
    h = 8.0
    band = narrow_band(two_layer(h))
    assert band.strength == pytest.approx(escape_strength(h), rel=POLISHED)
    p = band.path
    on = np.nonzero(p[:, 1] >= h - 1e-9)[0]
    first, last = on[0], on[-1]
    # legs meet the interface at the critical angle (from the normal, i.e. vertical)
    bc = math.degrees(critical_angle(MU_L, MU_H))
    leg1 = math.degrees(math.atan2(p[first, 0] - p[0, 0], p[first, 1] - p[0, 1]))
    leg2 = math.degrees(math.atan2(p[-1, 0] - p[last, 0], p[last, 1] - p[-1, 1]))
    assert leg1 == pytest.approx(bc, abs=0.5)
    assert leg2 == pytest.approx(bc, abs=0.5)
    # in between it runs along the interface on the low-friction side
    mid = p[first:last + 1]
    assert np.all(mid[:, 1] >= h - 1e-9) and np.all(mid[:, 1] < h + 0.05)
    assert band.length_in("lo") == pytest.approx(45 - 2 * h * math.tan(math.radians(bc)), abs=0.3)


def test_thick_layer_band_stays_along_bottom():
    band = narrow_band(two_layer(14.0))
    assert band.strength == pytest.approx(MU_H * 45.0, rel=5e-4)
    assert band.length_in("lo") == 0.0


def test_critical_thickness_uniform_matches_closed_form():
    r = critical_thickness(two_layer(10.0), resolution=0.5)
    assert r.closed_form == pytest.approx(critical_thickness_closed(45, MU_L, MU_H))
    assert r.value == pytest.approx(r.closed_form, rel=0.005)
    assert r.bracket[1] - r.bracket[0] <= 0.05


def test_refraction_obeys_snell():
    s = load_scene("refraction_tilted")
    band = narrow_band(s)
    ang = interface_angles(band.path, line=((0.0, 10.0), (45.0, 30.0)))
    t_glass, t_cor, cross = ang.theta_before, ang.theta_after, ang.crossing
    assert MU_L * math.sin(t_glass) == pytest.approx(MU_H * math.sin(t_cor), rel=0.01)
    # and the strength is the exact two-segment optimum
    A, B = np.array([0.0, 36.0]), np.array([45.0, 4.0])
    P0, P1 = np.array([0.0, 10.0]), np.array([45.0, 30.0])
    f = lambda t: MU_L * np.hypot(*(P0 + t * (P1 - P0) - A)) + MU_H * np.hypot(*(B - P0 - t * (P1 - P0)))  # noqa: E731
    exact = minimize_scalar(f, bounds=(0, 1), method="bounded", options={"xatol": 1e-12}).fun
    assert band.strength == pytest.approx(exact, rel=1e-4)


def test_gedanken_reflection_exact():
    s = load_scene("gedanken_reflection")  # ends 10 mm below an interface at 20 mm
    band = narrow_band(s)
    assert band.strength == pytest.approx(escape_strength(10.0), rel=POLISHED)


# ------------------------------------------------- solver, hydrostatic pressure
def test_single_material_open_cell_vertical_band_exact():
    s = load_scene("split_glass")
    band = narrow_band(s)
    assert band.strength == pytest.approx(0.4020 * 1.5 * 34 ** 2 / 2, rel=1e-6)
    assert np.allclose(band.path[:, 0], 20.0)
    assert band.path[-1, 1] == 34.0  # ends on the free surface, where p = 0


def test_hydrostatic_band_bent_in_one_material():
    s = load_scene("closed_h14")  # the band stays in the corundum
    band = narrow_band(s)
    assert band.length_in("glass") == 0.0
    # the pressure gradient lifts it off the bottom into an arch
    assert band.path[:, 1].max() > 1.0
    uniform = narrow_band(s.replace(pressure="uniform", load=0.0))
    assert uniform.path[:, 1].max() < 0.3


def test_critical_distance_open_beside_estimate():
    s = open_cell(6.6, rho_l=2.0)  # equal densities: the estimate's assumptions but for straight segments
    # resolution 1 mm, bisection to 0.2 mm (issue 18 item 7: 5 s instead of 14 s CPU): 9.61 mm,
    # bracket (9.53, 9.69); at 0.5 mm / 0.05 mm it is 9.668, bracket (9.648, 9.688)
    r = critical_distance(s, resolution=1.0, tol=0.2)
    print(f"open cell y_c: numerical {r.value:.2f} mm, paper estimate {r.closed_form:.2f} mm")
    assert r.closed_form == pytest.approx(critical_distance_open(34.0, MU_L, MU_H))
    # curved bands are cheaper than the estimate's straight ones: bending persists further out
    assert r.closed_form < r.value < r.closed_form + 1.5


# ---------------------------------------------------------------- extremes
def test_friction_ratio_one_has_no_interface_effect():
    s = two_layer(10.0, mu_l=0.5, mu_h=0.5)
    band = narrow_band(s, resolution=1.0)
    assert band.strength == pytest.approx(0.5 * 45, rel=1e-6)
    r = critical_thickness(s, resolution=1.0)
    # no switch: the band stays on the bottom for every thickness (value None, not ~0)
    assert not r.switch and r.value is None and r.bracket[1] < 0.05 and "no switch" in r.reason
    assert critical_thickness_closed(45, 0.5, 0.5) == 0.0
    assert critical_angle(0.5, 0.5) == pytest.approx(math.pi / 2)


def test_friction_ratio_barely_above_one():
    s = two_layer(10.0, mu_l=0.5, mu_h=0.5 * (1 + 1e-9))
    r = critical_thickness(s, resolution=1.0)
    # h_c = 0.0005 mm: below the 0.05 mm tolerance, reported as no switch away from h = 0
    assert critical_thickness_closed(45, 0.5, 0.5 * (1 + 1e-9)) < 0.001
    assert not r.switch and r.bracket[0] == 0.0 and r.bracket[1] < 0.05


def test_equal_frictions_hydrostatic_is_no_switch():
    """Equal frictions, hydrostatic pressure: the band's own arch (about 2 mm high) crosses
    the interface as h falls, so the "escaped" test flips near h = 2 mm, but the band
    changes continuously there; the result says no switch instead of a number (the
    bug: 1.99 mm reported as a critical thickness)."""
    s = two_layer(10.0, mu_l=0.5, mu_h=0.5, pressure="hydrostatic", load=3.0)
    r = critical_thickness(s, resolution=2.5)
    assert not r.switch and r.value is None and "continuously" in r.reason
    assert 1.0 < r.bracket[0] < 3.5 and r.jump < 0.5


def test_friction_ratio_twenty():
    s = two_layer(10.0, mu_l=0.05, mu_h=1.0)
    r = critical_thickness(s, resolution=0.5)
    assert r.value == pytest.approx(critical_thickness_closed(45, 0.05, 1.0), rel=0.005)
    band = narrow_band(s, resolution=0.5)
    assert band.strength == pytest.approx(escape_strength(10.0, mu_l=0.05, mu_h=1.0), rel=POLISHED)


def test_interface_at_wall_split_and_surface():
    # vertical interface on the far wall: all corundum, vertical band
    b = narrow_band(open_cell(20.0))
    assert b.strength == pytest.approx(MU_H * 2.0 * 34 ** 2 / 2, rel=1e-6)
    # interface at the split line: the band runs up the low-friction side of it
    b = narrow_band(open_cell(0.0))
    assert b.strength == pytest.approx(MU_L * 1.5 * 34 ** 2 / 2, rel=1e-6)
    assert np.allclose(b.path[:, 0], 20.0)
    # horizontal interface at the top and at the bottom of a closed cell
    assert narrow_band(two_layer(40.0), resolution=1.0).strength == pytest.approx(MU_H * 45, rel=1e-6)
    assert narrow_band(two_layer(0.0), resolution=1.0).strength == pytest.approx(MU_L * 45, rel=1e-6)


def test_zero_pressure_at_free_surface_is_finite():
    s = load_scene("open_y066")
    assert s.pressure_at(25.0, 34.0) == 0.0
    b = narrow_band(s)
    assert math.isfinite(b.strength) and b.strength > 0
    assert b.path[-1, 1] == pytest.approx(34.0)
    assert np.all(np.isfinite(b.path))


def test_one_cell_wide_layer_is_used():
    h = 0.25
    s = Scene.from_dict({
        "name": "thin", "cell": "closed", "width": 45.0, "height": 40.0, "pressure": "uniform", "load": 0.0,
        "materials": {"hi": {"mu": MU_H}, "lo": {"mu": MU_L}},
        "layers": [{"material": "hi", "below": 8.0}, {"material": "lo", "below": 8.0 + h}, {"material": "hi"}],
    })
    band = narrow_band(s, resolution=h)
    assert band.strength == pytest.approx(escape_strength(8.0), rel=POLISHED)
    assert band.length_in("lo") > 20.0


def test_bad_resolution_is_a_clear_error():
    s = two_layer(10.0)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="resolution"):
            narrow_band(s, bad)
    with pytest.raises(ValueError, match="coarser"):
        narrow_band(s, 30.0)
    with pytest.raises(SceneError, match="closed cell"):
        critical_thickness(load_scene("open_y066"))
    with pytest.raises(SceneError, match="open cell"):
        critical_distance(load_scene("closed_h10"))


def test_grid_too_fine_refused_before_allocation_naming_the_resolution():
    """--resolution 0.02 used to die in numpy ("Unable to allocate 5.88 GiB"); the grid
    is estimated first (about 300 bytes per edge measured, 400 assumed) and refused with
    the resolution that would fit."""
    with pytest.raises(MemoryError, match=r"narrow-band grid 0.002 mm .* nodes .* use resolution >= "):
        narrow_band(load_scene("open_y066"), 0.002)


def test_polish_keeps_the_band_off_walls_without_friction():
    """A cell two grains wide (1 mm, uniform pressure): the straight line along the
    bottom would be the cheapest band, but the bottom carries none; the grid leaves out
    the bonds along it and the polish keeps every interior vertex off it (the bug: the
    polish laid the band on the wall; the continuum band may come as close as it likes
    at the same strength, so the margin is 1e-6 of the cell)."""
    d = {"name": "narrow", "cell": "closed", "width": 1.0, "height": 4.0, "pressure": "uniform", "load": 0.0,
         "materials": {"g": {"mu": 0.4}}, "layers": [{"material": "g"}]}
    from model import Scene

    s = Scene.from_dict(d)
    band = narrow_band(s, 0.05)
    inner = band.path[1:-1]
    assert inner.size and inner[:, 1].min() >= 4e-6 * (1 - 1e-9)
    assert band.strength == pytest.approx(0.4 * 1.0, rel=1e-5)
    assert np.all((inner[:, 0] > 0) & (inner[:, 0] < 1.0))
