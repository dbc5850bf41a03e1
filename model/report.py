"""Figures and files of the model side: the narrow band of one scene and of the paper's
scenes, and the Monte Carlo ensemble's field, bands and figures.

Used by ``pipelines/simulate.py`` (``--method narrow-band`` and ``--method ensemble``)
and by the demo.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from granmri.fields import draw_interfaces
from granmri.report import atomic_write, save_figure, write_json, write_text
from model.analytic import critical_angle
from model.narrow_band import NarrowBand, critical_distance, critical_thickness, narrow_band
from model.scene import Scene, load_scene

if TYPE_CHECKING:
    from model.montecarlo.calibrate import Calibration

__all__ = ["strength_units", "plot_band", "narrow_band_report", "auto_report", "paper_bands", "paper_figures",
           "paper_cache_files",
           "PaperFigures", "plot_bands", "plot_ensemble",
           "ensemble_report", "FitReport", "plot_fit_band", "write_fit_report"]


def plot_band(scene: Scene, band, ax=None, *, title=None):
    """Draw the scene's materials (shaded by friction) and the band over them.

    Parameters
    ----------
    scene : Scene
    band : NarrowBand or (N, 2) array of (y, z) mm
    ax : matplotlib.axes.Axes, optional
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 4.5))
    path = getattr(band, "path", band)
    yy = np.linspace(0, scene.width, 300)
    zz = np.linspace(0, scene.height, 300)
    Y, Z = np.meshgrid(yy, zz)
    idx = scene.material_index(Y.ravel(), Z.ravel())
    mu = scene.mu_values[idx].reshape(Y.shape)
    ax.pcolormesh(Y, Z, mu, shading="auto", cmap="Greys", vmin=0.0, vmax=1.2 * scene.mu_values.max())
    draw_interfaces(ax, scene, color="0.3")
    ax.plot(path[:, 0], path[:, 1], "-", color="crimson", lw=2, label="band")
    start, end = scene.band_ends
    ax.plot(*start, "o", color="crimson")
    if end is not None:
        ax.plot(*end, "o", color="crimson")
    for k, m in enumerate(scene.materials):
        sel = idx == k
        if sel.any():
            yc, zc = np.median(Y.ravel()[sel]), np.median(Z.ravel()[sel])
            ax.text(yc, zc, f"{m.name}\nmu={m.mu:.3g}", ha="center", va="center", fontsize=7, color="k",
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.8))
    ax.set_xlim(0, scene.width)
    ax.set_ylim(0, scene.height)
    ax.set_aspect("equal")
    ax.set_xlabel("y (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_title(title or scene.name, fontsize=9)
    return ax


def narrow_band_report(scene: Scene, out, *, resolution=None, band=None, choices=()) -> str:
    """Solve the narrow band for ``scene`` (or take ``band``, a solved
    :class:`~model.narrow_band.NarrowBand`) and write ``band.csv`` (y, z mm), ``band.json``
    (strength, resolution, length per material, and the ``choices`` of
    :func:`model.solve.solve` if given) and ``band.png`` to ``out``.

    Returns
    -------
    str
        A one-line summary.
    """
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if band is None:
        band = narrow_band(scene, resolution)
    df = pd.DataFrame({"y": band.path[:, 0], "z": band.path[:, 1]})
    atomic_write(out / "band.csv", lambda tmp: df.to_csv(tmp, index=False, float_format="%.6f"))
    info = {
        "scene": scene.name,
        "strength": band.strength,
        "strength_units": strength_units(scene, long=True),
        "grid_strength": band.grid_strength,
        "resolution_mm": band.resolution,
        "stencil": band.stencil,
        "length_mm": band.length,
        "length_in_mm": {m: band.length_in(m) for m in scene.material_names},
        "end": list(map(float, band.path[-1])),
        "scene_dict": scene.to_dict(),
    }
    if choices:
        info["choices"] = [vars(c) for c in choices]
    write_json(out / "band.json", info)
    fig, ax = plt.subplots(figsize=(5.5, 5))
    plot_band(scene, band, ax, title=f"{scene.name}: strength S = {band.strength:.4g} {strength_units(scene)}")
    save_figure(fig, out / "band.png", dpi=130)
    lens = ", ".join(f"{m} {v:.1f} mm" for m, v in info["length_in_mm"].items())
    return (f"{scene.name}: band strength S = {band.strength:.6g} {strength_units(scene)} (grid "
            f"{band.grid_strength:.6g}, resolution {band.resolution:.3g} mm), ends at ({band.path[-1, 0]:.2f}, "
            f"{band.path[-1, 1]:.2f}) mm; length in {lens}; band.csv, band.json, band.png")


def strength_units(scene, long=False) -> str:
    """Units of a band strength S = integral of mu p dl in ``scene``: with hydrostatic
    pressure p is the pressure divided by g, in (g/cm^3) mm (top load plus the weight of
    the column above), so S is in (g/cm^3) mm^2; with uniform pressure p = 1 and S is in
    mm.  Only ratios of strengths matter.  ``long`` adds the definition."""
    if scene.pressure == "uniform":
        return "mm: integral of mu dl, uniform pressure p = 1" if long else "mm"
    return ("(g/cm^3) mm^2: integral of mu p dl, p = pressure / g in (g/cm^3) mm" if long
            else "(g/cm^3) mm^2")

PAPER_CLOSED = ("closed_h05", "closed_h08", "closed_h10", "closed_h11", "closed_h125", "closed_h14")
PAPER_OPEN = ("open_y030", "open_y066", "open_y094")
PAPER_OTHER = ("refraction_tilted", "gedanken_reflection", "split_glass", "split_corundum")


@dataclass(frozen=True)
class PaperFigures:
    """What :func:`paper_figures` wrote: the critical geometries of ``critical.json``.

    Attributes
    ----------
    mu_low, mu_high : float
        The paper's frictions.
    critical_angle_deg : float
        arcsin(mu_low / mu_high), degrees.
    critical : pandas.DataFrame
        One row per geometry (index ``key``: ``closed_uniform``, ``closed_hydrostatic``,
        ``open_equilibrated``, ``open_per_column``) with ``pressure``, ``numerical_mm``
        (NaN without a switch), ``switch``, ``bracket_lo_mm``, ``bracket_hi_mm``,
        ``closed_form_mm`` (NaN where no formula applies), ``closed_form``,
        ``evaluations``.
    """

    mu_low: float
    mu_high: float
    critical_angle_deg: float
    critical: pd.DataFrame


def _cached(cache, what, doc, compute):
    """``compute()`` kept in the model cache folder ``cache`` (None: not kept) under a key of
    ``what``, ``doc`` (JSON-able: scene, settings) and the model's code version
    (:func:`model.series_fit.cached_json`)."""
    from model.series_fit import cached_json

    return cached_json(cache, _cache_key(what, doc), compute)[0]


def _cache_key(what, doc):
    import hashlib
    import json

    from model.series_fit import code_version

    key = json.dumps({**doc, "code": code_version()}, sort_keys=True, default=str)
    return f"{what}-{hashlib.sha256(key.encode()).hexdigest()[:24]}"


def _critical_jobs():
    """The critical geometries of :func:`paper_figures`: (key, scene, bisection)."""
    closed = load_scene("closed_h10")
    opened = load_scene("open_y066")            # pressure = "equilibrated" (the estimate's assumption)
    return [
        ("closed_uniform", closed.replace(pressure="uniform", load=0.0), critical_thickness),
        ("closed_hydrostatic", closed, critical_thickness),
        ("open_equilibrated", opened.replace(pressure="equilibrated"), critical_distance),
        ("open_per_column", opened.replace(pressure="hydrostatic"), critical_distance),
    ]


def paper_cache_files(cache, *, resolution=None, critical_resolution=0.5) -> list:
    """The files :func:`paper_figures` keeps in the model cache folder ``cache`` for the
    current code (its bands and critical geometries): a test checks the committed cache
    holds them, so that the demo does not recompute them."""
    out = [Path(cache) / f"{_cache_key(f'band-paper-{n}', {'scene': load_scene(n).to_dict(), 'resolution': resolution})}.json"
           for n in PAPER_CLOSED + PAPER_OPEN + PAPER_OTHER]
    out += [Path(cache) / f"{_cache_key(f'critical-paper-{k}', {'scene': sc.to_dict(), 'function': fn.__name__, 'resolution': critical_resolution})}.json"
            for k, sc, fn in _critical_jobs()]
    return out


def _band_cached(sc, resolution, cache) -> NarrowBand:
    def compute():
        b = narrow_band(sc, resolution)
        return {"path": b.path.tolist(), "strength": float(b.strength), "grid_strength": float(b.grid_strength),
                "resolution": float(b.resolution), "stencil": int(b.stencil)}

    d = _cached(cache, f"band-paper-{sc.name}", {"scene": sc.to_dict(), "resolution": resolution}, compute)
    return NarrowBand(np.asarray(d["path"], float), d["strength"], d["grid_strength"], d["resolution"],
                      d["stencil"], sc)


def paper_bands(path, *, names=None, resolution=None, cache=None, progress=False):
    """The figure ``bands.png`` of :func:`paper_figures`: the least-strength band of each
    scene of ``names`` (default: every shipped paper scene), written to ``path``; the
    bands kept in the model cache folder ``cache`` when given (:func:`paper_figures`)."""
    import matplotlib.pyplot as plt
    from tqdm import tqdm

    names = names or (PAPER_CLOSED + PAPER_OPEN + PAPER_OTHER)
    nc = min(5, len(names))
    nr = int(math.ceil(len(names) / nc))
    fig, axes = plt.subplots(nr, nc, figsize=(4 * nc, 4 * nr + 0.6), squeeze=False)
    for ax, name in zip(axes.ravel(), tqdm(names, desc="narrow bands", disable=not progress)):
        sc = load_scene(name)
        band = _band_cached(sc, resolution, cache)
        plot_band(sc, band, ax, title=f"{name}\nS = {band.strength:.4g} {strength_units(sc)}")
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.suptitle("Narrow-band model: least-strength band (red) of each paper scene; grey shade: friction mu, "
                 "dark lines: interfaces;\nS = integral of mu p dl along the band, p = pressure / g "
                 "(top load + weight above)")
    fig.tight_layout()
    return save_figure(fig, path, dpi=130)


def paper_figures(out, *, resolution=None, critical_resolution=0.5, cache=None, progress=False) -> PaperFigures:
    """The narrow-band model on the paper's scenes.

    Writes ``bands.png`` (every shipped paper scene with its band), ``critical.json``
    and ``critical.md`` (critical angle, closed-cell critical thickness and open-cell
    critical distance: closed forms beside the numerical bisection for the pressure model
    each formula assumes; the open cell's per-column hydrostatic pressure, another model,
    in a row of its own without a closed form) into ``out``; ``progress`` shows tqdm
    bars (default False).  ``cache`` (a folder, or None): the bands and the bisections are
    kept there as ``band-paper-SCENE-HASH.json`` and ``critical-paper-KEY-HASH.json``,
    keyed like the series' model cache by the scene, the grid and the code
    (:func:`model.series_fit.cached_json`, :func:`model.series_fit.code_version`), so the
    demo reads them from its committed cache (they are nearly all of its narrow band's
    time: about 30 s of CPU for the bands, 50 s for the bisections).

    Returns
    -------
    PaperFigures
    """
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paper_bands(out / "bands.png", resolution=resolution, cache=cache, progress=progress)

    jobs = _critical_jobs()
    closed, opened = jobs[1][1], jobs[2][1].replace(pressure="equilibrated")
    mu_l, mu_h = sorted(closed.mu_values)
    crit_deg = math.degrees(critical_angle(mu_l, mu_h))
    rows = []
    def bisect(sc, fn):
        r = fn(sc, resolution=critical_resolution)
        return {"numerical_mm": None if r.value is None else float(r.value), "switch": bool(r.switch),
                "bracket_lo_mm": float(r.bracket[0]), "bracket_hi_mm": float(r.bracket[1]),
                "closed_form_mm": None if r.closed_form is None else float(r.closed_form),
                "closed_form": r.closed_form_name, "evaluations": int(r.evaluations)}

    for key, sc, fn in tqdm(jobs, desc="critical geometries", disable=not progress):
        r = _cached(cache, f"critical-paper-{key}", {"scene": sc.to_dict(), "function": fn.__name__,
                                                      "resolution": critical_resolution},
                    lambda sc=sc, fn=fn: bisect(sc, fn))
        rows.append({"key": key, "pressure": sc.pressure,
                     "numerical_mm": np.nan if r["numerical_mm"] is None else r["numerical_mm"], "switch": r["switch"],
                     "bracket_lo_mm": r["bracket_lo_mm"], "bracket_hi_mm": r["bracket_hi_mm"],
                     "closed_form_mm": np.nan if r["closed_form_mm"] is None else r["closed_form_mm"],
                     "closed_form": r["closed_form"], "evaluations": r["evaluations"]})
    tab = pd.DataFrame(rows).set_index("key")
    res = PaperFigures(mu_low=float(mu_l), mu_high=float(mu_h), critical_angle_deg=crit_deg, critical=tab)
    write_json(out / "critical.json", {
        "mu_low": res.mu_low, "mu_high": res.mu_high, "critical_angle_deg": crit_deg,
        **{k: {"pressure": row["pressure"], "switch": bool(row["switch"]),
               "numerical_mm": None if not row["switch"] else float(row["numerical_mm"]),
               "bracket_mm": [float(row["bracket_lo_mm"]), float(row["bracket_hi_mm"])],
               "closed_form_mm": None if np.isnan(row["closed_form_mm"]) else float(row["closed_form_mm"]),
               "closed_form": row["closed_form"], "evaluations": int(row["evaluations"])}
           for k, row in tab.iterrows()}})

    def num(key):
        row = tab.loc[key]
        return f"{row['numerical_mm']:.2f}" if row["switch"] else "no switch"

    cf_open = tab.loc["open_equilibrated", "closed_form_mm"]
    lines = [
        "# Narrow-band model: critical geometries",
        "",
        f"mu_low = {mu_l}, mu_high = {mu_h} (ratio {mu_h / mu_l:.4f}); critical angle "
        f"{crit_deg:.2f} deg. Numerical values by bisection on the band's switch "
        f"(grid {critical_resolution} mm, polished), to 0.05 mm. Each closed form stands beside "
        "the numerical value for the pressure model it assumes.",
        "",
        "| geometry | pressure | closed form (mm) | numerical (mm) |",
        "|---|---|---|---|",
        f"| closed cell W = {closed.width:g} mm: h_c | uniform | "
        f"{tab.loc['closed_uniform', 'closed_form_mm']:.2f} | {num('closed_uniform')} |",
        f"| closed cell, load {closed.load:g}x, densities "
        f"{'/'.join(f'{m.density:g}' for m in closed.materials)}: h_c | hydrostatic (per column = "
        f"equilibrated for horizontal layers) | (paper: about 13) | {num('closed_hydrostatic')} |",
        f"| open cell H = {opened.height:g} mm, free surface: y_c | equilibrated (linear in depth, "
        f"the estimate's assumption; the shipped open scenes) | {cf_open:.2f} (straight segments) | "
        f"{num('open_equilibrated')} |",
        "",
        "Another pressure model, no closed form (the paper's estimate does not apply to it):",
        "",
        "| geometry | pressure | numerical (mm) |",
        "|---|---|---|",
        f"| open cell, densities {'/'.join(f'{m.density:g}' for m in opened.materials)}: y_c | "
        f"hydrostatic per column (p jumps by the density ratio at the interface) | {num('open_per_column')} |",
        "",
        "The open-cell estimate assumes straight band segments; the numerical optimum is "
        "curved, so it is reported beside the estimate, not replaced by it. With the per-column "
        "pressure the glass column is lighter, so the band meets the interface below the critical "
        "angle and y_c moves further out; that number is a different model, not a correction of "
        "the estimate.",
        "",
    ]
    write_text(out / "critical.md", "\n".join(lines))
    return res


# ------------------------------------------------------------------ Monte Carlo ensemble
def plot_bands(scene, path, *, seed=0, mesh_policy="fixed", scale=1.0, n_bands=4, window=None):
    """Figure in the style of the paper's Fig. 4: a few single-realization bands over the
    scene (left) and over the mesh in a window around the band's start (right), written
    to the PNG file ``path``; returns ``path``.

    Parameters
    ----------
    window : (y0, y1, z0, z1), optional
        Zoom window, mm (default: 8 mm wide around the band start).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from model.montecarlo.band import realization_R, weakest_band
    from model.montecarlo.ensemble import mesh_for, mesh_index

    W, H = scene.width, scene.height
    start, _ = scene.band_ends
    if window is None:
        w = min(3.0 * scale, W, H)
        y0 = float(np.clip(start[0] - w / 2, 0, W - w))
        z0 = float(np.clip(start[1] - w / 2, 0, H - w))
        window = (y0, y0 + w, z0, z0 + w)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.2))
    colors = plt.cm.tab10(np.arange(n_bands) % 10)
    mesh0 = None
    built = {}
    for i in range(n_bands):
        mid = mesh_index(mesh_policy, i)
        if mid not in built:
            built[mid] = mesh_for(scene, seed, mesh_policy, i, scale=scale)
        mesh = built[mid]
        mesh0 = mesh0 or mesh
        band = weakest_band(mesh, realization_R(mesh, seed, i))
        for ax in axes:
            ax.plot(band.path[:, 0], band.path[:, 1], color=colors[i], lw=1.4,
                    label=f"realization {i}")
    ax = axes[0]
    draw_interfaces(ax, scene, color="k", linestyles="dashed")
    ax.set_xlim(0, W)
    ax.set_ylim(0, H)
    ax.set_title(f"{scene.name}: {n_bands} weakest bands\n({mesh0.n_nodes} nodes, scale {scale:g}; dashed: interfaces)")
    ax.legend(loc="upper left", fontsize=8)
    ax = axes[1]
    p = mesh0.points
    y0, y1, z0, z1 = window
    inwin = lambda q: (q[:, 0] >= y0) & (q[:, 0] <= y1) & (q[:, 1] >= z0) & (q[:, 1] <= z1)  # noqa: E731
    sel = inwin(p[mesh0.edges[:, 0]]) | inwin(p[mesh0.edges[:, 1]])
    fin = np.isfinite(mesh0.base_strength)
    segs = p[mesh0.edges[sel & fin]]
    ax.add_collection(LineCollection(segs, colors="0.6", linewidths=0.4))
    wall = p[mesh0.edges[sel & ~fin]]
    if len(wall):
        ax.add_collection(LineCollection(wall, colors="r", linewidths=0.8, label="wall bonds (no band)"))
    draw_interfaces(ax, scene, (y0, y1), (z0, z1), color="k", linestyles="dashed")
    ax.set_xlim(y0, y1)
    ax.set_ylim(z0, z1)
    if len(wall):
        ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"mesh of realization 0 (mesh policy {mesh_policy})\nnear the band start; dashed: interfaces")
    for a in axes:
        a.set_aspect("equal")
        a.set_xlabel("y (mm)")
        a.set_ylabel("z (mm)")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_ensemble(scene, ds, path):
    """D(y, z) with the interfaces and the band density side by side, written to the PNG
    file ``path``; returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from granmri.fields import plot_field

    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    N = int(ds.attrs.get("n_realizations", ds["count"].max()))
    plot_field(ds, axes[0], scene, title=f"{scene.name}: D, {N} realizations\n"
               f"(max D_sem {float(ds['D_sem'].max()):.3f}; white lines: interfaces)")
    bd = ds["band_density"].values
    vmax = float(np.quantile(bd[bd > 0], 0.99)) if np.any(bd > 0) else 1.0
    plot_field(ds, axes[1], scene, var="band_density", cmap="magma", vmin=0, vmax=vmax,
               title="band density (fraction of bands crossing a cell)\n"
                     "colour scale to its 99th percentile; arrow: higher values")
    fig.tight_layout()
    return save_figure(fig, path)


def ensemble_report(scene, out, n, *, seed=0, mesh_policy="fixed", grid=0.25, scale=1.0,
                    target_sem=None, workers=None, client=None, checkpoint=None, progress=False, csv=False):
    """Run an ensemble and write ``field.nc``, ``bands.csv`` (one row per realization;
    ``strength`` is sum l mu p R over the band's bonds with R uniform in (0, 1), in the
    units of :func:`strength_units` but on a lower scale than the narrow band's S, since
    the weakest band runs through weak bonds), ``ensemble.png`` (D and band density),
    ``bands.png`` (single bands over the mesh) and, with ``csv``, ``field.csv``
    (:func:`granmri.fields.save_field_csv`) into the folder ``out``; returns a one-line
    summary.  The other parameters are those of :func:`model.montecarlo.ensemble.run`."""
    import time

    from granmri.fields import save_field, save_field_csv
    from model.montecarlo.ensemble import run

    out = Path(out)
    t0 = time.perf_counter()
    res = run(scene, n, seed=seed, mesh_policy=mesh_policy, grid=grid, scale=scale,
              target_sem=target_sem, workers=workers, client=client, checkpoint=checkpoint,
              progress=progress)
    dt = time.perf_counter() - t0
    save_field(res.field, out / "field.nc")
    if csv:
        save_field_csv(res.field, out / "field.csv")
    df = pd.DataFrame({"realization": np.arange(res.n), "strength": res.strength,
                       "z_max_mm": res.z_max, "y_end_mm": res.y_end, "z_end_mm": res.z_end,
                       "length_mm": res.length})
    atomic_write(out / "bands.csv", lambda tmp: df.to_csv(tmp, index=False))
    plot_ensemble(scene, res.field, out / "ensemble.png")
    plot_bands(scene, out / "bands.png", seed=seed, mesh_policy=mesh_policy, scale=scale)
    files = "field.nc, " + ("field.csv, " if csv else "") + "bands.csv, ensemble.png, bands.png"
    return (f"{scene.name}: {res.n} realizations in {dt:.1f} s, max D_sem "
            f"{float(res.field['D_sem'].max()):.4f}; {files}")


def auto_report(scene, out, want, tolerance=None, *, seed=0, workers=None, progress=False) -> str:
    """:func:`model.solve.solve` for ``want`` and write its result into ``out``: the band
    files of :func:`narrow_band_report` (``"band"``), ``critical.json`` (``"critical"``) or
    the ensemble files of :func:`ensemble_report` (the ensemble wants), each with
    ``choices.json``: every choice and its expected error.  Returns a one-line summary."""
    from model.solve import Choice, ensemble_plan, solve

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if want in ("field", "zone_width", "branch_fractions"):
        kw, choices = ensemble_plan(scene, want, 0.02 if tolerance is None else tolerance)
        n = kw.pop("n")
        line = ensemble_report(scene, out, n, seed=seed, workers=workers, progress=progress, **kw)
        method = "ensemble"
    else:
        sol = solve(scene, want, tolerance, seed=seed, workers=workers, progress=progress)
        choices, method = list(sol.choices), sol.method
        if want == "band":
            line = narrow_band_report(scene, out, band=sol.result, choices=choices)
        else:
            r = sol.result
            write_json(out / "critical.json", {
                "scene": scene.name, "method": method, "switch": bool(r.switch),
                "value_mm": r.value, "bracket_mm": list(map(float, r.bracket)), "closed_form_mm": r.closed_form,
                "closed_form": r.closed_form_name, "reason": r.reason, "evaluations": r.evaluations})
            val = f"{r.value:.3f} mm" if r.switch else f"no switch ({r.reason})"
            line = f"{scene.name}: critical {'thickness' if scene.cell == 'closed' else 'distance'} {val}; wrote critical.json"
    choices = [c if isinstance(c, Choice) else Choice(**c) for c in choices]
    write_json(out / "choices.json", {"want": want, "tolerance": tolerance, "method": method,
                                      "choices": [vars(c) for c in choices]})
    return f"auto ({method}): {line}; choices in choices.json"


# ------------------------------------------------------------------ experiment beside model
@dataclass(frozen=True, eq=False)
class FitReport:
    """What :func:`write_fit_report` wrote: the comparison numbers of
    :func:`granmri.compare.write_comparison`, the narrow band, the calibration (or None)
    and the ``report.json`` document."""

    comparison: dict
    band: NarrowBand
    calibration: Calibration | None
    report: dict


def plot_fit_band(measured, scene, band, model, path):
    """The measured field with the narrow band and the model's D = 1/2 contour drawn over
    it, written to the PNG file ``path``; returns ``path``."""
    import matplotlib.pyplot as plt

    from granmri.fields import plot_field

    fig, ax = plt.subplots(figsize=(6.5, 5))
    plot_field(measured, ax=ax, scene=scene, title=f"measured D(y, z), {scene.name}\n(white lines: interfaces)")
    ax.plot(band.path[:, 0], band.path[:, 1], "-", color="crimson", lw=1.8, label="narrow band")
    ax.contour(model["y"].values, model["z"].values, model["D"].values, levels=[0.5], colors="orange",
               linewidths=1.2, linestyles="--")
    ax.plot([], [], "--", color="orange", label="Monte Carlo D = 1/2")  # legend entry of the contour
    ax.set_xlim(0, scene.width)
    ax.set_ylim(0, scene.height)
    ax.legend(loc="upper left", fontsize=8)
    return save_figure(fig, path)


def _write_calibration(cal, scene, out):
    """The a/d calibration of :func:`write_fit_report` in ``summary.md`` (a section added)
    and in ``calibration.png``."""
    import matplotlib.pyplot as plt

    from model.html import format_value
    from model.series_report import plot_calibration

    sv = scene.material(cal.material).a_over_d
    lines = ["", f"## a/d calibration of {cal.material}", "",
             "| quantity | value |", "|---|---|",
             f"| a/d fitted | **{format_value(cal.a_over_d, cal.a_over_d_err)}** (scene: {sv:g}) |",
             f"| measured zone width (rows z {cal.z_range[0]:.1f}-{cal.z_range[1]:.1f} mm) | "
             f"{format_value(cal.width_measured, cal.width_measured_err)} mm |",
             f"| width ~ (a/d)^k of the trials | k = {cal.exponent:.3f} |", "",
             "| trial a/d | simulated width (mm) |", "|---|---|"]
    lines += [f"| {r.a_over_d:.4g} | {format_value(r.width, r.width_err)} |" for r in cal.trials.itertuples()]
    lines += ["", "Figure: `calibration.png`.", ""]
    path = Path(out) / "summary.md"
    write_text(path, path.read_text() + "\n".join(lines))
    fig, ax = plt.subplots(figsize=(6, 4.4))
    plot_calibration(ax, material=cal.material, a_over_d=cal.a_over_d, a_over_d_err=cal.a_over_d_err,
                     trials=cal.trials.to_dict("records"), exponent=cal.exponent, width=cal.width_measured,
                     width_err=cal.width_measured_err, scene_value=sv)
    fig.tight_layout()
    save_figure(fig, Path(out) / "calibration.png")


def write_fit_report(measured, scene, out, *, model=None, n=1000, seed=0, scale=1.0, calibrate=None, csv=False,
                     field_name="field", model_name=None, progress=False) -> FitReport:
    """A measured field beside the model of its scene, written into the folder ``out``
    (what ``fit_report.py`` writes).

    Files: ``model_field.nc`` (and ``.csv`` with ``csv``; only when ``model`` is None: the
    Monte Carlo ensemble of ``n`` realizations, ``seed``, mesh ``scale``, is run),
    ``comparison.png``, ``comparison.json``, ``summary.md``, ``summary.png``
    (:func:`granmri.compare.write_comparison`), ``band.png`` (:func:`plot_fit_band`) and
    ``report.json`` (comparison, narrow band with its strength units, model, and the a/d
    calibration of the material ``calibrate`` if given: then also a section of
    ``summary.md`` and ``calibration.png``, the trials' widths against a/d).

    Returns
    -------
    FitReport
    """
    from granmri.compare import write_comparison
    from granmri.fields import save_field, save_field_csv
    from model.montecarlo.calibrate import calibrate_a_over_d

    out = Path(out)
    if model is None:
        from model.montecarlo.ensemble import simulate

        model = simulate(scene, n, seed=seed, scale=scale, progress=progress)
        save_field(model, out / "model_field.nc")
        if csv:
            save_field_csv(model, out / "model_field.csv")
    band = narrow_band(scene)
    name = Path(field_name).name
    cmp = write_comparison(measured, model, out, scene=scene, dataset=name, reference_name=f"model ({scene.name})",
                           title=f"{name} beside the model of {scene.name}")
    plot_fit_band(measured, scene, band, model, out / "band.png")
    report = {"field": str(field_name), "scene": scene.to_dict(), "comparison": cmp,
              "narrow_band": {"strength": band.strength, "strength_units": strength_units(scene, long=True),
                              "end": band.path[-1].tolist(),
                              "length_in_mm": {m: band.length_in(m) for m in scene.material_names}},
              "model": model_name if model_name else {"n": n, "seed": seed, "scale": scale}}
    cal = None
    if calibrate:
        cal = calibrate_a_over_d(measured, scene, material=calibrate, seed=seed)
        report["calibration"] = {"material": cal.material, "a_over_d": cal.a_over_d,
                                 "a_over_d_err": cal.a_over_d_err, "width_measured_mm": cal.width_measured,
                                 "width_measured_err_mm": cal.width_measured_err, "exponent": cal.exponent,
                                 "trials": cal.trials.to_dict("records"),
                                 "scene_a_over_d": scene.material(cal.material).a_over_d}
        _write_calibration(cal, scene, out)
    write_json(out / "report.json", report)
    return FitReport(comparison=cmp, band=band, calibration=cal, report=report)
