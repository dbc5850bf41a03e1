"""Writing results: JSON summaries and figures, each written atomically; reading the
TOML and JSON documents the toolkit is configured with.

Every pipeline writes its ``summary.json`` through :func:`write_json` (NaN and
infinities become ``null``, numpy scalars plain numbers), its text files through
:func:`write_text` and its figures through :func:`save_figure`, so an interrupted run
leaves no half-written file.  Scenes, rigs and ``experiment.toml`` are read through
:func:`read_document`, so a missing or broken file gives the same kind of message.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import tomllib
from pathlib import Path

import numpy as np

__all__ = ["atomic_write", "atomic_write_dir", "staged_dir", "json_ready", "write_text", "write_json", "save_figure",
           "read_document",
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


@contextlib.contextmanager
def staged_dir(path):
    """Stage a folder: yield a temporary folder in the same parent as ``path``; when the
    block ends without an exception, swap it in as ``path`` (an existing ``path`` is
    replaced only then), otherwise remove it.

    Yields
    ------
    pathlib.Path
        The temporary folder.
    """
    import shutil

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; an output folder gets the usual mode
    try:
        yield tmp
        with _sigint_deferred():  # Ctrl-C during the swap takes effect after it
            if path.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
                os.replace(path, old / "x")
                os.replace(tmp, path)
            else:
                old = None
                os.replace(tmp, path)
        if old is not None:
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def _sigint_deferred():
    """Block SIGINT in the block (main thread, POSIX); a pending one arrives after it."""
    import signal
    import threading

    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    prev = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, prev)


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def atomic_write_dir(path, write):
    """Write a folder under a temporary name in the same parent, then swap it in
    (:func:`staged_dir`).

    Parameters
    ----------
    path : str or Path
        Final folder; an existing one is replaced only once the new one is complete.
    write : callable
        ``write(tmp_dir)`` fills the temporary folder (a :class:`pathlib.Path`).
    """
    with staged_dir(path) as tmp:
        write(tmp)
    return Path(path)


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
    py, px = map(float, view.pixel_size)  # mm per pixel along rows (y) and columns (x)
    ny, nx = img.shape
    ax.imshow(img, cmap="gray", origin="upper", interpolation="nearest",
              extent=(-0.5 * px, (nx - 0.5) * px, (ny - 0.5) * py, -0.5 * py))
    t = tracks[(tracks["scan"] == scan) & (tracks["slice"] == slice_index)]
    linked = t["particle"] >= 0
    ax.scatter(t.loc[~linked, "x_px"] * px, t.loc[~linked, "y_px"] * py, s=40, facecolors="none",
               edgecolors="r", lw=0.8, label=f"unlinked ({int((~linked).sum())})")
    ax.scatter(t.loc[linked, "x_px"] * px, t.loc[linked, "y_px"] * py, s=40, facecolors="none",
               edgecolors="lime", lw=0.8, label=f"linked ({int(linked.sum())})")
    nxt = tracks[tracks["scan"] == scan + 1].set_index("particle")
    pl = t[linked]
    pl = pl[pl["particle"].isin(nxt.index)]
    if len(pl):
        b = nxt.loc[pl["particle"].to_numpy()]
        ax.quiver(pl["x_px"].to_numpy() * px, pl["y_px"].to_numpy() * py,
                  (b["x_px"].to_numpy() - pl["x_px"].to_numpy()) * px,
                  (b["y_px"].to_numpy() - pl["y_px"].to_numpy()) * py, angles="xy", scale_units="xy", scale=1,
                  color="yellow", width=0.002, label="to next scan")
    ax.set_xlabel("x (mm from the image's first column, along the shear)")
    ax.set_ylabel("y (mm from the image's first row, across)")
    zc = float(view.slice_z[slice_index])
    ax.set_title(f"scan {scan}, slice {slice_index} (z = {zc:.1f} mm, pixel {px:.3g} x {py:.3g} mm): tracers "
                 "centred in this slice\n(uncircled spots: caps of seeds centred in the slices above or below)",
                 fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    return ax


def subpixel_flatness(tracks):
    """Chi-square p-value that the fractional pixel positions (x and y together, 10 bins)
    are flat, i.e. that the sub-pixel location has no bias towards pixel centres; None
    with fewer than 50 positions."""
    fr = np.r_[tracks["x_px"].to_numpy() % 1, tracks["y_px"].to_numpy() % 1]
    if fr.size < 50:
        return None
    from scipy.stats import chisquare

    return float(chisquare(np.histogram(fr, bins=10, range=(0, 1))[0]).pvalue)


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
    ax.set_xlabel("fractional pixel position (px)")
    ax.set_ylabel("tracers (count)")
    title = "sub-pixel bias check"
    p = subpixel_flatness(tracks)
    if p is not None:
        title += f": flatness p = {p:.2g} ({'flat' if p >= 0.01 else 'NOT flat'} at the 1 % level)"
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    return ax


def save_mri_analysis(result, out, *, scene=None, extra=None, per_step=None):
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
    extra : dict, optional
        Entries added to ``summary.json`` (the program's: dataset, study, comparison).
    per_step : granmri.transient.PerStepResult, optional
        The per-step analysis: ``field.nc`` then holds the per-step variables and
        :func:`save_mri_per_step` writes its files; its summary goes under ``per_step``.

    Returns
    -------
    dict
        The summary as written (each file is written once).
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
    if per_step is None:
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
    p = subpixel_flatness(tk)
    if p is not None:
        summary["subpixel_flatness_pvalue"] = p
    if per_step is not None:
        summary["per_step"] = save_mri_per_step(per_step, out, scene=scene)
    summary.update(extra or {})
    if per_step is not None and per_step.warning:   # beside the analysis' own warnings, in the file
        summary["warnings"] = list(summary.get("warnings", [])) + [f"per step: {per_step.warning}"]
    write_json(out / "summary.json", summary)
    fig, ax = plt.subplots(figsize=(6.5, 5))
    plot_field(fld, ax=ax, scene=scene, title="measured D(y, z)")
    zs = summary["zones"]
    zz = [r["z"] for r in zs if r["ok"]]
    cc = [r["center"] for r in zs if r["ok"]]
    by = " to the tracers" if zs and zs[0].get("estimator") == "tracers" else ""
    ax.plot(cc, zz, "w.", ms=3, label=f"zone centre (erf fit{by})")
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
        ``x0_mm``, ``rig``, ``camera`` (the camera model, intrinsics, image size, lens
        distortion or None, the calibration record and the lens check of
        :func:`granmri.excavation.lens_check`), ``warnings`` (a lens distortion the rig
        does not describe, naming ``calibrate_camera.py``), ``palette``, ``options``,
        ``layers`` (per layer: the layer table's row without ``line``, its ``zones`` and
        its ``profile`` file) and ``field`` (y and z range, finite cells).
    """
    layers = []
    for i, row in result.layers.reset_index(drop=True).iterrows():
        zones = [dict(z) for z in result.zones[i].to_dict("records")]
        layers.append({k: v for k, v in row.items() if k != "line"} | {"zones": zones,
                                                                         "profile": f"profiles/layer_{i + 1:02d}.csv"})
    rig = result.rig
    lens = getattr(result, "lens", None)
    camera = {"model": "pinhole with lens distortion (k1, k2, p1, p2, k3)" if rig.has_distortion else
              "pinhole (no lens distortion given)", "fx_fy_cx_cy_px": list(rig.camera),
              "image_size_px": list(rig.image_size),
              "distortion_k1_k2_p1_p2_k3": list(rig.distortion) if rig.has_distortion else None,
              "calibration": rig.calibration, "lens_check": lens.to_dict() if lens is not None else None}
    return {"x0_mm": result.x0, "rig": rig.to_dict(), "camera": camera,
            "warnings": list(getattr(result, "warnings", ())), "palette": result.palette.to_dict(),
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
    from granmri.fields import VAR_LABELS
    from granmri.profiles import erf_step

    out = Path(out)

    def save(fig, name):
        save_figure(fig, out / name)

    n = len(result.rectified)
    nc = 4 if n > 8 else 2
    nr = int(math.ceil(n / nc))
    fig, axs = plt.subplots(nr, nc, figsize=(4.2 * nc, 2.4 * nr + 0.8), squeeze=False)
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
        ax.set_title(f"z = {r.z:.2f} mm  ({Path(r.name).name})", fontsize=9)
        ax.tick_params(labelsize=8)
    fig.suptitle("rectified layers (top view, dimmed: hidden behind a wall); red: boundary x_b(y); "
                 "yellow dashed: x0, the boundary before the shear", fontsize=10)
    fig.supxlabel("x (mm, along the cell)", fontsize=9)
    fig.supylabel("y (mm, across the cell)", fontsize=9)
    fig.tight_layout(h_pad=1.2)
    save(fig, "montage.png")

    fig, ax = plt.subplots(figsize=(6, 5))
    plot_field(result.field, ax=ax, title="D(y, z) from excavation")
    for k, zz in enumerate(result.layers["z_mm"]):
        ax.axhline(zz, color="w", lw=0.6, ls=":", alpha=0.9, label="photographed layers" if k == 0 else None)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.8)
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
        ax.set_title(f"z = {result.layers['z_mm'].iloc[i]:.2f} mm", fontsize=9)
        ax.set_ylim(-0.1, 1.1)
        ax.tick_params(labelsize=8)
    fig.supxlabel("y (mm)", fontsize=10)
    fig.supylabel(VAR_LABELS["D"], fontsize=10)
    fig.suptitle("D(y) per layer (0.5 mm bins) with erf fits (red; closed-cell humps: halves fitted separately)",
                 fontsize=10)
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


# ---------------------------------------------------------------- figure checks
_UNIT = ("(", ")")


def _has_unit(label):
    label = label.strip()
    return bool(label) and "(" in label and label.rstrip().endswith(")")


def figure_problems(fig, *, min_overlap_px=1.0):
    """What is wrong with a figure a program writes, as a list of one-line strings.

    Checked after ``fig.canvas.draw()``:

    - text artists (titles, labels, tick labels, legends, notes) whose window extents
      overlap by more than ``min_overlap_px`` pixels in both directions;
    - colour bars taller (vertical) or wider (horizontal) than the axes they belong to,
      or whose label runs past the bar;
    - axes whose tick labels are shown but whose axis label names no unit in
      parentheses (``"y (mm)"``, ``"D (slider displacement fraction)"``); a figure-wide
      ``supxlabel`` / ``supylabel`` with a unit counts for every axes.

    Parameters
    ----------
    fig : matplotlib.figure.Figure

    Returns
    -------
    list of str
        Empty for a figure that reads.
    """
    from matplotlib.text import Text

    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    undrawn = set()  # tick labels of ticks outside the view (matplotlib keeps but does not draw them)
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            tol = 1e-9 * max(1.0, abs(hi - lo))
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not (lo - tol <= tick.get_loc() <= hi + tol):
                    undrawn.update((id(tick.label1), id(tick.label2)))
    texts = []
    for t in fig.findobj(Text):
        if not t.get_visible() or not t.get_text().strip() or t.get_alpha() == 0 or id(t) in undrawn:
            continue
        if t.axes is not None and not t.axes.get_visible():
            continue
        bb = t.get_window_extent(r)
        if bb.width <= 0 or bb.height <= 0:
            continue
        texts.append((t, bb))
    out = []
    for i in range(len(texts)):
        ti, bi = texts[i]
        for j in range(i + 1, len(texts)):
            tj, bj = texts[j]
            dx = min(bi.x1, bj.x1) - max(bi.x0, bj.x0)
            dy = min(bi.y1, bj.y1) - max(bi.y0, bj.y0)
            if dx > min_overlap_px and dy > min_overlap_px:
                out.append(f"text {ti.get_text()!r} overlaps {tj.get_text()!r} ({dx:.0f} x {dy:.0f} px)")
    sup = {"x": getattr(fig, "_supxlabel", None), "y": getattr(fig, "_supylabel", None)}
    sup = {k: (v is not None and v.get_visible() and _has_unit(v.get_text())) for k, v in sup.items()}
    every = list(fig.axes) + [c for a in fig.axes for c in a.child_axes]  # inset colour bars are children
    for ax in every:
        if not ax.get_visible() or not ax.axison:
            continue
        cb = getattr(ax, "_colorbar", None)
        if cb is not None:
            parent = cb.mappable.axes
            if parent is not None:
                pb, cbb = parent.get_window_extent(r), ax.get_window_extent(r)
                if cb.orientation == "vertical" and cbb.height > pb.height + 1.5:
                    out.append(f"colour bar {cb.ax.get_ylabel()!r} is {cbb.height:.0f} px tall, its map "
                               f"{pb.height:.0f} px")
                if cb.orientation == "horizontal" and cbb.width > pb.width + 1.5:
                    out.append(f"colour bar {cb.ax.get_xlabel()!r} is {cbb.width:.0f} px wide, its map "
                               f"{pb.width:.0f} px")
            long = ax.yaxis if cb.orientation == "vertical" else ax.xaxis
            if not _has_unit(long.get_label_text()):
                out.append(f"colour bar label {long.get_label_text()!r} names no unit")
            lab, cbb = long.label.get_window_extent(r), ax.get_window_extent(r)
            size, room = (lab.height, cbb.height) if cb.orientation == "vertical" else (lab.width, cbb.width)
            if long.label.get_text() and size > room + 4:
                out.append(f"colour bar label {long.get_label_text()!r} ({size:.0f} px) runs past its bar "
                           f"({room:.0f} px)")
            continue
        for name, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            shown = any(tl.get_visible() and tl.get_text().strip() for tl in axis.get_ticklabels())
            if shown and not (_has_unit(axis.get_label_text()) or sup[name]):
                out.append(f"axes {ax.get_title()!r}: {name} label {axis.get_label_text()!r} names no unit")
    return out


__all__ += ["figure_problems"]
