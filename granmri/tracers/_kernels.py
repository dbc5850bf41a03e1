"""Numba kernels of :mod:`granmri.tracers` (plain arrays in, plain arrays out).

Called by :mod:`granmri.tracers.location` (``weighted_centroid``, ``photometry``,
``local_maxima``, ``rayleigh_sum_tail``; ``nearest_distances`` is in
:mod:`granmri.tracers._spot_kernels`) and
:mod:`granmri.tracers.scan` (``photometry``, ``fit_heights``).
Each kernel has a slow numpy reference beside its caller
(``_weighted_centroid_numpy``, ``_photometry_numpy``, ``_local_maxima_numpy``,
``_rayleigh_sum_tail`` in :mod:`granmri.tracers.location`;
``_fit_heights(engine="numpy")`` in
:mod:`granmri.tracers.scan`) and a test comparing both.
Pixels outside the image count as zero.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _gauss_weights(d0, m, inv, q_step, w):
    """w[j] = exp(-(d0 + j)^2 inv) for j < m, by the recurrence
    w[j + 1] = w[j] q[j], q[j] = exp(-(2 (d0 + j) + 1) inv) = q[j - 1] q_step (q_step =
    exp(-2 inv)); the start is exact again every 8 steps (no drift of the products)."""
    for j in range(m):
        dj = d0 + j
        if j % 8 == 0:
            w[j] = np.exp(-dj * dj * inv)
            q = np.exp(-(2.0 * dj + 1.0) * inv)
        else:
            w[j] = w[j - 1] * q
            q *= q_step


@njit(cache=True)
def weighted_centroid(sig, r0, c0, sigma_w, half, max_iterations, tolerance, ring_radius=0.0):
    """Iterative Gaussian-weighted centroid (mean shift) of every spot.

    Parameters
    ----------
    sig : float64 array (rows, cols)
        Background-subtracted image.
    r0, c0 : arrays (int64 or float64; one compiled version each)
        Starting positions (row, col), px.
    sigma_w : float
        Weight standard deviation, px.
    half : int
        Half width of the square window, px.
    max_iterations : int
    tolerance : float
        Stop when both coordinates move less than this, px.
    ring_radius : float
        0: Gaussian weight exp(-rho^2 / 2 sigma_w^2) (converges to the maximum of the
        image smoothed by a Gaussian).  > 0: ring weight
        exp(-(rho - ring_radius)^2 / 2 sigma_w^2) / max(rho, 0.5), the mean-shift
        kernel of a disc template of that radius with edges blurred by sigma_w
        (converges to the maximum of the image's cross-correlation with the disc:
        the matched filter).

    Returns
    -------
    r, c : float64 arrays
        Refined positions (each step clipped to 1 px).
    """
    H, W = sig.shape
    n = r0.size
    r = r0.astype(np.float64)
    c = c0.astype(np.float64)
    inv = 1.0 / (2.0 * sigma_w * sigma_w)
    m = 2 * half + 1
    wx = np.empty(m)
    wxd = np.empty(m)
    wy_ = np.empty(m)
    q_step = np.exp(-2.0 * inv)
    for k in range(n):
        for _ in range(max_iterations):
            rb = int(np.rint(r[k]))
            cb = int(np.rint(c[k]))
            rb = min(max(rb, 0), H - 1)
            cb = min(max(cb, 0), W - 1)
            # the weights along each axis by recurrence, exp(-(d + 1)^2 inv) =
            # exp(-d^2 inv) exp(-(2 d + 1) inv), three exponentials per axis
            dx0 = cb - half - c[k]
            _gauss_weights(dx0, m, inv, q_step, wx)
            _gauss_weights(rb - half - r[k], m, inv, q_step, wy_)
            for j in range(m):   # the columns' offsets (the rows' is dy below)
                wxd[j] = dx0 + j
            s = 0.0
            sr = 0.0
            sc = 0.0
            x_lo = max(cb - half, 0)
            x_hi = min(cb + half + 1, W)
            for i in range(m):
                y = rb - half + i
                if y < 0 or y >= H:
                    continue
                dy = y - r[k]
                if ring_radius > 0.0:
                    for x in range(x_lo, x_hi):
                        dxx = x - c[k]
                        rho = np.sqrt(dy * dy + dxx * dxx)
                        t = rho - ring_radius
                        w = np.exp(-t * t * inv) / max(rho, 0.5) * sig[y, x]
                        s += w
                        sr += w * dy
                        sc += w * dxx
                else:  # the Gaussian weight is separable: row sums first
                    wy = wy_[i]
                    rs = 0.0
                    rsx = 0.0
                    for x in range(x_lo, x_hi):
                        j = x - cb + half
                        wv = wx[j] * sig[y, x]
                        rs += wv
                        rsx += wv * wxd[j]
                    s += wy * rs
                    sr += wy * rs * dy
                    sc += wy * rsx
            if s <= 0.0:
                break
            dr = min(max(sr / s, -1.0), 1.0)
            dc = min(max(sc / s, -1.0), 1.0)
            r[k] += dr
            c[k] += dc
            if abs(dr) < tolerance and abs(dc) < tolerance:
                break
    return r, c


@njit(cache=True)
def photometry(sig, r, c, radius):
    """Aperture sum and radius of gyration around float positions.

    The aperture holds the pixels within ``radius`` of the position (window centred
    on the nearest pixel).  Returns ``mass`` (sum of ``sig``), ``size`` (sqrt of
    half the mean squared distance, weighted by the positive part of ``sig``).
    """
    H, W = sig.shape
    n = r.size
    ah = int(np.ceil(radius))
    r2max = radius * radius
    mass = np.zeros(n)
    size = np.zeros(n)
    for k in range(n):
        rb = min(max(int(np.rint(r[k])), 0), H - 1)
        cb = min(max(int(np.rint(c[k])), 0), W - 1)
        tot = 0.0
        mom = 0.0
        s = 0.0
        for y in range(rb - ah, rb + ah + 1):
            if y < 0 or y >= H:
                continue
            dy = y - r[k]
            for x in range(cb - ah, cb + ah + 1):
                if x < 0 or x >= W:
                    continue
                dx = x - c[k]
                d2 = dy * dy + dx * dx
                if d2 <= r2max:
                    v = sig[y, x]
                    s += v
                    if v > 0:
                        tot += v
                        mom += v * d2
        mass[k] = s
        size[k] = np.sqrt(mom / tot / 2.0) if tot > 0 else 0.0
    return mass, size


@njit(cache=True)
def local_maxima(img, threshold, half):
    """Pixels above ``threshold`` that are >= every pixel within ``half`` (square window).

    Equivalent to ``(img == maximum_filter(img, 2 half + 1, mode="nearest")) &
    (img > threshold)`` (pixels beyond the border are ignored).

    Returns
    -------
    rows, cols : int64 arrays
        In row-major order.
    """
    H, W = img.shape
    rows = np.empty(H * W // 4 + 16, dtype=np.int64)
    cols = np.empty(H * W // 4 + 16, dtype=np.int64)
    n = 0
    for y in range(H):
        for x in range(W):
            v = img[y, x]
            if not v > threshold:
                continue
            is_max = True
            # the 3 x 3 neighbourhood first: most pixels of a spot fail there
            for yy in range(max(0, y - 1), min(H, y + 2)):
                for xx in range(max(0, x - 1), min(W, x + 2)):
                    if img[yy, xx] > v:
                        is_max = False
                        break
                if not is_max:
                    break
            if not is_max:
                continue
            for yy in range(max(0, y - half), min(H, y + half + 1)):
                for xx in range(max(0, x - half), min(W, x + half + 1)):
                    if img[yy, xx] > v:
                        is_max = False
                        break
                if not is_max:
                    break
            if is_max:
                if n == rows.size:
                    rows = np.concatenate((rows, np.empty(rows.size, dtype=np.int64)))
                    cols = np.concatenate((cols, np.empty(cols.size, dtype=np.int64)))
                rows[n] = y
                cols[n] = x
                n += 1
    return rows[:n], cols[:n]


@njit(cache=True)
def _slab_fraction(dz, r, h):
    a = min(max(-dz - h, -r), r)
    b = min(max(-dz + h, -r), r)
    fa = r * r * a - a * a * a / 3.0
    fb = r * r * b - b * b * b / 3.0
    return max(fb - fa, 0.0) / (4.0 / 3.0 * r * r * r)


@njit(cache=True)
def fit_heights(m, zk, valid, z_start, diameter, thickness, grids):
    """Height of each seed from its partial-volume mass profile (grid search).

    For seed ``g`` the model of the mass in slice ``j`` is
    ``A * slab_fraction(z - zk[g, j])`` (sphere volume inside the slab); ``A`` is
    solved in closed form and ``z`` maximizes ``mo |mo| / mm`` (least squares)
    on each grid of offsets in turn, every grid centred on the previous best,
    starting at ``z_start``.

    Parameters
    ----------
    m, zk : float64 arrays (n, w)
        Masses (clipped >= 0; 0 where not valid) and slice heights, mm.
    valid : bool array (n, w)
    z_start : float64 array (n,)
    diameter, thickness : float
        Sphere diameter and slab thickness, mm.
    grids : tuple of float64 arrays
        Offsets searched in turn, mm.

    Returns
    -------
    float64 array (n,)
    """
    n, w = m.shape
    r = 0.5 * diameter
    h = 0.5 * thickness
    out = z_start.copy()
    for grid in grids:
        for g in range(n):
            centre = out[g]
            best = -np.inf
            zbest = centre
            for t in range(grid.size):
                zt = centre + grid[t]
                mm = 0.0
                mo = 0.0
                for j in range(w):
                    if valid[g, j]:
                        f = _slab_fraction(zt - zk[g, j], r, h)
                        mm += f * f
                        mo += f * m[g, j]
                if mm > 0.0:
                    sc = mo * abs(mo) / mm
                    if sc > best:
                        best = sc
                        zbest = zt
            out[g] = zbest
    return out


@njit(cache=True)
def _rayleigh_log_mgf(x):
    """log M, (log M)', (log M)'' of the unit Rayleigh moment generating function at
    x >= 0 (as ``_rayleigh_log_mgf`` of :mod:`granmri.tracers.location`)."""
    q = math.sqrt(2.0 * math.pi) * math.exp(0.5 * x * x) * 0.5 * math.erfc(-x / math.sqrt(2.0))
    dq = x * q + 1.0
    den = 1.0 + x * q
    num = q * (1.0 + x * x) + x
    dnum = dq * (1.0 + x * x) + 2.0 * x * q + 1.0
    return math.log(den), num / den, (dnum * den - num * (q + x * dq)) / (den * den)


@njit(cache=True)
def rayleigh_sum_tail(k, counts, y, mean, sd, iterations):
    """P(sum_j k_j X_j > y) for every y, X_j standardised Rayleigh variables (mean
    ``mean``, sd ``sd`` of the unit Rayleigh), ``counts[j]`` terms of weight ``k[j]``:
    the Lugannani-Rice saddlepoint approximation, Newton on the cumulant generating
    function's slope (the slow reference is ``_rayleigh_sum_tail`` of
    :mod:`granmri.tracers.location`)."""
    out = np.empty(y.size)
    for i in range(y.size):
        t = y[i]
        for _ in range(iterations):
            c1 = 0.0
            c2 = 0.0
            for j in range(k.size):
                _, l1, l2 = _rayleigh_log_mgf(k[j] * t / sd)
                c1 += counts[j] * k[j] * (l1 - mean)
                c2 += counts[j] * k[j] * k[j] * l2
            step = (c1 / sd - y[i]) / (c2 / (sd * sd))
            t = max(t - step, 1e-9)
            if abs(step) < 1e-6:
                break
        cgf = 0.0
        c2 = 0.0
        for j in range(k.size):
            l0, _, l2 = _rayleigh_log_mgf(k[j] * t / sd)
            cgf += counts[j] * (l0 - k[j] * t * mean / sd)
            c2 += counts[j] * k[j] * k[j] * l2
        w = math.sqrt(max(2.0 * (t * y[i] - cgf), 1e-300))
        v = t * math.sqrt(c2) / sd
        p = 0.5 * math.erfc(w / math.sqrt(2.0)) \
            + math.exp(-0.5 * w * w) / math.sqrt(2.0 * math.pi) * (1.0 / v - 1.0 / w)
        out[i] = min(max(p, 1e-300), 1.0)
    return out
