"""Writing results: JSON summaries and figures, each written atomically; reading the
TOML and JSON documents the toolkit is configured with.

Every pipeline writes its ``summary.json`` through :func:`write_json` (NaN and
infinities become ``null``, numpy scalars plain numbers), its text files through
:func:`write_text` and its figures through :func:`save_figure`, so an interrupted run
leaves no half-written file.  Scenes, rigs and ``experiment.toml`` are read through
:func:`read_document`, so a missing or broken file gives the same kind of message.
"""

from __future__ import annotations

import json
import os
import tempfile
import tomllib
from pathlib import Path

import numpy as np

__all__ = ["atomic_write", "atomic_write_dir", "json_ready", "write_text", "write_json", "save_figure", "read_document",
           "save_mri_analysis", "plot_slice_tracks", "plot_subpixel_histogram", "plot_zone_steps", "plot_step_fields",
           "plot_excavation_comparison", "save_mri_per_step"]


def atomic_write(path, write):
    """Write a file through a temporary name in the same folder, then rename it.

    Parameters
    ----------
    path : str or Path
        Final file name.
    write : callable
        ``write(tmp_path)`` writes the content to the temporary path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a result file gets the usual mode
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_dir(path, write):
    """Write a folder under a temporary name in the same parent, then swap it in.

    Parameters
    ----------
    path : str or Path
        Final folder; an existing one is replaced only once the new one is complete.
    write : callable
        ``write(tmp_dir)`` fills the temporary folder (a :class:`pathlib.Path`).
    """
    import shutil

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        write(tmp)
        if path.exists():
            old = path.with_name(f".{path.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def json_ready(o):
    """``o`` with numpy scalars and arrays turned into plain Python, non-finite floats into None."""
    if isinstance(o, dict):
        return {str(k): json_ready(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_ready(v) for v in o]
    if isinstance(o, np.ndarray):
        return json_ready(o.tolist())
    if isinstance(o, (np.bool_, bool)):
        return bool(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, (np.floating, float)):
        v = float(o)
        return v if np.isfinite(v) else None
    return o


def write_text(path, text):
    """Write ``text`` to ``path`` atomically. Returns the path."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def write_json(path, obj):
    """Write ``obj`` as indented JSON atomically (NaN written as null). Returns the path."""
    return write_text(path, json.dumps(json_ready(obj), indent=2, sort_keys=False, default=str) + "\n")


def save_figure(fig, path, dpi=110):
    """Save a matplotlib figure as PNG atomically and close it. Returns the path."""
    import matplotlib.pyplot as plt

    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight"))
    plt.close(fig)
    return path


def read_document(path, fmt, error, missing):
    """The content of the TOML or JSON file ``path``.

    Parameters
    ----------
    path : str or Path
    fmt : {"toml", "json"}
    error : type
        Exception class (a ``ValueError``) raised if the file does not parse; the message
        names the file.
    missing : str
        What the file should have held, for the message if it does not exist.

    Raises
    ------
    FileNotFoundError
        ``"<path>: <missing>"`` if there is no such file.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: {missing}")
    parse, bad = {"toml": (tomllib.loads, tomllib.TOMLDecodeError), "json": (json.loads, json.JSONDecodeError)}[fmt]
    try:
        return parse(p.read_text())
    except bad as exc:
        raise error(f"{p}: not valid {fmt.upper()} ({exc})") from None


# ---------------------------------------------------------------- MRI analysis
# (what analyze_mri.py writes: granmri.mri results to files and figures)


def plot_slice_tracks(view, tracks, *, slice_index=None, ax=None):
    """One slice with the tracers located in it: linked ones (green, with the arrow to
    their position in the next scan) and unlinked ones (red).

    Parameters
    ----------
    view : granmri.tracers.XYScan
        The x/y view of the scan drawn (``MRIResult.view``; its ``index`` selects the
        tracers of ``tracks``).
    tracks : pandas.DataFrame
        Linked tracers (``MRIResult.tracks``).
    slice_index : int, optional
        Slice drawn (default: the middle one).
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
    """
    import matplotlib.pyplot as plt

    scan = view.index
    if slice_index is None:
        slice_index = view.data.shape[0] // 2
    img = np.asarray(view.data[slice_index])
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 7))
    ax.imshow(img, cmap="gray", origin="upper", interpolation="nearest")
    t = tracks[(tracks["scan"] == scan) & (tracks["slice"] == slice_index)]
    linked = t["particle"] >= 0
    ax.scatter(t.loc[~linked, "x_px"], t.loc[~linked, "y_px"], s=40, facecolors="none", edgecolors="r",
               lw=0.8, label=f"unlinked ({int((~linked).sum())})")
    ax.scatter(t.loc[linked, "x_px"], t.loc[linked, "y_px"], s=40, facecolors="none", edgecolors="lime",
               lw=0.8, label=f"linked ({int(linked.sum())})")
    nxt = tracks[tracks["scan"] == scan + 1].set_index("particle")
    pl = t[linked]
    pl = pl[pl["particle"].isin(nxt.index)]
    if len(pl):
        b = nxt.loc[pl["particle"].to_numpy()]
        ax.quiver(pl["x_px"].to_numpy(), pl["y_px"].to_numpy(), b["x_px"].to_numpy() - pl["x_px"].to_numpy(),
                  b["y_px"].to_numpy() - pl["y_px"].to_numpy(), angles="xy", scale_units="xy", scale=1,
                  color="yellow", width=0.002, label="to next scan")
    ax.set_xlabel("x (px, along the shear)")
    ax.set_ylabel("y (px, across)")
    zc = float(view.slice_z[slice_index])
    ax.set_title(f"scan {scan}, slice {slice_index} (z = {zc:.1f} mm): tracers centred in this slice\n"
                 "(uncircled spots: caps of seeds centred in the slices above or below)", fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    return ax


def plot_subpixel_histogram(tracks, ax=None, bins=20):
    """Histogram of the fractional pixel positions (flat = no sub-pixel bias) with the
    Poisson band of a flat histogram."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 3.8))
    fx = tracks["x_px"].to_numpy() % 1.0
    fy = tracks["y_px"].to_numpy() % 1.0
    edges = np.linspace(0, 1, bins + 1)
    ax.hist([fx, fy], bins=edges, label=["x", "y"], histtype="step", lw=1.2)
    mean = fx.size / bins
    ax.axhspan(mean - 2 * np.sqrt(mean), mean + 2 * np.sqrt(mean), color="0.85", zorder=0,
               label="flat +- 2 sqrt(N)")
    ax.set_xlabel("fractional pixel position")
    ax.set_ylabel("tracers")
    ax.set_title("sub-pixel bias check")
    ax.legend(fontsize=7)
    return ax


def save_mri_analysis(result, out, *, scene=None):
    """Write the outputs of :func:`granmri.mri.analyze` into the folder ``out``.

    Files: ``field.nc`` (D, D_sem, count, outliers), ``tracks.csv`` (one row per
    located tracer, with ``particle``), ``summary.json`` (tracers per scan, links and
    rejections per scan pair, zone centre and width per height, timings) and the
    figures ``field.png`` (D(y, z)), ``profiles.png`` (D(y) with erf fits),
    ``slice_tracks.png`` (a slice with the located and linked tracers) and
    ``subpixel.png`` (the bias check).  Every file is written under a temporary
    name and renamed.

    Parameters
    ----------
    result : granmri.mri.MRIResult
    out : str or Path
        Output folder (created).
    scene : model.Scene, optional
        Interfaces drawn on the field figure.

    Returns
    -------
    dict
        The summary as written.
    """
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from granmri.fields import plot_field, save_field
    from granmri.mri import zone_summary
    from granmri.profiles import plot_profiles

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fld = result.field
    save_field(fld, out / "field.nc")
    cols = [c for c in ("scan", "frame", "particle", "x", "y", "z", "x_px", "y_px", "slice", "n_slices", "mass",
                        "size", "signal", "link_cost", "dx_pred") if c in result.tracks.columns]
    atomic_write(out / "tracks.csv", lambda tmp: result.tracks[cols].to_csv(tmp, index=False, float_format="%.5g"))
    summary = dict(result.summary)
    tk = result.tracks
    per_scan = tk.groupby("scan").agg(located=("x", "size"), linked=("particle", lambda p: int((p >= 0).sum())))
    summary["per_scan"] = [dict(scan=int(s), located=int(r.located), in_a_track=int(r.linked))
                           for s, r in per_scan.iterrows()]
    summary["zones"] = zone_summary(fld)
    fr = np.r_[tk["x_px"].to_numpy() % 1, tk["y_px"].to_numpy() % 1]
    if fr.size >= 50:
        from scipy.stats import chisquare

        cnt = np.histogram(fr, bins=10, range=(0, 1))[0]
        summary["subpixel_flatness_pvalue"] = float(chisquare(cnt).pvalue)
    write_json(out / "summary.json", summary)
    fig, ax = plt.subplots(figsize=(6.5, 5))
    plot_field(fld, ax=ax, scene=scene, title="measured D(y, z)")
    zs = summary["zones"]
    zz = [r["z"] for r in zs if r["ok"]]
    cc = [r["center"] for r in zs if r["ok"]]
    ax.plot(cc, zz, "w.", ms=3, label="zone centre (erf fit)")
    ax.legend(loc="upper left", fontsize=7)
    save_figure(fig, out / "field.png")
    save_figure(plot_profiles(fld).figure, out / "profiles.png")
    if result.view is not None and len(tk):
        save_figure(plot_slice_tracks(result.view, tk).figure, out / "slice_tracks.png")
        save_figure(plot_subpixel_histogram(tk).figure, out / "subpixel.png")
    return summary


def plot_zone_steps(per_step, *, n_heights=5, axs=None):
    """Zone centre and width against step at a few heights, with the detected end of the
    transient (:func:`granmri.transient.analyze_per_step`).

    Parameters
    ----------
    per_step : granmri.transient.PerStepResult
    n_heights : int
        Heights drawn, spread over those with fits.
    axs : pair of matplotlib Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    zt = per_step.zones
    coord = "z" if "z" in zt.columns else "y"
    if axs is None:
        fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    fig = axs[0].figure
    okh = zt[zt["ok"]].groupby(coord).size()
    hs = okh.index.to_numpy()[okh.to_numpy() >= 0.5 * zt["step"].nunique()]
    if hs.size:
        hs = hs[np.unique(np.linspace(0, hs.size - 1, min(n_heights, hs.size)).round().astype(int))]
    colors = plt.cm.viridis(np.linspace(0, 0.9, max(hs.size, 1)))
    for c, h in zip(colors, hs):
        r = zt[(zt[coord] == h) & zt["ok"]]
        for ax, col in zip(axs, ("center", "width")):
            ax.errorbar(r["step"], r[col], yerr=r[col + "_err"], fmt="o-", ms=3, lw=0.8, color=c,
                        label=f"{coord} = {h:.1f} mm")
    st = per_step.stationarity
    for ax, col in zip(axs, ("centre", "width")):
        if st is not None:
            ax.axvline(st.end - 0.5, color="r", ls="--", lw=1,
                       label=f"stationary from step {st.end} (+- {st.end_err:.1f}; alpha {st.alpha:g})")
        ax.set_xlabel("step")
        ax.set_ylabel(f"zone {col} (mm)")
    axs[0].legend(fontsize=7)
    axs[0].set_title("zone centre against step (erf fits of each step)", fontsize=9)
    axs[1].set_title("zone width against step", fontsize=9)
    fig.tight_layout()
    return fig


def plot_step_fields(field, steps=None, *, scene=None):
    """D(y, z) maps of chosen steps of a field with a step dimension.

    Parameters
    ----------
    field : xarray.Dataset
        With ``D_step`` (:func:`granmri.mri.displacement_field_per_step`).
    steps : sequence of int, optional
        Step numbers drawn (default: the first, second, middle and last).
    scene : model.Scene, optional
        Interfaces drawn.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    from granmri.fields import plot_field
    from granmri.transient import step_field

    all_steps = field["step"].values
    if steps is None:
        steps = sorted({int(all_steps[0]), int(all_steps[min(1, all_steps.size - 1)]),
                        int(all_steps[all_steps.size // 2]), int(all_steps[-1])})
    fig, axs = plt.subplots(1, len(steps), figsize=(4.2 * len(steps), 3.8), squeeze=False)
    for ax, k in zip(axs[0], steps):
        plot_field(step_field(field, int(k)), ax=ax, scene=scene, title=f"D of step {int(k)}")
    fig.tight_layout()
    return fig


def plot_excavation_comparison(comparison, *, scene=None):
    """MRI beside excavation (:func:`granmri.transient.excavation_comparison`): the stationary
    MRI field, the MRI steps integrated as an excavation measures them, the excavation
    field, their difference, the part the transient explains and the rest.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    from granmri.fields import draw_interfaces

    m = comparison.maps
    d = np.abs(np.r_[m["difference"].values.ravel(), m["transient"].values.ravel()])
    lim = float(np.nanpercentile(d, 99)) if np.isfinite(d).any() else 0.1
    lim = max(lim, 0.01)
    panels = [("stationary", "MRI, stationary steps", "viridis", 0, 1),
              ("integral", f"MRI steps integrated over {comparison.shear:.0f} mm", "viridis", 0, 1),
              ("excavation", "excavation", "viridis", 0, 1),
              ("difference", f"excavation - MRI stationary (RMS {comparison.rms_difference:.3f})", "RdBu_r", -lim, lim),
              ("transient", f"explained by the transient (RMS {comparison.rms_transient:.3f})", "RdBu_r", -lim, lim),
              ("residual", f"excavation - MRI integral (RMS {comparison.rms_residual:.3f})", "RdBu_r", -lim, lim)]
    fig, axs = plt.subplots(2, 3, figsize=(13, 8))
    y, z = m["y"].values, m["z"].values
    for ax, (var, title, cmap, lo, hi) in zip(axs.ravel(), panels):
        im = ax.pcolormesh(y, z, m[var].values, shading="nearest", cmap=cmap, vmin=lo, vmax=hi)
        fig.colorbar(im, ax=ax, label="D" if lo == 0 else "difference of D")
        if scene is not None:
            draw_interfaces(ax, scene, (y.min(), y.max()), (z.min(), z.max()))
        ax.set_title(title, fontsize=8)
        ax.set_xlabel("y (mm)")
        ax.set_ylabel("z (mm)")
        ax.set_aspect("equal")
    fig.suptitle(f"MRI beside excavation: transient until step {comparison.end}; the transient explains "
                 f"{100 * comparison.explained:.0f} % of the difference's power", fontsize=9)
    fig.tight_layout()
    return fig


def save_mri_per_step(per_step, out, *, scene=None):
    """Write the per-step analysis (:func:`granmri.transient.analyze_per_step`) into ``out``.

    Files: ``field.nc`` (the average field with ``D_step``, ``D_sem_step``,
    ``count_step`` per step; it replaces the average-only file), ``zones_per_step.csv``
    (zone centre and width per step and height), ``zone_steps.png`` (zone centre and width
    against step, the detected end of the transient) and ``field_steps.png`` (D maps of
    the first, second, middle and last step, and of the first stationary step).

    Parameters
    ----------
    per_step : granmri.transient.PerStepResult
    out : str or Path
    scene : model.Scene, optional
        Interfaces drawn on the maps.

    Returns
    -------
    dict
        ``summary.json``'s ``per_step`` entry (:meth:`PerStepResult.to_dict`).
    """
    import matplotlib

    matplotlib.use("Agg")

    from granmri.fields import save_field

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    save_field(per_step.field, out / "field.nc")
    atomic_write(out / "zones_per_step.csv",
                 lambda tmp: per_step.zones.to_csv(tmp, index=False, float_format="%.5g"))
    save_figure(plot_zone_steps(per_step), out / "zone_steps.png")
    st = per_step.field["step"].values
    chosen = {int(st[0]), int(st[min(1, st.size - 1)]), int(st[st.size // 2]), int(st[-1])}
    if per_step.stationarity is not None and per_step.stationarity.end in st:
        chosen.add(int(per_step.stationarity.end))
    save_figure(plot_step_fields(per_step.field, sorted(chosen), scene=scene), out / "field_steps.png")
    return per_step.to_dict()


# ---------------------------------------------------------------- excavation analysis
# (what analyze_excavation.py writes: granmri.excavation results to files and figures)


def excavation_summary(result, *, options=None) -> dict:
    """The ``summary.json`` content of an excavation analysis (:func:`save_excavation`).

    Parameters
    ----------
    result : granmri.excavation.ExcavationResult
    options : dict, optional
        The options the analysis was run with, stored as they are under ``options``.

    Returns
    -------
    dict
        ``x0_mm``, ``rig``, ``palette``, ``options``, ``layers`` (per layer: the layer
        table's row without ``line``, its ``zones`` and its ``profile`` file) and
        ``field`` (y and z range, finite cells).
    """
    layers = []
    for i, row in result.layers.reset_index(drop=True).iterrows():
        zones = [dict(z) for z in result.zones[i].to_dict("records")]
        layers.append({k: v for k, v in row.items() if k != "line"} | {"zones": zones,
                                                                         "profile": f"profiles/layer_{i + 1:02d}.csv"})
    return {"x0_mm": result.x0, "rig": result.rig.to_dict(), "palette": result.palette.to_dict(),
            "options": options, "layers": layers,
            "field": {"y_mm": [float(result.field.y.min()), float(result.field.y.max())],
                      "z_mm": [float(result.field.z.min()), float(result.field.z.max())],
                      "finite_cells": int(np.isfinite(result.field.D.values).sum())}}


def excavation_figures(result, out):
    """Write ``montage.png`` (rectified layers with the boundaries found), ``field.png``
    (the stitched D(y, z)) and ``profiles.png`` (D(y) per layer with its erf fits) into
    the folder ``out``."""
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from granmri.fields import plot_field
    from granmri.profiles import erf_step

    out = Path(out)

    def save(fig, name):
        save_figure(fig, out / name)

    n = len(result.rectified)
    nc = 4 if n > 8 else 2
    nr = int(math.ceil(n / nc))
    fig, axs = plt.subplots(nr, nc, figsize=(4.2 * nc, 1.9 * nr + 0.4), squeeze=False)
    for k, ax in enumerate(axs.ravel()):
        if k >= n:
            ax.set_axis_off()
            continue
        r = result.rectified[k]
        img = r.image[..., ::-1].copy()
        img[~r.visible] = (img[~r.visible] * 0.35).astype(np.uint8)
        ps = r.pixel_size
        ext = (r.x[0] - ps / 2, r.x[-1] + ps / 2, r.y[0] - ps / 2, r.y[-1] + ps / 2)
        ax.imshow(img, origin="lower", extent=ext, interpolation="nearest")
        p = result.profiles[k]
        ax.plot(p["x_b"], p["y"], "r-", lw=0.8)
        ax.axvline(result.x0, color="yellow", lw=0.6, ls="--")
        ax.set_title(f"z = {r.z:.2f} mm  ({Path(r.name).name})", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.suptitle("rectified layers (top view, dimmed: hidden behind a wall); red: boundary x_b(y); "
                 "yellow: x0", fontsize=8)
    fig.tight_layout()
    save(fig, "montage.png")

    fig, ax = plt.subplots(figsize=(6, 5))
    plot_field(result.field, ax=ax, title="D(y, z) from excavation")
    for zz in result.layers["z_mm"]:
        ax.axhline(zz, color="w", lw=0.3, alpha=0.6)
    fig.tight_layout()
    save(fig, "field.png")

    nc = 5 if n > 10 else 3
    nr = int(math.ceil(n / nc))
    fig, axs = plt.subplots(nr, nc, figsize=(2.6 * nc, 1.9 * nr + 0.4), squeeze=False, sharex=True, sharey=True)
    order = np.argsort(result.layers["z_mm"].to_numpy())[::-1]
    for k, ax in enumerate(axs.ravel()):
        if k >= n:
            ax.set_axis_off()
            continue
        i = order[k]
        b = result.binned[i]
        ax.errorbar(b["y"], b["D"], yerr=b["D_sem"], fmt=".", ms=2, lw=0.5, color="k")
        W = result.rig.width
        for _, zf in result.zones[i].iterrows():
            if not zf["ok"]:
                continue
            yy = np.linspace(0, W / 2, 100) if zf["part"] == "left" else (
                np.linspace(W / 2, W, 100) if zf["part"] == "right" else np.linspace(0, W, 200))
            ax.plot(yy, erf_step(yy, zf["center"], zf["width"], zf["low"], zf["high"]), "r-", lw=0.8)
            ax.axvline(zf["center"], color="r", lw=0.4, ls=":")
        ax.set_title(f"z = {result.layers['z_mm'].iloc[i]:.2f} mm", fontsize=7)
        ax.set_ylim(-0.1, 1.1)
        ax.tick_params(labelsize=6)
    for ax in axs[-1]:
        ax.set_xlabel("y (mm)", fontsize=7)
    fig.suptitle("D(y) per layer (0.5 mm bins) with erf fits (red; closed-cell humps: halves fitted separately)",
                 fontsize=8)
    fig.tight_layout()
    save(fig, "profiles.png")


def save_excavation(result, out, *, options=None, truth=None, truth_file=None, figures=True) -> dict:
    """Write what ``pipelines/analyze_excavation.py`` writes, each file atomically.

    Into the folder ``out``: ``field.nc`` (the stitched D(y, z)),
    ``profiles/layer_NN.csv`` (per image row, table order), ``summary.json``
    (:func:`excavation_summary`, with ``truth`` the errors against the true field) and,
    unless ``figures`` is False, the figures of :func:`excavation_figures`.

    Parameters
    ----------
    result : granmri.excavation.ExcavationResult
    out : str or Path
    options : dict, optional
        The options of the run, stored in the summary.
    truth : xarray.Dataset, optional
        A known field to score the result against (:func:`granmri.compare.compare_fields`).
    truth_file : str, optional
        The file ``truth`` was read from, named in the summary.
    figures : bool

    Returns
    -------
    dict
        The summary written to ``summary.json``.
    """
    from granmri.compare import compare_fields
    from granmri.fields import save_field

    out = Path(out)
    save_field(result.field, out / "field.nc")
    for i, p in enumerate(result.profiles):
        atomic_write(out / "profiles" / f"layer_{i + 1:02d}.csv",
                     lambda tmp, p=p: p.to_csv(tmp, index=False, float_format="%.5g"))
    summ = excavation_summary(result, options=options)
    if truth is not None:
        cmp = compare_fields(result.field, truth)
        summ["truth"] = {"file": str(truth_file), "field_rms": cmp["rms"], "cells": cmp["n_cells"], **cmp}
    write_json(out / "summary.json", summ)
    if figures:
        excavation_figures(result, out)
    return summ


__all__ += ["excavation_summary", "excavation_figures", "save_excavation"]
