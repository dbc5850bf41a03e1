#!/usr/bin/env python3
"""Render a synthetic dataset of known truth (MRI scans or excavation photos) from a model field.

    make_synthetic.py SCENE --mri [--field FIELD.nc] [--format nifti|dicom|paravision|tiff|npz] -o DIR/
    make_synthetic.py SCENE --mri --transient K [--transient-start FIELD.nc | --transient-widen MM] -o DIR/
    make_synthetic.py SCENE --excavation [--field FIELD.nc] -o DIR/

Without ``--field`` the Monte Carlo model is run for the scene first
(``--realizations`` bands, ``--seed``); a given field must be of the scene's cell.
``--mri`` writes one scan per slider step, ``experiment.toml``, the truth table and
``field.nc``; ``--excavation`` writes ``photos/``, ``layers.csv``, ``rig.json`` and
``truth/``; ``--csv`` also writes the field as CSV.  DIR/ is written as a whole at the end: an interrupted run leaves the
previous output or none.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granmri.cli import (InputError, check_output, command_line, help_text, output_folder,  # noqa: E402
                         require_int, require_positive, run_cli)

MRI_ONLY = ("format", "scans", "z_range", "fov_x", "binarize", "compact")


def parse(argv):
    from model.scene import list_scenes

    ap = argparse.ArgumentParser(prog="make_synthetic.py", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="shipped scenes: " + ", ".join(list_scenes()))
    ap.add_argument("scene", help="scene TOML file or the name of a shipped scene (listed below)")
    kind = ap.add_mutually_exclusive_group(required=True)
    kind.add_argument("--mri", action="store_true", help="render an MRI scan series")
    kind.add_argument("--excavation", action="store_true", help="render excavation layer photos")
    ap.add_argument("--field", help="displacement field (.nc) of the scene's cell to render; default: run the model")
    ap.add_argument("--format", default=None, choices=["nifti", "dicom", "paravision", "tiff", "npz"],
                    help="MRI: scan file format (default npz)")
    ap.add_argument("--seed", type=int, default=0,
                    help="random seed of the model run and the rendering; the same seed gives the same "
                         "dataset (default 0)")
    ap.add_argument("--realizations", type=int, default=None,
                    help="Monte Carlo realizations when no --field is given (default 400)")
    ap.add_argument("--scans", type=int, default=None, help="MRI: number of scans, >= 2 (default 20)")
    ap.add_argument("--layers", type=int, default=None, help="excavation: number of layers, >= 1 (default 22)")
    ap.add_argument("--z-range", type=float, nargs=2, default=None, metavar=("ZMIN", "ZMAX"),
                    help="MRI: heights of the first and last slice centre, mm (default: full height)")
    ap.add_argument("--fov-x", type=float, default=None, help="MRI: field of view along x, mm (default 40)")
    ap.add_argument("--binarize", type=float, default=None, metavar="FRACTION",
                    help="MRI: threshold the images at FRACTION (0..1.5) of the peak tracer signal "
                         "(0/1 images, paper Fig. 3c)")
    ap.add_argument("--compact", action="store_true",
                    help="MRI (npz): store images as uint8 in steps of half the noise sigma and truth.csv.gz")
    ap.add_argument("--transient", type=int, default=None, metavar="K",
                    help="MRI: the field moves from a start field to the stationary one over the first K steps "
                         "(field.nc then holds the truth of every step; default: none, a stationary field)")
    ap.add_argument("--transient-start", default=None, metavar="FIELD.nc",
                    help="MRI with --transient: the start field (for example another scene's field; default: "
                         "the stationary field widened by --transient-widen)")
    ap.add_argument("--transient-widen", type=float, default=1.5, metavar="MM",
                    help="MRI with --transient and no --transient-start: start from the zone widened by a "
                         "Gaussian of MM along y (default 1.5)")
    ap.add_argument("--csv", action="store_true",
                    help="also write the rendered field as CSV (y, z, D, D_sem, count): field.csv (MRI) or "
                         "truth/field.csv (excavation)")
    ap.add_argument("-o", "--out", required=True,
                    help="output dataset folder (new, or one written by a granmri program before: it is replaced)")
    args = ap.parse_args(argv)
    if args.excavation:
        for k in MRI_ONLY:
            if getattr(args, k) not in (None, False):
                raise InputError(f"--{k.replace('_', '-')} applies to --mri only")
    elif args.layers is not None:
        raise InputError("--layers applies to --excavation only")
    args.format = args.format or "npz"
    if args.field is not None and args.realizations is not None:
        raise InputError("--realizations applies only without --field (the model is not run)")
    args.realizations = 400 if args.realizations is None else args.realizations
    require_int("--realizations", args.realizations, 1)
    require_int("--scans", args.scans, 2)
    require_int("--layers", args.layers, 1)
    if args.fov_x is not None:
        require_positive("--fov-x", args.fov_x)
    if args.binarize is not None and not (0 < args.binarize < 1.5):
        raise InputError(f"--binarize must be a fraction of the peak signal in (0, 1.5), got {args.binarize}")
    if args.z_range is not None:
        z0, z1 = args.z_range
        if not (math.isfinite(z0) and math.isfinite(z1)) or z0 >= z1:
            raise InputError(f"--z-range ZMIN ZMAX must be two heights with ZMIN < ZMAX, got {z0:g} {z1:g}")
    if args.compact and args.format != "npz":
        raise InputError("--compact needs --format npz")
    if (args.transient is not None or args.transient_start) and not args.mri:
        raise InputError("--transient and --transient-start render MRI series: give --mri")
    if args.transient_start and args.transient is None:
        raise InputError("--transient-start needs --transient K")
    if args.transient is not None:
        n_steps = (20 if args.scans is None else args.scans) - 1
        if not 0 <= args.transient < n_steps:
            raise InputError(f"--transient must be a number of steps from 0 to {n_steps - 1} "
                             f"(the series has {n_steps} steps), got {args.transient}")
        if args.transient_start is None:
            require_positive("--transient-widen", args.transient_widen)
    check_output(args.out, inputs=[args.field, args.transient_start])
    return args


def model_field(scene, args):
    """The field to render: ``--field`` if given (checked against the scene), else a Monte
    Carlo ensemble."""
    from granmri.compare import check_field_scene
    from granmri.fields import load_field

    if args.field:
        field = load_field(args.field)
        check_field_scene(field, scene, name=args.field)
        return field
    from model.montecarlo.ensemble import simulate

    return simulate(scene, args.realizations, seed=args.seed, progress=True)


def transient_truth(field, args, n_scans):
    """The truth of a series with an initial transient of ``--transient`` steps."""
    from data_synthetic.mri import transient_field, widened_field
    from granmri.fields import load_field

    if args.transient_start:
        start = load_field(args.transient_start)
    else:
        start = widened_field(field, args.transient_widen)
    return transient_field(field, start, steps=args.transient, n_steps=n_scans - 1)


def main(argv):
    args = parse(argv)
    from model import load_scene

    scene = load_scene(args.scene)
    if args.z_range is not None:
        z0, z1 = args.z_range
        if z0 < 0 or z1 > scene.height:
            raise InputError(f"--z-range {z0:g} {z1:g} must lie inside the cell height 0..{scene.height:g} mm "
                             f"of scene {scene.name!r}")
    # a given field is read and checked against the scene before any file is written
    field = model_field(scene, args) if args.field else None
    note = command_line("make_synthetic.py", argv)
    with output_folder(args.out, inputs=[args.field, args.transient_start], note=note) as tmp:
        if field is None:
            field = model_field(scene, args)
        if args.mri:
            from data_synthetic.mri import make_dataset

            kw = {} if args.scans is None else {"n_scans": args.scans}
            if args.z_range is not None:
                kw["z_range"] = tuple(args.z_range)
            if args.fov_x is not None:
                kw["fov_x"] = args.fov_x
            if args.binarize is not None:
                kw["binarize"] = args.binarize
            if args.transient is not None:
                field = transient_truth(field, args, kw.get("n_scans", 20))
            if args.compact:
                kw.update(npz_dtype="uint8", npz_quantum=0.5, truth_name="truth.csv.gz")
            info = make_dataset(field, scene, tmp, format=args.format, seed=args.seed, progress=True, **kw)
        else:
            from data_synthetic.excavation import make_dataset

            kw = {} if args.layers is None else {"n_layers": args.layers}
            info = make_dataset(field, scene, tmp, seed=args.seed, progress=True, **kw)
        if args.csv:
            from granmri.fields import save_field_csv

            save_field_csv(field, tmp / ("field.csv" if args.mri else "truth/field.csv"))
    print(f"make_synthetic.py: wrote {Path(args.out)}/ ({info})")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="make_synthetic.py"))
