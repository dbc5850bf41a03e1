"""The variational narrow-band model's closed forms (the paper's formulas).

A shear band is a curve in the (y, z) cross-section; its strength is the integral of
tau = mu * p along it, and the band that forms is the curve of least strength.  The
paper's closed forms for it are here: the refraction of a band at an interface
(Snell's law, the critical angle), the closed cell's critical thickness at uniform
pressure and the open cell's straight-segment estimate of the critical distance.
The numerical solver of the functional for any scene is :mod:`model.narrow_band`; the
closed form and the numerical answer are reported side by side
(:class:`model.narrow_band.CriticalResult`), neither replaces the other.

All angles are in radians, lengths in mm.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "critical_angle",
    "refraction_angle",
    "critical_thickness_closed",
    "critical_distance_open",
]


# ---------------------------------------------------------------- closed forms
def _check_mus(mu_low, mu_high):
    for name, v in (("mu_low", mu_low), ("mu_high", mu_high)):
        if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite friction > 0, got {v!r}")
    if mu_low > mu_high:
        raise ValueError(f"mu_low ({mu_low}) must not exceed mu_high ({mu_high})")


def critical_angle(mu_low, mu_high):
    """Critical angle beta_c (rad, from the interface normal): sin(beta_c) = mu_low / mu_high."""
    _check_mus(mu_low, mu_high)
    return math.asin(min(1.0, mu_low / mu_high))


def refraction_angle(theta_in, mu_in, mu_out):
    """Angle (rad, from the interface normal) of the band after crossing an interface:
    mu_in sin(theta_in) = mu_out sin(theta_out); ``None`` past the critical angle."""
    for name, v in (("mu_in", mu_in), ("mu_out", mu_out)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite friction > 0, got {v!r}")
    s = mu_in * math.sin(theta_in) / mu_out
    if abs(s) > 1.0:
        return None
    return math.asin(s)


def critical_thickness_closed(width, mu_low, mu_high):
    """Closed cell, uniform pressure: h_c = (W/2) sqrt((mu_h - mu_l)/(mu_h + mu_l)), mm."""
    _check_mus(mu_low, mu_high)
    if not (math.isfinite(width) and width > 0):
        raise ValueError(f"width must be > 0 mm, got {width!r}")
    return 0.5 * width * math.sqrt((mu_high - mu_low) / (mu_high + mu_low))


def critical_distance_open(height, mu_low, mu_high):
    """Open cell, the paper's straight-segment estimate
    y_c = H (sqrt(r^2 - 1) - sqrt(r^2 - r)), r = mu_h / mu_l, mm."""
    _check_mus(mu_low, mu_high)
    if not (math.isfinite(height) and height > 0):
        raise ValueError(f"height must be > 0 mm, got {height!r}")
    r = mu_high / mu_low
    return height * (math.sqrt(r * r - 1.0) - math.sqrt(r * r - r))
