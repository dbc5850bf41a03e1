"""Time-resolved MRI: the field of every step, the initial transient, and MRI beside excavation.

MRI sees the displacement of every slider step, excavation only their integral; the two
agree only once the shear zone is stationary (paper, section 2).  This module measures
the initial transient from the per-step fields of :func:`granmri.mri.displacement_field_per_step`:

* :func:`zones_per_step`: zone centre and width of every step at every height (erf fits
  with the levels fixed to 0 and 1, unweighted, so a step's few samples per cell do not
  weigh by their noisy standard errors);
* :func:`stationarity`: the step after which the field no longer changes.  Each step k
  is compared with the mean of the steps after it, feature by feature (zone centre and
  width at each height, in units of their scatter between steps, each deviation weighed
  by a bounded score so that the fits' heavy tails do not count); the transient ends at the step
  after the last k that differs significantly.  Successive steps share most tracers, so
  their fits are correlated; the threshold is the ``1 - alpha`` quantile of the largest
  statistic over the steps in Gaussian series with the data's scatter and correlation
  between steps (a variogram growing linearly over ``decorrelation`` steps), put through
  the same procedure.  On 20 stationary synthetic series at the paper's acquisition 1 false
  alarm at ``alpha = 0.05`` (``benchmarks/bench_transient.py``, docs/mri-transient.md).
  The end's uncertainty comes from a parametric bootstrap; the amplitude is the first
  step's departure from the stationary field;
* :func:`analyze_per_step`: the three together from an :class:`granmri.mri.MRIResult`;
* :func:`excavation_comparison`: the integral of the MRI steps as an excavation of the
  same shear would measure it, beside an excavation field: the difference map and the
  part of it the transient explains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import xarray as xr

from granmri.fields import Grid, cell_means, make_field
from granmri.mri import displacement_field, displacement_field_per_step
from granmri.profiles import fit_erf
from granmri.tracers import fill_table, link

__all__ = ["link_pairs", "pairs_to_relink", "zones_per_step", "Stationarity", "stationarity", "PerStepResult",
           "analyze_per_step", "ExcavationComparison", "excavation_comparison", "step_field", "grid_of"]

# The initial transient is assumed shorter than this fraction of the series: the scatter of the
# zone fits between steps (_standardize) and the reference share of linked tracers
# (pairs_to_relink) come from the steps (pairs) after it, so that the transient's own steps do
# not inflate them (with the whole series, a transient of 3 of 11 steps went undetected, or its
# later pairs were not linked again: seeds 2, 5, 9 of 0-9 of
# tests/data_synthetic/test_transient_render.py).
_INITIAL = 1.0 / 3.0


def step_field(field, step):
    """The field of one step (``D_step`` etc. of step number ``step``) as a plain D(z, y) field."""
    if "D_step" not in field:
        raise ValueError("step_field: the field has no step dimension (D_step); run displacement_field_per_step")
    if step not in field["step"].values:
        raise ValueError(f"step_field: no step {step} (steps {int(field['step'][0])}..{int(field['step'][-1])})")
    f = field.sel(step=step)
    return make_field(field["y"].values, field["z"].values, f["D_step"].values, f["D_sem_step"].values,
                      f["count_step"].values, source=field.attrs.get("source", ""),
                      history=field.attrs.get("history", "") + f"; step {step}", scene=field.attrs.get("scene", "{}"))


def link_pairs(tracks, *, step, relink=None, link_kw=None):
    """The links of every pair of successive scans, the chosen pairs linked again on their own.

    :func:`granmri.tracers.link` pools its prediction over all scan pairs (steady shear);
    in a transient the early steps' displacements differ from the pooled prediction by more
    than the search range where the zone moves, and their tracers there stay unlinked, so
    those steps would look like the stationary ones.  Linked on its own, a pair's vote finds
    its own displacements.

    Parameters
    ----------
    tracks : pandas.DataFrame
        Located and linked tracers (``MRIResult.tracks``).
    step : float
        Slider displacement per scan, mm.
    relink : iterable of int, optional
        First frames of the pairs linked again with their own prediction (None: all pairs);
        the other pairs keep the links of ``tracks``.
    link_kw : dict, optional
        Extra arguments of :func:`granmri.tracers.link`.

    Returns
    -------
    pandas.DataFrame
        The tracers of each pair of successive frames (a tracer appears in two pairs), with
        ``pair`` (the first frame) and ``particle`` numbered across the pairs: one track of
        two rows per link, so :func:`granmri.mri.link_displacements` of it gives each step's
        links.
    """
    cols = [c for c in tracks.columns if c not in ("particle", "link_cost", "dx_pred", "pair")]
    frames = np.unique(tracks["frame"].to_numpy())
    again = None if relink is None else {int(f) for f in relink}
    out, offset = [], 0
    for fa, fb in zip(frames[:-1], frames[1:]):
        sel = tracks["frame"].isin([fa, fb])
        if (tracks.loc[sel, "frame"] == fa).sum() == 0 or (tracks.loc[sel, "frame"] == fb).sum() == 0:
            continue
        if again is None or int(fa) in again:
            t = link(tracks.loc[sel, cols], step=step, **(link_kw or {})).tracks
        else:
            t = tracks.loc[sel].copy()
        t["pair"] = int(fa)
        pid = t["particle"].to_numpy()
        t["particle"] = np.where(pid >= 0, pid + offset, -1)
        offset += int(pid.max()) + 1 if pid.size and pid.max() >= 0 else 0
        out.append(t)
    if not out:
        return tracks.iloc[:0].assign(pair=pd.Series(dtype=int))
    return pd.concat(out, ignore_index=True)


def pairs_to_relink(report):
    """First frames of the scan pairs whose share of linked tracers falls short of the series'.

    A pair whose displacements the pooled prediction misses (a transient) links fewer of its
    tracers: those with ``linked / min(n_a, n_b)`` below the median by more than
    max(0.02, 3 x 1.4826 MAD) are linked again on their own (:func:`link_pairs`); the median
    and MAD are those of the pairs after the first third of the series (the transient's own
    pairs would lower the median and widen the MAD).

    Parameters
    ----------
    report : granmri.tracers.LinkReport or None

    Returns
    -------
    list of int
    """
    if report is None or not len(report.pairs):
        return []
    p = report.pairs
    f = p["linked"].to_numpy(float) / np.maximum(np.minimum(p["n_a"], p["n_b"]).to_numpy(float), 1)
    ref = f[int(f.size * _INITIAL):]  # the pairs after the initial transient (_INITIAL)
    med = np.median(ref)
    cut = med - max(0.02, 3 * 1.4826 * np.median(np.abs(ref - med)))
    return [int(a) for a in p["frame_a"].to_numpy()[f < cut]]


def zones_per_step(field, *, along="y", min_count=1):
    """Zone centre and width of every step at every height (or every y for ``along="z"``).

    Parameters
    ----------
    field : xarray.Dataset
        A field with a step dimension (:func:`granmri.mri.displacement_field_per_step`).
    along : {"y", "z"}
        Direction of the profiles (D(y) per height for open cells, D(z) per y for closed
        ones; :func:`granmri.compare.profile_axis`).
    min_count : int
        Cells of a step with fewer samples are left out of its fits.

    Returns
    -------
    pandas.DataFrame
        One row per step and profile: ``step``, the fixed coordinate (``z`` or ``y``, mm),
        ``center``, ``width``, ``center_err``, ``width_err`` (mm; the errors from the
        fit's residuals), ``n`` (cells fitted), ``ok``, ``resolved`` (False: the width is
        an upper bound, :class:`granmri.profiles.ErfFit`).
    """
    if along not in ("y", "z"):
        raise ValueError(f"along must be 'y' or 'z', got {along!r}")
    if "D_step" not in field:
        raise ValueError("zones_per_step: the field has no step dimension (D_step); run displacement_field_per_step")
    other = "z" if along == "y" else "y"
    D = field["D_step"].transpose("step", other, along).values
    C = field["count_step"].transpose("step", other, along).values
    x = field[along].values
    rows = []
    for k, s in enumerate(field["step"].values):
        for i, v in enumerate(field[other].values):
            d = np.where(C[k, i] >= min_count, D[k, i], np.nan)
            f = fit_erf(x, d, None, fix_levels=True)
            rows.append({"step": int(s), other: float(v), "center": f.center, "width": f.width,
                         "center_err": f.center_err, "width_err": f.width_err, "n": f.n, "ok": f.ok,
                         "resolved": f.resolved})
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class Stationarity:
    """The end of the initial transient (:func:`stationarity`).

    Attributes
    ----------
    end : int
        The first step of the stationary part (0: no transient detected); step numbers
        as in the field's ``step`` coordinate.
    end_err : float
        Half the 16-84 % range of ``end`` over the parametric bootstrap, steps (a standard
        deviation were it normal; the replicates that raise a false alarm in the stationary
        steps, about ``alpha`` of them, ending far later, would dominate the standard
        deviation: 1.8-2.6 steps where the 16-84 % range is one step).
    end_interval : tuple of int
        Its 16 and 84 % bootstrap quantiles, steps.
    alpha : float
        The false-alarm rate the test is run at: the nominal probability that a
        stationary series gets ``end > first step`` (measured in docs/mri-transient.md).
    p_value : float
        p-value of the largest statistic against its null distribution (small: the
        series is not stationary).
    threshold : float
        The statistic's critical value (the ``1 - alpha`` quantile of its null distribution).
    statistic : numpy.ndarray
        Per step (but the last): the mean over a group of features (zone centres, zone
        widths; the larger of the two) of the squared, capped, standardized difference of
        the step's features from the mean of the steps after it.
    steps : numpy.ndarray
        The step numbers of ``statistic``'s entries and of the features.
    n_features : int
        Zone centres and widths (one each per height) used.
    center_shift, center_shift_err : numpy.ndarray
        Per height (``heights``): the first step's zone centre minus the stationary
        mean, mm, and its standard error.
    width_change, width_change_err : numpy.ndarray
        The same for the zone width, mm (NaN at heights whose width is not resolved
        in enough steps: those widths are upper bounds and are not used).
    heights : numpy.ndarray
        The fixed coordinate of the features, mm.
    amplitude_center, amplitude_width : float
        RMS over the heights of ``center_shift`` and ``width_change``, mm: the
        transient's amplitude in zone position and width.
    amplitude_D : float
        RMS over cells of the first step's D minus the stationary field's D.
    noise_D : float
        The same for a stationary step (median over the stationary steps): what
        ``amplitude_D`` is with no transient at all.
    end_support : float
        Fraction of the bootstrap replicates whose end lies within one step of ``end``
        (NaN without a bootstrap).  Below 1/2 the end is not reproducible: typically one
        late step crossed the threshold by a little (a false alarm, about ``alpha`` of
        stationary series have one) while the replicates end much earlier;
        :func:`analyze_per_step` then says so in its ``warning``.
    """

    end: int
    end_err: float
    end_interval: tuple
    alpha: float
    p_value: float
    threshold: float
    statistic: np.ndarray
    steps: np.ndarray
    n_features: int
    center_shift: np.ndarray
    center_shift_err: np.ndarray
    width_change: np.ndarray
    width_change_err: np.ndarray
    heights: np.ndarray
    amplitude_center: float
    amplitude_width: float
    amplitude_D: float = float("nan")
    noise_D: float = float("nan")
    end_support: float = float("nan")

    def to_dict(self):
        """JSON-able numbers (for ``summary.json``)."""
        return dict(end=int(self.end), end_err=float(self.end_err), end_interval=[int(v) for v in self.end_interval],
                    alpha=float(self.alpha), p_value=float(self.p_value), threshold=float(self.threshold),
                    statistic=[float(v) for v in self.statistic], steps=[int(s) for s in self.steps],
                    n_features=int(self.n_features), amplitude_center_mm=float(self.amplitude_center),
                    amplitude_width_mm=float(self.amplitude_width), amplitude_D=float(self.amplitude_D),
                    noise_D=float(self.noise_D), end_support=float(self.end_support),
                    heights_mm=[float(v) for v in self.heights],
                    center_shift_mm=[float(v) for v in self.center_shift],
                    center_shift_err_mm=[float(v) for v in self.center_shift_err],
                    width_change_mm=[float(v) for v in self.width_change],
                    width_change_err_mm=[float(v) for v in self.width_change_err])


def _features(zones, coord, max_missing):
    """Feature matrix X (steps, features) of zone centres and widths, with NaNs filled.

    A height is used when its centre was fitted in enough steps; its width too when the
    width was resolved (:class:`granmri.profiles.ErfFit`) in at least half of the steps,
    the other steps taking the median of the resolved widths (a zone sharper than the
    cells keeps its centres and drops its widths, which are only upper bounds).
    Returns the steps, the heights used, X (centres of those heights, then the widths
    used) and the mask of those heights whose width is used."""
    steps = np.sort(zones["step"].unique())
    heights = np.sort(zones[coord].unique())
    mats = []
    for col in ("center", "width"):
        use = zones["ok"] & (zones["resolved"] if col == "width" and "resolved" in zones else True)
        t = zones.assign(v=np.where(use, zones[col], np.nan)).pivot(index="step", columns=coord, values="v")
        mats.append(t.reindex(index=steps, columns=heights).to_numpy(float))
    good_c = np.mean(~np.isfinite(mats[0]), axis=0) <= max_missing
    # widths: every used height with at least half of its steps resolved; the unresolved
    # steps take the median of the resolved ones (no change), like missing fits
    good_w = good_c & (np.mean(np.isfinite(mats[1]), axis=0) >= 0.5)
    X = np.concatenate([mats[0][:, good_c], mats[1][:, good_w]], axis=1)
    med = np.nanmedian(X, axis=0) if X.size else np.zeros(0)
    X = np.where(np.isfinite(X), X, med[None, :])
    return steps, heights[good_c], X, good_w[good_c]




_SCALE = 0.5  # standardized deviations weigh 1 - exp(-d**2 / (2 _SCALE**2)); see _score
_TIE = 1e-3


def _score(d):
    """The weight of a standardized deviation d: 1 - exp(-d**2 / (2 _SCALE**2)) (a Welsch score:
    quadratic for small d, bounded by 1, so that the fits' heavy tails do not make a step; on
    stationary synthetic series a cap at 3 scatters gave 25-30 % false alarms at a nominal 5 %),
    plus _TIE * log(1 + d**2) so that the score never saturates and the largest deviations
    still rank above the others."""
    d2 = d * d
    return -np.expm1(-0.5 * d2 / _SCALE ** 2) + _TIE * np.log1p(d2)


def _stat(Z, groups):
    """q[k], k = 0..n-2: for each group of features (zone centres, zone widths) the mean of
    _score((Z_k - mean(Z_{>k})) / sqrt(1 + 1/m_k)) over its features, the larger of the
    groups; Z (steps, features) standardized, any leading axes are batches."""
    n = Z.shape[-2]
    rev = np.cumsum(Z[..., ::-1, :], axis=-2)[..., ::-1, :]  # sum over l >= k
    m = np.arange(n - 1, 0, -1, dtype=float)  # steps after k, k = 0..n-2
    after = rev[..., 1:, :] / m[:, None]
    dev = _score((Z[..., :-1, :] - after) / np.sqrt(1.0 + 1.0 / m[:, None]))
    return np.max([dev[..., g].mean(axis=-1) for g in groups if len(g)], axis=0)


def _pair_diffs(X, lags):
    """Differences X[l + lag] - X[l] of all steps, stacked over ``lags`` (steps on axis -2,
    features on the last axis; leading axes are batches)."""
    return np.concatenate([X[..., lag:, :] - X[..., :-lag, :] for lag in lags], axis=-2)


def _mad(d):
    return 1.4826 * np.median(np.abs(d - np.median(d, axis=-2, keepdims=True)), axis=-2, keepdims=True)


def _standardize(X, decorrelation, initial=_INITIAL):
    """Z = X / scatter per feature (last axis; leading axes are batches), and the correlation
    of the fits between steps against lag.

    Successive steps share most tracers, so their zone fits are correlated: a tracer on the
    moving side stays in the field of view for ``decorrelation`` steps.  The model is
    rho(l) = a * max(0, 1 - l / decorrelation), i.e. a variogram (half the mean squared
    difference of two steps l apart) ``s**2 * (1 - rho(l))`` that grows linearly until
    ``decorrelation``.  Its intercept and slope are fitted at lags up to half the series
    (the variogram of each feature from 1.4826 MAD of its differences, robust to the few
    pairs a short transient spoils; the median over the features in units of each feature's
    scatter at lags of at least a quarter of the series); the scatter ``s`` is the plateau.
    All of it from the steps after the first ``initial`` of the series (default
    ``_INITIAL``, a third: the transient's steps differ from the later ones by the
    transient, not by noise); 0 for steps already known to be stationary (all of them)."""
    Xs = X[..., int(X.shape[-2] * initial):, :]
    n = Xs.shape[-2]
    h = n - n // 2
    lags = np.arange(1, h)
    s4 = _mad(_pair_diffs(Xs, range(max(1, min(n // 4, h - 1)), h))) / np.sqrt(2)
    s4 = np.maximum(s4, 1e-3 * np.median(s4, axis=-1, keepdims=True) + 1e-300)
    Zs = Xs / s4
    Z = X / s4
    g = np.stack([np.median(_mad(_pair_diffs(Zs, [lag]))[..., 0, :] ** 2, axis=-1) / 2 for lag in lags], axis=-1)
    L = float(decorrelation)
    x = np.minimum(lags, L)
    xm, gm = x.mean(), g.mean(axis=-1, keepdims=True)
    b1 = np.clip(((x - xm) * (g - gm)).sum(axis=-1, keepdims=True) / max(((x - xm) ** 2).sum(), 1e-12), 0, None)
    b0 = np.clip(gm - b1 * xm, 1e-6, None)
    kappa = np.maximum(b0 + b1 * L, g.max(axis=-1, keepdims=True))
    a = np.clip(1 - b0 / kappa, 0.0, 0.95)
    return Z / np.sqrt(kappa)[..., None], a[..., 0], s4 * np.sqrt(kappa)[..., None]


def _null_series(a, decorrelation, n, n_null, m, rng):
    """Gaussian series (n_null, n, m), unit variance, correlation a * max(0, 1 - l / decorrelation)."""
    from scipy.linalg import toeplitz

    rho = a * np.clip(1 - np.arange(n) / float(decorrelation), 0, None)
    rho[0] = 1.0
    w, v = np.linalg.eigh(toeplitz(rho))
    L = v * np.sqrt(np.clip(w, 0, None))
    return np.einsum("ij,bjm->bim", L, rng.standard_normal((n_null, n, m)))


def _detect(X, groups, alpha, n_null, rng, decorrelation, a=None):
    """End index (0..n), p-value, threshold, statistic and step correlation of one feature matrix.

    The null distribution of max_k q[k] is that of the same procedure (standardization
    included) on Gaussian series with the data's correlation between steps
    (:func:`_standardize`) and independent heights (different tracers); the cap on each
    deviation keeps the fits' heavier tails from mattering."""
    n, m = X.shape
    Z, a_hat, _ = _standardize(X, decorrelation)
    a = float(a_hat) if a is None else a
    q = _stat(Z, groups)
    null = _stat(_standardize(_null_series(a, decorrelation, n, n_null, m, rng), decorrelation)[0], groups)
    null = null.max(axis=1)
    thr = float(np.quantile(null, 1.0 - alpha))
    p = float((1 + np.sum(null >= q.max())) / (n_null + 1))
    hit = np.nonzero(q > thr)[0]
    end = int(hit.max() + 1) if hit.size else 0
    return end, p, thr, q, a


def stationarity(zones, *, alpha=0.05, decorrelation=10.0, n_null=999, n_boot=100, seed=0, field=None,
                 max_missing=0.25):
    """The step after which the field no longer changes, with its uncertainty and the transient's amplitude.

    Parameters
    ----------
    zones : pandas.DataFrame
        Zone centre and width per step (:func:`zones_per_step`).
    alpha : float
        False-alarm rate: the probability that a stationary series is declared to have a
        transient (0 < alpha < 1).
    decorrelation : float
        Steps over which the correlation of a height's fits between steps falls to zero
        (about the steps a tracer of the zone stays in the field of view: field of view
        along x / (D * step), 10-20 at the paper's acquisition); with the fitted variogram
        the result depends little on it.
    n_null : int
        Null series behind the threshold (at least ``2 / alpha``).
    n_boot : int
        Parametric-bootstrap replicates behind ``end_err`` (0: no uncertainty, NaN).
    seed : int
        Random seed of the null series and the bootstrap.
    field : xarray.Dataset, optional
        The per-step field the zones came from: gives ``amplitude_D`` and ``noise_D``.
    max_missing : float
        Heights whose fit failed in more than this fraction of the steps are left out;
        the remaining failures count as the height's median (no change).

    Returns
    -------
    Stationarity

    Raises
    ------
    ValueError
        Fewer than 4 steps, or no height whose zone could be fitted in enough steps.
    """
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must be a false-alarm rate between 0 and 1, got {alpha!r}")
    if n_null < 2 / alpha:
        raise ValueError(f"n_null must be at least 2 / alpha = {2 / alpha:.0f} to resolve the threshold, got {n_null}")
    coord = "z" if "z" in zones.columns else "y"
    steps, heights, X, wmask = _features(zones, coord, max_missing)
    n = steps.size
    if n < 4:
        raise ValueError(f"stationarity: {n} steps; the test needs at least 4")
    if X.shape[1] == 0:
        raise ValueError(f"stationarity: no height has a zone fit in at least {1 - max_missing:.0%} of the "
                         f"{n} steps (too few tracers per step?)")
    rng = np.random.default_rng(seed)
    m, mw = heights.size, int(wmask.sum())
    groups = [np.arange(m)] + ([np.arange(m, m + mw)] if mw else [])
    end, p, thr, q, a = _detect(X, groups, alpha, n_null, rng, decorrelation)
    stat = X[end:]
    mu = stat.mean(axis=0)
    # the scatter of each feature from the stationary steps alone, all of them (they are the
    # stationary part already: trimming its first third again, as _standardize does for a
    # series whose end is not known, threw away a third of them): the transient's steps would
    # inflate it (their differences from the later steps are the transient, not noise); a
    # stationary part of fewer than 4 steps is too short for the variogram, then the steps
    # after the first third of the series, as the detection's standardization
    s = (_standardize(X[end:], decorrelation, initial=0.0) if n - end >= 4 else _standardize(X, decorrelation))[2][0]
    ends = np.zeros(0)
    if n_boot > 0:
        # parametric bootstrap: the transient's steps as measured, the stationary ones at their
        # mean, plus noise of the fitted scatter and correlation between steps
        model = np.where((np.arange(n) < end)[:, None], X, mu[None, :])
        Xb = model[None] + s * _null_series(a, decorrelation, n, int(n_boot), X.shape[1], rng)
        qb = _stat(_standardize(Xb, decorrelation)[0], groups)
        hit = qb > thr
        ends = np.where(hit.any(axis=1), n - 1 - np.argmax(hit[:, ::-1], axis=1), 0).astype(float)
    err = s * np.sqrt(1.0 + 1.0 / max(stat.shape[0], 1))
    shift = X[0] - mu
    amp_D = noise_D = float("nan")
    if field is not None:
        amp_D, noise_D = _amplitude_D(field, int(steps[min(end, n - 1)]))
    to_step = lambda i: int(steps[i]) if i < n else int(steps[-1]) + 1  # noqa: E731
    return Stationarity(
        end=to_step(end), end_err=float(np.diff(np.quantile(ends, [0.16, 0.84]))[0] / 2) if ends.size else float("nan"),
        end_interval=tuple(to_step(int(round(v))) for v in np.quantile(ends, [0.16, 0.84])) if ends.size
        else (to_step(end), to_step(end)),
        end_support=float(np.mean(np.abs(ends - end) <= 1)) if ends.size else float("nan"),
        alpha=float(alpha), p_value=p, threshold=thr, statistic=q, steps=steps, n_features=int(X.shape[1]),
        center_shift=shift[:m], center_shift_err=err[:m], width_change=_at(wmask, shift[m:]),
        width_change_err=_at(wmask, err[m:]), heights=heights, amplitude_center=float(np.sqrt(np.mean(shift[:m] ** 2))),
        amplitude_width=float(np.sqrt(np.mean(shift[m:] ** 2))) if mw else float("nan"), amplitude_D=amp_D,
        noise_D=noise_D)


def _at(mask, values):
    """``values`` placed at the True entries of ``mask``, NaN elsewhere."""
    out = np.full(mask.size, np.nan)
    out[mask] = values
    return out


def _amplitude_D(field, end):
    """RMS of (first step - stationary mean) and the median of the same for stationary steps."""
    D = field["D_step"].values
    C = field["count_step"].values.astype(float)
    sel = field["step"].values >= end
    w = np.where(np.isfinite(D[sel]), C[sel], 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        stat = np.nansum(np.nan_to_num(D[sel]) * w, axis=0) / w.sum(axis=0)

    def rms(a):
        d = a - stat
        ok = np.isfinite(d)
        return float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else float("nan")

    noise = [rms(D[k]) for k in np.nonzero(sel)[0]]
    return rms(D[0]), float(np.median(noise)) if noise else float("nan")


@dataclass(frozen=True)
class PerStepResult:
    """Everything :func:`analyze_per_step` produced.

    Attributes
    ----------
    field : xarray.Dataset
        The average field with ``D_step``, ``D_sem_step``, ``count_step`` (dims
        ``(step, z, y)``).
    zones : pandas.DataFrame
        Zone centre and width per step and height (:func:`zones_per_step`).
    stationarity : Stationarity or None
        None when the series has too few steps or no zone to test.
    stationary : xarray.Dataset or None
        The field of the stationary steps alone (steps ``stationarity.end`` and later),
        binned like the average.
    transient : xarray.Dataset or None
        The field of the transient's steps together (steps before ``stationarity.end``),
        binned like the average but with ``min_count=2``; None without a transient.
    along : str
        Direction of the zone profiles ("y" or "z").
    seconds : float
        Time of the per-step analysis (binning, fits, test), s.
    warning : str
        Why there is no stationarity test ("" when there is one).
    """

    field: xr.Dataset
    zones: pd.DataFrame
    stationarity: Stationarity | None
    stationary: xr.Dataset | None
    transient: xr.Dataset | None
    along: str
    seconds: float
    warning: str = ""

    def to_dict(self):
        """JSON-able summary (``summary.json``'s ``per_step``)."""
        return dict(steps=[int(s) for s in self.field["step"].values], along=self.along,
                    seconds=round(self.seconds, 3),
                    stationarity=None if self.stationarity is None else self.stationarity.to_dict(),
                    warning=self.warning)


def grid_of(field):
    """The :class:`granmri.fields.Grid` whose cells are those of ``field`` (uniform y and z)."""
    out = {}
    for ax in ("y", "z"):
        c = field[ax].values.astype(float)
        d = float(np.median(np.diff(c))) if c.size > 1 else 1.0
        out[ax] = (d, (c[0] - 0.5 * d, c[-1] + 0.5 * d))
    return Grid(dy=out["y"][0], dz=out["z"][0], y_range=out["y"][1], z_range=out["z"][1])


def analyze_per_step(result, *, step=None, min_count=2, along=None, alpha=0.05, n_null=499, n_boot=50, seed=0,
                     clip=3.0, min_spread=0.02, relink="auto", link_kw=None):
    """Per-step fields, zones per step and the stationarity test from an MRI analysis.

    Parameters
    ----------
    result : granmri.mri.MRIResult
        The result of :func:`granmri.mri.analyze` (its tracks and average field).
    step : float, optional
        Slider displacement per scan, mm (default the summary's ``step_mm``).
    min_count : int
        Fewest samples of a cell in one step (:func:`granmri.mri.displacement_field_per_step`).
    along : {"y", "z"}, optional
        Profile direction (default :func:`granmri.compare.profile_axis` of the field).
    alpha, n_null, n_boot, seed
        See :func:`stationarity`.
    clip, min_spread
        See :func:`granmri.mri.displacement_field`.
    relink : {"auto", "all", "none"}
        Which scan pairs are linked again with their own prediction (:func:`link_pairs`; the
        average's pooled prediction misses the early steps of a transient whose zone moves
        by more than the search range): "auto" those that link a smaller share of their
        tracers than the others (:func:`pairs_to_relink`), "all", or "none" (the average's
        links).
    link_kw : dict, optional
        Extra arguments of :func:`granmri.tracers.link` for ``relink`` (for example the
        ``search_range`` the average was linked with).

    Returns
    -------
    PerStepResult
    """
    import time

    from granmri.compare import profile_axis

    t0 = time.perf_counter()
    step = float(result.summary["step_mm"] if step is None else step)
    along = profile_axis(result.field) if along is None else along
    if result.tracks["frame"].nunique() < 2 if len(result.tracks) else True:
        raise ValueError("per-step analysis: the series has fewer than 2 scans with tracers; there is no step")
    if relink not in ("auto", "all", "none"):
        raise ValueError(f"relink must be 'auto', 'all' or 'none', got {relink!r}")
    again = {"auto": pairs_to_relink(result.link_report), "all": None, "none": []}[relink]
    pairs = link_pairs(result.tracks, step=step, relink=again, link_kw=link_kw)
    fld = displacement_field_per_step(pairs, result.field, step=step, min_count=min_count, clip=clip,
                                      min_spread=min_spread)
    if fld["step"].size == 0:
        raise ValueError("per-step analysis: no tracer was linked between two successive scans")
    zones = zones_per_step(fld, along=along)
    st, stationary, warning = None, None, ""
    try:
        st = stationarity(zones, alpha=alpha, n_null=n_null, n_boot=n_boot, seed=seed, field=fld)
    except ValueError as exc:
        warning = f"no stationarity test: {exc}"
    if st is not None and st.end_support < 0.5:
        warning = (f"the transient's end (step {st.end}) is reproduced by {st.end_support:.0%} of the bootstrap "
                   f"replicates only (their 16-84 % range: steps {st.end_interval[0]}-{st.end_interval[1]}): a late "
                   "step crossed the threshold by a little; look at the statistic per step (zone_steps.png) "
                   "before trusting it")
    transient = None
    if st is not None:
        tk = result.tracks
        kw = dict(grid=grid_of(result.field), step=step, clip=clip, min_spread=min_spread,
                  scene=result.field.attrs.get("scene", "{}"))
        src = result.field.attrs.get("source", "")
        sub = tk[tk["frame"] >= st.end]
        if sub["frame"].nunique() >= 2:
            stationary = displacement_field(sub, source=src + f"; steps >= {st.end}", **kw)
        sub = pairs[pairs["pair"] < st.end]
        if st.end > int(fld["step"].values[0]) and sub["frame"].nunique() >= 2:
            # few steps: a lower min_count than the average's, so that the zone's cells have data
            transient = displacement_field(sub, source=src + f"; steps < {st.end}", min_count=2, **kw)
    return PerStepResult(field=fld, zones=zones, stationarity=st, stationary=stationary, transient=transient,
                         along=along,
                         seconds=time.perf_counter() - t0, warning=warning)


@dataclass(frozen=True)
class ExcavationComparison:
    """MRI beside excavation (:func:`excavation_comparison`).

    Attributes
    ----------
    maps : xarray.Dataset
        On the MRI grid (z, y): ``stationary`` (the MRI field of the stationary steps),
        ``integral`` (the MRI steps integrated as an excavation of ``shear`` mm
        measures them), ``excavation``, ``difference`` (excavation - stationary MRI),
        ``transient`` (the part of the difference the transient explains: integral -
        stationary) and ``residual`` (difference - transient = excavation - integral).
    rms_difference, rms_transient, rms_residual : float
        RMS over the cells with all maps finite.
    explained : float
        ``1 - sum(residual**2) / sum(difference**2)``: the fraction of the difference's
        power the transient explains (NaN if the difference is zero).
    n_cells : int
    shear : float
        The excavation's total slider displacement, mm.
    end : int
        The first stationary step used.
    """

    maps: xr.Dataset
    rms_difference: float
    rms_transient: float
    rms_residual: float
    explained: float
    n_cells: int
    shear: float
    end: int

    def to_dict(self):
        return dict(rms_difference=self.rms_difference, rms_transient=self.rms_transient,
                    rms_residual=self.rms_residual, explained=self.explained, n_cells=self.n_cells,
                    shear_mm=self.shear, end=self.end)


def excavation_comparison(per_step, excavation, *, step, shear=None):
    """The integral of the MRI steps as an excavation measures it, beside an excavation field.

    An excavation sheared by ``shear`` mm measures the mean displacement per slider
    displacement over the whole shear, transient included:
    ``I = D_stat + (step / shear) * sum_{k < end} (D_k - D_stat)`` (the transient's steps
    in excess of the stationary field ``D_stat``; the shear beyond the MRI's steps is
    stationary).  Beside the excavation field ``E``: the difference ``E - D_stat`` (what a
    comparison of excavation with the stationary MRI field shows), the part of it the
    transient explains (``I - D_stat``) and the rest (``E - I``).  The transient's steps
    are binned together (``PerStepResult.transient``), so the sum over its steps is their
    number times that field minus the stationary one; its empty cells are filled from
    their neighbours.

    Parameters
    ----------
    per_step : PerStepResult
        With a stationarity test and its stationary field (:func:`analyze_per_step`).
    excavation : xarray.Dataset
        An excavation field of the same scene (for example
        :func:`granmri.excavation.analyze`'s, or a model field); averaged over each MRI
        cell (:func:`granmri.fields.cell_means`, beside a wall over the part of the cell
        that tracer centres reach), what the cell measures.
    step : float
        Slider displacement per MRI step, mm.
    shear : float, optional
        The excavation's total slider displacement, mm (default: the MRI series' steps
        times ``step``); at least the transient's length.

    Returns
    -------
    ExcavationComparison
    """
    st = per_step.stationarity
    if st is None or per_step.stationary is None:
        raise ValueError("excavation_comparison: the per-step result has no stationarity test "
                         f"({per_step.warning or 'too few steps'})")
    fld = per_step.field
    steps = fld["step"].values
    step = float(step)
    if shear is None:
        shear = steps.size * abs(step)
    shear = float(shear)
    n_tr = int(np.sum(steps < st.end))
    if not (np.isfinite(shear) and shear >= n_tr * abs(step) and shear > 0):
        raise ValueError(f"excavation_comparison: shear must be a displacement in mm of at least the transient's "
                         f"{n_tr} steps x {abs(step)} mm, got {shear!r}")
    # every field as the MRI cells see it (granmri.fields.cell_means, as granmri.compare does):
    # the MRI fields are on these cells already, a finer excavation or model field is averaged
    # over each cell (at a zone narrower than a cell its value at the centre is not the cell's)
    Ds = cell_means(per_step.stationary["D"], fld).values
    Ds = np.where(np.isfinite(Ds), Ds, fld["D"].values)
    if per_step.transient is None:
        trans = np.zeros_like(Ds)
    else:  # the transient's steps binned together: sum_{k < end} (D_k - D_stat) = n_tr (D_tr - D_stat)
        Dt = cell_means(per_step.transient["D"], fld).values
        trans = n_tr * abs(step) / shear * (fill_table(Dt) - Ds)
    integral = Ds + trans
    E = cell_means(excavation["D"], fld).values
    diff = E - Ds
    resid = diff - trans
    maps = xr.Dataset({k: (("z", "y"), v) for k, v in dict(stationary=Ds, integral=integral, excavation=E,
                                                           difference=diff, transient=trans,
                                                           residual=resid).items()},
                      coords={"y": fld["y"], "z": fld["z"]})
    ok = np.isfinite(diff) & np.isfinite(trans)
    if not ok.any():
        raise ValueError("excavation_comparison: the excavation field and the MRI field share no cells")

    def rms(a):
        return float(np.sqrt(np.mean(a[ok] ** 2)))

    sd = float(np.sum(diff[ok] ** 2))
    return ExcavationComparison(maps=maps, rms_difference=rms(diff), rms_transient=rms(trans), rms_residual=rms(resid),
                                explained=float(1 - np.sum(resid[ok] ** 2) / sd) if sd > 0 else float("nan"),
                                n_cells=int(ok.sum()), shear=shear, end=int(st.end))

