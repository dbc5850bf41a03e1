#!/usr/bin/env python3
"""Benchmark (b): a whole ensemble of closed_h10 at paper resolution (2000 realizations,
~375k nodes, 1.1M bonds, mesh_policy fixed) on all cores: wall time, realizations per
second and peak memory (resident set of this process).

    python benchmarks/bench_ensemble.py [-n 2000] [--scale 1] [--workers 2] [--scene closed_h10]
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

from _doc import recorder, write_doc_section  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--scene", default="closed_h10")
    ap.add_argument("-n", type=int, default=2000)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--doc", default=None, help="also write the results as a section of this markdown file "
                    "(e.g. docs/speed-accuracy.md)")
    args = ap.parse_args(argv)
    printed = []
    print = recorder(printed)  # noqa: A001 - what is printed is kept for --doc

    from model import load_scene
    from model.measure import escaping_fraction
    from model.montecarlo.ensemble import run
    from model.montecarlo.mesh import estimate_mesh

    scene = load_scene(args.scene)
    est = estimate_mesh(scene, scale=args.scale)
    load0 = os.getloadavg()[0]
    print(f"bench_ensemble: {scene.name}, n = {args.n}, scale {args.scale:g} (~{est.nodes} nodes), "
          f"{args.workers} workers, machine {platform.machine()} with {os.cpu_count()} cores, "
          f"load average {load0:.2f} at start (a shared machine: timings pessimistic if load > 0)")
    # warm the numba cache so compilation is not timed
    run(scene, 2, seed=0, scale=max(args.scale, 4.0), progress=False, workers=args.workers)
    t0 = time.perf_counter()
    res = run(scene, args.n, seed=1, scale=args.scale, progress=args.progress, workers=args.workers)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2   # KiB -> GiB
    ds = res.field
    print(f"wall time {wall:.1f} s for {res.n} realizations (mesh build included) = "
          f"{res.n / wall:.1f} realizations/s; max D_sem {float(ds['D_sem'].max()):.4f}")
    print(f"peak resident memory {peak:.2f} GB")
    print(f"escaping fraction (band reaches 1 mm into the glass): "
          f"{escaping_fraction(res, scene.layers[0].below):.3f}")
    print(f"bars: <= 60 s -> {'met' if wall <= 60 else 'NOT met'}; <= 2 GB -> {'met' if peak <= 2 else 'NOT met'}; "
          f"load average at end {os.getloadavg()[0]:.2f}")

    if args.doc:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        write_doc_section(args.doc, f"Whole ensemble (benchmarks/bench_ensemble.py), {args.scene}", printed)


if __name__ == "__main__":
    main()
