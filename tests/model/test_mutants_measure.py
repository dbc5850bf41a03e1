"""Tests killing survivors of the mutation run of model/measure.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes, on
fields and paths of known geometry."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.special import erf

from granmri.fields import make_field
from model.measure import (MeasuredAngle, RefractionAngles, erf_centre_points, escaping_fraction, exit_angle,
                           half_crossing, incidence_angles, interface_angles, refraction_angles)


def _rows_field(centres, y, z, *, ramp=4.0, sem=0.01):
    """D rising linearly in y (0 -> 1 over ``ramp`` mm) through 1/2 at ``centres[j]`` in
    row z[j]: the D = 1/2 crossings are exactly the centres (linear interpolation), and
    each one's error D_sem / |dD/dy| = sem x ramp."""
    D = np.clip(0.5 + (y[None, :] - np.asarray(centres)[:, None]) / ramp, 0.0, 1.0)
    return make_field(y, z, D, np.full(D.shape, sem), np.full(D.shape, 100))


def test_half_crossing_interpolates_between_the_bracketing_samples():
    assert half_crossing([0.0, 1.0, 2.0, 3.0], [0.0, 0.2, 0.8, 1.0]) == pytest.approx(1.5)
    assert half_crossing([0.0, 1.0, 2.0], [1.0, 0.75, 0.0]) == pytest.approx(1.0 + 0.25 / 0.75)


def test_escaping_fraction_counts_bands_above_the_layer_top_plus_margin():
    res = SimpleNamespace(z_max=np.array([4.0, 5.5, 6.5, 7.0]))
    assert escaping_fraction(res, 5.0) == 0.5             # above 5 + 1 mm
    assert escaping_fraction(res, 5.0, margin=0.25) == 0.75


def test_erf_centre_error_is_floored_at_the_crossing_s_own_error():
    """An exact erf step (width 1 mm, D_sem 0.02 in cells 0.25 mm apart): the fit alone
    places the centre far better than the bands do; the reported error is the crossing's
    D_sem / |dD/dy| from the two cells around D = 1/2 (about 0.02 / 0.56 mm)."""
    y = np.arange(0.0, 10.0, 0.25)
    z = np.array([0.5, 1.5, 2.5])
    D = np.tile(0.5 * (1 + erf((y - 5.1) / 1.0)), (3, 1))
    ds = make_field(y, z, D, np.full(D.shape, 0.02), np.full(D.shape, 100))
    _, pos, err = erf_centre_points(ds)
    i = int(np.argmax(D[0] >= 0.5))
    floor = 0.02 / ((D[0, i] - D[0, i - 1]) / 0.25)
    assert np.allclose(pos, 5.1, atol=1e-4)
    assert np.allclose(err, floor, rtol=1e-9) and floor > 0.03


def test_exit_angle_from_exactly_three_rows():
    """Three rows between the split and the interface are enough: centres y = 3 + z give
    the line's angle from the horizontal, 45 deg."""
    y = np.arange(0.0, 12.0, 0.1)
    z = np.array([0.0, 1.0, 2.0])
    m = exit_angle(SimpleNamespace(split=0.0), _rows_field(3.0 + z, y, z), 10.0)
    assert m.points == 3 and m.angle == pytest.approx(math.pi / 4, abs=1e-9)


def test_refraction_ratio_is_mu_sine_over_mu_sine():
    a = MeasuredAngle(angle=0.5, angle_err=0.01, sine=math.sin(0.5), sine_err=0.01 * math.cos(0.5), points=5)
    b = MeasuredAngle(angle=0.3, angle_err=0.02, sine=math.sin(0.3), sine_err=0.02 * math.cos(0.3), points=5)
    r, r_err = RefractionAngles(before=a, after=b, mu_before=0.6, mu_after=0.9, crossing=np.zeros(2)).ratio
    assert r == pytest.approx(0.6 * math.sin(0.5) / (0.9 * math.sin(0.3)), rel=1e-12)
    assert r_err == pytest.approx(r * math.hypot(a.sine_err / a.sine, b.sine_err / b.sine), rel=1e-12)


# a zone rising through the horizontal interface z = 10 mm: y = 5 + 0.5 (z - 10) on both sides
Z_ROWS = np.arange(0.0, 20.01, 0.5)
Y_CELLS = np.arange(-10.0, 20.0, 0.1)
LAYERS = SimpleNamespace(mu_at=lambda y, z: 0.6 if z < 10 else 0.9)


def _residuals(u, scale):
    """An alternating pattern of size ``scale`` orthogonal to 1 and u: it leaves a
    straight-line fit unchanged and adds its own chi^2."""
    p = np.where(np.arange(u.size) % 2, 1.0, -1.0)
    basis = np.column_stack([np.ones_like(u), u])
    p -= basis @ np.linalg.lstsq(basis, p, rcond=None)[0]
    return scale * p / np.abs(p).max()


def test_refraction_angles_along_y_points_crossing_and_chi2_scaled_errors():
    """along="y" (y at each row z): the points 1 ... 9 mm from the interface are used
    (z 1.5 ... 8.5 and 11.5 ... 18.5: 15 per side, by the default skip 1 and reach 8),
    both angles are atan(0.5) from the vertical normal, the lines meet the interface at
    (5, 10); with a scatter of the centres about the lines much larger than their errors,
    the angle errors grow by the root of the reduced chi^2 of each side's fit."""
    line = ((0.0, 10.0), (20.0, 10.0))
    yc = 5.0 + 0.5 * (Z_ROWS - 10.0)
    clean = refraction_angles(LAYERS, _rows_field(yc, Y_CELLS, Z_ROWS), line, along="y")
    for m in (clean.before, clean.after):
        assert m.points == 15 and m.angle == pytest.approx(math.atan(0.5), abs=1e-9)
    assert np.allclose(clean.crossing, [5.0, 10.0], atol=1e-9)
    assert (clean.mu_before, clean.mu_after) == (0.6, 0.9)
    # the same lines with scattered centres (errors 0.01 x 4 = 0.04 mm, scatter 0.4 mm)
    k = [(np.abs(Z_ROWS - 10) > 1) & (np.abs(Z_ROWS - 10) < 9) & (s * (Z_ROWS - 10) > 0) for s in (-1, 1)]
    noisy_c = yc.copy()
    for kk in k:
        noisy_c[kk] += _residuals(Z_ROWS[kk], 0.4)
    noisy = refraction_angles(LAYERS, _rows_field(noisy_c, Y_CELLS, Z_ROWS), line, along="y")
    for kk, m0, m1 in zip(k, (clean.before, clean.after), (noisy.before, noisy.after)):
        chi2 = np.sum((_residuals(Z_ROWS[kk], 0.4) / 0.04) ** 2) / (kk.sum() - 2)
        assert chi2 > 20 and m1.angle == pytest.approx(m0.angle, abs=1e-9)
        assert m1.angle_err == pytest.approx(m0.angle_err * math.sqrt(chi2), rel=1e-6)


def test_interface_angles_of_a_straight_path_across_a_tilted_interface():
    """A straight path z = y - 4 (vertices (-2, -6), (1, -3), (5, 1), (20, 16)) across the
    interface through (0, 0) and (10, 5): it crosses at (8, 4), in its third segment,
    and on both sides runs at acos(1 / sqrt(10)) from the interface normal (-1, 2) / sqrt(5)."""
    path = np.array([[-2.0, -6.0], [1.0, -3.0], [5.0, 1.0], [20.0, 16.0]])
    a = interface_angles(path, line=((0.0, 0.0), (10.0, 5.0)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.theta_before = 0.0
    assert np.allclose(a.crossing, [8.0, 4.0], atol=1e-9)
    want = math.acos(1 / math.sqrt(10))
    assert a.theta_before == pytest.approx(want, abs=1e-9) and a.theta_after == pytest.approx(want, abs=1e-9)


def test_erf_centre_error_floor_of_a_noiseless_field_is_a_twentieth_cell():
    """D_sem ~ 0 (a deterministic field): the centre's error is the grid's quantisation,
    a twentieth of the 0.25 mm cell around the crossing."""
    y = np.arange(0.0, 10.0, 0.25)
    D = np.tile(0.5 * (1 + erf((y - 5.1) / 1.0)), (2, 1))
    ds = make_field(y, np.array([0.5, 1.5]), D, np.full(D.shape, 1e-9), np.full(D.shape, 100))
    assert np.allclose(erf_centre_points(ds)[2], 0.05 * 0.25, rtol=1e-9)


def _exit_rows(offsets):
    """Rows z = 0 ... 9 (1 mm apart) with centres y = 3 + z + offsets (errors 0.04 mm)."""
    z = np.arange(0.0, 10.0, 1.0)
    return _rows_field(3.0 + z + offsets, np.arange(0.0, 20.0, 0.1), z), z


def test_exit_angle_error_grows_with_the_root_of_the_reduced_chi2():
    """The same line with centres scattered by up to 0.4 mm about it (errors 0.04 mm,
    the scatter orthogonal to the line): same angle, its error larger by the root of the
    reduced chi^2 over the 10 - 2 degrees of freedom."""
    scene = SimpleNamespace(split=0.0)
    clean_f, z = _exit_rows(0.0)
    r = _residuals(z, 0.4)
    clean, noisy = exit_angle(scene, clean_f, 19.0), exit_angle(scene, _exit_rows(r)[0], 19.0)
    chi2 = np.sum((r / 0.04) ** 2) / (z.size - 2)
    assert chi2 > 20 and noisy.angle == pytest.approx(clean.angle, abs=1e-9)
    assert noisy.angle_err == pytest.approx(clean.angle_err * math.sqrt(chi2), rel=1e-6)


def _v_columns(y, ramp=4.0, sem=0.01):
    """A closed cell 20 mm wide whose zone's centre is z = |y - 10| (D rising in z)."""
    z = np.arange(0.0, 15.0, 0.05)
    D = np.clip(0.5 + (z[:, None] - np.abs(y - 10.0)[None, :]) / ramp, 0.0, 1.0)
    return make_field(y, z, D, np.full(D.shape, sem), np.full(D.shape, 100))


def test_incidence_angles_use_the_columns_between_0_3_and_0_9_h():
    """h = 10 mm: the columns whose centre lies between 3 and 9 mm (y 1.5 ... 6.5 and
    13.5 ... 18.5 of a 0.5 mm grid: 11 per side), each side at 45 deg from the vertical;
    and exactly 3 columns per side are enough."""
    scene = SimpleNamespace(width=20.0)
    for m in incidence_angles(scene, _v_columns(np.arange(0.0, 20.01, 0.5)), 10.0):
        assert m.points == 11 and m.angle == pytest.approx(math.pi / 4, abs=1e-9)
    for m in incidence_angles(scene, _v_columns(np.array([4.0, 5.0, 6.0, 14.0, 15.0, 16.0])), 10.0):
        assert m.points == 3 and m.angle == pytest.approx(math.pi / 4, abs=1e-9)


def test_refraction_angle_error_is_the_slope_error_times_the_angle_s_derivative():
    """For the line y = 5 + 0.5 (z - 10) read along y (centre errors 0.04 mm, no scatter):
    angle = atan(s) from the vertical, so its error is sigma_s / (1 + s^2), sigma_s the
    weighted fit's slope error; the lines of a zone shifted by 0.4 mm across the
    interface meet it at y = 5 and 5.4, and the crossing is their mean; too few points on
    one side are refused naming the 1-9 mm band."""
    line = ((0.0, 10.0), (20.0, 10.0))
    yc = 5.0 + 0.5 * (Z_ROWS - 10.0)
    r = refraction_angles(LAYERS, _rows_field(yc + 0.4 * (Z_ROWS > 10), Y_CELLS, Z_ROWS), line, along="y")
    k = (np.abs(Z_ROWS - 10) > 1) & (np.abs(Z_ROWS - 10) < 9) & (Z_ROWS < 10)
    A = np.column_stack([np.ones(k.sum()), Z_ROWS[k]]) / 0.04
    sigma_s = math.sqrt(np.linalg.inv(A.T @ A)[1, 1])
    assert r.before.angle_err == pytest.approx(sigma_s / 1.25, rel=1e-6)
    assert np.allclose(r.crossing, [5.2, 10.0], atol=1e-9)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.crossing = None
    short = Z_ROWS <= 12.0
    with pytest.raises(ValueError, match=r"fewer than 3 points of the D = 1/2 line lie 1-9 mm from the interface"):
        refraction_angles(LAYERS, _rows_field(yc[short], Y_CELLS, Z_ROWS[short]), line, along="y")


@pytest.mark.parametrize("tilt", np.linspace(0.2, 1.3, 60)[1:8])
def test_normal_incidence_on_a_tilted_interface_reads_zero(tilt):
    """A zone along the normal of an interface tilted by ``tilt`` rad: both angles are 0
    (the cosine, |d . n| / |d|, can round above 1 and is clipped)."""
    t = np.array([math.cos(tilt), math.sin(tilt)])
    nrm = np.array([-t[1], t[0]])
    y, z = np.arange(0.0, 20.01, 0.25), np.arange(-60.0, 80.0, 0.05)
    zc = 10.0 + (y - 10.0) * nrm[1] / nrm[0]
    D = np.clip(0.5 + (z[:, None] - zc[None, :]) / 4.0, 0.0, 1.0)
    ds = make_field(y, z, D, np.full(D.shape, 0.01), np.full(D.shape, 100))
    r = refraction_angles(SimpleNamespace(mu_at=lambda a, b: 1.0), ds, ((10.0, 10.0), tuple(10.0 + 5 * t)),
                          along="z", reach=5.0)
    assert r.before.angle < 1e-6 and r.after.angle < 1e-6
