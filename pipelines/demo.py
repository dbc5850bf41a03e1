#!/usr/bin/env python3
"""The demo: the toolkit's main job on the embedded default data, written to out/demo/.

Main part (``out/demo/mri/``): the MRI pipeline on the committed synthetic reference
dataset ``data_synthetic/reference/mri_open_y066/`` (20 scans of the open_y066 cell,
rendered from the model field stored beside it as ``field.nc``): tracers located and
linked, D(y, z) measured, compared with the model field (measured, model and
difference side by side; ``summary.md`` and ``summary.png``, one page with the RMS
difference and the zone centres).  The same dataset is then written as the ParaVision
study a scanner would have written (``out/demo/mri/study/``: a TriPilot localizer, the 20
scans at scanner coordinates, int16 with per-frame slope, and one scan of another
geometry; built on the fly by ``data_synthetic.study``) and analysed as a user would,
``analyze_mri.py STUDY --step 2.5 --bottom B`` (``out/demo/mri/study_analysis/``); both
RMS differences from the model field are printed.

Then the series report (``out/demo/series/``): ``fit_series.py`` on the committed synthetic
series ``data_synthetic/series/series.toml`` (18 measured fields: the paper's closed cells
h = 5 ... 14 mm and open cells y = 3.0, 6.6, 9.4 mm, as MRI and as excavation): a table per
experiment, Fig. 7, the zone paths, the friction ratio three ways with error bars and where
the series switches branch, as one self-contained ``report.html`` beside ``summary.md``,
``report.json`` and the figures.  Its Monte Carlo model fields come from the committed cache
``data_synthetic/series/model_cache/`` when that matches the code.

Then: the narrow-band model on the paper's scenes, with a figure per scene and
a summary of the critical thickness and distance (closed form beside numerical).

OUT/ (default out/demo/) is written as a whole at the end: an interrupted run leaves
the previous output or none.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from granmri.cli import check_output, command_line, help_text, output_folder, run_cli  # noqa: E402


MRI_REFERENCE = ROOT / "data_synthetic" / "reference" / "mri_open_y066"
SERIES = ROOT / "data_synthetic" / "series" / "series.toml"
SERIES_MODEL_CACHE = ROOT / "data_synthetic" / "series" / "model_cache"


def mri_demo(out: Path, dataset: Path = MRI_REFERENCE):
    """Analyse the synthetic MRI reference dataset and compare it with its model field.

    Writes ``out/mri/analysis/`` (field.nc, tracks.csv, summary.json, figures) and
    ``out/mri/`` (comparison.png, comparison.json, summary.md, summary.png).
    Returns the comparison numbers.
    """
    import time

    from granmri.fields import load_field
    from granmri.io import read_experiment, read_series
    from granmri.compare import write_comparison
    from granmri.mri import analyze
    from granmri.report import save_mri_analysis

    t0 = time.perf_counter()
    exp = read_experiment(dataset)
    model_field = load_field(dataset / str(exp.meta.get("field", "field.nc")))
    from model import SceneError, load_scene

    try:
        scene = load_scene(str(exp.meta.get("scene", "open_y066")))
    except (FileNotFoundError, SceneError) as exc:  # the maps are drawn without interfaces
        print(f"demo.py: no scene for the interfaces ({exc})")
        scene = None
    series = read_series(dataset)
    res = analyze(series, scene=scene, progress=True)
    summary = save_mri_analysis(res, out / "mri" / "analysis", scene=scene)
    cmp = write_comparison(res.field, model_field, out / "mri", scene=scene, analysis_summary=summary,
                           title=f"MRI demo: {dataset.name} measured vs the model field it was rendered from",
                           dataset=dataset.name)
    print(f"demo.py: MRI {dataset.name}: {summary['n_scans']} scans, {summary['n_links']} links, "
          f"RMS vs model {cmp['rms']:.4f}, zone centre max |diff| {cmp['zone_center_max_abs_diff']:.3f} mm; "
          f"analysis {summary['seconds']['total']:.1f} s (locate, link, bin; {time.perf_counter() - t0:.1f} s "
          "with reading, figures and files)")
    study_demo(out, dataset, model_field, cmp)
    return cmp


def study_demo(out: Path, dataset: Path, model_field, series_cmp):
    """Write ``dataset`` as a ParaVision study and analyse it with ``analyze_mri.py STUDY
    --step 2.5 --bottom B`` and nothing else; print its RMS from the model field beside
    the series' one (``series_cmp``).  Returns the study's comparison numbers."""
    import contextlib
    import io
    import json
    import time

    sys.path.insert(0, str(ROOT / "pipelines"))
    import analyze_mri

    from data_synthetic.study import write_reference_study
    from granmri.compare import compare_fields
    from granmri.fields import load_field

    t0 = time.perf_counter()
    study = write_reference_study(dataset, out / "mri" / "study")
    res_dir = out / "mri" / "study_analysis"
    with contextlib.redirect_stdout(io.StringIO()):   # its "wrote" line names the demo's staging folder
        rc = analyze_mri.main([str(study.path), "--step", "2.5", "--bottom", f"{study.bottom_mm:g}",
                               "-o", str(res_dir)])
    if rc:
        raise RuntimeError(f"analyze_mri.py on the demo study {study.path} failed ({rc})")
    summary = json.loads((res_dir / "summary.json").read_text())
    cmp = compare_fields(load_field(res_dir / "field.nc"), model_field)
    skipped = ", ".join(f"{d['scan']} ({d['reason']})" for d in summary["study"]["skipped"])
    print(f"demo.py: MRI as a ParaVision study ({len(summary['study']['scans'])} scans used; skipped {skipped}): "
          f"RMS vs model {cmp['rms']:.4f} over {cmp['n_cells']} cells (npz series: {series_cmp['rms']:.4f} over "
          f"{series_cmp['n_cells']}; difference {cmp['rms'] - series_cmp['rms']:+.4f}) "
          f"({time.perf_counter() - t0:.1f} s; analysis in mri/study_analysis/)")
    return cmp


def _calibrated_on(source):
    """`` (EXPERIMENT)`` from a calibration's ``source`` ("calibrated on EXPERIMENT/field.nc
    ..."), so that two calibrations of one material are told apart; empty if it names none."""
    import re

    m = re.match(r"calibrated on ([^/\s]+)/", source or "")
    return f" ({m.group(1)})" if m else ""


def series_demo(out: Path, series: Path = SERIES, cache: Path = SERIES_MODEL_CACHE):
    """The series report (``fit_series.py``) of the committed synthetic series: 18 measured
    fields (the paper's closed cells h = 5 ... 14 mm and open cells y = 3.0, 6.6, 9.4 mm, as
    MRI and as excavation) beside their Monte Carlo model, the friction ratio three ways and
    the branch switch, in ``out/series/`` (report.html, summary.md, report.json, figures).
    The Monte Carlo fields are read from the model cache ``cache`` (:func:`main` passes a
    temporary copy of the committed one) when it matches the code; otherwise they are
    computed (a few minutes) and kept there.  Returns report.json as a dict."""
    from granmri.cli import command_line
    from model.series_fit import fit_series, read_series
    from model.series_report import format_estimate as est, write_series_report

    t0 = time.perf_counter()
    spec = read_series(series)
    fit = fit_series(spec, cache=Path(cache), progress=True)
    doc = write_series_report(fit, out / "series",
                              command=command_line("fit_series.py", [str(series.relative_to(ROOT)), "-o", "series/"]))
    fr = doc["friction_ratio"]

    sw = "; ".join(f"{'h_c' if c == 'closed' else 'y_c'} {est(w['measured'])} mm" for c, w in doc["switch"].items())
    cal = "; ".join(f"a/d of {c['material']}{_calibrated_on(c['source'])} {est(c['a_over_d'])} "
                    f"(scene {c['scene_a_over_d']})" for c in doc["calibration"])
    hits = sum(bool(e["model"]["cache_hit"]) for e in doc["experiments"])
    print(f"demo.py: series of {len(spec.experiments)} experiments: mu_h/mu_l {est(fr['angle'])} (critical angle), "
          f"{est(fr['band_corrected'])} (narrow-band path), {est(fr['mc'])} (Monte Carlo surrogate), scenes "
          f"{fr['scene']['value']:.3f}; {sw}" + (f"; {cal}" if cal else "") +
          f" ({time.perf_counter() - t0:.1f} s, model fields of {hits} of "
          f"{len(spec.experiments)} experiments from the committed cache; report in series/report.html)")
    return doc


def narrow_band_demo(out: Path, cache: Path | None = None):
    """The narrow band on the paper's scenes (:func:`model.report.paper_figures`), its
    critical geometries read from (or kept in) the model cache ``cache``."""
    from model.report import paper_figures

    t0 = time.perf_counter()
    paper_figures(out / "narrow_band", cache=cache, progress=True)
    print(f"demo.py: narrow band on the paper scenes and its critical geometries ({time.perf_counter() - t0:.1f} s; "
          "in narrow_band/)")


def main(argv):
    ap = argparse.ArgumentParser(prog="demo.py", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Takes no input: the data are committed in the checkout.")
    ap.add_argument("-o", "--out", default=str(ROOT / "out" / "demo"),
                    help="output folder (default out/demo/ in the checkout; new, or one written by a granmri "
                         "program before: it is replaced)")
    ap.add_argument("--model-cache", metavar="DIR",
                    help="read and fill DIR as the model cache (Monte Carlo fields, critical geometries, a/d "
                         "calibrations); default: a temporary copy of the committed data_synthetic/series/model_cache/"
                         ", so the checkout is never written (give that folder itself to regenerate it)")
    ap.add_argument("--csv", action="store_true",
                    help="also write mri/analysis/field.csv (the measured field: y, z, D, D_sem, count)")
    args = ap.parse_args(argv)
    out = check_output(args.out, inputs=[MRI_REFERENCE, SERIES.parent])
    t0 = time.perf_counter()
    import shutil
    import tempfile

    with output_folder(out, inputs=[MRI_REFERENCE, SERIES.parent], note=command_line("demo.py", argv)) as tmp, \
            tempfile.TemporaryDirectory(prefix="granmri-series-cache-") as tmp_cache:
        if args.model_cache:
            cache = Path(args.model_cache)
            cache.mkdir(parents=True, exist_ok=True)
        else:
            cache = Path(tmp_cache)
            if SERIES_MODEL_CACHE.is_dir():
                shutil.copytree(SERIES_MODEL_CACHE, cache, dirs_exist_ok=True)
        mri_demo(tmp)
        if args.csv:
            from granmri.fields import load_field, save_field_csv

            save_field_csv(load_field(tmp / "mri" / "analysis" / "field.nc"), tmp / "mri" / "analysis" / "field.csv")
        series_demo(tmp, cache=cache)
        narrow_band_demo(tmp, cache=cache)
    print(f"demo.py: wrote {out}/ (mri/, series/, narrow_band/) in {time.perf_counter() - t0:.0f} s; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="demo.py"))
