"""Figures and files of the model side: the narrow band of one scene and of the paper's
scenes, and the Monte Carlo ensemble's field, bands and figures.

Used by ``pipelines/simulate.py`` (``--method narrow-band`` and ``--method ensemble``)
and by the demo.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from granmri.fields import draw_interfaces
from granmri.report import atomic_write, save_figure, write_json, write_text
from model.analytic import critical_angle
from model.narrow_band import critical_distance, critical_thickness, narrow_band
from model.scene import Scene, load_scene

__all__ = ["strength_units", "plot_band", "narrow_band_report", "paper_bands", "paper_figures", "plot_bands",
           "plot_ensemble",
           "ensemble_report"]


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


def narrow_band_report(scene: Scene, out, *, resolution=None) -> str:
    """Solve the narrow band for ``scene`` and write ``band.csv`` (y, z mm), ``band.json``
    (strength, resolution, length per material) and ``band.png`` to ``out``.

    Returns
    -------
    str
        A one-line summary.
    """
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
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


def _equal_density(scene):
    d = scene.to_dict()
    rho = max(m["density"] for m in d["materials"].values())
    for m in d["materials"].values():
        m["density"] = rho
    return Scene.from_dict(d)


def paper_bands(path, *, names=None, resolution=None, progress=False):
    """The figure ``bands.png`` of :func:`paper_figures`: the least-strength band of each
    scene of ``names`` (default: every shipped paper scene), written to ``path``."""
    import matplotlib.pyplot as plt
    from tqdm import tqdm

    names = names or (PAPER_CLOSED + PAPER_OPEN + PAPER_OTHER)
    nc = min(5, len(names))
    nr = int(math.ceil(len(names) / nc))
    fig, axes = plt.subplots(nr, nc, figsize=(4 * nc, 4 * nr + 0.6), squeeze=False)
    for ax, name in zip(axes.ravel(), tqdm(names, desc="narrow bands", disable=not progress)):
        sc = load_scene(name)
        band = narrow_band(sc, resolution)
        plot_band(sc, band, ax, title=f"{name}\nS = {band.strength:.4g} {strength_units(sc)}")
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.suptitle("Narrow-band model: least-strength band (red) of each paper scene; grey shade: friction mu, "
                 "dark lines: interfaces;\nS = integral of mu p dl along the band, p = pressure / g "
                 "(top load + weight above)")
    fig.tight_layout()
    return save_figure(fig, path, dpi=130)


def paper_figures(out, *, resolution=None, critical_resolution=0.5, progress=False) -> dict:
    """The narrow-band model on the paper's scenes.

    Writes ``bands.png`` (every shipped paper scene with its band), ``critical.json``
    and ``critical.md`` (critical angle, closed-cell critical thickness and open-cell
    critical distance: closed forms beside the numerical bisection, for uniform and
    hydrostatic pressure) into ``out``; ``progress`` shows tqdm bars (default False).

    Returns
    -------
    dict
        The critical values written to ``critical.json``.
    """
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paper_bands(out / "bands.png", resolution=resolution, progress=progress)

    closed = load_scene("closed_h10")
    opened = load_scene("open_y066")
    mu_l, mu_h = sorted(closed.mu_values)
    res = {"mu_low": mu_l, "mu_high": mu_h,
           "critical_angle_deg": math.degrees(critical_angle(mu_l, mu_h))}
    jobs = [
        ("closed_uniform", lambda: critical_thickness(closed.replace(pressure="uniform", load=0.0),
                                                      resolution=critical_resolution)),
        ("closed_hydrostatic", lambda: critical_thickness(closed, resolution=critical_resolution)),
        ("open_hydrostatic", lambda: critical_distance(opened, resolution=critical_resolution)),
        ("open_equal_density", lambda: critical_distance(_equal_density(opened),
                                                         resolution=critical_resolution)),
    ]
    for key, job in tqdm(jobs, desc="critical geometries", disable=not progress):
        r = job()
        res[key] = {"numerical_mm": r.value, "bracket_mm": list(r.bracket),
                    "closed_form_mm": r.closed_form, "closed_form": r.closed_form_name,
                    "evaluations": r.evaluations}
    write_json(out / "critical.json", res)
    lines = [
        "# Narrow-band model: critical geometries",
        "",
        f"mu_low = {mu_l}, mu_high = {mu_h} (ratio {mu_h / mu_l:.4f}); critical angle "
        f"{res['critical_angle_deg']:.2f} deg. Numerical values by bisection on the band's switch "
        f"(grid {critical_resolution} mm, polished), to 0.05 mm.",
        "",
        "| geometry | closed form (mm) | numerical (mm) |",
        "|---|---|---|",
        f"| closed cell W = {closed.width:g} mm, uniform pressure: h_c | "
        f"{res['closed_uniform']['closed_form_mm']:.2f} | {res['closed_uniform']['numerical_mm']:.2f} |",
        f"| closed cell, hydrostatic, load {closed.load:g}x, densities "
        f"{'/'.join(f'{m.density:g}' for m in closed.materials)}: h_c | (paper: about 13) | "
        f"{res['closed_hydrostatic']['numerical_mm']:.2f} |",
        f"| open cell H = {opened.height:g} mm, free surface: y_c | "
        f"{res['open_hydrostatic']['closed_form_mm']:.2f} (straight segments) | "
        f"{res['open_hydrostatic']['numerical_mm']:.2f} |",
        f"| open cell, both densities equal (the estimate's assumption): y_c | "
        f"{res['open_equal_density']['closed_form_mm']:.2f} (straight segments) | "
        f"{res['open_equal_density']['numerical_mm']:.2f} |",
        "",
        "The open-cell estimate assumes straight band segments; the numerical optimum is "
        "curved, so it is reported beside the estimate, not replaced by it. With the paper's "
        "densities the glass column is lighter too, which moves y_c further out.",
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
