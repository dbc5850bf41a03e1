"""The report of a fitted series (:func:`model.series_fit.fit_series`): what
``pipelines/fit_series.py`` writes.

:func:`write_series_report` writes into a folder

- ``report.html``: one self-contained page (figures embedded as base64 PNG, tables, every
  number with its uncertainty, the command and versions that made it; opens from disk);
- ``report.json``: every number of the page with its uncertainty (the page's numbers
  carry their key in it, :mod:`model.html`);
- ``summary.md``: the headline numbers (friction ratio, h_c / y_c, a/d) and the table of
  experiments;
- ``calibration_MATERIAL.json`` for each a/d calibration run (not reused; the second of
  a material ``calibration_MATERIAL_2.json``, and so on): a series file
  names it as ``report`` to reuse it;
- the figures as PNG and PDF: ``fig7`` (sin beta against h, Fig. 7 of the paper; the
  open cells' exit sine against y), ``paths`` (zone centre lines, measured and model),
  ``widths`` (zone widths), ``fractions`` (branch fractions and the switch), ``ratio``
  (the friction-ratio estimates) and, with a calibration, ``calibration`` (a/d).
"""

from __future__ import annotations

import io
import math
import platform
import sys
import textwrap
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from granmri.report import atomic_write, figure_problems, write_json, write_text
from model import html as H
from model.fit import Estimate, Z_BAR

__all__ = ["series_document", "series_figures", "write_series_report", "versions", "plot_calibration", "format_estimate"]

FIGURES = ("fig7", "paths", "widths", "fractions", "ratio", "calibration")

#: The friction-ratio estimators of the report's headline, and its diagnostics: the raw
#: narrow-band fit (its gap to the fluctuating zone, measured on the model field, is what
#: (b) divides out) and the closed form without its systematic error.
HEADLINE = (("angle", "(a) closed form 1/sin(beta), closed cells below h_c (error: stat and the closed form's "
                      "bias on the scene measured on its model field)"),
            ("band_corrected", "(b) narrow-band path fit to the centre lines, its bias measured on the Monte "
                               "Carlo model field of the scene and divided out"),
            ("mc", "(c) Monte Carlo surrogate"))
DIAGNOSTICS = (("band", "diagnostic: (b) raw, the narrow band's path fitted without the model correction"),
               ("angle_raw", "diagnostic: (a) with its statistical error only"))


_CALIBRATION_CAVEAT = ("The a/d error is the measured width's (the scatter of its rows) and the Monte Carlo "
                       "trials' (the jackknife over each trial's independent sub-ensembles, their meshes' "
                       "disorder included), propagated through the fit of log width against log a/d; its "
                       "trials' part matches the seed-to-seed spread of the calibrated a/d "
                       "(benchmarks/bench_calibration_spread.py, docs/fit-estimators.md). It is the error of "
                       "the a/d that makes the model's zone as wide as the measured one. A synthetic field "
                       "inherits its truth's own Monte Carlo offset in width (the truth is one finite "
                       "ensemble), which no estimator reading that field can see: against a synthetic truth's "
                       "a/d, add it (docs/fit-estimators.md).")


def format_estimate(e) -> str:
    """``"value +- error"`` (3 decimals) of a report.json estimate, ``"n/a"`` when it has
    no value: the programs' one-line summaries."""
    v = e["value"]
    return "n/a" if v is None or v != v else f"{v:.3f} +- {e['error']:.3f}"

def versions() -> dict:
    """Python, the platform and the versions of granmri and the libraries behind the report."""
    import matplotlib
    import numba
    import pandas
    import scipy
    import xarray

    import granmri

    out = {"granmri": granmri.__version__, "python": sys.version.split()[0], "platform": platform.platform(),
           "numpy": np.__version__, "scipy": scipy.__version__, "pandas": pandas.__version__,
           "xarray": xarray.__version__, "matplotlib": matplotlib.__version__, "numba": numba.__version__}
    try:
        import subprocess

        root = Path(__file__).resolve().parents[1]
        r = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty"], capture_output=True,
                           text=True, timeout=5)
        if r.returncode == 0:
            out["git"] = r.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def _est(e: Estimate | None):
    if e is None:
        return {"value": None, "error": None, "method": "", "note": "not computed", "n": 0}
    return e.to_dict()


def _angle(a):
    inv, inv_e = a.inverse_sine
    return {"angle_deg": {"value": math.degrees(a.angle), "error": math.degrees(a.angle_err)},
            "sine": {"value": a.sine, "error": a.sine_err}, "inverse_sine": {"value": inv, "error": inv_e},
            "points": a.points}


def _records(df):
    return [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in r.items()}
            for r in df.to_dict("records")]


def _mean_width(meas):
    return _est(meas.mean_width)


def series_document(fit, *, command="", figures=()) -> dict:
    """The ``report.json`` document of a :class:`~model.series_fit.SeriesFit`: every
    number with its uncertainty (``{"value", "error"}``), the command and the versions."""
    spec = fit.spec
    exps = []
    for x in fit.experiments:
        m, mm = x.measurement, x.model
        rb = x.ratio_band
        exps.append({
            "name": x.spec.name, "method": x.spec.method, "field": str(x.spec.field), "scene": m.scene.name,
            "seed": x.spec.seed, "cell": m.scene.cell, "along": m.along,
            "interface_mm": m.interface,
            "position_mm": m.interface if m.scene.cell == "closed" else m.interface - m.scene.split,
            "fraction": _est(m.fraction), "branch": m.branch_name,
            "angles": {k: _angle(a) for k, a in m.angles.items()},
            "mean_width_mm": _mean_width(m),
            "notes": list(m.notes),
            "ratio_angle": {**_est(x.ratio_angle), "systematic": x.systematic.get("angle", 0.0)},
            "ratio_angle_raw": _est(x.ratio_angle_raw),
            "ratio_angle_model": _est(x.ratio_angle_model),
            "ratio_band": {**_est(rb.estimate), "ratios": rb.ratios.tolist(), "chi2": rb.chi2.tolist(),
                           "points": rb.points, "cost_s": rb.cost_s, "resolution_mm": rb.resolution},
            "ratio_band_model": {**_est(x.ratio_band_model.estimate), "cost_s": x.ratio_band_model.cost_s},
            "ratio_band_corrected": {**_est(x.ratio_band_corrected),
                                     "systematic": x.systematic.get("band_corrected", 0.0)},
            "ratio_mc": {**_est(x.ratio_mc), **x.mc_info} if x.ratio_mc is not None else _est(None),
            "model": {"fraction": _est(mm.fraction), "angles": {k: _angle(a) for k, a in mm.angles.items()},
                      "mean_width_mm": _mean_width(mm), "cache_hit": x.model_cache_hit,
                      "cost_s": x.model_cost_s},
            "comparison": {"centre": x.comparison.centre_summary,
                           "quantities": [d.to_dict() for d in x.comparison.quantities]},
            "centre_line": _records(m.centre),
            "model_centre_line": _records(mm.centre),
            "branches": _records(m.branches.table),
            "widths": _records(m.widths),
            "measure_cost_s": x.measure_cost_s,
        })
    sw = {}
    for cell, e in fit.switch.items():
        sw[cell] = {k: (_est(v) if isinstance(v, Estimate) else v) for k, v in e.items()}
    cals = []
    for c in fit.calibrations:
        cals.append({"material": c.material, "a_over_d": _est(c.estimate), "scene_a_over_d": c.scene_value,
                     "width_measured_mm": {"value": c.width_measured, "error": c.width_measured_err},
                     "a_over_d_err_trials": c.error_trials,
                     "exponent": c.exponent, "trials": c.trials, "source": c.source, "cost_s": c.cost_s,
                     "compute_s": c.compute_s, "cache_hit": c.cache_hit,
                     "z_range_mm": list(c.z_range) if c.z_range else None,
                     "deviation": (None if not c.scene_value else {
                         "relative_pct": 100 * (c.estimate.value / c.scene_value - 1),
                         "sigmas": (c.estimate.value - c.scene_value) / c.estimate.error
                         if c.estimate.error and c.estimate.error > 0 else None})})
    return {
        "title": spec.title, "series_file": str(spec.path),
        "generated_utc": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "command": command, "versions": versions(),
        "model": vars(spec.model), "surrogate": fit.surrogate,
        "friction_ratio": {k: _est(v) for k, v in fit.ratio.items()},
        "switch": sw, "calibration": cals, "experiments": exps, "timings_s": fit.timings,
        "z_bar": Z_BAR, "figures": list(figures), "warnings": list(getattr(fit, "warnings", ())),
    }


# ------------------------------------------------------------------ figures
def _cells(fit, cell):
    return [x for x in fit.experiments if x.measurement.scene.cell == cell]


def _pos(x):
    m = x.measurement
    return m.interface if m.scene.cell == "closed" else m.interface - m.scene.split


_MARK = {"mri": "o", "excavation": "s"}


def _fig7(fit, doc):
    import matplotlib.pyplot as plt

    closed, opened = _cells(fit, "closed"), _cells(fit, "open")
    n = 1 + bool(opened)
    fig, axes = plt.subplots(1, n, figsize=(6.2 * n, 4.6), squeeze=False)
    ax = axes[0, 0]
    ratio = doc["friction_ratio"]["scene"]["value"]
    model_drawn = set()
    for x in closed:
        if not x.measurement.fraction.value >= 0.5:
            continue   # the D = 1/2 line follows the branch that stayed: not an angle of incidence
        h = _pos(x)
        srcs = [(x.measurement, "C0")] + ([(x.model, "C1")] if h not in model_drawn else [])
        model_drawn.add(h)
        for side, dx in (("incidence_left", -0.12), ("incidence_right", 0.12)):
            for src, col in srcs:
                off = dx + (0.05 if x.spec.method == "excavation" else -0.05) if col == "C0" else dx
                a = src.angles.get(side)
                if a is not None:
                    ax.errorbar(h + off + (0.25 if col == "C1" else 0), a.sine, yerr=a.sine_err,
                                fmt=_MARK.get(x.spec.method, "o") if col == "C0" else "^", color=col, ms=4,
                                mfc="white" if side == "incidence_right" else col)
    if ratio:
        ax.axhline(1 / ratio, color="k", lw=1, ls="--")
    ra = fit.ratio["angle"]
    if ra.ok:
        ax.axhspan(1 / (ra.value + ra.error), 1 / (ra.value - ra.error), color="C0", alpha=0.15, lw=0)
    ax.errorbar([], [], yerr=[], fmt="o", color="C0", label="measured (filled: left, open: right)")
    ax.errorbar([], [], yerr=[], fmt="^", color="C1", label="Monte Carlo model")
    ax.plot([], [], "k--", label="mu_l / mu_h of the scenes")
    if ra.ok:
        ax.fill_between([], [], color="C0", alpha=0.15, label="1 / fitted ratio (closed form)")
    ax.set_xlabel("layer thickness h (mm)")
    ax.set_ylabel("sin(beta) (from the normal)")
    ax.set_title("closed cells: angle of incidence below the interface (paper Fig. 7)\n"
                 "(experiments whose zone escaped: fraction >= 1/2)", fontsize=10)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_ylim(0.3, 1.08)
    if opened:
        ax = axes[0, 1]
        model_drawn = set()
        for x in opened:
            if not x.measurement.fraction.value >= 0.5:
                continue
            y = _pos(x)
            srcs = [(x.measurement, "C0", _MARK.get(x.spec.method, "o"))]
            if y not in model_drawn:
                srcs.append((x.model, "C1", "^"))
            model_drawn.add(y)
            for src, col, mk in srcs:
                a = src.angles.get("exit")
                if a is not None:
                    ax.errorbar(y + (0.08 if col == "C1" else 0) + (0.04 if x.spec.method == "excavation" else 0),
                                a.sine, yerr=a.sine_err, fmt=mk, color=col, ms=4)
        if ratio:
            ax.axhline(1 / ratio, color="k", lw=1, ls="--", label="mu_l / mu_h (total reflection)")
        ax.errorbar([], [], yerr=[], fmt="o", color="C0", label="measured")
        ax.errorbar([], [], yerr=[], fmt="^", color="C1", label="Monte Carlo model")
        ax.set_xlabel("interface distance from the split y (mm)")
        ax.set_ylabel("sin(exit angle) (from the normal)")
        ax.set_title("open cells: angle at which the zone leaves the split\n(bent fraction >= 1/2)", fontsize=10)
        ax.legend(fontsize=7, loc="lower left")
        ax.set_ylim(0.3, 1.08)
    fig.tight_layout()
    return fig


def _broken(u, v, jump=2.0, gap=None):
    """A line through (u, v) broken (NaN) where v jumps by more than ``jump`` mm (a profile
    whose centre moves to the other branch) or, with ``gap``, where u skips more than
    ``gap`` mm (profiles without a value in between)."""
    if u.size < 2:
        return u, v
    bad = np.abs(np.diff(v)) > jump
    if gap is not None:
        bad |= np.diff(u) > gap
    k = np.nonzero(bad)[0] + 1
    return np.insert(u, k, np.nan), np.insert(v, k, np.nan)


def _paths(fit, what="centre"):
    import matplotlib.pyplot as plt

    cells = [c for c in ("closed", "open") if _cells(fit, c)]
    fig, axes = plt.subplots(1, len(cells), figsize=(6.5 * len(cells), 5), squeeze=False)
    for ax, cell in zip(axes[0], cells):
        xs = _cells(fit, cell)
        pos = sorted({_pos(x) for x in xs})
        cmap = plt.get_cmap("viridis")
        col = {p: cmap(0.85 * k / max(1, len(pos) - 1)) for k, p in enumerate(pos)}
        drawn = set()
        for x in xs:
            m, mm, c = x.measurement, x.model, col[_pos(x)]
            mk = _MARK.get(x.spec.method, "o")
            if what == "centre":
                t = m.branches.table
                for cc, ce in (("centre_1", "centre_1_err"), ("centre_2", "centre_2_err")):
                    ok = np.isfinite(t[cc].to_numpy(float))
                    if ok.any():
                        u, v, e = t["other"][ok], t[cc][ok], t[ce][ok]
                        if cell == "closed":
                            ax.errorbar(u, v, yerr=e, fmt=mk, ms=2.5, color=c, elinewidth=0.6)
                        else:
                            ax.errorbar(v, u, xerr=e, fmt=mk, ms=2.5, color=c, elinewidth=0.6)
                if _pos(x) not in drawn:
                    tm = mm.branches.table
                    for cc in ("centre_1", "centre_2"):
                        ok = np.isfinite(tm[cc].to_numpy(float))
                        if ok.any():
                            u, v = _broken(tm["other"][ok].to_numpy(float), tm[cc][ok].to_numpy(float))
                            ax.plot(*((u, v) if cell == "closed" else (v, u)), "-", color=c, lw=1.1)
            else:
                w, wm = m.widths, mm.widths
                ax.errorbar(w["other"], w["width"], yerr=w["width_err"], fmt=mk, ms=2.5, color=c, elinewidth=0.6)
                if _pos(x) not in drawn:
                    u = np.asarray(wm["other"], float)
                    step = float(np.median(np.diff(u))) if u.size > 1 else 1.0
                    ax.plot(*_broken(u, np.asarray(wm["width"], float), jump=np.inf, gap=2.5 * step), "-",
                            color=c, lw=1.1)
            drawn.add(_pos(x))
        for p in pos:
            ax.plot([], [], "-", color=col[p], label=f"{'h' if cell == 'closed' else 'y'} = {p:g} mm")
        ax.plot([], [], "o", color="0.4", ms=3, label="measured (MRI o, excavation s)")
        ax.plot([], [], "-", color="0.4", label="Monte Carlo model")
        sc = xs[0].measurement.scene
        if what == "centre":
            if cell == "closed":
                ax.set_xlim(0, sc.width)
                ax.set_ylim(0, min(sc.height, 1.6 * max(pos) + 4))
                ax.set_xlabel("y (mm)")
                ax.set_ylabel("zone centre z (mm)")
                ax.set_title("closed cells: zone centre z(y), both branches", fontsize=10)
            else:
                ax.set_xlim(sc.split - 2, sc.width)
                ax.set_ylim(0, sc.height)
                ax.set_xlabel("zone centre y (mm)")
                ax.set_ylabel("z (mm)")
                ax.set_title("open cells: zone centre y(z), both branches", fontsize=10)
        else:
            ax.set_xlabel("y (mm)" if cell == "closed" else "height z (mm)")
            ax.set_ylabel("erf zone width (mm)")
            ax.set_title(f"{cell} cells: zone width (profiles with one step)", fontsize=10)
        ax.legend(fontsize=7, loc="lower right" if (cell == "open" and what == "centre") else "best")
    fig.tight_layout()
    return fig


def _fractions(fit):
    import matplotlib.pyplot as plt

    cells = [c for c in ("closed", "open") if _cells(fit, c)]
    fig, axes = plt.subplots(1, len(cells), figsize=(6.2 * len(cells), 4.4), squeeze=False)
    for ax, cell in zip(axes[0], cells):
        xs = _cells(fit, cell)
        for x in xs:
            off = 0.06 if x.spec.method == "excavation" else 0.0
            f = x.measurement.fraction
            ax.errorbar(_pos(x) + off, f.value, yerr=f.error, fmt=_MARK.get(x.spec.method, "o"), color="C0", ms=4)
            g = x.model.fraction
            ax.errorbar(_pos(x) + 0.15, g.value, yerr=g.error, fmt="^", color="C1", ms=4)
        sw = fit.switch.get(cell, {})
        for key, col, lab in (("measured", "C0", "switch, measured"), ("model_mc", "C1", "switch, Monte Carlo"),
                              ("narrow_band", "C2", "narrow band"), ("closed_form", "C3", "closed form")):
            e = sw.get(key)
            if isinstance(e, Estimate) and e.ok:
                ax.axvline(e.value, color=col, lw=1, ls="-" if key in ("measured", "model_mc") else ":",
                           label=f"{lab} {e.value:.2f} mm")
                if e.error > 0:
                    ax.axvspan(e.value - e.error, e.value + e.error, color=col, alpha=0.12, lw=0)
        ax.axhline(0.5, color="0.6", lw=0.6)
        ax.errorbar([], [], yerr=[], fmt="o", color="C0", label="measured (MRI o, excavation s)")
        ax.errorbar([], [], yerr=[], fmt="^", color="C1", label="Monte Carlo model")
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel("layer thickness h (mm)" if cell == "closed" else "interface distance from the split y (mm)")
        ax.set_ylabel(f"{'escaped' if cell == 'closed' else 'bent'} fraction (of the bands)")
        ax.set_title(f"{cell} cells: branch fraction and where the series switches", fontsize=10)
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def _ratio(fit):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * len(fit.experiments) + 3), 5.2))
    names = [x.spec.name for x in fit.experiments]
    k = np.arange(len(names))
    for j, (key, col, lab) in enumerate((("angle", "C0", "(a) closed form 1/sin(beta)"),
                                         ("band", "C2", "(b) raw narrow-band fit (diagnostic)"),
                                         ("band_corrected", "C3", "(b) narrow-band fit, corrected on the model"),
                                         ("mc", "C4", "(c) Monte Carlo surrogate"))):
        vals = []
        for x in fit.experiments:
            e = {"angle": x.ratio_angle, "band": x.ratio_band.estimate, "band_corrected": x.ratio_band_corrected,
                 "mc": x.ratio_mc}[key]
            vals.append((e.value, e.error) if e is not None and e.ok else (np.nan, np.nan))
        v = np.array(vals, float).reshape(-1, 2)
        if np.isfinite(v[:, 0]).any():
            ax.errorbar(k + 0.12 * (j - 1.5), v[:, 0], yerr=v[:, 1], fmt="o", color=col, ms=4, label=lab)
        c = fit.ratio[key]
        if c.ok:
            ax.axhspan(c.value - c.error, c.value + c.error, color=col, alpha=0.15, lw=0)
    s = fit.ratio["scene"]
    ax.axhline(s.value, color="k", ls="--", lw=1, label=f"the scenes' mu_h/mu_l = {s.value:.4f}")
    ax.set_xticks(k)
    ax.set_xticklabels(names, rotation=90, fontsize=7)
    ax.set_xlabel("experiment (-)")
    ax.set_ylabel("mu_h / mu_l (-)")
    ax.set_title("friction ratio per experiment (bands: combined, 1 sigma)", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def plot_calibration(ax, *, material, a_over_d, a_over_d_err, trials=None, exponent=None, width=None,
                     width_err=None, scene_value=None, source=""):
    """The a/d calibration on ``ax``: the Monte Carlo trials' zone width against a/d
    (log-log, ``trials``: records with ``a_over_d``, ``width``, ``width_err``; omitted for a
    reused calibration without them) with the fitted law, the measured width, the
    fitted a/d with its error and the scene's value."""
    if trials:
        ad = np.array([t["a_over_d"] for t in trials])
        w = np.array([t["width"] for t in trials])
        we = np.array([t["width_err"] for t in trials])
        ax.errorbar(ad, w, yerr=we, fmt="o", color="C1", label="Monte Carlo trials")
        if exponent:   # the fit of model.montecarlo.calibrate.fit_power_law: log w quadratic in log a/d
            deg = 2 if ad.size >= 3 else 1
            c = np.polyfit(np.log(ad), np.log(w), deg, w=w / np.maximum(we, 1e-9))
            xx = np.geomspace(ad.min() * 0.8, ad.max() * 1.25, 50)
            ax.plot(xx, np.exp(np.polyval(c, np.log(xx))), "-", color="C1", lw=0.8,
                    label=f"fit, log w {'quadratic' if deg == 2 else 'linear'} in log a/d "
                          f"(exponent {exponent:.2f} at the fit)")
        ax.set_xscale("log")
        ax.set_yscale("log")
    if width is not None:
        ax.axhline(width, color="C0", lw=1, label="measured width")
        if width_err:
            ax.axhspan(width - width_err, width + width_err, color="C0", alpha=0.15, lw=0)
    ax.axvline(a_over_d, color="C2", lw=1, label=f"fitted a/d = {H.format_value(a_over_d, a_over_d_err)}")
    if a_over_d_err and np.isfinite(a_over_d_err):
        ax.axvspan(max(a_over_d - a_over_d_err, 1e-3), a_over_d + a_over_d_err, color="C2", alpha=0.15, lw=0)
    if scene_value:
        ax.axvline(scene_value, color="k", ls="--", lw=1, label=f"scene a/d = {scene_value:g}")
    ax.set_xlabel("a/d (-)")
    ax.set_ylabel("erf zone width (mm)")
    short = textwrap.shorten(source, 70, placeholder=" ...") if source else ""   # at a word: "1000", not "100"
    ax.set_title(f"a/d of {material}" + (f"\n({short})" if short else ""), fontsize=9)
    ax.legend(fontsize=7, loc="best")
    return ax


def _calibration(fit):
    import matplotlib.pyplot as plt

    cals = fit.calibrations
    fig, axes = plt.subplots(1, len(cals), figsize=(6 * len(cals), 4.4), squeeze=False)
    for ax, c in zip(axes[0], cals):
        plot_calibration(ax, material=c.material, a_over_d=c.estimate.value, a_over_d_err=c.estimate.error,
                         trials=c.trials, exponent=c.exponent, width=c.width_measured,
                         width_err=c.width_measured_err, scene_value=c.scene_value, source=c.source)
    fig.tight_layout()
    return fig


def series_figures(fit, doc):
    """The report's matplotlib figures, by name (``calibration`` only with a calibration)."""
    figs = {"fig7": _fig7(fit, doc) if _cells(fit, "closed") or _cells(fit, "open") else None,
            "paths": _paths(fit, "centre"), "widths": _paths(fit, "width"), "fractions": _fractions(fit),
            "ratio": _ratio(fit)}
    if fit.calibrations:
        figs["calibration"] = _calibration(fit)
    return {k: v for k, v in figs.items() if v is not None}


# ------------------------------------------------------------------ the page
def _n(doc_key, e, unit="", digits=None):
    if isinstance(e, dict):
        return H.number(doc_key, e.get("value"), e.get("error"), unit=unit, digits=digits)
    return H.number(doc_key, e, None, unit=unit, digits=digits)


def _headline(doc):
    fr = doc["friction_ratio"]
    rows = []
    for key, lab in HEADLINE + DIAGNOSTICS + (("scene", "the scenes' own mu_h / mu_l"),):
        e = fr[key]
        rows.append([H.text(lab), _n(f"friction_ratio.{key}", e), H.text(e.get("note", ""))])
    return rows


def _html(doc, pngs, summary_md):
    parts = []
    parts.append(f"<p>Series file <code>{H.text(doc['series_file'])}</code>, written "
                 f"{H.text(doc['generated_utc'])}. Every number is followed by its standard error; "
                 f"numbers carry their key in <code>report.json</code>.</p>")
    if doc.get("warnings"):
        parts.append("<h2>Warnings</h2>")
        parts.append("<ul>" + "".join(f"<li>{H.text(w)}</li>" for w in doc["warnings"]) + "</ul>")
    parts.append("<h2>Friction ratio mu_h / mu_l</h2>")
    parts.append(H.table(["estimator", "mu_h / mu_l", "note"], _headline(doc)))
    if _band_gap(doc):
        parts.append(f"<p class=\"note\">{H.text(_band_gap(doc))}</p>")
    parts.append("<h2>Where the series switches branch</h2>")
    rows = []
    for cell, sw in doc["switch"].items():
        what = "h_c (layer thickness)" if cell == "closed" else "y_c (distance from the split)"
        for key, lab in (("measured", "measured (branch fraction through 1/2)"),
                         ("model_mc", "Monte Carlo model fields"), ("narrow_band", "narrow band (bisection)"),
                         ("closed_form", "closed form")):
            if key in sw:
                rows.append([H.text(what), H.text(lab), _n(f"switch.{cell}.{key}", sw[key], "mm"),
                             H.text(sw[key].get("method", "") + (" - " + sw[key]["note"] if sw[key].get("note") else ""))])
    parts.append(H.table(["quantity", "from", "value", "how"], rows))
    if doc["calibration"]:
        parts.append("<h2>a/d calibration</h2>")
        rows = []
        for i, c in enumerate(doc["calibration"]):
            rows.append([H.text(c["material"]), _n(f"calibration.{i}.a_over_d", c["a_over_d"]),
                         _n(f"calibration.{i}.scene_a_over_d", c["scene_a_over_d"]),
                         (_n(f"calibration.{i}.deviation.relative_pct", c["deviation"]["relative_pct"], "%", digits=1)
                          + ", " + _n(f"calibration.{i}.deviation.sigmas", c["deviation"]["sigmas"], "sigma", digits=1))
                         if c.get("deviation") and c["deviation"].get("sigmas") is not None else "",
                         _n(f"calibration.{i}.width_measured_mm", c["width_measured_mm"], "mm"),
                         H.text(c["source"]), _n(f"calibration.{i}.cost_s", c["cost_s"], "s", digits=1)])
        parts.append(H.table(["material", "a/d fitted", "a/d of the scene", "deviation", "measured width", "source",
                              "cost"], rows))
        parts.append(f"<p>{H.text(_CALIBRATION_CAVEAT)}</p>")
    for name in FIGURES:
        if name in pngs:
            parts.append(f"<h3>Figure: {name}</h3>" + H.image(pngs[name], name))
    parts.append("<h2>Experiments</h2>")
    parts.append(f"<p class=\"note\">Each model difference is divided by sqrt(err_measured^2 + err_model^2): "
                 f"the model's own Monte Carlo noise counts, and so does a synthetic field's truth's "
                 f"({H.text(_OWN_NOISE)}). Verdict <i>consistent</i> when |z| &lt;= "
                 f"{doc['z_bar']:g}.</p>")
    rows = []
    for i, x in enumerate(doc["experiments"]):
        k = f"experiments.{i}"
        rows.append([H.text(x["name"]), H.text(x["method"]), H.text(x["scene"]),
                     _n(f"{k}.position_mm", x["position_mm"], "mm", digits=2),
                     _n(f"{k}.fraction", x["fraction"]), _n(f"{k}.model.fraction", x["model"]["fraction"]),
                     _n(f"{k}.ratio_angle", x["ratio_angle"]),
                     _n(f"{k}.ratio_band_corrected", x["ratio_band_corrected"]), _n(f"{k}.ratio_band", x["ratio_band"]),
                     _n(f"{k}.ratio_mc", x["ratio_mc"]),
                     H.text(x["comparison"]["centre"]["verdict"])])
    parts.append(H.table(["experiment", "method", "scene", "h or y", "branch fraction", "model fraction",
                          "ratio (a)", "ratio (b)", "ratio (b) raw", "ratio (c)", "centre line vs model"], rows))
    for i, x in enumerate(doc["experiments"]):
        k = f"experiments.{i}"
        parts.append(f"<h3>{H.text(x['name'])}: {H.text(x['method'])}, scene {H.text(x['scene'])}</h3>")
        parts.append(f"<p class=\"note\">field <code>{H.text(x['field'])}</code>; seed {H.text(x['seed'])}; "
                     f"profiles along {H.text(x['along'])}; {H.text('; '.join(x['notes']))}</p>")
        rows = []
        for a, v in x["angles"].items():
            mv = x["model"]["angles"].get(a)
            rows.append([H.text(f"{a}: sin"), _n(f"{k}.angles.{a}.sine", v["sine"]),
                         _n(f"{k}.model.angles.{a}.sine", mv["sine"]) if mv else "n/a", ""])
            rows.append([H.text(f"{a}: angle from the normal"), _n(f"{k}.angles.{a}.angle_deg", v["angle_deg"], "deg"),
                         _n(f"{k}.model.angles.{a}.angle_deg", mv["angle_deg"], "deg") if mv else "n/a", ""])
        rows.append([H.text(f"{x['branch']} fraction"), _n(f"{k}.fraction", x["fraction"]),
                     _n(f"{k}.model.fraction", x["model"]["fraction"]), H.text(x["fraction"]["note"])])
        rows.append([H.text("mean zone width"), _n(f"{k}.mean_width_mm", x["mean_width_mm"], "mm"),
                     _n(f"{k}.model.mean_width_mm", x["model"]["mean_width_mm"], "mm"), ""])
        parts.append(H.table(["quantity", "measured", "model", "note"], rows))
        rows = []
        for j, d in enumerate(x["comparison"]["quantities"]):
            q = f"{k}.comparison.quantities.{j}"
            cls = "ok" if d["verdict"] == "consistent" else "bad"
            rows.append([H.text(d["quantity"]), _n(q, d),
                         _n(f"{q}.z", d["z"], digits=2), f"<span class=\"{cls}\">{H.text(d['verdict'])}</span>"])
        c = x["comparison"]["centre"]
        cls = "ok" if c["verdict"] == "consistent" else "bad"
        rows.append([H.text(f"centre line ({c['n']} profiles): RMS difference, mm"),
                     _n(f"{k}.comparison.centre.rms_difference", c["rms_difference"], "mm", digits=3),
                     _n(f"{k}.comparison.centre.max_abs_z", c["max_abs_z"], digits=2) + " (largest |z|)",
                     f"<span class=\"{cls}\">{H.text(c['verdict'])}</span>"])
        parts.append(H.table(["measured - model", "difference", "z", "verdict"], rows))
        rb = x["ratio_band"]
        rows = [[H.text("(a) closed form"), _n(f"{k}.ratio_angle", x["ratio_angle"]), H.text(x["ratio_angle"]["note"])],
                [H.text("(a) on the model field (ratio known)"), _n(f"{k}.ratio_angle_model", x["ratio_angle_model"]),
                 H.text(x["ratio_angle_model"]["note"])],
                [H.text("(b) narrow-band fit, corrected on the model"),
                 _n(f"{k}.ratio_band_corrected", x["ratio_band_corrected"]), H.text(x["ratio_band_corrected"]["note"])],
                [H.text("(b) raw (diagnostic)"), _n(f"{k}.ratio_band", rb),
                 H.text(rb["note"]) + " (" + _n(f"{k}.ratio_band.cost_s", rb["cost_s"], "s", digits=1) + ")"],
                [H.text("(b) raw on the model field (ratio known)"), _n(f"{k}.ratio_band_model", x["ratio_band_model"]),
                 H.text(x["ratio_band_model"]["note"])],
                [H.text("(c) Monte Carlo surrogate"), _n(f"{k}.ratio_mc", x["ratio_mc"]),
                 H.text(x["ratio_mc"].get("note", ""))]]
        parts.append(H.table(["friction ratio", "mu_h / mu_l", "note"], rows))
    parts.append("<h2>How this page was made</h2>")
    parts.append(f"<pre>{H.text(doc['command'])}</pre>")
    m = doc["model"]
    parts.append(f"<p>Monte Carlo model of each scene: {H.text(m['n'])} realizations, seed {H.text(m['seed'])}, "
                 f"mesh scale {H.text(m['scale'])}, grid {H.text(m['grid'])} mm, mesh policy "
                 f"{H.text(m['mesh_policy'])} (a mesh scale above 1 biases the model: "
                 f"docs/physics-paper-resolution.md). Surrogate: {H.text(doc['surrogate'])}.</p>")
    rows = [[H.text(k), _n(f"timings_s.{k}", v, "s", digits=1)] for k, v in doc["timings_s"].items()]
    parts.append(H.table(["stage", "time"], rows))
    rows = [[H.text(k), H.text(v)] for k, v in doc["versions"].items()]
    parts.append(H.table(["software", "version"], rows))
    parts.append("<h2>summary.md</h2><pre>" + H.text(summary_md) + "</pre>")
    return H.page(doc["title"], "\n".join(parts))


#: How a synthetic field's own Monte Carlo noise enters the comparison (model.fit.compare_experiment).
_OWN_NOISE = ("its truth is a finite ensemble of n_truth realizations, meta.json: its own offsets, n_model / "
              "n_truth times the model's variance, are added to the measured error")


def _band_gap(doc):
    """One sentence: the raw narrow-band fit on the model fields (ratio known), the gap (b)
    corrects."""
    vals = [(x["scene"], x["method"], x["ratio_band_model"]) for x in doc["experiments"]
            if x["ratio_band_model"].get("value") is not None and x["ratio_band_model"]["value"] == x["ratio_band_model"]["value"]]
    if not vals:
        return ""
    seen = {}
    for scene, method, v in vals:   # the model is read at each experiment's cells: one value per method
        seen.setdefault(scene, []).append(f"{v['value']:.3f} ({method})")
    sc = doc["friction_ratio"]["scene"]["value"]
    parts = ", ".join(f"{k} {' / '.join(v)}" for k, v in seen.items())
    return (f"The model gap of the raw narrow-band fit: on the Monte Carlo model fields (mu_h/mu_l = {sc:.4f}), "
            f"read at each experiment's cells, it gives {parts}; the narrow band's least-strength path is not "
            "the fluctuating zone's centre line, and (b) divides that bias out per experiment.")


def _summary_md(doc):
    fr = doc["friction_ratio"]
    f = H.format_value
    lines = [f"# {doc['title']}", "", f"Series `{doc['series_file']}`, {doc['generated_utc']}; "
             f"`{doc['command']}`.", ""]
    if doc.get("warnings"):
        lines += ["## Warnings", ""] + [f"- {w}" for w in doc["warnings"]] + [""]
    lines += ["## Friction ratio mu_h / mu_l", "",
             "| estimator | mu_h / mu_l | note |", "|---|---|---|"]
    sc = fr["scene"]["value"]
    for key, lab in HEADLINE + DIAGNOSTICS + (("scene", "the scenes'"),):
        e = fr[key]
        dev = ""
        if key != "scene" and e["value"] is not None and e["value"] == e["value"] and sc:
            dev = (f"; {100 * (e['value'] / sc - 1):+.1f} % from the scenes', "
                   f"{abs(e['value'] - sc) / e['error']:.1f} sigma" if e["error"] else "")
        lines.append(f"| {lab} | {f(e['value'], e['error'])} | {e.get('note', '')}{dev} |")
    gap = _band_gap(doc)
    if gap:
        lines += ["", gap]
    lines += ["", "## Where the series switches branch", "", "| quantity | from | value (mm) |", "|---|---|---|"]
    for cell, sw in doc["switch"].items():
        what = "h_c" if cell == "closed" else "y_c"
        for key in ("measured", "model_mc", "narrow_band", "closed_form"):
            if key in sw:
                e = sw[key]
                lines.append(f"| {what} | {key.replace('_', ' ')} | {f(e['value'], e['error'])} "
                             f"{'(' + e['note'] + ')' if e.get('note') and e['value'] is None else ''} |")
    lines += ["", "## a/d calibration", ""]
    if doc["calibration"]:
        lines += ["| material | a/d | scene a/d | deviation | measured width (mm) | source |",
                  "|---|---|---|---|---|---|"]
        for c in doc["calibration"]:
            d = c.get("deviation") or {}
            dev = (f"{d['relative_pct']:+.1f} %, {abs(d['sigmas']):.1f} sigma"
                   if d.get("relative_pct") is not None and d.get("sigmas") is not None else "")
            cost = f"{c['cost_s']:.1f} s" + (f"; trials {c['compute_s']:.0f} s when computed"
                                             if c.get("compute_s") is not None and c["compute_s"] == c["compute_s"] else "")
            lines.append(f"| {c['material']} | {f(c['a_over_d']['value'], c['a_over_d']['error'])} | "
                         f"{c['scene_a_over_d']} | {dev} | "
                         f"{f(c['width_measured_mm']['value'], c['width_measured_mm']['error'])}"
                         f" | {c['source']} ({cost}) |")
        lines += ["", _CALIBRATION_CAVEAT, "", "Figure `calibration.png`."]
    else:
        lines.append("No `[[calibration]]` in the series file (none shown).")
    lines += ["", "## Experiments", "",
              "| experiment | method | scene | branch fraction | model | ratio (a) | ratio (b) | ratio (b) raw | ratio (c) "
              "| centre line vs model |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for x in doc["experiments"]:
        c = x["comparison"]["centre"]
        lines.append(f"| {x['name']} | {x['method']} | {x['scene']} | {f(x['fraction']['value'], x['fraction']['error'])}"
                     f" | {f(x['model']['fraction']['value'], x['model']['fraction']['error'])} | "
                     f"{f(x['ratio_angle']['value'], x['ratio_angle']['error'])} | "
                     f"{f(x['ratio_band_corrected']['value'], x['ratio_band_corrected']['error'])} | "
                     f"{f(x['ratio_band']['value'], x['ratio_band']['error'])} | "
                     f"{f(x['ratio_mc']['value'], x['ratio_mc']['error'])} | {c['verdict']} "
                     f"(max abs z {f(c['max_abs_z'], digits=1)}) |")
    lines += ["", f"Centre line vs model: the largest |z| over the profiles, consistent when <= {doc['z_bar']:g}; "
              f"each difference's error holds the measurement's, the model's Monte Carlo noise and a synthetic "
              f"field's truth's ({_OWN_NOISE})."]
    t = doc["timings_s"]
    lines += ["", f"Total {t.get('total_s', float('nan')):.0f} s. Figures: "
              + ", ".join(f"`{n}.png`" for n in doc["figures"]) + " (and PDF); `report.html`, `report.json`.", ""]
    return "\n".join(lines)


def write_series_report(fit, out, *, command="") -> dict:
    """Write the report of ``fit`` into the folder ``out`` (see the module docstring).

    Returns
    -------
    dict
        The ``report.json`` document; ``figure_problems`` lists what
        :func:`granmri.report.figure_problems` found in the figures (empty for figures
        that read).
    """
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = series_document(fit, command=command)
    figs = series_figures(fit, doc)
    pngs, problems = {}, {}
    for name, fig in figs.items():
        p = figure_problems(fig)
        if p:
            problems[name] = p
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)  # tight_layout already: one draw
        pngs[name] = buf.getvalue()
        atomic_write(out / f"{name}.png", lambda tmp, b=pngs[name]: Path(tmp).write_bytes(b))
        atomic_write(out / f"{name}.pdf", lambda tmp, f=fig: f.savefig(tmp, format="pdf"))
        plt.close(fig)
    doc["figures"] = list(figs)
    doc["figure_problems"] = problems
    md = _summary_md(doc)
    write_text(out / "summary.md", md)
    write_json(out / "report.json", doc)
    write_text(out / "report.html", _html(doc, pngs, md))
    seen = {}
    for c in doc["calibration"]:
        if not c["source"].startswith("reused"):
            k = seen[c["material"]] = seen.get(c["material"], 0) + 1
            write_json(out / f"calibration_{c['material']}{'' if k == 1 else f'_{k}'}.json", {
                "material": c["material"], "a_over_d": c["a_over_d"]["value"], "a_over_d_err": c["a_over_d"]["error"],
                "scene_a_over_d": c["scene_a_over_d"], "width_measured_mm": c["width_measured_mm"]["value"],
                "width_measured_err_mm": c["width_measured_mm"]["error"], "exponent": c["exponent"],
                "trials": c["trials"], "source": c["source"]})
    return doc
