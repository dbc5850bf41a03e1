#!/usr/bin/env python3
"""Run the reference model for a scene.

    simulate.py SCENE --method narrow-band -o OUT/
    simulate.py SCENE --method auto --want band|critical|field|zone_width|branch_fractions
                [--tolerance T] -o OUT/
    simulate.py SCENE --method ensemble -n N [--seed S] [--mesh-policy P] [--target-sem X]
                [--workers K] [--scheduler ADDRESS] [--checkpoint FILE] -o OUT/

``narrow-band`` writes the least-strength band (``band.csv``), its strength
(``band.json``) and a figure of the band over the scene; ``ensemble`` runs the
fluctuating narrow band and writes ``field.nc`` and figures; ``auto`` picks the
cheapest model that answers ``--want`` within ``--tolerance`` (``model.solve``) and writes
its files and ``choices.json`` (each choice and its expected error).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granmri.cli import InputError, run_cli  # noqa: E402


def parse(argv):
    ap = argparse.ArgumentParser(prog="simulate.py", description=__doc__.splitlines()[1])
    ap.add_argument("scene", help="scene TOML file or the name of a shipped scene (model/scenes)")
    ap.add_argument("--method", required=True, choices=["narrow-band", "ensemble", "auto"])
    ap.add_argument("--want", default="band", choices=["band", "critical", "field", "zone_width", "branch_fractions"],
                    help="auto: the question (default band)")
    ap.add_argument("--tolerance", type=float, default=None,
                    help="auto: relative strength error (band), mm (critical) or standard error of D or of a "
                         "fraction (ensemble wants); default 1e-4, 0.05, 0.02")
    ap.add_argument("-o", "--out", required=True, help="output folder")
    ap.add_argument("--resolution", type=float, default=None,
                    help="narrow-band: grid spacing of the numerical solver, mm (default: automatic)")
    ap.add_argument("-n", type=int, default=1000, help="ensemble: realizations (default 1000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mesh-policy", default="fixed", help="ensemble: fixed, pool:K or fresh")
    ap.add_argument("--target-sem", type=float, default=None)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--scheduler", default=None, help="ensemble: dask scheduler address")
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--grid", type=float, default=0.25, help="ensemble: output grid, mm")
    ap.add_argument("--scale", type=float, default=1.0, help="ensemble: mesh scale (a multiplier)")
    return ap.parse_args(argv)


def run_narrow_band(scene, args, out: Path):
    from model.report import narrow_band_report

    line = narrow_band_report(scene, out, resolution=args.resolution)
    print(f"simulate.py: {line}")
    return 0


def run_ensemble(scene, args, out: Path):
    """Ensemble branch (issue 3): the fluctuating narrow band, ``field.nc`` and figures."""
    from model.montecarlo.ensemble import parse_mesh_policy
    from model.report import ensemble_report

    if args.n < 1:
        raise InputError(f"-n must be >= 1 realizations, got {args.n}")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    parse_mesh_policy(args.mesh_policy)
    client = None
    if args.scheduler:
        try:
            from distributed import Client

            client = Client(args.scheduler, timeout="10s")
        except (OSError, ValueError, TypeError) as exc:   # unreachable, or not an address
            raise InputError(f"--scheduler {args.scheduler}: cannot connect ({exc})") from None
    try:
        line = ensemble_report(scene, out, args.n, seed=args.seed, mesh_policy=args.mesh_policy,
                               grid=args.grid, scale=args.scale, target_sem=args.target_sem,
                               workers=args.workers, client=client, checkpoint=args.checkpoint,
                               progress=True)
    finally:
        if client is not None:
            client.close()
    print(f"simulate.py: {line}")
    return 0


def main(argv):
    args = parse(argv)
    from model import load_scene

    scene = load_scene(args.scene)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.method == "narrow-band":
        return run_narrow_band(scene, args, out)
    if args.method == "auto":
        from model.report import auto_report

        print(f"simulate.py: {auto_report(scene, out, args.want, args.tolerance, seed=args.seed, workers=args.workers, progress=True)}")
        return 0
    return run_ensemble(scene, args, out)


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="simulate.py"))
