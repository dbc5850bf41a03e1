"""Tests of the synthetic MRI renderer (data_synthetic.mri)."""

import numpy as np
import pytest

from data_synthetic.mri import add_rician_noise, blurred_disc_profile, draw_tracers, slab_profile


# ---------------------------------------------------------------- low-level rendering

def test_draw_tracers_matches_quadrature_reference():
    r0, c0, R, s = 30.3, 20.7, 2.4, 0.6
    img = draw_tracers((64, 64), [r0], [c0], R, 100.0, psf_sigma_px=s)
    yy, xx = np.mgrid[25:36, 15:26]
    ref = 100.0 * blurred_disc_profile(np.hypot(yy - r0, xx - c0).ravel(), R, s).reshape(yy.shape)
    # tabulated + bilinear interpolation on a 0.01 px grid: error << 1e-3 of the amplitude
    assert np.abs(img[25:36, 15:26] - ref).max() < 2e-3 * 100.0
    # centre value of a blurred disc: 1 - exp(-R^2 / 2 s^2)
    assert blurred_disc_profile([0.0], R, s)[0] == pytest.approx(1 - np.exp(-R**2 / (2 * s**2)), rel=1e-6)


@pytest.mark.parametrize("sigma, over", [(0.6, 1), (0.0, 8), (1.0, 3)])
def test_draw_tracers_integral_and_centroid(sigma, over):
    r0, c0, R, A = 31.27, 18.61, 2.4, 50.0
    img = draw_tracers((64, 64), [r0], [c0], R, A, psf_sigma_px=sigma, oversample=over)
    yy, xx = np.mgrid[:64, :64]
    tot = img.sum()
    # integral = A * disc area (PSF has unit integral); sharp disc: coverage error ~ perimeter / over^2
    tol = 2e-4 if sigma > 0 else 0.02
    assert tot == pytest.approx(A * np.pi * R**2, rel=tol)
    cy, cx = (img * yy).sum() / tot, (img * xx).sum() / tot
    ctol = 2e-3 if sigma > 0 else 0.03
    assert abs(cy - r0) < ctol and abs(cx - c0) < ctol


def test_draw_tracers_additive_and_clipped_at_edges():
    a = draw_tracers((40, 50), [10.2, 25.0], [12.0, 30.5], [2.0, 1.5], [1.0, 2.0])
    b = draw_tracers((40, 50), [10.2], [12.0], 2.0, 1.0)
    draw_tracers((40, 50), [25.0], [30.5], 1.5, 2.0, out=b)
    assert np.allclose(a, b, atol=1e-6)
    # a disc half outside the image keeps the inside half
    e = draw_tracers((40, 50), [20.0], [0.0], 2.0, 1.0)
    assert e.sum() == pytest.approx(0.5 * np.pi * 4.0 + e[:, 0].sum() * 0.5, rel=0.02)
    assert draw_tracers((8, 8), [], [], 2.0, 1.0).sum() == 0
    with pytest.raises(ValueError, match="radius_px"):
        draw_tracers((8, 8), [1], [1], -1.0, 1.0)


def test_rician_noise_statistics():
    rng = np.random.default_rng(1)
    sigma = 3.0
    bg = add_rician_noise(np.zeros((400, 400)), sigma, rng)
    assert bg.dtype == np.float32
    # Rayleigh background: mean sigma sqrt(pi/2), mean of squares 2 sigma^2 (n = 160000: 0.5 % error)
    assert bg.mean() == pytest.approx(sigma * np.sqrt(np.pi / 2), rel=0.01)
    assert np.mean(bg.astype(float) ** 2) == pytest.approx(2 * sigma**2, rel=0.01)
    hi = add_rician_noise(np.full((400, 400), 60.0), sigma, rng)
    # at high SNR, Rician ~ Gaussian(A + sigma^2/(2A), sigma)
    assert hi.mean() == pytest.approx(60.0 + sigma**2 / 120.0, abs=0.03)
    assert hi.std() == pytest.approx(sigma, rel=0.01)


def test_slab_profile_partial_volume():
    r, t = 0.375, 0.8
    dz = np.linspace(0.0, 1.2, 121)
    fill, rad = slab_profile(dz, r, t)
    # centred sphere inside the slab fills 2r/t, radius r
    assert fill[0] == pytest.approx(2 * r / t) and rad[0] == pytest.approx(r)
    assert np.all(np.diff(fill) <= 1e-12) and np.all(np.diff(rad) <= 1e-12)
    # strictly decreasing once the sphere sticks out of the slab (|dz| > t/2 - r) until it misses it
    part = (dz > t / 2 - r) & (dz < t / 2 + r)
    assert np.all(np.diff(fill[part]) < 0)
    assert np.all(fill[dz >= t / 2 + r] == 0) and np.all(rad[dz >= t / 2 + r] == 0)
    # half-way out: the slab edge through the centre -> fill r/t, radius r
    f, q = slab_profile(t / 2, r, t)
    assert f == pytest.approx(r / t) and q == pytest.approx(r)
