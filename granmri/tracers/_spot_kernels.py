"""Numba kernels of the least-squares fits of :func:`granmri.tracers.locate`.

``fit_profile`` fits the radial profile of the stacked spots (the slow reference is
``_fit_disc_profile`` in :mod:`granmri.tracers.location`); ``fit_spots`` fits ``a + b T(rho / lam)`` (a radially symmetric template ``T``
tabulated on a radius grid, a local background ``a``, an amplitude ``b``, a size
factor ``lam``) to every spot, in a tapered window centred on the current estimate
(Gauss-Newton).  Its slow numpy reference is ``_fit_spots_numpy`` in
:mod:`granmri.tracers.location`; a test compares both.  Pixels outside the image
have zero weight.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# The spot fit's kernels (fit_spots and its helpers) allow fused multiply-adds,
# reciprocals and approximate library functions, but no reassociation and no NaN /
# infinity assumptions (the fit's outputs are checked for finiteness): 9-25 % less time
# than strict IEEE, positions within 1e-5 px of it (timed on the benchmark's families,
# paired runs on locate's own inputs).


@njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"})
def _table2(tab_t, tab_d, u, inv_du):
    """Both tables at u (one index computation)."""
    t = u * inv_du
    i = int(t)
    if i >= tab_t.size - 1:
        return 0.0, 0.0
    f = t - i
    return tab_t[i] * (1.0 - f) + tab_t[i + 1] * f, tab_d[i] * (1.0 - f) + tab_d[i + 1] * f


@njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"})
def _taper(rho, r1, r2):
    """1 within r1, 0 beyond r2, a smoothstep (3 x^2 - 2 x^3) between."""
    if rho <= r1:
        return 1.0
    if rho >= r2:
        return 0.0
    x = (r2 - rho) / (r2 - r1)
    return x * x * (3.0 - 2.0 * x)


@njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"})
def _chord(cx, dy2, r2sq, lo, hi, W):
    """The columns [x_lo, x_hi) of the row at squared distance ``dy2`` from the centre
    (column ``cx``) that can lie within the circle of squared radius ``r2sq`` (one column
    of margin each side: the caller's exact test decides), within [lo, hi) and the image."""
    h = np.sqrt(r2sq - dy2)
    return max(lo, int(np.floor(cx - h)) - 1, 0), min(hi, int(np.floor(cx + h)) + 2, W)


@njit(cache=True)
def _solve(A, v, n):
    """Solve the symmetric positive system A x = v (n x n, Gaussian elimination with
    partial pivoting, in place).  Returns False when singular."""
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(A[i, k]) > abs(A[p, k]):
                p = i
        if abs(A[p, k]) < 1e-300:
            return False
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            v[k], v[p] = v[p], v[k]
        for i in range(k + 1, n):
            f = A[i, k] / A[k, k]
            for j in range(k, n):
                A[i, j] -= f * A[k, j]
            v[i] -= f * v[k]
    for k in range(n - 1, -1, -1):
        s = v[k]
        for j in range(k + 1, n):
            s -= A[k, j] * v[j]
        v[k] = s / A[k, k]
    return True


@njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"})
def fit_spots(sig, r0, c0, tab_t, tab_d, du, w_in, w_out, fit_size, lam_lo, lam_hi, max_iterations, tolerance,
              size_amplitude=0.0, min_start=-np.inf):
    """Least-squares fit of a radial template to every spot (Gauss-Newton).

    Parameters
    ----------
    sig : float64 array (rows, cols)
        Background-subtracted image.
    r0, c0 : float64 arrays (n,)
        Starting centres (row, col), px.
    tab_t, tab_d : float64 arrays (m,)
        Template ``T(u)`` (1 at u = 0) and its derivative ``dT/du`` on the grid
        ``u = k du``, px (0 beyond the table).
    du : float
        Grid step of the tables, px.
    w_in, w_out : float
        Window: weight 1 within ``w_in`` of the current centre, a smoothstep taper
        to 0 at ``w_out``, px (independent of ``lam``, which is then orthogonal to the
        centre).
    fit_size : bool
        Fit the size factor ``lam`` (else fixed at 1) ...
    size_amplitude : float
        ... of the spots whose starting amplitude significance (``b`` times
        ``sqrt(sum w (T - <T>_w)^2)``, image units) is at least this: a faint spot's
        size is noise, and fitting it costs position precision.
    min_start : float
        Spots whose starting amplitude significance (as above) is below this are not
        fitted (iterations -2; their other columns are those of the start): a noise
        candidate would wander for all the iterations, and its fit could not make it
        significant.
    lam_lo, lam_hi : float
        Bounds of ``lam``.
    max_iterations : int
        Most Gauss-Newton steps.
    tolerance : float
        Stop when both coordinates move less than this, px.

    Returns
    -------
    out : float64 array (n, 8)
        Columns row, col, a, b, lam, the matched filter ``sum w T sig / sqrt(sum
        (w T)^2)``, the number of iterations (negative: the normal equations
        were singular) and the amplitude's significance with the local background
        free, ``b sum w Tc^2 / sqrt(sum (w Tc)^2)`` with ``Tc = T - <T>_w``.  The
        matched filter and the free significance are taken in the window of the last
        step (its centre and size within ``tolerance`` of the final ones), else (the
        fit stopped at ``max_iterations``, or the size moved more) at the final centre.

    Notes
    -----
    One pass over the window per step: its sums do not depend on ``a`` and ``b``
    (the centre and size columns of the Jacobian are ``b`` times the unit-amplitude
    ones), so the linear start (``a``, ``b`` by weighted least squares at the
    starting centre) and the first step share a pass, and each pass also gives the
    window sums of the matched filter.
    """
    H, W = sig.shape
    n = r0.size
    out = np.zeros((n, 8))
    inv_du = 1.0 / du
    A = np.empty((5, 5))
    v = np.empty(5)
    r2sq = w_out * w_out
    half = int(np.ceil(w_out + 0.5))
    for k in range(n):
        cy = r0[k]
        cx = c0[k]
        lam = 1.0
        a = 0.0
        b = 0.0
        it_done = 0
        failed = False
        skipped = False
        final = False  # the next pass only gives the window sums at the final centre
        npar = 4
        s0 = s1 = s11 = sy = s1y = g0 = g1 = g11 = 0.0
        for it in range(max_iterations + 1):
            # one pass: the window sums (s, g) and the unit-amplitude normal equations
            rb = int(np.rint(cy))
            cb = int(np.rint(cx))
            s0 = s1 = s11 = sy = s1y = g0 = g1 = g11 = 0.0
            p2 = p3 = p4 = q2 = q3 = q4 = 0.0
            h22 = h23 = h24 = h33 = h34 = h44 = 0.0
            z2 = z3 = z4 = 0.0
            inv_lam = 1.0 / lam
            # the pass at max_iterations takes no step: its window sums only, as after convergence
            sums_only = final or it == max_iterations
            for y in range(max(rb - half, 0), min(rb + half + 1, H)):
                dy = y - cy
                dy2 = dy * dy
                if dy2 >= r2sq:
                    continue
                x_lo, x_hi = _chord(cx, dy2, r2sq, cb - half, cb + half + 1, W)
                for x in range(x_lo, x_hi):
                    dx = x - cx
                    rr = dy2 + dx * dx
                    if rr >= r2sq:
                        continue
                    rho = np.sqrt(rr)
                    w = _taper(rho, w_in, w_out)
                    u = rho * inv_lam
                    t, d = _table2(tab_t, tab_d, u, inv_du)
                    val = sig[y, x]
                    if rho > 1e-12:
                        g = -d * inv_lam / rho
                    else:
                        g = 0.0
                    j2 = g * dy
                    j3 = g * dx
                    j4 = -d * u * inv_lam
                    wt1 = w * t
                    w2 = w * j2
                    w3 = w * j3
                    w4 = w * j4
                    s0 += w
                    s1 += wt1
                    s11 += wt1 * t
                    sy += w * val
                    s1y += wt1 * val
                    g0 += w * w
                    g1 += w * wt1
                    g11 += wt1 * wt1
                    if sums_only:  # the window sums only
                        continue
                    p2 += w2
                    p3 += w3
                    p4 += w4
                    q2 += w2 * t
                    q3 += w3 * t
                    q4 += w4 * t
                    h22 += w2 * j2
                    h23 += w2 * j3
                    h24 += w2 * j4
                    h33 += w3 * j3
                    h34 += w3 * j4
                    h44 += w4 * j4
                    z2 += w2 * val
                    z3 += w3 * val
                    z4 += w4 * val
            if final:
                break
            if it == 0:
                # linear start: a, b by weighted least squares at the starting centre
                det = s0 * s11 - s1 * s1
                if s0 <= 0.0 or abs(det) < 1e-300:
                    failed = True
                    break
                a = (s11 * sy - s1 * s1y) / det
                b = (s0 * s1y - s1 * sy) / det
                sig_b = b * np.sqrt(max(s11 - s1 * s1 / s0, 0.0))
                if sig_b < min_start:
                    skipped = True
                    break
                if fit_size and sig_b >= size_amplitude:
                    npar = 5
            if it == max_iterations:
                break  # unconverged (or no steps): this pass was at the final centre
            # the normal equations at the current a, b: J = (1, t, b j2, b j3, b j4)
            bb = b * b
            A[0, 0] = s0
            A[0, 1] = A[1, 0] = s1
            A[0, 2] = A[2, 0] = b * p2
            A[0, 3] = A[3, 0] = b * p3
            A[0, 4] = A[4, 0] = b * p4
            A[1, 1] = s11
            A[1, 2] = A[2, 1] = b * q2
            A[1, 3] = A[3, 1] = b * q3
            A[1, 4] = A[4, 1] = b * q4
            A[2, 2] = bb * h22
            A[2, 3] = A[3, 2] = bb * h23
            A[2, 4] = A[4, 2] = bb * h24
            A[3, 3] = bb * h33
            A[3, 4] = A[4, 3] = bb * h34
            A[4, 4] = bb * h44
            v[0] = sy - a * s0 - b * s1
            v[1] = s1y - a * s1 - b * s11
            v[2] = b * (z2 - a * p2 - b * q2)
            v[3] = b * (z3 - a * p3 - b * q3)
            v[4] = b * (z4 - a * p4 - b * q4)
            for i in range(npar):
                A[i, i] *= 1.0 + 1e-9
            if not _solve(A, v, npar):
                failed = True
                break
            a += v[0]
            b += v[1]
            dr = min(max(v[2], -1.0), 1.0)
            dc = min(max(v[3], -1.0), 1.0)
            cy += dr
            cx += dc
            dlam = 0.0
            if npar == 5:
                lam_new = min(max(lam + min(max(v[4], -0.25), 0.25), lam_lo), lam_hi)
                dlam = lam_new - lam
                lam = lam_new
            it_done = it + 1
            if abs(dr) < tolerance and abs(dc) < tolerance:
                # the window sums of this pass serve the matched filter unless the size moved:
                # then one more pass, at the final centre, for them
                if abs(dlam) < tolerance:
                    break
                final = True
        wt = s1y / np.sqrt(g11) if g11 > 0 else 0.0
        # the amplitude's significance with the local background free: b sum w Tc^2 /
        # sqrt(sum w^2 Tc^2), Tc = T - <T>_w (noise units: the image noise)
        m = s1 / s0 if s0 > 0 else 0.0
        den = g11 - 2.0 * m * g1 + m * m * g0
        out[k, 7] = b * (s11 - m * s1) / np.sqrt(den) if den > 0 else 0.0
        out[k, 0] = cy
        out[k, 1] = cx
        out[k, 2] = a
        out[k, 3] = b
        out[k, 4] = lam
        out[k, 5] = wt
        out[k, 6] = -1.0 if failed else (-2.0 if skipped else float(it_done))
    return out


@njit(cache=True)
def radial_bins(sig, r, c, h, r_fit, dr):
    """Counts, sums of radii and sums of values of the pixels of ``sig`` within ``r_fit``
    px of the centres (r, c), over the squares of half-width ``h`` px around their
    pixels (inside the image), in radius bins of ``dr`` px (``int(r_fit / dr) + 1``
    bins).  The slow reference is ``_radial_bins_numpy`` in
    :mod:`granmri.tracers.location`."""
    n = int(r_fit / dr) + 1
    cnt = np.zeros(n)
    srho = np.zeros(n)
    sval = np.zeros(n)
    inv = 1.0 / dr
    for k in range(r.size):
        rb = int(np.rint(r[k]))
        cb = int(np.rint(c[k]))
        for y in range(rb - h, rb + h + 1):
            dy = y - r[k]
            for x in range(cb - h, cb + h + 1):
                dx = x - c[k]
                rho = np.sqrt(dy * dy + dx * dx)
                if rho < r_fit:
                    i = int(rho * inv)
                    cnt[i] += 1.0
                    srho[i] += rho
                    sval[i] += sig[y, x]
    return cnt, srho, sval


@njit(cache=True)
def outside_pixels(sig, r, c, radius, step):
    """The pixels ``sig[::step, ::step]`` farther than ``radius`` px from every
    centre's pixel (``rint`` of (r, c)), in raster order, and the number of pixels of
    that grid (the slow reference is ``_outside_pixels_numpy`` in
    :mod:`granmri.tracers.location`)."""
    H, W = sig.shape
    mask = np.zeros((H, W), np.bool_)
    h = int(np.ceil(radius))
    r2 = radius * radius
    for k in range(r.size):
        rb = int(np.rint(r[k]))
        cb = int(np.rint(c[k]))
        for dy in range(-h, h + 1):
            y = rb + dy
            if y < 0 or y >= H:
                continue
            for dx in range(-h, h + 1):
                x = cb + dx
                if x < 0 or x >= W or dy * dy + dx * dx > r2:
                    continue
                mask[y, x] = True
    nr = (H + step - 1) // step
    nc = (W + step - 1) // step
    out = np.empty(nr * nc)
    n = 0
    for y in range(0, H, step):
        for x in range(0, W, step):
            if not mask[y, x]:
                out[n] = sig[y, x]
                n += 1
    return out[:n], nr * nc


@njit(cache=True)
def _surface_lsq(A, v, m, coef):
    """Least squares of the 6-term surface A coef = v over the rows m (normal
    equations); False when singular."""
    M = np.zeros((6, 6))
    b = np.zeros(6)
    for i in range(A.shape[0]):
        if not m[i]:
            continue
        for j in range(6):
            b[j] += A[i, j] * v[i]
            for k in range(6):
                M[j, k] += A[i, j] * A[i, k]
    for j in range(6):
        M[j, j] += 1e-12
    ok = _solve(M, b, 6)
    for j in range(6):
        coef[j] = b[j]
    return ok


@njit(cache=True)
def quadratic_surface(x, y, v, ok, min_spots):
    """Robust quadratic surface coef . (1, x, y, x^2, x y, y^2) fitted to the values v of
    the points ok: least squares, then again without the points beyond 3 robust sigma
    (1.4826 median |residual|) of the first fit.  Returns (coef, success); fails with
    fewer than ``min_spots`` points.  The slow reference is ``_quadratic_surface_numpy``
    in :mod:`granmri.tracers.location`."""
    n = x.size
    coef = np.zeros(6)
    cnt = 0
    for i in range(n):
        if ok[i]:
            cnt += 1
    if cnt < min_spots:
        return coef, False
    A = np.empty((n, 6))
    for i in range(n):
        A[i, 0] = 1.0
        A[i, 1] = x[i]
        A[i, 2] = y[i]
        A[i, 3] = x[i] * x[i]
        A[i, 4] = x[i] * y[i]
        A[i, 5] = y[i] * y[i]
    if not _surface_lsq(A, v, ok, coef):
        return coef, False
    res = np.empty(n)
    ares = np.empty(cnt)
    j = 0
    for i in range(n):
        f = 0.0
        for k in range(6):
            f += A[i, k] * coef[k]
        res[i] = v[i] - f
        if ok[i]:
            ares[j] = abs(res[i])
            j += 1
    cut = 3.0 * 1.4826 * max(np.median(ares), 1e-12)
    sel = np.zeros(n, np.bool_)
    cnt = 0
    for i in range(n):
        if ok[i] and abs(res[i]) < cut:
            sel[i] = True
            cnt += 1
    if cnt < min_spots:
        return coef, False
    if not _surface_lsq(A, v, sel, coef):
        return coef, False
    return coef, True


@njit(cache=True)
def robust_stats(sub, probe):
    """(level, noise, skewness): the median and MAD (x 1.4826) of ``probe`` set a
    window of 3.5 MAD around the median; the mean, standard deviation and skewness of
    the values of ``sub`` inside it (the median and MAD alone with fewer than 16).  The
    slow reference is ``_robust_stats_numpy`` in :mod:`granmri.tracers.location`."""
    med = np.median(probe)
    dev = np.empty(probe.size)
    for i in range(probe.size):
        dev[i] = abs(probe[i] - med)
    mad = np.median(dev) * 1.4826
    if mad <= 0:
        return med, 0.0, 0.0
    lim = 3.5 * mad
    n = 0
    s1 = 0.0
    for i in range(sub.size):
        if abs(sub[i] - med) < lim:
            n += 1
            s1 += sub[i]
    if n < 16:
        return med, mad, 0.0
    m = s1 / n
    s2 = 0.0
    s3 = 0.0
    for i in range(sub.size):
        if abs(sub[i] - med) < lim:
            z = sub[i] - m
            s2 += z * z
            s3 += z * z * z
    sd = np.sqrt(s2 / n)
    skew = s3 / n / sd ** 3 if sd > 0 else 0.0
    return m, sd, skew


@njit(cache=True)
def drop_close(r, c, score, separation):
    """Of two points (r, c) at most ``separation`` apart, the one of lower ``score`` is
    dropped (greedy, highest score first; ties in index order): the mask of the points
    kept.  The slow reference is ``_drop_close_numpy`` in :mod:`granmri.tracers.location`
    (a k-d tree)."""
    n = r.size
    keep = np.ones(n, np.bool_)
    if n < 2:
        return keep
    oy = np.argsort(r, kind="mergesort")
    rs = r[oy]
    s2 = separation * separation
    for a in np.argsort(-score, kind="mergesort"):
        if not keep[a]:
            continue
        lo = np.searchsorted(rs, r[a] - separation, side="left")
        hi = np.searchsorted(rs, r[a] + separation, side="right")
        for q in range(lo, hi):
            j = oy[q]
            if j == a or not keep[j]:
                continue
            dy = r[j] - r[a]
            dx = c[j] - c[a]
            if dy * dy + dx * dx <= s2:
                keep[j] = False
    return keep


@njit(cache=True)
def block_medians(img, nb_r, br, nb_c, bc):
    """The median of the pixels in every other row and column (a quarter of them) of
    each of the nb_r x nb_c blocks of br x bc pixels of ``img`` (the background
    surface's nodes; the slow reference is ``_block_medians_numpy`` in
    :mod:`granmri.tracers.location`)."""
    nr = (br + 1) // 2
    nc = (bc + 1) // 2
    buf = np.empty(nr * nc)
    med = np.empty((nb_r, nb_c))
    for i in range(nb_r):
        for j in range(nb_c):
            n = 0
            for y in range(i * br, (i + 1) * br, 2):
                for x in range(j * bc, (j + 1) * bc, 2):
                    buf[n] = img[y, x]
                    n += 1
            med[i, j] = np.median(buf)
    return med


@njit(cache=True)
def bilinear_rows_cols(grid, iy, fy, ix, fx):
    """The bilinear interpolation of ``grid`` at every (row, col) of the output: rows at
    grid index ``iy + fy``, columns at ``ix + fx`` (lower index and fraction per output
    row / column).  The slow reference is the numpy expression in
    ``_bilinear_numpy`` of :mod:`granmri.tracers.location`."""
    H = iy.size
    W = ix.size
    out = np.empty((H, W))
    for y in range(H):
        a = iy[y]
        f = fy[y]
        for x in range(W):
            b = ix[x]
            g = fx[x]
            top = grid[a, b] * (1.0 - g) + grid[a, b + 1] * g
            bot = grid[a + 1, b] * (1.0 - g) + grid[a + 1, b + 1] * g
            out[y, x] = top * (1.0 - f) + bot * f
    return out


@njit(cache=True)
def _disc(r, R, s):
    """disc_profile of :mod:`granmri.tracers.location` at one radius (1 at the centre)."""
    k = 1.0 / (np.sqrt(2.0) * s)
    if R * k < 1e-3:
        return np.exp(-0.5 * (r / s) ** 2)
    return (math.erf((R - r) * k) + math.erf((R + r) * k)) / (2.0 * math.erf(R * k))


@njit(cache=True)
def _profile_cost(r, v, w2, R, s, res):
    """Weighted residuals (into ``res``) and cost of a + b disc(r; R, s), a and b in closed form."""
    n = r.size
    S0 = 0.0
    St = 0.0
    Stt = 0.0
    Sv = 0.0
    Stv = 0.0
    for i in range(n):
        t = _disc(r[i], R, s)
        res[i] = t
        S0 += w2[i]
        St += w2[i] * t
        Stt += w2[i] * t * t
        Sv += w2[i] * v[i]
        Stv += w2[i] * t * v[i]
    det = S0 * Stt - St * St
    if det <= 0.0:
        return np.inf
    a = (Stt * Sv - St * Stv) / det
    b = (S0 * Stv - St * Sv) / det
    c = 0.0
    for i in range(n):
        e = np.sqrt(w2[i]) * (a + b * res[i] - v[i])
        res[i] = e
        c += e * e
    return c


@njit(cache=True)
def fit_profile(r, v, w2, R0, s0, iterations):
    """Least-squares a + b disc(r; R, s) to a binned radial profile (Levenberg-Marquardt
    on R >= 0, projected, and log s; a, b in closed form; forward-difference Jacobian).

    Parameters
    ----------
    r, v, w2 : float64 arrays (n,)
        Bin radii (px), mean values and squared weights (counts).
    R0, s0 : float
        Starting radius and edge blur, px.
    iterations : int

    Returns
    -------
    (R, s) : floats, px
    """
    n = r.size
    res = np.empty(n)
    rR = np.empty(n)
    rq = np.empty(n)
    R = max(R0, 0.0)
    q = np.log(s0)
    c0 = _profile_cost(r, v, w2, R, np.exp(q), res)
    if not np.isfinite(c0):
        return np.nan, np.nan
    mu = 1e-2
    hR = 1e-4 * max(1.0, s0)
    hq = 1e-4
    for _ in range(iterations):
        cR = _profile_cost(r, v, w2, R + hR, np.exp(q), rR)
        cq = _profile_cost(r, v, w2, R, np.exp(q + hq), rq)
        if not (np.isfinite(cR) and np.isfinite(cq)):
            break
        a11 = 0.0
        a12 = 0.0
        a22 = 0.0
        g1 = 0.0
        g2 = 0.0
        for i in range(n):
            j1 = (rR[i] - res[i]) / hR
            j2 = (rq[i] - res[i]) / hq
            a11 += j1 * j1
            a12 += j1 * j2
            a22 += j2 * j2
            g1 += j1 * res[i]
            g2 += j2 * res[i]
        improved = False
        dc = 0.0
        d1 = 0.0
        d2 = 0.0
        for _ in range(8):
            m11 = a11 * (1.0 + mu) + 1e-12
            m22 = a22 * (1.0 + mu) + 1e-12
            det = m11 * m22 - a12 * a12
            if det <= 0.0:
                mu *= 4.0
                continue
            d1 = -(m22 * g1 - a12 * g2) / det
            d2 = -(m11 * g2 - a12 * g1) / det
            R1 = max(R + d1, 0.0)
            q1 = q + d2
            c1 = _profile_cost(r, v, w2, R1, np.exp(q1), rR)
            if c1 < c0:
                dc = c0 - c1
                R = R1
                q = q1
                c0 = c1
                for i in range(n):
                    res[i] = rR[i]
                mu = max(mu / 3.0, 1e-6)
                improved = True
                break
            mu *= 4.0
        if not improved or dc <= 1e-7 * c0 or (R == 0.0 and abs(d2) < 1e-5):
            break
    return R, np.exp(q)


@njit(cache=True)
def gaussian_smooth(img, sigma, truncate):
    """Separable Gaussian smoothing of a float32 image, edges continued by their
    nearest pixel: ``scipy.ndimage.gaussian_filter(img, sigma, mode="nearest",
    truncate=truncate)`` (its slow reference; a test compares both).

    Parameters
    ----------
    img : float32 array (rows, cols)
    sigma : float
        Standard deviation, px (> 0).
    truncate : float
        Kernel half-width in sigmas (radius ``int(truncate * sigma + 0.5)`` px, as scipy).

    Returns
    -------
    float32 array (rows, cols)
    """
    H, W = img.shape
    rad = int(truncate * sigma + 0.5)
    n = 2 * rad + 1
    wk = np.empty(n)
    s = 0.0
    for k in range(n):
        x = k - rad
        wk[k] = np.exp(-0.5 * x * x / (sigma * sigma))
        s += wk[k]
    for k in range(n):
        wk[k] /= s
    wk32 = wk.astype(np.float32)
    tmp = np.empty((H, W), np.float32)
    pad = np.empty(W + 2 * rad, np.float32)
    for y in range(H):
        for x in range(W + 2 * rad):
            pad[x] = img[y, min(max(x - rad, 0), W - 1)]
        for x in range(W):
            tmp[y, x] = 0.0
        for k in range(n):
            wv = wk32[k]
            for x in range(W):
                tmp[y, x] += wv * pad[x + k]
    out = np.empty((H, W), np.float32)
    acc = np.empty(W, np.float32)
    for y in range(H):
        for x in range(W):
            acc[x] = np.float32(0.0)
        for k in range(n):
            yy = min(max(y + k - rad, 0), H - 1)
            wv = wk32[k]
            for x in range(W):
                acc[x] += wv * tmp[yy, x]
        for x in range(W):
            out[y, x] = acc[x]
    return out


@njit(cache=True, fastmath={"reassoc", "contract"})
def axis_autocorrelation(img, lags):
    """The image's autocorrelation along the two axes: for each lag l the mean of
    ``img[y, x] img[y, x + l]`` and of ``img[y, x] img[y + l, x]`` over their pixel
    pairs, averaged (the slow reference is ``_axis_autocorrelation_numpy`` in
    :mod:`granmri.tracers.location`; a test compares both).  Sums are in float32 per
    row (reassociated: vectorised), float64 over the rows.

    Parameters
    ----------
    img : float32 array (rows, cols)
    lags : int64 array (m,)
        Lags, px (0 <= lag < min(rows, cols)).

    Returns
    -------
    float64 array (m,)
    """
    H, W = img.shape
    out = np.empty(lags.size)
    for k in range(lags.size):
        l = lags[k]
        tot_x = 0.0
        tot_y = 0.0
        for y in range(H):
            row = img[y]
            s = np.float32(0.0)
            for x in range(W - l):  # along x
                s += row[x] * row[x + l]
            tot_x += s
            if y + l < H:
                row2 = img[y + l]
                s = np.float32(0.0)
                for x in range(W):  # along y
                    s += row[x] * row2[x]
                tot_y += s
        out[k] = 0.5 * (tot_x / (H * (W - l)) + tot_y / ((H - l) * W))
    return out


@njit(cache=True)
def nearest_distances(r, c):
    """Distance from every point (r, c) to its nearest other point, px (inf for a lone
    point): the points sorted by row, each scanned outwards until the row gap exceeds
    the nearest distance found.  The slow reference is ``_nearest_distances_numpy`` in
    :mod:`granmri.tracers.location` (a k-d tree)."""
    n = r.size
    out = np.full(n, np.inf)
    if n < 2:
        return out
    order = np.argsort(r, kind="mergesort")
    rs = r[order]
    cs = c[order]
    for q in range(n):
        best = np.inf
        j = q + 1
        while j < n:
            dy = rs[j] - rs[q]
            if dy * dy >= best:
                break
            dx = cs[j] - cs[q]
            d2 = dy * dy + dx * dx
            if d2 < best:
                best = d2
            j += 1
        j = q - 1
        while j >= 0:
            dy = rs[q] - rs[j]
            if dy * dy >= best:
                break
            dx = cs[j] - cs[q]
            d2 = dy * dy + dx * dx
            if d2 < best:
                best = d2
            j -= 1
        out[order[q]] = np.sqrt(best)
    return out


@njit(cache=True)
def template_tables(R, s, du, n):
    """The template disc(u; R, s) (``_disc``) and its derivative on the grid u = k du,
    k = 0 .. n - 1 (the derivative by central differences, one-sided at
    the far end, 0 at u = 0: ``numpy.gradient``).  The slow reference is
    ``_template_tables`` with ``engine="numpy"`` in :mod:`granmri.tracers.location`."""
    t = np.empty(n)
    for i in range(n):
        t[i] = _disc(i * du, R, s)
    d = np.empty(n)
    d[0] = 0.0
    for i in range(1, n - 1):
        d[i] = (t[i + 1] - t[i - 1]) / (2.0 * du)
    d[n - 1] = (t[n - 1] - t[n - 2]) / du
    return t, d


@njit(cache=True)
def window_integrals(tab_t, tab_d, h, w_in, w_out):
    """(background, free, lam, kappa) of ``_window_integrals`` in
    :mod:`granmri.tracers.location` (its slow reference, ``engine="numpy"``): radial
    integrals of the tapered window and the template at the midpoints of the tables'
    grid (step ``h``)."""
    n = int(np.ceil(w_out / h))
    K = np.empty(n)
    w = np.empty(n)
    t = np.empty(n)
    da = np.empty(n)
    skk = 0.0
    sk = 0.0
    sw = 0.0
    skt = 0.0
    num = 0.0
    den = 0.0
    for i in range(n):
        rho = i * h + 0.5 * h
        x = min(max((w_out - rho) / (w_out - w_in), 0.0), 1.0)
        wi = x * x * (3.0 - 2.0 * x)
        ti = 0.5 * (tab_t[i] + tab_t[i + 1])
        dti = 0.5 * (tab_d[i] + tab_d[i + 1])
        dai = 2.0 * np.pi * h * rho
        Ki = wi * ti
        K[i] = Ki
        w[i] = wi
        t[i] = ti
        da[i] = dai
        skk += Ki * Ki * dai
        sk += Ki * dai
        sw += wi * dai
        skt += Ki * ti * dai
        num += wi * rho * rho * ti * dti
        den += wi * dti * dti * rho
    kk = np.sqrt(skk)
    mt = sk / sw
    f1 = 0.0
    f2 = 0.0
    for i in range(n):
        tc = t[i] - mt
        f1 += w[i] * tc * tc * da[i]
        f2 += w[i] * w[i] * tc * tc * da[i]
    free = f1 / np.sqrt(f2)
    # sum (dK/drho)^2 da, the derivative as numpy.gradient (central, one-sided at the ends)
    sd = 0.0
    for i in range(n):
        if i == 0:
            g = (K[1] - K[0]) / h
        elif i == n - 1:
            g = (K[n - 1] - K[n - 2]) / h
        else:
            g = (K[i + 1] - K[i - 1]) / (2.0 * h)
        sd += g * g * da[i]
    kappa = -num / den if den > 0 else 0.0
    return sk / kk, free / (skt / kk), 0.5 * sd / (kk * kk), kappa


@njit(cache=True)
def block_surface_span(med):
    """(success, range, scatter) of the quadratic surface (``quadratic_surface``) fitted
    to the block medians ``med`` (rows, cols) over block coordinates spread evenly on
    [-1, 1]: the surface's range over the blocks and the medians' standard deviation
    about it.  The slow reference is ``_block_surface_span_numpy`` in
    :mod:`granmri.tracers.location`."""
    nb_r, nb_c = med.shape
    m = nb_r * nb_c
    x = np.empty(m)
    y = np.empty(m)
    v = np.empty(m)
    for i in range(nb_r):
        yi = -1.0 + 2.0 * i / (nb_r - 1) if nb_r > 1 else -1.0
        for j in range(nb_c):
            q = i * nb_c + j
            x[q] = -1.0 + 2.0 * j / (nb_c - 1) if nb_c > 1 else -1.0
            y[q] = yi
            v[q] = med[i, j]
    coef, good = quadratic_surface(x, y, v, np.ones(m, np.bool_), 6)
    if not good:
        return False, 0.0, 0.0
    lo = np.inf
    hi = -np.inf
    s1 = 0.0
    s2 = 0.0
    res = np.empty(m)
    for q in range(m):
        f = coef[0] + coef[1] * x[q] + coef[2] * y[q] + coef[3] * x[q] * x[q] + coef[4] * x[q] * y[q] \
            + coef[5] * y[q] * y[q]
        lo = min(lo, f)
        hi = max(hi, f)
        res[q] = v[q] - f
        s1 += res[q]
    mean = s1 / m
    for q in range(m):
        s2 += (res[q] - mean) ** 2
    return True, hi - lo, np.sqrt(s2 / m)


@njit(cache=True)
def autocorrelation_halfwidth(a, L):
    """The half-maximum lag (px) of the axis autocorrelation (``axis_autocorrelation``)
    of the mean-subtracted float32 image ``a``, nan when undefined: the baseline is the
    median at lags L/2, 3L/4 and L; lags 1, 2, ... are computed until the profile falls
    to a quarter of lag 1 (at most L); the zero-lag value is extrapolated by a straight
    line in (lag^2, log profile) through the positive lags, and the half maximum found by
    linear interpolation.  The slow reference is ``_autocorrelation_halfwidth_numpy`` in
    :mod:`granmri.tracers.location`."""
    one = np.empty(1, np.int64)
    base = np.median(axis_autocorrelation(a, np.array([L // 2, (3 * L) // 4, L], dtype=np.int64)))
    prof = np.zeros(L + 1)
    one[0] = 1
    prof[1] = axis_autocorrelation(a, one)[0] - base
    if not prof[1] > 0:
        return np.nan
    k = 1
    while k < L:
        k += 1
        one[0] = k
        prof[k] = axis_autocorrelation(a, one)[0] - base
        if prof[k] <= 0.25 * prof[1]:
            break
    p1 = prof[1]
    # straight line log(profile) = icpt + slope lag^2 through the positive lags 1..k
    n = 0
    mx = 0.0
    my = 0.0
    for l in range(1, k + 1):
        if prof[l] > 0:
            n += 1
            mx += l * l
            my += np.log(prof[l])
    if n >= 2:
        mx /= n
        my /= n
        sxy = 0.0
        sxx = 0.0
        for l in range(1, k + 1):
            if prof[l] > 0:
                dx = l * l - mx
                sxy += dx * (np.log(prof[l]) - my)
                sxx += dx * dx
        slope = sxy / sxx
        a0 = np.exp(my - slope * mx) if slope < 0 else p1
    else:
        a0 = 2.0 * p1
    a0 = max(a0, p1)
    for j in range(1, k + 1):
        if prof[j] < 0.5 * a0:
            if j == 1:
                return min(max(0.5 * a0 / max(a0 - p1, 1e-30), 0.3), 1.0)
            y0 = prof[j - 1]
            y1 = prof[j]
            return (j - 1) + (y0 - 0.5 * a0) / (y0 - y1)
    return np.nan
