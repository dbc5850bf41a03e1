"""The cheapest model that answers a question about a scene within a tolerance.

:func:`solve` picks, for ``want``:

- ``"band"`` (the least-strength band and its strength): the closed form where it is
  exact (one material: a vertical band from the split of an open cell under any
  pressure that depends on depth only; the straight chord between a closed cell's ends
  under uniform pressure, unless it runs on a wall that carries no band), else the
  numerical narrow band (:func:`model.narrow_band.narrow_band`) at a resolution taken
  from the scene's length scales and the tolerance (:func:`band_plan`: the grid alone
  at up to 1 mm for a tolerance of 1e-3 or more, polished at up to 0.5 mm below it, at
  the default max(W, H)/160 below 1e-4, down to 5e-5);
- ``"critical"`` (the critical thickness of a closed cell or the critical distance of an
  open one, mm): the closed form h_c = (W/2) sqrt((mu_h - mu_l)/(mu_h + mu_l)) where it is
  exact (closed cell, uniform pressure: the optimal bands are straight), else the
  bisection of :mod:`model.narrow_band` to the tolerance;
- ``"field"``, ``"zone_width"``, ``"branch_fractions"``: the Monte Carlo ensemble
  (:func:`model.montecarlo.ensemble.run`, :func:`ensemble_plan`) at the coarsest mesh
  scale whose measured bias (``docs/physics-paper-resolution.md`` section 1, the
  largest shift of a fraction of bands: :data:`SCALE_BIAS`) leaves room in the
  tolerance, as many realizations as the rest of the tolerance needs, and an output
  grid fine enough that averaging D over a cell stays within a quarter of it.

Every choice and its expected error is recorded in :attr:`Solution.choices`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from model.scene import Scene, SceneError

__all__ = ["Choice", "Solution", "solve", "band_plan", "ensemble_plan", "WANTS", "feature_size", "SCALE_BIAS",
           "BAND_ERRORS"]

WANTS = ("band", "critical", "field", "zone_width", "branch_fractions")

# measured in docs/narrow-band-speed-accuracy.md (benchmarks/bench_narrow_band.py, scenes
# with exact answers) and docs/auto-vs-fixed.md section 2 (benchmarks/bench_auto.py, every
# shipped scene against a finer polished band): the grid alone is within 1e-3 (relative)
# at 1 mm, the polished strength within 5e-5 (the open cells' polish: 4.3e-5 at the
# default resolution, 2.9e-5 at 0.5 mm; the closed cells: 2.4e-6 at 0.5 mm)
POLISHED_ERROR = 5e-5
GRID_ERROR = 1e-3

BAND_ERRORS = (
    # (smallest tolerance, largest resolution mm, polish, expected relative error)
    (GRID_ERROR, 1.0, False, GRID_ERROR),
    (1e-4, 0.5, True, POLISHED_ERROR),
    (POLISHED_ERROR, None, True, POLISHED_ERROR),
)
"""The narrow band's settings per tolerance on the strength (relative): the grid alone
at up to 1 mm (measured within 8.2e-4 of the reference on every shipped scene,
docs/auto-vs-fixed.md section 2; within 5.2e-4 of the exact strength on the scenes of
docs/narrow-band-speed-accuracy.md), polished at up to 0.5 mm (within 2.9e-5), and
polished at the default max(W, H)/160 (``None``; within 4.3e-5 of the finer reference,
at the polish's own accuracy, but closer on the closed cells: 5e-7); the resolution is
also kept below a quarter of the scene's smallest feature."""

SCALE_BIAS = {1.0: 0.0, 2.0: 0.04, 3.0: 0.09, 4.0: 0.18}
"""Largest bias of a fraction of bands (a branch fraction, or D, the fraction of bands
passing a cell on one side) at each mesh scale against scale 1, from
docs/physics-paper-resolution.md section 1 (open_y094 per-column pressure: 0.953,
0.905, 0.810 against 0.993 at scale 1; the equilibrated pressure moves less)."""

CELL_AVERAGE = 0.02
"""Bias of D from averaging it over an output cell of side dx across a zone of erf width
w: dx^2 / 24 * max|D''| = 0.02 (dx / w)^2."""


@dataclass(frozen=True)
class Choice:
    """One decision of :func:`solve`: what was chosen, its value and the error expected
    from it (with where that figure comes from)."""

    what: str
    value: str
    expected_error: str


@dataclass(frozen=True)
class Solution:
    """What :func:`solve` computed.

    Attributes
    ----------
    want : str
    method : {"closed-form", "narrow-band", "ensemble"}
    result : object
        ``"band"``: a :class:`model.narrow_band.NarrowBand` (a closed-form band has
        ``resolution`` 0 and ``stencil`` 0); ``"critical"``: a
        :class:`model.narrow_band.CriticalResult`; the ensemble wants: a
        :class:`model.montecarlo.ensemble.EnsembleResult`.
    choices : tuple of Choice
    seconds : float
        Wall time of the solution.
    """

    want: str
    method: str
    result: object
    choices: tuple
    seconds: float

    def summary(self) -> str:
        """One line: the method and every choice with its expected error."""
        parts = "; ".join(f"{c.what} {c.value} ({c.expected_error})" for c in self.choices)
        return f"{self.want} by {self.method} in {self.seconds:.2g} s: {parts}"


def feature_size(scene: Scene) -> float:
    """The smallest length the scene's geometry sets, mm: the distance between distinct
    parallel interface lines (layer thicknesses), of an interface from a parallel wall,
    and of a band end from an interface line; the cell's smaller side if none is smaller."""
    ys, zs = [0.0, scene.width], [0.0, scene.height]
    for kind, v in scene.boundary_lines():
        if kind == "h":
            zs.append(v)
        elif kind == "v":
            ys.append(v)
    sizes = [min(scene.width, scene.height)]
    for vals in (sorted(set(ys)), sorted(set(zs))):
        d = np.diff(vals)
        sizes += [float(x) for x in d if x > 1e-9]
    start, end = scene.band_ends
    for p in (start, end):
        if p is None:
            continue
        for kind, v in scene.boundary_lines():
            if kind == "h" and abs(p[1] - v) > 1e-9:
                sizes.append(abs(p[1] - v))
            elif kind == "v" and abs(p[0] - v) > 1e-9:
                sizes.append(abs(p[0] - v))
    return float(min(sizes))


def _depth_only(scene):
    return scene.pressure == "uniform" or len(scene.materials) == 1 or (
        scene.pressure == "equilibrated")


def _used_materials(scene):
    yy, zz = np.meshgrid(np.linspace(0, scene.width, 81), np.linspace(0, scene.height, 81))
    return np.unique(scene.material_index(yy.ravel(), zz.ravel()))


def _closed_form_band(scene):
    """The exact band where one exists (see the module docstring), else None."""
    from model.narrow_band import NarrowBand

    if len(_used_materials(scene)) != 1:
        return None, ""
    start, end = scene.band_ends
    if scene.cell == "open" and _depth_only(scene):
        path = np.array([[scene.split, 0.0], [scene.split, scene.height]])
        why = "one material, pressure a function of depth only: the vertical band is the least strength"
    elif scene.cell == "closed" and scene.pressure == "uniform":
        path = np.array([start, end], dtype=float)
        tol = 1e-9 * max(scene.width, scene.height)
        for wall, (axis, at) in {"left": (0, 0.0), "right": (0, scene.width), "bottom": (1, 0.0),
                                 "top": (1, scene.height)}.items():
            if np.all(np.abs(path[:, axis] - at) <= tol) and scene.wall_friction(wall) is None:
                return None, ""     # the chord runs on a wall that carries no band
        why = "one material, uniform pressure: the straight chord between the ends is the least strength"
    else:
        return None, ""
    # exact integral of mu p along the straight path (p is linear in z without screening)
    s = float(np.sum(scene.segment_strength(path[:-1], path[1:], gauss=3 if not scene.janssen else 12)))
    return NarrowBand(path=path, strength=s, grid_strength=s, resolution=0.0, stencil=0, scene=scene), why


def solve(scene: Scene, want: str, tolerance=None, *, seed=0, workers=None, progress=False) -> Solution:
    """The cheapest model that answers ``want`` for ``scene`` within ``tolerance``.

    Parameters
    ----------
    scene : Scene
    want : {"band", "critical", "field", "zone_width", "branch_fractions"}
    tolerance : float, optional
        ``"band"``: relative error of the strength (default 1e-4; at least 5e-5, the
        solver's measured accuracy); ``"critical"``: mm (default 0.05); the ensemble
        wants: a one-sigma budget for D (``"field"``, ``"zone_width"``) or for a fraction
        of bands (``"branch_fractions"``): the mesh scale's bias and the standard error
        together, hypot(bias, standard error) <= tolerance (default 0.02: paper
        resolution, 626 realizations; :func:`ensemble_plan`).
    seed, workers, progress
        Passed to the ensemble.

    Returns
    -------
    Solution

    Raises
    ------
    ValueError
        On an unknown ``want`` or a tolerance the models cannot reach (the message names
        the smallest one they can).
    SceneError
        If the scene does not have the geometry the question needs.
    """
    if want not in WANTS:
        raise ValueError(f"want must be one of {', '.join(WANTS)}, got {want!r}")
    if tolerance is not None and not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance)
                                      and tolerance > 0):
        raise ValueError(f"tolerance must be a positive number, got {tolerance!r}")
    t0 = time.perf_counter()
    if want == "band":
        method, result, choices = _solve_band(scene, 1e-4 if tolerance is None else float(tolerance))
    elif want == "critical":
        method, result, choices = _solve_critical(scene, 0.05 if tolerance is None else float(tolerance))
    else:
        method, result, choices = _solve_ensemble(scene, want, 0.02 if tolerance is None else float(tolerance),
                                                  seed=seed, workers=workers, progress=progress)
    return Solution(want=want, method=method, result=result, choices=tuple(choices),
                    seconds=time.perf_counter() - t0)


def band_plan(scene: Scene, tolerance=1e-4):
    """The narrow band :func:`solve` runs for ``want="band"`` at a relative ``tolerance``
    on the strength: (resolution mm, polish, expected relative error, :class:`Choice`
    list), from :data:`BAND_ERRORS` and the scene's smallest feature
    (:func:`feature_size`, a quarter of it at most).

    Raises
    ------
    ValueError
        If ``tolerance`` is below the narrow band's measured accuracy (5e-5)."""
    from model.narrow_band import default_resolution

    tol = float(tolerance)
    if tol < POLISHED_ERROR:
        raise ValueError(f"tolerance {tol:g} on the band strength is below the narrow band's measured accuracy "
                         f"({POLISHED_ERROR:g}, docs/auto-vs-fixed.md section 2); use tolerance >= {POLISHED_ERROR:g}")
    for lowest, h_max, polish, err in BAND_ERRORS:
        if tol >= lowest:
            break
    h0 = default_resolution(scene) if h_max is None else h_max
    h = min(h0, feature_size(scene) / 4)
    how = "polished" if polish else "grid alone"
    src = (f"default max(W, H)/160 = {default_resolution(scene):.3g} mm" if h_max is None
           else f"{h_max:g} mm for tolerance >= {lowest:g}")
    return h, polish, err, [
        Choice("model", "numerical narrow band", "no closed form is exact for this scene"),
        Choice("resolution", f"{h:.3g} mm", f"min({src}, smallest feature {feature_size(scene):.3g} mm / 4)"),
        Choice("polish", str(polish), f"strength within {err:g} relative ({how}, stencil 8; "
               "docs/auto-vs-fixed.md section 2)")]


def _solve_band(scene, tol):
    from model.narrow_band import narrow_band

    band, why = _closed_form_band(scene)
    if band is not None:
        return "closed-form", band, [Choice("model", "closed form", f"exact: {why}")]
    h, refine, _, choices = band_plan(scene, tol)
    return "narrow-band", narrow_band(scene, h, refine=refine), choices


def _solve_critical(scene, tol):
    from model.analytic import critical_thickness_closed
    from model.narrow_band import CriticalResult, critical_distance, critical_thickness

    if scene.cell == "closed" and scene.pressure == "uniform" and len(scene.materials) == 2:
        lo, hi = sorted(scene.materials, key=lambda m: m.mu)
        layers = scene.layers
        if (len(layers) >= 1 and layers[0].below is not None and layers[0].material == hi.name
                and all(getattr(layers[0], k) is None for k in ("above", "left_of", "right_of", "polygon"))
                and scene.band_start is None and scene.band_end is None and not scene.walls):
            v = critical_thickness_closed(scene.width, lo.mu, hi.mu)
            name = "W/2 sqrt((mu_h-mu_l)/(mu_h+mu_l)) (uniform p)"
            if hi.mu > lo.mu:
                res = CriticalResult(value=v, bracket=(v, v), closed_form=v, closed_form_name=name, evaluations=0)
            else:
                res = CriticalResult(value=None, bracket=(0.0, 0.0), closed_form=v, closed_form_name=name,
                                     evaluations=0, switch=False, reason="equal frictions: no switch")
            return "closed-form", res, [Choice("model", "closed form h_c",
                                               "exact: uniform pressure, the optimal bands are straight")]
    fn = critical_thickness if scene.cell == "closed" else critical_distance
    # the switch is decided by polished strengths; the grid need not resolve the bracket,
    # but a layer thinner than a few cells must be resolved
    h = min(0.5, feature_size(scene) / 4)
    res = fn(scene, tol=tol, resolution=h)
    return "narrow-band", res, [
        Choice("model", f"bisection ({fn.__name__})", "no closed form is exact for this scene"),
        Choice("tolerance", f"{tol:g} mm", f"final bracket width: the switch within {tol / 2:g} mm of its middle"),
        Choice("resolution", f"{h:.3g} mm, polished", "min(0.5 mm, smallest feature / 4); the switch is decided by "
               "polished strengths (within 1e-5 relative at <= 0.5 mm, docs/narrow-band-speed-accuracy.md)")]


def ensemble_plan(scene: Scene, want: str, tolerance=0.02):
    """The ensemble :func:`solve` runs for an ensemble ``want`` within ``tolerance`` on D
    (or on a fraction of bands): the keyword arguments of
    :func:`model.montecarlo.ensemble.run` (``n``, ``scale``, ``grid``, ``mesh_policy``)
    and the :class:`Choice` list, each with its expected error.

    The error budget: the mesh scale's bias b (:data:`SCALE_BIAS`; the coarsest scale
    with b <= tolerance / sqrt(2)), the standard error 0.5 / sqrt(n - 1) <= sqrt(tol^2 -
    b^2) (worst case D = 1/2), and an output cell dx whose averaging bias 0.02 (dx / w)^2
    (:data:`CELL_AVERAGE`, w the largest grain, the narrowest a zone gets) is at most a
    quarter of the tolerance, between 0.05 mm and min(0.5 mm, smallest feature / 8).

    Raises
    ------
    ValueError
        If the tolerance needs more than 200000 realizations (naming the smallest
        tolerance that does not)."""
    tol = float(tolerance)
    scale = max(s for s, b in SCALE_BIAS.items() if b <= tol / math.sqrt(2))
    bias = SCALE_BIAS[scale]
    sem = math.sqrt(tol ** 2 - bias ** 2)
    # D_sem = sqrt(D (1 - D) / (N - 1)) <= 0.5 / sqrt(N - 1); a fraction likewise
    n = int(math.ceil(0.25 / sem ** 2)) + 1
    if n > 200_000:
        raise ValueError(f"tolerance {tol:g} needs {n} realizations; use tolerance >= {math.sqrt(0.25 / 2e5):.2g}")
    w = max(m.grain for m in scene.materials if m.grain is not None) if any(
        m.grain is not None for m in scene.materials) else 0.5
    grid_cap = min(0.5, feature_size(scene) / 8)
    grid = float(min(grid_cap, max(0.05, w * math.sqrt(tol / (4 * CELL_AVERAGE)))))
    grid = float(f"{grid:.3g}")
    what = "D" if want != "branch_fractions" else "a fraction of bands"
    kw = {"n": n, "scale": float(scale), "grid": grid, "mesh_policy": "pool:10"}
    return kw, [
        Choice("model", "Monte Carlo ensemble", f"{want} needs the fluctuating narrow band"),
        Choice("mesh scale", f"{scale:g}" + (" (paper resolution)" if scale == 1 else ""),
               f"bias of {what} <= {bias:g} against scale 1 (docs/physics-paper-resolution.md section 1)"),
        Choice("realizations", str(n), f"standard error of {what} <= {0.5 / math.sqrt(n - 1):.3g} "
               f"(0.5/sqrt(n - 1); with the bias within {tol:g})"),
        Choice("mesh policy", "pool:10", "a fixed mesh biases D beyond D_sem (docs/speed-accuracy.md)"),
        Choice("grid", f"{grid:.3g} mm", f"cell averaging biases D by <= 0.02 (dx/w)^2 = "
               f"{CELL_AVERAGE * (grid / w) ** 2:.2g} (w = {w:g} mm, the largest grain); "
               f"at most min(0.5 mm, smallest feature/8 = {feature_size(scene) / 8:.3g} mm)")]


def _solve_ensemble(scene, want, tol, *, seed, workers, progress):
    from model.montecarlo.ensemble import run

    kw, choices = ensemble_plan(scene, want, tol)
    n = kw.pop("n")
    res = run(scene, n, seed=seed, workers=workers, progress=progress, **kw)
    return "ensemble", res, choices
