"""Figures and files for the narrow-band model: one scene's band, and the paper's scenes.

Used by ``pipelines/simulate.py --method narrow-band`` and by the demo.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from granmri.fields import draw_interfaces
from granmri.report import atomic_write, save_figure, write_json, write_text
from model.analytic import (
    critical_angle,
    critical_distance,
    critical_thickness,
    narrow_band,
)
from model.scene import Scene, load_scene

__all__ = ["plot_band", "narrow_band_report", "paper_figures"]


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
    ax.plot(path[:, 0], path[:, 1], "-", color="crimson", lw=2)
    start, end = scene.band_ends
    ax.plot(*start, "o", color="crimson")
    if end is not None:
        ax.plot(*end, "o", color="crimson")
    for k, m in enumerate(scene.materials):
        sel = idx == k
        if sel.any():
            yc, zc = np.median(Y.ravel()[sel]), np.median(Z.ravel()[sel])
            ax.text(yc, zc, f"{m.name}\nmu={m.mu:.3g}", ha="center", va="center", fontsize=7, color="navy")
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
    plot_band(scene, band, ax, title=f"{scene.name}: strength {band.strength:.4g}")
    save_figure(fig, out / "band.png", dpi=130)
    lens = ", ".join(f"{m} {v:.1f} mm" for m, v in info["length_in_mm"].items())
    return (f"{scene.name}: band strength {band.strength:.6g} (grid {band.grid_strength:.6g}, "
            f"resolution {band.resolution:.3g} mm), ends at ({band.path[-1, 0]:.2f}, {band.path[-1, 1]:.2f}) mm; "
            f"length in {lens}; wrote {out}/band.csv, band.json, band.png")


PAPER_CLOSED = ("closed_h05", "closed_h08", "closed_h10", "closed_h11", "closed_h125", "closed_h14")
PAPER_OPEN = ("open_y030", "open_y066", "open_y094")
PAPER_OTHER = ("refraction_tilted", "gedanken_reflection", "split_glass", "split_corundum")


def _equal_density(scene):
    d = scene.to_dict()
    rho = max(m["density"] for m in d["materials"].values())
    for m in d["materials"].values():
        m["density"] = rho
    return Scene.from_dict(d)


def paper_figures(out, *, resolution=None, critical_resolution=0.5, progress=True) -> dict:
    """The narrow-band model on the paper's scenes.

    Writes ``bands.png`` (every shipped paper scene with its band), ``critical.json``
    and ``critical.md`` (critical angle, closed-cell critical thickness and open-cell
    critical distance: closed forms beside the numerical bisection, for uniform and
    hydrostatic pressure) into ``out``.

    Returns
    -------
    dict
        The critical values written to ``critical.json``.
    """
    import matplotlib.pyplot as plt
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = PAPER_CLOSED + PAPER_OPEN + PAPER_OTHER
    fig, axes = plt.subplots(3, 5, figsize=(20, 12))
    for ax, name in zip(axes.ravel(), tqdm(names, desc="narrow bands", disable=not progress)):
        sc = load_scene(name)
        band = narrow_band(sc, resolution)
        plot_band(sc, band, ax, title=f"{name}: S = {band.strength:.4g}")
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.suptitle("Narrow-band model: least-strength band of each paper scene (grey: friction)")
    save_figure(fig, out / "bands.png", dpi=130)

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
