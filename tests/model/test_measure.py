"""Angle measurements of fields (model.measure): every angle from the interface normal,
checked on fields of known geometry (a zone of erf profile along straight lines)."""

import math

import numpy as np
import pytest
from scipy.special import erf

from granmri.fields import make_field
from model import load_scene
from model.measure import centre_points, erf_centre_points, exit_angle, incidence_angles, refraction_angles


def zone_field(signed_distance, y, z, width=1.0, sem=0.01):
    """D = 1/2 (1 + erf(d / width)) of a signed distance d(y, z) (mm) from the zone's line."""
    Y, Z = np.meshgrid(y, z)
    D = 0.5 * (1 + erf(signed_distance(Y, Z) / width))
    return make_field(y, z, D, np.full(D.shape, sem), np.full(D.shape, 100))


def test_incidence_angles_of_a_v_shaped_zone():
    """Closed cell, zone rising from both corners at beta = 38 deg from the vertical (the
    interface normal of a horizontal layer): both sides give 38 deg within their error,
    and 1/sin beta (Fig. 7) follows; an angle measured from the horizontal would be 52."""
    s = load_scene("closed_h10")
    beta = math.radians(38.0)
    y = np.arange(0.125, 45, 0.25)
    z = np.arange(0.125, 40, 0.25)
    # the line z = (W/2 - |y - W/2|) / tan(beta) (V from the two corners), D = 1 below
    f = zone_field(lambda Y, Z: (22.5 - np.abs(Y - 22.5)) / math.tan(beta) - Z, y, z, width=0.8)
    L, R = incidence_angles(s, f, 10.0)
    for m in (L, R):
        assert m.angle == pytest.approx(beta, abs=max(3 * m.angle_err, 0.005))
        assert m.points >= 10 and m.angle_err < 0.01
        inv, inv_err = m.inverse_sine
        assert inv == pytest.approx(1 / math.sin(beta), abs=3 * inv_err + 0.01)


def test_exit_angle_from_the_horizontal_normal():
    """Open cell, zone leaving the split at 60 deg from the horizontal (the normal of the
    vertical interface): exit_angle gives 60 deg and sin 0.866 (from the vertical: 30)."""
    s = load_scene("open_y066")
    th = math.radians(60.0)
    y = np.arange(0.125, 40, 0.25)
    z = np.arange(0.125, 34, 0.25)
    # line through (20, 0) with dz/dy = tan(th); D = 1 beyond it (y larger)
    f = zone_field(lambda Y, Z: ((Y - 20.0) * math.sin(th) - Z * math.cos(th)), y, z, width=0.8)
    m = exit_angle(s, f, 26.6)
    assert m.angle == pytest.approx(th, abs=max(3 * m.angle_err, 0.005))
    assert m.sine == pytest.approx(math.sin(th), abs=0.01)


def test_refraction_angles_at_a_tilted_interface_obey_their_construction():
    """A zone made of two straight pieces meeting on refraction_tilted's interface at
    angles chosen to obey Snell's law (38 deg in the glass, asin(mu_g/mu_c sin 38) in the
    corundum): the measured angles and the ratio (1) within their errors."""
    s = load_scene("refraction_tilted")
    (y0, z0), (y1, z1) = (0.0, 10.0), (45.0, 30.0)
    t = np.array([y1 - y0, z1 - z0]) / math.hypot(y1 - y0, z1 - z0)
    n = np.array([-t[1], t[0]])
    mu_g, mu_c = s.material("glass").mu, s.material("corundum").mu
    tg = math.radians(38.0)
    tc = math.asin(mu_g / mu_c * math.sin(tg))
    P = np.array([22.5, 20.0])        # on the interface
    # each piece's direction from P: angle from the normal on its own side
    dg = -(math.cos(tg) * n) + math.sin(tg) * t * -1     # into the glass (above the line), going left
    dc = (math.cos(tc) * n) * -1 + math.sin(tc) * t      # into the corundum (below), going right
    dg = np.array([-abs(dg[0]), abs(dg[1])]) / np.linalg.norm(dg)
    dc = np.array([abs(dc[0]), -abs(dc[1])]) / np.linalg.norm(dc)

    def dist(Y, Z):
        q = np.stack([Y - P[0], Z - P[1]], axis=-1)
        above = q @ n > 0
        dd = np.where(above, q @ np.array([-dg[1], dg[0]]), q @ np.array([dc[1], -dc[0]]))
        return dd

    y = np.arange(0.125, 45, 0.25)
    z = np.arange(0.125, 40, 0.25)
    f = zone_field(dist, y, z, width=0.8)
    # the construction's angles from the interface normal
    ang_g = math.acos(abs(dg @ n))
    ang_c = math.acos(abs(dc @ n))
    ra = refraction_angles(s, f, ((y0, z0), (y1, z1)))
    got = {ra.mu_before: ra.before, ra.mu_after: ra.after}
    assert got[mu_g].angle == pytest.approx(ang_g, abs=max(3 * got[mu_g].angle_err, 0.01))
    assert got[mu_c].angle == pytest.approx(ang_c, abs=max(3 * got[mu_c].angle_err, 0.01))
    assert np.linalg.norm(ra.crossing - P) < 0.5


def test_centre_points_error_is_sem_over_slope():
    """The D = 1/2 crossing's error is D_sem / |dD/dy| (an erf of width w has slope
    1/(w sqrt(pi)) at its centre)."""
    y = np.arange(0.05, 10, 0.1)
    z = np.array([1.0, 2.0, 3.0])
    f = zone_field(lambda Y, Z: Y - 5.0, y, z, width=1.0, sem=0.02)
    zz, yc, err = centre_points(f, along="y")
    assert np.allclose(yc, 5.0, atol=1e-3)
    assert np.allclose(err, 0.02 * math.sqrt(math.pi), rtol=0.02)


NOISE_SEED = 4  # rng seed of noisy_v_zone; benchmarks/bench_test_tolerances.py varies it over 0..9


def noisy_v_zone(seed=NOISE_SEED, sem=0.02):
    """closed_h10's V-shaped zone at beta = 38 deg (erf width 0.8 mm, 0.25 mm cells) with
    Gaussian noise ``sem`` on D (clipped to 0..1) and D_sem = ``sem``: (scene, field, beta)."""
    s = load_scene("closed_h10")
    beta = math.radians(38.0)
    y = np.arange(0.125, 45, 0.25)
    z = np.arange(0.125, 40, 0.25)
    rng = np.random.default_rng(seed)
    Y, Z = np.meshgrid(y, z)
    d = (22.5 - np.abs(Y - 22.5)) / math.tan(beta) - Z
    D = np.clip(0.5 * (1 + erf(d / 0.8)) + rng.normal(0, sem, d.shape), 0, 1)
    return s, make_field(y, z, D, np.full(D.shape, sem), np.full(D.shape, 100)), beta


def erf_incidence_pulls(seed=NOISE_SEED):
    """incidence_angles (h = 10 mm) of :func:`noisy_v_zone` read at the D = 1/2 line and with
    erf centres: per side (left, right) the erf reading's pull (angle - beta) / error, its
    error / the D = 1/2 line's, and the pull between the two readings.  Returns a dict of
    lists (2 sides) ``pull``, ``half_pull``, ``err_ratio``, ``between``.  Also used by
    benchmarks/bench_test_tolerances.py."""
    s, f, beta = noisy_v_zone(seed)
    half = incidence_angles(s, f, 10.0)
    fit = incidence_angles(s, f, 10.0, centres="erf")
    out = dict(pull=[], half_pull=[], err_ratio=[], between=[])
    for h, e in zip(half, fit):
        out["pull"].append((e.angle - beta) / e.angle_err)
        out["half_pull"].append((h.angle - beta) / h.angle_err)
        out["err_ratio"].append(e.angle_err / h.angle_err)
        out["between"].append((e.angle - h.angle) / math.hypot(e.angle_err, h.angle_err))
    return out


def test_erf_centres_give_the_same_angles():
    """centres="erf" (erf fits within 3 mm of each row's crossing) on the known zones:
    the same angles as the D = 1/2 line within their errors; the erf centre's error is
    floored at the crossing's own error (an ensemble's cells share its bands), so the
    errors agree within 5 %; an unknown name is refused.  Over seeds 0..29 of the noise
    (D_sem 0.02): largest pull |angle - beta| / error 1.8 with the floor (3.1 without;
    bar 4), error ratio at most 1.007, largest pull between the two readings 1.2 (bar 4).
    docs/test-tolerances.md rows "erf centres of a noisy V zone ..." (rng seeds 0..9)."""
    p = erf_incidence_pulls()
    # the floored error is conservative: over seeds 0..9 the erf pulls spread by 0.33-0.56, the
    # pulls between the readings by 0.42 (the two share the noise); the bars are the 4-sigma
    # bounds of the largest of the two sides (were 4 and 4)
    for pull, ratio, between in zip(p["pull"], p["err_ratio"], p["between"]):
        assert abs(pull) < 1.95
        assert ratio <= 1.05
        assert abs(between) < 1.73
    # the erf centre of a row is the erf's centre, with the fit's error
    s, f, beta = noisy_v_zone()
    yy, cc, ee = erf_centre_points(f, along="z")
    assert yy.size > 100 and np.all(ee > 0)
    with pytest.raises(ValueError, match="centres"):
        exit_angle(load_scene("open_y066"), f, 26.6, centres="median")


def test_erf_centres_on_the_exit_and_refraction_fields():
    """exit_angle and refraction_angles with centres="erf" on noiseless zones: the
    construction's angles (as the D = 1/2 line gives them)."""
    s = load_scene("open_y066")
    th = math.radians(60.0)
    y = np.arange(0.125, 40, 0.25)
    z = np.arange(0.125, 34, 0.25)
    f = zone_field(lambda Y, Z: ((Y - 20.0) * math.sin(th) - Z * math.cos(th)), y, z, width=0.8)
    m = exit_angle(s, f, 26.6, centres="erf")
    assert m.angle == pytest.approx(th, abs=max(3 * m.angle_err, 0.005))
    rt = load_scene("refraction_tilted")
    zz = np.arange(0.125, 40, 0.25)
    yy = np.arange(0.125, 45, 0.25)
    # a straight zone z = 30 - 0.4 y crossing the tilted interface (no refraction)
    g = zone_field(lambda Y, Z: 30.0 - 0.4 * Y - Z, yy, zz, width=0.8)
    a = refraction_angles(rt, g, ((0.0, 10.0), (45.0, 30.0)), centres="erf")
    b = refraction_angles(rt, g, ((0.0, 10.0), (45.0, 30.0)))
    for p, q in ((a.before, b.before), (a.after, b.after)):
        assert p.angle == pytest.approx(q.angle, abs=0.005)
