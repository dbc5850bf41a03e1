"""Seed-to-seed spread of the a/d calibration's trial width on the split corundum cell.

    python3 run.py bench benchmarks/bench_calibration_spread.py [--seeds 2,11,12,13] [--n 300]

The corundum a/d of the synthetic series is calibrated on ``split_corundum_excavation``
(data_synthetic/series/series.toml): Monte Carlo trials at a/d = 0.5, 1, 2 x 0.11, each
one ensemble (``[model]``: mesh scale 2, pool:10, 300 realizations, trial k seeded 1 + k),
their mean zone width over the calibration's rows (``model.montecarlo.calibrate.
mean_zone_width``, z = 7.2-26.9 mm).  The width's quoted error is the rows' scatter; this
benchmark runs the scene's own a/d at several seeds (each seed its own 10 meshes) and
prints the widths, their spread and the quoted errors, and writes the table into
docs/fit-estimators.md ("The corundum calibration's trial spread").  About 20 s of CPU
per seed (90-125 s of wall time at load 5).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._doc import recorder, write_doc_section  # noqa: E402

Z_RANGE = (7.18, 26.95)   # the rows material_z_range picks on split_corundum_excavation


def main(argv=None):
    from model import load_scene
    from model.montecarlo.calibrate import mean_zone_width
    from model.montecarlo.ensemble import run

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="2,11,12,13", help="ensemble seeds, comma separated (2: the calibration's trial)")
    ap.add_argument("--n", type=int, default=300, help="realizations per ensemble")
    ap.add_argument("--no-doc", action="store_true", help="do not write docs/fit-estimators.md")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    lines = []
    print_ = recorder(lines)
    scene = load_scene("split_corundum")
    print_("| seed | width (mm) | quoted error (mm) | CPU (s) |")
    print_("|---|---|---|---|")
    widths = []
    for s in seeds:
        c = time.process_time()
        res = run(scene, args.n, seed=s, grid=0.5, mesh_policy="pool:10", scale=2.0)
        zw = mean_zone_width(res.field, Z_RANGE)
        widths.append(zw.width)
        print_(f"| {s} | {zw.width:.3f} | {zw.sem:.3f} | {time.process_time() - c:.0f} |")
    w = np.asarray(widths)
    print_("")
    print_(f"split_corundum, a/d 0.11, {args.n} realizations, mesh scale 2, pool:10, z = {Z_RANGE[0]}-{Z_RANGE[1]} mm: "
           f"mean {w.mean():.3f} mm, seed-to-seed SD {w.std(ddof=1):.3f} mm ({100 * w.std(ddof=1) / w.mean():.1f} %)")
    if not args.no_doc:
        write_doc_section(ROOT / "docs" / "fit-estimators.md", "The corundum calibration's trial spread", lines,
                          verbatim=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
