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

from dataclasses import dataclass
from functools import lru_cache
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
    "Acquisition",
    "field_sampler",
    "place_tracers",
    "render_series",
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
# Scan series with ground truth
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Acquisition:
    """Parameters of a synthetic MRI experiment (defaults: the paper's acquisition).

    Attributes
    ----------
    n_scans : int
        Scans, one per slider step (20-30 in the paper).
    step : float
        Slider displacement between scans, mm.
    pixel_size : float
        In-plane pixel size, mm (isotropic).
    slice_spacing, slice_thickness : float
        Distance between slice centres and slab thickness, mm (``slice_thickness``
        None: equal to the spacing).
    z_range : tuple or None
        (z_min, z_max) of the slice centres, mm; None: the full cell height.
    fov_x : float
        Field of view along x, mm (narrower than the tracers' x-range, so tracers
        leave and enter it).
    wall_margin : float
        Image margin beyond each wall, mm (across the cell).
    tracer_diameter, diameter_sd : float
        Poppy-seed diameter mean and standard deviation, mm.
    density : float
        Tracers per mm^3 (default one per 8 mm^3).
    min_separation : float
        Smallest centre distance between two tracers, mm (hard-core placement).
    snr : float
        Peak signal of a tracer centred in its slice divided by the noise sigma.
    psf_sigma : float
        Gaussian in-plane point-spread function, mm.
    jitter : float
        Standard deviation of the random displacement per step in x, y and z, mm.
    signal : float
        Image value of a voxel completely filled by seed material (scanner units).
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
    diameter_sd: float = 0.04
    density: float = 0.125
    min_separation: float = 0.85
    snr: float = 15.0
    psf_sigma: float = 0.1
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
        for k in ["wall_margin", "diameter_sd", "min_separation", "psf_sigma", "jitter"]:
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"Acquisition.{k} must be >= 0, got {v}")
        if self.slice_thickness is not None and not self.slice_thickness > 0:
            raise ValueError(f"Acquisition.slice_thickness must be > 0, got {self.slice_thickness}")
        if self.x_axis not in ("cols", "rows"):
            raise ValueError(f"Acquisition.x_axis must be 'cols' or 'rows', got {self.x_axis!r}")
        if self.binarize is not None and not (0 < self.binarize < 1.5):
            raise ValueError(f"Acquisition.binarize must be a fraction of the peak signal, got {self.binarize}")
        if int(self.n_scans) != self.n_scans or self.n_scans < 2:
            raise ValueError(f"Acquisition.n_scans must be an integer >= 2, got {self.n_scans}")

    @property
    def thickness(self) -> float:
        return float(self.slice_thickness or self.slice_spacing)

    def peak_signal(self) -> float:
        """Noise-free peak image value of a mean-size tracer centred in its slice."""
        d = self.tracer_diameter
        fill = min(d, self.thickness) / self.thickness
        s = self.psf_sigma / self.pixel_size
        R = 0.5 * d / self.pixel_size
        blur = 1.0 if s < 0.05 else 1.0 - np.exp(-R * R / (2 * s * s))
        return float(self.signal * fill * blur)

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
    """Tracer diameters and positions (n_scans, n, 3) plus intended D per scan."""
    Dfun = field_sampler(field)
    step_funs = _step_samplers(field, acq.n_scans - 1)
    px, W, H = geo["px"], geo["W"], geo["H"]
    Dg = np.asarray(field["D_step" if step_funs else "D"].values, dtype=float)
    dmax = float(np.nanmax(Dg)) if np.isfinite(Dg).any() else 1.0
    dmin = float(np.nanmin(Dg)) if np.isfinite(Dg).any() else 0.0
    travel = (acq.n_scans - 1) * acq.step
    margin = acq.tracer_diameter + 4 * acq.jitter * np.sqrt(acq.n_scans) + 0.5
    fov_lo, fov_hi = -0.5 * px, (geo["n_cols"] - 0.5) * px
    x_lo = fov_lo - margin - travel * max(dmax, 0.0)
    x_hi = fov_hi + margin - travel * min(dmin, 0.0)
    r_max = 0.5 * acq.tracer_diameter + 3 * acq.diameter_sd
    z_lo = max(0.0, geo["slice_z"][0] - 0.5 * geo["t"] - r_max - 0.5)
    z_hi = min(H, geo["slice_z"][-1] + 0.5 * geo["t"] + r_max + 0.5)
    lo = np.array([x_lo, 0.5 * acq.tracer_diameter, max(z_lo, 0.5 * acq.tracer_diameter)])
    hi = np.array([x_hi, W - 0.5 * acq.tracer_diameter, min(z_hi, H - 0.5 * acq.tracer_diameter)])
    n = rng.poisson(acq.density * float(np.prod(hi - lo)))
    pos0 = place_tracers(n, lo, hi, acq.min_separation, rng)
    diam = np.clip(acq.tracer_diameter + acq.diameter_sd * rng.standard_normal(n), 0.2 * acq.tracer_diameter, None)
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
                r = 0.5 * diam
                nxt[:, 1] = np.clip(nxt[:, 1], r, W - r)
                nxt[:, 2] = np.clip(nxt[:, 2], r, H - r)
            pos[k + 1] = nxt
    return diam, pos, Dk


def _render_scan(pos, diam, acq: Acquisition, geo, rng, sigma):
    """One scan's slices (float32, (slices, rows, cols)) from tracer positions (n, 3) mm."""
    px, t = geo["px"], geo["t"]
    n_rows, n_cols = geo["n_rows"], geo["n_cols"]
    s_px = acq.psf_sigma / px
    cols = pos[:, 0] / px
    rows = geo["wall0"] + pos[:, 1] / px
    r = 0.5 * diam
    reach = (r / px + 4 * s_px + 2)
    inx = (cols > -reach) & (cols < n_cols - 1 + reach)
    shp = (n_rows, n_cols) if acq.x_axis == "cols" else (n_cols, n_rows)
    out = np.empty((geo["slice_z"].size,) + shp, dtype=np.float32)
    for s, zs in enumerate(geo["slice_z"]):
        sel = inx & (np.abs(pos[:, 2] - zs) < r + 0.5 * t)
        fill, rad = slab_profile(pos[sel, 2] - zs, diam[sel], t)
        img = draw_tracers((n_rows, n_cols), rows[sel], cols[sel], rad / px, acq.signal * fill, psf_sigma_px=s_px)
        img = add_rician_noise(img, sigma, rng)
        if acq.binarize is not None:
            img = (img > acq.binarize * acq.peak_signal()).astype(np.float32)
        out[s] = img if acq.x_axis == "cols" else img.T
    return out


def _truth_frame(pos, diam, Dk, acq: Acquisition, geo):
    import pandas as pd

    px, t = geo["px"], geo["t"]
    s_px = acq.psf_sigma / px
    n_cols = geo["n_cols"]
    sz = geo["slice_z"]
    frames = []
    pid = np.arange(pos.shape[1])
    r = 0.5 * diam
    for k in range(pos.shape[0]):
        x, y, z = pos[k, :, 0], pos[k, :, 1], pos[k, :, 2]
        cols = x / px
        rows = geo["wall0"] + y / px
        vis = (cols > -0.5) & (cols < n_cols - 0.5) & (z > sz[0] - 0.5 * t - r) & (z < sz[-1] + 0.5 * t + r)
        sl = np.clip(np.rint((z - sz[0]) / acq.slice_spacing), 0, sz.size - 1).astype(int)
        fill, rad = slab_profile(z - sz[sl], diam, t)
        radp = rad / px
        amp = acq.signal * fill
        peak = amp * (1.0 if s_px < 0.05 else 1 - np.exp(-radp**2 / (2 * s_px**2)))
        frames.append(
            pd.DataFrame(
                dict(
                    x=x[vis], y=y[vis], z=z[vis], x_px=cols[vis], y_px=rows[vis], slice=sl[vis],
                    scan=k, frame=k, particle=pid[vis], dx_true=Dk[k, vis] * acq.step, D_true=Dk[k, vis],
                    diameter=diam[vis], mass=(amp * np.pi * radp**2)[vis], size=radp[vis], signal=peak[vis],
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
    diam, pos, Dk = _simulate_motion(field, scene, acq, geo, rng)
    return geo, rng, diam, pos, Dk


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

    Tracers (poppy seeds) sit at random 3-D positions (hard-core, ``density`` per
    mm^3) in an x-range wider than the field of view; between scans every tracer
    moves by ``D(y, z) * step`` in x (D of the field at its position) plus a random
    jitter in x, y, z; each horizontal slice images the tracers with the slab
    profile (:func:`slab_profile`: partial volume), the in-plane PSF
    (:func:`draw_tracers`) and Rician noise (:func:`add_rician_noise`).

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
        (in x) and the imaged height range: ``x, y, z`` (mm, cell frame),
        ``x_px, y_px`` (pixel coordinates along x and y), ``slice`` (nearest slice
        index), ``scan`` and ``frame``, ``particle`` (true id), ``dx_true`` (the
        intended displacement D * step of the next step, mm), ``D_true``,
        ``diameter`` (mm), ``mass`` (noise-free integrated intensity in the nearest
        slice), ``size`` (disc radius there, px), ``signal`` (noise-free peak there).
    """
    from granmri.io import Scan, ScanSeries

    acq = params.pop("acquisition", None) or Acquisition(**params)
    geo, rng, diam, pos, Dk = _prepare(field, scene, seed, acq)
    sigma = acq.noise_sigma()
    scans = []
    it = range(acq.n_scans)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="rendering MRI scans", unit="scan")
    ps = (geo["px"], geo["px"])
    for k in it:
        data = _render_scan(pos[k], diam, acq, geo, rng, sigma)
        scans.append(Scan(data, ps, geo["slice_z"], geo["t"], {"scan": k, "synthetic": True}))
    truth = _truth_frame(pos, diam, Dk, acq, geo)
    series = ScanSeries(
        scans=tuple(scans), step=acq.step, x_axis=acq.x_axis, walls_px=_walls(geo),
        slice_z=geo["slice_z"], path=None, meta=_series_meta(scene, acq, geo, seed, sigma, pos.shape[1]),
    )
    return RenderedSeries(series=series, truth=truth)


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
    geo, rng, diam, pos, Dk = _prepare(field, scene, seed, acq)
    sigma = acq.noise_sigma()
    truth = _truth_frame(pos, diam, Dk, acq, geo)
    names = [f"scan_{k:03d}{format_suffix(fmt)}" for k in range(acq.n_scans)]
    ps = (geo["px"], geo["px"])
    it = range(acq.n_scans)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"rendering {fmt} scans", unit="scan")
    preview_img = None
    mid = geo["slice_z"].size // 2
    for k in it:
        data = _render_scan(pos[k], diam, acq, geo, rng, sigma)
        scan = Scan(data, ps, geo["slice_z"], geo["t"], {"scan": k, "synthetic": True, "seed": int(seed)})
        if fmt == "npz":
            write_npz(scan, out / names[k], dtype=npz_dtype,
                      quantum=None if npz_quantum is None else npz_quantum * sigma)
        else:
            write_scan(scan, out / names[k], format=fmt)
        if k == preview_scan:
            preview_img = data[mid]
    meta = _series_meta(scene, acq, geo, seed, sigma, pos.shape[1])
    meta["field"] = "field.nc"
    meta["truth"] = truth_name
    write_experiment(out, step_mm=acq.step, x_axis=acq.x_axis, walls_px=_walls(geo),
                     slice_z_mm=geo["slice_z"], scans=names, meta=meta)
    tr = truth.copy()  # rounded to 0.1 um, 1e-3 px, 1e-5 in D: far below any measurement error
    for c, dec in (("x", 4), ("y", 4), ("z", 4), ("dx_true", 5), ("D_true", 5), ("diameter", 4),
                   ("x_px", 3), ("y_px", 3), ("size", 3), ("mass", 0), ("signal", 1)):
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
