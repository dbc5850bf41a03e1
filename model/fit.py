"""Fits of measured fields: the zone of one experiment measured with errors, set beside
its model, and the friction ratio mu_h / mu_l estimated from it.

Per experiment (a measured field of a shipped two-material cell and its scene,
:func:`measure_experiment`): the D = 1/2 centre line with errors propagated from D_sem
(:func:`model.measure.centre_points`); both branches of a zone that splits and the
branch fraction (a two-step erf fit of every profile, :func:`split_profile`); the
angles from the interface normal (:func:`model.measure.incidence_angles` for a closed
cell, :func:`model.measure.exit_angle` for an open one); the erf zone width of every
profile.  :func:`compare_experiment` sets it beside the same measurement of a model
field (read at the measured cells: :func:`at_measured_cells`), each difference divided by
sqrt(err_measured^2 + err_model^2), so the model's own Monte Carlo noise counts, with a
verdict.

The friction ratio r = mu_h / mu_l (mu_l kept at the scene's value):

- :func:`ratio_from_angle`: the closed form of total reflection, r = 1 / sin(beta) with
  beta the closed cell's angle of incidence below the interface (both sides, weighted);
- :func:`fit_ratio_narrow_band`: the narrow band's path (:func:`model.narrow_band.narrow_band`)
  fitted to the measured centre line by varying r; the error from the curvature of
  chi^2 (profile likelihood, Delta chi^2 = 1, scaled by the reduced chi^2 where it
  exceeds 1);
- the Monte Carlo surrogate of :mod:`model.surrogate` (called by the series fit).

:func:`combine` forms the weighted mean of per-experiment estimates and
:func:`switch_position` the interface position where a series switches branch.

Lengths in mm, angles in radians, D dimensionless.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.optimize import curve_fit

from granmri.compare import check_field_scene
from granmri.profiles import erf_step, fit_erf
from model.measure import MeasuredAngle, centre_points, exit_angle, incidence_angles
from model.surrogate import with_ratio  # the one scene-at-a-ratio (re-exported here)

__all__ = ["Estimate", "ProfileSplit", "split_profile", "BranchLines", "ExperimentMeasurement",
           "measure_experiment", "at_measured_cells", "interface_position", "Difference", "ModelComparison", "compare_experiment",
           "RatioFit", "ratio_from_angle", "fit_ratio_narrow_band", "with_ratio", "combine", "switch_position",
           "Z_BAR", "MIN_FRACTION", "WIDE_WINDOW"]

#: The window (fractions of h) of the angles of incidence where the default 0.3-0.9 h
#: holds fewer than 3 columns of the centre line (a thin layer on a 1 mm grid).
WIDE_WINDOW = (0.1, 0.95)

#: A model-measurement difference is "consistent" when |difference| / combined error is
#: at most this (4 sigma: no false alarm over the ~100 profiles of a field).
Z_BAR = 4.0

#: The ratio estimators use an experiment only where at least this fraction of the zone
#: takes the branch the estimator reads (escaped for a closed cell, bent for an open one).
MIN_FRACTION = 0.9


@dataclass(frozen=True)
class Estimate:
    """A number with its standard error and how it was obtained.

    Attributes
    ----------
    value, error : float
        The value and its standard error (NaN when not measured; ``note`` says why).
    method : str
    note : str
    n : int
        Measurements behind it (points, experiments).
    """

    value: float
    error: float
    method: str = ""
    note: str = ""
    n: int = 0

    @property
    def ok(self) -> bool:
        """Whether there is a value."""
        return bool(np.isfinite(self.value))

    @classmethod
    def missing(cls, method, note):
        """No value: ``note`` says why."""
        return cls(float("nan"), float("nan"), method, note, 0)

    def to_dict(self) -> dict:
        """``value``, ``error``, ``method``, ``note``, ``n`` (NaN stays NaN; JSON writers make it null)."""
        return {"value": self.value, "error": self.error, "method": self.method, "note": self.note, "n": self.n}


# ------------------------------------------------------------------ profiles with two steps
@dataclass(frozen=True)
class ProfileSplit:
    """One profile D(x) read as one or two erf steps (:func:`split_profile`).

    Attributes
    ----------
    split : bool
        Whether two separate steps fit (both branches present).
    fraction, fraction_err : float
        Height of the first step (along x) as a fraction of the whole step, with its
        error; 1 for a single step.
    centres, centre_errs, widths, width_errs : tuple of float
        Centre (mm) of each step along x with its error, and its erf width (mm) with
        its error; one entry without a split, two with (ascending x).
    plateau_sem : float
        The median D_sem of the cells between the two steps (0 without a split): the
        fraction's error where neighbouring cells are not independent (the cells of a
        Monte Carlo field share its bands).
    """

    split: bool
    fraction: float
    fraction_err: float
    centres: tuple
    centre_errs: tuple
    widths: tuple
    width_errs: tuple
    plateau_sem: float = 0.0


def _two_erf(x, q, c1, w1, dc, w2):
    return q * erf_step(x, c1, w1) + (1.0 - q) * erf_step(x, c1 + dc, w2)


def _crossing(x, u, level):
    above = u >= level
    if above.all() or not above.any():
        return float("nan")
    k = int(np.argmax(above))
    if k == 0:
        return float(x[0])
    return float(x[k - 1] + (level - u[k - 1]) / (u[k] - u[k - 1]) * (x[k] - x[k - 1]))


def _crossing_in(x, u, level):
    """:func:`_crossing`, but the window's first point where every point is at or above
    ``level`` (the crossing lies before the window) and its last where every point is
    below it (after the window)."""
    above = u >= level
    if above.all():
        return float(x[0])
    if not above.any():
        return float(x[-1])
    return _crossing(x, u, level)


def _probit_step(x, u, s):
    """A rising erf step with levels 0 and 1 fitted as a straight line in probit space,
    erfinv(2 u - 1) = (x - c) / w, weighted, over the points with 0.03 < u < 0.97 (the
    same model as :func:`granmri.profiles.fit_erf` with ``fix_levels``, without its
    iterations: a field has a hundred profiles); None where fewer than 3 points lie in
    the step or the line does not rise."""
    from scipy.special import erfinv

    from granmri.profiles import ErfFit

    k = (u > 0.03) & (u < 0.97)
    if k.sum() < 3:
        return None
    t = erfinv(2 * u[k] - 1)
    su = s[k] if s is not None else np.full(k.sum(), 0.01)
    st = np.sqrt(np.pi) * np.exp(t * t) * su          # d erfinv(2u - 1) / du = sqrt(pi) exp(t^2)
    w = 1 / st ** 2
    A = np.column_stack([np.ones(k.sum()), x[k]])
    cov = np.linalg.inv(A.T @ (A * w[:, None]))
    a, b = cov @ (A.T @ (w * t))
    if not b > 0:
        return None
    chi2 = float(np.sum(w * (t - a - b * x[k]) ** 2)) / max(1, k.sum() - 2)
    cov = cov * max(1.0, chi2)
    c, width = -a / b, 1 / b
    g_c = np.array([-1 / b, a / b ** 2])
    g_w = np.array([0.0, -1 / b ** 2])
    resid = u - erf_step(x, c, width)
    return ErfFit(center=float(c), width=float(width), low=0.0, high=1.0, center_err=float(np.sqrt(g_c @ cov @ g_c)),
                  width_err=float(np.sqrt(g_w @ cov @ g_w)), rms=float(np.sqrt(np.mean(resid ** 2))), n=int(x.size),
                  ok=bool(x[0] <= c <= x[-1]))


def split_profile(x, d, sem=None, *, rising=True, min_fraction=0.05, separation=1.5):
    """One profile across a zone as one erf step or two (a zone whose bands take two
    branches: D steps up by the fraction q of the bands at the first branch and by
    1 - q at the second).

    The profile (made rising: ``rising=False`` reads 1 - D) is fitted by
    q erf_step(x, c1, w1) + (1 - q) erf_step(x, c2, w2) with c2 > c1; the two steps are
    accepted when q lies in (``min_fraction``, 1 - ``min_fraction``), the steps are more
    than ``separation`` (w1 + w2) apart and the two-step fit lowers the RMS residual of
    the one-step fit (:func:`granmri.profiles.fit_erf`, levels fixed) by 30 %.

    Parameters
    ----------
    x : array_like
        Positions, mm, ascending.
    d : array_like
        D (NaN ignored).
    sem : array_like, optional
        Standard errors of D (weights; a floor of 0.005).
    rising : bool
        Whether D rises along x.

    Returns
    -------
    ProfileSplit or None
        None where the profile has no step (fewer than 4 points or no rise through 1/2).
    """
    x = np.asarray(x, float)
    u = np.asarray(d, float) if rising else 1.0 - np.asarray(d, float)
    s = None if sem is None else np.asarray(sem, float)
    ok = np.isfinite(x) & np.isfinite(u)
    x, u = x[ok], u[ok]
    if s is not None:
        s = s[ok]
        s = np.where(np.isfinite(s), s, np.nan)
        fill = np.nanmedian(s) if np.isfinite(s).any() else 0.02
        s = np.maximum(np.where(np.isfinite(s), s, fill), 0.005)
    if x.size < 4 or not (np.nanmin(u) < 0.5 < np.nanmax(u)):
        return None
    one = _probit_step(x, u, s)
    if one is None:
        one = fit_erf(x, u, s, fix_levels=True)
        if not one.ok:
            return None
    single = ProfileSplit(False, 1.0, 0.0, (one.center,), (one.center_err,), (one.width,), (one.width_err,))
    noise = float(np.median(s)) if s is not None else 0.01
    if one.rms < max(0.02, 2 * noise):
        return single            # one clean step: no room for a plateau
    # a profile may start (end) inside its first (last) step: the window of an excavation
    # begins above the bottom, where a staying branch's step lies.  Its crossings are then
    # at the window's end (_crossing_in), and the first step's centre may lie below it.
    x10, x90 = _crossing_in(x, u, 0.1), _crossing_in(x, u, 0.9)
    if x90 - x10 < 2 * separation * 0.2:
        return single
    mid = (x >= x10) & (x <= x90)
    q0 = float(np.clip(np.median(u[mid]), 0.15, 0.85)) if mid.any() else 0.5
    c1 = _crossing_in(x, u, 0.5 * q0)
    c2 = _crossing_in(x, u, 0.5 * (1 + q0))
    if c2 <= c1:
        return single
    span = float(np.ptp(x))
    try:
        p, cov = curve_fit(_two_erf, x, u, p0=[q0, c1, 0.5, c2 - c1, 0.5], sigma=s,
                           absolute_sigma=s is not None,
                           bounds=([0.0, x[0] - span, 1e-3, 1e-3, 1e-3], [1.0, x[-1], span, 2 * span, span]),
                           maxfev=4000)
    except (RuntimeError, ValueError):
        return single
    q, c1, w1, dc, w2 = p
    rms2 = float(np.sqrt(np.mean((u - _two_erf(x, *p)) ** 2)))
    err = np.sqrt(np.clip(np.diag(cov), 0, np.inf)) if np.all(np.isfinite(cov)) else np.full(5, np.nan)
    if not (min_fraction < q < 1 - min_fraction and dc > separation * (w1 + w2) and rms2 < 0.7 * one.rms
            and np.isfinite(err[0]) and err[0] < 0.2):
        return single
    # the error of the second centre: c2 = c1 + dc
    e2 = float(math.sqrt(max(0.0, cov[1, 1] + cov[3, 3] + 2 * cov[1, 3])))
    plat = (x > c1 + w1) & (x < c1 + dc - w2)
    psem = float(np.median(s[plat])) if (s is not None and plat.any()) else float(err[0])
    return ProfileSplit(True, float(q), float(err[0]), (float(c1), float(c1 + dc)), (float(err[1]), e2),
                        (float(w1), float(w2)), (float(err[2]), float(err[4])), psem)


# ------------------------------------------------------------------ one experiment
def interface_position(scene) -> float:
    """The interface of a two-material paper cell: the closed cell's layer top h
    (``layers[0].below``) or the open cell's interface y (``layers[0].left_of``), mm.

    Raises
    ------
    ValueError
        The scene's first layer has no such condition.
    """
    layers = scene.to_dict()["layers"]
    key = "below" if scene.cell == "closed" else "left_of"
    if not layers or key not in layers[0]:
        raise ValueError(f"scene {scene.name!r}: a {scene.cell} cell's first layer needs {key!r} (one "
                         f"{'horizontal' if key == 'below' else 'vertical'} interface) to be fitted")
    return float(layers[0][key])


@dataclass(frozen=True, eq=False)
class BranchLines:
    """The centre lines of a zone's branches (:func:`measure_experiment`).

    Attributes
    ----------
    table : pandas.DataFrame
        One row per profile with a step: the fixed coordinate ``other`` (mm), ``split``,
        ``fraction`` and ``fraction_err`` (of the first branch along the profile),
        ``plateau_sem`` (see :class:`ProfileSplit`),
        ``centre_1``, ``centre_1_err``, ``centre_2``, ``centre_2_err`` (mm; the second
        NaN without a split), ``width_1``, ``width_2`` (mm).
    """

    table: pd.DataFrame


@dataclass(frozen=True, eq=False)
class ExperimentMeasurement:
    """What :func:`measure_experiment` read off one field.

    Attributes
    ----------
    name, method : str
        The experiment's name and how it was measured (``"mri"``, ``"excavation"``,
        ``"model"``).
    scene : model.Scene
    interface : float
        Layer top h (closed) or interface y (open), mm.
    along : {"z", "y"}
        Direction of the profiles (closed: D(z) in each column y; open: D(y) at each z).
    centre : pandas.DataFrame
        The D = 1/2 line: ``other`` (the fixed coordinate, mm), ``centre``, ``error`` (mm).
    branches : BranchLines
    fraction : Estimate
        The fraction of the zone in the branch the series switches from: the closed
        cell's escaped branch (across the layer top, the upper step of D(z)) or the open
        cell's bent branch (into the interface, the far step of D(y)); over the middle
        third of the columns (closed) or the rows above half the height (open).
    angles : dict of str to MeasuredAngle
        Closed: ``incidence_left``, ``incidence_right``; open: ``exit``.  A missing angle
        is named in ``notes``.
    widths : pandas.DataFrame
        ``other``, ``width``, ``width_err``: the erf width (levels 0 and 1) of the zone
        of each profile with one step, mm (closed: against y; open: against height z).
    notes : tuple of str
    """

    name: str
    method: str
    scene: object = field(repr=False)
    interface: float
    along: str
    centre: pd.DataFrame
    branches: BranchLines
    fraction: Estimate
    angles: dict
    widths: pd.DataFrame
    notes: tuple = ()

    @property
    def mean_width(self) -> Estimate:
        """The mean erf zone width over the profiles with one step (mm), its error from
        their scatter (neighbouring profiles are correlated)."""
        w = self.widths
        if len(w) < 2:
            return Estimate.missing("mean erf width", "fewer than 2 profiles with one step")
        return Estimate(float(w["width"].mean()), _scatter_error(w["width"], w["width_err"]), "mean erf width",
                        "", int(len(w)))

    @property
    def branch_name(self) -> str:
        """The branch ``fraction`` counts: ``"escaped"`` (closed) or ``"bent"`` (open)."""
        return "escaped" if self.scene.cell == "closed" else "bent"


def _scatter_error(v, e):
    """The error of the mean of correlated neighbouring profiles: the larger of the
    propagated error and the scatter over sqrt(N / 4) (rows about 4 apart independent)."""
    v, e = np.asarray(v, float), np.asarray(e, float)
    if v.size == 0:
        return float("nan")
    prop = float(np.sqrt(np.nanmean(e ** 2) / v.size)) if np.isfinite(e).any() else 0.0
    scat = float(np.std(v, ddof=1) / math.sqrt(max(1.0, v.size / 4))) if v.size > 1 else 0.0
    return max(prop, scat)


def measure_experiment(ds, scene, *, name="field", method="") -> ExperimentMeasurement:
    """Measure the zone of one field of a two-material paper cell, with errors.

    Parameters
    ----------
    ds : xarray.Dataset
        A field (``D``, ``D_sem``); errors come from ``D_sem`` (a floor of 0.005 where
        it is missing or zero).  Rows and columns without any data are left out (a
        measured field spans the cell with empty rows); a profile with an empty cell
        inside gives no centre point (:func:`model.measure.centre_points`).
    scene : model.Scene
        Its scene: a closed cell with one horizontal interface (``closed_h*``) or an
        open cell with one vertical interface (``open_y*``).
    name, method : str
        Names for messages and reports.

    Raises
    ------
    ValueError
        The field is of another cell than the scene (type, width, height; naming both,
        :func:`granmri.compare.check_field_scene`), or the scene has no single interface.

    Returns
    -------
    ExperimentMeasurement
    """
    check_field_scene(ds, scene, name=name)
    ds = _with_data(ds)
    h = interface_position(scene)
    closed = scene.cell == "closed"
    along = "z" if closed else "y"
    other = "y" if closed else "z"
    filled = _gaps_filled(ds, along)
    o, c, e = centre_points(filled, along=along)
    centre = pd.DataFrame({"other": o, "centre": c, "error": e})
    D = ds["D"].transpose(other, along).values
    S = ds["D_sem"].transpose(other, along).values if "D_sem" in ds else np.full(D.shape, np.nan)
    x = ds[along].values
    rows = []
    for j, ov in enumerate(ds[other].values):
        sp = split_profile(x, D[j], S[j], rising=not closed)
        if sp is None:
            continue
        rows.append({"other": float(ov), "split": sp.split, "fraction": sp.fraction,
                     "fraction_err": sp.fraction_err, "plateau_sem": sp.plateau_sem, "centre_1": sp.centres[0], "centre_1_err": sp.centre_errs[0],
                     "centre_2": sp.centres[1] if sp.split else np.nan,
                     "centre_2_err": sp.centre_errs[1] if sp.split else np.nan,
                     "width_1": sp.widths[0], "width_1_err": sp.width_errs[0],
                     "width_2": sp.widths[1] if sp.split else np.nan})
    cols = ["other", "split", "fraction", "fraction_err", "plateau_sem", "centre_1", "centre_1_err", "centre_2", "centre_2_err",
            "width_1", "width_1_err", "width_2"]
    tab = pd.DataFrame(rows, columns=cols)
    fraction = _branch_fraction(tab, scene, h)
    notes = []
    angles = {}
    try:
        if closed:
            try:
                left, right = incidence_angles(scene, filled, h)
            except ValueError:
                # a thin layer on a coarse grid: the window 0.3-0.9 h holds too few columns
                left, right = incidence_angles(scene, filled, h, window=WIDE_WINDOW)
                notes.append(f"angles of incidence over {WIDE_WINDOW[0]:g}-{WIDE_WINDOW[1]:g} h (too few "
                             "columns in 0.3-0.9 h)")
            angles = {"incidence_left": left, "incidence_right": right}
        else:
            angles = {"exit": exit_angle(scene, filled, h)}
    except ValueError as exc:
        notes.append(f"angles not measured: {exc}")
    one = tab[~tab["split"].astype(bool)]
    widths = pd.DataFrame({"other": one["other"].to_numpy(float), "width": one["width_1"].to_numpy(float),
                           "width_err": one["width_1_err"].to_numpy(float)})
    return ExperimentMeasurement(name=str(name), method=str(method), scene=scene, interface=h, along=along,
                                 centre=centre, branches=BranchLines(tab), fraction=fraction, angles=angles,
                                 widths=widths, notes=tuple(notes))


def at_measured_cells(model, measured):
    """A model field as the measured field sees it: averaged over each measured cell
    and kept only at the measured cells with data (NaN where the measurement has none;
    :func:`granmri.fields.measured_cell_means`, the one implementation), so that
    :func:`measure_experiment` reads both with the same cells: a measured cell holds the
    mean of the samples spread over it, and at a zone narrower than a cell (the MRI's
    0.8 mm slices, 1 mm columns) the model's values at its own finer nodes are not what
    the cell measures; the D = 1/2 crossings, erf widths and angles of the two then
    differ by the binning alone.

    Parameters
    ----------
    model : xarray.Dataset
        The model field (``D``, ``D_sem``; a Monte Carlo field on its own grid).
    measured : xarray.Dataset
        The measured field (``D``): its (y, z) cells and which of them hold data.

    Returns
    -------
    xarray.Dataset
        ``D`` and ``D_sem`` on the measured grid, the model's attributes (its scene).
        ``D_sem`` is the cell mean of the model's D_sem, not divided by the nodes a cell
        averages: the nodes of an ensemble share its bands, so their mean is known no
        better than one of them.
    """
    from granmri.fields import measured_cell_means

    return measured_cell_means(model[[v for v in ("D", "D_sem") if v in model]], measured)


def _with_data(ds):
    """``ds`` without its rows and columns that hold no data at all (a measured field is
    extended with empty rows to span the cell; :func:`model.measure.centre_points` leaves
    out every profile with an empty cell)."""
    D = ds["D"].transpose("z", "y").values
    fin = np.isfinite(D)
    zk, yk = fin.any(axis=1), fin.any(axis=0)
    if zk.all() and yk.all():
        return ds
    return ds.isel(z=np.nonzero(zk)[0], y=np.nonzero(yk)[0])


def _gaps_filled(ds, along, max_gap=3):
    """``ds`` with the empty cells of each profile (along ``along``) of at most ``max_gap``
    cells filled by linear interpolation between their neighbours, D_sem the larger
    neighbour's times 1.5 (an MRI cell without a tracer inside the field), and the empty
    cells at a profile's ends with the nearest value where that is saturated (within 0.1
    of 0 or 1); :func:`model.measure.centre_points` would leave out the whole profile.
    Longer gaps stay empty."""
    other = "z" if along == "y" else "y"
    D = ds["D"].transpose(other, along).values.copy()
    S = ds["D_sem"].transpose(other, along).values.copy()
    bad = ~np.isfinite(D)
    if not bad.any():
        return ds
    idx = np.arange(D.shape[1])
    for j in np.nonzero(bad.any(axis=1))[0]:
        ok = ~bad[j]
        if ok.sum() < 2:
            continue
        k = np.nonzero(bad[j])[0]
        first, last = idx[ok][0], idx[ok][-1]
        for end, sel in ((first, k < first), (last, k > last)):
            if min(abs(D[j, end]), abs(1 - D[j, end])) < 0.1:
                D[j, k[sel]] = D[j, end]
                S[j, k[sel]] = 1.5 * S[j, end] if np.isfinite(S[j, end]) else np.nan
        k = k[(k > first) & (k < last)]
        for i in k:
            lo, hi = idx[ok][idx[ok] < i][-1], idx[ok][idx[ok] > i][0]
            if hi - lo - 1 > max_gap:
                continue
            t = (i - lo) / (hi - lo)
            D[j, i] = (1 - t) * D[j, lo] + t * D[j, hi]
            S[j, i] = 1.5 * np.nanmax([S[j, lo], S[j, hi]])
    out = ds.copy()
    out["D"] = ((other, along), D)
    out["D_sem"] = ((other, along), S)
    return out.transpose(*ds["D"].dims)


def _branch_fraction(tab, scene, h) -> Estimate:
    """The fraction of the escaped (closed) or bent (open) branch over the profiles of
    the window where the branches are apart."""
    closed = scene.cell == "closed"
    if closed:
        win = (tab["other"] >= scene.width / 3) & (tab["other"] <= 2 * scene.width / 3)
        where = f"columns y {scene.width / 3:.1f}-{2 * scene.width / 3:.1f} mm"
    else:
        win = (tab["other"] >= 0.5 * scene.height) & (tab["other"] <= 0.95 * scene.height)
        where = f"rows z {0.5 * scene.height:.1f}-{0.95 * scene.height:.1f} mm"
    t = tab[win]
    if t.empty:
        return Estimate.missing("two-step erf fits", f"no profile with a step in the {where}")
    f, e = [], []
    for r in t.itertuples():
        if r.split:
            # closed: D(z) read as 1 - D rising; the first step (lower z) is the staying
            # branch, its fraction q; the escaped fraction is 1 - q.  Open: D(y) rising;
            # the first step (small y) is the vertical branch; the bent fraction is 1 - q.
            f.append(1.0 - r.fraction)
            e.append(r.fraction_err)
        else:
            c = r.centre_1
            if closed:
                f.append(1.0 if c > 0.5 * h else 0.0)
            else:
                split = scene.split
                f.append(1.0 if c > split + 0.5 * (h - split) else 0.0)
            e.append(0.0)
    v = float(np.mean(f))
    # the mean of correlated profiles, but never below a plateau cell's own error (the
    # cells of a Monte Carlo field share its bands: averaging them does not help)
    psem = t.loc[t["split"].astype(bool), "plateau_sem"]
    err = max(_scatter_error(f, e), float(np.median(psem)) if len(psem) else 0.0)
    nsplit = int(t["split"].sum())
    return Estimate(v, max(err, 0.005), "two-step erf fits",
                    f"{nsplit} of {len(t)} profiles of the {where} split in two", len(t))



# ------------------------------------------------------------------ beside the model
@dataclass(frozen=True)
class Difference:
    """A measured quantity beside the model's: difference, combined error
    sqrt(err_measured^2 + err_model^2), z = difference / combined error and a verdict
    (``consistent`` when |z| <= :data:`Z_BAR`)."""

    quantity: str
    measured: float
    measured_err: float
    model: float
    model_err: float

    @property
    def difference(self) -> float:
        return float(self.measured - self.model)

    @property
    def error(self) -> float:
        return float(math.hypot(self.measured_err, self.model_err))

    @property
    def z(self) -> float:
        return float(self.difference / self.error) if self.error > 0 else float("nan")

    @property
    def verdict(self) -> str:
        if not np.isfinite(self.z):
            return "not measured"
        return "consistent" if abs(self.z) <= Z_BAR else "differs"

    def to_dict(self) -> dict:
        """The numbers, ``value`` / ``error`` being the difference and its combined error."""
        return {"quantity": self.quantity, "measured": self.measured, "measured_err": self.measured_err,
                "model": self.model, "model_err": self.model_err, "difference": self.difference,
                "value": self.difference, "error": self.error, "z": self.z, "verdict": self.verdict}


@dataclass(frozen=True, eq=False)
class ModelComparison:
    """A measurement beside the same measurement of the model (:func:`compare_experiment`).

    Attributes
    ----------
    centre : pandas.DataFrame
        Per profile: ``other``, ``measured``, ``measured_err`` (with the field's own
        Monte Carlo noise, ``own_noise`` of :func:`compare_experiment`), ``model``,
        ``model_err``, ``difference``, ``error`` (combined), ``z`` (mm, mm, -).
    centre_summary : dict
        ``n``, ``own_noise``, ``rms_difference`` (mm), ``chi2_per_point``, ``max_abs_z``, ``verdict``
        (``consistent`` when the largest |z| <= :data:`Z_BAR`).
    quantities : tuple of Difference
        Angles (sin), branch fraction, mean zone width.
    """

    centre: pd.DataFrame
    centre_summary: dict
    quantities: tuple


def compare_experiment(meas: ExperimentMeasurement, model: ExperimentMeasurement, *,
                       own_noise=0.0) -> ModelComparison:
    """Every measured quantity of ``meas`` beside ``model`` (the same measurement of a
    model field), each difference with the error of both (the model's Monte Carlo noise
    from its D_sem counts).

    Parameters
    ----------
    meas, model : ExperimentMeasurement
    own_noise : float
        The variance of the measured field's own Monte Carlo noise as a multiple of the
        model's (dimensionless, >= 0).  A synthetic field rendered from a truth of n_t
        realizations carries that finite ensemble's own offsets, which its measurement
        error cannot see: made as the model's n_m realizations are (same mesh scale and
        policy), their variance is n_m / n_t times the model's
        (:func:`model.series_fit.truth_realizations`).  It is added to each measured
        error (``measured_err``).  0 (default): a measured field, its error is all it has.
    """
    own_noise = float(own_noise)
    if not (np.isfinite(own_noise) and own_noise >= 0):
        raise ValueError(f"compare_experiment: own_noise must be a finite number >= 0, got {own_noise!r}")
    k = math.sqrt(own_noise)
    m, r = meas.centre, model.centre.sort_values("other")
    ro, rc, re = r["other"].to_numpy(), r["centre"].to_numpy(), r["error"].to_numpy()
    inside = (m["other"] >= ro.min()) & (m["other"] <= ro.max()) if ro.size else np.zeros(len(m), bool)
    mm = m[inside]
    mc = np.interp(mm["other"], ro, rc) if ro.size else np.array([])
    me = np.interp(mm["other"], ro, re) if ro.size else np.array([])
    # a model centre interpolated across a gap of more than 2 profiles is not compared
    if ro.size > 1:
        step = float(np.median(np.diff(ro)))
        gap = np.array([np.min(np.abs(ro - v)) for v in mm["other"]]) > 2 * step
        mc = np.where(gap, np.nan, mc)
    diff = mm["centre"].to_numpy() - mc
    m_err = np.hypot(mm["error"].to_numpy(), k * me)
    err = np.hypot(m_err, me)
    tab = pd.DataFrame({"other": mm["other"].to_numpy(), "measured": mm["centre"].to_numpy(),
                        "measured_err": m_err, "model": mc, "model_err": me,
                        "difference": diff, "error": err, "z": diff / err}).dropna()
    if len(tab):
        zmax = float(np.max(np.abs(tab["z"])))
        summ = {"n": int(len(tab)), "own_noise": own_noise,
                "rms_difference": float(np.sqrt(np.mean(tab["difference"] ** 2))),
                "chi2_per_point": float(np.mean(tab["z"] ** 2)), "max_abs_z": zmax,
                "verdict": "consistent" if zmax <= Z_BAR else "differs"}
    else:
        summ = {"n": 0, "own_noise": own_noise, "rms_difference": float("nan"), "chi2_per_point": float("nan"),
                "max_abs_z": float("nan"), "verdict": "not measured"}
    q = []
    for key, a in meas.angles.items():
        b = model.angles.get(key)
        if b is not None:
            q.append(Difference(f"sin({key})", a.sine, math.hypot(a.sine_err, k * b.sine_err), b.sine, b.sine_err))
    q.append(Difference(f"{meas.branch_name} fraction", meas.fraction.value,
                        math.hypot(meas.fraction.error, k * model.fraction.error),
                        model.fraction.value, model.fraction.error))
    wm, wr = meas.mean_width, model.mean_width
    if wm.ok and wr.ok:
        q.append(Difference("mean zone width (mm)", wm.value, math.hypot(wm.error, k * wr.error), wr.value, wr.error))
    return ModelComparison(centre=tab, centre_summary=summ, quantities=tuple(q))


# ------------------------------------------------------------------ the friction ratio
def _mus(scene):
    lo, hi = sorted(scene.materials, key=lambda mt: mt.mu)
    return lo, hi


def ratio_from_angle(meas: ExperimentMeasurement) -> Estimate:
    """The closed form of total reflection: r = mu_h / mu_l = 1 / sin(beta), beta the
    angle of incidence (from the interface normal) of a closed cell's zone below the
    interface, the weighted mean of both sides.

    Applies only to a closed cell whose zone escaped (at least :data:`MIN_FRACTION` of it
    across the layer top: the zone runs along the interface at the critical angle); else
    the estimate is missing with the reason.  The open cell's exit angle is not the
    critical angle (the narrow band leaves the split at sin 0.66 against mu_l/mu_h =
    0.61 on open_y066), so it gives no estimate.
    """
    method = "closed form 1/sin(beta)"
    if meas.scene.cell != "closed":
        return Estimate.missing(method, "open cell: the exit angle is not the critical angle")
    if not (meas.fraction.ok and meas.fraction.value >= MIN_FRACTION):
        return Estimate.missing(method, f"escaped fraction {meas.fraction.value:.2f} < {MIN_FRACTION}: the zone "
                                "does not run along the interface at the critical angle")
    if not meas.angles:
        return Estimate.missing(method, "; ".join(meas.notes) or "no angle of incidence")
    vals = [a.inverse_sine for a in meas.angles.values()]
    v = np.array([x for x, _ in vals])
    e = np.array([max(x, 1e-9) for _, x in vals])
    w = 1 / e ** 2
    mean = float(np.sum(w * v) / np.sum(w))
    err = float(1 / math.sqrt(np.sum(w)))
    if v.size > 1:
        chi2 = float(np.sum(w * (v - mean) ** 2)) / (v.size - 1)
        err *= math.sqrt(max(1.0, chi2))
    return Estimate(mean, err, method, "both sides, weighted", int(sum(a.points for a in meas.angles.values())))


@dataclass(frozen=True, eq=False)
class RatioFit:
    """The narrow band's path fitted to a measured centre line (:func:`fit_ratio_narrow_band`).

    Attributes
    ----------
    estimate : Estimate
        mu_h / mu_l and its error (missing with the reason where it does not apply).
    ratios, chi2 : numpy.ndarray
        The ratios evaluated and chi^2 at each.
    points : int
        Centre-line points fitted.
    cost_s : float
        Wall time, s.
    resolution : float
        Narrow-band grid, mm.
    path : numpy.ndarray or None
        The band (y, z) at the fitted ratio.
    """

    estimate: Estimate
    ratios: np.ndarray
    chi2: np.ndarray
    points: int
    cost_s: float
    resolution: float
    path: np.ndarray | None = None


def _fit_points(meas: ExperimentMeasurement, window=(0.2, 0.9)):
    """The closed cell's centre-line points the narrow band is fitted to, as (y, z, err):
    z(y) of the rising parts, 0.2 h < z < 0.9 h, where the zone leaves the corners
    towards the interface (the part along the interface says nothing about the ratio)."""
    c = meas.centre
    h = meas.interface
    c = c[(c["centre"] > window[0] * h) & (c["centre"] < window[1] * h)]
    return c["other"].to_numpy(), c["centre"].to_numpy(), c["error"].to_numpy()


def _path_z(path, y):
    """z of a closed cell's band at ``y``: interpolated on the side of its apex ``y`` lies on."""
    py, pz = path[:, 0], path[:, 1]
    out = np.full(y.shape, np.nan)
    apex = int(np.argmax(pz))
    for part, sel in ((slice(0, apex + 1), y <= py[apex]), (slice(apex, None), y > py[apex])):
        qy, qz = py[part], pz[part]
        o = np.argsort(qy)
        out[sel] = np.interp(y[sel], qy[o], qz[o])
    return out


def fit_ratio_narrow_band(meas: ExperimentMeasurement, *, start=None, resolution=1.0, stencil=4, step=0.04,
                          max_evaluations=7, offset=True, window=(0.2, 0.9)) -> RatioFit:
    """Fit mu_h / mu_l (mu_l fixed at the scene's) so that the narrow band's path runs
    through the measured zone centre line.

    chi^2(r) = sum over the centre-line points of ((v - v_band(u; r)) / err)^2, with
    ``v`` the D = 1/2 line (:func:`model.measure.centre_points`, errors from D_sem) and
    ``v_band`` the polished narrow band of the scene at ratio r, over the rising parts of
    a closed cell's zone (``window``: 0.2 h < z < 0.9 h); a free offset in z per side
    absorbs the shift of the D = 1/2 line from the band's path (the zone's width and
    asymmetry), so the ratio is read from the path's direction.  Open cells get no
    estimate: the fluctuating zone does not follow the narrow band's exit from the
    split.  The ratio is found by evaluating r around ``start`` (default: the scene's
    ratio) in steps of ``step`` (relative) and a parabola through the lowest points; the
    error is where chi^2 rises by max(1, chi2_min / dof) (profile likelihood).

    The narrow band under hydrostatic pressure curves below the interface, so the fit
    reads a zone of straight critical-angle segments about 4 % low and Monte Carlo
    fields at paper resolution about 3 % low (``docs/fit-estimators.md``); the series
    fit divides out the bias measured on the model field of the scene
    (:mod:`model.series_fit`, ``ratio_band_corrected``).

    Parameters
    ----------
    meas : ExperimentMeasurement
    start : float, optional
        First ratio tried (default the scene's).
    resolution, stencil
        Of :func:`model.narrow_band.narrow_band` (default 1 mm, 4: about 0.5 s a band on
        the paper's closed cell; the polish removes the grid's direction quantisation).
    step : float
        Relative step between the ratios tried.
    max_evaluations : int
        Narrow bands solved at most.
    offset : bool
        Profile out a free z offset per side (default True).
    window : (float, float)
        Fractions of h between which the centre line is fitted.

    Returns
    -------
    RatioFit
        Missing (with the reason) where the zone does not take the branch the fit needs
        (at least :data:`MIN_FRACTION` escaped / bent) or has fewer than 5 points (the
        points over :data:`WIDE_WINDOW` are taken where ``window`` holds fewer than 6).
    """
    from model.narrow_band import narrow_band

    t0 = time.perf_counter()
    method = "narrow-band path fit"
    sc = meas.scene
    lo, hi = _mus(sc)
    empty = np.array([])

    def missing(note):
        return RatioFit(Estimate.missing(method, note), empty, empty, 0, time.perf_counter() - t0, resolution)

    if sc.cell != "closed":
        return missing("open cell: the fluctuating zone leaves the split steeper than the narrow band "
                       "(sin 0.77 against 0.70 at paper resolution, docs/physics-paper-resolution.md section 2), "
                       "so the band's path is not the zone's")
    if not (meas.fraction.ok and meas.fraction.value >= MIN_FRACTION):
        return missing(f"{meas.branch_name} fraction {meas.fraction.value:.2f} < {MIN_FRACTION}: the zone "
                       "is not one branch")
    u, v, err = _fit_points(meas, window)
    if u.size < 6:
        u, v, err = _fit_points(meas, WIDE_WINDOW)
    if u.size < 5:
        return missing(f"only {u.size} centre-line points to fit")
    w = 1.0 / np.maximum(err, 1e-3) ** 2
    groups = [u <= 0.5 * sc.width, u > 0.5 * sc.width]
    cache = {}

    def chi2(r):
        r = float(r)
        if r in cache:
            return cache[r][0]
        band = narrow_band(with_ratio(sc, r), resolution, stencil=stencil)
        pv = _path_z(band.path, u)
        res = v - pv
        ok = np.isfinite(res)
        total = 0.0
        for g in groups:
            k = g & ok
            if k.sum() == 0:
                continue
            off = float(np.sum(w[k] * res[k]) / np.sum(w[k])) if offset else 0.0  # the free offset, profiled out
            total += float(np.sum(w[k] * (res[k] - off) ** 2))
        # points the band does not reach count as the farthest point
        total += float(np.sum(w[~ok])) * (np.nanmax(np.abs(res)) ** 2 if ok.any() else 1.0)
        cache[r] = (total, band.path)
        return total

    r0 = float(start) if start is not None and np.isfinite(start) else hi.mu / lo.mu
    rs = [r0 * (1 - step), r0, r0 * (1 + step)]
    for r in rs:
        chi2(r)
    n = 3
    while n < max_evaluations:
        keys = sorted(cache)
        vals = [cache[k][0] for k in keys]
        j = int(np.argmin(vals))
        if j == 0:
            nxt = keys[0] * (1 - step)
        elif j == len(keys) - 1:
            nxt = keys[-1] * (1 + step)
        else:
            a, b, c = keys[j - 1:j + 2]
            fa, fb, fc = vals[j - 1:j + 2]
            den = (b - a) * (fb - fc) - (b - c) * (fb - fa)
            nxt = b - 0.5 * ((b - a) ** 2 * (fb - fc) - (b - c) ** 2 * (fb - fa)) / den if den != 0 else b
            if min(abs(nxt - k) for k in keys) < 0.003 * b:
                break
        if nxt <= 1.0:
            break
        chi2(nxt)
        n += 1
    keys = np.array(sorted(cache))
    vals = np.array([cache[k][0] for k in keys])
    j = int(np.argmin(vals))
    dof = max(1, u.size - len(groups) - 1)
    if j == 0 or j == len(keys) - 1:
        return RatioFit(Estimate.missing(method, f"chi^2 has no minimum inside {keys[0]:.3f}-{keys[-1]:.3f}"),
                        keys, vals, int(u.size), time.perf_counter() - t0, resolution)
    # a parabola through the lowest points (up to 5 around the minimum)
    sel = slice(max(0, j - 2), min(len(keys), j + 3))
    kk, vv = keys[sel], vals[sel]
    A = np.column_stack([np.ones_like(kk), kk - keys[j], (kk - keys[j]) ** 2])
    c0, c1, c2 = np.linalg.lstsq(A, vv, rcond=None)[0]
    if not c2 > 0:
        return RatioFit(Estimate.missing(method, "chi^2 is not convex around its minimum"), keys, vals,
                        int(u.size), time.perf_counter() - t0, resolution)
    rbest = float(keys[j] - c1 / (2 * c2))
    chimin = float(c0 - c1 * c1 / (4 * c2))
    scale = max(1.0, chimin / dof)
    rerr = float(math.sqrt(scale / c2))
    path = cache[float(keys[j])][1]
    est = Estimate(rbest, rerr, method, f"chi2/dof {chimin / dof:.2f} at {len(keys)} ratios, "
                   f"grid {resolution:g} mm", int(u.size))
    return RatioFit(est, keys, vals, int(u.size), time.perf_counter() - t0, resolution, path)


def combine(estimates, method="weighted mean", *, systematic=None, groups=None) -> Estimate:
    """Weighted mean of the estimates that have a value; its error is 1/sqrt(sum w),
    scaled by sqrt(chi^2/dof) where the estimates scatter more than their errors.

    Parameters
    ----------
    estimates : sequence of Estimate
        Their ``error`` is the whole standard error (statistical and systematic in
        quadrature).
    method : str
    systematic : sequence of float, optional
        The systematic part of each estimate's error (same units; 0 for none): shared, fully
        correlated, by the estimates of the same ``groups`` entry (e.g. the experiments of
        one scene, whose systematic error was measured on the same model field), independent
        between groups.  The mean is then the generalized least-squares mean with that
        covariance, so a systematic error shared by two experiments is not halved by them.
    groups : sequence of hashable, optional
        The group of each estimate (default: each its own).
    """
    est = list(estimates)
    sys_ = np.zeros(len(est)) if systematic is None else np.asarray(systematic, float)
    grp = list(range(len(est))) if groups is None else list(groups)
    if sys_.shape != (len(est),) or len(grp) != len(est):
        raise ValueError(f"combine: {len(est)} estimates but {sys_.size} systematic errors and {len(grp)} groups")
    keep = [i for i, e in enumerate(est) if e.ok and np.isfinite(e.error) and e.error > 0]
    if not keep:
        return Estimate.missing(method, "no experiment gives this estimate")
    v = np.array([est[i].value for i in keep])
    err = np.array([est[i].error for i in keep])
    s = np.minimum(np.nan_to_num(sys_[keep]), err)
    g = [grp[i] for i in keep]
    same = np.array([[a == b for b in g] for a in g], float)
    # the statistical part floored at 1e-6 of the error: an estimate whose error is all
    # the shared systematic leaves the covariance singular (a disagreement then shows as a
    # huge sqrt(chi2/dof) in the note, not as a LinAlgError)
    cov = np.diag(np.maximum(err ** 2 - s ** 2, 1e-12 * err ** 2)) + same * np.outer(s, s)
    ci = np.linalg.inv(cov)
    one = np.ones(len(keep))
    wsum = float(one @ ci @ one)
    mean = float(one @ ci @ v) / wsum
    err_m = float(1 / math.sqrt(wsum))
    note = f"{len(keep)} experiments"
    if np.any(s > 0):
        note += f" ({len(set(g))} groups sharing a systematic error)"
    if len(keep) > 1:
        r = v - mean
        chi2 = float(r @ ci @ r) / (len(keep) - 1)
        if chi2 > 1:
            err_m *= math.sqrt(chi2)
            note += f", errors scaled by sqrt(chi2/dof) = {math.sqrt(chi2):.2f}"
    return Estimate(mean, err_m, method, note, len(keep))


def switch_position(positions, fractions, errors, *, what="h") -> Estimate:
    """Where a series' branch fraction falls through 1/2: linear interpolation between
    the two bracketing experiments (positions sorted; experiments at one position
    averaged, weighted), the error propagated from their fraction errors plus the
    interpolation's own error: the difference from interpolating linearly in probit
    (a fraction falling like an erf); where both bracketing fractions are saturated,
    within 0.05 of 0 or 1, the bracket / sqrt(12) instead (the switch is only known to
    lie in it).

    Returns
    -------
    Estimate
        Missing with the reason when the fractions do not cross 1/2 inside the series.
    """
    x = np.asarray(positions, float)
    f = np.asarray(fractions, float)
    e = np.asarray(errors, float)
    ok = np.isfinite(x) & np.isfinite(f)
    x, f, e = x[ok], f[ok], e[ok]
    # experiments at one position (the MRI and the excavation of a scene) are one point:
    # their weighted mean
    ux = np.unique(x)
    if ux.size < x.size:
        fm, em = [], []
        for v in ux:
            k = x == v
            w = 1 / np.maximum(e[k], 1e-9) ** 2
            fm.append(float(np.sum(w * f[k]) / np.sum(w)))
            em.append(float(1 / math.sqrt(np.sum(w))))
        x, f, e = ux, np.array(fm), np.array(em)
    o = np.argsort(x)
    x, f, e = x[o], f[o], e[o]
    method = "branch fraction through 1/2"
    for k in range(len(x) - 1):
        if (f[k] - 0.5) * (f[k + 1] - 0.5) <= 0 and f[k] != f[k + 1]:
            t = (0.5 - f[k]) / (f[k + 1] - f[k])
            gap = x[k + 1] - x[k]
            xc = x[k] + t * gap
            slope = (f[k + 1] - f[k]) / gap
            # d xc / d f_k = -(1 - t) / slope, d xc / d f_{k+1} = -t / slope
            err = math.hypot((1 - t) * e[k], t * e[k + 1]) / abs(slope)
            note = f"between {what} = {x[k]:g} mm (fraction {f[k]:.2f}) and {x[k + 1]:g} mm ({f[k + 1]:.2f})"
            if min(f[k], 1 - f[k]) < 0.05 and min(f[k + 1], 1 - f[k + 1]) < 0.05:
                # both ends saturated: the switch is only known to lie in the bracket
                err = math.hypot(err, gap / math.sqrt(12))
                note += "; both saturated: error includes bracket / sqrt(12)"
            else:
                # the shape of f between the two experiments is not known: a fraction that
                # falls like an erf (linear in probit) puts the switch elsewhere; that
                # difference is added as the interpolation's own error
                from scipy.special import ndtri

                zk, zk1 = (float(ndtri(min(max(v, 1e-3), 1 - 1e-3))) for v in (f[k], f[k + 1]))
                if zk != zk1:
                    xp = x[k] + zk / (zk - zk1) * gap
                    err = math.hypot(err, xp - xc)
                    note += f"; error includes the linear/probit interpolation difference {abs(xp - xc):.3f} mm"
            return Estimate(float(xc), float(err), method, note, 2)
    if len(x) == 0:
        return Estimate.missing(method, "no experiment with a branch fraction")
    return Estimate.missing(method, f"the fraction does not cross 1/2 over {what} = {x.min():g}-{x.max():g} mm "
                            f"(fractions {', '.join(f'{v:.2f}' for v in f)})")
