"""2-D tracer location: sub-pixel centres of the bright (or dark) tracers in one image.

:func:`locate` measures the spots before it locates them: background and noise from
robust statistics (:func:`robust_background`; a smooth background surface when the
image has one), the spot scale from the image's autocorrelation (when no diameter is
given), detection as local maxima of the image smoothed at that scale (a matched
filter; the significance bar measured from the image's own background, see ``min_snr``), then the spots' radial profile (:class:`SpotProfile`, a disc blurred by a
Gaussian, which is a Gaussian for a zero radius) fitted to the stacked brightest
isolated spots (:func:`measure_profile`; for undersampled spots, whose centroid starts
are pulled to the pixel centres, stacked again about the centres its own fit gives),
and a least-squares fit of that profile to
every spot (centre, amplitude, local background and a size factor, in a tapered
window centred on the current estimate), started from an iterative Gaussian-weighted
centroid.  Every model and window is symmetric about the current estimate, so a
point-symmetric spot (Gaussian, blurred disc, ellipse) has its fixed point at its
centre: no pull to pixel centres, whatever the spot.  The older mean-shift
refinements (``kernel="gauss"``, ``"ring"``) remain for comparison.  Binarized
images are located as the centroids of their connected blobs.

Every length of this module is in pixels (names ending in ``_px``) except the
``x_image, y_image`` columns (mm, image frame) added with a ``pixel_size``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import ndimage
from scipy.spatial import cKDTree

__all__ = [
    "Background",
    "SpotProfile",
    "PAPER_PIXEL_MM",
    "PAPER_TRACER_MM",
    "PAPER_DIAMETER_PX",
    "locate",
    "measure_profile",
    "disc_profile",
    "robust_background",
    "pixel_pair",
]

PAPER_PIXEL_MM = 0.156  # in-plane pixel of the paper's acquisition, mm
PAPER_TRACER_MM = 0.75  # poppy seed diameter, mm
PAPER_DIAMETER_PX = PAPER_TRACER_MM / PAPER_PIXEL_MM  # ~4.8 px

_COLUMNS = ["x_px", "y_px", "mass", "size", "signal"]
# the adaptive detection bar: the expected noise maxima above it at most this fraction of
# the detections (issue 12: at most 1 % false detections).  With the noise maxima counted
# where a detection can be one (inside the edge margin, beyond the separation from every
# spot; before: outside every candidate's window, which read 1.1-1.4 times low) the false
# detections at SNR 3 are 1.00-1.13 times the model's count (1-px Gaussians, 3-px discs,
# 20 benchmark images); 0.75 % then gave 0.67-0.79 % false detections, 0.9 % 0.65-1.07 %
# (found 0.908 and 0.972 over 80 images against trackpy at its best, 0.909 and 0.977).
# The hard core (below) then leaves few noise maxima: 0.72 % and 0.51 % false, found
# 0.954 and 0.987 over 80 images (benchmarks/bench_tracers.py's images, seeds 0-3).
_FALSE_FRACTION = 0.009
# the adaptive bar's floor where a hard core is measured (else 3.8): 3.5 gave 0.94-1.07 %
# false detections on the SNR-3 rows above, 3.65 0.60-0.75 %
_CORE_FLOOR = 3.65


def _empty(pixel_size, extra=()):
    cols = list(_COLUMNS) + list(extra)
    if pixel_size is not None:
        cols += ["x_image", "y_image"]
    return pd.DataFrame({c: pd.Series(dtype=float) for c in cols})


def pixel_pair(pixel_size):
    """The (row, col) pixel size, mm per pixel, from a scalar or a pair.

    Parameters
    ----------
    pixel_size : float, (float, float) or None
        One size for both axes or (row, col), mm per pixel.

    Returns
    -------
    (float, float) or None
        None when ``pixel_size`` is None.

    Raises
    ------
    ValueError
        A size that is not finite and positive.
    """
    if pixel_size is None:
        return None
    p = np.broadcast_to(np.asarray(pixel_size, dtype=float), (2,))
    if not np.all(np.isfinite(p)) or np.any(p <= 0):
        raise ValueError(f"pixel_size must be positive (mm), got {pixel_size!r}")
    return float(p[0]), float(p[1])


@dataclass(frozen=True)
class Background:
    """An image's background (:func:`robust_background`): ``level`` and the noise
    standard deviation ``noise``, image units."""

    level: float
    noise: float


def robust_background(img):
    """Background level (mean of the background pixels) and noise standard deviation.

    Used by :func:`locate` and by :func:`granmri.tracers.locate_scan` (the
    background of a slice without detections, for the forced photometry).
    The median and the MAD of the whole image describe the background (tracers
    cover ~10 % of a slice); the mean and standard deviation of the pixels within
    3.5 sigma of the median refine them (the centroid needs the *mean* level).

    Parameters
    ----------
    img : numpy.ndarray
        A 2-D image.

    Returns
    -------
    Background
        ``level`` and noise standard deviation ``noise``, image units.
    """
    level, noise, _ = _robust_stats(img)
    return Background(level, noise)


def _robust_stats(img, engine="numba"):
    """(level, noise, skewness) of :func:`robust_background`: the median and MAD of a
    sixteenth of the pixels set the window (3.5 MAD around the median), the mean,
    standard deviation and skewness of a quarter of the pixels within it are returned
    (the skewness: Gaussian 0, the Rayleigh floor of a magnitude image 0.63, truncated).
    A 1-D ``img``: pixels already chosen (all of them, every fourth for the window)."""
    a = np.asarray(img, dtype=np.float64)
    if a.ndim == 2:
        sub = a[::2, ::2].ravel() if a.size > 4096 else a.ravel()  # a quarter of the pixels is plenty
        probe = a[::4, ::4].ravel() if a.size > 16384 else sub  # ... and a sixteenth for the window
    else:  # pixels already chosen
        sub = a.ravel()
        probe = sub[::4] if sub.size > 4096 else sub
    if engine == "numba":
        from granmri.tracers._spot_kernels import robust_stats

        level, noise, skew = robust_stats(np.ascontiguousarray(sub), np.ascontiguousarray(probe))
        return float(level), float(noise), float(skew)
    return _robust_stats_numpy(sub, probe)


def _robust_stats_numpy(sub, probe):
    """Slow reference of :func:`granmri.tracers._spot_kernels.robust_stats`."""
    med = float(np.median(probe))
    mad = float(np.median(np.abs(probe - med))) * 1.4826
    if mad <= 0:
        return med, 0.0, 0.0
    sel = sub[np.abs(sub - med) < 3.5 * mad]
    if sel.size < 16:
        return med, mad, 0.0
    m = float(sel.mean())
    z = sel - m
    z2 = z * z  # sums, not np.dot: no threaded BLAS for a small product
    sd = np.sqrt(float(z2.sum()) / z.size)
    skew = float((z2 * z).sum()) / z.size / sd ** 3 if sd > 0 else 0.0
    return m, float(sd), skew


def _is_binary(img):
    if np.unique(img.ravel()[:64]).size > 2:  # most images: decided by their first pixels
        return False
    lo, hi = float(img.min()), float(img.max())
    if hi == lo:
        return False
    return bool(np.all((img == lo) | (img == hi)))


def _locate_binary(img, diameter_px, pixel_size, min_area_px, edge_margin_px=None):
    lo, hi = float(img.min()), float(img.max())
    mask = img > 0.5 * (lo + hi)
    lab, n = ndimage.label(mask, structure=np.ones((3, 3)))
    if n == 0:
        return _empty(pixel_size)
    idx = np.arange(1, n + 1)
    area = ndimage.sum_labels(np.ones_like(img), lab, idx)
    com = np.asarray(ndimage.center_of_mass(mask.astype(float), lab, idx)).reshape(-1, 2)
    rr, cc = np.indices(img.shape)
    r2 = ndimage.sum_labels((rr * rr + cc * cc).astype(float), lab, idx) / area
    size = np.sqrt(np.maximum(r2 - (com ** 2).sum(axis=1), 0.0) / 2.0)
    if min_area_px is None:
        min_area_px = max(2.0, np.pi * (0.2 * diameter_px) ** 2)
    keep = area >= min_area_px
    m = 0.5 * float(diameter_px) if edge_margin_px is None else float(edge_margin_px)
    if m > 0:
        keep &= _inside(com[:, 0], com[:, 1], img.shape, m)
    df = pd.DataFrame({"x_px": com[keep, 1], "y_px": com[keep, 0], "mass": area[keep],
                       "size": size[keep], "signal": np.full(int(keep.sum()), hi - lo)})
    return _add_mm(df, pixel_size)


def _inside(r, c, shape, margin):
    """Centres (r, c) at least ``margin`` px from the border of an image of ``shape``."""
    H, W = shape
    return (r >= margin) & (r <= H - 1 - margin) & (c >= margin) & (c <= W - 1 - margin)


def _add_mm(df, pixel_size):
    if pixel_size is not None:
        df["x_image"] = df["x_px"] * pixel_size[1]
        df["y_image"] = df["y_px"] * pixel_size[0]
    return df.reset_index(drop=True)


def _patches(padded, pad, r, c, offs):
    """Gather square patches of ``padded`` around integer centres (r, c) (unpadded coordinates)."""
    R = r[:, None, None] + pad + offs[None, :, None]
    C = c[:, None, None] + pad + offs[None, None, :]
    return padded[R, C]


def _weighted_centroid_numpy(sig, r0, c0, sigma_w, half, max_iterations, tolerance, ring_radius=0.0):
    """Slow reference of :func:`granmri.tracers._kernels.weighted_centroid` (vectorised numpy).

    Iterative Gaussian-weighted centroid (mean shift) of spots starting at the
    pixels (r0, c0) of the background-subtracted image ``sig``; each step is
    clipped to 1 px; pixels outside the image count as zero.
    """
    pad = half + 2
    sig_padded = np.pad(np.asarray(sig, dtype=np.float64), pad, mode="constant")
    offs = np.arange(-half, half + 1, dtype=float)
    ioffs = np.arange(-half, half + 1)
    r = np.asarray(r0).astype(float).copy()
    c = np.asarray(c0).astype(float).copy()
    inv2s2 = 1.0 / (2.0 * sigma_w * sigma_w)
    active = np.ones(r.size, dtype=bool)
    H, W = sig.shape
    for _ in range(max_iterations):
        if not active.any():
            break
        ia = np.nonzero(active)[0]
        rb = np.clip(np.rint(r[ia]).astype(np.int64), 0, H - 1)
        cb = np.clip(np.rint(c[ia]).astype(np.int64), 0, W - 1)
        P = _patches(sig_padded, pad, rb, cb, ioffs)
        dy = (rb - r[ia])[:, None, None] + offs[None, :, None]
        dx = (cb - c[ia])[:, None, None] + offs[None, None, :]
        if ring_radius > 0:
            rho = np.sqrt(dy * dy + dx * dx)
            w = np.exp(-((rho - ring_radius) ** 2) * inv2s2) / np.maximum(rho, 0.5) * P
        else:
            w = np.exp(-(dy * dy + dx * dx) * inv2s2) * P
        s = w.sum(axis=(1, 2))
        ok = s > 0
        sr = np.where(ok, (w * dy).sum(axis=(1, 2)) / np.where(ok, s, 1.0), 0.0)
        sc = np.where(ok, (w * dx).sum(axis=(1, 2)) / np.where(ok, s, 1.0), 0.0)
        sr = np.clip(sr, -1.0, 1.0)
        sc = np.clip(sc, -1.0, 1.0)
        r[ia] += sr
        c[ia] += sc
        done = (np.abs(sr) < tolerance) & (np.abs(sc) < tolerance)
        active[ia[done | ~ok]] = False
    return r, c


def _local_maxima_numpy(img, threshold, half):
    """Slow reference of :func:`granmri.tracers._kernels.local_maxima` (scipy maximum filter)."""
    peak = (img == ndimage.maximum_filter(img, size=2 * half + 1, mode="nearest")) & (img > threshold)
    r, c = np.nonzero(peak)
    return r.astype(np.int64), c.astype(np.int64)


def _photometry_numpy(sig, r, c, radius):
    """Slow reference of :func:`granmri.tracers._kernels.photometry`: aperture sums and
    radii of gyration (positive part) within ``radius`` px of float positions."""
    ah = int(np.ceil(radius))
    pad = ah + 1
    sig_p = np.pad(np.asarray(sig, dtype=np.float64), pad, mode="constant")
    ioffs = np.arange(-ah, ah + 1)
    rb = np.clip(np.rint(r).astype(np.int64), 0, sig.shape[0] - 1)
    cb = np.clip(np.rint(c).astype(np.int64), 0, sig.shape[1] - 1)
    P = _patches(sig_p, pad, rb, cb, ioffs)
    dy = (rb - r)[:, None, None] + ioffs[None, :, None]
    dx = (cb - c)[:, None, None] + ioffs[None, None, :]
    rr2 = dy * dy + dx * dx
    aperture = rr2 <= radius * radius
    mass = (P * aperture).sum(axis=(1, 2))
    Ppos = np.clip(P, 0, None) * aperture
    tot = Ppos.sum(axis=(1, 2))
    gyr = np.sqrt(np.where(tot > 0, (Ppos * rr2).sum(axis=(1, 2)) / np.where(tot > 0, tot, 1), 0) / 2.0)
    return mass, gyr


def disc_profile(r_px, radius_px, sigma_px):
    """Radial profile of a disc with Gaussian-blurred edges, 1 at the centre.

    ``[erf((R - r) / (sqrt(2) s)) + erf((R + r) / (sqrt(2) s))] / (2 erf(R / (sqrt(2) s)))``:
    the profile of a 1-D box of half-width R blurred by a Gaussian of s, taken along
    the radius.  It is exactly a Gaussian of s for R -> 0 and a sharp disc for
    s -> 0, and within a few per cent of a 2-D disc blurred by a Gaussian between
    (for R >> s the error is of order s^2 / R^2 at the edge).  It is the template of
    the fit of :func:`locate`: a closed form, cheap to fit to the stacked spots.

    Parameters
    ----------
    r_px : array_like
        Distances from the centre, px.
    radius_px : float
        Disc radius R, px (0: a Gaussian of ``sigma_px``).
    sigma_px : float
        Edge blur s, px (> 0).

    Returns
    -------
    numpy.ndarray
        The profile at ``r_px``, 1 at the centre.
    """
    from scipy.special import erf

    r = np.abs(np.asarray(r_px, dtype=float))
    R, s = float(radius_px), float(sigma_px)
    if not (s > 0 and R >= 0):
        raise ValueError(f"disc_profile: sigma_px must be > 0 and radius_px >= 0, got {sigma_px!r}, {radius_px!r}")
    k = 1.0 / (np.sqrt(2.0) * s)
    if R * k < 1e-3:
        return np.exp(-0.5 * (r / s) ** 2)
    return (erf((R - r) * k) + erf((R + r) * k)) / (2.0 * erf(R * k))


@dataclass(frozen=True)
class SpotProfile:
    """The radial profile of the spots of an image (:func:`measure_profile`): a disc of
    ``radius_px`` with edges blurred by ``sigma_px`` (:func:`disc_profile`; a Gaussian
    when the radius is 0).

    ``n_spots`` is the number of spots it was measured on (0: given, not measured);
    ``stack_rms_px`` the first estimate of the rms radius whose stacking radius
    (``3 stack_rms_px + 2``) it was measured at (NaN: given).
    """

    radius_px: float
    sigma_px: float
    n_spots: int = 0
    stack_rms_px: float = float("nan")

    def __post_init__(self):
        if not (np.isfinite(self.radius_px) and self.radius_px >= 0):
            raise ValueError(f"SpotProfile: radius_px must be >= 0 px, got {self.radius_px!r}")
        if not (np.isfinite(self.sigma_px) and self.sigma_px > 0):
            raise ValueError(f"SpotProfile: sigma_px must be > 0 px, got {self.sigma_px!r}")

    @property
    def rms_px(self):
        """Root-mean-square radius along one axis, px: sqrt(R^2 / 4 + sigma^2)."""
        return float(np.sqrt(0.25 * self.radius_px ** 2 + self.sigma_px ** 2))

    @property
    def diameter_px(self):
        """Equivalent diameter, px: 4 rms (the disc's diameter for a sharp disc)."""
        return 4.0 * self.rms_px

    @property
    def is_gaussian(self):
        """True when the disc is smaller than its blur (the profile is nearly Gaussian)."""
        return self.radius_px < self.sigma_px

    def __call__(self, r_px):
        """The profile at distances ``r_px`` (1 at the centre)."""
        return disc_profile(r_px, self.radius_px, self.sigma_px)

    def window(self):
        """(inner, outer) radius of the fit window, px: weight 1 within the disc plus 2
        sigma, a smoothstep taper over the next max(1.5, sigma) px."""
        w_in = self.radius_px + 2.0 * self.sigma_px
        return w_in, w_in + max(1.5, self.sigma_px)


def _template_tables(profile, du=0.02, engine="numba"):
    """The fit's template tables: (T, dT/du, du, w_in, w_out), T = the profile on the
    grid u = k du from 0 to its window's outer radius + 2 px (u = rho / lam <= w_out
    inside the window), its derivative by central differences (0 at u = 0)."""
    w_in, w_out = profile.window()
    if engine == "numba":
        from granmri.tracers._spot_kernels import template_tables

        n = np.arange(0.0, w_out + 2.0, du).size  # the grid of the reference
        t, d = template_tables(float(profile.radius_px), float(profile.sigma_px), float(du), n)
        return t, d, du, w_in, w_out
    u = np.arange(0.0, w_out + 2.0, du)
    t = profile(u)
    d = np.gradient(t, du)
    d[0] = 0.0
    return t, d, du, w_in, w_out


def _axis_autocorrelation_numpy(img, lags):
    """Slow reference of :func:`granmri.tracers._spot_kernels.axis_autocorrelation`."""
    a = np.asarray(img, dtype=np.float64)
    H, W = a.shape
    return np.array([0.5 * ((a[:, :W - l] * a[:, l:]).mean() + (a[:H - l] * a[l:]).mean()) for l in lags])


def _autocorrelation_rms(sig, max_lag=40, engine="numba"):
    """Per-axis rms radius of the spots from the image's autocorrelation, px.

    For sparse spots the autocorrelation near zero lag is the sum of the spots'
    autocorrelations (white noise only adds to lag 0, which is left out); its
    half-maximum radius is 1.64 times the per-axis rms radius for a Gaussian
    (1.665) as for a sharp disc (1.616).  The zero-lag value is extrapolated from a
    Gaussian fit of the lags above 0.  The autocorrelation is taken along the two
    axes only (the mean-subtracted image's products at lags 1, 2, ... until it falls
    below a quarter of lag 1; the baseline is the median at lags L/2, 3L/4 and L,
    L = min(max_lag, rows / 3, cols / 3)): a few lags of the direct sum cost less than
    the 2-D FFT, and for spots at random orientations the axes see the radial mean.
    """
    H, W = sig.shape
    L = int(min(max_lag, H // 3, W // 3))
    if L < 3:
        return np.nan
    a = sig.astype(np.float32)
    a -= np.float32(a.mean())
    if engine == "numba":
        from granmri.tracers._spot_kernels import autocorrelation_halfwidth

        hw = float(autocorrelation_halfwidth(a, L))
    else:
        hw = _autocorrelation_halfwidth_numpy(a, L)
    if not np.isfinite(hw):
        return np.nan
    # 1.08: the axis estimate's measured bias (0.83-1.0 of the fitted profile's rms over the
    # families of benchmarks/bench_tracers.py, 0.92 typical; a start: the profile fit follows)
    return float(1.08 * hw / 1.64)


def _autocorrelation_halfwidth_numpy(a, L):
    """Slow reference of :func:`granmri.tracers._spot_kernels.autocorrelation_halfwidth`:
    the half-maximum lag of the axis autocorrelation of the mean-subtracted float32
    image ``a`` (px; nan when undefined), the lags computed one at a time from 1 until
    the profile falls below a quarter of lag 1 (or lag ``L``)."""
    acf = _axis_autocorrelation_numpy
    base = float(np.median(acf(a, np.array([L // 2, (3 * L) // 4, L], dtype=np.int64))))
    prof = np.zeros(L + 1)
    prof[1] = acf(a, [1])[0] - base
    if not prof[1] > 0:
        return np.nan
    k = 1
    while k < L:
        k += 1
        prof[k] = acf(a, [k])[0] - base
        if prof[k] <= 0.25 * prof[1]:
            break
    p1 = prof[1]
    # lags from 1 down to a quarter of lag 1: log-linear in r^2 for a Gaussian
    lags = np.arange(1, k + 1)
    vals = prof[1:k + 1]
    ok = vals > 0
    if ok.sum() >= 2:  # straight line log(ac) = icpt + slope r^2 (closed form, no LAPACK)
        x, y = lags[ok] ** 2.0, np.log(vals[ok])
        slope = ((x - x.mean()) * (y - y.mean())).sum() / ((x - x.mean()) ** 2).sum()
        icpt = y.mean() - slope * x.mean()
        a0 = np.exp(icpt) if slope < 0 else p1
    else:
        a0 = 2.0 * p1
    a0 = max(a0, p1)
    # half-maximum radius by linear interpolation
    below = np.nonzero(prof[1:k + 1] < 0.5 * a0)[0]
    if below.size == 0:
        return np.nan
    j = below[0] + 1
    if j == 1:
        return float(np.clip(0.5 * a0 / max(a0 - p1, 1e-30), 0.3, 1.0))
    y0, y1 = prof[j - 1], prof[j]
    return float((j - 1) + (y0 - 0.5 * a0) / (y0 - y1))


def _background_surface(img, level, noise, block, engine="numba"):
    """A smooth background of ``img``: bilinear interpolation of block medians, or the
    constant ``level`` when their smooth part (a quadratic surface over 12 blocks or
    more) spans less than 0.4 noise sigma or 6 of its standard errors (fewer blocks:
    when the medians span less than one noise sigma)."""
    H, W = img.shape
    nb_r, nb_c = max(1, H // block), max(1, W // block)
    if nb_r * nb_c < 4:
        return level
    br, bc = H // nb_r, W // nb_c
    if engine == "numba":
        from granmri.tracers._spot_kernels import block_medians

        med = block_medians(np.ascontiguousarray(img, dtype=np.float64), nb_r, br, nb_c, bc)
    else:
        med = _block_medians_numpy(img, nb_r, br, nb_c, bc)
    if nb_r * nb_c >= 12:
        # flat unless the smooth part of the block medians (a quadratic surface over the
        # blocks) spans more than 0.4 noise sigma and 6 of its standard errors (the
        # medians' scatter about it, noise and spots, times sqrt(6 / blocks)): a smooth
        # background, not the blocks' spots, makes it vary
        if engine == "numba":
            from granmri.tracers._spot_kernels import block_surface_span

            good, span, scatter = block_surface_span(med)
        else:
            good, span, scatter = _block_surface_span_numpy(med)
        if good and span < max(0.4 * noise, 6.0 * scatter * np.sqrt(6.0 / med.size)):
            return level
    elif np.ptp(med) < noise:  # few blocks: the medians' range
        return level
    yc = (np.arange(nb_r) + 0.5) * br - 0.5
    xc = (np.arange(nb_c) + 0.5) * bc - 0.5
    # block coordinates of every pixel (the border half-blocks extrapolate linearly: one
    # ghost block on each side, continuing the first and last differences)
    ry = (np.arange(H) - yc[0]) / br + 1.0
    rx = (np.arange(W) - xc[0]) / bc + 1.0
    pad = np.pad(med, 1, mode="edge")
    if nb_r > 1:
        pad[0, 1:-1], pad[-1, 1:-1] = 2 * med[0] - med[1], 2 * med[-1] - med[-2]
    if nb_c > 1:
        pad[:, 0], pad[:, -1] = 2 * pad[:, 1] - pad[:, 2], 2 * pad[:, -2] - pad[:, -3]
    iy, fy = _linear_index(ry, pad.shape[0])
    ix, fx = _linear_index(rx, pad.shape[1])
    if engine == "numba":
        from granmri.tracers._spot_kernels import bilinear_rows_cols

        return bilinear_rows_cols(pad, iy, fy, ix, fx)
    return _bilinear_numpy(pad, iy, fy, ix, fx)


def _block_surface_span_numpy(med):
    """Slow reference of :func:`granmri.tracers._spot_kernels.block_surface_span`."""
    nb_r, nb_c = med.shape
    by, bx = np.meshgrid(np.linspace(-1, 1, nb_r), np.linspace(-1, 1, nb_c), indexing="ij")
    x, y = bx.ravel(), by.ravel()
    coef, good = _quadratic_surface_numpy(x, y, med.ravel().astype(float), np.ones(med.size, bool), 6)
    if not good:
        return False, 0.0, 0.0
    fit = coef[0] + coef[1] * x + coef[2] * y + coef[3] * x * x + coef[4] * x * y + coef[5] * y * y
    return True, float(np.ptp(fit)), float(np.std(med.ravel() - fit))


def _block_medians_numpy(img, nb_r, br, nb_c, bc):
    """Slow reference of :func:`granmri.tracers._spot_kernels.block_medians`: the median
    of every other row and column (a quarter of the pixels) of each of the nb_r x nb_c
    blocks of br x bc pixels."""
    sub = img[:nb_r * br, :nb_c * bc].reshape(nb_r, br, nb_c, bc)[:, ::2, :, ::2]
    return np.median(sub.transpose(0, 2, 1, 3).reshape(nb_r, nb_c, -1), axis=2)


def _bilinear_numpy(grid, iy, fy, ix, fx):
    """Slow reference of :func:`granmri.tracers._spot_kernels.bilinear_rows_cols`."""
    rows = grid[iy] * (1.0 - fy)[:, None] + grid[iy + 1] * fy[:, None]  # separable, no BLAS
    return rows[:, ix] * (1.0 - fx)[None, :] + rows[:, ix + 1] * fx[None, :]


def _linear_index(u, n):
    """Lower grid index and fraction of linear interpolation at the fractional indices
    ``u`` on a grid of ``n >= 2`` points (clamped to the grid)."""
    u = np.clip(u, 0.0, n - 1.0)
    i = np.minimum(u.astype(np.int64), n - 2)
    return i, u - i


def _fit_disc_profile(r, v, wts, R0, s0, iterations=20):
    """Least-squares a + b disc_profile(r; R, s) to the binned profile (r, v) with
    weights ``wts`` (Levenberg-Marquardt on R >= 0, projected, and log s; a and b
    solved in closed form at each trial).  Returns (R, s)."""
    w2 = wts * wts
    S0 = w2.sum()
    Sv = (w2 * v).sum()

    def cost(R, q):
        t = disc_profile(r, R, np.exp(q))
        St, Stt, Stv = (w2 * t).sum(), (w2 * t * t).sum(), (w2 * t * v).sum()
        det = S0 * Stt - St * St
        if det <= 0:
            return np.inf, None
        a = (Stt * Sv - St * Stv) / det
        b = (S0 * Stv - St * Sv) / det
        res = wts * (a + b * t - v)
        return float(res @ res), res

    R, q = max(R0, 0.0), np.log(s0)
    c0, res = cost(R, q)
    if res is None:
        return np.nan, np.nan
    mu = 1e-2
    hR, hq = 1e-4 * max(1.0, s0), 1e-4
    for _ in range(iterations):
        _, rR = cost(R + hR, q)
        _, rq = cost(R, q + hq)
        if rR is None or rq is None:
            break
        J = np.column_stack([(rR - res) / hR, (rq - res) / hq])
        JtJ = J.T @ J
        g = J.T @ res
        improved = False
        for _ in range(8):
            try:
                step = np.linalg.solve(JtJ + mu * np.diag(np.diag(JtJ) + 1e-12), -g)
            except np.linalg.LinAlgError:
                break
            R1, q1 = max(R + step[0], 0.0), q + step[1]
            c1, r1 = cost(R1, q1)
            if c1 < c0:
                dc = c0 - c1
                R, q, c0, res = R1, q1, c1, r1
                mu = max(mu / 3.0, 1e-6)
                improved = True
                break
            mu *= 4.0
        if not improved or dc <= 1e-7 * c0 or (R == 0.0 and abs(step[1]) < 1e-5):
            break
    return float(R), float(np.exp(q))


def measure_profile(sig, rows_px, cols_px, rms_px, *, max_spots=60, order=None, retry=False, engine="numba"):
    """The spots' radial profile from the stacked brightest isolated spots.

    The pixels within ``3 rms_px + 2`` px of each spot centre (spots whose nearest
    neighbour is farther than twice that radius; the first ``max_spots`` in
    ``order``) are binned by distance; a + b :func:`disc_profile` (radius, sigma) is
    fitted to the binned mean (least squares, Levenberg-Marquardt).

    Parameters
    ----------
    sig : numpy.ndarray
        Background-subtracted image, bright spots.
    rows_px, cols_px : array_like
        Spot centres (sub-pixel), px.
    rms_px : float
        A first estimate of the per-axis rms radius, px (sets the stacking radius).
    max_spots : int
        Most spots stacked.
    order : array_like, optional
        Spot indices, brightest first (default: the given order).
    retry : bool
        When fewer than 3 spots are isolated at ``rms_px`` although 3 or more are
        given, stack again at half of it (a scale far too large, e.g. an
        autocorrelation widened by a dense or clustered field, isolates almost no
        spot of a dense field; :func:`locate` with no diameter given).
    engine : {"numba", "numpy"}
        The profile fit's kernel or its slow numpy reference.

    Returns
    -------
    SpotProfile or None
        The profile, its ``stack_rms_px`` the scale it was stacked at (``rms_px`` or,
        after a retry, half of it); None with fewer than 3 usable spots at every scale
        tried.
    """
    r = np.asarray(rows_px, float)
    c = np.asarray(cols_px, float)
    if r.size < 3 or not np.isfinite(rms_px) or rms_px <= 0:
        return None
    for scale in ((rms_px, 0.5 * rms_px) if retry else (rms_px,)):
        iso, h, r_fit, dr = _stack_selection(r, c, scale, sig.shape, max_spots, order, engine)
        if iso is None:
            continue
        if engine == "numba":
            from granmri.tracers._spot_kernels import radial_bins

            cnt, srho, sval = radial_bins(sig, r[iso], c[iso], h, r_fit, dr)
        else:
            cnt, srho, sval = _radial_bins_numpy(sig, r[iso], c[iso], h, r_fit, dr)
        fit = _fit_binned_profile(cnt, srho, sval, scale, engine)
        if fit is not None:
            return SpotProfile(fit[0], fit[1], int(iso.size), float(scale))
    return None


def _unmeasured_profile(r, c, rms_px, shape, retried, engine="numba"):
    """The template where :func:`measure_profile` measured none at the candidates (r, c):
    a Gaussian of the scale's rms ``rms_px`` (the diameter's or the autocorrelation's;
    ``n_spots`` 0, :func:`locate`'s ``attrs["profile_measured"]`` False).  Where there is
    nothing to stack (fewer than 3 candidates: a sparse slice, whose few noise candidates
    may converge on its spots) or the stack of noise candidates fits no profile (a slice
    without spots) that is the expected case.  Where most candidates are within the
    smallest stacking radius of another (a median nearest-neighbour distance of at most
    ``3 rms + 2`` px at the smallest scale) and none is isolated at ``rms_px`` nor
    (``retried``) at half of it, the field is denser than either scale resolves: a RuntimeWarning
    names the scales tried, and the image is still located with the scale it has (the
    only measurement of it; a scan's other slices are not lost to an error)."""
    scales = (rms_px, 0.5 * rms_px) if retried else (rms_px,)
    dense = r.size >= 3 and np.median(_nearest_distances(r, c, engine)) \
        <= 3.0 * scales[-1] + 2.0  # most candidates within the smallest stacking radius of another
    if dense and all(_stack_selection(r, c, s, shape, 60, None, engine)[0] is None for s in scales):
        import warnings

        tried = " and ".join(f"{s:.3g} px" for s in scales)
        warnings.warn(f"locate: no 3 of the {r.size} candidates are isolated at the spot scales tried "
                      f"(rms {tried}): the spot profile is not measured; a Gaussian of rms {rms_px:.3g} px "
                      "(the scale given or the autocorrelation's) is used", RuntimeWarning, stacklevel=3)
    return SpotProfile(0.0, rms_px)


def _nearest_distances(r, c, engine="numba"):
    """Distance from every point (r, c) to its nearest other point, px (inf when alone)."""
    if engine == "numba":
        from granmri.tracers._spot_kernels import nearest_distances

        return nearest_distances(np.asarray(r, np.float64), np.asarray(c, np.float64))
    return _nearest_distances_numpy(r, c)


def _nearest_distances_numpy(r, c):
    """Slow reference of :func:`granmri.tracers._spot_kernels.nearest_distances` (a k-d tree)."""
    if np.size(r) < 2:
        return np.full(np.size(r), np.inf)
    pts = np.column_stack([r, c]).astype(float)
    return cKDTree(pts).query(pts, k=2)[0][:, 1]


def _stack_selection(r, c, rms_px, shape, max_spots, order, engine="numba"):
    """The spots :func:`measure_profile` stacks: (indices or None with fewer than 3, the
    half-width ``h`` of their squares, the stacking radius ``3 rms_px + 2`` and the
    radius bin, px)."""
    r_fit = 3.0 * rms_px + 2.0
    h = int(np.ceil(r_fit))
    dr = max(0.1, min(0.25, rms_px / 6.0))
    dnn = _nearest_distances(r, c, engine)
    idx = np.arange(r.size) if order is None else np.asarray(order)
    iso = idx[dnn[idx] > 2.0 * r_fit]
    if iso.size < 3:
        iso = idx[dnn[idx] > r_fit]
    if iso.size < 3:
        return None, h, r_fit, dr
    iso = iso[:max_spots]
    H, W = shape
    iso = iso[(r[iso] >= h) & (r[iso] <= H - 1 - h) & (c[iso] >= h) & (c[iso] <= W - 1 - h)]
    return (iso if iso.size >= 3 else None), h, r_fit, dr


def _fit_binned_profile(cnt, srho, sval, rms_px, engine="numba"):
    """(R, s) of a + b :func:`disc_profile` fitted to the radius bins (counts, sums of
    radii and of values), started from R = 1.2 rms_px, s = 0.6 rms_px; None when the fit
    fails or is out of bounds (s < 0.2, s > 4 rms_px + 2 or R > 6 rms_px + 4, twice
    the stacking radius)."""
    good = cnt > 0
    rmean = srho[good] / cnt[good]
    vmean = sval[good] / cnt[good]
    wts = np.sqrt(cnt[good])
    if engine == "numba":
        from granmri.tracers._spot_kernels import fit_profile

        R, s = fit_profile(rmean, vmean, wts * wts, 1.2 * rms_px, 0.6 * rms_px, 20)
    else:
        R, s = _fit_disc_profile(rmean, vmean, wts, 1.2 * rms_px, 0.6 * rms_px, iterations=20)
    if not (np.isfinite(R) and np.isfinite(s)) or s < 0.2 or s > 4.0 * rms_px + 2.0 or R > 6.0 * rms_px + 4.0:
        return None
    return float(R), float(s)


def _start_locking(rms_px, weight_px):
    """Size of the pull of a Gaussian-weighted centroid (weight w = ``weight_px``) to the
    pixel centres on a Gaussian spot of rms s = ``rms_px``: L = exp(-2 pi^2 q^2), the first
    alias of the product of weight and spot (rms q, q^-2 = s^-2 + w^-2) sampled at whole
    pixels.  The centroid's fixed point on a spot at offset m from a pixel centre is off
    by -4 pi q^2 (s^2 + w^2) / w^2 L sin(2 pi m) (Poisson summation, to first order in L):
    L is 5e-5 for 1 px spots at a matched weight, 0.017 at 0.6 px with the floor 0.7 px
    (0.073 px off at m = 1/4)."""
    q2 = rms_px * rms_px * weight_px * weight_px / (rms_px * rms_px + weight_px * weight_px)
    return float(np.exp(-2.0 * np.pi * np.pi * q2))


def _self_consistent_profile(sig, r, c, prof, order, *, max_spots=60, iterations=6, engine="numba"):
    """The profile of :func:`measure_profile` measured again about the stacked spots'
    fitted centres until it no longer changes (rms within 0.5 %, at most ``iterations``).

    The starts (Gaussian-weighted centroids, weight ``max(rms, 0.7)`` px) of undersampled
    spots (rms below ~0.9 px, :func:`_start_locking` above 1e-3) are pulled to their pixel
    centres, and the stack about pixel-locked centres reads narrow and flat-topped (a
    disc; 4.6 % narrow at 0.6 px and SNR 100), whose template locks the fitted centres in
    turn.  A fit with the spots' own profile has no such pull, so the same spots are
    stacked again about the centres the fit gives with the profile (fixed size, from the
    same starts) and the profile refitted.  ``order``: spot indices, brightest first (as
    for :func:`measure_profile`).

    Returns the profile (``prof`` itself where no refit succeeds).
    """
    if engine == "numba":
        from granmri.tracers._spot_kernels import fit_spots, radial_bins
    else:
        fit_spots, radial_bins = _fit_spots_numpy, _radial_bins_numpy
    r = np.asarray(r, float)
    c = np.asarray(c, float)
    iso, h, r_fit, dr = _stack_selection(r, c, prof.rms_px, sig.shape, max_spots, order, engine)
    if iso is None:
        return prof
    H, W = sig.shape
    for _ in range(int(iterations)):
        tab_t, tab_d, du, w_in, w_out = _template_tables(prof, engine=engine)
        fits = fit_spots(sig, r[iso], c[iso], tab_t, tab_d, du, w_in, w_out, False, 1.0, 1.0, 10, 1e-3,
                         0.0, -np.inf)
        fr, fc = fits[:, 0], fits[:, 1]
        ok = (fits[:, 6] >= 0) & (np.hypot(fr - r[iso], fc - c[iso]) <= 1.0) \
            & (fr >= h) & (fr <= H - 1 - h) & (fc >= h) & (fc <= W - 1 - h)
        if ok.sum() < 3:
            break
        fit = _fit_binned_profile(*radial_bins(sig, fr[ok], fc[ok], h, r_fit, dr), prof.rms_px, engine)
        if fit is None:
            break
        new = SpotProfile(fit[0], fit[1], int(ok.sum()))
        done = abs(new.rms_px / prof.rms_px - 1.0) < 0.005
        prof = new
        if done:
            break
    return prof


def _radial_bins_numpy(sig, r, c, h, r_fit, dr):
    """Slow reference of :func:`granmri.tracers._spot_kernels.radial_bins`: counts, sums
    of radii and of values of the pixels within ``r_fit`` of the centres (r, c) (in the
    squares of half-width ``h`` px around their pixels), in radius bins of ``dr`` px."""
    rb = np.rint(r).astype(np.int64)
    cb = np.rint(c).astype(np.int64)
    offs = np.arange(-h, h + 1)
    P = sig[rb[:, None, None] + offs[None, :, None], cb[:, None, None] + offs[None, None, :]]
    dy = (rb - r)[:, None, None] + offs[None, :, None]
    dx = (cb - c)[:, None, None] + offs[None, None, :]
    rho = np.hypot(dy, dx).ravel()
    sel = rho < r_fit
    rho, val = rho[sel], P.ravel()[sel]
    bi = (rho / dr).astype(np.int64)
    n = int(r_fit / dr) + 1
    return (np.bincount(bi, minlength=n).astype(float), np.bincount(bi, rho, minlength=n),
            np.bincount(bi, val, minlength=n))


def _fit_spots_numpy(sig, r0, c0, tab_t, tab_d, du, w_in, w_out, fit_size, lam_lo, lam_hi, max_iterations,
                     tolerance, size_amplitude=0.0, min_start=-np.inf):
    """Slow reference of :func:`granmri.tracers._spot_kernels.fit_spots` (numpy per spot)."""
    H, W = sig.shape
    out = np.zeros((np.size(r0), 8))
    u_tab = np.arange(tab_t.size) * du

    def table(tab, u):
        return np.where(u < u_tab[-1], np.interp(u, u_tab, tab), 0.0)

    def taper(rho, r1, r2):
        x = np.clip((r2 - rho) / (r2 - r1), 0.0, 1.0)
        return x * x * (3.0 - 2.0 * x)

    def window(cy, cx, lam):
        half = int(np.ceil(w_out + 0.5))
        rb, cb = int(np.rint(cy)), int(np.rint(cx))
        ys = np.arange(rb - half, rb + half + 1)
        xs = np.arange(cb - half, cb + half + 1)
        ys, xs = ys[(ys >= 0) & (ys < H)], xs[(xs >= 0) & (xs < W)]
        Y, X = np.meshgrid(ys, xs, indexing="ij")
        dy, dx = Y - cy, X - cx
        rho = np.hypot(dy, dx)
        w = taper(rho, w_in, w_out)
        m = w > 0
        return dy[m], dx[m], rho[m], w[m], sig[Y[m], X[m]]

    for k in range(np.size(r0)):
        cy, cx, lam = float(r0[k]), float(c0[k]), 1.0
        failed, it_done = False, 0
        dy, dx, rho, w, v = window(cy, cx, lam)
        t = table(tab_t, rho / lam)
        s0, s1, s11, sy, s1y = w.sum(), (w * t).sum(), (w * t * t).sum(), (w * v).sum(), (w * t * v).sum()
        det = s0 * s11 - s1 * s1
        if s0 <= 0 or abs(det) < 1e-300:
            failed = True
            a = b = 0.0
        else:
            a = (s11 * sy - s1 * s1y) / det
            b = (s0 * s1y - s1 * sy) / det
        sig_b = b * np.sqrt(max(s11 - s1 * s1 / s0, 0.0)) if not failed else 0.0
        skipped = not failed and sig_b < min_start
        npar = 5 if (fit_size and not failed and sig_b >= size_amplitude) else 4
        last, converged = (cy, cx, lam), max_iterations == 0  # the window of the last step
        for it in range(1, max_iterations + 1):
            if failed or skipped:
                break
            last = (cy, cx, lam)
            dy, dx, rho, w, v = window(cy, cx, lam)
            u = rho / lam
            t, d = table(tab_t, u), table(tab_d, u)
            g = np.where(rho > 1e-12, -b * d / (lam * np.where(rho > 1e-12, rho, 1.0)), 0.0)
            J = np.column_stack([np.ones_like(t), t, g * dy, g * dx, -b * d * u / lam])[:, :npar]
            res = v - a - b * t
            A = (J * w[:, None]).T @ J
            A[np.diag_indices(npar)] *= 1.0 + 1e-9
            try:
                step = np.linalg.solve(A, (J * w[:, None]).T @ res)
            except np.linalg.LinAlgError:
                failed = True
                break
            a += step[0]
            b += step[1]
            dr, dc = np.clip(step[2], -1, 1), np.clip(step[3], -1, 1)
            cy += dr
            cx += dc
            lam_prev = lam
            if npar == 5:
                lam = min(max(lam + np.clip(step[4], -0.25, 0.25), lam_lo), lam_hi)
            it_done = it
            if abs(dr) < tolerance and abs(dc) < tolerance:
                converged = abs(lam - lam_prev) < tolerance
                break
        # the matched filter in the window of the last step (converged: centre and size
        # within the tolerance of the final ones), else at the final centre
        wy, wx, wl = last if converged and not (failed or skipped) else (cy, cx, lam)
        dy, dx, rho, w, v = window(wy, wx, wl)
        t = table(tab_t, rho / wl)
        s22 = ((w * t) ** 2).sum()
        wt = (w * t * v).sum() / np.sqrt(s22) if s22 > 0 else 0.0
        tc = t - ((w * t).sum() / w.sum() if w.sum() > 0 else 0.0)
        den = ((w * tc) ** 2).sum()
        free = b * (w * tc * tc).sum() / np.sqrt(den) if den > 0 else 0.0
        out[k] = (cy, cx, a, b, lam, wt, -1.0 if failed else (-2.0 if skipped else float(it_done)), free)
    return out


# below this fitted amplitude (noise units) the noise dominates a spot's position: its
# centre is refitted with the smoother template of :func:`_faint_profile`
_FAINT_SNR = 8.0


def _faint_profile(profile):
    """The smoother template the faint spots' centres are refitted with: the profile
    with its blur raised to at least 0.8 px (a disc) or 1.0 px (a Gaussian,
    :attr:`SpotProfile.is_gaussian`).

    The fit's fixed points on white pixel noise (``benchmarks/bench_tracers.py
    --subpixel-study``) are flat within about 1 % for such templates; sharper ones
    prefer some sub-pixel offsets (a disc of R 1.92 with a 0.55 px edge +6 % within a
    tenth of a pixel of the integers, a Gaussian of 0.8 px -11 %).
    """
    floor = 1.0 if profile.is_gaussian else 0.8
    if profile.sigma_px >= floor:
        return profile
    return SpotProfile(profile.radius_px, floor, profile.n_spots, profile.stack_rms_px)


def _refit_faint(sig, r, c, amp_snr, prof, r0, c0, max_drift, kappa, fit_spots, engine="numba"):
    """The centres of the detected spots whose fitted amplitude ``amp_snr`` (noise
    units) is below :data:`_FAINT_SNR` refitted with :func:`_faint_profile`'s template
    (fixed size, one Gauss-Newton step from their fits; ``fit_spots`` the engine's
    kernel): (rows, cols, kappa), kappa the tilt coefficient per
    spot (:func:`_window_integrals`; the refitted spots take their template's).  A refit
    that fails, or moves farther than ``max_drift`` px from the candidate (r0, c0),
    keeps its first centre."""
    faint = amp_snr < _FAINT_SNR
    soft = _faint_profile(prof)
    if not faint.any() or soft is prof:
        return r, c, kappa
    tab_t, tab_d, du, w_in, w_out = _template_tables(soft, engine=engine)
    # one Gauss-Newton step (tolerance 1 px: the step is clipped at 1 px, so the fit stops
    # after it, one pass over the window): the first fit is close (~0.04 px), and a step
    # leaves an error second order in that
    res = fit_spots(sig, r[faint].astype(np.float64), c[faint].astype(np.float64), tab_t, tab_d, du, w_in, w_out,
                    False, 1.0, 1.0, 1, 1.0, np.inf, -np.inf)
    rf, cf = res[:, 0], res[:, 1]
    good = (res[:, 6] >= 0) & np.isfinite(rf) & np.isfinite(cf) & (res[:, 3] > 0) \
        & (np.hypot(rf - r0[faint], cf - c0[faint]) <= max_drift)
    r, c = np.array(r, np.float64), np.array(c, np.float64)
    idx = np.nonzero(faint)[0][good]
    r[idx], c[idx] = rf[good], cf[good]
    k = np.full(r.size, float(kappa))
    k[idx] = _window_integrals(soft, (tab_t, tab_d, du), engine)["kappa"]
    return r, c, k


def _window_integrals(profile, tables=None, engine="numba"):
    """Integrals of the fit window (:meth:`SpotProfile.window`, taper ``w``) and the
    template ``T`` and its derivative, as radial integrals on the 0.02 px
    grid (the template tables' grid, :func:`_template_tables`, given or computed): a
    dict of

    - ``background``: the matched filter's response to a unit background,
      sum w T / sqrt(sum (w T)^2);
    - ``free``: the ratio of a spot's significance with the local background free,
      b sum w Tc^2 / sqrt(sum w^2 Tc^2) (Tc = T - <T>_w), to its matched-filter
      significance b sum w T^2 / sqrt(sum (w T)^2) (about 0.75 for a Gaussian of 1 px);
    - ``lam``: var(dX/dx) of the normalised matched filter X (kernel K = w T),
      sum (dK/dx)^2 / sum K^2 (1 / (2 sigma^2) for a Gaussian of sigma), px^-2;
    - ``kappa``: the tilt coefficient, px^2: a spot whose brightness is multiplied by
      (1 + g . (x - c)) (a smooth coil sensitivity S, g = grad S / S) is fitted with the
      symmetric template off its centre by ``kappa g``, kappa = -sum w x T dT/dx / sum w
      (dT/dx)^2 = -int w rho^2 T T' / int w rho T'^2 (sigma^2 for a Gaussian of sigma).
    """
    w_in, w_out = profile.window()
    if tables is None:
        tables = _template_tables(profile, engine=engine)
    tab_t, tab_d, h = tables[0], tables[1], tables[2]
    if engine == "numba":
        from granmri.tracers._spot_kernels import window_integrals

        vals = window_integrals(tab_t, tab_d, float(h), float(w_in), float(w_out))
        return dict(zip(("background", "free", "lam", "kappa"), map(float, vals)))
    n = int(np.ceil(w_out / h))
    rho = np.arange(n) * h + 0.5 * h  # midpoints of the tables' grid
    x = np.clip((w_out - rho) / (w_out - w_in), 0.0, 1.0)
    w = x * x * (3.0 - 2.0 * x)
    t = 0.5 * (tab_t[:n] + tab_t[1:n + 1])
    dt = 0.5 * (tab_d[:n] + tab_d[1:n + 1])
    da = 2.0 * np.pi * h * rho  # area elements, px^2
    K = w * t
    kk = np.sqrt((K * K * da).sum())
    tc = t - (K * da).sum() / (w * da).sum()
    free = (w * tc * tc * da).sum() / np.sqrt((w * w * tc * tc * da).sum())
    dK = np.gradient(K, h)
    den = (w * dt * dt * rho).sum()
    return {"background": float((K * da).sum() / kk),
            "free": float(free / ((K * t * da).sum() / kk)),
            "lam": float(0.5 * (dK * dK * da).sum() / (kk * kk)),
            "kappa": float(-(w * rho * rho * t * dt).sum() / den) if den > 0 else 0.0}


def _quadratic_surface(r, c, v, ok, shape, min_spots=30, engine="numba"):
    """A quadratic surface in (row, col) fitted to the values ``v`` of the spots ``ok``
    (robust: spots beyond 3 robust sigma of the first fit dropped): (coef, x, y, L),
    the six coefficients over the spots' scaled coordinates x, y = (c, r) - centre) / L,
    or None with fewer than ``min_spots`` spots (or a singular fit)."""
    ok = np.asarray(ok, dtype=bool)
    if ok.sum() < min_spots:
        return None
    H, W = shape
    L = 0.5 * max(H, W)
    y, x = (r - 0.5 * (H - 1)) / L, (c - 0.5 * (W - 1)) / L
    v = np.where(ok, v, 0.0).astype(np.float64)
    if engine == "numba":
        from granmri.tracers._spot_kernels import quadratic_surface

        coef, good = quadratic_surface(np.asarray(x, np.float64), np.asarray(y, np.float64), v, ok, int(min_spots))
    else:
        coef, good = _quadratic_surface_numpy(x, y, v, ok, min_spots)
    return (coef, x, y, L) if good else None


def _quadratic_surface_numpy(x, y, v, ok, min_spots):
    """Slow reference of :func:`granmri.tracers._spot_kernels.quadratic_surface`."""
    A = np.column_stack([np.ones_like(x), x, y, x * x, x * y, y * y])

    def lsq(m):  # normal equations of a 6-term surface (einsum: no threaded BLAS for tiny products)
        Am = A[m]
        return np.linalg.solve(np.einsum("ij,ik->jk", Am, Am) + 1e-12 * np.eye(6), np.einsum("ij,i->j", Am, v[m]))

    if ok.sum() < min_spots:
        return np.zeros(6), False
    try:
        coef = lsq(ok)
        res = v - np.einsum("ij,j->i", A, coef)
        sel = ok & (np.abs(res) < 3.0 * 1.4826 * max(float(np.median(np.abs(res[ok]))), 1e-12))
        if sel.sum() < min_spots:
            return coef, False
        return lsq(sel), True
    except np.linalg.LinAlgError:
        return np.zeros(6), False


def _surface_values(fit):
    """The values of a :func:`_quadratic_surface` fit at its spots."""
    coef, x, y, _ = fit
    return coef[0] + coef[1] * x + coef[2] * y + coef[3] * x * x + coef[4] * x * y + coef[5] * y * y


def _sensitivity_gradient(r, c, amp, shape, min_spots=30, engine="numba"):
    """grad S / S at each spot (rows, cols; 1/px) from a quadratic surface fitted to the
    logarithm of the fitted amplitudes (:func:`_quadratic_surface`), or None with fewer
    than ``min_spots`` spots."""
    ok = amp > 0
    fit = _quadratic_surface(r, c, np.log(np.where(ok, amp, 1.0)), ok, shape, min_spots, engine)
    if fit is None:
        return None
    coef, x, y, L = fit
    gx = (coef[1] + 2 * coef[3] * x + coef[4] * y) / L
    gy = (coef[2] + coef[4] * x + 2 * coef[5] * y) / L
    return gy, gx


def _background_outside(sig, r, c, radius, engine="numba"):
    """(level, noise, skewness, fraction) of the pixels of ``sig`` farther than
    ``radius`` px from every point (r, c) (:func:`_robust_stats` of a quarter of them;
    ``fraction``: of the image's pixels), or (0, 0, 0, 1) when fewer than a quarter of
    the pixels are left."""
    if engine == "numba":
        from granmri.tracers._spot_kernels import outside_pixels

        vals, n_grid = outside_pixels(sig, np.asarray(r, np.float64), np.asarray(c, np.float64), float(radius), 2)
    else:
        vals, n_grid = _outside_pixels_numpy(sig, r, c, radius, 2)
    if vals.size < max(16, n_grid // 4):
        return 0.0, 0.0, 0.0, 1.0
    level, noise, skew = _robust_stats(vals, engine)
    return level, noise, skew, float(vals.size / n_grid)


def _outside_pixels_numpy(sig, r, c, radius, step):
    """Slow reference of :func:`granmri.tracers._spot_kernels.outside_pixels`."""
    H, W = sig.shape
    h = int(np.ceil(radius))
    o = np.arange(-h, h + 1)
    oy, ox = np.meshgrid(o, o, indexing="ij")
    disc = oy * oy + ox * ox <= radius * radius
    oy, ox = oy[disc], ox[disc]
    rb = np.rint(np.asarray(r, float)).astype(np.int64)
    cb = np.rint(np.asarray(c, float)).astype(np.int64)
    mask = np.zeros((H + 2 * h, W + 2 * h), dtype=bool)
    mask[(rb[:, None] + oy[None, :] + h), (cb[:, None] + ox[None, :] + h)] = True
    mask = mask[h:h + H, h:h + W]
    free = ~mask[::step, ::step]
    return sig[::step, ::step][free].astype(np.float64), free.size


def _hard_core(r, c, confident, separation, min_spots=30, engine="numba"):
    """The spacing the ``confident`` spots keep (a hard core), px: 0.75 times the 5 %
    quantile of their nearest-neighbour distances where at least ``min_spots`` are
    confident and it exceeds 1.5 ``separation`` (spots placed apart, as seeds in a
    sparse layer or a benchmark's hard-core layout; randomly placed or touching spots
    have neighbours down to a diameter), else ``separation``."""
    if confident.sum() < min_spots:
        return float(separation)
    nn = _nearest_distances(r[confident], c[confident], engine)
    q = int(0.05 * (nn.size - 1))
    core = 0.75 * float(np.partition(nn, q)[q])  # (the 5 % quantile)
    return core if core > 1.5 * separation else float(separation)


def _drop_within(r, c, score, ok, radius, engine="numba"):
    """``ok`` without the candidates of which one of higher ``score`` is within ``radius``
    (:func:`_drop_close` among the candidates ``ok``)."""
    idx = np.nonzero(ok)[0]
    keep = _drop_close(r[idx], c[idx], score[idx], radius, engine)
    ok = ok.copy()
    ok[idx[~keep]] = False
    return ok


def _noise_area(sig, r, c, separation, margin, engine="numba"):
    """Pixels of ``sig`` where a noise maximum can be a detection of :func:`locate`: at
    least ``margin`` px inside the border and farther than ``separation`` px from every
    spot (r, c) (a maximum within the separation of a brighter spot is dropped; every
    other pixel of the image counts, the windows of the noise candidates too): the
    fraction of the image's pixels farther than the separation from every spot (on a
    grid of every other row and column) times the pixels inside the margin."""
    H, W = sig.shape
    m = max(0.0, float(margin))
    inner = max(H - 2.0 * m, 0.0) * max(W - 2.0 * m, 0.0)
    if inner == 0.0:
        return 0.0
    grid = np.zeros(((H + 1) // 2, (W + 1) // 2))  # the grid's pixels, at half the scale
    r2, c2, s2 = 0.5 * np.asarray(r, np.float64), 0.5 * np.asarray(c, np.float64), 0.5 * float(separation)
    if engine == "numba":
        from granmri.tracers._spot_kernels import outside_pixels

        vals, n_grid = outside_pixels(grid, r2, c2, s2, 1)
    else:
        vals, n_grid = _outside_pixels_numpy(grid, r2, c2, s2, 1)
    return float(vals.size) / n_grid * inner


def _false_detections(integrals, u, area_px, rayleigh_kernel=None, engine="numba"):
    """Expected number of noise maxima of the matched filter above ``u`` (noise sigmas)
    in ``area_px`` pixels: the Euler-characteristic density of a smooth Gaussian field,
    ``area lambda u exp(-u^2 / 2) / (2 pi)^(3/2)``, lambda = var(dX/dx) of the
    normalised matched filter (``integrals``: :func:`_window_integrals` of the
    template).  Against the noise maxima the fit keeps in 150 images of 256 x 256 px of
    Gaussian noise, for templates of 0.6-3.8 px rms at bars 3.8-4.4: the counts are
    0.6-1.05 times the model (the larger templates below it); with locate itself,
    1.05-1.1 times for a Gaussian of 1 px (tests/granmri/tracers/test_location.py).  On
    the Rayleigh floor of a magnitude image (``rayleigh_kernel``: the filter's
    normalised pixel weights and their counts, :func:`_pixel_kernel`) the filter's tail is heavier: its
    exceedance probability at ``u`` (:func:`_rayleigh_sum_tail`) is that of a Gaussian at
    an equivalent level, at which the density is taken."""
    u = np.asarray(u, dtype=float)
    if rayleigh_kernel is not None:
        u = _rayleigh_equivalent(rayleigh_kernel, u, engine=engine)
    return area_px * integrals["lam"] * u * np.exp(-0.5 * u * u) / (2.0 * np.pi) ** 1.5


def _pixel_kernel(tab_t, du, w_in, w_out):
    """The matched filter's pixel weights (template times taper, :func:`_template_tables`)
    about a pixel centre, normalised to unit sum of squares: the pixels of a noise
    maximum of the filter (its heaviest-tailed position on a skewed floor), as (the
    weights of one quadrant's offsets, how many pixels of the four quadrants have each)."""
    h = int(np.ceil(w_out))
    o = np.arange(0, h + 1)
    rho = np.sqrt((o[:, None] ** 2 + o[None, :] ** 2).ravel().astype(float))
    n = ((2 - (o[:, None] == 0)) * (2 - (o[None, :] == 0))).ravel().astype(float)  # mirror images
    x = np.clip((w_out - rho) / (w_out - w_in), 0.0, 1.0)
    k = x * x * (3.0 - 2.0 * x) * np.interp(rho / du, np.arange(tab_t.size), tab_t) * (rho < w_out)
    keep = k > 0
    k, n = k[keep], n[keep]
    return k / np.sqrt((n * k * k).sum()), n


_RAYLEIGH_MEAN, _RAYLEIGH_SD = np.sqrt(np.pi / 2.0), np.sqrt(2.0 - np.pi / 2.0)  # unit Rayleigh
# the level and noise :func:`robust_background` measures on a unit Rayleigh floor (the mean
# and standard deviation within 3.5 MAD of its median, by quadrature): below the true
# 1.2533 and 0.6551, so the noise's matched-filter values read 1.5 % high
_RAYLEIGH_ROBUST_LEVEL, _RAYLEIGH_ROBUST_SD = 1.24788, 0.64520


def _rayleigh_log_mgf(x):
    """log M, (log M)' and (log M)'' of the unit Rayleigh distribution's moment
    generating function M(x) = 1 + x q(x), q = sqrt(2 pi) exp(x^2 / 2) Phi(x), x >= 0."""
    from scipy.special import ndtr

    q = np.sqrt(2.0 * np.pi) * np.exp(0.5 * x * x) * ndtr(x)  # (x <= ~25 here: no overflow)
    dq = x * q + 1.0
    den = 1.0 + x * q
    num = q * (1.0 + x * x) + x  # M'
    dnum = dq * (1.0 + x * x) + 2.0 * x * q + 1.0
    return np.log(den), num / den, (dnum * den - num * (q + x * dq)) / (den * den)


def _rayleigh_sum_tail(k, y, counts=None, iterations=30):
    """P(Y > y) of Y = sum_j k_j X_j, X_j independent standardised Rayleigh variables
    (the floor of a magnitude image) and sum k_j^2 = 1 (``counts``: how many terms have
    each weight, default one): the Lugannani-Rice saddlepoint approximation (Newton on
    the cumulant generating function's slope).  Against 2e6 Monte Carlo sums of
    Gaussian kernels of 0.3-1.5 px at y = 3-5: within the Monte Carlo's error (5 % at
    4e-5)."""
    k = np.asarray(k, float)[None, :]
    n = np.ones_like(k) if counts is None else np.asarray(counts, float)[None, :]
    nk, nkk = n * k, n * k * k
    y = np.atleast_1d(np.asarray(y, float))[:, None]
    m, sd = _RAYLEIGH_MEAN, _RAYLEIGH_SD
    t = y.copy()
    for _ in range(int(iterations)):
        _, l1, l2 = _rayleigh_log_mgf(k * t / sd)
        c1 = (nk * (l1 - m)).sum(axis=1, keepdims=True) / sd
        c2 = (nkk * l2).sum(axis=1, keepdims=True) / (sd * sd)
        step = (c1 - y) / c2
        t = np.maximum(t - step, 1e-9)
        if np.all(np.abs(step) < 1e-6):
            break
    l0, _, l2 = _rayleigh_log_mgf(k * t / sd)
    cgf = (n * l0 - nk * t * m / sd).sum(axis=1, keepdims=True)
    w = np.sqrt(np.maximum(2.0 * (t * y - cgf), 1e-300))
    v = t * np.sqrt((nkk * l2).sum(axis=1, keepdims=True)) / sd
    from scipy.special import ndtr

    p = ndtr(-w) + np.exp(-0.5 * w * w) / np.sqrt(2.0 * np.pi) * (1.0 / v - 1.0 / w)
    return np.clip(p[:, 0], 1e-300, 1.0)


def _rayleigh_equivalent(kernel, u, nodes=4, engine="numba"):
    """The Gaussian level of the same exceedance probability as the filter of pixel
    weights ``kernel`` (:func:`_pixel_kernel`) on a Rayleigh floor at ``u``
    (:func:`_rayleigh_sum_tail`; ``u`` in
    units of the level and noise :func:`robust_background` measures on it; at most
    ``nodes`` levels evaluated, linear between them: it is smooth in u)."""
    from scipy.special import ndtri

    u = np.minimum(np.asarray(u, dtype=float), 12.0)  # (beyond 12 no floor makes a noise maximum)
    lo, hi = float(u.min()), float(u.max())
    x = np.linspace(lo, hi, nodes) if hi > lo else np.array([lo])
    # the filter's value in units of the measured (robust) level and noise: sd_r / sd times
    # the standardised sum, plus the level's offset times the filter's sum of weights
    k, n = kernel
    y = (x - (_RAYLEIGH_MEAN - _RAYLEIGH_ROBUST_LEVEL) / _RAYLEIGH_ROBUST_SD * float(np.sum(n * k))) \
        * _RAYLEIGH_ROBUST_SD / _RAYLEIGH_SD
    if engine == "numba":
        from granmri.tracers._kernels import rayleigh_sum_tail

        p = rayleigh_sum_tail(np.ascontiguousarray(k, np.float64), np.ascontiguousarray(n, np.float64),
                              np.ascontiguousarray(y, np.float64), _RAYLEIGH_MEAN, _RAYLEIGH_SD, 30)
    else:
        p = _rayleigh_sum_tail(k, y, n)
    g = -ndtri(p)
    return np.interp(u, x, g) if x.size > 1 else np.full(u.shape, g[0])


def _bar_above_cap(snr, cap, integrals, area_px, rayleigh_kernel=None, engine="numba"):
    """The bar where even the cap ``cap`` leaves mostly noise (its expected noise maxima
    above :data:`_FALSE_FRACTION` of the detections ``snr`` above it, e.g. a slice above
    or below the material): the lowest of the detections' own values at which the
    expected noise maxima above it are at most that fraction of the detections above
    it, or infinity when none is (the image holds no spot)."""
    s = np.sort(np.asarray(snr, float)[np.asarray(snr) >= cap])[::-1]
    if s.size == 0:
        return np.inf
    e = _false_detections(integrals, s, area_px, rayleigh_kernel, engine)
    good = np.nonzero(e <= _FALSE_FRACTION * np.arange(1, s.size + 1))[0]
    return float(s[good[-1]]) if good.size else np.inf


def _drop_close(r, c, score, separation, engine="numba"):
    """Mask of the points kept when, of two points at most ``separation`` apart, the one of
    lower score is dropped (greedy, highest score first)."""
    if engine == "numba":
        from granmri.tracers._spot_kernels import drop_close

        return drop_close(np.asarray(r, np.float64), np.asarray(c, np.float64), np.asarray(score, np.float64),
                          float(separation))
    return _drop_close_numpy(r, c, score, separation)


def _drop_close_numpy(r, c, score, separation):
    """Slow reference of :func:`granmri.tracers._spot_kernels.drop_close` (a k-d tree)."""
    keep = np.ones(r.size, dtype=bool)
    if r.size < 2:
        return keep
    tree = cKDTree(np.column_stack([r, c]).astype(float))
    pairs = tree.query_pairs(separation, output_type="ndarray")
    if len(pairs) == 0:
        return keep
    involved = np.unique(pairs)  # most points have no close neighbour
    nbrs = {int(i): [] for i in involved}
    for i, j in pairs.tolist():
        nbrs[i].append(j)
        nbrs[j].append(i)
    for a in involved[np.argsort(-score[involved], kind="stable")].tolist():  # highest first
        if keep[a]:
            for j in nbrs[a]:
                keep[j] = False
    return keep


def _detect(sig, noise, sigma_d, threshold, separation_px, engine, factor=3.5):
    """Local maxima of ``sig`` smoothed by a Gaussian of ``sigma_d`` above ``threshold``
    (default ``factor`` sigma of the smoothed noise), no two within ``separation_px``:
    (rows, cols, heights, smoothed image, threshold used, smoothed-noise factor), the
    factor being the smoothed noise per unit pixel noise, 1 / (2 sqrt(pi) sigma_d)."""
    sig32 = sig.astype(np.float32)
    if sigma_d <= 0:
        sm = sig32
    elif engine == "numba":
        from granmri.tracers._spot_kernels import gaussian_smooth

        sm = gaussian_smooth(sig32, float(sigma_d), 3.0)
    else:
        sm = ndimage.gaussian_filter(sig32, sigma_d, mode="nearest", truncate=3.0)
    sm_noise = 1.0 / (2.0 * np.sqrt(np.pi) * sigma_d) if sigma_d > 0 else 1.0
    if threshold is None:
        threshold = factor * noise * sm_noise
    r0, c0, hgt = _maxima(sm, threshold, separation_px, engine)
    return r0, c0, hgt, sm, float(threshold), sm_noise


def _maxima(sm, threshold, separation_px, engine):
    """Local maxima of the smoothed image ``sm`` above ``threshold``, no two within
    ``separation_px`` (the higher kept): (rows, cols, heights)."""
    ptp = float(np.ptp(sm))
    if ptp <= 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    threshold = max(float(threshold), 1e-6 * ptp)
    half_sep = max(1, int(np.floor(separation_px / 2)))
    if engine == "numba":
        from granmri.tracers._kernels import local_maxima

        r0, c0 = local_maxima(sm, np.float32(threshold), half_sep)
    else:
        r0, c0 = _local_maxima_numpy(sm, threshold, half_sep)
    hgt = sm[r0, c0].astype(float)
    keep = _drop_close(r0, c0, hgt, separation_px, engine)  # plateaus and close pairs: keep the higher maximum
    return r0[keep].astype(np.int64), c0[keep].astype(np.int64), hgt[keep]


def locate(
    image,
    diameter_px=None,
    *,
    invert=False,
    profile=None,
    pixel_size=None,
    threshold=None,
    minmass=None,
    min_snr=None,
    separation_px=None,
    noise_size_px=None,
    weight_sigma_px=None,
    refine=True,
    max_iterations=20,
    tolerance_px=None,
    binary=None,
    min_area_px=None,
    max_drift_px=None,
    kernel="fit",
    ring_width_px=0.8,
    edge_margin_px=None,
    fit_size=True,
    correct_tilt=True,
    smooth_faint=False,
    background="auto",
    engine="numba",
):
    """Locate the tracers of one 2-D image to sub-pixel accuracy, measuring their spots.

    Parameters
    ----------
    image : array_like, shape (rows, cols)
        Grey-level magnitude image (any units; Rician, Gaussian or uniform noise) or
        a binarized image (two values).  Rows are y, columns x.
    diameter_px : float, optional
        Tracer diameter, pixels: the scale of detection (smoothing sigma d / 4), the
        default separation, edge margin and photometry aperture.  Default: measured
        from the image (the autocorrelation's width, then the fitted profile's
        equivalent diameter 4 rms).  The refinement always uses the measured profile.
    invert : bool
        Dark tracers on a bright background (the image is negated first).
    profile : SpotProfile, "gauss" or None
        Template of the fit: None (default) measures it (:func:`measure_profile`);
        "gauss" uses a Gaussian of the measured rms radius; a :class:`SpotProfile`
        is used as given.
    pixel_size : float or (float, float), optional
        Pixel size (row, col), mm per pixel; adds the columns ``x_image, y_image``.
    threshold : float, optional
        Minimum smoothed peak height above the background of a candidate, image
        units (default 3.2 sigma of the smoothed noise with ``kernel="fit"``, whose
        own significance bar decides; 3.5 with the mean-shift kernels).  With
        ``kernel="fit"`` and no threshold given, a second pass follows where many
        candidates are faint (those below 6 sigma outnumber three times the noise
        maxima expected above the first threshold, plus 10): the maxima of the same
        smoothed image above 2.9 sigma on the level and noise of the pixels outside
        the candidates (which faint spots do not raise) are added.
    minmass : float, optional
        Minimum aperture mass (image units x pixels).  Default: none with
        ``kernel="fit"`` (``min_snr`` decides), 5 noise sigma of the aperture sum
        with the mean-shift kernels.
    min_snr : float, optional
        ``kernel="fit"``: minimum matched-filter signal-to-noise ratio of a spot
        (the fitted profile correlated with the image at the spot's centre, over its
        noise; background and noise measured outside every candidate's window, the
        level raised where a quadratic surface of the fitted local backgrounds is
        higher).  Default: measured from the image.  On a flat background, the lowest
        bar from 3.8 (steps of 0.025) at which the expected number of noise maxima
        above it (the Euler-characteristic density of the matched filter's Gaussian
        field; on the Rayleigh floor of a magnitude image, skewness > 0.3, at the
        Gaussian level of the filter's saddlepoint tail there) in the area where a
        noise maximum can be a detection (inside the edge margin, farther than the
        separation from every spot) is at most 0.9 % of the spots above it and the
        spots it adds outnumber those maxima; never above 4.5 (5 on the Rayleigh
        floor), the bar kept when a background surface was subtracted, except where
        even that cap leaves the detections mostly noise (a slice without spots): the
        bar then rises to the lowest detection at which the fraction holds, or past
        them all (an empty table).  Where at least 30 spots above the cap keep a
        spacing (0.75 of the 5 % quantile of their nearest-neighbour distances,
        beyond 1.5 separations), of two candidates closer than it the fainter is
        dropped and that spacing replaces the separation in the area.  A given value
        is used as the bar.  Spots must also have an amplitude with the local
        background free within 1.5 sigma of what a spot at the bar (at most the cap)
        would have (with a background surface: at least the bar minus 1.5).
    separation_px : float, optional
        Minimum distance between two spots, pixels (default the diameter).
    noise_size_px : float, optional
        Standard deviation of the detection smoothing, pixels (default the spots'
        rms radius, a matched filter; 0: none).
    weight_sigma_px : float, optional
        Gaussian weight of the centroid, pixels (default ``0.35 * diameter``).
    refine : bool
        Refine (True) or keep the pixel of the maximum (False).
    max_iterations : int
        Maximum iterations of the centroid and of the fit.
    tolerance_px : float, optional
        Stop when a spot's position changes less than this, pixels (default 5e-3 for
        the fit, whose last step is then at most a few thousandths of a pixel off its
        fixed point, 1e-3 for the mean-shift kernels).
    binary : bool, optional
        Treat the image as binarized (connected-blob centroids).  Default: detected
        (exactly two distinct values).
    min_area_px : float, optional
        Binarized images: smallest blob kept, pixels.
    max_drift_px : float, optional
        Drop spots whose refined centre moved farther than this from the maximum,
        pixels (default half the diameter, at least 1.5 px).
    kernel : {"fit", "gauss", "ring"}
        Refinement: ``"fit"`` (default), the least-squares fit of the measured
        profile started from the Gaussian-weighted centroid; ``"gauss"``, the
        Gaussian-weighted centroid alone (mean shift); ``"ring"``, the centroid
        polished with the ring kernel of a disc of the diameter.  See
        docs/mri-speed-accuracy.md.
    ring_width_px : float
        Edge width of the ring kernel, pixels.
    edge_margin_px : float, optional
        Drop spots centred closer than this to the image border, pixels (default
        half the diameter; 0 keeps all).
    fit_size : bool
        ``kernel="fit"``: fit a size factor per spot (spots of one image differ in
        size, e.g. seeds cut by a slice; it is orthogonal to the centre), for the spots
        whose starting amplitude is at least 10 times its noise (a faint spot's size
        is noise).
    correct_tilt : bool
        ``kernel="fit"``: correct the centres for a smooth brightness gradient across
        the image (a coil sensitivity), measured from the fitted amplitudes (a
        quadratic surface of their logarithm, at least 30 spots): the symmetric
        template sees a tilted spot off its centre by kappa grad S / S
        (kappa = sigma^2 for a Gaussian).
    smooth_faint : bool
        ``kernel="fit"``: refit the centres of the detected spots whose fitted
        amplitude is below :data:`_FAINT_SNR` times the noise with a smoother template
        (:func:`_faint_profile`), starting from their fits; their other columns stay.
        Where noise dominates the position, a template sharp on the pixel grid makes
        the fit prefer some sub-pixel offsets (pixel locking): on the reference
        dataset's faint detections the excess within a tenth of a pixel of the
        integers falls from +4.7 to +1.8 +- 1.2 % (their truth +1.3 %), RMS unchanged;
        but it costs ~11 % CPU where every spot is faint (SNR 3), and where the sharp
        template is the spots' own it raises their RMS by ~7 %, so it is off by default
        (``benchmarks/bench_tracers.py --subpixel-study``).
    background : {"auto", "flat"}
        ``"auto"``: subtract a smooth background surface (block medians) when the
        image has one; ``"flat"``: a constant level.
    engine : {"numba", "numpy"}
        Compiled kernels (default) or the slow numpy references.

    Returns
    -------
    pandas.DataFrame
        One row per tracer: ``x_px`` (column), ``y_px`` (row) in pixels (pixel
        centres at integers), ``mass`` (integrated brightness above background in
        the aperture of radius ``diameter / 2 + 0.5``), ``size`` (radius of
        gyration, px), ``signal`` (the fitted peak amplitude above the local
        background with ``kernel="fit"``, else the smoothed peak height), plus
        ``x_image, y_image`` (mm, image frame) when ``pixel_size`` is given.
        ``attrs``: ``background`` (level), ``noise`` (sigma), ``diameter_px`` (used),
        ``profile_radius_px``, ``profile_sigma_px`` (the fitted template),
        ``profile_measured`` (False: given, or a Gaussian of the scale where no 3
        spots could be stacked, with a RuntimeWarning when 3 or more candidates were
        there but none isolated at the scale nor at half of it), ``min_snr``
        (the bar used; infinite where the image holds no spot).
        Empty (with these columns) when nothing is found, for example on a blank or
        saturated (constant) image.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise ValueError(f"locate: image must be 2-D (rows, cols), got shape {img.shape}")
    if diameter_px is not None and (not np.isfinite(diameter_px) or diameter_px <= 1):
        raise ValueError(f"locate: diameter_px must be > 1 pixel (or None: measured), got {diameter_px!r}")
    pixel_size = pixel_pair(pixel_size)
    if engine not in ("numba", "numpy"):
        raise ValueError(f"locate: engine must be 'numba' or 'numpy', got {engine!r}")
    if kernel not in ("fit", "gauss", "ring"):
        raise ValueError(f"locate: kernel must be 'fit', 'gauss' or 'ring', got {kernel!r}")
    if background not in ("auto", "flat"):
        raise ValueError(f"locate: background must be 'auto' or 'flat', got {background!r}")
    if not (profile is None or profile == "gauss" or isinstance(profile, SpotProfile)):
        raise ValueError(f"locate: profile must be None, 'gauss' or a SpotProfile, got {profile!r}")
    if img.size == 0:
        return _empty(pixel_size)
    if tolerance_px is None:
        tolerance_px = 5e-3 if kernel == "fit" else 1e-3
    if not np.all(np.isfinite(img)):
        bad = ~np.isfinite(img)
        img = img.copy()
        img[bad] = np.median(img[~bad]) if (~bad).any() else 0.0
    if invert:
        img = -img
    if binary is None:
        binary = _is_binary(img)
    if binary:
        d_bin = diameter_px
        if d_bin is None:  # from the median blob area
            lo, hi = float(img.min()), float(img.max())
            lab, n = ndimage.label(img > 0.5 * (lo + hi), structure=np.ones((3, 3)))
            areas = np.bincount(lab.ravel())[1:] if n else np.array([np.pi * PAPER_DIAMETER_PX ** 2 / 4])
            d_bin = max(1.5, 2.0 * np.sqrt(np.median(areas[areas >= 2] if (areas >= 2).any() else areas) / np.pi))
        return _locate_binary(img, d_bin, pixel_size, min_area_px, edge_margin_px)
    bg, noise, skew = _robust_stats(img, engine)
    surface = _background_surface(img, bg, noise, max(16, int(4 * (diameter_px or 8.0))), engine) \
        if background == "auto" and noise > 0 else bg
    sig = img - surface
    if not np.isscalar(surface):
        _, noise, skew = _robust_stats(sig, engine)
    attrs = {"background": bg, "noise": noise, "background_surface": not np.isscalar(surface)}
    if isinstance(profile, SpotProfile):
        rms0 = profile.rms_px
    elif diameter_px is not None:
        rms0 = 0.25 * float(diameter_px)
    else:
        rms0 = _autocorrelation_rms(sig, engine=engine)
        if not np.isfinite(rms0):
            rms0 = 0.25 * PAPER_DIAMETER_PX
    rms0 = float(np.clip(rms0, 0.5, 25.0))
    if engine == "numba":
        from granmri.tracers._kernels import photometry, weighted_centroid
        from granmri.tracers._spot_kernels import fit_spots
    else:
        photometry, weighted_centroid, fit_spots = _photometry_numpy, _weighted_centroid_numpy, _fit_spots_numpy

    def edge_margin(d):
        """The margin (px) beside the image border where a located spot is cut by it."""
        return 0.5 * float(d) if edge_margin_px is None else float(edge_margin_px)

    def detect_and_centre(rms):
        d = float(diameter_px) if diameter_px is not None else 4.0 * rms
        sep = float(separation_px) if separation_px is not None else d
        sd = float(noise_size_px) if noise_size_px is not None else max(rms, 0.7)
        # the fit's own significance decides later: candidates from 3.2 smoothed sigma
        r0, c0, hgt, sm, thr, smn = _detect(sig, noise, sd, threshold, sep, engine, 3.2 if kernel == "fit" else 3.5)
        det.update(sm=sm, threshold=thr, sm_noise=smn, sep=sep, sd=sd)
        return d, sep, sd, r0, c0, hgt

    det = {}
    d, sep, sd, r0, c0, hgt = detect_and_centre(rms0)
    if r0.size == 0:
        return _empty(pixel_size)
    if not refine:
        r, c, sgn = r0.astype(float), c0.astype(float), hgt
    elif kernel in ("gauss", "ring"):
        ws = float(weight_sigma_px) if weight_sigma_px is not None else 0.35 * d
        half = int(np.ceil(max(3.0 * ws, 0.5 * d + 1.0)))
        tol_g = max(float(tolerance_px), 0.02) if kernel == "ring" else float(tolerance_px)
        r, c = weighted_centroid(sig, r0, c0, ws, half, int(max_iterations), tol_g, 0.0)
        if kernel == "ring":  # matched-filter polish of a disc of the diameter
            ring_r = 0.5 * d
            rh = int(np.ceil(ring_r + 3.0 * float(ring_width_px)))
            rr_, cc_ = weighted_centroid(sig, r, c, float(ring_width_px), rh, int(max_iterations),
                                         float(tolerance_px), ring_r)
            moved = np.hypot(rr_ - r, cc_ - c) <= 1.0
            r = np.where(moved, rr_, r)
            c = np.where(moved, cc_, c)
        md = 0.5 * d if max_drift_px is None else float(max_drift_px)
        ok = np.hypot(r - r0, c - c0) <= md
        r, c, sgn = r[ok], c[ok], hgt[ok]
    else:
        def centre(rms, r0, c0):
            ws = float(weight_sigma_px) if weight_sigma_px is not None else max(rms, 0.7)
            half = int(np.ceil(3.0 * ws))
            return weighted_centroid(sig, r0, c0, ws, half, min(int(max_iterations), 4), 0.05, 0.0)  # a start

        rc, cc = centre(rms0, r0, c0)
        if isinstance(profile, SpotProfile):
            prof = profile
        else:
            order = np.argsort(-hgt, kind="stable")
            # only significant candidates are stacked: in a sparse or blank slice the noise
            # candidates would outnumber the spots and make the profile theirs
            order = order[hgt[order] >= 5.0 * noise * det["sm_noise"]]
            prof = measure_profile(sig, rc, cc, rms0, order=order, retry=diameter_px is None, engine=engine)
            if prof is None:
                prof = _unmeasured_profile(rc, cc, rms0, sig.shape, diameter_px is None, engine)
            elif diameter_px is None and abs(prof.rms_px / rms0 - 1.0) > 0.3:
                # the autocorrelation's scale was off: detect again at the measured one
                rms0 = prof.rms_px
                d, sep, sd, r0, c0, hgt = detect_and_centre(rms0)
                if r0.size == 0:
                    return _empty(pixel_size)
                rc, cc = centre(rms0, r0, c0)
            ws0 = float(weight_sigma_px) if weight_sigma_px is not None else max(rms0, 0.7)
            if prof.n_spots and _start_locking(prof.rms_px, ws0) > 1e-3:  # measured about pixel-locked starts
                prof = _self_consistent_profile(sig, rc, cc, prof, np.argsort(-hgt, kind="stable"), engine=engine)
            if profile == "gauss":
                prof = SpotProfile(0.0, prof.rms_px, prof.n_spots)
        if diameter_px is None:
            d = prof.diameter_px
            sep = float(separation_px) if separation_px is not None else d
        tab_t, tab_d, du, w_in, w_out = _template_tables(prof, engine=engine)
        adaptive = min_snr is None
        if adaptive:  # the bar: at most 0.75 % of the detections expected from noise (below)
            min_snr = 3.8
        # candidates whose starting amplitude significance is far below the bar are not
        # fitted (noise: the fit cannot make them significant)
        min_start = (min_snr - 3.0) * noise if noise > 0 else -np.inf
        # the background and noise again from the pixels outside every candidate's
        # window (the spots raised the first estimates: faint ones are then missed)
        level2, noise2, skew2, free_fraction = _background_outside(sig, r0, c0, w_out + 1.0, engine)
        if threshold is None and noise2 > 0 and det["sd"] > 0:
            # Second pass: the first threshold stood on the level and noise of all pixels,
            # which faint spots raise (at SNR 3 by about 0.3 sigma of the smoothed noise);
            # the maxima of the same smoothed image above the threshold on the level and
            # noise outside the candidates are added (their own significance decides).
            # It matters only where faint spots are (the bar is then lowered): when the
            # candidates below 6 sigma (on that level) outnumber three times the noise
            # maxima expected above the first threshold (the Euler-characteristic
            # density of the smoothed noise, lambda = 1 / (4 sd^2)), plus 10.  The
            # candidates then go down to 2.9 sigma.
            smn2 = noise2 * det["sm_noise"]
            u1 = (det["threshold"] - level2) / smn2
            n_noise = float(_false_detections({"lam": 1.0 / (4.0 * det["sd"] ** 2)}, u1, img.size))
            n_faint = int(np.count_nonzero(hgt < level2 + 6.0 * smn2))
            if n_faint > 3.0 * n_noise + 10.0 and level2 + 2.9 * smn2 < det["threshold"]:
                r1, c1, h1 = _maxima(det["sm"], level2 + 2.9 * smn2, det["sep"], engine)
                W_ = img.shape[1]
                new = ~np.isin(r1 * W_ + c1, r0 * W_ + c0)
                if new.any():
                    rn, cn = centre(rms0, r1[new], c1[new])
                    r0, c0, hgt = np.r_[r0, r1[new]], np.r_[c0, c1[new]], np.r_[hgt, h1[new]]
                    rc, cc = np.r_[rc, rn], np.r_[cc, cn]
        res = fit_spots(sig, rc.astype(np.float64), cc.astype(np.float64), tab_t, tab_d, du, w_in, w_out,
                        bool(fit_size), 0.5, 2.0, min(int(max_iterations), 10), float(tolerance_px),
                        10.0 * noise, min_start)
        r, c, amp, mf, nit = res[:, 0], res[:, 1], res[:, 3], res[:, 5], res[:, 6]
        md = max(0.5 * d, 1.5) if max_drift_px is None else float(max_drift_px)
        fitted = (nit >= 0) & np.isfinite(r) & np.isfinite(c)
        # a smooth background residual raises the matched filter (known background) of
        # every spot: a quadratic surface of the fitted local backgrounds removes it
        if noise2 > 0:
            noise, skew = noise2, skew2
            attrs["noise"] = noise
        bg_fit = _quadratic_surface(r, c, res[:, 2], fitted, img.shape, engine=engine)
        # On a flat background the matched filter takes the level of the pixels outside
        # the candidates (the spots raised the first estimate) or, where higher, the
        # quadratic surface of the fitted local backgrounds (its errors at the image
        # border must not make spots): the bar is then lowered where the image has many
        # faint spots (below), and the background-free significance need only be within
        # 1.5 sigma of a spot's at the bar.  A background surface leaves bumps the
        # surfaces miss, which raise the matched filter (known background), not the
        # fitted amplitude: there the level is only raised, the bar is the fixed one and
        # the background-free significance at least the bar minus 1.5 (as before).
        structured = not np.isscalar(surface)
        base = 0.0 if structured else level2
        lev = base if bg_fit is None else np.maximum(_surface_values(bg_fit), base)
        integrals = _window_integrals(prof, (tab_t, tab_d, du), engine)
        bg_response, free_ratio = integrals["background"], integrals["free"]
        if structured:
            free_ratio = 1.0
        mf = mf - lev * bg_response
        snr = mf / noise if noise > 0 else np.where(mf > 0, np.inf, 0.0)
        snr_free = res[:, 7] / noise if noise > 0 else snr
        if adaptive:  # never above the former fixed bars
            u_max = 5.0 if skew > 0.3 else 4.5
            min_snr = u_max if structured else min_snr
        ok = fitted & (np.hypot(r - r0, c - c0) <= md) & (snr >= min_snr)
        if adaptive and not ok.any():
            min_snr = u_max
        if adaptive and ok.any() and min_snr < u_max:
            # the lowest bar on a 0.025 grid at which the expected noise maxima above it
            # (:func:`_false_detections`) are at most 0.9 % of the spots above it, and
            # the spots it adds below u_max outnumber the noise maxima it adds by 3 +
            # twice their expected number (else u_max: a bar lowered for no spot only
            # adds noise; above u_max where even u_max leaves mostly noise)
            # where the confident spots keep a spacing (a hard core), fainter candidates
            # closer than it to one are not spots (dropped), and no noise maximum there counts
            core = _hard_core(r, c, ok & (snr >= u_max), sep, engine=engine)
            if core > sep:  # (few noise maxima are left: the bar may go lower)
                min_snr = _CORE_FLOOR
                ok = _drop_within(r, c, snr, fitted & (np.hypot(r - r0, c - c0) <= md) & (snr >= min_snr), core,
                                  engine)
            grid = np.arange(min_snr, u_max + 1e-9, 0.025)
            okf = ok[None, :] & (snr_free[None, :] >= free_ratio * grid[:, None] - 1.5)
            n_above = (okf & (snr[None, :] >= grid[:, None])).sum(axis=1)
            # noise maxima are counted where a detection can be one: inside the edge
            # margin and farther than the separation (or the hard core) from every spot
            # (one within it is dropped beside the brighter spot)
            area = _noise_area(sig, r[okf[0]], c[okf[0]], core, edge_margin(d), engine)
            kern = _pixel_kernel(tab_t, du, w_in, w_out) if skew > 0.3 else None  # a Rayleigh floor
            e_false = _false_detections(integrals, grid, area, kern, engine)
            good = (e_false <= _FALSE_FRACTION * n_above) & (n_above - n_above[-1] >= 3.0 + 2.0 * (e_false - e_false[-1]))
            if good.any() or e_false[-1] <= _FALSE_FRACTION * n_above[-1]:
                good[-1] = True
                min_snr = float(grid[np.argmax(good)])
            else:  # even the cap leaves mostly noise (a slice without spots): the bar rises
                min_snr = _bar_above_cap(snr[okf[-1]], u_max, integrals, area, kern, engine)
            ok &= snr >= min_snr
        ok_free = snr_free >= free_ratio * (min(min_snr, u_max) if adaptive else min_snr) - 1.5
        ok &= ok_free
        attrs["min_snr"] = float(min_snr)
        r, c, sgn, snr = r[ok], c[ok], amp[ok], snr[ok]
        kappa = integrals["kappa"]
        if smooth_faint and noise > 0:
            r, c, kappa = _refit_faint(sig, r, c, sgn / noise, prof, r0[ok], c0[ok], md, kappa, fit_spots, engine)
        if correct_tilt:  # a smooth sensitivity tilts each spot: the fitted centre moves kappa grad S / S
            g = _sensitivity_gradient(r, c, sgn, img.shape, engine=engine)
            if g is not None:
                r, c = r - kappa * g[0], c - kappa * g[1]
                attrs["sensitivity_range"] = float(np.ptp(np.log(np.clip(sgn, 1e-300, None))))
        keep = _drop_close(r, c, snr, 0.5 * min(sep, d), engine)  # two starts that converged on one spot
        r, c, sgn = r[keep], c[keep], sgn[keep]
        attrs.update(profile_radius_px=prof.radius_px, profile_sigma_px=prof.sigma_px,
                     profile_measured=prof.n_spots > 0)
    attrs["diameter_px"] = d
    # photometry in a circular aperture
    ap = 0.5 * float(d) + 0.5
    mass, gyr = photometry(sig, np.asarray(r, float), np.asarray(c, float), ap)
    if minmass is None and kernel != "fit":
        ah = int(np.ceil(ap))
        oo = np.arange(-ah, ah + 1)
        n_ap = int(((oo[:, None] ** 2 + oo[None, :] ** 2) <= ap * ap).sum())
        minmass = 5.0 * noise * np.sqrt(n_ap)
    keep = mass >= minmass if minmass is not None else np.ones(mass.size, dtype=bool)
    em = edge_margin(d)
    if em > 0:  # spots cut by the image border have biased centres
        keep &= _inside(r, c, img.shape, em)
    cols = [c[keep], r[keep], mass[keep], gyr[keep], np.asarray(sgn, float)[keep]]
    names = list(_COLUMNS)
    if pixel_size is not None:
        cols += [cols[0] * pixel_size[1], cols[1] * pixel_size[0]]
        names += ["x_image", "y_image"]
    df = pd.DataFrame(np.column_stack(cols), columns=names)  # one block: cheaper than a dict of columns
    df.attrs.update(attrs)
    return df
