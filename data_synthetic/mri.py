"""Synthetic MRI scans of a sheared cell, with ground truth.

The scanner sees poppy-seed tracers in horizontal slices.  Each slice is an (x, y)
image at a height ``slice_z`` with a slab thickness ``t``.  The seeds are drawn as a
scanner sees them (:class:`Acquisition` holds every parameter with its default):

* triaxial ellipsoids (:func:`seed_shapes`: volume-equivalent diameter 0.75 +- 0.06 mm,
  longest / shortest axis 1 .. 1.5, uniformly random 3-D orientations) whose signal
  varies from seed to seed (oil content, 15 %);
* the image of a slab is the length of seed material along z inside the slab divided
  by ``t`` (partial volume, exact for any tilt), evaluated on a grid 3x finer than the
  pixels (:func:`draw_seeds`);
* its spectrum is cut to the acquisition matrix (k-space truncation: Gibbs ringing)
  and multiplied by a Gaussian in-plane point-spread function;
* a smooth receive-coil sensitivity (:class:`CoilProfile`, within +-30 %) multiplies
  the image, and Rician noise (magnitude of a complex Gaussian) is added.

The truth of a seed is the centroid of its volume.  ``Acquisition.ideal()`` gives the
renderer before issue 12 (spheres, one signal, no coil, no ringing).

Low-level building blocks (used by the tracer-location tests too):
:func:`draw_seeds`, :func:`draw_tracers` (blurred discs), :func:`add_rician_noise`,
:func:`slab_profile`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

    from granmri.io import ScanSeries

__all__ = [
    "RenderedSeries",
    "draw_tracers",
    "add_rician_noise",
    "slab_profile",
    "blurred_disc_profile",
    "SeedShapes",
    "seed_shapes",
    "CoilProfile",
    "draw_seeds",
    "Acquisition",
    "field_sampler",
    "place_tracers",
    "render_series",
    "true_tracks",
    "make_dataset",
    "widened_field",
    "transient_field",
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


@lru_cache(maxsize=16)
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
    table = cum[::k].copy()
    for a in (R, rho, table):
        a.setflags(write=False)
    return R, rho, table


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
    reach = r_max + (0.0 if sharp else 3.5 * psf_sigma_px) + 1.0
    half = int(np.ceil(reach))
    off = np.arange(-half, half + 1)
    # sub-sample offsets within a pixel
    sub = (np.arange(oversample) + 0.5) / oversample - 0.5
    if not sharp:
        # tabulate up to r_max rounded up to 0.5 px so that calls share a cached table
        # (grid step 0.01 px up to radius 5 px, coarser beyond so big discs stay cheap)
        r_tab = float(np.ceil(r_max * 2 + 1e-9) / 2)
        R, rho_g, table = _profile_table(r_tab, float(psf_sigma_px), dr=0.01 * max(1.0, r_tab / 5.0))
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


def slab_profile(dz, diameter, thickness):
    """Partial-volume disc of a sphere seen by a slab: brightness fraction and disc radius.

    Parameters
    ----------
    dz : array_like
        Sphere centre height minus slab centre height, mm.
    diameter : float or array_like
        Sphere diameter, mm (as in :func:`granmri.tracers.slab_mass_model`).
    thickness : float
        Slab (slice) thickness, mm.

    Returns
    -------
    fill : numpy.ndarray
        Length of the sphere's vertical diameter inside the slab divided by the slab
        thickness (0..min(1, diameter / thickness)): the brightness of the disc centre
        relative to a fully filled voxel.
    disc_radius : numpy.ndarray
        Radius of the sphere's largest horizontal cross-section inside the slab, mm:
        the sphere's radius ``r = diameter / 2`` while its centre is inside the slab,
        else ``sqrt(r**2 - (|dz| - thickness/2)**2)``; zero where the sphere misses
        the slab.  Both ``fill`` and ``disc_radius`` are non-increasing in ``|dz|``
        (``fill`` strictly decreasing once the slab no longer holds the whole sphere).
    """
    dz = np.asarray(dz, dtype=float)
    r = 0.5 * np.asarray(diameter, dtype=float)
    h = 0.5 * float(thickness)
    # overlap interval in the sphere's frame (centre at 0): [a, b]
    a = np.maximum(-r, -dz - h)
    b = np.minimum(r, -dz + h)
    L = np.maximum(b - a, 0.0)
    fill = L / float(thickness)
    edge = np.maximum(np.abs(dz) - h, 0.0)
    disc = np.where(L > 0, np.sqrt(np.maximum(r * r - edge * edge, 0.0)), 0.0)
    return fill, disc


# --------------------------------------------------------------------------------------
# Seeds as a scanner sees them: ellipsoids in a slab, k-space, coil
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SeedShapes:
    """The shape, orientation and signal of every seed (:func:`seed_shapes`).

    Attributes
    ----------
    diameter : numpy.ndarray, shape (n,)
        Volume-equivalent diameter, mm (the diameter of the sphere of the same volume).
    axes : numpy.ndarray, shape (n, 3)
        Semi-axes of the ellipsoid, mm, longest first.
    rotation : numpy.ndarray, shape (n, 3, 3)
        Rotation from the seed's body frame to the cell frame: column ``i`` is the
        direction of semi-axis ``axes[:, i]`` in cell (x, y, z) coordinates.
    amplitude : numpy.ndarray, shape (n,)
        Image value of a voxel filled by this seed's material, scanner units (the
        acquisition's ``signal`` times the seed's oil content, mean 1).
    """

    diameter: np.ndarray
    axes: np.ndarray
    rotation: np.ndarray
    amplitude: np.ndarray

    def subset(self, index):
        """The seeds ``index`` (an index array or boolean mask)."""
        return SeedShapes(self.diameter[index], self.axes[index], self.rotation[index], self.amplitude[index])

    @cached_property
    def inverse_form(self) -> np.ndarray:
        """``R diag(axes**2) R^T`` (n, 3, 3), mm^2: the seed is ``d^T inv(form) d <= 1``;
        the square root of its diagonal is the seed's half extent along x, y, z."""
        return (self.rotation * (self.axes**2)[:, None, :]) @ np.swapaxes(self.rotation, 1, 2)

    @cached_property
    def form(self) -> np.ndarray:
        """``R diag(axes**-2) R^T`` (n, 3, 3), mm^-2: points ``d`` (mm from the centre)
        with ``d^T form d <= 1`` are inside the seed."""
        return (self.rotation * (self.axes**-2.0)[:, None, :]) @ np.swapaxes(self.rotation, 1, 2)

    @cached_property
    def half_extent(self) -> np.ndarray:
        """Half the seed's extent along x, y and z (n, 3), mm."""
        return np.sqrt(np.einsum("nii->ni", self.inverse_form))

    @property
    def aspect(self) -> np.ndarray:
        """Longest over shortest axis (n,)."""
        return self.axes[:, 0] / self.axes[:, 2]

    @property
    def volume(self) -> np.ndarray:
        """Seed volume (n,), mm^3."""
        return 4.0 / 3.0 * np.pi * np.prod(self.axes, axis=1)


def _random_rotations(n, rng):
    """Uniformly distributed 3-D rotations (n, 3, 3): normalised Gaussian quaternions."""
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def seed_shapes(n, rng, *, diameter=0.75, diameter_sd=0.06, aspect_max=1.5, signal=1000.0, signal_sd=0.15):
    """Random poppy seeds: triaxial ellipsoids of random size, elongation, orientation and oil content.

    The volume-equivalent diameter is normal (``diameter``, ``diameter_sd``; at least
    0.2 ``diameter``); the ratio of the longest to the shortest axis is uniform on
    [1, ``aspect_max``] and the middle axis uniform between them; the orientation is
    uniform over all 3-D rotations; the signal of seed material is log-normal with
    mean ``signal`` and relative standard deviation ``signal_sd``.

    Parameters
    ----------
    n : int
        Number of seeds.
    rng : numpy.random.Generator
    diameter, diameter_sd : float
        Mean and standard deviation of the volume-equivalent diameter, mm.
    aspect_max : float
        Largest ratio of the longest to the shortest axis (>= 1; 1: spheres).
    signal : float
        Mean image value of a voxel filled by seed material, scanner units.
    signal_sd : float
        Relative standard deviation of that value between seeds (oil content).

    Returns
    -------
    SeedShapes
    """
    n = int(n)
    if aspect_max < 1:
        raise ValueError(f"seed_shapes: aspect_max must be >= 1, got {aspect_max}")
    diam = np.clip(diameter + diameter_sd * rng.standard_normal(n), 0.2 * diameter, None)
    alpha = 1.0 + (aspect_max - 1.0) * rng.random(n)
    beta = 1.0 + (alpha - 1.0) * rng.random(n)
    c = 0.5 * diam / np.cbrt(alpha * beta)
    axes = np.column_stack([alpha * c, beta * c, c])
    rot = _random_rotations(n, rng)
    s = np.sqrt(np.log1p(signal_sd**2))
    amp = signal * np.exp(s * rng.standard_normal(n) - 0.5 * s * s)
    return SeedShapes(diameter=diam, axes=axes, rotation=rot, amplitude=amp)


@dataclass(frozen=True, eq=False)
class CoilProfile:
    """A smooth receive-coil sensitivity over a box of the cell frame.

    ``S(x, y, z) = 1 + sum c_ijl cos(pi i X) cos(pi j Y) cos(pi l Z)`` with ``X, Y, Z``
    the coordinates scaled to 0..1 over the box (clamped outside it) and
    ``i, j, l = 0, 1, 2`` (not all 0): variations on the scale of the field of view.

    Attributes
    ----------
    lo, hi : numpy.ndarray, shape (3,)
        Box corners (x, y, z), mm.
    coefficients : numpy.ndarray, shape (3, 3, 3)
        ``c_ijl`` (``c_000 = 0``).
    """

    lo: np.ndarray
    hi: np.ndarray
    coefficients: np.ndarray

    @classmethod
    def random(cls, lo, hi, variation, rng):
        """Random smooth coil profile whose largest deviation from 1 over the box is ``variation``.

        Coefficients are normal with standard deviation ``1 / (1 + i + j + l)``,
        then scaled so that ``max |S - 1|`` on a 17^3 grid over the box (within ~1 %
        of the true maximum) equals ``variation``.

        Parameters
        ----------
        lo, hi : array_like, shape (3,)
            Box corners (x, y, z), mm.
        variation : float
            Largest relative deviation of the sensitivity from 1 (0.3: 0.7 .. 1.3).
        rng : numpy.random.Generator
        """
        lo = np.asarray(lo, float)
        hi = np.asarray(hi, float)
        if not np.all(hi >= lo):
            raise ValueError(f"CoilProfile.random: box hi {hi} must be >= lo {lo}")
        if not (0 <= variation < 1):
            raise ValueError(f"CoilProfile.random: variation must be in [0, 1), got {variation}")
        i = np.arange(3)
        order = i[:, None, None] + i[None, :, None] + i[None, None, :]
        c = rng.standard_normal((3, 3, 3)) / (1.0 + order)
        c[0, 0, 0] = 0.0
        prof = cls(lo, hi, c)
        g = np.linspace(0, 1, 17)
        X = lo[:, None] + (hi - lo)[:, None] * g[None, :]
        dev = np.abs(prof.grid(X[0], X[1], X[2]) - 1.0).max()
        scale = variation / dev if dev > 0 else 0.0
        return cls(lo, hi, c * scale)

    def _basis(self, v, axis):
        span = self.hi[axis] - self.lo[axis]
        u = np.clip((np.asarray(v, float) - self.lo[axis]) / (span if span > 0 else 1.0), 0.0, 1.0)
        return np.cos(np.pi * np.arange(3)[:, None] * u.reshape(1, -1))  # (3, m)

    def __call__(self, x, y, z):
        """Sensitivity at points (arrays of mm, broadcast together)."""
        x, y, z = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float), np.asarray(z, float))
        bx, by, bz = self._basis(x, 0), self._basis(y, 1), self._basis(z, 2)
        return (1.0 + np.einsum("ijl,im,jm,lm->m", self.coefficients, bx, by, bz, optimize=True)).reshape(x.shape)

    def grid(self, x, y, z):
        """Sensitivity on the grid ``x`` x ``y`` x ``z`` (1-D arrays, mm): array (z, y, x)."""
        bx, by, bz = self._basis(x, 0), self._basis(y, 1), self._basis(z, 2)
        czy = np.einsum("ijl,jb,lc->icb", self.coefficients, by, bz, optimize=True)  # (3, z, y)
        return 1.0 + np.tensordot(czy, bx, axes=([0], [0]))  # (z, y, x)


def _odd(n):
    return int(n) + (1 - int(n) % 2)


def draw_seeds(shape, rows_px, cols_px, dz, seeds, *, pixel_size, thickness, psf_sigma_px=0.38, k_space=True,
               oversample=3, pad_px=8, engine="numba"):
    """Noise-free image of ellipsoidal seeds in one slab, with the scanner's point-spread function.

    The object is the seed material's length along z inside the slab (thickness
    ``thickness``) divided by the thickness, times the seed's ``amplitude`` (a voxel
    filled with seed material has the value ``amplitude``); it is evaluated
    exactly (the chord of the ellipsoid through the slab) at the centres of a grid
    ``oversample`` times finer than the pixels.  ``k_space=True``: the fine image's
    spectrum is cut to the acquisition matrix (frequencies below the pixels' Nyquist
    frequency: k-space truncation, hence Gibbs ringing beside edges and negative
    lobes) and multiplied by a Gaussian of standard deviation ``psf_sigma_px`` in
    the image plane (filtering / T2* blur); ``k_space=False``: only the Gaussian,
    then sampled at the pixel centres (no ringing).  The image is padded by
    ``pad_px`` on each side before the Fourier transform (no wrap-around).

    Parameters
    ----------
    shape : tuple of int
        Image shape (rows, cols); rows are y, columns x (pixel centres at integers).
    rows_px, cols_px : array_like, shape (n,)
        Seed centres (the centroids of their volumes), pixels.
    dz : array_like, shape (n,)
        Seed centre height minus slab centre height, mm.
    seeds : SeedShapes
        Shapes, orientations and amplitudes of the ``n`` seeds.
    pixel_size : float
        mm per pixel (isotropic).
    thickness : float
        Slab thickness, mm.
    psf_sigma_px : float
        Gaussian in-plane PSF standard deviation, pixels.
    k_space : bool
        Truncate k-space to the acquisition matrix (Gibbs ringing).
    oversample : int
        Fine-grid points per pixel along each axis (3: pixel values within 1.5 % of the
        seed's peak and masses within 1 % of the converged image, centroids within 0.02 px).
    pad_px : int
        Padding against wrap-around of the Fourier transform, pixels.
    engine : {"numba", "numpy"}
        The chord deposit: the numba kernel or its slow numpy reference.

    Returns
    -------
    numpy.ndarray
        float32 image of ``shape`` (negative values where the ringing undershoots).
    """
    import scipy.fft as sfft

    shape = tuple(int(s) for s in shape)
    if len(shape) != 2 or min(shape) < 1:
        raise ValueError(f"draw_seeds: shape must be (rows, cols) > 0, got {shape}")
    q = int(oversample)
    if q < 1:
        raise ValueError(f"draw_seeds: oversample must be >= 1, got {oversample}")
    if psf_sigma_px < 0 or thickness <= 0 or pixel_size <= 0:
        raise ValueError("draw_seeds: psf_sigma_px must be >= 0, thickness and pixel_size > 0")
    rows = np.atleast_1d(np.asarray(rows_px, float))
    cols = np.atleast_1d(np.asarray(cols_px, float))
    dz = np.atleast_1d(np.asarray(dz, float))
    n = rows.size
    if cols.size != n or dz.size != n or seeds.axes.shape[0] != n:
        raise ValueError(f"draw_seeds: rows_px, cols_px, dz and seeds must have the same length ({n})")
    H, W = shape
    Mr, Mc = _odd(H + 2 * pad_px), _odd(W + 2 * pad_px)
    pr, pc = pad_px, pad_px  # coarse pixels before the image in the padded matrix
    Qr, Qc = q * Mr, q * Mc
    fine = np.zeros((Qr, Qc), dtype=np.float32)
    form = seeds.form
    ext = seeds.half_extent
    h = 0.5 * float(thickness)
    fpx = pixel_size / q
    # seeds that reach the slab and the padded grid
    hx, hy = ext[:, 0] / pixel_size, ext[:, 1] / pixel_size
    keep = ((np.abs(dz) < ext[:, 2] + h) & (rows + pr + hy > -1) & (rows + pr - hy < Mr)
            & (cols + pc + hx > -1) & (cols + pc - hx < Mc) & (seeds.amplitude != 0))
    if keep.any():
        idx = np.nonzero(keep)[0]
        args = (q * (rows[idx] + pr), q * (cols[idx] + pc), dz[idx], np.ascontiguousarray(form[idx]),
                seeds.amplitude[idx] / float(thickness), h, fpx,
                np.ceil(hy[idx] * q).astype(np.int64) + 1, np.ceil(hx[idx] * q).astype(np.int64) + 1)
        if engine == "numba":
            from data_synthetic._kernels import deposit_seeds

            deposit_seeds(fine, *args)
        elif engine == "numpy":
            _deposit_seeds_numpy(fine, *args)
        else:
            raise ValueError(f"draw_seeds: engine must be 'numba' or 'numpy', got {engine!r}")
    if not fine.any():
        return np.zeros(shape, np.float32)
    spec = sfft.rfft2(fine)
    s2 = 2.0 * np.pi**2 * float(psf_sigma_px) ** 2
    if k_space:
        kr = np.r_[0:(Mr + 1) // 2, -(Mr - 1) // 2:0]  # cycles per padded matrix
        kc = np.arange((Mc + 1) // 2)
        sub = spec[np.r_[0:(Mr + 1) // 2, Qr - (Mr - 1) // 2:Qr], : kc.size]
        gain = np.exp(-s2 * ((kr / Mr)[:, None] ** 2 + (kc / Mc)[None, :] ** 2)) / (q * q)
        img = sfft.irfft2(sub * gain, s=(Mr, Mc))
    else:
        kr = sfft.fftfreq(Qr) * q  # cycles per coarse pixel
        kc = sfft.rfftfreq(Qc) * q
        img = sfft.irfft2(spec * np.exp(-s2 * (kr[:, None] ** 2 + kc[None, :] ** 2)), s=(Qr, Qc))[::q, ::q]
    return np.ascontiguousarray(img[pr:pr + H, pc:pc + W], dtype=np.float32)


def _deposit_seeds_numpy(fine, fr, fc, dz, form, weight, h, fpx, hr, hc):
    """Slow reference of :func:`data_synthetic._kernels.deposit_seeds` (same arguments)."""
    Qr, Qc = fine.shape
    for i in range(fr.size):
        u = np.rint(fr[i]).astype(np.int64) + np.arange(-hr[i], hr[i] + 1)
        v = np.rint(fc[i]).astype(np.int64) + np.arange(-hc[i], hc[i] + 1)
        u, v = u[(u >= 0) & (u < Qr)], v[(v >= 0) & (v < Qc)]
        dy = ((u - fr[i]) * fpx)[:, None]
        dx = ((v - fc[i]) * fpx)[None, :]
        F = form[i]
        b = F[0, 2] * dx + F[1, 2] * dy
        c = F[0, 0] * dx * dx + 2 * F[0, 1] * dx * dy + F[1, 1] * dy * dy - 1.0
        disc = b * b - F[2, 2] * c
        root = np.sqrt(np.maximum(disc, 0.0))
        lo = np.maximum((-b - root) / F[2, 2], -dz[i] - h)
        hi = np.minimum((-b + root) / F[2, 2], -dz[i] + h)
        fine[np.ix_(u, v)] += (np.where(disc > 0, np.maximum(hi - lo, 0.0), 0.0) * weight[i]).astype(np.float32)


@lru_cache(maxsize=32)
def _sphere_peak(diameter, thickness, pixel_size, psf_sigma, k_space, oversample, signal):
    """Noise-free peak of a sphere centred in its slab on a pixel centre (draw_seeds)."""
    r = 0.5 * diameter
    sph = SeedShapes(diameter=np.array([diameter]), axes=np.full((1, 3), r), rotation=np.eye(3)[None],
                     amplitude=np.array([signal]))
    m = int(np.ceil(r / pixel_size)) + 12
    img = draw_seeds((2 * m + 1, 2 * m + 1), [m], [m], [0.0], sph, pixel_size=pixel_size, thickness=thickness,
                     psf_sigma_px=psf_sigma / pixel_size, k_space=k_space, oversample=oversample)
    return float(img[m, m])


# --------------------------------------------------------------------------------------
# Scan series with ground truth
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Acquisition:
    """Parameters of a synthetic MRI experiment (defaults: the paper's acquisition, realistic seeds).

    Attributes
    ----------
    n_scans : int
        Scans, one per slider step (20-30 in the paper).
    step : float
        Slider displacement between scans, mm.
    pixel_size : float
        In-plane pixel size, mm (isotropic); the acquisition matrix is the image.
    slice_spacing, slice_thickness : float
        Distance between slice centres and slab thickness, mm (``slice_thickness``
        None: equal to the spacing).  The slab profile is rectangular.
    z_range : tuple or None
        (z_min, z_max) of the slice centres, mm; None: the full cell height.
    fov_x : float
        Field of view along x, mm (narrower than the tracers' x-range, so tracers
        leave and enter it).
    wall_margin : float
        Image margin beyond each wall, mm (across the cell).
    tracer_diameter, diameter_sd : float
        Mean and standard deviation of the seeds' volume-equivalent diameter, mm
        (poppy seeds: 0.75 mm in the paper; 0.06 mm, 8 %, the spread of a sieved batch).
    aspect_max : float
        Seeds are triaxial ellipsoids whose longest-to-shortest axis ratio is uniform
        on [1, ``aspect_max``] (dimensionless; 1.5: kidney-shaped poppy seeds
        about 0.9 x 0.75 x 0.6 mm), middle axis uniform between, at uniformly random
        3-D orientations (fixed per seed through the series).
    signal_sd : float
        Relative standard deviation of the seeds' signal (oil content; log-normal,
        mean 1; dimensionless, default 0.15).
    coil_variation : float
        Largest relative deviation of the receive-coil sensitivity from 1 over the
        imaged volume (:class:`CoilProfile`, smooth on the scale of the field of view;
        dimensionless, default 0.3: the sensitivity spans about 0.7 .. 1.3).  The
        noise is uniform (a magnitude image is not normalised by the coil).
    k_space : bool
        Cut the seeds' spectrum to the acquisition matrix (k-space truncation:
        Gibbs ringing and negative lobes beside edges) before the Gaussian PSF;
        False: the Gaussian PSF alone (:func:`draw_seeds`).
    oversample : int
        Fine-grid points per pixel along each axis on which the seeds are evaluated
        before the Fourier transform (3).
    density : float
        Tracers per mm^3 (default one per 8 mm^3).
    min_separation : float
        Smallest centre distance between two tracers, mm (hard-core placement; 1.0:
        the longest seed of aspect 1.5 is about 1 mm long).
    snr : float
        Peak signal of a mean sphere of the mean signal centred in its slice (at
        coil sensitivity 1) divided by the noise sigma.
    psf_sigma : float
        Gaussian in-plane point-spread function beside the k-space truncation, mm
        (0.06 mm, 0.38 px: readout filter and T2* blur; the truncation itself adds
        a sinc of 1.2 px full width at half maximum).
    jitter : float
        Standard deviation of the random displacement per step in x, y and z, mm.
    signal : float
        Mean image value of a voxel completely filled by seed material (scanner units).
    binarize : float or None
        None: grey-level images; a number: images thresholded at that fraction of
        the peak tracer signal (values 0/1), as the paper's Fig. 3c.
    x_axis : str
        Image axis along x: "cols" (default) or "rows".
    """

    n_scans: int = 20
    step: float = 2.5
    pixel_size: float = 0.156
    slice_spacing: float = 0.8
    slice_thickness: float | None = None
    z_range: tuple | None = None
    fov_x: float = 40.0
    wall_margin: float = 0.5
    tracer_diameter: float = 0.75
    diameter_sd: float = 0.06
    aspect_max: float = 1.5
    signal_sd: float = 0.15
    coil_variation: float = 0.3
    k_space: bool = True
    oversample: int = 3
    density: float = 0.125
    min_separation: float = 1.0
    snr: float = 15.0
    psf_sigma: float = 0.06
    jitter: float = 0.02
    signal: float = 1000.0
    binarize: float | None = None
    x_axis: str = "cols"

    def __post_init__(self):
        pos = ["n_scans", "step", "pixel_size", "slice_spacing", "fov_x", "tracer_diameter", "density", "snr", "signal"]
        for k in pos:
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"Acquisition.{k} must be > 0, got {v}")
        for k in ["wall_margin", "diameter_sd", "min_separation", "psf_sigma", "jitter", "signal_sd"]:
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"Acquisition.{k} must be >= 0, got {v}")
        if not (np.isfinite(self.aspect_max) and self.aspect_max >= 1):
            raise ValueError(f"Acquisition.aspect_max must be >= 1 (longest / shortest axis), got {self.aspect_max}")
        if not (0 <= self.coil_variation < 1):
            raise ValueError(f"Acquisition.coil_variation must be in [0, 1), got {self.coil_variation}")
        if int(self.oversample) != self.oversample or self.oversample < 1:
            raise ValueError(f"Acquisition.oversample must be an integer >= 1, got {self.oversample}")
        if self.slice_thickness is not None and not self.slice_thickness > 0:
            raise ValueError(f"Acquisition.slice_thickness must be > 0, got {self.slice_thickness}")
        if self.x_axis not in ("cols", "rows"):
            raise ValueError(f"Acquisition.x_axis must be 'cols' or 'rows', got {self.x_axis!r}")
        if self.binarize is not None and not (0 < self.binarize < 1.5):
            raise ValueError(f"Acquisition.binarize must be a fraction of the peak signal, got {self.binarize}")
        if int(self.n_scans) != self.n_scans or self.n_scans < 2:
            raise ValueError(f"Acquisition.n_scans must be an integer >= 2, got {self.n_scans}")

    @classmethod
    def ideal(cls, **params):
        """The idealised seeds of the renderer before issue 12: spheres of 0.75 +- 0.04 mm,
        one signal, no coil profile, no k-space truncation, a 0.1 mm Gaussian PSF, hard
        core 0.85 mm; ``params`` override any field."""
        base = dict(diameter_sd=0.04, aspect_max=1.0, signal_sd=0.0, coil_variation=0.0, k_space=False,
                    psf_sigma=0.1, min_separation=0.85)
        base.update(params)
        return cls(**base)

    @property
    def thickness(self) -> float:
        return float(self.slice_thickness or self.slice_spacing)

    def peak_signal(self) -> float:
        """Noise-free peak image value of a sphere of the mean diameter and signal centred
        in its slice on a pixel centre, at coil sensitivity 1 (:func:`draw_seeds`)."""
        return _sphere_peak(float(self.tracer_diameter), self.thickness, float(self.pixel_size),
                            float(self.psf_sigma), bool(self.k_space), int(self.oversample), float(self.signal))

    def noise_sigma(self) -> float:
        """Rician noise sigma (per quadrature channel) giving the requested SNR."""
        return self.peak_signal() / self.snr


def field_sampler(field):
    """D(y, z) of a field as a vectorised function with clamping at the grid edges.

    NaN cells are filled from the nearest cell with data
    (:func:`granmri.tracers.fill_table`, :func:`granmri.tracers.table_interpolator`:
    the same operations as the linker's displacement tables).

    Parameters
    ----------
    field : xarray.Dataset
        A displacement field (granmri.fields schema).

    Returns
    -------
    callable
        ``f(y, z) -> D`` for arrays of mm coordinates (bilinear interpolation).
    """
    from granmri.tracers import fill_table, table_interpolator  # the one (y, z) table interpolator

    D = np.asarray(field["D"].values, dtype=float)
    if not np.isfinite(D).any():
        raise ValueError("field has no finite D values")
    predict = table_interpolator(np.asarray(field["y"].values, dtype=float),
                                 np.asarray(field["z"].values, dtype=float), fill_table(D))

    def f(yq, zq):
        shape = np.broadcast(yq, zq).shape
        return predict(np.broadcast_to(yq, shape).ravel(), np.broadcast_to(zq, shape).ravel()).reshape(shape)

    return f


def _step_samplers(field, n_steps):
    """One :func:`field_sampler` per slider step of a field with ``D_step`` (None without)."""
    if "D_step" not in field:
        return None
    m = field["step"].size
    if m < n_steps or not np.array_equal(field["step"].values[:n_steps], np.arange(n_steps)):
        raise ValueError(f"field: D_step holds steps {list(field['step'].values[:5])}... ({m} steps); a series of "
                         f"{n_steps + 1} scans needs the steps 0..{n_steps - 1}")
    return [field_sampler(field.isel(step=k)[["D_step"]].rename(D_step="D")) for k in range(n_steps)]


def widened_field(field, sigma):
    """A wider zone: D(y) of every height smoothed by a Gaussian of ``sigma`` mm along y.

    An erf step of width w becomes one of width ``sqrt(w**2 + 2 sigma**2)`` about the
    same centre (the erf width as in :func:`granmri.profiles.erf_step`); the start field
    of a transient (:func:`transient_field`) in which the zone narrows.

    Parameters
    ----------
    field : xarray.Dataset
        A displacement field (granmri.fields schema) on a uniform y grid.
    sigma : float
        Standard deviation of the smoothing, mm (> 0).

    Returns
    -------
    xarray.Dataset
        A field on the same grid (NaN cells filled from their neighbours before smoothing).
    """
    from scipy.ndimage import gaussian_filter1d

    from granmri.fields import make_field
    from granmri.tracers import fill_table

    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"widened_field: sigma must be a positive length in mm, got {sigma!r}")
    y = field["y"].values
    dy = float(np.median(np.diff(y))) if y.size > 1 else 1.0
    D = gaussian_filter1d(fill_table(np.asarray(field["D"].values, float)), sigma / dy, axis=1, mode="nearest")
    src = f"data_synthetic.mri.widened_field(sigma={sigma} mm) of {field.attrs.get('source', '')}"
    return make_field(y, field["z"].values, D, source=src, history=src, scene=field.attrs.get("scene", "{}"))


def transient_field(stationary, start, *, steps, n_steps):
    """The truth of a series whose field moves from ``start`` to ``stationary`` over the first ``steps`` steps.

    Step k (the displacement between scans k and k + 1) has
    ``D_k = start + (stationary - start) * min(k / steps, 1)``: step 0 is the start
    field, steps ``steps`` and later the stationary one (the transient ends at step
    ``steps``).

    Parameters
    ----------
    stationary : xarray.Dataset
        The stationary field (its grid is the output's).
    start : xarray.Dataset
        The start field, for example a wider zone (:func:`widened_field`) or another
        scene's field; interpolated onto the stationary grid.
    steps : int
        Length K of the transient, steps (0: a stationary series).
    n_steps : int
        Steps in the series (scans - 1), > ``steps``.

    Returns
    -------
    xarray.Dataset
        A field whose ``D`` is the mean over the steps (the integral an excavation of the
        same shear would measure), with ``D_step`` per step
        (:func:`granmri.fields.add_steps`); render it with :func:`render_series` or
        :func:`make_dataset`.
    """
    from granmri.fields import add_steps, make_field, on_grid
    from granmri.tracers import fill_table

    steps, n_steps = int(steps), int(n_steps)
    if steps < 0 or n_steps < 1 or steps >= n_steps:
        raise ValueError(f"transient_field: need 0 <= steps < n_steps, got steps={steps}, n_steps={n_steps}")
    D1 = fill_table(np.asarray(stationary["D"].values, float))
    D0 = np.asarray(on_grid(start["D"], stationary).values, float)
    D0 = np.where(np.isfinite(D0), D0, D1)
    a = np.minimum(np.arange(n_steps) / steps, 1.0) if steps > 0 else np.ones(n_steps)
    Dk = D0[None] + (D1 - D0)[None] * a[:, None, None]
    src = (f"data_synthetic.mri.transient_field: {stationary.attrs.get('source', '')} reached over {steps} of "
           f"{n_steps} steps from {start.attrs.get('source', '')}")
    base = make_field(stationary["y"].values, stationary["z"].values, Dk.mean(axis=0), source=src,
                      history=src + "; D is the mean over the steps", scene=stationary.attrs.get("scene", "{}"))
    base.attrs["transient_steps"] = str(steps)
    return add_steps(base, np.arange(n_steps), Dk)


def place_tracers(n, lo, hi, min_separation, rng, *, max_rounds=50):
    """Random 3-D positions in a box with no two closer than ``min_separation``.

    Random sequential addition in rounds: candidates uniform in the box; one of
    every too-close pair is dropped; repeat until ``n`` are placed.

    Parameters
    ----------
    n : int
        Number of points.
    lo, hi : array_like, shape (3,)
        Box corners, mm.
    min_separation : float
        Hard-core distance, mm (0: independent uniform points, a Poisson pattern).
    rng : numpy.random.Generator

    Returns
    -------
    numpy.ndarray, shape (n, 3)
    """
    from scipy.spatial import cKDTree

    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    n = int(n)
    if n <= 0:
        return np.zeros((0, 3))
    if min_separation <= 0:
        return lo + rng.random((n, 3)) * (hi - lo)
    vol = float(np.prod(hi - lo))
    phi = n * (np.pi / 6) * min_separation**3 / vol
    if phi > 0.3:
        raise ValueError(
            f"place_tracers: {n} tracers with min_separation {min_separation} mm fill {phi:.2f} of the box; too dense"
        )
    pts = np.zeros((0, 3))
    for _ in range(max_rounds):
        need = n - len(pts)
        if need <= 0:
            break
        cand = lo + rng.random((int(need * 1.1) + 10, 3)) * (hi - lo)
        if len(pts):
            d, _ = cKDTree(pts).query(cand, distance_upper_bound=min_separation)
            cand = cand[~np.isfinite(d)]
        tree = cKDTree(cand)
        pairs = tree.query_pairs(min_separation, output_type="ndarray")
        drop = np.zeros(len(cand), bool)
        for i, j in pairs:  # greedy: drop the later one unless the earlier is already dropped
            if not drop[i]:
                drop[j] = True
        pts = np.vstack([pts, cand[~drop][:need]])
    if len(pts) < n:
        raise RuntimeError(f"place_tracers: placed only {len(pts)} of {n} tracers")
    return pts


def _geometry(scene, acq: Acquisition):
    W, H = float(scene.width), float(scene.height)
    px = acq.pixel_size
    t = acq.thickness
    if acq.z_range is None:
        z0, z1 = 0.5 * acq.slice_spacing, H - 0.5 * acq.slice_spacing
    else:
        z0, z1 = map(float, acq.z_range)
        if not (0 <= z0 <= z1 <= H):
            raise ValueError(f"z_range {acq.z_range} must lie inside the cell height 0..{H} mm")
    nz = int(np.floor((z1 - z0) / acq.slice_spacing + 1e-9)) + 1
    slice_z = z0 + acq.slice_spacing * np.arange(nz)
    n_rows = int(np.ceil((W + 2 * acq.wall_margin) / px))
    wall0 = (0.5 * (n_rows * px - W)) / px - 0.5  # pixel coordinate of y = 0 (pixel centres at integers)
    n_cols = int(round(acq.fov_x / px))
    return dict(W=W, H=H, px=px, t=t, slice_z=slice_z, n_rows=n_rows, n_cols=n_cols, wall0=wall0)


def _simulate_motion(field, scene, acq: Acquisition, geo, rng):
    """Seed shapes, positions (n_scans, n, 3) and intended D per scan."""
    Dfun = field_sampler(field)
    step_funs = _step_samplers(field, acq.n_scans - 1)
    px, W, H = geo["px"], geo["W"], geo["H"]
    Dg = np.asarray(field["D_step" if step_funs else "D"].values, dtype=float)
    dmax = float(np.nanmax(Dg)) if np.isfinite(Dg).any() else 1.0
    dmin = float(np.nanmin(Dg)) if np.isfinite(Dg).any() else 0.0
    travel = (acq.n_scans - 1) * acq.step
    r_long = 0.5 * acq.tracer_diameter * acq.aspect_max ** (2 / 3)
    margin = 2 * r_long + 4 * acq.jitter * np.sqrt(acq.n_scans) + 0.5
    fov_lo, fov_hi = -0.5 * px, (geo["n_cols"] - 0.5) * px
    x_lo = fov_lo - margin - travel * max(dmax, 0.0)
    x_hi = fov_hi + margin - travel * min(dmin, 0.0)
    r_max = r_long + 3 * acq.diameter_sd
    z_lo = max(0.0, geo["slice_z"][0] - 0.5 * geo["t"] - r_max - 0.5)
    z_hi = min(H, geo["slice_z"][-1] + 0.5 * geo["t"] + r_max + 0.5)
    lo = np.array([x_lo, 0.5 * acq.tracer_diameter, max(z_lo, 0.5 * acq.tracer_diameter)])
    hi = np.array([x_hi, W - 0.5 * acq.tracer_diameter, min(z_hi, H - 0.5 * acq.tracer_diameter)])
    n = rng.poisson(acq.density * float(np.prod(hi - lo)))
    pos0 = place_tracers(n, lo, hi, acq.min_separation, rng)
    seeds = seed_shapes(n, rng, diameter=acq.tracer_diameter, diameter_sd=acq.diameter_sd,
                        aspect_max=acq.aspect_max, signal=acq.signal, signal_sd=acq.signal_sd)
    ext = seeds.half_extent
    ylo, yhi = ext[:, 1], W - ext[:, 1]
    zlo, zhi = ext[:, 2], H - ext[:, 2]
    pos0[:, 1] = np.clip(pos0[:, 1], ylo, yhi)  # a seed touches the wall at most
    pos0[:, 2] = np.clip(pos0[:, 2], zlo, zhi)
    pos = np.empty((acq.n_scans, n, 3))
    Dk = np.empty((acq.n_scans, n))
    pos[0] = pos0
    for k in range(acq.n_scans):
        Dk[k] = (step_funs[min(k, len(step_funs) - 1)] if step_funs else Dfun)(pos[k, :, 1], pos[k, :, 2])
        if k + 1 < acq.n_scans:
            nxt = pos[k].copy()
            nxt[:, 0] += Dk[k] * acq.step
            if acq.jitter > 0:
                nxt += acq.jitter * rng.standard_normal((n, 3))
                nxt[:, 1] = np.clip(nxt[:, 1], ylo, yhi)
                nxt[:, 2] = np.clip(nxt[:, 2], zlo, zhi)
            pos[k + 1] = nxt
    return seeds, pos, Dk


def _coil(acq: Acquisition, geo, rng):
    """The series' coil profile over the image volume and its map per slice (slices, rows, cols)."""
    px, w0, t = geo["px"], geo["wall0"], geo["t"]
    sz = geo["slice_z"]
    lo = [-0.5 * px, (-0.5 - w0) * px, sz[0] - 0.5 * t]
    hi = [(geo["n_cols"] - 0.5) * px, (geo["n_rows"] - 0.5 - w0) * px, sz[-1] + 0.5 * t]
    coil = CoilProfile.random(lo, hi, acq.coil_variation, rng)
    maps = coil.grid(np.arange(geo["n_cols"]) * px, (np.arange(geo["n_rows"]) - w0) * px, sz).astype(np.float32)
    return coil, maps


def _render_scan(pos, seeds, acq: Acquisition, geo, rng, sigma, coil_maps):
    """One scan's slices (float32, (slices, rows, cols)) from seed centres (n, 3) mm, and the
    noise-free value at each seed's nearest pixel of its nearest slice (NaN outside)."""
    px, t = geo["px"], geo["t"]
    n_rows, n_cols = geo["n_rows"], geo["n_cols"]
    sz = geo["slice_z"]
    cols = pos[:, 0] / px
    rows = geo["wall0"] + pos[:, 1] / px
    ext = seeds.half_extent
    reach = ext[:, 0] / px + 12
    inx = (cols > -reach) & (cols < n_cols - 1 + reach)
    near = np.clip(np.rint((pos[:, 2] - sz[0]) / acq.slice_spacing), 0, sz.size - 1).astype(int)
    ri, ci = np.rint(rows).astype(int), np.rint(cols).astype(int)
    on = (ri >= 0) & (ri < n_rows) & (ci >= 0) & (ci < n_cols)
    peak = np.full(pos.shape[0], np.nan)
    shp = (n_rows, n_cols) if acq.x_axis == "cols" else (n_cols, n_rows)
    out = np.empty((sz.size,) + shp, dtype=np.float32)
    for s, zs in enumerate(sz):
        sel = np.nonzero(inx & (np.abs(pos[:, 2] - zs) < ext[:, 2] + 0.5 * t))[0]
        sub = seeds.subset(sel)
        img = draw_seeds((n_rows, n_cols), rows[sel], cols[sel], pos[sel, 2] - zs, sub, pixel_size=px,
                         thickness=t, psf_sigma_px=acq.psf_sigma / px, k_space=acq.k_space,
                         oversample=acq.oversample)
        img *= coil_maps[s]
        here = on & (near == s)
        peak[here] = img[ri[here], ci[here]]
        img = add_rician_noise(img, sigma, rng)
        if acq.binarize is not None:
            img = (img > acq.binarize * acq.peak_signal()).astype(np.float32)
        out[s] = img if acq.x_axis == "cols" else img.T
    return out, peak


def _truth_frame(pos, seeds, Dk, acq: Acquisition, geo, coil, peaks):
    import pandas as pd

    from granmri.tracers import slab_mass_model

    px, t = geo["px"], geo["t"]
    n_cols = geo["n_cols"]
    sz = geo["slice_z"]
    frames = []
    pid = np.arange(pos.shape[1])
    hz = seeds.half_extent[:, 2]
    vol = seeds.volume
    area0 = 0.75 * vol / hz  # largest horizontal cross-section, mm^2
    aspect = seeds.aspect
    for k in range(pos.shape[0]):
        x, y, z = pos[k, :, 0], pos[k, :, 1], pos[k, :, 2]
        cols = x / px
        rows = geo["wall0"] + y / px
        vis = (cols > -0.5) & (cols < n_cols - 0.5) & (z > sz[0] - 0.5 * t - hz) & (z < sz[-1] + 0.5 * t + hz)
        sl = np.clip(np.rint((z - sz[0]) / acq.slice_spacing), 0, sz.size - 1).astype(int)
        dz = z - sz[sl]
        frac = slab_mass_model(dz, 2 * hz, t)
        zc = np.clip(0.0, -dz - 0.5 * t, -dz + 0.5 * t)  # height in the slab nearest the seed's centre
        area = area0 * np.maximum(1.0 - (zc / hz) ** 2, 0.0)
        S = coil(x, y, z)
        amp = seeds.amplitude * S
        frames.append(
            pd.DataFrame(
                dict(
                    x=x[vis], y=y[vis], z=z[vis], x_px=cols[vis], y_px=rows[vis], slice=sl[vis],
                    scan=k, frame=k, particle=pid[vis], dx_true=Dk[k, vis] * acq.step, D_true=Dk[k, vis],
                    diameter=seeds.diameter[vis], extent_z=2 * hz[vis], aspect=aspect[vis],
                    amplitude=(seeds.amplitude / acq.signal)[vis], coil=S[vis],
                    mass=(amp * vol * frac / (t * px * px))[vis], size=(np.sqrt(area / np.pi) / px)[vis],
                    signal=peaks[k, vis],
                )
            )
        )
    return pd.concat(frames, ignore_index=True)


def _series_meta(scene, acq: Acquisition, geo, seed, sigma, n_tracers):
    from dataclasses import asdict

    a = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(acq).items() if v is not None}
    import json

    return dict(
        source="data_synthetic.mri.render_series",
        scene=scene.name,
        scene_json=json.dumps(scene.to_dict(), sort_keys=True),
        seed=int(seed),
        x_origin_mm=0.0,
        noise_sigma=float(sigma),
        peak_signal=float(acq.peak_signal()),
        n_tracers=int(n_tracers),
        cell_width_mm=geo["W"],
        acquisition=a,
    )


def _prepare(field, scene, seed, acq):
    geo = _geometry(scene, acq)
    rng = np.random.default_rng(seed)
    seeds, pos, Dk = _simulate_motion(field, scene, acq, geo, rng)
    coil, maps = _coil(acq, geo, rng)
    return geo, rng, seeds, pos, Dk, coil, maps


def _walls(geo):
    w0 = geo["wall0"]
    return (w0, w0 + geo["W"] / geo["px"])


@dataclass(frozen=True, eq=False)
class RenderedSeries:
    """A synthetic scan series and the truth behind it (:func:`render_series`).

    Attributes
    ----------
    series : granmri.io.ScanSeries
        The scans, in memory.
    truth : pandas.DataFrame
        One row per tracer per scan (positions in mm, cell frame; see
        :func:`render_series`).
    """

    series: ScanSeries
    truth: pd.DataFrame


def render_series(field, scene, *, seed, progress=False, **params) -> RenderedSeries:
    """Synthetic MRI scans of a sheared cell and the truth behind them.

    Tracers (poppy seeds, :func:`seed_shapes`) sit at random 3-D positions (hard-core,
    ``density`` per mm^3) in an x-range wider than the field of view; between scans
    every tracer moves by ``D(y, z) * step`` in x (D of the field at its position) plus
    a random jitter in x, y, z (its orientation stays); each horizontal slice images
    the seeds inside its slab (:func:`draw_seeds`: partial volume, k-space truncation,
    in-plane PSF), times the series' coil profile (:class:`CoilProfile`), with Rician
    noise (:func:`add_rician_noise`).

    Image geometry: rows are y (across the cell, walls inside the image at
    ``series.walls_px``; ``row = walls_px[0] + y / pixel_size``), columns are x
    (``col = x / pixel_size``: the cell-frame x origin is the centre of column 0),
    unless ``x_axis="rows"``.  Slice heights are cell-frame z.

    Parameters
    ----------
    field : xarray.Dataset
        Displacement field D(y, z) (granmri.fields schema).  A field with ``D_step``
        (:func:`transient_field`) moves the tracers of step k by its ``D_step[k]``
        (it must hold the steps 0 .. n_scans - 2); the truth's ``D_true`` is then the
        field of each tracer's step.
    scene : model.Scene
        The cell (width, height).
    seed : int
        Random seed: tracer placement, sizes, jitter and noise.
    progress : bool
        Show a tqdm bar over scans.
    **params
        Fields of :class:`Acquisition` (``n_scans``, ``step``, ``pixel_size``,
        ``slice_spacing``, ``snr``, ``density``, ``binarize``, ...).

    Returns
    -------
    RenderedSeries
        ``series`` (a granmri.io.ScanSeries in memory, with ``meta`` holding the
        acquisition parameters, the noise sigma and ``x_origin_mm``) and ``truth`` (a
        pandas.DataFrame): one row per tracer per scan while the tracer is inside the field of view
        (in x) and the imaged height range: ``x, y, z`` (mm, cell frame: the
        centroid of the seed's volume), ``x_px, y_px`` (pixel coordinates along x
        and y), ``slice`` (nearest slice index), ``scan`` and ``frame``,
        ``particle`` (true id), ``dx_true`` (the intended displacement D * step of
        the next step, mm), ``D_true``, ``diameter`` (volume-equivalent, mm),
        ``extent_z`` (the seed's vertical extent, mm), ``aspect`` (longest over
        shortest axis), ``amplitude`` (the seed's signal over ``signal``: its oil
        content), ``coil`` (the coil sensitivity at the seed), ``mass`` (noise-free
        integrated intensity in the nearest slice, image units x px^2: amplitude x
        coil x the seed's volume in that slab / (thickness x pixel area)),
        ``size`` (radius of the disc of the seed's largest cross-section in that
        slab, px), ``signal`` (noise-free image value at the seed's nearest pixel
        of that slice, before the magnitude).
    """
    from granmri.io import Scan, ScanSeries

    acq = params.pop("acquisition", None) or Acquisition(**params)
    geo, rng, seeds, pos, Dk, coil, maps = _prepare(field, scene, seed, acq)
    sigma = acq.noise_sigma()
    scans = []
    peaks = np.empty(pos.shape[:2])
    it = range(acq.n_scans)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="rendering MRI scans", unit="scan")
    ps = (geo["px"], geo["px"])
    for k in it:
        data, peaks[k] = _render_scan(pos[k], seeds, acq, geo, rng, sigma, maps)
        scans.append(Scan(data, ps, geo["slice_z"], geo["t"], {"scan": k, "synthetic": True}))
    truth = _truth_frame(pos, seeds, Dk, acq, geo, coil, peaks)
    series = ScanSeries(
        scans=tuple(scans), step=acq.step, x_axis=acq.x_axis, walls_px=_walls(geo),
        slice_z=geo["slice_z"], path=None, meta=_series_meta(scene, acq, geo, seed, sigma, pos.shape[1]),
    )
    return RenderedSeries(series=series, truth=truth)


def true_tracks(field, scene, *, seed, **params):
    """The tracers' true motion of :func:`render_series` without rendering the scans.

    The same seed and parameters give the same seeds at the same positions (the scans'
    noise and coil are drawn after the motion), so this is the ``truth`` of
    :func:`render_series` (its rows: a tracer while it is inside the field of view in x
    and the imaged heights) for the columns below, in a fraction of the time: for
    studies of the binning and the comparison with perfect location and linking.

    Parameters
    ----------
    field, scene, seed, **params
        As :func:`render_series` (``acquisition=`` or fields of :class:`Acquisition`).

    Returns
    -------
    pandas.DataFrame
        ``x, y, z`` (mm, cell frame), ``frame``, ``particle`` (true id), ``D_true``.
    """
    import pandas as pd

    acq = params.pop("acquisition", None) or Acquisition(**params)
    geo = _geometry(scene, acq)
    seeds, pos, Dk = _simulate_motion(field, scene, acq, geo, np.random.default_rng(seed))
    px, t, sz = geo["px"], geo["t"], geo["slice_z"]
    hz = seeds.half_extent[:, 2]
    pid = np.arange(pos.shape[1])
    frames = []
    for k in range(pos.shape[0]):
        x, y, z = pos[k, :, 0], pos[k, :, 1], pos[k, :, 2]
        cols = x / px
        vis = (cols > -0.5) & (cols < geo["n_cols"] - 0.5) & (z > sz[0] - 0.5 * t - hz) & (z < sz[-1] + 0.5 * t + hz)
        frames.append(pd.DataFrame(dict(x=x[vis], y=y[vis], z=z[vis], frame=k, particle=pid[vis], D_true=Dk[k, vis])))
    return pd.concat(frames, ignore_index=True)


def plot_preview(scan_image, truth_slice, *, pixel_size, walls_px=None, title="", ax=None, x_axis="cols"):
    """Draw one slice with the true tracer positions marked (circles of the seed size).

    Parameters
    ----------
    scan_image : numpy.ndarray
        2-D slice image.
    truth_slice : pandas.DataFrame
        Truth rows of that scan and slice (columns ``x_px, y_px, size``).
    pixel_size : float
        mm per pixel (for the axis labels).
    walls_px : tuple, optional
        Wall positions (pixels) drawn as dashed lines.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection

    img = scan_image if x_axis == "cols" else scan_image.T
    if ax is None:
        aspect = img.shape[0] / img.shape[1]
        w = float(np.clip(9.0 / aspect, 3.0, 7.5))
        fig, ax = plt.subplots(figsize=(w + 0.6, min(w * aspect, 9.0) + 0.6), dpi=100)
    else:
        fig = ax.figure
    ext = (-0.5 * pixel_size, (img.shape[1] - 0.5) * pixel_size, (img.shape[0] - 0.5) * pixel_size, -0.5 * pixel_size)
    ax.imshow(img, cmap="gray", extent=ext, interpolation="nearest")
    xy = np.column_stack([truth_slice["x_px"], truth_slice["y_px"]]) * pixel_size
    d = 2 * np.maximum(truth_slice["size"].to_numpy(), 1.0) * pixel_size + 0.2
    ax.add_collection(EllipseCollection(d, d, 0, units="xy", offsets=xy, offset_transform=ax.transData,
                                        facecolors="none", edgecolors="tab:red", linewidths=0.6))
    if walls_px is not None:
        for w in walls_px:
            ax.axhline(w * pixel_size, color="tab:cyan", ls="--", lw=0.8)
    ax.set_xlabel("image x (mm, shear direction)")
    ax.set_ylabel("image y (mm, across the cell)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def make_dataset(field, scene, out, *, format="npz", seed=0, n_scans=20, progress=False,
                 npz_dtype=None, npz_quantum=None, truth_name="truth.csv", preview_scan=0, **params):
    """Render a synthetic MRI dataset folder with its truth.

    Writes into ``out``: one scan per step (``scan_000.<ext>``, ... in ``format``),
    ``experiment.toml`` (step, x axis, wall positions, slice heights, the
    acquisition parameters and seed under ``[meta]``), the truth table
    (``truth.csv``; ``truth_name="truth.csv.gz"`` compresses it), the field it
    came from (``field.nc``; for a transient field, :func:`transient_field`, the truth of
    every step as ``D_step`` beside their mean ``D``) and ``preview.png`` (a mid-height slice of scan
    ``preview_scan`` with the true tracer positions circled).  Scans are rendered
    and written one at a time (low memory); every file is written atomically.

    Parameters
    ----------
    field : xarray.Dataset
        Displacement field D(y, z).
    scene : model.Scene
    out : str or Path
        Output folder (created).
    format : str
        Scan format: "npz", "nifti", "dicom", "paravision" or "tiff".
    seed : int
        Random seed.
    n_scans : int
        Number of scans.
    progress : bool
        tqdm bar over the scans.
    npz_dtype : str, optional
        With ``format="npz"``: "uint8"/"uint16" quantises the stored images
        (slope/offset kept) to make a small dataset.
    npz_quantum : float, optional
        With ``npz_dtype``: the quantisation step in units of the noise sigma
        (for example 0.5; adds sigma * quantum / sqrt(12) of rounding noise).
    **params
        Further :class:`Acquisition` fields.

    Returns
    -------
    str
        A one-line summary (scans, slices, image size, tracers, noise, time).
    """
    import time
    from pathlib import Path

    from granmri.fields import save_field
    from granmri.report import atomic_write
    from granmri.io import FORMATS, Scan, format_suffix, write_experiment, write_npz, write_scan

    fmt = format  # the builtin ``format`` stays usable below
    if fmt not in FORMATS:
        raise ValueError(f"make_dataset: format must be one of {FORMATS}, got {fmt!r}")
    t0 = time.time()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    acq = Acquisition(n_scans=n_scans, **params)
    geo, rng, seeds, pos, Dk, coil, maps = _prepare(field, scene, seed, acq)
    sigma = acq.noise_sigma()
    peaks = np.empty(pos.shape[:2])
    names = [f"scan_{k:03d}{format_suffix(fmt)}" for k in range(acq.n_scans)]
    ps = (geo["px"], geo["px"])
    it = range(acq.n_scans)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"rendering {fmt} scans", unit="scan")
    preview_img = None
    mid = geo["slice_z"].size // 2
    for k in it:
        data, peaks[k] = _render_scan(pos[k], seeds, acq, geo, rng, sigma, maps)
        scan = Scan(data, ps, geo["slice_z"], geo["t"], {"scan": k, "synthetic": True, "seed": int(seed)})
        if fmt == "npz":
            write_npz(scan, out / names[k], dtype=npz_dtype,
                      quantum=None if npz_quantum is None else npz_quantum * sigma)
        else:
            write_scan(scan, out / names[k], format=fmt)
        if k == preview_scan:
            preview_img = data[mid]
    truth = _truth_frame(pos, seeds, Dk, acq, geo, coil, peaks)
    meta = _series_meta(scene, acq, geo, seed, sigma, pos.shape[1])
    meta["field"] = "field.nc"
    meta["truth"] = truth_name
    write_experiment(out, step_mm=acq.step, x_axis=acq.x_axis, walls_px=_walls(geo),
                     slice_z_mm=geo["slice_z"], scans=names, meta=meta)
    tr = truth.copy()  # rounded to 0.1 um, 1e-3 px, 1e-5 in D, 0.1 % in the seeds' factors: below any error
    for c, dec in (("x", 4), ("y", 4), ("z", 4), ("dx_true", 5), ("D_true", 5), ("diameter", 4),
                   ("extent_z", 3), ("aspect", 3), ("amplitude", 3), ("coil", 3), ("x_px", 3), ("y_px", 3), ("size", 3), ("mass", 0), ("signal", 0)):
        tr[c] = tr[c].round(dec)
    atomic_write(out / truth_name, lambda tmp: tr.to_csv(tmp, index=False,
                                                         compression="gzip" if truth_name.endswith(".gz") else None))
    save_field(field, out / "field.nc")
    if preview_img is not None:
        import matplotlib.pyplot as plt

        sel = truth[(truth.scan == preview_scan) & (truth.slice == mid)]
        fig = plot_preview(preview_img, sel, pixel_size=geo["px"], walls_px=_walls(geo), x_axis=acq.x_axis,
                           title=f"{scene.name}: scan {preview_scan}, slice {mid} (z = {geo['slice_z'][mid]:.2f} mm); "
                                 f"red: true tracers nearest this slice")
        atomic_write(out / "preview.png", lambda tmp: fig.savefig(tmp, format="png"))
        plt.close(fig)
    dt = time.time() - t0
    return (f"{acq.n_scans} {fmt} scans of {geo['slice_z'].size} slices x {geo['n_rows']} x {geo['n_cols']} px, "
            f"{pos.shape[1]} tracers, {len(truth)} truth rows, noise sigma {sigma:.1f} (SNR {acq.snr:g}), {dt:.1f} s")


def smooth_band_field(scene, *, width0=0.6, width_top=2.5, exponent=0.67, moving="right", dy=0.25, dz=0.25,
                      resolution=None):
    """A smooth stand-in for a Monte Carlo field: an erf step across the narrow band.

    The band centre y_c(z) is the least-strength narrow band of the scene
    (:func:`model.narrow_band.narrow_band`); the zone width grows with height as
    ``w(z) = width0 + (width_top - width0) * (z / H) ** exponent`` (erf width as in
    :func:`granmri.profiles.erf_step`), the way split-bottom zones widen upwards.
    Used when no Monte Carlo field is available; not a model prediction of the
    width.

    Parameters
    ----------
    scene : model.Scene
        An open (split-bottom) cell, whose band runs from the bottom to the top.
    width0, width_top : float
        Erf width at the bottom and at the top surface, mm.
    exponent : float
        Growth exponent of the width with height.
    moving : {"right", "left"}
        Which side of the band moves with the slider (D = 1): larger y or smaller y.
    dy, dz : float
        Grid spacing of the field, mm.
    resolution : float, optional
        Narrow-band solver grid, mm (default: the solver's).

    Returns
    -------
    xarray.Dataset
        A field (granmri.fields schema), ``source`` naming the construction.
    """
    from granmri.fields import make_field
    from granmri.profiles import erf_step
    from model.narrow_band import narrow_band

    band = narrow_band(scene, resolution)
    path = band.path
    order = np.argsort(path[:, 1], kind="stable")
    zp, yp = path[order, 1], path[order, 0]
    zp, idx = np.unique(zp, return_index=True)
    yp = yp[idx]
    y = np.arange(0.5 * dy, scene.width, dy)
    z = np.arange(0.5 * dz, scene.height, dz)
    yc = np.interp(z, zp, yp)
    w = width0 + (width_top - width0) * (z / scene.height) ** exponent
    D = erf_step(y[None, :], yc[:, None], w[:, None])
    if moving == "left":
        D = 1.0 - D
    elif moving != "right":
        raise ValueError(f"moving must be 'right' or 'left', got {moving!r}")
    src = (f"data_synthetic.mri.smooth_band_field: erf step across model.narrow_band.narrow_band "
           f"(strength {band.strength:.2f}), width {width0}..{width_top} mm (z/H)^{exponent}, moving {moving}")
    return make_field(y, z, D, source=src, history=src, scene=scene)
