"""2-D tracer location: sub-pixel centres of the bright tracers in one image.

:func:`locate` finds tracer centres in one 2-D image (grey-level or binarized) to
sub-pixel accuracy: background and noise from robust statistics
(:func:`robust_background`), a light Gaussian smoothing, local maxima above a noise
threshold, then an iterative Gaussian-weighted centroid (mean shift) polished with
the mean-shift kernel of the disc template (a ring at the disc edge: the matched
filter).  The weights are centred on the current sub-pixel estimate, so a constant
background, the pixel grid and the patch edges give no sub-pixel bias (the fixed
point is the maximum of the image correlated with a symmetric kernel, which is the
centre of any symmetric spot).  Binarized images are located as the centroids of
their connected blobs.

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
    "PAPER_PIXEL_MM",
    "PAPER_TRACER_MM",
    "PAPER_DIAMETER_PX",
    "locate",
    "robust_background",
    "pixel_pair",
]

PAPER_PIXEL_MM = 0.156  # in-plane pixel of the paper's acquisition, mm
PAPER_TRACER_MM = 0.75  # poppy seed diameter, mm
PAPER_DIAMETER_PX = PAPER_TRACER_MM / PAPER_PIXEL_MM  # ~4.8 px

_COLUMNS = ["x_px", "y_px", "mass", "size", "signal"]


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
    sub = img[::2, ::2].ravel() if img.size > 4096 else img.ravel()  # a quarter of the pixels is plenty
    med = float(np.median(sub))
    mad = float(np.median(np.abs(sub - med))) * 1.4826
    if mad <= 0:
        return Background(med, 0.0)
    sel = sub[np.abs(sub - med) < 3.5 * mad]
    if sel.size < 16:
        return Background(med, mad)
    return Background(float(sel.mean()), float(sel.std()))


def _is_binary(img):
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


def locate(
    image,
    diameter_px=PAPER_DIAMETER_PX,
    *,
    pixel_size=None,
    threshold=None,
    minmass=None,
    separation_px=None,
    noise_size_px=1.0,
    weight_sigma_px=None,
    refine=True,
    max_iterations=20,
    tolerance_px=1e-3,
    binary=None,
    min_area_px=None,
    max_drift_px=None,
    kernel="ring",
    ring_width_px=0.8,
    edge_margin_px=None,
    engine="numba",
):
    """Locate bright tracers in one 2-D image to sub-pixel accuracy.

    Parameters
    ----------
    image : array_like, shape (rows, cols)
        Grey-level magnitude image (any units; Rician or Gaussian noise) or a
        binarized image (two values).  Rows are y, columns x.
    diameter_px : float
        Tracer diameter, pixels (default: the paper's 0.75 mm seeds at 0.156 mm per
        pixel, about 4.8 px).  Sets the refinement window and the default
        separation.
    pixel_size : float or (float, float), optional
        Pixel size (row, col), mm per pixel; adds the columns ``x_image, y_image``
        (mm, image frame).
    threshold : float, optional
        Minimum smoothed peak height above the background, image units.  Default:
        5 standard deviations of the smoothed background noise.
    minmass : float, optional
        Minimum integrated brightness above the background in the aperture of
        radius ``diameter_px / 2 + 0.5`` px, image units x pixels.  Default: 5 times
        the noise of that aperture sum.
    separation_px : float, optional
        Minimum distance between two maxima, pixels (default ``diameter_px``); the
        weaker of two closer maxima is dropped.
    noise_size_px : float
        Standard deviation of the Gaussian smoothing used for detection, pixels.
    weight_sigma_px : float, optional
        Standard deviation of the Gaussian weight of the centroid, pixels
        (default ``0.35 * diameter_px``).
    refine : bool
        Run the iterative weighted centroid (True) or keep the pixel of the
        maximum (False; for the speed-accuracy table).
    max_iterations : int
        Maximum centroid iterations.
    tolerance_px : float
        Stop when a spot's position changes less than this, pixels.
    binary : bool, optional
        Treat the image as binarized (connected-blob centroids).  Default: detected
        (exactly two distinct values).
    min_area_px : float, optional
        Binarized images: smallest blob kept, pixels (default
        ``max(2, pi (0.2 diameter_px)**2)``).
    max_drift_px : float, optional
        Drop spots whose refined centre moved farther than this from the maximum,
        pixels (default ``diameter_px / 2``).
    edge_margin_px : float, optional
        Drop spots centred closer than this to the image border, pixels (default
        ``diameter_px / 2``: a spot cut by the border has a biased centre; 0 keeps all).
    kernel : {"gauss", "ring"}
        Weight of the iterative centroid: ``"gauss"``, a Gaussian of
        ``weight_sigma_px`` only (converges to the maximum of the Gaussian-smoothed
        image), or ``"ring"`` (default): the Gaussian result polished with a ring
        weight at the disc edge (radius ``diameter_px / 2``, width ``ring_width_px``), the
        mean-shift kernel of the disc template, which converges to the matched-filter
        maximum (about 10 % smaller errors).  Both are unbiased for symmetric spots;
        see docs/mri-speed-accuracy.md.
    ring_width_px : float
        Edge width of the ring kernel, pixels (about the PSF sigma plus the pixel).
    engine : {"numba", "numpy"}
        Refinement and photometry kernels: compiled (default) or the slow numpy
        reference.

    Returns
    -------
    pandas.DataFrame
        One row per tracer: ``x_px`` (column), ``y_px`` (row) in pixels (pixel
        centres at integers), ``mass`` (integrated brightness above background in
        the aperture), ``size`` (radius of gyration, px), ``signal`` (smoothed peak
        height above background), plus ``x_image, y_image`` (mm, image frame: column
        and row times the pixel size) when ``pixel_size`` is given.
        Empty (with these columns) when nothing is found, for example on a blank or
        saturated (constant) image.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise ValueError(f"locate: image must be 2-D (rows, cols), got shape {img.shape}")
    if not np.isfinite(diameter_px) or diameter_px <= 1:
        raise ValueError(f"locate: diameter_px must be > 1 pixel, got {diameter_px!r}")
    pixel_size = pixel_pair(pixel_size)
    if engine not in ("numba", "numpy"):
        raise ValueError(f"locate: engine must be 'numba' or 'numpy', got {engine!r}")
    if img.size == 0:
        return _empty(pixel_size)
    if not np.all(np.isfinite(img)):
        bad = ~np.isfinite(img)
        img = img.copy()
        img[bad] = np.median(img[~bad]) if (~bad).any() else 0.0
    if binary is None:
        binary = _is_binary(img)
    if binary:
        return _locate_binary(img, diameter_px, pixel_size, min_area_px, edge_margin_px)
    b = robust_background(img)
    bg, noise = b.level, b.noise
    sig = img - bg
    attrs = {"background": bg, "noise": noise}
    sig32 = sig.astype(np.float32)
    sm = ndimage.gaussian_filter(sig32, noise_size_px, mode="nearest") if noise_size_px > 0 else sig32
    if threshold is None:
        factor = 1.0 / (2.0 * np.sqrt(np.pi) * noise_size_px) if noise_size_px > 0 else 1.0
        threshold = 5.0 * noise * factor
    ptp = float(np.ptp(sm))
    if ptp <= 0:
        return _empty(pixel_size)
    threshold = max(float(threshold), 1e-6 * ptp)
    if separation_px is None:
        separation_px = float(diameter_px)
    half_sep = int(np.floor(separation_px / 2))
    if engine == "numba":
        from granmri.tracers._kernels import local_maxima

        r0, c0 = local_maxima(sm, np.float32(threshold), half_sep)
    else:
        r0, c0 = _local_maxima_numpy(sm, threshold, half_sep)
    if r0.size == 0:
        return _empty(pixel_size)
    hgt = sm[r0, c0]
    # plateaus and close pairs: keep the higher maximum
    if r0.size > 1:
        tree = cKDTree(np.column_stack([r0, c0]).astype(float))
        pairs = tree.query_pairs(separation_px, output_type="ndarray")
        if len(pairs):
            drop = np.zeros(r0.size, dtype=bool)
            nbrs = [[] for _ in range(r0.size)]
            for i, j in pairs:
                nbrs[i].append(j)
                nbrs[j].append(i)
            for a in np.argsort(-hgt, kind="stable"):  # greedy, highest first
                if not drop[a]:
                    for j in nbrs[a]:
                        drop[j] = True
            r0, c0, hgt = r0[~drop], c0[~drop], hgt[~drop]
    if weight_sigma_px is None:
        weight_sigma_px = 0.35 * float(diameter_px)
    half = int(np.ceil(max(3.0 * weight_sigma_px, 0.5 * diameter_px + 1.0)))
    if engine == "numba":
        from granmri.tracers._kernels import photometry, weighted_centroid
    else:
        photometry, weighted_centroid = _photometry_numpy, _weighted_centroid_numpy
    r0 = r0.astype(np.int64)
    c0 = c0.astype(np.int64)
    if kernel not in ("gauss", "ring"):
        raise ValueError(f"locate: kernel must be 'gauss' or 'ring', got {kernel!r}")
    if refine:
        tol_g = max(float(tolerance_px), 0.02) if kernel == "ring" else float(tolerance_px)  # the ring polish follows
        r, c = weighted_centroid(sig, r0, c0, float(weight_sigma_px), half, int(max_iterations), tol_g, 0.0)
        if kernel == "ring":  # matched-filter polish, started from the Gaussian fixed point
            ring_r = 0.5 * float(diameter_px)
            rh = int(np.ceil(ring_r + 3.0 * float(ring_width_px)))
            rr_, cc_ = weighted_centroid(sig, r, c, float(ring_width_px), rh, int(max_iterations), float(tolerance_px),
                                         ring_r)
            # the kernel starts from the pixel; keep the Gaussian result where it wandered off
            moved = np.hypot(rr_ - r, cc_ - c) <= 1.0
            r = np.where(moved, rr_, r)
            c = np.where(moved, cc_, c)
        if max_drift_px is None:
            max_drift_px = 0.5 * float(diameter_px)
        ok = np.hypot(r - r0, c - c0) <= max_drift_px
        r, c, hgt = r[ok], c[ok], hgt[ok]
    else:
        r, c = r0.astype(float), c0.astype(float)
    # photometry in a circular aperture
    ap = 0.5 * float(diameter_px) + 0.5
    mass, gyr = photometry(sig, r, c, ap)
    ah = int(np.ceil(ap))
    oo = np.arange(-ah, ah + 1)
    n_ap = int(((oo[:, None] ** 2 + oo[None, :] ** 2) <= ap * ap).sum())
    if minmass is None:
        minmass = 5.0 * noise * np.sqrt(n_ap)
    keep = mass >= minmass
    if edge_margin_px is None:
        edge_margin_px = 0.5 * float(diameter_px)
    if edge_margin_px > 0:  # spots cut by the image border have biased centres
        keep &= _inside(r, c, img.shape, edge_margin_px)
    df = pd.DataFrame({"x_px": c[keep], "y_px": r[keep], "mass": mass[keep],
                       "size": gyr[keep], "signal": hgt[keep]})
    df = _add_mm(df, pixel_size)
    df.attrs.update(attrs)
    return df


