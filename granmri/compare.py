"""Experiment beside model: the difference of two displacement fields.

:func:`compare_fields` gives the RMS difference of D and the zone-centre difference
along the field's profiles (D(y) at each height for open cells, D(z) at each y for
closed cells, where the region below the band moves and every column has one step),
the reference averaged over each measured cell (:func:`granmri.fields.cell_means`; beside
a wall over the part of the cell that tracer centres reach, where the measured field
records it) and its profiles fitted at the measured cells with the measured weights (the same estimator on both);
:func:`plot_comparison` draws measured, model and difference side by side, and
:func:`write_comparison` writes the one-page report (``comparison.png``,
``comparison.json``, ``summary.md``, ``summary.png``).
"""

from __future__ import annotations

from pathlib import Path

import warnings

import numpy as np

from granmri.fields import (cell_means, field_rms_difference, measured_cell_means, plot_field, same_grid, scene_dict,
                            values_at)
from granmri.profiles import (POINT_VARS, paired_centre_error, plot_profiles, stored_points, stored_residuals,
                              stored_zones, tracer_zone_table, zone_table)
from granmri.report import save_figure, write_json, write_text

__all__ = ["profile_axis", "check_same_cell", "check_field_scene", "compare_fields", "plot_comparison",
           "write_comparison"]


def profile_axis(ds) -> str:
    """Direction of a field's zone profiles: ``"z"`` (D(z) per column) for a closed cell,
    ``"y"`` (D(y) per height) otherwise, from the field's ``scene`` attribute."""
    return "z" if scene_dict(ds).get("cell") == "closed" else "y"


def check_same_cell(measured, reference, *, names=("measured field", "reference field"), min_overlap=0.5):
    """Refuse to compare fields of different cells.

    The cells differ if both fields carry a scene (``scene`` attr) whose ``cell`` kind,
    ``width``, ``height`` or ``split`` differ (by more than 0.01 mm), or if fewer than
    ``min_overlap`` of the measured field's cells with data lie inside the reference's
    (y, z) extent.

    Raises
    ------
    ValueError
        Naming both fields and what differs.
    """
    _same_geometry(scene_dict(measured), scene_dict(reference), names)
    D = measured["D"].transpose("z", "y").values
    Y, Z = np.meshgrid(measured["y"].values, measured["z"].values)
    has = np.isfinite(D)
    if has.any():
        ry, rz = reference["y"].values, reference["z"].values
        inside = ((Y >= ry.min() - 1e-9) & (Y <= ry.max() + 1e-9) & (Z >= rz.min() - 1e-9) & (Z <= rz.max() + 1e-9))
        frac = float((inside & has).sum() / has.sum())
        if frac < min_overlap:
            raise ValueError(f"{names[1]} covers y {ry.min():g}..{ry.max():g}, z {rz.min():g}..{rz.max():g} mm, "
                             f"only {frac:.0%} of the {names[0]}'s cells with data; another cell?")


def _same_geometry(a, b, names):
    if not (a and b):
        return
    for key in ("cell", "width", "height", "split"):
        va, vb = a.get(key), b.get(key)
        if va is None or vb is None:
            continue
        same = (abs(float(va) - float(vb)) <= 0.01 if isinstance(va, (int, float)) and
                isinstance(vb, (int, float)) else va == vb)
        if not same:
            raise ValueError(f"{names[1]} is of another cell than the {names[0]}: {key} {vb!r} "
                             f"(scene {b.get('name', '?')!r}) against {va!r} (scene {a.get('name', '?')!r})")


def check_field_scene(ds, scene, *, name="field"):
    """Refuse a field that is not of ``scene``'s cell.

    Parameters
    ----------
    ds : xarray.Dataset
        A field; its ``scene`` attr (if any) must have the scene's ``cell`` kind, width,
        height and split, and its (y, z) extent must span the cell (0..width, 0..height)
        to within one grid cell.
    scene : object with ``to_dict()``, ``width`` and ``height``
        A :class:`model.Scene`.
    name : str
        The field's name in messages (its file).

    Raises
    ------
    ValueError
    """
    sd = scene.to_dict()
    _same_geometry(sd, scene_dict(ds), (f"scene {sd.get('name', '?')!r}", name))
    for c, top in (("y", float(scene.width)), ("z", float(scene.height))):
        v = ds[c].values
        step = float(np.median(np.diff(v))) if v.size > 1 else top
        if v.min() > step + 1e-9 or v.max() < top - step - 1e-9:
            raise ValueError(f"{name}: {c} spans {v.min():g}..{v.max():g} mm, but the cell of scene "
                             f"{sd.get('name', '?')!r} spans {c} 0..{top:g} mm")


def _verdict(value, bar):
    """``"within the bar"`` / ``"above the bar"`` for a difference against its bar."""
    if not np.isfinite(value):
        return "not measured"
    return "within the bar" if value <= bar else "ABOVE the bar"


def compare_fields(measured, reference, *, along=None, reach=True, tracers=True):
    """RMS difference and zone-centre differences of a measured field from a reference field.

    Parameters
    ----------
    measured, reference : xarray.Dataset
        Fields; the reference is averaged over each cell of the measured grid
        (:func:`granmri.fields.cell_means`), since a measured cell is the mean of the
        samples spread over it: at a step narrower than a cell the reference's value at
        the cell centre is not what the cell measures.  Its erf fits and RMS use these
        cell means.
    along : {"y", "z"}, optional
        Direction of the erf profiles; default :func:`profile_axis` of ``measured``
        (falling back to the reference's scene).
    reach : bool
        Where ``measured`` records the part of its cells that tracer centres reach
        (:func:`granmri.fields.add_reach`, written by :func:`granmri.mri.analyze`:
        beside the bottom, the side walls and the top a centre stays a tracer radius
        away), the reference is averaged over that part, what such a cell measures
        (default); False: over the whole cells (the comparison before 2026-12-20).
    tracers : bool
        Where ``measured`` holds zone fits to its tracers at their own positions
        (:func:`granmri.profiles.add_tracer_zones`, written by :func:`granmri.mri.analyze`),
        compare those (see Notes; default); False, or without them: the erf fits of the
        cell means.

    Raises
    ------
    ValueError
        The fields are of different cells (:func:`check_same_cell`).

    Returns
    -------
    dict
        ``rms`` (over cells with data in both), ``n_cells``, ``max_abs``, ``along``,
        ``zone_center_diff`` (one row per profile where both erf fits converged: the
        fixed coordinate under its name, ``measured``, ``reference``, ``diff``,
        ``measured_err``, ``reference_err`` (standard errors: the measured fit's from its
        D_sem, the reference's from its own D_sem, 0 without one), ``z_score`` (``diff``
        over both errors), ``width_measured``, ``width_reference``, mm,
        ``width_measured_resolved``, ``width_reference_resolved``: False where the width
        is only an upper bound), ``zone_center_max_abs_diff`` and
        ``zone_center_rms_diff`` (mm), ``zone_estimator`` (``"tracers"`` or ``"cells"``).

    Notes
    -----
    The zone centres of both come from the same estimator.  With the tracer fits
    (``zone_estimator`` ``"tracers"``): the measured centre is the erf fit to the tracers'
    own mean D at their own positions (:func:`granmri.profiles.tracer_zone_table`), and the
    reference is read at the same points (bilinear, :func:`granmri.fields.values_at`: clamped
    at its grid's edges, NaN where it has no data, those points left out of its fit as the
    cell path leaves out its empty cells) and fitted with the same weights; a reference that
    holds tracer fits of its own (a field binned from other tracers, the true tracks of a
    synthetic series for example) is compared by those.  The
    standard error of the measured centre is then the larger of the fit's own (from the
    tracers' D and position errors) and the sandwich error of the paired residuals (measured
    minus reference at each point, less the two fits; HC2): the reference's shape, erf or
    not, is shared by both fits and is no error of the difference, but a tracer's error that
    its own links do not show (a height off for the whole series) is.  A reference
    already on the measured cells (cell values: its value at a tracer is unknown) and a
    measured field without tracer fits are compared by the cell fits: the reference's
    profile fitted at the measured cells with data and with the measured field's D_sem as
    the weights (the reference's own D_sem gives only its error).
    """
    check_same_cell(measured, reference)
    return _compare(measured, reference, cell_means(reference, measured, reach=reach), along=along, tracers=tracers)


def _compare(measured, reference, ref_i, *, along=None, tracers=True):
    """:func:`compare_fields` given ``ref_i``, the reference's :func:`granmri.fields.cell_means`
    on the measured cells (the cells checked)."""
    if along is None:
        along = profile_axis(measured) if scene_dict(measured) else profile_axis(reference)
    other = "z" if along == "y" else "y"
    fd = field_rms_difference(measured, ref_i)
    rms, n = fd.rms, fd.n_cells
    diff = (measured["D"] - ref_i["D"]).values
    fits = _tracer_fits(measured, reference, along) if tracers else None
    if fits is not None:
        zm, zr, err_m, err_r_all = fits
    else:
        zm = zone_table(measured, along=along)
        zr = zone_table(_as_measured(ref_i, measured), along=along)
        zr_own = zone_table(ref_i, along=along)
        exact = not ("D_sem" in ref_i and np.isfinite(ref_i["D_sem"].values).any())
        err_m = zm["center_err"].to_numpy(float)
        err_r_all = np.zeros(len(zm)) if exact else zr_own["center_err"].to_numpy(float)
    rows = []
    for a, b, em, er in zip(zm.itertuples(), zr.itertuples(), err_m, err_r_all):
        if a.ok and b.ok:
            err_r = float(er)
            err = float(np.hypot(em, err_r))
            rows.append({other: getattr(a, other), "measured": a.center, "reference": b.center,
                         "diff": a.center - b.center, "measured_err": float(em), "reference_err": err_r,
                         "z_score": (a.center - b.center) / err if err > 0 else float("nan"),
                         "width_measured": a.width, "width_reference": b.width,
                         "width_measured_resolved": bool(a.resolved), "width_reference_resolved": bool(b.resolved)})
    dc = np.array([r["diff"] for r in rows])
    return dict(rms=rms, n_cells=n, along=along,
                max_abs=float(np.nanmax(np.abs(diff))) if n else float("nan"),
                zone_center_diff=rows, zone_estimator="tracers" if fits is not None else "cells",
                zone_center_max_abs_diff=float(np.max(np.abs(dc))) if dc.size else float("nan"),
                zone_center_rms_diff=float(np.sqrt(np.mean(dc ** 2))) if dc.size else float("nan"))


def _tracer_fits(measured, reference, along):
    """The zone fits of ``measured``'s tracers and of ``reference`` by the same estimator
    (see :func:`compare_fields`' Notes), or None where they cannot be made.

    The measured fits are the stored ones (:func:`granmri.profiles.stored_zones`) with the
    residuals stored beside them (:func:`granmri.profiles.stored_residuals`); where those
    are missing or do not match the field (an older field, or one edited or cut after
    analyze), the stored points are fitted again, and fits that the refit does not reproduce
    are not trusted (a warning; None: the cell fits decide).

    The reference is read at the tracers by :func:`granmri.fields.values_at`: clamped at
    its grid's edges (a model field covers the whole cell; its outer nodes stand for the
    strip up to the walls) and NaN where it has no data (as the cell path's
    :func:`granmri.fields.cell_means` gives NaN for a cell its data covers too little;
    before 2026-12-20 such holes were filled from the nearest node).  Those points are
    then left out of the reference's fit and of the paired residuals, as the cell path
    leaves the reference's empty cells out of its fit.

    Returns (measured table, reference table, measured centre errors, reference centre
    errors), the tables of :func:`granmri.profiles.tracer_zone_table`'s columns.
    """
    zm = stored_zones(measured, along)
    if zm is None:
        return None
    other = "z" if along == "y" else "y"
    pts = stored_points(measured)
    if pts is None and all(v in measured for v in POINT_VARS):
        # points stored, but of rows or a span the field no longer has: cut after analyze
        warnings.warn("compare_fields: the measured field's stored tracer points lie outside its grid (cut after "
                      "analyze?); the zone centres are compared by the cell fits", RuntimeWarning, stacklevel=4)
        return None
    if pts is not None:   # are the stored fits those of the stored tracers?  (before any use of them)
        stored = stored_residuals(measured)
        if stored is not None:
            err_fit, res_m = stored
        else:
            zm_fit, res_m = tracer_zone_table(pts, measured, along=along, residuals=True)
            if not np.allclose(zm_fit["center"].to_numpy(float), zm["center"].to_numpy(float), rtol=1e-6, atol=1e-5,
                               equal_nan=True):
                # the stored fits are not those of the stored tracers (a field edited or cut after
                # analyze): a comparison by them would be confidently wrong, so the cell fits decide
                warnings.warn("compare_fields: the measured field's stored tracer zone fits do not follow from its "
                              "stored tracer points (edited or cut after analyze?); the zone centres are compared "
                              "by the cell fits", RuntimeWarning, stacklevel=4)
                return None
            err_fit = zm_fit["center_err_fit"].to_numpy(float)
    own = stored_zones(reference, along)
    if own is not None and own[other].size == zm[other].size and np.allclose(own[other], zm[other]):
        return zm, own, zm["center_err"].to_numpy(float), own["center_err"].to_numpy(float)
    if pts is None or same_grid(reference, measured) or not np.isfinite(reference["D"].values).any():
        return None
    py, pz = pts["y"].to_numpy(float), pts["z"].to_numpy(float)
    ref_pts = pts.assign(D=values_at(reference, py, pz))
    zr, res_r = tracer_zone_table(ref_pts, measured, along=along, residuals=True)
    # the sandwich error of the difference from the paired residuals: the reference's shape,
    # erf or not, is in both fits
    err_m = np.fmax(err_fit, paired_centre_error(res_m, res_r, pts["row"].to_numpy(), len(zm)))
    err_r = np.zeros(len(zm))
    if "D_sem" in reference and np.isfinite(reference["D_sem"].values).any() and np.nanmax(reference["D_sem"].values) > 0:
        # the reference's own noise (a Monte Carlo field's D_sem) at the same points
        s = values_at(reference, py, pz, var="D_sem")
        zs = tracer_zone_table(ref_pts.assign(D_err=np.where(np.isfinite(s), np.fmax(s, 1e-6), np.nan)), measured,
                               along=along)
        err_r = zs["center_err_fit"].to_numpy(float)
    return zm, zr, err_m, np.nan_to_num(err_r)


def _as_measured(ref_i, measured):
    """The reference's cell means as the measured field is fitted: only at the measured
    cells with data, and with the measured field's ``D_sem`` (or none) as the erf fits'
    weights.  The zone centre of a profile that is not an erf depends on the fit's
    weights (by 0.2 mm on the Monte Carlo band's upper half, docs/mri-series-realistic.md),
    so both fields are measured by the same estimator: the same cells
    (:func:`granmri.fields.measured_cell_means`; ``ref_i`` is on them already), the same weights."""
    r = measured_cell_means(ref_i[["D"]], measured)
    if "D_sem" in measured:
        r["D_sem"] = (("z", "y"), measured["D_sem"].transpose("z", "y").values)
    return r


def _width_text(row, which):
    """A zone width of a ``zone_center_diff`` row for the summary table: "< w" where the
    samples do not resolve it (an upper bound)."""
    w = row[f"width_{which}"]
    return f"{w:.2f}" if row.get(f"width_{which}_resolved", True) else f"< {w:.2f}"


def _difference(measured, ref_i):
    """The reference's cell means ``ref_i`` (:func:`granmri.fields.cell_means` on the measured
    cells), the measured field less them and the colour limit of that difference."""
    diff = measured.copy()
    diff["D"] = measured["D"] - ref_i["D"]
    vals = diff["D"].values
    lim = max(0.02, float(np.nanmax(np.abs(vals)))) if np.isfinite(vals).any() else 0.1
    return ref_i, diff, lim


def _centre_points(cmp):
    other = "z" if cmp["along"] == "y" else "y"
    fixed = [r[other] for r in cmp["zone_center_diff"]]
    pts = {}
    for key in ("measured", "reference"):
        c = [r[key] for r in cmp["zone_center_diff"]]
        pts[key] = (c, fixed) if cmp["along"] == "y" else (fixed, c)
    return pts


def plot_comparison(measured, reference, *, scene=None, title=None, cmp=None):
    """Measured, reference and difference maps side by side, on the measured grid, with
    the zone centres of both marked.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if cmp is None:
        check_same_cell(measured, reference)
    ref_i = cell_means(reference, measured)
    cmp = _compare(measured, reference, ref_i) if cmp is None else cmp
    return _draw_comparison(measured, _difference(measured, ref_i), cmp, scene=scene, title=title)


def _draw_comparison(measured, difference, cmp, *, scene=None, title=None):
    """:func:`plot_comparison` given ``difference``, :func:`_difference`'s (the reference's
    cell means, the difference, its colour limit), and the comparison ``cmp``."""
    import matplotlib.pyplot as plt

    ref_i, diff, lim = difference
    # equal-aspect maps: the figure's height follows the field's z/y extent (a wide cell
    # in a fixed 4.2 in left a blank band under the title)
    yv, zv = measured["y"].values, measured["z"].values
    aspect = float(np.ptp(zv) / np.ptp(yv)) if yv.size > 1 and zv.size > 1 and np.ptp(yv) > 0 else 1.0
    fig, axes = plt.subplots(1, 3, figsize=(15, float(np.clip(3.4 * aspect + 1.2, 2.4, 8.0))),
                             constrained_layout=True)
    plot_field(measured, ax=axes[0], scene=scene, title="measured D(y, z)")
    plot_field(ref_i, ax=axes[1], scene=scene, title="model D(y, z)")
    plot_field(diff, ax=axes[2], scene=scene, cmap="RdBu_r", vmin=-lim, vmax=lim, title="measured - model",
               label="D diff. (slider = 1)")
    pts = _centre_points(cmp)
    for ax, key in ((axes[0], "measured"), (axes[1], "reference")):
        ax.plot(*pts[key], "w.", ms=3, label="zone centre")
        ax.legend(loc="upper left", fontsize=7)
    if title:
        fig.suptitle(title)
    return fig


def write_comparison(measured, reference, out, *, scene=None, analysis_summary=None, dataset="",
                     reference_name="model field", title=None, bars=(0.03, 0.3)):
    """Compare a measured field with its reference and write the one-page report.

    Writes into ``out``: ``comparison.png`` (measured, reference and difference side
    by side), ``comparison.json`` (:func:`compare_fields`), ``summary.md`` and
    ``summary.png`` (one page: the numbers, the three maps, zone centre and width
    along the profiles, D(y) profiles).

    Parameters
    ----------
    measured, reference : xarray.Dataset
    out : str or Path
    scene : model.Scene, optional
        Draws the material interfaces.
    analysis_summary : dict, optional
        An MRI analysis summary (``n_scans``, ``slices``, ``tracers_per_scan``,
        ``n_links``, ``links_rejected``, ``outliers_clipped``, ``seconds``) to quote.
    dataset, reference_name, title : str
        Names used in the headings.
    bars : (float, float)
        The quality bars quoted beside the RMS difference and the zone-centre difference.

    Returns
    -------
    dict
        The comparison numbers.
    """
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    check_same_cell(measured, reference)
    # the reference's cell means once: the comparison, both figures and the page read them
    difference = _difference(measured, cell_means(reference, measured))
    ref_i, diff, lim = difference
    cmp = _compare(measured, reference, ref_i)
    title = title or f"{dataset}: measured vs {reference_name}"
    write_json(out / "comparison.json", cmp)
    save_figure(_draw_comparison(measured, difference, cmp, scene=scene, title=title), out / "comparison.png")
    s = analysis_summary or {}
    along = cmp["along"]
    other = "z" if along == "y" else "y"
    prof = "D(y) at each height" if along == "y" else "D(z) in each column y"
    lines = [f"# {title}", ""]
    if s.get("n_scans"):
        lines += [f"Measured D(y, z) from {s.get('n_scans', '?')} MRI scans ({s.get('slices', '?')} slices each) "
                  f"against the {reference_name}.", ""]
    lines += [
        "| quantity | value |", "|---|---|",
        f"| RMS difference of D (cells with data) | **{cmp['rms']:.4f}** over {cmp['n_cells']} cells "
        f"(bar {bars[0]}: {_verdict(cmp['rms'], bars[0])}) |",
        f"| largest difference of D in a cell | {cmp['max_abs']:.3f} |",
        f"| zone centre, largest difference | {cmp['zone_center_max_abs_diff']:.3f} mm "
        f"(bar {bars[1]} mm: {_verdict(cmp['zone_center_max_abs_diff'], bars[1])}) |",
        f"| zone centre, RMS difference | {cmp['zone_center_rms_diff']:.3f} mm |",
    ]
    if s.get("n_scans"):
        tps = s.get("tracers_per_scan", [])
        sec = s.get("seconds", {})
        lines += [
            f"| tracers located per scan | {min(tps) if tps else 0} - {max(tps) if tps else 0} |",
            f"| links | {s.get('n_links', 0)} ({s.get('links_rejected', 0)} rejected candidates, "
            f"{s.get('outliers_clipped', 0)} outliers clipped in cells) |",
            f"| analysis time (locate, link, bin; reading and writing not included) | "
            f"{sec.get('total', float('nan')):.1f} s (locate {sec.get('locate', float('nan')):.1f} s, "
            f"link {sec.get('link', float('nan')):.1f} s) |",
        ]
    lines += ["", f"Zone centre from erf fits of {prof} (the model's cell means fitted at the measured cells "
              "with the measured weights):", "",
              f"| {other} (mm) | measured (mm) | model (mm) | difference (mm) | width measured (mm) | width model (mm) |",
              "|---|---|---|---|---|---|"]
    for r in cmp["zone_center_diff"]:
        lines.append(f"| {r[other]:.1f} | {r['measured']:.2f} | {r['reference']:.2f} | {r['diff']:+.3f} | "
                     f"{_width_text(r, 'measured')} | {_width_text(r, 'reference')} |")
    step = np.median(np.diff(measured[along].values)) if measured[along].size > 1 else float("nan")
    lines += ["", f"Measured widths include the broadening by the binning (cells of {step:.2f} mm along "
              f"{along}); they are upper bounds where the model zone is narrower than a cell.", "",
              "Figures: `comparison.png` (measured, model, difference) and `summary.png` (this page)."]
    text = "\n".join(lines) + "\n"
    write_text(out / "summary.md", text)

    fig = plt.figure(figsize=(15, 9.5))
    gs = fig.add_gridspec(3, 3, height_ratios=[0.2, 0.8, 0.8], hspace=0.45, wspace=0.6)
    axt = fig.add_subplot(gs[0, :])
    axt.axis("off")
    txt = (f"{title}\n"
           f"RMS difference of D: {cmp['rms']:.4f} over {cmp['n_cells']} cells (bar {bars[0]}: "
           f"{_verdict(cmp['rms'], bars[0])})\n"
           f"zone centre: max |diff| {cmp['zone_center_max_abs_diff']:.3f} mm, "
           f"RMS {cmp['zone_center_rms_diff']:.3f} mm (bar {bars[1]} mm on the max: "
           f"{_verdict(cmp['zone_center_max_abs_diff'], bars[1])})\n")
    if s.get("n_scans"):
        txt += (f"{s.get('n_scans', '?')} scans x {s.get('slices', '?')} slices; {s.get('n_links', 0)} links; "
                f"analysis {s.get('seconds', {}).get('total', float('nan')):.1f} s (locate, link, bin)")
    axt.text(0.0, 1.0, txt, va="top", ha="left", fontsize=11, family="monospace")
    a1, a2, a3 = (fig.add_subplot(gs[1, i]) for i in range(3))
    plot_field(measured, ax=a1, scene=scene, title="measured D")
    plot_field(ref_i, ax=a2, scene=scene, title=reference_name)
    plot_field(diff, ax=a3, scene=scene, cmap="RdBu_r", vmin=-lim, vmax=lim, title="measured - model",
               label="D diff. (slider = 1)")
    fixed = [r[other] for r in cmp["zone_center_diff"]]
    for col, (key_m, key_r, lab) in enumerate((("measured", "reference", "zone centre"),
                                                ("width_measured", "width_reference", "zone width"))):
        ax = fig.add_subplot(gs[2, col])
        for key, style, name in ((key_m, "o", "measured"), (key_r, "-", "model")):
            v = [r[key] for r in cmp["zone_center_diff"]]
            if along == "y":
                ax.plot(v, fixed, style, ms=3, label=name)
                ax.set_xlabel(f"{lab}{' y' if col == 0 else ''} (mm)")
                ax.set_ylabel("z (mm)")
            else:
                ax.plot(fixed, v, style, ms=3, label=name)
                ax.set_xlabel("y (mm)")
                ax.set_ylabel(f"{lab}{' z' if col == 0 else ''} (mm)")
        ax.legend(fontsize=7)
        ax.set_title(f"{lab} (erf fits of D({along}))")
    b3 = fig.add_subplot(gs[2, 2])
    plot_profiles(measured, ax=b3, n=4, truth=ref_i)
    b3.legend(fontsize=6)
    save_figure(fig, out / "summary.png", dpi=100)
    return cmp
