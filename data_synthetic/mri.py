"""Synthetic MRI scans of a sheared cell, with ground truth.

The scanner sees poppy-seed tracers (spheres of diameter ~0.75 mm) in horizontal
slices.  Each slice is an (x, y) image at a height ``slice_z`` with a slab
thickness ``t``; a seed whose centre sits ``dz`` above the slice centre shows up as
a bright disc whose

* brightness is the fraction of the slab thickness the seed fills along its axis
  (partial volume), and
* radius is that of the seed's largest horizontal cross-section inside the slab
  (the full radius while the seed's centre is in the slab, the chord
  ``sqrt(r**2 - dz_edge**2)`` beyond);

the disc is blurred by a Gaussian in-plane point-spread function, sampled at the
pixel centres, and Rician noise (magnitude of a complex Gaussian) is added.

Low-level building blocks (used by the tracer-location tests too):
:func:`draw_tracers`, :func:`add_rician_noise`, :func:`slab_profile`.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "draw_tracers",
    "add_rician_noise",
    "slab_profile",
    "blurred_disc_profile",
]


# --------------------------------------------------------------------------------------
# Low-level rendering
# --------------------------------------------------------------------------------------


def blurred_disc_profile(rho, radius, psf_sigma):
    """Radial profile of a uniform unit disc convolved with a unit-integral 2-D Gaussian.

    Slow reference (adaptive quadrature per value); :func:`draw_tracers` uses a
    tabulated version.

    Parameters
    ----------
    rho : array_like
        Distance from the disc centre (any length unit, same as ``radius``).
    radius : float
        Disc radius.
    psf_sigma : float
        Gaussian standard deviation; 0 gives the sharp disc (1 inside, 0 outside,
        0.5 on the edge).

    Returns
    -------
    numpy.ndarray
        Values in [0, 1]; the centre value is ``1 - exp(-radius**2 / (2 psf_sigma**2))``.
    """
    from scipy import integrate
    from scipy.special import i0e

    rho = np.atleast_1d(np.asarray(rho, dtype=float))
    if psf_sigma <= 0:
        return np.where(rho < radius, 1.0, np.where(rho == radius, 0.5, 0.0))
    s2 = psf_sigma * psf_sigma
    out = np.empty_like(rho)
    for i, p in enumerate(rho.ravel()):
        f = lambda r: r / s2 * np.exp(-((r - p) ** 2) / (2 * s2)) * i0e(r * p / s2)  # noqa: E731
        pts = [p] if 0 < p < radius else None
        out.ravel()[i] = integrate.quad(f, 0.0, radius, points=pts, limit=200)[0]
    return out


def _profile_table(r_max, psf_sigma, dr=0.01):
    """Tabulate the blurred-disc profile f(rho; R) for R, rho on a grid of step ``dr`` (px).

    Returns (R_grid, rho_grid, table[R, rho]) with table = integral over the disc
    radius by the cumulative trapezoid rule of df/dR = (R/s^2) exp(-(R^2+rho^2)/2s^2) I0(R rho/s^2).
    """
    from scipy.special import i0e

    s = float(psf_sigma)
    n_r = int(np.ceil(r_max / dr)) + 2
    R = np.arange(n_r) * dr
    rho_max = r_max + 6.0 * s + 2.0
    rho = np.arange(int(np.ceil(rho_max / dr)) + 2) * dr
    s2 = s * s
    # fine integration grid (5x finer than the output R grid) for accuracy
    k = 5
    Rf = np.arange((n_r - 1) * k + 1) * (dr / k)
    g = (Rf[:, None] / s2) * np.exp(-((Rf[:, None] - rho[None, :]) ** 2) / (2 * s2)) * i0e(
        Rf[:, None] * rho[None, :] / s2
    )
    cum = np.concatenate(
        [np.zeros((1, rho.size)), np.cumsum(0.5 * (g[1:] + g[:-1]) * (dr / k), axis=0)]
    )
    return R, rho, cum[::k]


def draw_tracers(
    shape,
    rows_px,
    cols_px,
    radius_px,
    amplitude,
    *,
    psf_sigma_px=0.6,
    oversample=1,
    out=None,
):
    """Render bright discs blurred by a Gaussian point-spread function, sub-pixel accurately.

    Each disc (uniform brightness ``amplitude`` inside ``radius_px``) is convolved
    with a unit-integral Gaussian of standard deviation ``psf_sigma_px`` and the
    result is sampled at pixel centres (``oversample=1``) or averaged over an
    ``oversample x oversample`` grid of points inside each pixel (a box detector).
    The blurred profile is tabulated once per call (radius grid 0.01 px) and
    interpolated bilinearly, so the centroid of a rendered disc is exact to
    about 1e-3 px.  Pixel centres are at integer (row, col); discs add.

    Parameters
    ----------
    shape : tuple of int
        Image shape (rows, cols).
    rows_px, cols_px : array_like, shape (n,)
        Disc centres, pixels (row = y, col = x; pixel centres at integers).
    radius_px : float or array_like, shape (n,)
        Disc radii, pixels (0 draws nothing).
    amplitude : float or array_like, shape (n,)
        Brightness of a disc region much larger than the PSF (image units).
    psf_sigma_px : float
        In-plane PSF standard deviation, pixels (0: sharp discs; then use
        ``oversample >= 4`` for partial-pixel coverage).
    oversample : int
        Sub-samples per pixel along each axis (1 = point sampling).
    out : numpy.ndarray, optional
        float32 image of ``shape`` to add onto (default: a new image of zeros).

    Returns
    -------
    numpy.ndarray
        float32 image of ``shape``.
    """
    shape = tuple(int(s) for s in shape)
    if len(shape) != 2 or min(shape) < 1:
        raise ValueError(f"draw_tracers: shape must be (rows, cols) > 0, got {shape}")
    rows = np.atleast_1d(np.asarray(rows_px, dtype=float))
    cols = np.atleast_1d(np.asarray(cols_px, dtype=float))
    n = rows.size
    if cols.size != n:
        raise ValueError("draw_tracers: rows_px and cols_px must have the same length")
    rad = np.broadcast_to(np.asarray(radius_px, dtype=float), (n,)).copy()
    amp = np.broadcast_to(np.asarray(amplitude, dtype=float), (n,)).copy()
    if np.any(rad < 0) or not np.all(np.isfinite(rad)):
        raise ValueError("draw_tracers: radius_px must be finite and >= 0")
    oversample = int(oversample)
    if oversample < 1:
        raise ValueError(f"draw_tracers: oversample must be >= 1, got {oversample}")
    if psf_sigma_px < 0:
        raise ValueError(f"draw_tracers: psf_sigma_px must be >= 0, got {psf_sigma_px}")
    img = np.zeros(shape, dtype=np.float32) if out is None else out
    if img.shape != shape or img.dtype != np.float32:
        raise ValueError("draw_tracers: out must be a float32 array of the given shape")
    keep = (rad > 0) & (amp != 0) & np.isfinite(rows) & np.isfinite(cols)
    if not keep.any():
        return img
    rows, cols, rad, amp = rows[keep], cols[keep], rad[keep], amp[keep]
    r_max = float(rad.max())
    sharp = psf_sigma_px < 0.05
    reach = r_max + (0.0 if sharp else 4.0 * psf_sigma_px) + 1.0
    half = int(np.ceil(reach))
    off = np.arange(-half, half + 1)
    # sub-sample offsets within a pixel
    sub = (np.arange(oversample) + 0.5) / oversample - 0.5
    if not sharp:
        R, rho_g, table = _profile_table(r_max, psf_sigma_px)
        dR = R[1] - R[0]
        drho = rho_g[1] - rho_g[0]
        # table index along R for each disc (bilinear: weights along R)
        fr = np.clip(rad / dR, 0, R.size - 1.000001)
        ir = np.floor(fr).astype(np.int64)
        wr = fr - ir
    r0 = np.rint(rows).astype(np.int64)
    c0 = np.rint(cols).astype(np.int64)
    H, W = shape
    # process in chunks to bound memory
    chunk = max(1, 200000 // (off.size * off.size * oversample * oversample))
    flat = img.reshape(-1)
    for s in range(0, rows.size, chunk):
        sl = slice(s, s + chunk)
        pr = r0[sl, None, None] + off[None, :, None]  # (m, k, 1)
        pc = c0[sl, None, None] + off[None, None, :]  # (m, 1, k)
        acc = np.zeros((pr.shape[0], off.size, off.size))
        for su in sub:
            for sv in sub:
                dy = pr + su - rows[sl, None, None]
                dx = pc + sv - cols[sl, None, None]
                rho = np.sqrt(dy * dy + dx * dx)
                if sharp:
                    acc += rho < rad[sl, None, None]
                else:
                    fq = np.minimum(rho / drho, rho_g.size - 1.000001)
                    iq = np.floor(fq).astype(np.int64)
                    wq = fq - iq
                    irr = ir[sl, None, None]
                    wrr = wr[sl, None, None]
                    t00 = table[irr, iq]
                    t01 = table[irr, iq + 1]
                    t10 = table[irr + 1, iq]
                    t11 = table[irr + 1, iq + 1]
                    acc += (1 - wrr) * ((1 - wq) * t00 + wq * t01) + wrr * ((1 - wq) * t10 + wq * t11)
        acc *= amp[sl, None, None] / (oversample * oversample)
        prb = np.broadcast_to(pr, acc.shape)
        pcb = np.broadcast_to(pc, acc.shape)
        inside = (prb >= 0) & (prb < H) & (pcb >= 0) & (pcb < W)
        idx = prb[inside] * W + pcb[inside]
        flat += np.bincount(idx, weights=acc[inside], minlength=H * W).astype(np.float32)
    return img


def add_rician_noise(image, sigma, rng):
    """Magnitude of the image plus complex Gaussian noise: ``|image + sigma (n1 + i n2)|``.

    Parameters
    ----------
    image : array_like
        Noise-free magnitude image (>= 0), any shape.
    sigma : float
        Standard deviation of each of the real and imaginary noise parts (image
        units).  In the background the result is Rayleigh distributed with mean
        ``sigma * sqrt(pi / 2)`` and ``mean(M**2) = 2 sigma**2``.
    rng : numpy.random.Generator
        Random source (``np.random.default_rng(seed)``).

    Returns
    -------
    numpy.ndarray
        float32 array of the image's shape.
    """
    if sigma < 0 or not np.isfinite(sigma):
        raise ValueError(f"add_rician_noise: sigma must be finite and >= 0, got {sigma}")
    a = np.asarray(image, dtype=np.float32)
    if sigma == 0:
        return np.abs(a).astype(np.float32)
    re = a + rng.standard_normal(a.shape, dtype=np.float32) * np.float32(sigma)
    im = rng.standard_normal(a.shape, dtype=np.float32) * np.float32(sigma)
    return np.hypot(re, im).astype(np.float32)


def slab_profile(dz, radius, thickness):
    """Partial-volume disc of a sphere seen by a slab: brightness fraction and disc radius.

    Parameters
    ----------
    dz : array_like
        Sphere centre height minus slab centre height, mm.
    radius : float or array_like
        Sphere radius, mm.
    thickness : float
        Slab (slice) thickness, mm.

    Returns
    -------
    fill : numpy.ndarray
        Length of the sphere's vertical diameter inside the slab divided by the slab
        thickness (0..min(1, 2 radius / thickness)): the brightness of the disc centre
        relative to a fully filled voxel.
    disc_radius : numpy.ndarray
        Radius of the sphere's largest horizontal cross-section inside the slab, mm:
        ``radius`` while the sphere's centre is inside the slab, else
        ``sqrt(radius**2 - (|dz| - thickness/2)**2)``; zero where the sphere misses
        the slab.  Both ``fill`` and ``disc_radius`` are non-increasing in ``|dz|``
        (``fill`` strictly decreasing once the slab no longer holds the whole sphere).
    """
    dz = np.asarray(dz, dtype=float)
    r = np.asarray(radius, dtype=float)
    h = 0.5 * float(thickness)
    # overlap interval in the sphere's frame (centre at 0): [a, b]
    a = np.maximum(-r, -dz - h)
    b = np.minimum(r, -dz + h)
    L = np.maximum(b - a, 0.0)
    fill = L / float(thickness)
    edge = np.maximum(np.abs(dz) - h, 0.0)
    disc = np.where(L > 0, np.sqrt(np.maximum(r * r - edge * edge, 0.0)), 0.0)
    return fill, disc
