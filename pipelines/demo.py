#!/usr/bin/env python3
"""The demo: the toolkit's main job on the embedded default data, written to out/demo/.

Main part (``out/demo/mri/``): the MRI pipeline on the committed synthetic reference
dataset ``data_synthetic/reference/mri_open_y066/`` (20 scans of the open_y066 cell,
rendered from the model field stored beside it as ``field.nc``): tracers located and
linked, D(y, z) measured, compared with the model field (measured, model and
difference side by side; ``summary.md`` and ``summary.png``, one page with the RMS
difference and the zone centres).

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
    return cmp


def narrow_band_demo(out: Path):
    from model.report import paper_figures

    paper_figures(out / "narrow_band", progress=True)


def main(argv):
    ap = argparse.ArgumentParser(prog="demo.py", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Takes no input: the data are committed in the checkout.")
    ap.add_argument("-o", "--out", default=str(ROOT / "out" / "demo"),
                    help="output folder (default out/demo/ in the checkout; new, or one written by a granmri "
                         "program before: it is replaced)")
    ap.add_argument("--csv", action="store_true",
                    help="also write mri/analysis/field.csv (the measured field: y, z, D, D_sem, count)")
    args = ap.parse_args(argv)
    out = check_output(args.out, inputs=[MRI_REFERENCE])
    t0 = time.perf_counter()
    with output_folder(out, inputs=[MRI_REFERENCE], note=command_line("demo.py", argv)) as tmp:
        mri_demo(tmp)
        if args.csv:
            from granmri.fields import load_field, save_field_csv

            save_field_csv(load_field(tmp / "mri" / "analysis" / "field.nc"), tmp / "mri" / "analysis" / "field.csv")
        narrow_band_demo(tmp)
    print(f"demo.py: wrote {out}/ (mri/, narrow_band/) in {time.perf_counter() - t0:.0f} s; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="demo.py"))
