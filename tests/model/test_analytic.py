"""The narrow-band model's closed forms (model.analytic)."""

import math

import pytest

from model.analytic import critical_angle, critical_distance_open, critical_thickness_closed, refraction_angle

MU_L, MU_H = 0.4020, 0.6544


# ---------------------------------------------------------------- closed forms
def test_closed_forms_of_the_paper():
    assert math.degrees(critical_angle(1.0, 1.63)) == pytest.approx(37.84, abs=0.005)
    assert critical_thickness_closed(45.0, 1.0, 1.63) == pytest.approx(11.01, abs=0.005)
    assert critical_distance_open(34.0, 1.0, 1.63) == pytest.approx(9.31, abs=0.005)


def test_refraction_angle_and_its_limit():
    bc = critical_angle(MU_L, MU_H)
    # from high to low friction: just below the critical angle the band grazes the interface
    assert refraction_angle(bc - 1e-9, MU_H, MU_L) == pytest.approx(math.pi / 2, abs=1e-3)
    assert refraction_angle(bc + 0.01, MU_L, MU_H) is not None  # low -> high always refracts
    assert refraction_angle(bc + 0.01, MU_H, MU_L) is None
    t = refraction_angle(0.3, MU_L, MU_H)
    assert MU_L * math.sin(0.3) == pytest.approx(MU_H * math.sin(t))


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_closed_forms_reject_bad_friction(bad):
    with pytest.raises(ValueError, match="mu_low"):
        critical_angle(bad, 1.0)
