"""Shear-zone profiles: erf fits of D along a line, zone centre and width.

A profile D(x) across a shear zone is fitted with

    D(x) = low + (high - low) * (1 + erf((x - center) / width)) / 2

where ``width`` (mm) is the erf width parameter (D goes from 8 % to 92 % of the step
between ``center - width`` and ``center + width``).  A falling profile has
``high < low``.

:func:`tracer_zone_table` fits the same profile to the tracers themselves (one point per
tracer and profile, at the tracer's own position, :func:`tracer_points`) instead of to cell
means: a step narrower than a cell moves a cell mean by where the cell's few tracers sit,
but not a fit at the tracers' positions.  :func:`add_tracer_zones` stores those fits and
points in a field (:data:`ZONE_VARS`, :data:`POINT_VARS`).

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

from granmri._robust import median_spread

__all__ = ["ErfFit", "erf_step", "fit_erf", "zone_table", "tracer_points", "tracer_zone_table", "paired_centre_error",
           "ZONE_VARS", "POINT_VARS", "FIT_VARS", "add_tracer_zones", "stored_points", "stored_zones",
           "stored_residuals", "plot_profiles"]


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


def _fill_sigma(sigma):
    """Errors of D as a fit weighs them: a missing or non-positive one is the median of the
    others (1 if none), and none is below 1e-3."""
    fin = np.isfinite(sigma) & (sigma > 0)
    return np.maximum(np.where(fin, sigma, np.median(sigma[fin]) if fin.any() else 1.0), 1e-3)


def fit_erf(x, D, sigma=None, *, fix_levels=False, min_width=1e-3, min_inside=None):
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
    min_inside : int, optional
        Scattered samples (tracers at their own positions): the width is resolved also
        where at least this many samples lie within one width of the centre, beside a gap
        wider than twice the width (the step is sampled inside it).  None: the gap rule alone
        (samples on a grid, cell values).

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
        sigma = _fill_sigma(sigma[order])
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
    if not resolved and min_inside is not None:
        resolved = bool(np.sum(np.abs(x - c) < w) >= min_inside)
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


#: Per-profile variables :func:`add_tracer_zones` writes (dim: the profiles' fixed
#: coordinate, ``z`` for D(y) profiles): the zone centre and width of the fit to the
#: tracers (mm), their standard errors (mm; :func:`tracer_zone_table`), the tracers in the
#: fit, the reduced chi^2 of the fit, whether the fit converged (``zone_ok``) and resolves
#: the width (``zone_resolved``).
ZONE_VARS = ("zone_centre", "zone_centre_err", "zone_width", "zone_width_err", "zone_n", "zone_chi2", "zone_ok",
             "zone_resolved")
#: Per-point variables :func:`add_tracer_zones` writes (dim ``point``, one per tracer and
#: profile, :func:`tracer_points`): the profile's index, the tracer's mean position (mm),
#: its mean D, the standard errors of that mean and of the position (mm), its links.
POINT_VARS = ("point_row", "point_y", "point_z", "point_D", "point_D_err", "point_y_err", "point_z_err", "point_links")
_POINT_COLS = ("row", "y", "z", "D", "D_err", "y_err", "z_err", "links")
#: What :func:`add_tracer_zones` also writes so that a comparison need not fit the tracers
#: again (:func:`stored_residuals`): per profile the centre's error of the fit alone
#: (``center_err_fit``, mm), per point :func:`tracer_zone_table`'s residuals (``r``,
#: ``influence`` in mm, ``leverage``); and the attribute ``zone_digest``.
FIT_VARS = ("zone_centre_err_fit", "point_r", "point_influence", "point_leverage")


def tracer_points(links, like, *, along="y", clip=3.0, min_spread=0.02, prior_dof=4.0, min_links=3):
    """One point per tracer and profile: where the tracer sits and the mean D of its links there.

    A tracer stays at its (y, z) while the slider moves (the shear is along x), so its links
    in one profile (one row of cells for ``along="y"``) are repeated measurements of D at one
    place.  Their mean is one sample of the profile at the tracer's own position, which a
    cell mean is not: at a step narrower than a cell, a cell mean depends on where in the
    cell its few tracers sit.

    Parameters
    ----------
    links : pandas.DataFrame
        One row per link (:func:`granmri.mri.link_displacements`): ``y``, ``z`` (mm, the
        link's midpoint), ``D``, ``particle`` (negative: unlinked, ignored) and, if there,
        ``frame`` (the first scan of the link: successive links are told apart by it).
    like : xarray.Dataset
        The field whose profiles the points belong to: a link is in the profile whose cell
        along the fixed coordinate (``z`` for ``along="y"``) holds its midpoint.
    along : {"y", "z"}
        Direction of the profiles.
    clip, min_spread : float
        A tracer's links farther than ``clip`` robust standard deviations (1.4826 MAD of its
        links, at least ``min_spread``, in units of D) from their median are dropped (a
        mislinked link), as in the field's cells.
    prior_dof : float
        A tracer's own variance estimates are mixed with the ones pooled over the profile's
        tracers (weights: its degrees of freedom and ``prior_dof``), so that a tracer of few
        links has errors too.
    min_links : int
        Tracers with fewer kept links in a profile give no point there: the clip cannot
        tell a mislinked link among one or two (on the Monte Carlo field's seed-11 series a
        single link of D 0.20 where the field has 0.63 moved the bottom row's centre by
        0.15 mm); their links still count in the pooled variances.

    Returns
    -------
    pandas.DataFrame
        One row per (profile, tracer): ``row`` (index of the profile in ``like``),
        ``particle``, ``y``, ``z`` (mean of the kept links' midpoints, mm), ``D`` (mean of
        the kept links), ``D_err``, ``y_err``, ``z_err`` (standard errors of the mean D,
        and of the mean position as the place where that D was sampled, mm), ``links``
        (kept), ``outliers`` (dropped).

    Notes
    -----
    Successive links of a tracer share a located position (D_k = (x_(k+1) - x_k) / step),
    so the location noise of x makes their D anticorrelated and telescopes in the mean.
    ``D_err`` is the variance of the mean of such a series, (g0 + 2 g1 (1 - 1/n)) / n, with
    the tracer's own variance g0 (mixed with the pooled one) and the lag-1
    autocorrelation g1 / g0 pooled over the profile's successive links (between -0.5 and
    0.5).  The mean position's error is from the successive links' midpoints: their
    difference has the variance (s^2 + j^2) / 2 for location noise s and a true motion
    j per step, so 2 mean(diff^2) / n bounds s^2 / n from above.
    """
    from granmri.fields import cell_edges

    if along not in ("y", "z"):
        raise ValueError(f"along must be 'y' or 'z', got {along!r}")
    other = "z" if along == "y" else "y"
    edges = cell_edges(like[other].values)
    cols = ["row", "particle", "y", "z", "D", "D_err", "y_err", "z_err", "links", "outliers"]
    t = links[(links["particle"].to_numpy() >= 0) & np.isfinite(links["D"].to_numpy())]
    row = np.searchsorted(edges, t[other].to_numpy(), side="right") - 1
    ok = (row >= 0) & (row < edges.size - 1)
    frame = t["frame"].to_numpy()[ok] if "frame" in t else np.arange(int(ok.sum()))
    df = pd.DataFrame({"row": row[ok], "particle": t["particle"].to_numpy()[ok], "frame": frame,
                       "y": t["y"].to_numpy(float)[ok], "z": t["z"].to_numpy(float)[ok],
                       "D": t["D"].to_numpy(float)[ok]})
    if df.empty:
        return pd.DataFrame({c: [] for c in cols})
    df = df.sort_values(["row", "particle", "frame"], kind="stable").reset_index(drop=True)
    tracer = df.groupby(["row", "particle"], sort=True).ngroup().to_numpy()
    dev, s = median_spread(df["D"].to_numpy(float), tracer, int(tracer.max()) + 1, min_spread)
    keep = dev <= clip * s[tracer]
    dropped = pd.Series(~keep).groupby([df["row"].to_numpy(), df["particle"].to_numpy()]).sum()
    k = df[keep].reset_index(drop=True)
    g = k.groupby(["row", "particle"], sort=True)
    out = g.agg(y=("y", "mean"), z=("z", "mean"), D=("D", "mean"), var=("D", "var"), links=("D", "size")).reset_index()
    out["outliers"] = dropped.reindex(pd.MultiIndex.from_frame(out[["row", "particle"]])).to_numpy().astype(int)
    # successive links of one tracer (consecutive frames, both kept)
    gid = g.ngroup().to_numpy()
    nxt = (gid[1:] == gid[:-1]) & (np.diff(k["frame"].to_numpy()) == 1)
    dD = k["D"].to_numpy() - out["D"].to_numpy()[gid]
    lag = np.zeros(len(out))
    np.add.at(lag, gid[:-1][nxt], dD[:-1][nxt] * dD[1:][nxt])
    npair = np.bincount(gid[:-1][nxt], minlength=len(out)).astype(float)
    sq = {c: np.bincount(gid[:-1][nxt], weights=np.diff(k[c].to_numpy())[nxt] ** 2, minlength=len(out))
          for c in ("y", "z")}
    n = out["links"].to_numpy(float)
    rows = out["row"].to_numpy()
    v = np.nan_to_num(out["var"].to_numpy(float))
    dof = np.maximum(n - 1, 0.0)

    def mixed(own_sum, own_dof, floor):
        """Own estimates (sum of squares over their degrees of freedom) mixed with the
        profile's pooled one (all profiles' where a profile has none)."""
        ps = pd.Series(own_sum).groupby(rows).transform("sum").to_numpy()
        pd_ = pd.Series(own_dof).groupby(rows).transform("sum").to_numpy()
        tot = float(np.sum(own_dof))
        allv = float(np.sum(own_sum) / tot) if tot > 0 else floor
        pooled = np.where(pd_ > 0, ps / np.where(pd_ > 0, pd_, 1.0), allv)
        return (own_sum + prior_dof * pooled) / (own_dof + prior_dof)

    g0 = mixed(dof * v, dof, min_spread ** 2)
    # lag-1 autocorrelation pooled per profile (location noise of x: about -1/2 .. 0)
    s_lag = pd.Series(lag).groupby(rows).transform("sum").to_numpy()
    s_var = pd.Series(dof * v).groupby(rows).transform("sum").to_numpy()
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.clip(np.where(s_var > 0, s_lag / s_var, 0.0), -0.5, 0.5)
    out["D_err"] = np.sqrt(np.maximum(g0 * (1 + 2 * rho * (1 - 1 / n)), 0.0) / n)
    for c in ("y", "z"):
        msd = mixed(sq[c], npair, 0.0)
        out[f"{c}_err"] = np.sqrt(2 * msd / n)
    return out.loc[out["links"] >= min_links, cols].reset_index(drop=True)


#: Tracers within one width of the centre that resolve a tracer fit's width beside a gap
#: wider than twice the width (:func:`fit_erf`'s ``min_inside``): two points inside the step
#: fix its centre and width where the plateaus fix its levels.
_MIN_INSIDE = 2


def _sandwich(fit, x, sg, r, fix_levels):
    """The centre's and width's influence functions and the points' leverages of an erf fit
    (weighted by 1 / ``sg``), and the points' squared normalised residuals ``r`` over 1 -
    leverage (HC2): sum(a^2 hc) is the sandwich variance of the centre, sum(a^2) the fit's
    own.  None where the fit's normal matrix is singular."""
    u = (x - fit.center) / fit.width
    g = _erf_slope(fit, x)   # -dD/dcenter; -dD/dwidth is g u
    cols = [-g, -g * u] + ([] if fix_levels else [1 - 0.5 * (1 + erf(u)), 0.5 * (1 + erf(u))])
    J = np.column_stack(cols) / sg[:, None]
    try:
        Minv = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return None
    B = J @ Minv
    lv = np.einsum("ij,ij->i", B, J)
    return B[:, 0], B[:, 1], lv, _hc2(r, lv)


def _hc2(r, leverage):
    """The HC2 squared residuals r^2 / (1 - leverage) (the leverage at most 0.95) of the
    sandwich variance sum(influence^2 hc)."""
    return r ** 2 / np.clip(1 - leverage, 0.05, 1)


def paired_centre_error(residuals, other_residuals, rows, n_rows):
    """The sandwich standard error (HC2) of the difference of two zone-centre fits made at
    the same points with the same weights, from their paired residuals.

    The points' difference (one fit's normalised residual minus the other's) is what the
    difference of the two centres responds to: a shape the two profiles share (erf or not)
    is in both fits and no error of the difference.

    Parameters
    ----------
    residuals, other_residuals : pandas.DataFrame
        :func:`tracer_zone_table`'s residuals of the two fits (aligned, one row per point):
        ``r`` of both, the first's ``influence`` (mm) and ``leverage``.  A point with a
        residual NaN in either does not count.
    rows : array_like of int
        The profile of each point (:func:`tracer_points`' ``row``).
    n_rows : int
        Number of profiles.

    Returns
    -------
    numpy.ndarray
        Per profile, mm (0 for a profile without points).
    """
    hc = _hc2(residuals["r"] - other_residuals["r"], residuals["leverage"])
    var = (residuals["influence"] ** 2 * hc).groupby(np.asarray(rows)).sum()
    out = np.zeros(n_rows)
    out[var.index.to_numpy(int)] = np.sqrt(np.nan_to_num(var.to_numpy(float)))
    return out


def _erf_slope(fit, x):
    """dD/dx of an :class:`ErfFit` at ``x`` (1/mm)."""
    return (fit.high - fit.low) / (fit.width * np.sqrt(np.pi)) * np.exp(-((x - fit.center) / fit.width) ** 2)


def _profile_slope(centre, ok, at):
    """d(centre)/d(fixed coordinate) of a zone's centre line at each profile (0 where fewer
    than two profiles converged; between converged neighbours only)."""
    good = np.asarray(ok, bool) & np.isfinite(centre)
    out = np.zeros(len(centre))
    if good.sum() < 2:
        return out
    g = np.gradient(np.asarray(centre, float)[good], np.asarray(at, float)[good])
    out[good] = g
    return out


def tracer_zone_table(points, like, *, along="y", fix_levels=False, slope=True, residuals=False):
    """Erf fits (:func:`fit_erf`) of each profile to its tracers at their own positions.

    Parameters
    ----------
    points : pandas.DataFrame
        :func:`tracer_points` (``row``, ``y``, ``z``, ``D``, ``D_err``).
    like : xarray.Dataset
        The field the points belong to: its profiles are measured at the centre of the part
        of each cell along the fixed coordinate that tracer centres reach
        (:func:`granmri.fields.cell_reach`; the cell centre away from the walls), the
        height the field's own values stand for.
    along : {"y", "z"}
        Direction of the profiles.
    fix_levels : bool
        Passed to :func:`fit_erf`.
    slope : bool
        A profile's tracers sit at different heights (along the fixed coordinate) inside
        its cells and the zone's centre line is tilted: each tracer's position along the
        profile is moved along the centre line's slope (from a first pass of these fits,
        between neighbouring profiles) to the profile's height before the fit.

    Notes
    -----
    Two passes: the first fits with the points' ``D_err``; the second moves the points
    along the centre line's slope and adds their position errors (``y_err``, ``z_err``
    where given, the one along the fixed coordinate times the slope) times the first
    pass's dD/dx to their D errors (the effective variance: where D is steep, a point
    placed 5 um off errs by 5 um times the gradient).
    residuals : bool
        Also return, per point (a DataFrame aligned with ``points``), the normalised residual
        ``r`` = (D - fit) / error (the effective error of the second pass, with the floors of
        :func:`fit_erf`), the centre's ``influence`` (d centre / d r, mm) and the ``leverage``.

    Returns
    -------
    pandas.DataFrame (and a DataFrame with ``residuals``)
        One row per profile of ``like``: the fixed coordinate (``z`` or ``y``, mm, the cell
        centre), ``at`` (the height the fit stands for, mm), ``center``, ``width``,
        ``center_err``, ``width_err`` (mm; the larger of the fit's own error, from the points'
        errors, and the sandwich error from its residuals (HC2): where the profile is not an
        erf, or the points' errors are too small, the misfit near the centre counts),
        ``center_err_fit`` (the fit's own), ``chi2`` (reduced chi^2), ``low``, ``high``,
        ``rms``, ``n`` (points), ``ok``, ``resolved`` (see :class:`ErfFit`), ``slope``
        (of the centre line used, mm/mm).
    """
    from granmri.fields import cell_reach

    if along not in ("y", "z"):
        raise ValueError(f"along must be 'y' or 'z', got {along!r}")
    other = "z" if along == "y" else "y"
    fixed = like[other].values
    at = cell_reach(like, other)[2]
    nrow = fixed.size
    rows_of = points["row"].to_numpy(int) if len(points) else np.zeros(0, int)
    idx = [np.nonzero(rows_of == i)[0] for i in range(nrow)]
    x0 = points[along].to_numpy(float) if len(points) else np.zeros(0)
    h = points[other].to_numpy(float) if len(points) else np.zeros(0)
    Dv = points["D"].to_numpy(float) if len(points) else np.zeros(0)
    Sv = points["D_err"].to_numpy(float) if len(points) else np.zeros(0)
    # the position errors along the profile and along the fixed coordinate (0 if not given)
    Ea = points[f"{along}_err"].to_numpy(float) if f"{along}_err" in points else np.zeros(len(points))
    Eo = points[f"{other}_err"].to_numpy(float) if f"{other}_err" in points else np.zeros(len(points))
    res = np.full(len(points), np.nan)
    infl = np.full(len(points), np.nan)
    lev = np.full(len(points), np.nan)
    sl = np.zeros(nrow)
    fits = [None] * nrow
    for npass in range(2):
        rows = []
        res[:], infl[:], lev[:] = np.nan, np.nan, np.nan   # a row whose last fit fails keeps none of the first's
        for i in range(nrow):
            j = idx[i]
            x = x0[j] - sl[i] * (h[j] - at[i])
            sig = Sv[j]
            prev = fits[i]
            if npass == 1 and prev is not None and prev.ok:
                # a position error moves the point along the profile's slope: the effective
                # variance of D there (the first pass's erf for the slope)
                ea2 = np.nan_to_num(Ea[j]) ** 2 + (sl[i] * np.nan_to_num(Eo[j])) ** 2
                sig = np.sqrt(sig ** 2 + _erf_slope(prev, x) ** 2 * ea2)
            fit = fit_erf(x, Dv[j], sig, fix_levels=fix_levels, min_inside=_MIN_INSIDE)
            chi2 = np.nan
            c_err, w_err = fit.center_err, fit.width_err
            if fit.ok and npass == 1:   # the first pass only gives the slope and the erf of the second
                sg = _fill_sigma(sig)
                r = (Dv[j] - fit(x)) / sg
                res[j] = r
                chi2 = float(np.sum(r ** 2) / max(1, j.size - (2 if fix_levels else 4)))
                sw = _sandwich(fit, x, sg, r, fix_levels)
                if sw is not None:
                    a, b, lv, hc = sw
                    infl[j], lev[j] = a, lv
                    c_err = float(np.fmax(c_err, np.sqrt(np.sum(a ** 2 * hc))))
                    w_err = float(np.fmax(w_err, np.sqrt(np.sum(b ** 2 * hc)))) if fit.resolved else np.nan
            fits[i] = fit
            rows.append({other: float(fixed[i]), "at": float(at[i]), "center": fit.center, "width": fit.width,
                         "center_err": c_err, "width_err": w_err, "center_err_fit": fit.center_err, "chi2": chi2,
                         "low": fit.low, "high": fit.high, "rms": fit.rms, "n": fit.n, "ok": fit.ok,
                         "resolved": fit.resolved, "slope": float(sl[i])})
        if npass == 0 and slope:
            sl = _profile_slope([f.center for f in fits], [f.ok for f in fits], at)
    table = pd.DataFrame(rows)
    if residuals:
        return table, pd.DataFrame({"r": res, "influence": infl, "leverage": lev}, index=points.index)
    return table


def add_tracer_zones(ds, links, *, along="y", **points_kw):
    """``ds`` with the zone fits to its tracers (:func:`tracer_zone_table`) and their points.

    Parameters
    ----------
    ds : xarray.Dataset
        A field binned from ``links`` (:func:`granmri.mri.analyze`).
    links : pandas.DataFrame
        Its links (:func:`granmri.mri.link_displacements`).
    along : {"y", "z"}
        Direction of the profiles (``"z"`` for a closed cell).
    **points_kw
        Passed to :func:`tracer_points`.

    Returns
    -------
    xarray.Dataset
        ``ds`` with :data:`ZONE_VARS` along the fixed coordinate, :data:`POINT_VARS`
        along ``point``, :data:`FIT_VARS` and the attributes ``zone_along`` and
        ``zone_digest`` (:func:`stored_residuals`); :func:`granmri.compare.compare_fields`
        compares these centres (and fits a reference at the same points) where present.
    """
    other = "z" if along == "y" else "y"
    pts = tracer_points(links, ds, along=along, **points_kw)
    for c in ("y", "z", "D", "D_err", "y_err", "z_err"):   # the fits of the points as stored
        pts[c] = pts[c].to_numpy(np.float32).astype(float)
    zt, res = tracer_zone_table(pts, ds, along=along, residuals=True)
    out = ds.copy()
    for var, col in zip(ZONE_VARS, ("center", "center_err", "width", "width_err", "n", "chi2", "ok", "resolved")):
        vals = zt[col].to_numpy()
        out[var] = ((other,), vals.astype(np.int64) if col in ("n", "ok", "resolved") else vals.astype(float))
    for var, col in zip(POINT_VARS, _POINT_COLS):
        vals = pts[col].to_numpy()
        # float32 (a few thousand points; 1e-7 relative is far below the location noise)
        out[var] = (("point",), vals.astype(np.int32) if col in ("row", "links") else vals.astype(np.float32))
    out[FIT_VARS[0]] = ((other,), zt["center_err_fit"].to_numpy(float))
    for var, col in zip(FIT_VARS[1:], _RESIDUAL_COLS):
        out[var] = (("point",), res[col].to_numpy(float))   # float64: a comparison reads the fit's own numbers
    for var, unit in (("zone_centre", "mm"), ("zone_centre_err", "mm"), ("zone_width", "mm"),
                      ("zone_width_err", "mm"), ("zone_centre_err_fit", "mm"), ("point_y", "mm"), ("point_z", "mm"),
                      ("point_D", "1"), ("point_influence", "mm")):
        out[var].attrs["units"] = unit
    out.attrs["zone_along"] = along
    out.attrs["zone_digest"] = _zone_digest(out, along)
    return out


_RESIDUAL_COLS = ("r", "influence", "leverage")


def _zone_digest(ds, along):
    """A digest of everything a field's stored tracer fits follow from and are: the
    points, the fits, their residuals, the profiles' coordinates and the part of their cells
    the tracers reach (:func:`granmri.fields.cell_reach`), and ``along``.  The values as
    float64 (a file's integers may come back narrower), NaN as a flag."""
    import hashlib

    from granmri.fields import cell_reach

    other = "z" if along == "y" else "y"
    h = hashlib.sha256(along.encode())
    for a in [ds[v].values for v in ZONE_VARS + POINT_VARS + FIT_VARS] + [ds[other].values,
                                                                         *cell_reach(ds, other)[:2]]:
        a = np.asarray(a, dtype=np.float64).ravel()
        h.update(str(a.size).encode())
        h.update(np.isnan(a).tobytes())
        h.update(np.nan_to_num(a, nan=0.0).tobytes())
    return h.hexdigest()


def stored_points(ds):
    """The tracer points :func:`add_tracer_zones` stored in a field (a :func:`tracer_points`
    table), or None (none stored, or points of rows or of a span along the profile that the
    field no longer has: a field cut after analyze)."""
    if not all(v in ds for v in POINT_VARS):
        return None
    t = pd.DataFrame({c: ds[v].values.astype(int if c in ("row", "links") else float)
                      for c, v in zip(_POINT_COLS, POINT_VARS)})
    along = ds.attrs.get("zone_along", "y")
    other = "z" if along == "y" else "y"
    if len(t) and (t["row"].min() < 0 or t["row"].max() >= ds.sizes.get(other, 0)):
        return None   # rows of another grid (a field cut after analyze): no points of this one
    if len(t) and ds.sizes.get(along, 0) > 1:
        from granmri.fields import cell_edges

        e = cell_edges(ds[along].values.astype(float))
        if t[along].min() < e[0] - 1e-6 or t[along].max() > e[-1] + 1e-6:
            return None   # points beyond the field's cells along the profile: a field cut after analyze
    return t


def stored_residuals(ds):
    """What :func:`add_tracer_zones` stored beside a field's tracer fits (:data:`FIT_VARS`):
    the fits' own centre errors (per profile, mm) and the points' residuals (a
    :func:`tracer_zone_table` residuals table, aligned with :func:`stored_points`); or None
    without them, or where the field's fits, points, residuals or profiles are not those
    it was written with (its ``zone_digest`` attribute does not match: a field edited or cut
    after :func:`granmri.mri.analyze`; fit the stored points again to know).

    Returns
    -------
    (numpy.ndarray, pandas.DataFrame) or None
    """
    along = ds.attrs.get("zone_along")
    if (along not in ("y", "z") or not all(v in ds for v in ZONE_VARS + POINT_VARS + FIT_VARS)
            or ds.attrs.get("zone_digest") != _zone_digest(ds, along)):
        return None
    res = pd.DataFrame({c: ds[v].values.astype(float) for c, v in zip(_RESIDUAL_COLS, FIT_VARS[1:])})
    return ds[FIT_VARS[0]].values.astype(float), res


def stored_zones(ds, along="y"):
    """The zone fits :func:`add_tracer_zones` stored in a field along ``along`` (a
    :func:`tracer_zone_table` of the columns ``center``, ``center_err``, ``width``,
    ``width_err``, ``n``, ``chi2``, ``ok``, ``resolved`` and the fixed coordinate), or None."""
    other = "z" if along == "y" else "y"
    if ds.attrs.get("zone_along") != along or not all(v in ds for v in ZONE_VARS):
        return None
    t = pd.DataFrame({c: ds[v].values for c, v in zip(("center", "center_err", "width", "width_err", "n", "chi2",
                                                       "ok", "resolved"), ZONE_VARS)})
    t.insert(0, other, ds[other].values.astype(float))
    t["ok"] = t["ok"].astype(bool)
    t["resolved"] = t["resolved"].astype(bool)
    return t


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
