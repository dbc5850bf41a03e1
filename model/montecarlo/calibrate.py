"""Calibration of the mesh constant a/d from a measured field (paper section 3).

The only free parameter of the fluctuating narrow band is the lattice constant
a = (a/d) d of each material.  The paper fixed it by matching the zone width of a
single-material straight split-bottom cell (a/d = 0.42 for glass beads, 0.11 for
corundum).  :func:`calibrate_a_over_d` redoes that fit: it measures the erf width of the
zone in every row of the measured field, simulates the same scene for a few trial a/d,
fits log(width) against log(a/d) (the width grows roughly as a power of a;
:func:`fit_power_law`) and solves for the a/d whose simulated width matches the measured one.

Each trial is run as ``groups`` independent sub-ensembles, each with its own seed and so
its own meshes (:func:`subensemble_seeds`); the trial's width is that of the pooled field
and its error the jackknife over the sub-ensembles (:func:`pooled_zone_width`), which
enters the fit.  An ensemble's width varies with the disorder of its meshes and with
its realizations as a whole (a band wanders over all rows at once), neither of which the
scatter of one ensemble's rows sees: on split_corundum at mesh scale 2 the rows' error of
a 1000-realization, 10-mesh ensemble is 0.5 % of the width, its seed-to-seed spread
2-3 % (docs/fit-estimators.md, benchmarks/bench_calibration_spread.py).  Independent
sub-ensembles see both.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pandas as pd

from granmri.fields import Grid, measured_cell_means
from granmri.profiles import zone_table

__all__ = ["Calibration", "ZoneWidth", "calibrate_a_over_d", "calibration_material", "mean_zone_width",
           "material_z_range", "fit_power_law", "pool_fields", "pooled_zone_width", "subensembles", "subensemble_seeds",
           "SUBENSEMBLE_SEED_TAG"]

SUBENSEMBLE_SEED_TAG = 14
"""Last entry of every sub-ensemble's seed sequence [seed, trial, group, SUBENSEMBLE_SEED_TAG]."""


@dataclass(frozen=True)
class Calibration:
    """Result of :func:`calibrate_a_over_d`.

    Attributes
    ----------
    material : str
    a_over_d, a_over_d_err : float
        Fitted a/d and its standard error (from the measured width's error and the
        trials' jackknife errors, :func:`fit_power_law`).
    exponent : float
        d log(width) / d log(a/d) of the simulations at the fitted a/d.
    width_measured, width_measured_err : float
        Mean erf width of the measured zone over the rows used, mm.
    trials : pandas.DataFrame
        ``a_over_d``, ``width`` (mm, of the pooled sub-ensembles), ``width_err`` (mm, the
        jackknife over the sub-ensembles: realizations and meshes) and ``width_err_rows``
        (mm, the rows' scatter of the pooled field alone, :func:`mean_zone_width`, which
        misses the meshes' disorder) of every simulated trial.
    z_range : tuple
        Rows used, mm.
    a_over_d_err_trials : float
        The part of ``a_over_d_err`` from the trials alone (what a rerun with other seeds
        would change; the measured width's part is the rest, in quadrature).
    groups : int
        Sub-ensembles per trial.
    """

    material: str
    a_over_d: float
    a_over_d_err: float
    exponent: float
    width_measured: float
    width_measured_err: float
    trials: pd.DataFrame
    z_range: tuple
    a_over_d_err_trials: float = float("nan")
    groups: int = 1


@dataclass(frozen=True)
class ZoneWidth:
    """The mean erf width of a field's zone over a height range (:func:`mean_zone_width`).

    Attributes
    ----------
    width : float
        Mean erf width, mm.
    sem : float
        Its standard error, mm: the rows' scatter about a straight line in z (the zone
        widens with height) over sqrt(N / 4) (neighbouring rows are correlated), at least
        the fits' own errors over sqrt(N).
    """

    width: float
    sem: float


def _unweighted(ds):
    """``ds`` without ``D_sem``: the erf fits of :func:`granmri.profiles.zone_table` then
    weigh every cell alike."""
    return ds.drop_vars("D_sem") if "D_sem" in ds else ds


def mean_zone_width(ds, z_range) -> ZoneWidth:
    """Mean erf width (mm) and its standard error over the rows of ``ds`` with z in
    ``z_range`` whose fit succeeded and resolved the width (rows fitted with
    :func:`granmri.profiles.zone_table`; an unresolved width is only an upper bound).

    The fits are unweighted: a measured field's D_sem (the measurement's) and a Monte
    Carlo field's (binomial, near 0 in the tails) weigh a profile's tails differently, and
    the zone's profile is not exactly an erf (its outer tail is longer), so weighted fits
    of the same profile differ by 10-15 % in width (the synthetic open_y030 truth against
    its excavation: 2.78 against 3.11 mm at z = 20 mm weighted, 3.20 against 3.31 mm
    unweighted).  A calibration compares widths of both kinds of field: one estimator for
    both."""
    t = zone_table(_unweighted(ds), along="y", fix_levels=True)
    sel = t["ok"] & t["resolved"] & (t["z"] >= z_range[0]) & (t["z"] <= z_range[1]) & np.isfinite(t["width"])
    if sel.sum() < 2:
        raise ValueError(f"the field has fewer than 2 rows with a fitted zone of resolved width in z = {z_range} mm")
    w = t.loc[sel, "width"].to_numpy()
    e = t.loc[sel, "width_err"].to_numpy()
    e = np.where(np.isfinite(e) & (e > 0), e, np.nanmedian(e[e > 0]) if np.any(e > 0) else 0.05)
    # neighbouring rows are strongly correlated: use the scatter of the rows, not 1/sqrt(N);
    # the zone widens with height, so the scatter about a straight line in z (the rows'
    # noise, not the widening) where there are enough rows for it
    z = t.loc[sel, "z"].to_numpy(float)
    if len(w) >= 6 and np.ptp(z) > 0:
        resid = w - np.polyval(np.polyfit(z, w, 1), z)
        scatter = np.sqrt(np.sum(resid ** 2) / (len(w) - 2))
    else:
        scatter = np.std(w, ddof=1)
    err = float(max(np.sqrt(np.mean(e**2) / len(w)), scatter / np.sqrt(max(1, len(w) / 4))))
    return ZoneWidth(float(np.mean(w)), err)


def material_z_range(ds, scene, material, z_range=None) -> tuple:
    """The heights of ``ds`` where its zone runs inside ``material``: the longest run of
    consecutive rows of ``z_range`` (default 0.2 H .. 0.8 H) whose profile is one step
    (:func:`model.fit.split_profile`) and whose fitted zone (erf centre +- its width,
    resolved, unweighted as in :func:`mean_zone_width`) lies in that material of ``scene``
    on both sides.  In a cell of two materials this picks the rows whose width that
    material's a/d alone controls (the zone's width is what a/d sets); a material the zone
    does not run through has no such rows.

    Returns
    -------
    (float, float)
        The lowest and highest row of that run, mm.

    Raises
    ------
    ValueError
        Fewer than 2 such rows (naming the material and the scene).
    """
    if z_range is None:
        z_range = (0.2 * scene.height, 0.8 * scene.height)
    names = scene.material_names
    if material not in names:
        raise ValueError(f"scene {scene.name!r} has no material {material!r} (has {', '.join(names)})")
    from model.fit import split_profile

    k = names.index(material)
    t = zone_table(_unweighted(ds), along="y", fix_levels=True)
    sel = t["ok"] & t["resolved"] & np.isfinite(t["width"]) & (t["z"] >= z_range[0]) & (t["z"] <= z_range[1])
    yv = ds["y"].values
    D = ds["D"].transpose("z", "y")
    S = ds["D_sem"].transpose("z", "y") if "D_sem" in ds else None
    good = []
    for _, r in t[t["z"].between(z_range[0], z_range[1])].iterrows():
        ok = bool(sel.loc[r.name])
        if ok:
            lo, hi = r["center"] - r["width"], r["center"] + r["width"]
            ok = 0 < lo and hi < scene.width and all(
                int(scene.material_index(y, r["z"], strict=False)) == k for y in (lo, r["center"], hi))
        if ok:   # one step: a profile split between two branches has no width of one zone
            row = D.sel(z=r["z"]).values
            sp = split_profile(yv, row, None if S is None else S.sel(z=r["z"]).values, rising=True)
            ok = sp is not None and not sp.split
        good.append((float(r["z"]), ok))
    runs, cur = [], []
    for z, ok in good:   # the longest run of consecutive such rows
        if ok:
            cur.append(z)
        elif cur:
            runs.append(cur)
            cur = []
    if cur:
        runs.append(cur)
    best = max(runs, key=len) if runs else []
    if len(best) < 2:
        raise ValueError(f"the zone of the field runs inside {material!r} of scene {scene.name!r} as one step "
                         f"(centre +- width) in fewer than 2 consecutive rows of z = {z_range[0]:g}..{z_range[1]:g} "
                         "mm: its width does not measure that material's a/d")
    return (best[0], best[-1])


def calibration_material(scene, material=None) -> str:
    """The material :func:`calibrate_a_over_d` would calibrate in ``scene``.

    Lets a program refuse before any work.

    Raises
    ------
    ValueError
        The scene is not an open cell, has no material ``material``, or has several
        and none was named.
    """
    if scene.cell != "open":
        raise ValueError(f"scene {scene.name!r}: calibration needs a split-bottom (open) cell, got {scene.cell!r}")
    names = scene.material_names
    if material is None:
        if len(names) != 1:
            raise ValueError(f"scene {scene.name!r} has materials {names}; say which one to calibrate")
        material = names[0]
    if material not in names:
        raise ValueError(f"scene {scene.name!r} has no material {material!r} (has {', '.join(names)})")
    return material


def subensemble_seeds(seed, trial, groups) -> list:
    """The seeds of the ``groups`` sub-ensembles of trial ``trial`` of a calibration seeded
    with ``seed``: 32-bit integers from ``numpy.random.SeedSequence([seed, trial, group,
    SUBENSEMBLE_SEED_TAG])``, so every sub-ensemble has its own meshes and realizations,
    and none shares them with an ensemble seeded with a small integer (a synthetic
    truth's seed) except by a 1 in 2**32 chance."""
    return [int(np.random.SeedSequence([int(seed), int(trial), int(g), SUBENSEMBLE_SEED_TAG])
                .generate_state(1, np.uint32)[0]) for g in range(int(groups))]


def pool_fields(fields, counts):
    """The field of independent ensembles' realizations together.

    Parameters
    ----------
    fields : sequence of xarray.Dataset
        Monte Carlo fields (:func:`model.montecarlo.ensemble.run`) of one scene on one grid.
    counts : sequence of int
        Their realizations.

    Returns
    -------
    xarray.Dataset
        ``D`` and ``band_density`` weighted by the counts, ``count`` their sum N and
        ``D_sem`` = sqrt(D (1 - D) / (N - 1)) as for one ensemble of N realizations (the
        binomial error of :func:`model.montecarlo.ensemble.run`); the attributes of the
        first field with ``n_realizations`` = N, no ``seed`` and the pooling in ``history``.
    """
    fields = list(fields)
    c = np.asarray(counts, float)
    if len(fields) < 1 or c.shape != (len(fields),) or np.any(c < 1):
        raise ValueError(f"pool_fields needs one count >= 1 per field, got {len(fields)} fields and counts {counts!r}")
    N = float(c.sum())
    ds = fields[0].copy()
    D = sum(ci * f["D"].values for ci, f in zip(c, fields)) / N
    ds["D"] = (fields[0]["D"].dims, D)
    if "band_density" in ds:
        ds["band_density"] = (fields[0]["band_density"].dims,
                              sum(ci * f["band_density"].values for ci, f in zip(c, fields)) / N)
    if "D_sem" in ds:
        sem = np.sqrt(np.maximum(D * (1 - D), 0.0) / (N - 1)) if N > 1 else np.full(D.shape, np.nan)
        ds["D_sem"] = (fields[0]["D_sem"].dims, sem)
    if "count" in ds:
        ds["count"] = (fields[0]["count"].dims, np.full(D.shape, int(N), dtype=np.int64))
    for v in ("D", "D_sem", "band_density", "count"):
        if v in ds:
            ds[v].attrs.update(fields[0][v].attrs)
    # one seed does not describe the pool (and a sub-ensemble's 32-bit seed does not fit a
    # netCDF-3 integer attribute)
    ds.attrs.pop("seed", None)
    ds.attrs["n_realizations"] = int(N)
    if len(fields) > 1:
        ds.attrs["history"] = (f"{ds.attrs.get('history', '')}; pooled with {len(fields) - 1} further independent "
                               f"sub-ensembles (model.montecarlo.calibrate.pool_fields): n={int(N)} realizations")
    return ds


def subensembles(scene, n, *, groups, seed, trial=0, mesh_policy="fixed", grid=0.25, scale=1.0, progress=False):
    """``n`` realizations of ``scene`` as ``groups`` independent sub-ensembles, each with its
    own seed (:func:`subensemble_seeds` of (``seed``, ``trial``)) and so its own meshes
    (``mesh_policy`` within each: ``pool:K`` gives groups x K meshes in all while only K are
    held in memory at a time).

    Parameters
    ----------
    scene : model.Scene
    n : int
        Realizations in all, split as evenly as can be among the groups.
    groups : int
    seed, trial : int
        Seed of the set and its index (a calibration's trial k; 0 for a single set).
    mesh_policy, grid, scale
        Of each sub-ensemble (:func:`model.montecarlo.ensemble.run`; grid in mm).
    progress : bool
        A tqdm bar over the sub-ensembles.

    Returns
    -------
    (list of xarray.Dataset, list of int)
        The sub-ensembles' fields and their realizations; :func:`pool_fields` joins them.
    """
    from tqdm.auto import tqdm

    from model.montecarlo.ensemble import run

    sizes = [len(c) for c in np.array_split(np.arange(int(n)), int(groups))]
    seeds = subensemble_seeds(seed, trial, groups)
    fields = [run(scene, m, seed=s, grid=grid, mesh_policy=mesh_policy, scale=scale).field
              for m, s in tqdm(list(zip(sizes, seeds)), disable=not progress, desc=f"sub-ensembles {scene.name}",
                               unit="group")]
    return fields, sizes


def _pooled(fields, counts, keep, like=None):
    """The field of the realizations of ``fields[keep]`` together, as ``like`` (a measured
    field) sees it where given (:func:`granmri.fields.measured_cell_means`)."""
    idx = np.nonzero(keep)[0]
    ds = pool_fields([fields[i] for i in idx], np.asarray(counts)[idx])
    ds = ds.drop_vars([v for v in ("D_sem", "band_density") if v in ds])
    return ds if like is None else measured_cell_means(ds, like)


def pooled_zone_width(fields, counts, z_range, like=None) -> tuple:
    """The mean zone width of independent sub-ensembles pooled, with its jackknife error.

    Parameters
    ----------
    fields : sequence of xarray.Dataset
        Fields of independent ensembles of one scene on one grid (each its own meshes).
    counts : sequence of int
        Their realizations (the weights of the pooling).
    z_range : (float, float)
        Heights, mm (:func:`mean_zone_width`).
    like : xarray.Dataset, optional
        A measured field: every pooled field is first averaged over its cells and kept
        only where it has data (:func:`granmri.fields.measured_cell_means`), so that the
        widths are those the measurement would read.

    Returns
    -------
    (ZoneWidth, float)
        The pooled field's width (mm) with the jackknife standard error over the
        sub-ensembles as ``sem`` (sqrt((G - 1) / G sum (w_-g - mean w_-g)^2), w_-g the
        width of all but sub-ensemble g pooled: it sees every source of difference
        between independent ensembles, meshes included), and the rows' error of the
        pooled field alone (mm, :attr:`ZoneWidth.sem` of :func:`mean_zone_width`).

    Raises
    ------
    ValueError
        Fewer than 2 sub-ensembles, or a pooled field without a measurable width.
    """
    G = len(fields)
    if G < 2 or len(counts) != G:
        raise ValueError(f"pooled_zone_width needs at least 2 sub-ensembles with one count each, got {G} fields "
                         f"and {len(counts)} counts")
    allk = np.ones(G, dtype=bool)
    whole = mean_zone_width(_pooled(fields, counts, allk, like), z_range)
    loo = np.array([mean_zone_width(_pooled(fields, counts, allk & (np.arange(G) != g), like), z_range).width
                    for g in range(G)])
    jk = float(np.sqrt((G - 1) / G * np.sum((loo - loo.mean()) ** 2)))
    return ZoneWidth(whole.width, jk), whole.sem


def calibrate_a_over_d(ds, scene, *, material=None, trial_values=None, n=300, seed=0,
                       z_range=None, grid=None, mesh_policy="fixed", groups=10, scale=1.0, progress=False,
                       trial_cache=None):
    """Fit a/d of one material so that the simulated zone width matches ``ds``.

    Parameters
    ----------
    ds : xarray.Dataset
        A measured displacement field of a straight split-bottom cell (rows D(y) at each
        height z, rising across the zone).
    scene : model.Scene
        The cell of the measurement (an open, single-material scene).
    material : str, optional
        Material to calibrate (default: the only one of the scene).
    trial_values : sequence of float, optional
        a/d values to simulate (default: 0.5, 1 and 2 times the scene's value).
    n : int
        Realizations per trial, in all (split as evenly as can be among the ``groups``).
    seed : int
        Seed of the calibration: sub-ensemble g of trial k is seeded with
        ``subensemble_seeds(seed, k, groups)[g]``.
    z_range : (float, float), optional
        Heights used, mm (default 0.2 H .. 0.8 H: away from the split and the surface).
    grid : granmri.fields.Grid or float, optional
        Output grid of the simulations, mm (default: half the field's y spacing, at most
        0.25 mm).  The trials are read as the measurement reads its zone: each pooled
        trial field is averaged over the measured field's cells (the part its samples
        reach where it records it) and kept only where the field has data
        (:func:`granmri.fields.measured_cell_means`).  A cell as wide as the zone's step
        widens it (a 1 mm MRI cell: +0.8 % on open_y030, +2.6 % in a/d), and which cells
        hold data moves a row's erf width (the profile is not an erf), so both sides
        must see the same cells.
    mesh_policy : str
        Of each sub-ensemble (default ``"fixed"``: one mesh each, about 200 MB at paper
        resolution; ``"pool:K"``, K meshes in turn, needs K times that): a trial averages
        ``groups`` times as many meshes.  The width of M meshes and N realizations
        varies as sigma_m^2 / M + sigma_r^2 / N, a mesh costing about 15 realizations at
        mesh scale 2: docs/fit-estimators.md gives sigma_m, sigma_r and the choice.
    groups : int
        Independent sub-ensembles per trial (at least 2; 10 gives the error to about
        25 %), each with its own meshes: the trial's width error is their jackknife.
    scale : float
        Mesh scale of the trials (multiplies a everywhere, :func:`model.montecarlo.ensemble.run`).
        It must be the scale of whatever made ``ds``: 1 for a real experiment (a/d is
        defined at scale 1), the truth's scale for a synthetic field (the series' truth is
        at scale 2; calibrated at scale 1 against it the fit answers another question).

    Returns
    -------
    Calibration
    """
    material = calibration_material(scene, material)
    a0 = scene.material(material).a_over_d
    trials = np.asarray(trial_values if trial_values is not None else (0.5 * a0, a0, 2 * a0), dtype=float)
    if trials.size < 2 or np.any(trials <= 0):
        raise ValueError("trial_values must be at least two positive a/d values")
    if isinstance(groups, bool) or not isinstance(groups, (int, np.integer)) or groups < 2:
        raise ValueError(f"groups (sub-ensembles per trial) must be an integer >= 2, got {groups!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < groups:
        raise ValueError(f"n (realizations per trial) must be an integer >= groups = {groups}, got {n!r}")
    if z_range is None:
        z_range = (0.2 * scene.height, 0.8 * scene.height)
    if grid is None:
        yv = ds["y"].values
        grid = min(0.25, 0.5 * float(np.median(np.diff(yv)))) if yv.size > 1 else 0.25
    zw = mean_zone_width(ds, z_range)
    w_meas, e_meas = zw.width, zw.sem
    rows = []
    for k, ad in enumerate(trials):
        mats = scene.to_dict()["materials"]
        mats[material]["a_over_d"] = float(ad)
        sc = scene.replace(materials=mats)
        key = json.dumps({"scene": sc.to_dict(), "n": int(n), "seed": int(seed), "trial": k, "groups": int(groups),
                          "mesh_policy": str(mesh_policy), "grid": repr(Grid.of(grid, name="grid")),
                          "scale": float(scale)}, sort_keys=True, default=str)
        if trial_cache is not None and key in trial_cache:
            fields, sizes = trial_cache[key]
        else:
            fields, sizes = subensembles(sc, n, groups=groups, seed=seed, trial=k, mesh_policy=mesh_policy,
                                         grid=grid, scale=scale, progress=progress)
            if trial_cache is not None:
                trial_cache[key] = (fields, sizes)
        zw, rows_err = pooled_zone_width(fields, sizes, z_range, like=ds)
        rows.append({"a_over_d": float(ad), "width": zw.width, "width_err": zw.sem, "width_err_rows": rows_err})
    tab = pd.DataFrame(rows)
    ad, ad_err, slope = fit_power_law(tab, w_meas, e_meas)
    ad_err_trials = fit_power_law(tab, w_meas, 0.0)[1]
    return Calibration(material=material, a_over_d=ad, a_over_d_err=ad_err,
                       exponent=slope, width_measured=w_meas, width_measured_err=e_meas,
                       trials=tab, z_range=tuple(map(float, z_range)), a_over_d_err_trials=ad_err_trials,
                       groups=int(groups))


def fit_power_law(trials, width, width_err):
    """The a/d at which the trials' zone width equals ``width`` (mm, +- ``width_err``).

    log(width) of the trials against log(a/d) is fitted by a weighted polynomial, quadratic
    with three or more trials (the law is not one power over a factor of four: on open_y030
    at mesh scale 2 the exponent grows from 0.29 to 0.44 between a/d = 0.21, 0.42 and 0.84,
    and a straight line through the three would put 3.13 mm at a/d 0.388 instead of 0.428),
    linear with two, and solved for the measured width inside the trials' range (or the
    nearest root, at most half the trials' span of log(a/d) outside it).

    Parameters
    ----------
    trials : pandas.DataFrame
        ``a_over_d``, ``width``, ``width_err`` (mm).
    width, width_err : float

    Returns
    -------
    (float, float, float)
        a/d, its standard error (from the measured width's error and the fit's covariance
        at the root, divided by the local slope) and the local exponent d log w / d log(a/d).

    Raises
    ------
    ValueError
        The width does not grow with a/d there, or no a/d gives the measured width.
    """
    x = np.log(trials["a_over_d"].to_numpy(float))
    yl = np.log(trials["width"].to_numpy(float))
    sl = trials["width_err"].to_numpy(float) / trials["width"].to_numpy(float)
    wts = 1 / np.maximum(sl, 1e-6) ** 2
    deg = 2 if x.size >= 3 else 1
    xc = float(np.mean(x))
    A = np.stack([(x - xc) ** k for k in range(deg + 1)], axis=1)
    cov = np.linalg.inv(A.T @ (A * wts[:, None]))
    c = cov @ (A.T @ (wts * yl))
    lw = float(np.log(width))
    poly = np.polynomial.Polynomial(c) - lw
    roots = [r.real + xc for r in poly.roots() if abs(r.imag) < 1e-12]
    lo, hi = float(x.min()), float(x.max())

    def slope_at(xv):
        return float(np.polynomial.Polynomial(c).deriv()(xv - xc))

    span = hi - lo
    roots = [r for r in roots if slope_at(r) > 0 and lo - 0.5 * span <= r <= hi + 0.5 * span]
    if not roots:
        raise ValueError(f"the simulated zone width does not grow with a/d to {width:.3g} mm within (or near) "
                         f"a/d = {np.round(np.exp(x), 4).tolist()}; give other trial_values")
    xr = min(roots, key=lambda r: 0.0 if lo <= r <= hi else min(abs(r - lo), abs(r - hi)))
    k = slope_at(xr)
    g = np.array([(xr - xc) ** j for j in range(deg + 1)])
    var = (g @ cov @ g + (width_err / width) ** 2) / k ** 2
    ad = float(np.exp(xr))
    return ad, float(ad * np.sqrt(var)), k
