"""Layer profiles: the boundary x_b(y) per image row, D(y), its bins and erf fits.

Per row (an image row of the rectified layer at height y), the boundary is first
located coarsely by the best single split of the row into upstream | downstream
pixels, then refined by integrating the upstream *area fraction* over a window around
it: ``x_b = x_left + pixel_size * sum(f)``, exact for a sharp boundary and unbiased for
a boundary smeared symmetrically over a grain or two.  The fraction f of a pixel shared
by grains of both colours comes from a two-colour mixture model in linear light (the
photo is decoded from sRGB): the pixel is A * c_up + B * c_down with the two end-member
colours averaged next to the boundary in its row band, and f = A / (A + B), which
neither a lighting gradient nor grain shading changes.  A threshold on colour would
count mixed pixels as the brighter colour (a 20 % white pixel already looks white in
chromaticity) and bias x_b by a few tenths of a mm.  Where the boundary runs obliquely
the window widens with the local slope; rows hidden behind a wall, of unknown colour, or
whose boundary left the view are flagged, not guessed.  D(y) is not
assumed to be one step: a closed cell's layer below the band's apex shows D = 1 in the
middle falling to 0 at both walls, and each row is read on its own.  Zone centres
(:func:`layer_zones`) fit one erf step where the profile has one step, and fit the
halves y < W/2 and y > W/2 separately where it has two (a hump or a trough).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from granmri.excavation.colours import SIDE_DOWN, SIDE_UP, Classification
from granmri.excavation.rig import ExcavationError
from granmri.profiles import fit_erf

__all__ = ["layer_profile", "estimate_x0", "estimate_shear", "bin_profile", "layer_zones"]


def layer_profile(labels, x, y, *, x0=None, S, window=4.0, min_valid=0.5, edge=1.0, err_window=1.0):
    """Boundary position x_b(y) per image row and D(y) = (x_b - x0) / S.

    Parameters
    ----------
    labels : Classification or numpy.ndarray, (ny, nx)
        Per-pixel side: 0 upstream colour, 1 downstream colour, -1 unknown.
    x, y : numpy.ndarray
        Pixel centres along the columns and rows, mm (uniform spacing).
    x0 : float, optional
        Stripe boundary before shear, mm.  If omitted it is estimated from this layer's
        rows that did not move (:func:`estimate_x0`); only valid if some did not move.
    S : float
        Total shear, mm.
    window : float
        Width of the integration window around the coarse boundary, mm (a few grains
        more than the boundary's smear).
    min_valid : float
        Rows whose window has a smaller fraction of visible pixels are ``hidden``, of
        classified pixels ``unclassified``.
    edge : float
        A boundary closer than this (mm) to the end of the view is reported as having
        left the photo (``beyond_left`` / ``beyond_right``, x_b NaN).
    err_window : float
        Half-width (mm in y) of the neighbourhood whose scatter gives ``x_b_err``.

    Returns
    -------
    pandas.DataFrame
        One row per image row: ``y``, ``x_b``, ``x_b_err`` (mm), ``D``, ``D_err``,
        ``valid_frac``, ``flag`` (``ok``, ``hidden`` (behind a wall), ``unclassified`` (too
        few pixels of a known colour near the boundary), ``beyond_left``,
        ``beyond_right`` (the boundary left the photo)).
    """
    lin = None
    if isinstance(labels, Classification):
        side = labels.side
        visible = labels.visible if labels.visible is not None else side >= 0
        soft = labels.up
        lin = labels.linear if soft is None else None
        band_mm = labels.band_mm
    else:
        side = np.asarray(labels)
        visible = side >= 0
        soft = None
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    ny, nx = side.shape
    if x.size != nx or y.size != ny:
        raise ValueError(f"layer_profile: labels are {side.shape} but x has {x.size} and y {y.size} values")
    if not (S is not None and np.isfinite(S) and S > 0):
        raise ValueError(f"layer_profile: S must be a positive shear in mm, got {S}")
    pixel_size = float(x[1] - x[0]) if nx > 1 else 1.0
    up = (side == SIDE_UP).astype(np.int32)
    dn = (side == SIDE_DOWN).astype(np.int32)
    cu = np.zeros((ny, nx + 1), np.int32)
    cd = np.zeros((ny, nx + 1), np.int32)
    np.cumsum(up, axis=1, out=cu[:, 1:])
    np.cumsum(dn, axis=1, out=cd[:, 1:])
    cost = cd + (cu[:, -1:] - cu)  # downstream left of the split + upstream right of it
    j = np.argmin(cost, axis=1)
    w = max(1, int(round(window / (2 * pixel_size))))
    r = np.arange(ny)
    if lin is not None:
        soft = _local_fractions(lin, side, j, pixel_size,
                                band_rows=max(1, int(round(band_mm / abs(y[1] - y[0]))) if ny > 1 else 1))
    if soft is not None:
        # soft area fractions: upstream share a, downstream share 1 - a of every usable pixel
        ok = np.isfinite(soft) & visible
        a = np.where(ok, soft, 0.0).astype(np.float64)
        cu = np.zeros((ny, nx + 1))
        cd = np.zeros((ny, nx + 1))
        np.cumsum(a, axis=1, out=cu[:, 1:])
        np.cumsum(ok - a, axis=1, out=cd[:, 1:])
        known = ok
        # the coarse split again, now with the mixed pixels counted
        j = np.argmin(cd + (cu[:, -1:] - cu), axis=1)
    else:
        known = side >= 0
    # visible but unclassified pixels (dark gaps, highlights) take the side of the coarse
    # split they lie on, so they do not pull the boundary towards the darker colour
    unk = (visible & ~known).astype(np.int32)
    ck = np.zeros((ny, nx + 1), np.int32)
    np.cumsum(unk, axis=1, out=ck[:, 1:])
    x_edge0 = x[0] - 0.5 * pixel_size

    def integrate(jc, half):
        jl = np.clip(jc - half, 0, nx)
        jr = np.clip(jc + half, 0, nx)
        jm = np.clip(jc, jl, jr)
        nu = cu[r, jr] - cu[r, jl] + (ck[r, jm] - ck[r, jl])
        nd = cd[r, jr] - cd[r, jl] + (ck[r, jr] - ck[r, jm])
        nv = nu + nd
        span = np.maximum(jr - jl, 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            xb = x_edge0 + jl * pixel_size + span * pixel_size * nu / nv
        nk = nv - (ck[r, jr] - ck[r, jl])  # classified (not imputed) pixels
        return xb, nv / span, nk / span

    xb, valid_frac, known_frac = integrate(j, np.full(ny, w))
    # second pass: re-centred on the first estimate, widened where the boundary runs
    # obliquely (a smear of a grain in y spreads it over slope * grain in x)
    if ny > 2:
        dyr = abs(float(y[1] - y[0]))
        sm = pd.Series(xb).rolling(max(3, int(round(1.0 / dyr)) | 1), center=True, min_periods=2).median()
        slope = np.abs(np.gradient(sm.to_numpy(), dyr))
        slope = np.where(np.isfinite(slope), slope, 0.0)
        ext = np.minimum(np.ceil(slope * 0.8 / pixel_size), int(round(15.0 / pixel_size))).astype(int)
        jc = np.where(np.isfinite(xb), np.round((xb - x_edge0) / pixel_size - 0.5), j).astype(int)
        xb, valid_frac, known_frac = integrate(jc, w + ext)
    flag = np.full(ny, "ok", dtype=object)
    hidden = (valid_frac < min_valid) | ~np.isfinite(xb)
    unclassified = ~hidden & (known_frac < min_valid)
    xlo, xhi = x[0] - 0.5 * pixel_size, x[-1] + 0.5 * pixel_size
    left = ~hidden & ~unclassified & (xb < xlo + edge)
    right = ~hidden & ~unclassified & (xb > xhi - edge)
    flag[hidden] = "hidden"
    flag[unclassified] = "unclassified"
    flag[left] = "beyond_left"
    flag[right] = "beyond_right"
    xb = np.where(flag == "ok", xb, np.nan)
    xb_err = _local_scatter(xb, max(1, int(round(err_window / max(abs(y[1] - y[0]) if ny > 1 else 1, 1e-9)))))
    if x0 is None:
        x0 = estimate_x0(xb)
    D = (xb - x0) / S
    return pd.DataFrame({"y": y, "x_b": xb, "x_b_err": xb_err, "D": D, "D_err": xb_err / S,
                         "valid_frac": valid_frac, "flag": flag.astype(str)})


def _local_fractions(lin, side, j, pixel_size, *, band_rows=5, near=0.0, far=12.0, min_pixels=10):
    """Per pixel, the fraction of its area covered by upstream colour (0..1, NaN where
    unusable), from a two-colour mixture model fitted next to the boundary.

    For every row band the mean linear-light colour of the upstream pixels between
    ``far`` and ``near`` mm before the coarse split ``j`` and of the downstream pixels
    between ``near`` and ``far`` mm after it are the two end members; a pixel shared by
    two grains is a sum of the two (light adds linearly), scaled by its shading, so the
    least-squares weights A, B of the end members give its area fraction A / (A + B).
    The end members are local, so a lighting gradient across the photo does not matter.
    Bands without enough pure pixels on both sides keep the hard labels."""
    ny, nx = side.shape
    col = np.arange(nx)[None, :]
    jj = j[:, None]
    dn_, df_ = int(round(near / pixel_size)), int(round(far / pixel_size))
    ok = np.isfinite(lin).all(axis=-1)
    L = (col >= jj - df_) & (col < jj - dn_) & (side == SIDE_UP) & ok
    R = (col >= jj + dn_) & (col < jj + df_) & (side == SIDE_DOWN) & ok
    l0 = np.where(ok[..., None], lin, 0.0)
    SL = np.einsum("ij,ijk->ik", L.astype(np.float32), l0)
    SR = np.einsum("ij,ijk->ik", R.astype(np.float32), l0)
    nL, nR = L.sum(1).astype(float), R.sum(1).astype(float)
    if band_rows > 1:
        from scipy.ndimage import uniform_filter1d

        SL = uniform_filter1d(SL, band_rows, axis=0, mode="nearest") * band_rows
        SR = uniform_filter1d(SR, band_rows, axis=0, mode="nearest") * band_rows
        nL = uniform_filter1d(nL, band_rows, mode="nearest") * band_rows
        nR = uniform_filter1d(nR, band_rows, mode="nearest") * band_rows
    known = ok & (side >= 0)
    up = np.where(known, (side == SIDE_UP).astype(np.float32), np.nan).astype(np.float32)
    good = (nL >= min_pixels) & (nR >= min_pixels)
    if not good.any():
        return up
    cu = SL[good] / nL[good, None]
    cd = SR[good] / nR[good, None]
    # p = A cu + B cd by least squares per pixel: A = s f, B = s (1 - f) for a pixel of
    # which the fraction f is upstream grain and the whole is shaded by s (grain shading,
    # gaps, highlights scale both alike), so f = A / (A + B)
    uu = (cu * cu).sum(1)
    dd = (cd * cd).sum(1)
    ud = (cu * cd).sum(1)
    det = np.maximum(uu * dd - ud * ud, 1e-12)
    pg = l0[good]
    pu = np.einsum("ijk,ik->ij", pg, cu)
    pdn = np.einsum("ijk,ik->ij", pg, cd)
    A = (dd[:, None] * pu - ud[:, None] * pdn) / det[:, None]
    B = (uu[:, None] * pdn - ud[:, None] * pu) / det[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        a = A / (A + B)
        resid = pg - A[..., None] * cu[:, None, :] - B[..., None] * cd[:, None, :]
        off = np.sqrt((resid * resid).sum(-1) / np.maximum((pg * pg).sum(-1), 1e-12))
    sub = np.clip(a, 0.0, 1.0).astype(np.float32)
    kg = known[good]
    # an unclassified pixel (a mixture of the two colours) is used if the mixture explains it
    sub[~ok[good] | ~np.isfinite(a) | (~kg & (off > 0.25)) | ((A + B) <= 0)] = np.nan
    up[good] = sub
    return up


def _local_scatter(v, half):
    """Standard deviation of v about its running median in windows of +-half samples
    (NaN-aware); a per-sample uncertainty."""
    s = pd.Series(v)
    med = s.rolling(2 * half + 1, center=True, min_periods=3).median()
    dev = (s - med).abs()
    mad = dev.rolling(2 * half + 1, center=True, min_periods=3).median()
    out = (1.4826 * mad).to_numpy()
    fill = np.nanmedian(out) if np.isfinite(out).any() else np.nan
    out = np.where(np.isfinite(out) | ~np.isfinite(v), out, fill)
    return np.where(np.isfinite(v), np.maximum(out, 1e-3), np.nan)


def estimate_x0(x_b, *, tol=1.5):
    """Stripe boundary before shear from boundary positions that include material that
    did not move: the median of the positions within ``tol`` mm of the lowest (1st
    percentile).  Assumes the material to the stationary side is present."""
    v = np.asarray(x_b, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ExcavationError("cannot estimate x0: no boundary found in any row")
    lo = np.percentile(v, 1)
    return float(np.median(v[v <= lo + tol]))


def estimate_shear(x_b, x0, *, tol=1.5):
    """Total shear from the part that moved fully: the median of the positions within
    ``tol`` mm of the highest (99th percentile), minus x0."""
    v = np.asarray(x_b, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ExcavationError("cannot estimate S: no boundary found in any row")
    hi = np.percentile(v, 99)
    S = float(np.median(v[v >= hi - tol]) - x0)
    if S <= 2 * tol:
        raise ExcavationError(f"cannot estimate S from the photos (moved part shifted by only {S:.2f} mm); "
                              "give S_mm in the layer table")
    return S


def bin_profile(profile: pd.DataFrame, edges, *, corr=0.5, min_rows=3):
    """Average a per-row profile into y bins.

    Parameters
    ----------
    profile : pandas.DataFrame
        From :func:`layer_profile`.
    edges : array_like
        Bin edges in y, mm.
    corr : float
        Correlation length of neighbouring rows (about a grain), mm: the standard error
        uses n_rows * row_spacing / corr independent samples.
    min_rows : int
        Bins with fewer rows with data (a bin cut by a wall's shadow) are NaN.

    Returns
    -------
    pandas.DataFrame
        ``y`` (bin centre), ``D``, ``D_sem``, ``n`` (rows with data).
    """
    edges = np.asarray(edges, float)
    yc = 0.5 * (edges[1:] + edges[:-1])
    y = profile["y"].to_numpy(float)
    D = profile["D"].to_numpy(float)
    dy_row = float(np.median(np.diff(y))) if len(y) > 1 else corr
    ok = np.isfinite(D)
    b = np.digitize(y[ok], edges) - 1
    inb = (b >= 0) & (b < len(yc))
    b, d = b[inb], D[ok][inb]
    n = np.bincount(b, minlength=len(yc)).astype(float)
    s1 = np.bincount(b, weights=d, minlength=len(yc))
    s2 = np.bincount(b, weights=d * d, minlength=len(yc))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1 / n
        var = np.maximum(s2 / n - mean ** 2, 0.0) * n / np.maximum(n - 1, 1)
        neff = np.maximum(n * dy_row / corr, 1.0)
        sem = np.sqrt(var / neff)
    few = n < min(min_rows, max(1, int(np.median(n[n > 0])) if (n > 0).any() else 1))
    mean[few] = np.nan
    sem[few] = np.nan
    return pd.DataFrame({"y": yc, "D": mean, "D_sem": sem, "n": n.astype(int)})


def layer_zones(binned: pd.DataFrame, *, width=None, two_steps=None, min_step=0.3) -> pd.DataFrame:
    """Erf fits of a layer's D(y): zone centre(s) and width(s).

    Parameters
    ----------
    binned : pandas.DataFrame
        ``y``, ``D`` and optionally ``D_sem`` (:func:`bin_profile`).
    width : float, optional
        Cell width W, mm; the two halves are split at W/2 (default: the middle of the
        y range).
    two_steps : bool, optional
        Force one or two steps; by default two when the middle third of the profile lies
        above (a hump, closed cell below the band's apex) or below both ends by more than
        ``min_step``.

    Returns
    -------
    pandas.DataFrame
        One row per step: ``part`` (``all``, ``left``, ``right``), ``center``, ``width``,
        ``center_err``, ``width_err``, ``low``, ``high``, ``ok``, ``resolved`` (False: the
        width is an upper bound, :class:`granmri.profiles.ErfFit`).
    """
    y = binned["y"].to_numpy(float)
    D = binned["D"].to_numpy(float)
    sig = binned["D_sem"].to_numpy(float) if "D_sem" in binned else None
    ok = np.isfinite(D)
    mid_y = 0.5 * width if width is not None else 0.5 * (y.min() + y.max())
    if two_steps is None:
        two_steps = False
        if ok.sum() >= 8:
            yy, dd = y[ok], D[ok]
            span = yy.max() - yy.min()
            ends_l = dd[:3]
            ends_r = dd[-3:]
            middle = dd[np.abs(yy - mid_y) < span / 6]
            if len(ends_l) and len(ends_r) and len(middle):
                m, a, b = np.mean(middle), np.mean(ends_l), np.mean(ends_r)
                two_steps = bool((m - max(a, b) > min_step) or (min(a, b) - m > min_step))
    parts = [("left", y < mid_y), ("right", y >= mid_y)] if two_steps else [("all", np.ones_like(ok))]
    rows = []
    for part, m in parts:
        f = fit_erf(y[m], D[m], None if sig is None else sig[m])
        rows.append({"part": part, "center": f.center, "width": f.width, "center_err": f.center_err,
                     "width_err": f.width_err, "low": f.low, "high": f.high, "ok": f.ok,
                     "resolved": f.resolved})
    return pd.DataFrame(rows)
