#!/usr/bin/env python3
"""Set a measured displacement field beside the model of its scene (Monte Carlo field,
narrow band, zone centres and widths); optionally fit a material's a/d.

    fit_report.py FIELD.nc SCENE -o OUT/ [--model MODEL.nc] [-n N] [--seed S] [--scale X]
                  [--calibrate MATERIAL] [--csv]

FIELD.nc is a measured field (from analyze_mri.py or analyze_excavation.py) of the
scene's cell. The model is the fluctuating narrow band of SCENE (``-n`` realizations, or
``--model`` a field computed before) and its deterministic narrow band. Writes
``comparison.png``, ``comparison.json``, ``summary.md`` and ``summary.png`` (measured,
model, difference, zone centres and widths), ``band.png`` (the measured field with the
narrow band and the model's D = 1/2 line over it), ``report.json`` and, when the
ensemble runs, ``model_field.nc`` (with ``--csv`` also ``model_field.csv``). With
``--calibrate`` (a single-material split-bottom measurement) it also fits that
material's a/d (in ``report.json``, a section of ``summary.md`` and ``calibration.png``).  OUT/ is written as a whole at the end: an interrupted run leaves the
previous output or none.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granmri.cli import (InputError, check_output, command_line, help_text, output_folder,  # noqa: E402
                         require_int, require_positive, run_cli)


def parse(argv):
    ap = argparse.ArgumentParser(prog="fit_report.py", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("field", help="measured displacement field (.nc)")
    ap.add_argument("scene", help="scene TOML file or the name of a shipped scene (model/scenes)")
    ap.add_argument("-o", "--out", required=True,
                    help="output folder (new, or one written by a granmri program before: it is replaced)")
    ap.add_argument("--model", help="model field (.nc) to compare with instead of running the ensemble")
    ap.add_argument("-n", type=int, default=None, help="Monte Carlo realizations (default 1000)")
    ap.add_argument("--seed", type=int, default=0,
                    help="random seed of the Monte Carlo ensemble and the calibration; the same seed gives "
                         "the same model field (default 0)")
    ap.add_argument("--scale", type=float, default=1.0,
                    help="Monte Carlo mesh scale, a multiplier of the lattice constant (default 1)")
    ap.add_argument("--calibrate", metavar="MATERIAL",
                    help="also fit a/d of this material (an open, single-material scene)")
    ap.add_argument("--csv", action="store_true", help="also write model_field.csv (y, z, D, D_sem, count)")
    args = ap.parse_args(argv)
    if args.model and args.n is not None:
        raise InputError("-n applies only without --model (the ensemble is not run)")
    if args.model and args.csv:
        raise InputError("--csv applies only without --model (no model field is written)")
    args.n = 1000 if args.n is None else args.n
    require_int("-n", args.n, 1, "at least 1 realization")
    require_positive("--scale", args.scale, "a positive number")
    check_output(args.out, inputs=[args.field, args.model])
    return args


def main(argv):
    args = parse(argv)
    from granmri.compare import check_field_scene, check_same_cell
    from granmri.fields import load_field
    from model import load_scene
    from model.montecarlo.calibrate import calibration_material
    from model.report import write_fit_report

    measured = load_field(args.field)
    scene = load_scene(args.scene)
    check_field_scene(measured, scene, name=args.field)
    if args.calibrate:
        calibration_material(scene, args.calibrate)
    model = None
    if args.model:
        model = load_field(args.model)
        check_same_cell(measured, model, names=(args.field, args.model))
    if model is None:   # a synthetic field made at another mesh scale than the ensemble run here
        from model.series_fit import truth_mismatches

        for w in truth_mismatches(args.field, {"scale": args.scale}, name=Path(args.field).name, where="--scale"):
            print(f"fit_report.py: warning: {w}", file=sys.stderr)
    out = Path(args.out)
    t0 = time.perf_counter()
    with output_folder(out, inputs=[args.field, args.model], note=command_line("fit_report.py", argv)) as tmp:
        fit = write_fit_report(measured, scene, tmp, model=model, n=args.n, seed=args.seed, scale=args.scale,
                               calibrate=args.calibrate, csv=args.csv, field_name=str(args.field),
                               model_name=str(args.model) if args.model else None, progress=True)
    cmp, report = fit.comparison, fit.report
    line = (f"fit_report.py: {Path(args.field).name} vs {scene.name}: RMS {cmp['rms']:.4f} over {cmp['n_cells']} "
            f"cells, zone centre max |diff| {cmp['zone_center_max_abs_diff']:.3f} mm (along {cmp['along']})")
    if args.calibrate:
        c = report["calibration"]
        line += f"; a/d({c['material']}) = {c['a_over_d']:.3f} +- {c['a_over_d_err']:.3f}"
    print(f"{line} ({time.perf_counter() - t0:.0f} s); wrote {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="fit_report.py"))
