"""Tracer location and linking for MRI scans of a sheared granular cell.

Three steps, each a public function:

* :func:`locate` finds tracer centres in one 2-D image (grey-level or binarized)
  to sub-pixel accuracy: background and noise from robust statistics, a light
  Gaussian smoothing, local maxima above a noise threshold, then an iterative
  Gaussian-weighted centroid (mean shift) polished with the mean-shift kernel of
  the disc template (a ring at the disc edge: the matched filter).  The weights
  are centred on the current sub-pixel estimate, so a constant background, the
  pixel grid and the patch edges give no sub-pixel bias (the fixed point is the
  maximum of the image correlated with a symmetric kernel, which is the centre of
  any symmetric spot).
  Binarized images are located as the centroids of their connected blobs.
* :func:`locate_scan` merges the detections of neighbouring slices of one scan
  into one tracer per seed; its height ``z`` comes from the partial-volume
  brightness profile across the slices (forced photometry in the slices above and
  below, mass-weighted height corrected by the sphere-in-slab volume model).
  :func:`locate_series` does this for every scan of a series and converts to the
  cell frame (x along the shear, y across, z up; mm).
* :func:`link` links tracers between successive scans with a displacement
  prediction (a first estimate from a vote over candidate displacements, then the
  measured displacements of the linked tracers, pooled over all scan pairs and
  binned in (y, z)), solving ambiguities with a global assignment
  (:func:`scipy.optimize.linear_sum_assignment` on each connected group of
  candidates) where staying unlinked has a finite cost, so tracers that enter or
  leave the field of view are left unlinked.

Tables are pandas DataFrames with trackpy-compatible columns: ``x, y`` (mm),
``x_px, y_px`` (pixels: column, row), ``mass, size, signal``; :func:`locate_scan`
adds ``z`` (mm), ``slice``, ``n_slices``; :func:`locate_series` adds ``scan``,
``frame``; :func:`link` adds ``particle`` (-1: unlinked) and ``link_cost``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import ndimage
from scipy.spatial import cKDTree

__all__ = [
    "PAPER_PIXEL_MM",
    "PAPER_TRACER_MM",
    "PAPER_DIAMETER_PX",
    "LinkReport",
    "locate",
    "locate_scan",
    "locate_series",
    "estimate_walls",
    "slab_mass_model",
    "predict_table",
    "link",
]

PAPER_PIXEL_MM = 0.156  # in-plane pixel of the paper's acquisition, mm
PAPER_TRACER_MM = 0.75  # poppy seed diameter, mm
PAPER_DIAMETER_PX = PAPER_TRACER_MM / PAPER_PIXEL_MM  # ~4.8 px

_COLUMNS = ["x_px", "y_px", "mass", "size", "signal"]


# --------------------------------------------------------------------------------------
# 2-D location
# --------------------------------------------------------------------------------------


def _empty(pixel_size, extra=()):
    cols = list(_COLUMNS) + list(extra)
    if pixel_size is not None:
        cols += ["x", "y"]
    return pd.DataFrame({c: pd.Series(dtype=float) for c in cols})


def _pixel_pair(pixel_size):
    """(row, col) pixel size in mm from a scalar or a pair."""
    if pixel_size is None:
        return None
    p = np.broadcast_to(np.asarray(pixel_size, dtype=float), (2,))
    if not np.all(np.isfinite(p)) or np.any(p <= 0):
        raise ValueError(f"pixel_size must be positive (mm), got {pixel_size!r}")
    return float(p[0]), float(p[1])


def _robust_background(img):
    """Background level (mean of the background pixels) and noise standard deviation.

    The median and the MAD of the whole image describe the background (tracers
    cover ~10 % of a slice); the mean and standard deviation of the pixels within
    3.5 sigma of the median refine them (the centroid needs the *mean* level).
    """
    sub = img[::2, ::2].ravel() if img.size > 4096 else img.ravel()  # a quarter of the pixels is plenty
    med = float(np.median(sub))
    mad = float(np.median(np.abs(sub - med))) * 1.4826
    if mad <= 0:
        return med, 0.0
    sel = sub[np.abs(sub - med) < 3.5 * mad]
    if sel.size < 16:
        return med, mad
    return float(sel.mean()), float(sel.std())


def _is_binary(img):
    lo, hi = float(img.min()), float(img.max())
    if hi == lo:
        return False
    return bool(np.all((img == lo) | (img == hi)))


def _locate_binary(img, diameter, pixel_size, min_area, edge_margin=None):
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
    if min_area is None:
        min_area = max(2.0, np.pi * (0.2 * diameter) ** 2)
    keep = area >= min_area
    m = 0.5 * float(diameter) if edge_margin is None else float(edge_margin)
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
        df["x"] = df["x_px"] * pixel_size[1]
        df["y"] = df["y_px"] * pixel_size[0]
    return df.reset_index(drop=True)


def _patches(padded, pad, r, c, offs):
    """Gather square patches of ``padded`` around integer centres (r, c) (unpadded coordinates)."""
    R = r[:, None, None] + pad + offs[None, :, None]
    C = c[:, None, None] + pad + offs[None, None, :]
    return padded[R, C]


def _weighted_centroid_numpy(sig, r0, c0, sigma_w, half, max_iterations, tolerance, ring_radius=0.0):
    """Slow reference of :func:`granmri._tracers_kernels.weighted_centroid` (vectorised numpy).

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
    """Slow reference of :func:`granmri._tracers_kernels.local_maxima` (scipy maximum filter)."""
    peak = (img == ndimage.maximum_filter(img, size=2 * half + 1, mode="nearest")) & (img > threshold)
    r, c = np.nonzero(peak)
    return r.astype(np.int64), c.astype(np.int64)


def _photometry_numpy(sig, r, c, radius):
    """Slow reference of :func:`granmri._tracers_kernels.photometry`: aperture sums and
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
    diameter=PAPER_DIAMETER_PX,
    *,
    pixel_size=None,
    threshold=None,
    minmass=None,
    separation=None,
    noise_size=1.0,
    weight_sigma=None,
    refine=True,
    max_iterations=20,
    tolerance=1e-3,
    binary=None,
    min_area=None,
    max_drift=None,
    kernel="ring",
    ring_width=0.8,
    edge_margin=None,
    engine="numba",
):
    """Locate bright tracers in one 2-D image to sub-pixel accuracy.

    Parameters
    ----------
    image : array_like, shape (rows, cols)
        Grey-level magnitude image (any units; Rician or Gaussian noise) or a
        binarized image (two values).  Rows are y, columns x.
    diameter : float
        Tracer diameter, pixels (default: the paper's 0.75 mm seeds at 0.156 mm per
        pixel, about 4.8 px).  Sets the refinement window and the default
        separation.
    pixel_size : float or (float, float), optional
        Pixel size (row, col), mm; adds the columns ``x, y`` in mm.
    threshold : float, optional
        Minimum smoothed peak height above the background, image units.  Default:
        5 standard deviations of the smoothed background noise.
    minmass : float, optional
        Minimum integrated brightness above the background in the aperture of
        radius ``diameter / 2 + 0.5`` px, image units x pixels.  Default: 5 times
        the noise of that aperture sum.
    separation : float, optional
        Minimum distance between two maxima, pixels (default ``diameter``); the
        weaker of two closer maxima is dropped.
    noise_size : float
        Standard deviation of the Gaussian smoothing used for detection, pixels.
    weight_sigma : float, optional
        Standard deviation of the Gaussian weight of the centroid, pixels
        (default ``0.35 * diameter``).
    refine : bool
        Run the iterative weighted centroid (True) or keep the pixel of the
        maximum (False; for the speed-accuracy table).
    max_iterations : int
        Maximum centroid iterations.
    tolerance : float
        Stop when a spot's position changes less than this, pixels.
    binary : bool, optional
        Treat the image as binarized (connected-blob centroids).  Default: detected
        (exactly two distinct values).
    min_area : float, optional
        Binarized images: smallest blob kept, pixels (default
        ``max(2, pi (0.2 diameter)**2)``).
    max_drift : float, optional
        Drop spots whose refined centre moved farther than this from the maximum,
        pixels (default ``diameter / 2``).
    edge_margin : float, optional
        Drop spots centred closer than this to the image border, pixels (default
        ``diameter / 2``: a spot cut by the border has a biased centre; 0 keeps all).
    kernel : {"gauss", "ring"}
        Weight of the iterative centroid: ``"gauss"``, a Gaussian of
        ``weight_sigma`` only (converges to the maximum of the Gaussian-smoothed
        image), or ``"ring"`` (default): the Gaussian result polished with a ring
        weight at the disc edge (radius ``diameter / 2``, width ``ring_width``), the
        mean-shift kernel of the disc template, which converges to the matched-filter
        maximum (about 10 % smaller errors).  Both are unbiased for symmetric spots;
        see docs/mri-speed-accuracy.md.
    ring_width : float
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
        height above background), plus ``x, y`` (mm) when ``pixel_size`` is given.
        Empty (with these columns) when nothing is found, for example on a blank or
        saturated (constant) image.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise ValueError(f"locate: image must be 2-D (rows, cols), got shape {img.shape}")
    if not np.isfinite(diameter) or diameter <= 1:
        raise ValueError(f"locate: diameter must be > 1 pixel, got {diameter!r}")
    pixel_size = _pixel_pair(pixel_size)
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
        return _locate_binary(img, diameter, pixel_size, min_area, edge_margin)
    bg, noise = _robust_background(img)
    sig = img - bg
    attrs = {"background": bg, "noise": noise}
    sig32 = sig.astype(np.float32)
    sm = ndimage.gaussian_filter(sig32, noise_size, mode="nearest") if noise_size > 0 else sig32
    if threshold is None:
        factor = 1.0 / (2.0 * np.sqrt(np.pi) * noise_size) if noise_size > 0 else 1.0
        threshold = 5.0 * noise * factor
    ptp = float(np.ptp(sm))
    if ptp <= 0:
        return _empty(pixel_size)
    threshold = max(float(threshold), 1e-6 * ptp)
    if separation is None:
        separation = float(diameter)
    half_sep = int(np.floor(separation / 2))
    if engine == "numba":
        from granmri._tracers_kernels import local_maxima

        r0, c0 = local_maxima(sm, np.float32(threshold), half_sep)
    else:
        r0, c0 = _local_maxima_numpy(sm, threshold, half_sep)
    if r0.size == 0:
        return _empty(pixel_size)
    hgt = sm[r0, c0]
    # plateaus and close pairs: keep the higher maximum
    if r0.size > 1:
        tree = cKDTree(np.column_stack([r0, c0]).astype(float))
        pairs = tree.query_pairs(separation, output_type="ndarray")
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
    if weight_sigma is None:
        weight_sigma = 0.35 * float(diameter)
    half = int(np.ceil(max(3.0 * weight_sigma, 0.5 * diameter + 1.0)))
    if engine == "numba":
        from granmri._tracers_kernels import photometry, weighted_centroid
    else:
        photometry, weighted_centroid = _photometry_numpy, _weighted_centroid_numpy
    r0 = r0.astype(np.int64)
    c0 = c0.astype(np.int64)
    if kernel not in ("gauss", "ring"):
        raise ValueError(f"locate: kernel must be 'gauss' or 'ring', got {kernel!r}")
    if refine:
        tol_g = max(float(tolerance), 0.02) if kernel == "ring" else float(tolerance)  # the ring polish follows
        r, c = weighted_centroid(sig, r0, c0, float(weight_sigma), half, int(max_iterations), tol_g, 0.0)
        if kernel == "ring":  # matched-filter polish, started from the Gaussian fixed point
            ring_r = 0.5 * float(diameter)
            rh = int(np.ceil(ring_r + 3.0 * float(ring_width)))
            rr_, cc_ = weighted_centroid(sig, r, c, float(ring_width), rh, int(max_iterations), float(tolerance),
                                         ring_r)
            # the kernel starts from the pixel; keep the Gaussian result where it wandered off
            moved = np.hypot(rr_ - r, cc_ - c) <= 1.0
            r = np.where(moved, rr_, r)
            c = np.where(moved, cc_, c)
        if max_drift is None:
            max_drift = 0.5 * float(diameter)
        ok = np.hypot(r - r0, c - c0) <= max_drift
        r, c, hgt = r[ok], c[ok], hgt[ok]
    else:
        r, c = r0.astype(float), c0.astype(float)
    # photometry in a circular aperture
    ap = 0.5 * float(diameter) + 0.5
    mass, gyr = photometry(sig, r, c, ap)
    ah = int(np.ceil(ap))
    oo = np.arange(-ah, ah + 1)
    n_ap = int(((oo[:, None] ** 2 + oo[None, :] ** 2) <= ap * ap).sum())
    if minmass is None:
        minmass = 5.0 * noise * np.sqrt(n_ap)
    keep = mass >= minmass
    if edge_margin is None:
        edge_margin = 0.5 * float(diameter)
    if edge_margin > 0:  # spots cut by the image border have biased centres
        keep &= _inside(r, c, img.shape, edge_margin)
    df = pd.DataFrame({"x_px": c[keep], "y_px": r[keep], "mass": mass[keep],
                       "size": gyr[keep], "signal": hgt[keep]})
    df = _add_mm(df, pixel_size)
    df.attrs.update(attrs)
    return df


# --------------------------------------------------------------------------------------
# 3-D: merging detections across the slices of one scan
# --------------------------------------------------------------------------------------


def slab_mass_model(dz, diameter, thickness):
    """Fraction of a sphere's volume inside a slab: the partial-volume mass profile.

    Parameters
    ----------
    dz : array_like
        Sphere centre height minus slab centre height, mm.
    diameter : float
        Sphere (tracer) diameter, mm.
    thickness : float
        Slab (slice) thickness, mm.

    Returns
    -------
    numpy.ndarray
        Volume inside the slab divided by the sphere's volume (0..1).
    """
    dz = np.asarray(dz, dtype=float)
    r = 0.5 * float(diameter)
    h = 0.5 * float(thickness)
    a = np.clip(-dz - h, -r, r)
    b = np.clip(-dz + h, -r, r)
    # integral of pi (r^2 - u^2) du from a to b over the sphere volume 4/3 pi r^3
    F = lambda u: r * r * u - u ** 3 / 3.0  # noqa: E731
    return np.maximum(F(b) - F(a), 0.0) / (4.0 / 3.0 * r ** 3)


def _aperture_mass(sig_slice, r, c, radius):
    """Aperture sums of one background-subtracted slice at float positions (forced photometry)."""
    from granmri._tracers_kernels import photometry

    return photometry(np.asarray(sig_slice, dtype=np.float64), np.asarray(r, float), np.asarray(c, float),
                      float(radius))[0]


def _fit_heights(M, slice_z, k_lo, diameter_mm, thickness_mm, dz_step=0.005, engine="numba"):
    """Least-squares heights from mass profiles.

    ``M[g, j]`` is the mass of group ``g`` in slice ``k_lo[g] + j`` (NaN outside the
    scan).  The model is ``A * slab_mass_model(z - slice_z)`` with the amplitude
    ``A`` solved in closed form for each trial height on a coarse (0.05 mm) then a
    fine (``dz_step``) grid.  ``engine="numpy"`` is the slow reference of
    :func:`granmri._tracers_kernels.fit_heights`.
    """
    n, w = M.shape
    nz = slice_z.size
    ks = k_lo[:, None] + np.arange(w)[None, :]
    valid = (ks >= 0) & (ks < nz) & np.isfinite(M)
    zk = slice_z[np.clip(ks, 0, nz - 1)]
    m = np.where(valid, np.clip(M, 0, None), 0.0)
    tot = m.sum(axis=1)
    zc = np.where(tot > 0, (m * zk).sum(axis=1) / np.where(tot > 0, tot, 1), zk[:, w // 2])
    span = 0.5 * (thickness_mm + diameter_mm)
    coarse = 0.05
    grids = (np.arange(-span, span + coarse / 2, coarse), np.arange(-coarse, coarse + dz_step / 2, dz_step))
    if engine == "numba":
        from granmri._tracers_kernels import fit_heights

        return fit_heights(m, zk, valid, zc, float(diameter_mm), float(thickness_mm), grids)
    out = zc.copy()
    for grid in grids:
        chunk = max(1, 1_000_000 // (grid.size * w))
        centre = out.copy()
        for s in range(0, n, chunk):
            sl = slice(s, s + chunk)
            zt = centre[sl, None] + grid[None, :]  # (g, t)
            model = slab_mass_model(zt[:, :, None] - zk[sl, None, :], diameter_mm, thickness_mm)
            model *= valid[sl, None, :]
            mm = (model * model).sum(axis=2)
            mo = (model * m[sl, None, :]).sum(axis=2)
            # chi2 = sum m^2 - mo^2 / mm  ->  maximize mo |mo| / mm
            score = np.where(mm > 0, mo * np.abs(mo) / np.where(mm > 0, mm, 1), -np.inf)
            best = np.argmax(score, axis=1)
            out[sl] = zt[np.arange(zt.shape[0]), best]
    return out


def locate_scan(
    scan,
    diameter=PAPER_TRACER_MM,
    *,
    merge_radius=None,
    z_method="fit",
    progress=False,
    **locate_kw,
):
    """Locate the tracers of one scan in 3-D: one row per seed.

    Every slice is located with :func:`locate`; detections on neighbouring slices
    within ``merge_radius`` of each other are chained into one seed (mutual nearest
    neighbours between adjacent slices).  A chain with an interior brightness
    minimum is split there (two seeds above each other).  The seed's height comes
    from its partial-volume mass profile across the slices: the aperture mass is
    measured at the seed's position in the detected slices and in the slice above
    and below (forced photometry, so a faint cap below the detection threshold still
    counts), and the sphere-in-slab model :func:`slab_mass_model` is fitted to it.

    Parameters
    ----------
    scan : granmri.io.Scan or object with ``data`` (slices, rows, cols),
        ``pixel_size`` (row, col) mm, ``slice_z`` (mm per slice) and
        ``slice_thickness`` (mm).
    diameter : float
        Tracer diameter, mm (default 0.75 mm, the paper's poppy seeds).
    merge_radius : float, optional
        Largest in-plane distance between the detections of one seed in adjacent
        slices, pixels (default half the diameter in pixels).
    z_method : {"fit", "centroid", "peak"}
        Height from the model fit (default), the mass-weighted mean of the slice
        heights, or the height of the brightest slice.
    progress : bool
        Show a tqdm bar over the slices.
    **locate_kw
        Passed to :func:`locate` (threshold, minmass, separation, ...).

    Returns
    -------
    pandas.DataFrame
        ``x_px, y_px`` (column, row; pixels), ``x, y`` (mm, image frame: column and
        row times the pixel size), ``z`` (mm, in the frame of ``slice_z``),
        ``mass`` (summed over slices), ``size``, ``signal`` (brightest slice),
        ``slice`` (index of the brightest slice), ``n_slices``.
    """
    data = np.asarray(scan.data)
    if data.ndim != 3:
        raise ValueError(f"locate_scan: scan data must be (slices, rows, cols), got shape {data.shape}")
    prow, pcol = _pixel_pair(scan.pixel_size)
    slice_z = np.asarray(scan.slice_z, dtype=float).reshape(-1)
    if slice_z.size != data.shape[0]:
        raise ValueError(f"locate_scan: {slice_z.size} slice heights for {data.shape[0]} slices")
    thickness = float(getattr(scan, "slice_thickness", np.nan))
    if not np.isfinite(thickness) or thickness <= 0:
        thickness = float(np.median(np.diff(np.sort(slice_z)))) if slice_z.size > 1 else diameter
    pmean = 0.5 * (prow + pcol)
    dpx = float(diameter) / pmean
    if merge_radius is None:
        merge_radius = 0.5 * dpx
    order = np.argsort(slice_z, kind="stable")
    nsl = data.shape[0]
    per = []
    sigs = {}
    it = range(nsl)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="slices", leave=False)
    for j in it:
        k = order[j]
        img = np.asarray(data[k], dtype=np.float64)
        df = locate(img, dpx, **locate_kw)
        bg = df.attrs.get("background")
        if bg is None:
            bg, _ = _robust_background(img)
        df["_j"] = j
        per.append(df)
        sigs[j] = img - bg
    cols = ["x", "y", "z", "x_px", "y_px", "mass", "size", "signal", "slice", "n_slices"]
    det = pd.concat(per, ignore_index=True) if per else pd.DataFrame()
    if len(det) == 0:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in cols})
    det = det.sort_values("_j", kind="stable").reset_index(drop=True)
    J = det["_j"].to_numpy()
    R = det["y_px"].to_numpy()
    C = det["x_px"].to_numpy()
    gid = np.arange(len(det))
    starts = np.searchsorted(J, np.arange(nsl + 1))
    for j in range(nsl - 1):
        a0, a1 = starts[j], starts[j + 1]
        b0, b1 = starts[j + 1], starts[j + 2]
        if a1 == a0 or b1 == b0:
            continue
        pa = np.column_stack([R[a0:a1], C[a0:a1]])
        pb = np.column_stack([R[b0:b1], C[b0:b1]])
        dab, iab = cKDTree(pb).query(pa, distance_upper_bound=merge_radius)
        dba, iba = cKDTree(pa).query(pb, distance_upper_bound=merge_radius)
        for ia in np.nonzero(np.isfinite(dab))[0]:
            ib = iab[ia]
            if iba[ib] == ia:
                gid[b0 + ib] = gid[a0 + ia]
    # split chains at interior mass minima
    det["_g"] = gid
    det = det.sort_values(["_g", "_j"], kind="stable").reset_index(drop=True)
    g = det["_g"].to_numpy()
    m = det["mass"].to_numpy()
    new = np.zeros(len(det), dtype=bool)
    new[0] = True
    new[1:] = g[1:] != g[:-1]
    same_prev = ~new
    inner = np.zeros(len(det), dtype=bool)
    inner[1:-1] = same_prev[1:-1] & same_prev[2:]
    is_min = np.zeros(len(det), dtype=bool)
    is_min[1:-1] = inner[1:-1] & (m[1:-1] < m[:-2]) & (m[1:-1] < m[2:])
    # start a new seed at each minimum slice; the minimum slice (a faint cap) goes
    # with the neighbour closer to it in the image plane
    cut = np.zeros(len(det), dtype=bool)
    xp = det["x_px"].to_numpy()
    yp = det["y_px"].to_numpy()
    jj = det["_j"].to_numpy()
    near = lambda a, b: np.hypot(xp[a] - xp[b], yp[a] - yp[b])  # noqa: E731
    for i in np.nonzero(is_min)[0]:
        if near(i, i - 1) <= near(i, i + 1):
            cut[i + 1] = True
        else:
            cut[i] = True
    # a seed of diameter d spans at most floor((d + t) / spacing) + 1 slices: cut longer
    # chains at their largest in-plane jump
    spacing = float(np.median(np.diff(np.sort(slice_z)))) if nsl > 1 else thickness
    n_max = int(np.floor((float(diameter) + thickness) / max(spacing, 1e-9) + 1e-9)) + 1
    seg = np.cumsum(new | cut) - 1
    starts_s = np.r_[0, np.nonzero(np.diff(seg))[0] + 1]
    ends_s = np.r_[starts_s[1:], seg.size]
    todo = [(a, b) for a, b in zip(starts_s, ends_s) if b - a > n_max]
    while todo:
        a, b = todo.pop()
        jumps = np.hypot(np.diff(xp[a:b]), np.diff(yp[a:b]))
        k = a + 1 + int(np.argmax(jumps))
        cut[k] = True
        todo.extend((u, v) for u, v in ((a, k), (k, b)) if v - u > n_max)
    seed = np.cumsum(new | cut) - 1
    det["_s"] = seed
    grp = det.groupby("_s", sort=True)
    mpos = np.clip(det["mass"].to_numpy(), 0, None)
    det["_wm"] = mpos
    det["_wx"] = det["x_px"] * mpos
    det["_wy"] = det["y_px"] * mpos
    agg = grp.agg(j_lo=("_j", "min"), j_hi=("_j", "max"), wm=("_wm", "sum"), wx=("_wx", "sum"),
                  wy=("_wy", "sum"), mass=("mass", "sum"), signal=("signal", "max"),
                  n_slices=("_j", "size"), x0=("x_px", "mean"), y0=("y_px", "mean"))
    wm = agg["wm"].to_numpy()
    xs = np.where(wm > 0, agg["wx"].to_numpy() / np.where(wm > 0, wm, 1), agg["x0"].to_numpy())
    ys = np.where(wm > 0, agg["wy"].to_numpy() / np.where(wm > 0, wm, 1), agg["y0"].to_numpy())
    brightest = det.loc[grp["mass"].idxmax().to_numpy()]
    size = brightest["size"].to_numpy()
    jb = brightest["_j"].to_numpy()
    j_lo = agg["j_lo"].to_numpy()
    j_hi = agg["j_hi"].to_numpy()
    zs = slice_z[order]
    ap = 0.5 * dpx + 0.5
    if z_method == "peak":
        z = zs[jb]
    else:
        width = int((j_hi - j_lo).max()) + 3
        M = np.full((len(agg), width), np.nan)
        k_lo = j_lo - 1
        for jj in range(nsl):
            # which groups need slice jj, and at which column of M
            col = jj - k_lo
            need = (col >= 0) & (col < width) & (jj <= j_hi + 1)
            if need.any():
                M[need, col[need]] = _aperture_mass(sigs[jj], ys[need], xs[need], ap)
        # a slice outside a seed's own chain where another seed was detected at the
        # same place measures that other seed: leave it out of the height fit
        sl_det = det["_j"].to_numpy()
        seed_of = det["_s"].to_numpy()
        tree_by_slice = {}
        for jj in range(nsl):
            sel = sl_det == jj
            if sel.any():
                tree_by_slice[jj] = (cKDTree(np.column_stack([yp[sel], xp[sel]])), seed_of[sel])
        gidx = np.arange(len(agg))
        for jn, colfun in ((j_lo - 1, lambda g: np.zeros(g.size, int)), (j_hi + 1, lambda g: j_hi[g] + 1 - k_lo[g])):
            for jj, (tree, owners) in tree_by_slice.items():
                gs = gidx[jn == jj]
                if gs.size == 0:
                    continue
                d, nn = tree.query(np.column_stack([ys[gs], xs[gs]]), distance_upper_bound=merge_radius)
                hit = np.isfinite(d)
                if hit.any():
                    M[gs[hit], colfun(gs[hit])] = np.nan
        if z_method == "centroid":
            ks = k_lo[:, None] + np.arange(width)[None, :]
            valid = (ks >= 0) & (ks < nsl) & np.isfinite(M)
            mm = np.where(valid, np.clip(M, 0, None), 0.0)
            zk = zs[np.clip(ks, 0, nsl - 1)]
            t = mm.sum(axis=1)
            z = np.where(t > 0, (mm * zk).sum(axis=1) / np.where(t > 0, t, 1), zs[jb])
        elif z_method == "fit":
            z = _fit_heights(M, zs, k_lo, float(diameter), thickness, engine=locate_kw.get("engine", "numba"))
        else:
            raise ValueError(f"locate_scan: z_method must be 'fit', 'centroid' or 'peak', got {z_method!r}")
        # a seed centred outside the imaged slabs cannot be placed beyond them
        z = np.clip(z, zs[0] - 0.5 * thickness, zs[-1] + 0.5 * thickness)
    out = pd.DataFrame({
        "x": xs * pcol, "y": ys * prow, "z": z, "x_px": xs, "y_px": ys,
        "mass": agg["mass"].to_numpy(), "size": size, "signal": agg["signal"].to_numpy(),
        "slice": order[jb], "n_slices": agg["n_slices"].to_numpy(),
    })
    return out


# --------------------------------------------------------------------------------------
# Linking across scans
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LinkReport:
    """What :func:`link` did between each pair of successive frames.

    Attributes
    ----------
    pairs : pandas.DataFrame
        One row per frame pair: ``frame_a``, ``frame_b``, ``n_a``, ``n_b`` (tracers
        in each), ``linked``, ``rejected`` (tracers of ``frame_a`` with a candidate
        within the search range that stayed unlinked), ``ambiguous`` (tracers in
        candidate groups solved by assignment).
    iterations : int
        Prediction/linking rounds run.
    table : pandas.DataFrame
        The final displacement prediction per unit frame: ``y``, ``z`` (bin
        centres, mm), ``dx`` (mm), ``n`` (links behind it).
    """

    pairs: pd.DataFrame
    iterations: int
    table: pd.DataFrame


def _bin_edges(v, width):
    lo, hi = float(np.min(v)), float(np.max(v))
    n = max(1, int(np.ceil((hi - lo) / width + 1e-9)))
    return lo + np.arange(n + 1) * ((hi - lo) / n if hi > lo else width) - (0 if hi > lo else width / 2)


def _fill_table(T):
    """Fill NaN cells of a 2-D table from the nearest filled cell."""
    bad = ~np.isfinite(T)
    if not bad.any():
        return T
    if bad.all():
        return np.zeros_like(T)
    idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
    return T[tuple(idx)]


def _table_predictor(yc, zc, T):
    """Bilinear interpolation of a filled (z, y) table at tracer positions (clamped)."""
    from scipy.interpolate import RegularGridInterpolator

    if yc.size == 1 or zc.size == 1:
        yy = yc if yc.size > 1 else np.array([yc[0] - 1, yc[0] + 1])
        zz = zc if zc.size > 1 else np.array([zc[0] - 1, zc[0] + 1])
        TT = np.broadcast_to(T, (zz.size if zc.size == 1 else T.shape[0], yy.size if yc.size == 1 else T.shape[1]))
        yc, zc, T = yy, zz, np.array(TT)
    f = RegularGridInterpolator((zc, yc), T, bounds_error=False, fill_value=None)

    def predict(y, z):
        y = np.clip(np.asarray(y, float), yc[0], yc[-1])
        z = np.clip(np.asarray(z, float), zc[0], zc[-1])
        return f(np.column_stack([z, y]))

    return predict


def predict_table(dx, y, z, *, bin_y=0.5, bin_z=1.6, yz_range=None, min_count=3, smooth=0.0):
    """Bin displacements per unit frame on a (y, z) grid: the median per cell.

    Parameters
    ----------
    dx : array_like
        x-displacements per unit frame, mm.
    y, z : array_like
        Positions, mm.
    bin_y, bin_z : float
        Bin sizes, mm.
    yz_range : ((y0, y1), (z0, z1)), optional
        Grid extent (default: the data's).
    min_count : int
        Cells with fewer values are filled from their nearest neighbour.
    smooth : float
        Optional Gaussian smoothing of the table, in bins.

    Returns
    -------
    yc, zc : numpy.ndarray
        Bin centres, mm.
    T : numpy.ndarray, shape (len(zc), len(yc))
        Median displacement per cell (filled), mm.
    N : numpy.ndarray
        Values per cell.
    """
    dx = np.asarray(dx, float)
    y = np.asarray(y, float)
    z = np.asarray(z, float)
    if yz_range is None:
        yz_range = ((y.min(), y.max()), (z.min(), z.max())) if dx.size else ((0, 1), (0, 1))
    ye = _bin_edges(np.asarray(yz_range[0], float), bin_y)
    ze = _bin_edges(np.asarray(yz_range[1], float), bin_z)
    iy = np.clip(np.searchsorted(ye, y, side="right") - 1, 0, ye.size - 2)
    iz = np.clip(np.searchsorted(ze, z, side="right") - 1, 0, ze.size - 2)
    ny, nz = ye.size - 1, ze.size - 1
    T = np.full((nz, ny), np.nan)
    N = np.zeros((nz, ny), dtype=np.int64)
    if dx.size:
        key = iz * ny + iy
        order = np.argsort(key, kind="stable")
        ks = key[order]
        vs = dx[order]
        starts = np.r_[0, np.nonzero(np.diff(ks))[0] + 1]
        ends = np.r_[starts[1:], ks.size]
        for s, e in zip(starts, ends):
            k = ks[s]
            N.flat[k] = e - s
            if e - s >= min_count:
                T.flat[k] = np.median(vs[s:e])
    T = _fill_table(T)
    if smooth > 0:
        T = ndimage.gaussian_filter(T, smooth, mode="nearest")
    return 0.5 * (ye[1:] + ye[:-1]), 0.5 * (ze[1:] + ze[:-1]), T, N


def _vote_table(A, B, dframe, *, dx_range, r_y, r_z, bin_y, bin_z, yz_range, dx_bin=0.05):
    """First displacement estimate: in each (y, z) cell, the mode of all candidate
    displacements x_b - x_a of tracer pairs close in y and z (per unit frame)."""
    lo, hi = dx_range
    lo, hi = lo * dframe, hi * dframe
    cx = 0.5 * (hi - lo)
    # Chebyshev box search in scaled coordinates
    sa = np.column_stack([(A[:, 0] + 0.5 * (hi + lo)) / cx, A[:, 1] / r_y, A[:, 2] / r_z])
    sb = np.column_stack([B[:, 0] / cx, B[:, 1] / r_y, B[:, 2] / r_z])
    tree = cKDTree(sb)
    pairs = tree.query_ball_point(sa, 1.0, p=np.inf)
    ia = np.repeat(np.arange(len(A)), [len(p) for p in pairs])
    ib = np.fromiter((j for p in pairs for j in p), dtype=np.int64, count=ia.size)
    d = (B[ib, 0] - A[ia, 0]) / dframe
    ym = 0.5 * (A[ia, 1] + B[ib, 1])
    zm = 0.5 * (A[ia, 2] + B[ib, 2])
    ye = _bin_edges(np.asarray(yz_range[0], float), bin_y)
    ze = _bin_edges(np.asarray(yz_range[1], float), bin_z)
    ny, nz = ye.size - 1, ze.size - 1
    nd = int(np.ceil((hi - lo) / dframe / dx_bin)) + 1
    H = np.zeros((nz, ny, nd))
    if d.size:
        iy = np.clip(np.searchsorted(ye, ym, side="right") - 1, 0, ny - 1)
        iz = np.clip(np.searchsorted(ze, zm, side="right") - 1, 0, nz - 1)
        idd = np.clip(np.rint((d - lo / dframe) / dx_bin).astype(np.int64), 0, nd - 1)
        np.add.at(H, (iz, iy, idd), 1.0)
    # smooth along dx (histogram kernel) and a little in y, z
    H = ndimage.gaussian_filter(H, (0.7, 0.7, 2.0), mode="constant")
    T = lo / dframe + np.argmax(H, axis=2) * dx_bin
    T[H.max(axis=2) <= 0] = np.nan
    return 0.5 * (ye[1:] + ye[:-1]), 0.5 * (ze[1:] + ze[:-1]), _fill_table(T)


def _assign(A, B, pred_dx, search_range, z_weight):
    """Globally optimal one-to-one links A -> B near the predicted positions.

    Returns (ia, ib, cost, n_rejected, n_ambiguous); cost is the squared distance
    (mm^2) between the predicted and the linked position.
    """
    from scipy.optimize import linear_sum_assignment
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    na, nb = len(A), len(B)
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), 0, 0)
    if na == 0 or nb == 0:
        return empty
    w = np.array([1.0, 1.0, z_weight])
    PA = np.column_stack([A[:, 0] + pred_dx, A[:, 1], A[:, 2]]) * w
    tree = cKDTree(B * w)
    sp = tree.sparse_distance_matrix(cKDTree(PA), search_range, output_type="coo_matrix")
    # sp rows: B, cols: A
    ib_all, ia_all, d_all = sp.row, sp.col, sp.data
    # exact zero distances are dropped by the sparse matrix: add them back
    d0, j0 = tree.query(PA, distance_upper_bound=1e-12)
    z0 = np.isfinite(d0)
    if z0.any():
        ia_all = np.r_[ia_all, np.nonzero(z0)[0]]
        ib_all = np.r_[ib_all, j0[z0]]
        d_all = np.r_[d_all, np.zeros(int(z0.sum()))]
        key = ia_all * nb + ib_all
        _, first = np.unique(key, return_index=True)
        ia_all, ib_all, d_all = ia_all[first], ib_all[first], d_all[first]
    if ia_all.size == 0:
        return empty
    cost_all = d_all ** 2
    has_cand = np.zeros(na, dtype=bool)
    has_cand[ia_all] = True
    # components of the candidate graph (nodes: A then B)
    g = coo_matrix((np.ones(ia_all.size), (ia_all, na + ib_all)), shape=(na + nb, na + nb))
    ncomp, lab = connected_components(g, directed=False)
    comp = lab[ia_all]
    deg_a = np.bincount(ia_all, minlength=na)
    deg_b = np.bincount(ib_all, minlength=nb)
    simple = (deg_a[ia_all] == 1) & (deg_b[ib_all] == 1)
    out_a = [ia_all[simple]]
    out_b = [ib_all[simple]]
    out_c = [cost_all[simple]]
    miss = 0.5 * search_range ** 2  # cost of leaving one tracer unlinked (two per link)
    rest = ~simple
    n_amb = 0
    if rest.any():
        ia_r, ib_r, c_r, comp_r = ia_all[rest], ib_all[rest], cost_all[rest], comp[rest]
        order = np.argsort(comp_r, kind="stable")
        ia_r, ib_r, c_r, comp_r = ia_r[order], ib_r[order], c_r[order], comp_r[order]
        starts = np.r_[0, np.nonzero(np.diff(comp_r))[0] + 1]
        ends = np.r_[starts[1:], comp_r.size]
        big = 1e6 * search_range ** 2 + 1.0
        for s, e in zip(starts, ends):
            ua, inv_a = np.unique(ia_r[s:e], return_inverse=True)
            ub, inv_b = np.unique(ib_r[s:e], return_inverse=True)
            n, m = ua.size, ub.size
            n_amb += n
            Cm = np.full((n + m, m + n), big)
            Cm[inv_a, inv_b] = c_r[s:e]
            Cm[np.arange(n), m + np.arange(n)] = miss
            Cm[n + np.arange(m), np.arange(m)] = miss
            Cm[n:, m:] = 0.0
            rr, cc = linear_sum_assignment(Cm)
            real = (rr < n) & (cc < m)
            rr, cc = rr[real], cc[real]
            ok = Cm[rr, cc] < big
            out_a.append(ua[rr[ok]])
            out_b.append(ub[cc[ok]])
            out_c.append(Cm[rr[ok], cc[ok]])
    ia = np.concatenate(out_a)
    ib = np.concatenate(out_b)
    cost = np.concatenate(out_c)
    linked = np.zeros(na, dtype=bool)
    linked[ia] = True
    rejected = int((has_cand & ~linked).sum())
    return ia, ib, cost, rejected, n_amb


def _link_samples(res, pos):
    """(y, z) midpoints and x-displacements per unit frame of the links of one
    linking round (the ``run`` results of :func:`link`)."""
    ly, lz, ldx = [], [], []
    for fa, fb, a, b, ia, ib, *_ in res:
        ly.append(0.5 * (pos[a[ia], 1] + pos[b[ib], 1]))
        lz.append(0.5 * (pos[a[ia], 2] + pos[b[ib], 2]))
        ldx.append((pos[b[ib], 0] - pos[a[ia], 0]) / float(fb - fa))
    return tuple(np.concatenate(v) if v else np.zeros(0) for v in (ly, lz, ldx))


def link(
    tracers,
    *,
    predict="auto",
    search_range=0.7,
    step=None,
    iterations=3,
    dx_range=None,
    z_weight=0.5,
    bin_y=0.5,
    bin_z=1.6,
    vote_radius=(0.3, 0.5),
    neighbours=12,
    return_report=False,
):
    """Link tracers between successive frames (scans) with a displacement prediction.

    A tracer of the moving part jumps about one slider step (2.5 mm, 16 px) between
    scans while its neighbours sit about 2 mm away, so nearest-neighbour linking
    fails.  Each tracer is searched for within ``search_range`` of its *predicted*
    position ``(x + dx(y, z) * dframe, y, z)``; the links of each connected group of
    candidates are chosen together by a minimum-cost assignment in which leaving a
    tracer unlinked costs ``search_range**2 / 2``, so a tracer with no partner
    (entering or leaving the field of view or the slices) stays unlinked rather than
    taking a stranger's place.  The prediction ``dx(y, z)`` (per unit frame) is

    * ``"auto"``: first the mode, in (y, z) cells, of all candidate displacements
      between tracers close in y and z (a vote), then, for ``iterations - 1``
      further rounds, the median displacement of the ``neighbours`` nearest linked
      tracers in (y, z), pooled over all frame pairs (steady shear: the field is
      the same at every step);
    * a callable ``predict(y, z) -> dx`` (mm per unit frame), used as given;
    * ``None`` or ``0``: no displacement (plain nearest-neighbour assignment).

    Parameters
    ----------
    tracers : pandas.DataFrame
        Columns ``x, y, z`` (mm; x along the shear) and ``frame`` (integer slider
        step of the scan; a gap of 2 means a missing scan and doubles the
        prediction).  Without ``z`` the linking is 2-D.
    predict : "auto", callable or None
        The displacement prediction (see above).
    search_range : float
        Largest distance between the predicted and the linked position, mm
        (z differences count ``z_weight`` times).  Default 0.7 mm: above the
        location, jitter and prediction errors, below the tracer spacing (2 mm).
    step : float, optional
        Slider displacement per frame, mm; sets the vote's displacement range
        (``dx_range`` default ``(-0.3 step, 1.3 step)``).  Without it the range is
        ``(-1, 5)`` mm.
    iterations : int
        Prediction and linking rounds for ``predict="auto"`` (>= 1).
    dx_range : (float, float), optional
        Displacements per frame considered by the vote, mm.
    z_weight : float
        Weight of z differences in the distance (heights are less precise).
    bin_y, bin_z : float
        Cell sizes of the vote and of the reported table, mm.
    vote_radius : (float, float)
        Largest |dy|, |dz| of a vote pair, mm.
    neighbours : int
        Linked neighbours behind each refined prediction.
    return_report : bool
        Also return a :class:`LinkReport`.

    Returns
    -------
    pandas.DataFrame
        A copy of ``tracers`` with ``particle`` (int, -1 for tracers linked to
        nothing), ``link_cost`` (squared distance to the prediction of the link
        that reached this tracer, mm^2; NaN for the first of a track) and
        ``dx_pred`` (the prediction used from this tracer to the next frame, mm).
    LinkReport
        If ``return_report``.
    """
    df = tracers.copy()
    need = ["x", "y", "frame"]
    for c in need:
        if c not in df.columns:
            raise ValueError(f"link: tracers table needs column {c!r} (have {list(df.columns)})")
    if search_range is None or not np.isfinite(search_range) or search_range <= 0:
        raise ValueError(f"link: search_range must be a positive distance in mm, got {search_range!r}")
    if step is not None and (not np.isfinite(step) or step == 0):
        raise ValueError(f"link: step must be a non-zero slider displacement in mm, got {step!r}")
    if "z" not in df.columns:
        df["z"] = 0.0
    df = df.reset_index(drop=True)
    frames = np.unique(df["frame"].to_numpy())
    pos = df[["x", "y", "z"]].to_numpy(float)
    fr = df["frame"].to_numpy()
    idx_of = {f: np.nonzero(fr == f)[0] for f in frames}
    pair_list = list(zip(frames[:-1], frames[1:]))
    if dx_range is None:
        dx_range = (-0.3 * abs(step), 1.3 * abs(step)) if step else (-1.0, 5.0)
        if step is not None and step < 0:
            dx_range = (-1.3 * abs(step), 0.3 * abs(step))
    yz_range = ((pos[:, 1].min(), pos[:, 1].max()), (pos[:, 2].min(), pos[:, 2].max())) if len(df) else ((0, 1), (0, 1))

    def run(pred_fn):
        res = []
        for fa, fb in pair_list:
            a, b = idx_of[fa], idx_of[fb]
            dframe = float(fb - fa)
            pdx = pred_fn(fa, a) * dframe
            ia, ib, cost, rej, amb = _assign(pos[a], pos[b], pdx, search_range, z_weight)
            res.append((fa, fb, a, b, ia, ib, cost, rej, amb, pdx))
        return res

    n_iter = 1
    if callable(predict):
        res = run(lambda f, a: np.asarray(predict(pos[a, 1], pos[a, 2]), float).reshape(-1) * np.ones(a.size))
    elif predict is None or (np.isscalar(predict) and predict == 0):
        res = run(lambda f, a: np.zeros(a.size))
    elif predict == "auto":
        votes = {}
        for fa, fb in pair_list:
            a, b = idx_of[fa], idx_of[fb]
            votes[fa] = _table_predictor(*_vote_table(pos[a], pos[b], float(fb - fa), dx_range=dx_range,
                                                       r_y=vote_radius[0], r_z=vote_radius[1], bin_y=bin_y,
                                                       bin_z=bin_z, yz_range=yz_range))
        res = run(lambda f, a: votes[f](pos[a, 1], pos[a, 2]))
        for _ in range(max(0, int(iterations) - 1)):
            ly, lz, ldx = _link_samples(res, pos)
            if ldx.size < 3:
                break
            ztree = cKDTree(np.column_stack([ly, lz]))
            k = int(min(neighbours, ldx.size))

            def knn(f, a, ztree=ztree, ldx=ldx, k=k):
                _, nn = ztree.query(np.column_stack([pos[a, 1], pos[a, 2]]), k=k)
                nn = np.asarray(nn).reshape(a.size, -1)
                return np.median(ldx[nn], axis=1)

            res = run(knn)
            n_iter += 1
    else:
        raise ValueError(f"link: predict must be 'auto', a callable (y, z) -> dx or None, got {predict!r}")

    particle = np.full(len(df), -1, dtype=np.int64)
    cost_in = np.full(len(df), np.nan)
    dx_pred = np.full(len(df), np.nan)
    nxt = np.full(len(df), -1, dtype=np.int64)
    rows = []
    for fa, fb, a, b, ia, ib, cost, rej, amb, pdx in res:
        nxt[a[ia]] = b[ib]
        cost_in[b[ib]] = cost
        dx_pred[a] = pdx
        rows.append(dict(frame_a=int(fa), frame_b=int(fb), n_a=int(a.size), n_b=int(b.size),
                         linked=int(ia.size), rejected=int(rej), ambiguous=int(amb)))
    # tracks: follow next pointers from every tracer that no one links to
    has_prev = np.zeros(len(df), dtype=bool)
    has_prev[nxt[nxt >= 0]] = True
    pid = 0
    for f in frames:
        for i in idx_of[f]:
            if has_prev[i] or nxt[i] < 0:
                continue
            j = i
            while j >= 0:
                particle[j] = pid
                j = nxt[j]
            pid += 1
    df["particle"] = particle
    df["link_cost"] = cost_in
    df["dx_pred"] = dx_pred
    if not return_report:
        return df
    ly, lz, ldx = _link_samples(res, pos)
    yc, zc, T, N = predict_table(ldx, ly, lz, bin_y=bin_y, bin_z=bin_z, yz_range=yz_range)
    Y, Z = np.meshgrid(yc, zc)
    table = pd.DataFrame({"y": Y.ravel(), "z": Z.ravel(), "dx": T.ravel(), "n": N.ravel()})
    pairs = pd.DataFrame(rows, columns=["frame_a", "frame_b", "n_a", "n_b", "linked", "rejected", "ambiguous"])
    return df, LinkReport(pairs=pairs, iterations=n_iter, table=table)


# --------------------------------------------------------------------------------------
# A whole series, in the cell frame
# --------------------------------------------------------------------------------------


def _frame_numbers(series):
    """Slider step number of each scan: ``meta["scan"]`` of in-memory scans or the
    trailing integers of the scan file names, when they are increasing (so a missing
    scan leaves a gap), else 0..n-1."""
    import re

    n = len(series.scans)
    nums = []
    for s in series.scans:
        meta = getattr(s, "meta", None)
        if isinstance(meta, dict) and isinstance(meta.get("scan"), (int, np.integer)):
            nums.append(int(meta["scan"]))  # in-memory scan that knows its step
            continue
        if not hasattr(s, "name"):
            return np.arange(n)
        m = re.findall(r"(\d+)", s.name)
        if not m:
            return np.arange(n)
        nums.append(int(m[-1]))
    nums = np.asarray(nums)
    if n > 1 and not np.all(np.diff(nums) > 0):
        return np.arange(n)
    return nums - nums.min() if n else nums


class _XYScan:
    """A scan view with rows = y and columns = x and the series' slice heights."""

    def __init__(self, scan, series):
        self.data = series.image_xy(scan.data)
        ps = tuple(scan.pixel_size)
        self.pixel_size = ps if series.x_axis == "cols" else (ps[1], ps[0])
        self.slice_z = series.slice_z if series.slice_z is not None and len(series.slice_z) == scan.data.shape[0] \
            else scan.slice_z
        self.slice_thickness = scan.slice_thickness


def estimate_walls(y_px, radius_px):
    """Cell walls (pixel coordinates across the cell) from the tracer cloud's extent.

    Parameters
    ----------
    y_px : array_like
        Across-cell pixel coordinates of all tracers of a scan (or a series).
    radius_px : float
        Tracer radius, pixels: a centre cannot come closer to a wall.

    Returns
    -------
    (float, float)
        Pixel coordinates of y = 0 and y = W.
    """
    y = np.asarray(y_px, float)
    if y.size < 20:
        raise ValueError(f"estimate_walls: need at least 20 tracers to estimate the walls, got {y.size}")
    q = min(0.5, 2.0 / y.size)
    return float(np.quantile(y, q) - radius_px), float(np.quantile(y, 1 - q) + radius_px)


def locate_series(series, diameter=PAPER_TRACER_MM, *, progress=False, **kw):
    """Locate the tracers of every scan of a series, in the cell frame.

    Parameters
    ----------
    series : granmri.io.ScanSeries
        The scans, the shear axis (``x_axis``), the walls (``walls_px``; None:
        estimated from the tracer cloud, see :func:`estimate_walls`) and the slice
        heights in the cell frame (``slice_z``).
    diameter : float
        Tracer diameter, mm.
    progress : bool
        Show a tqdm bar over the scans.
    **kw
        Passed to :func:`locate_scan` and :func:`locate`.

    Returns
    -------
    tracers : pandas.DataFrame
        :func:`locate_scan` columns with ``x`` (mm, along the shear, from the first
        image column), ``y`` (mm, across the cell from the wall y = 0), ``z`` (mm,
        cell frame), ``scan`` (index in the series) and ``frame`` (slider step
        number; see :func:`_frame_numbers`).
    info : dict
        ``walls_px`` used, ``walls_estimated`` (bool), ``cell_width_mm``,
        ``frames``, ``n_per_scan``.
    """
    frames = _frame_numbers(series)
    it = range(len(series))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="locating tracers", unit="scan")
    out = []
    pix = None
    for i in it:
        scan = _XYScan(series.load(i), series)
        pix = scan.pixel_size
        df = locate_scan(scan, diameter, **kw)
        df["scan"] = i
        df["frame"] = int(frames[i])
        out.append(df)
    tr = pd.concat(out, ignore_index=True)
    walls = series.walls_px
    estimated = walls is None
    if estimated:
        walls = estimate_walls(tr["y_px"].to_numpy(), 0.5 * diameter / pix[0])
    w0, w1 = walls
    sign = 1.0 if w1 > w0 else -1.0
    tr["y"] = sign * (tr["y_px"] - w0) * pix[0]
    tr["x"] = tr["x_px"] * pix[1]
    info = dict(walls_px=[float(w0), float(w1)], walls_estimated=bool(estimated),
                cell_width_mm=float(abs(w1 - w0) * pix[0]), frames=[int(f) for f in frames],
                n_per_scan=[int(v) for v in tr.groupby("scan").size().reindex(range(len(series)), fill_value=0)],
                pixel_size_mm=[float(pix[0]), float(pix[1])])
    return tr, info
