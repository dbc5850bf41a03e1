"""Calibration of the mesh constant a/d from a measured field (paper section 3).

The only free parameter of the fluctuating narrow band is the lattice constant
a = (a/d) d of each material.  The paper fixed it by matching the zone width of a
single-material straight split-bottom cell (a/d = 0.42 for glass beads, 0.11 for
corundum).  :func:`calibrate_a_over_d` redoes that fit: it measures the erf width of the
zone in every row of the measured field, simulates the same scene for a few trial a/d,
fits log(width) against log(a/d) (the width grows as a power of a) and solves for the
a/d whose simulated width matches the measured one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from granmri.profiles import zone_table

__all__ = ["Calibration", "ZoneWidth", "calibrate_a_over_d", "calibration_material", "mean_zone_width"]


@dataclass(frozen=True)
class Calibration:
    """Result of :func:`calibrate_a_over_d`.

    Attributes
    ----------
    material : str
    a_over_d, a_over_d_err : float
        Fitted a/d and its standard error (from the width errors).
    exponent : float
        d log(width) / d log(a/d) of the simulations.
    width_measured, width_measured_err : float
        Mean erf width of the measured zone over the rows used, mm.
    trials : pandas.DataFrame
        ``a_over_d``, ``width``, ``width_err`` of every simulated trial.
    z_range : tuple
        Rows used, mm.
    """

    material: str
    a_over_d: float
    a_over_d_err: float
    exponent: float
    width_measured: float
    width_measured_err: float
    trials: pd.DataFrame
    z_range: tuple


@dataclass(frozen=True)
class ZoneWidth:
    """The mean erf width of a field's zone over a height range (:func:`mean_zone_width`).

    Attributes
    ----------
    width : float
        Mean erf width, mm.
    sem : float
        Its standard error, mm (from the scatter of the rows, which are correlated).
    """

    width: float
    sem: float


def mean_zone_width(ds, z_range) -> ZoneWidth:
    """Mean erf width (mm) and its standard error over the rows of ``ds`` with z in
    ``z_range`` whose fit succeeded and resolved the width (rows fitted with
    :func:`granmri.profiles.zone_table`; an unresolved width is only an upper bound)."""
    t = zone_table(ds, along="y", fix_levels=True)
    sel = t["ok"] & t["resolved"] & (t["z"] >= z_range[0]) & (t["z"] <= z_range[1]) & np.isfinite(t["width"])
    if sel.sum() < 2:
        raise ValueError(f"the field has fewer than 2 rows with a fitted zone of resolved width in z = {z_range} mm")
    w = t.loc[sel, "width"].to_numpy()
    e = t.loc[sel, "width_err"].to_numpy()
    e = np.where(np.isfinite(e) & (e > 0), e, np.nanmedian(e[e > 0]) if np.any(e > 0) else 0.05)
    # neighbouring rows are strongly correlated: use the scatter of the rows, not 1/sqrt(N)
    err = float(max(np.sqrt(np.mean(e**2) / len(w)), np.std(w, ddof=1) / np.sqrt(max(1, len(w) / 4))))
    return ZoneWidth(float(np.mean(w)), err)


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


def calibrate_a_over_d(ds, scene, *, material=None, trial_values=None, n=300, seed=0,
                       z_range=None, grid=None, mesh_policy="pool:10", progress=False):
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
        Realizations per trial.
    seed : int
    z_range : (float, float), optional
        Heights used, mm (default 0.2 H .. 0.8 H: away from the split and the surface).
    grid : granmri.fields.Grid or float, optional
        Output grid of the simulations (default: the field's y spacing).
    mesh_policy : str
        Of the trial ensembles (default ``"pool:10"``: ten meshes in turn, about 2 GB at
        paper resolution; ``"fixed"``, one mesh, needs a tenth of it and biases the
        width by the mesh's own disorder, ``docs/speed-accuracy.md``).

    Returns
    -------
    Calibration
    """
    from model.montecarlo.ensemble import run

    material = calibration_material(scene, material)
    a0 = scene.material(material).a_over_d
    trials = np.asarray(trial_values if trial_values is not None else (0.5 * a0, a0, 2 * a0), dtype=float)
    if trials.size < 2 or np.any(trials <= 0):
        raise ValueError("trial_values must be at least two positive a/d values")
    if z_range is None:
        z_range = (0.2 * scene.height, 0.8 * scene.height)
    if grid is None:
        yv = ds["y"].values
        grid = float(np.median(np.diff(yv))) if yv.size > 1 else 0.5
    zw = mean_zone_width(ds, z_range)
    w_meas, e_meas = zw.width, zw.sem
    rows = []
    for k, ad in enumerate(trials):
        mats = scene.to_dict()["materials"]
        mats[material]["a_over_d"] = float(ad)
        sc = scene.replace(materials=mats)
        res = run(sc, n, seed=seed + k, grid=grid, mesh_policy=mesh_policy, progress=progress)
        zw = mean_zone_width(res.field, z_range)
        w, e = zw.width, zw.sem
        rows.append({"a_over_d": float(ad), "width": w, "width_err": e})
    tab = pd.DataFrame(rows)
    x = np.log(tab["a_over_d"].to_numpy())
    yl = np.log(tab["width"].to_numpy())
    sl = tab["width_err"].to_numpy() / tab["width"].to_numpy()
    wts = 1 / np.maximum(sl, 1e-6) ** 2
    A = np.stack([np.ones_like(x), x], axis=1)
    cov = np.linalg.inv(A.T @ (A * wts[:, None]))
    c0, c1 = cov @ (A.T @ (wts * yl))
    if not c1 > 0:
        raise ValueError(f"the simulated zone width does not grow with a/d over {trials.tolist()}; "
                         "give other trial_values")
    lw = np.log(w_meas)
    xfit = (lw - c0) / c1
    # error: measured width and the fit's intercept/slope
    g = np.array([-1 / c1, -(lw - c0) / c1**2])
    var = g @ cov @ g + (e_meas / w_meas / c1) ** 2
    ad = float(np.exp(xfit))
    return Calibration(material=material, a_over_d=ad, a_over_d_err=float(ad * np.sqrt(var)),
                       exponent=float(c1), width_measured=w_meas, width_measured_err=e_meas,
                       trials=tab, z_range=tuple(map(float, z_range)))
