"""Shear-zone profiles: erf fits of D along a line, zone centre and width.

A profile D(x) across a shear zone is fitted with

    D(x) = low + (high - low) * (1 + erf((x - center) / width)) / 2

where ``width`` (mm) is the erf width parameter (D goes from 8 % to 92 % of the step
between ``center - width`` and ``center + width``).  A falling profile has
``high < low``.

A width below half the spacing of the two samples on either side of the centre is not
resolved by the samples (a sharper step reads the same; on binned fields, an empty cell
at the zone centre widens that gap): :func:`fit_erf` then reports ``resolved=False``,
half that gap as ``width`` (an upper bound, ``width_err`` NaN) and the centre known only
to within the gap (``center_err`` at least gap / sqrt(12)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.optimize import curve_fit
from scipy.special import erf

__all__ = ["ErfFit", "erf_step", "fit_erf", "zone_table", "plot_profiles"]


def erf_step(x, center, width, low=0.0, high=1.0):
    """The erf step profile (see the module docstring); x, center, width in mm."""
    x = np.asarray(x, dtype=float)
    return low + (high - low) * 0.5 * (1.0 + erf((x - center) / width))


@dataclass(frozen=True)
class ErfFit:
    """Result of :func:`fit_erf`: centre and width in mm with their standard errors,
    step levels, RMS residual, whether the fit converged onto a real step (``ok``) and
    whether the samples resolve its width (``resolved``; if not, ``width`` is an upper
    bound, half the gap between the samples around the centre, and ``width_err`` NaN)."""

    center: float
    width: float
    low: float
    high: float
    center_err: float
    width_err: float
    rms: float
    n: int
    ok: bool
    resolved: bool = False

    def __call__(self, x):
        return erf_step(x, self.center, self.width, self.low, self.high)


_FAILED = dict(center=np.nan, width=np.nan, low=np.nan, high=np.nan,
               center_err=np.nan, width_err=np.nan, rms=np.nan, ok=False)


def fit_erf(x, D, sigma=None, *, fix_levels=False, min_width=1e-3):
    """Fit an erf step to a profile D(x).

    Parameters
    ----------
    x : array_like
        Positions, mm.
    D : array_like
        Displacement (dimensionless); NaN entries are ignored.
    sigma : array_like, optional
        Standard errors of D (weights); non-finite or zero errors are replaced by the
        median of the finite ones.
    fix_levels : bool
        Fix the step to run between 0 and 1 (rising) or 1 and 0 (falling) instead of
        fitting ``low`` and ``high``.
    min_width : float
        Smallest allowed width, mm (a sharp band fits at this bound).

    Returns
    -------
    ErfFit
        ``ok`` is False (and numbers NaN) when there are fewer than 4 points or the
        profile has no step.  ``resolved`` is False when the fitted width is below half
        the gap between the samples on either side of the centre: ``width`` is then that
        half gap (an upper bound), ``width_err`` NaN and ``center_err`` at least
        gap / sqrt(12) (the centre lies somewhere in the gap).
    """
    x = np.asarray(x, dtype=float)
    D = np.asarray(D, dtype=float)
    good = np.isfinite(x) & np.isfinite(D)
    if sigma is not None:
        sigma = np.asarray(sigma, dtype=float)[good]
    x, D = x[good], D[good]
    n = int(x.size)
    if n < 4 or np.ptp(D) < 0.2:
        return ErfFit(n=n, **_FAILED)
    order = np.argsort(x)
    x, D = x[order], D[order]
    if sigma is not None:
        sigma = sigma[order]
        fin = np.isfinite(sigma) & (sigma > 0)
        fill = np.median(sigma[fin]) if fin.any() else 1.0
        sigma = np.where(fin, sigma, fill)
        sigma = np.maximum(sigma, 1e-3)
    k = max(1, n // 8)
    lo0, hi0 = np.mean(D[:k]), np.mean(D[-k:])
    mid = 0.5 * (lo0 + hi0)
    rising = hi0 >= lo0
    cross = np.nonzero((D >= mid) if rising else (D <= mid))[0]
    c0 = x[cross[0]] if cross.size else x[n // 2]
    span = max(np.ptp(x), 1e-6)
    w0 = max(span / 10, 2 * min_width)
    try:
        if fix_levels:
            lo, hi = (0.0, 1.0) if rising else (1.0, 0.0)
            f = lambda xx, c, w: erf_step(xx, c, w, lo, hi)  # noqa: E731
            p, cov = curve_fit(f, x, D, p0=[c0, w0], sigma=sigma, absolute_sigma=sigma is not None,
                               bounds=([x[0] - span, min_width], [x[-1] + span, 10 * span]), maxfev=4000)
            c, w = p
        else:
            f = erf_step
            p, cov = curve_fit(f, x, D, p0=[c0, w0, lo0, hi0], sigma=sigma,
                               absolute_sigma=sigma is not None,
                               bounds=([x[0] - span, min_width, -0.5, -0.5], [x[-1] + span, 10 * span, 1.5, 1.5]),
                               maxfev=4000)
            c, w, lo, hi = p
    except (RuntimeError, ValueError):
        return ErfFit(n=n, **_FAILED)
    err = np.sqrt(np.clip(np.diag(cov), 0, np.inf)) if np.all(np.isfinite(cov)) else np.full(len(p), np.nan)
    resid = D - erf_step(x, c, w, lo, hi)
    ok = bool(abs(hi - lo) > 0.2 and x[0] <= c <= x[-1])
    c_err, w_err = float(err[0]), float(err[1])
    gap = _gap_around(x, c)
    resolved = bool(w >= 0.5 * gap)
    if not resolved:
        w, w_err = 0.5 * gap, np.nan
        c_err = float(np.fmax(c_err, gap / np.sqrt(12.0)))   # fmax: a NaN error becomes the gap's
    return ErfFit(center=float(c), width=float(w), low=float(lo), high=float(hi),
                  center_err=c_err, width_err=float(w_err),
                  rms=float(np.sqrt(np.mean(resid ** 2))), n=n, ok=ok, resolved=resolved)


def _gap_around(x, c):
    """Spacing (mm) of the two distinct sample positions ``x`` on either side of ``c`` (the
    first or last spacing when ``c`` lies outside)."""
    x = np.unique(x)
    if x.size < 2:
        return 0.0
    i = int(np.clip(np.searchsorted(x, c, side="right"), 1, x.size - 1))
    return float(x[i] - x[i - 1])


def zone_table(ds, along="y", *, fix_levels=False, min_count=1):
    """Erf fits of every row (``along="y"``: D(y) at each height z) or column
    (``along="z"``: D(z) at each y) of a displacement field.

    Parameters
    ----------
    ds : xarray.Dataset
        A displacement field (:mod:`granmri.fields`).
    along : {"y", "z"}
        Direction of the profiles.
    fix_levels : bool
        Passed to :func:`fit_erf`.
    min_count : int
        Cells with fewer samples are ignored.

    Returns
    -------
    pandas.DataFrame
        One row per profile: the fixed coordinate (``z`` or ``y``, mm), ``center``,
        ``width``, ``center_err``, ``width_err``, ``low``, ``high``, ``rms``, ``n``, ``ok``,
        ``resolved`` (see :class:`ErfFit`: where False, ``width`` is an upper bound and
        not to be averaged with measured widths).
    """
    if along not in ("y", "z"):
        raise ValueError(f"along must be 'y' or 'z', got {along!r}")
    other = "z" if along == "y" else "y"
    D = ds["D"].transpose(other, along).values
    S = ds["D_sem"].transpose(other, along).values if "D_sem" in ds else None
    C = ds["count"].transpose(other, along).values if "count" in ds else None
    x = ds[along].values
    rows = []
    for i, v in enumerate(ds[other].values):
        d = D[i].copy()
        if C is not None:
            d[C[i] < min_count] = np.nan
        fit = fit_erf(x, d, None if S is None else S[i], fix_levels=fix_levels)
        rows.append({other: float(v), "center": fit.center, "width": fit.width,
                     "center_err": fit.center_err, "width_err": fit.width_err,
                     "low": fit.low, "high": fit.high, "rms": fit.rms, "n": fit.n, "ok": fit.ok,
                     "resolved": fit.resolved})
    return pd.DataFrame(rows)


def plot_profiles(fld, ax=None, n=6, truth=None):
    """Draw D(y) with its error bars at ``n`` heights of a field, their erf fits, and a
    reference field's D(y) dashed.

    Parameters
    ----------
    fld : xarray.Dataset
        A displacement field.
    ax : matplotlib.axes.Axes, optional
    n : int
        Number of heights, spread over the field's z range.
    truth : xarray.Dataset, optional
        A reference field (for example the model) to draw dashed.

    Returns
    -------
    matplotlib.axes.Axes
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 4.5))
    z = fld["z"].values
    rows = np.unique(np.linspace(0, z.size - 1, min(n, z.size)).round().astype(int))
    y = fld["y"].values
    yy = np.linspace(y[0], y[-1], 400)
    colors = plt.cm.viridis(np.linspace(0, 0.9, rows.size))
    for c, i in zip(colors, rows):
        D = fld["D"].values[i]
        S = fld["D_sem"].values[i]
        ax.errorbar(y, D, yerr=S, fmt="o", ms=3, color=c, label=f"z = {z[i]:.1f} mm")
        fit = fit_erf(y, D, S)
        if fit.ok:
            ax.plot(yy, fit(yy), "-", color=c, lw=1)
        if truth is not None:
            ax.plot(truth["y"].values, truth["D"].interp(z=z[i]).values, "--", color=c, lw=0.8)
    from granmri.fields import VAR_LABELS

    ax.set_xlabel("y (mm)")
    ax.set_ylabel(VAR_LABELS["D"])
    ax.set_ylim(-0.1, 1.15)
    if y[-1] > y[0]:   # one column of cells: matplotlib's own margins
        ax.set_xlim(y[0], y[-1])
    ax.legend(fontsize=7, loc="best")
    ax.set_title("D(y) profiles, erf fits" + (" (dashed: model)" if truth is not None else ""))
    return ax
