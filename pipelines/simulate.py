#!/usr/bin/env python3
"""Run the reference model for a scene: the narrow band or the Monte Carlo ensemble.

    simulate.py SCENE --method narrow-band -o OUT/ [--resolution MM]
    simulate.py SCENE --method auto --want band|critical|field|zone_width|branch_fractions
                [--tolerance T] -o OUT/
    simulate.py SCENE --method ensemble -n N [--seed S] [--mesh-policy P] [--target-sem X]
                [--workers K] [--scheduler ADDRESS] [--checkpoint FILE] [--csv] -o OUT/

``narrow-band`` solves the deterministic variational model (the least-strength band of
the scene) and writes ``band.csv`` (y, z of the band, mm), ``band.json`` (its strength
S = integral of mu p dl in (g/cm^3) mm^2, p the pressure divided by g; its length per
material) and ``band.png``.  ``ensemble`` runs the fluctuating narrow band (random
meshes and bond strengths, the weakest band of each realization) and writes
``field.nc`` (D(y, z), D_sem, count, band_density), ``bands.csv`` (one row per
realization; its strengths sum l mu p R with R uniform in (0, 1), so they are on a
lower scale than the narrow band's S and only comparable with each other),
``ensemble.png`` and ``bands.png``; ``--csv`` also writes ``field.csv``.
OUT/ is written as a whole at the end: an interrupted run leaves the previous
output or none.
``auto`` picks the cheapest model that answers ``--want`` within ``--tolerance``
(``model.solve``) and writes its files and ``choices.json`` (each choice and its expected
error).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granmri.cli import (InputError, check_output, command_line, help_text, output_folder,  # noqa: E402
                         require_int, require_positive, run_cli)


def scene_epilog():
    from model.scene import list_scenes

    return "shipped scenes: " + ", ".join(list_scenes()) + " (model/scenes/README.md documents the TOML schema)"


def parse(argv):
    ap = argparse.ArgumentParser(prog="simulate.py", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=scene_epilog())
    ap.add_argument("scene", help="scene TOML file or the name of a shipped scene (listed below)")
    ap.add_argument("--method", required=True, choices=["narrow-band", "ensemble", "auto"],
                    help="narrow-band: the deterministic least-strength band; ensemble: the Monte Carlo "
                         "fluctuating narrow band, D(y, z); auto: the cheapest model that answers --want "
                         "within --tolerance")
    ap.add_argument("--want", default=None, choices=["band", "critical", "field", "zone_width", "branch_fractions"],
                    help="auto: the question (default band)")
    ap.add_argument("--tolerance", type=float, default=None,
                    help="auto: relative strength error (band), mm (critical) or the one-sigma error budget of D "
                         "or of a fraction, mesh-scale bias and standard error together (ensemble wants); "
                         "default 1e-4, 0.05, 0.02")
    ap.add_argument("-o", "--out", required=True,
                    help="output folder (new, or one written by a granmri program before: it is replaced)")
    ap.add_argument("--resolution", type=float, default=None,
                    help="narrow-band: grid spacing of the numerical solver, mm (default: automatic)")
    ap.add_argument("-n", type=int, default=1000, help="ensemble: realizations (default 1000)")
    ap.add_argument("--seed", type=int, default=0,
                    help="ensemble: random seed of meshes and bond strengths; the same seed gives the same "
                         "field (default 0)")
    ap.add_argument("--mesh-policy", default="fixed",
                    help="ensemble: 'fixed' (one mesh for all realizations), 'pool:K' (K meshes in turn) or "
                         "'fresh' (a new mesh each time) (default fixed)")
    ap.add_argument("--target-sem", type=float, default=None,
                    help="ensemble: stop early once the largest D_sem is below this (default: run all -n)")
    ap.add_argument("--workers", type=int, default=None,
                    help="ensemble: threads (default: all cores); the result does not depend on it")
    ap.add_argument("--scheduler", default=None, help="ensemble: dask scheduler address (default: local threads)")
    ap.add_argument("--scheduler-timeout", type=float, default=10.0,
                    help="ensemble: seconds to wait for the dask scheduler to answer (default 10)")
    ap.add_argument("--checkpoint", default=None,
                    help="ensemble: checkpoint file; an interrupted run resumes from it (default: none)")
    ap.add_argument("--grid", type=float, default=0.25, help="ensemble: output grid spacing, mm (default 0.25)")
    ap.add_argument("--scale", type=float, default=1.0,
                    help="ensemble: mesh scale, a multiplier of the lattice constant a (default 1)")
    ap.add_argument("--csv", action="store_true", help="ensemble: also write field.csv (y, z, D, D_sem, count)")
    args = ap.parse_args(argv)
    require_int("-n", args.n, 1, "at least 1 realization")
    require_int("--workers", args.workers, 1)
    for name in ("resolution", "target_sem", "grid", "scale", "tolerance", "scheduler_timeout"):
        v = getattr(args, name)
        if v is not None:
            require_positive("--" + name.replace("_", "-"), v,
                             "a positive number" if name in ("scale", "target_sem", "tolerance", "scheduler_timeout")
                             else "a positive number of mm")
    from model.montecarlo.ensemble import parse_mesh_policy

    try:
        parse_mesh_policy(args.mesh_policy)
    except ValueError:
        raise InputError(f"--mesh-policy must be fixed, pool:K (K >= 1) or fresh, got {args.mesh_policy!r}") \
            from None
    if args.method == "narrow-band":
        for opt, given in (("--checkpoint", args.checkpoint), ("--scheduler", args.scheduler),
                           ("--target-sem", args.target_sem), ("--workers", args.workers), ("--csv", args.csv)):
            if given:
                raise InputError(f"{opt} applies to --method ensemble only")
    if args.method != "auto":
        for opt, given in (("--want", args.want), ("--tolerance", args.tolerance)):
            if given is not None:
                raise InputError(f"{opt} applies to --method auto only")
    args.want = args.want or "band"
    check_output(args.out, inputs=[args.checkpoint])
    if args.checkpoint and Path(args.checkpoint).is_dir():
        raise InputError(f"--checkpoint {args.checkpoint}: is a folder, expected a file")
    return args


def run_narrow_band(scene, args, out: Path):
    from model.report import narrow_band_report

    return narrow_band_report(scene, out, resolution=args.resolution)


def run_ensemble(scene, args, out: Path, client):
    """Ensemble branch: the fluctuating narrow band, ``field.nc`` and figures."""
    from model.report import ensemble_report

    return ensemble_report(scene, out, args.n, seed=args.seed, mesh_policy=args.mesh_policy,
                           grid=args.grid, scale=args.scale, target_sem=args.target_sem,
                           workers=args.workers, client=client, checkpoint=args.checkpoint,
                           progress=True, csv=args.csv)


def main(argv):
    args = parse(argv)
    from model import load_scene

    scene = load_scene(args.scene)
    client = None
    if args.scheduler:
        try:
            from distributed import Client

            client = Client(args.scheduler, timeout=f"{args.scheduler_timeout:g}s")
        except (OSError, ValueError, TypeError) as exc:   # unreachable, or not an address
            raise InputError(f"--scheduler {args.scheduler}: cannot connect ({exc})") from None
    try:
        with output_folder(args.out, inputs=[args.checkpoint], note=command_line("simulate.py", argv)) as tmp:
            if args.method == "narrow-band":
                line = run_narrow_band(scene, args, tmp)
            elif args.method == "auto":
                from model.report import auto_report

                line = auto_report(scene, tmp, args.want, args.tolerance, seed=args.seed, workers=args.workers,
                                   progress=True)
            else:
                line = run_ensemble(scene, args, tmp, client)
    finally:
        if client is not None:
            client.close()
    print(f"simulate.py: {line}; wrote {Path(args.out)}/")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="simulate.py"))
