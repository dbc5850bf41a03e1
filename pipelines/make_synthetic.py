#!/usr/bin/env python3
"""Render a synthetic dataset of known truth from a model field.

    make_synthetic.py SCENE --mri [--field FIELD.nc] [--format nifti|dicom|paravision|tiff|npz] -o DIR/
    make_synthetic.py SCENE --mri --transient K [--transient-start FIELD.nc | --transient-widen MM] -o DIR/
    make_synthetic.py SCENE --excavation [--field FIELD.nc] -o DIR/

Without ``--field`` the Monte Carlo model is run for the scene first
(``--realizations`` bands, ``--seed``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granmri.cli import InputError, run_cli  # noqa: E402


def parse(argv):
    ap = argparse.ArgumentParser(prog="make_synthetic.py", description=__doc__.splitlines()[1])
    ap.add_argument("scene", help="scene TOML file or the name of a shipped scene (model/scenes)")
    kind = ap.add_mutually_exclusive_group(required=True)
    kind.add_argument("--mri", action="store_true", help="render an MRI scan series")
    kind.add_argument("--excavation", action="store_true", help="render excavation layer photos")
    ap.add_argument("--field", help="displacement field (.nc) to render; default: run the model")
    ap.add_argument("--format", default="npz", choices=["nifti", "dicom", "paravision", "tiff", "npz"],
                    help="MRI scan file format (default npz)")
    ap.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    ap.add_argument("--realizations", type=int, default=400,
                    help="Monte Carlo realizations when no --field is given (default 400)")
    ap.add_argument("--scans", type=int, default=None, help="MRI: number of scans (default 20)")
    ap.add_argument("--layers", type=int, default=None, help="excavation: number of layers (default 22)")
    ap.add_argument("--z-range", type=float, nargs=2, default=None, metavar=("ZMIN", "ZMAX"),
                    help="MRI: heights of the first and last slice centre, mm (default: full height)")
    ap.add_argument("--fov-x", type=float, default=None, help="MRI: field of view along x, mm (default 40)")
    ap.add_argument("--binarize", type=float, default=None, metavar="FRACTION",
                    help="MRI: threshold the images at FRACTION of the peak tracer signal (0/1 images, paper Fig. 3c)")
    ap.add_argument("--compact", action="store_true",
                    help="MRI (npz): store images as uint8 in steps of half the noise sigma and truth.csv.gz")
    ap.add_argument("--transient", type=int, default=None, metavar="K",
                    help="MRI: the field moves from a start field to the stationary one over the first K steps "
                         "(field.nc then holds the truth of every step)")
    ap.add_argument("--transient-start", default=None, metavar="FIELD.nc",
                    help="MRI with --transient: the start field (for example another scene's field)")
    ap.add_argument("--transient-widen", type=float, default=1.5, metavar="MM",
                    help="MRI with --transient and no --transient-start: start from the zone widened by a "
                         "Gaussian of MM along y (default 1.5)")
    ap.add_argument("-o", "--out", required=True, help="output dataset folder")
    return ap.parse_args(argv)


def model_field(scene, args):
    """The field to render: ``--field`` if given, else a Monte Carlo ensemble."""
    from granmri.fields import load_field

    if args.field:
        return load_field(args.field)
    from model.montecarlo.ensemble import simulate

    return simulate(scene, args.realizations, seed=args.seed, progress=True)


def transient_truth(field, args, n_scans):
    """The truth of a series with an initial transient of ``--transient`` steps."""
    from data_synthetic.mri import transient_field, widened_field
    from granmri.fields import load_field

    if not 0 <= args.transient < n_scans - 1:
        raise InputError(f"--transient must be a number of steps from 0 to {n_scans - 2} "
                         f"(the series has {n_scans - 1} steps), got {args.transient}")
    if args.transient_start:
        start = load_field(args.transient_start)
    else:
        if not args.transient_widen > 0:
            raise InputError(f"--transient-widen must be a positive length in mm, got {args.transient_widen}")
        start = widened_field(field, args.transient_widen)
    return transient_field(field, start, steps=args.transient, n_steps=n_scans - 1)


def main(argv):
    args = parse(argv)
    from model import load_scene

    scene = load_scene(args.scene)
    if (args.transient is not None or args.transient_start) and not args.mri:
        raise InputError("--transient and --transient-start render MRI series: give --mri")
    if args.transient_start and args.transient is None:
        raise InputError("--transient-start needs --transient K")
    field = model_field(scene, args)
    out = Path(args.out)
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
            if args.format != "npz":
                raise InputError("--compact needs --format npz")
            kw.update(npz_dtype="uint8", npz_quantum=0.5, truth_name="truth.csv.gz")
        info = make_dataset(field, scene, out, format=args.format, seed=args.seed, progress=True, **kw)
    else:
        from data_synthetic.excavation import make_dataset

        kw = {} if args.layers is None else {"n_layers": args.layers}
        info = make_dataset(field, scene, out, seed=args.seed, progress=True, **kw)
    print(f"make_synthetic.py: wrote {out}/ ({info})")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="make_synthetic.py"))
