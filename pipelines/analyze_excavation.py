#!/usr/bin/env python3
"""Analyse excavation layer photos into a displacement field D(y, z).

    analyze_excavation.py PHOTO_DIR LAYERS.csv -o OUT/ [--rig RIG.json] [--x0 MM] [--res MM]
                          [--truth FIELD.nc]

LAYERS.csv lists ``photo`` (file in PHOTO_DIR), ``z_mm`` (layer height) and ``S_mm``
(total shear; empty: estimated).  RIG.json (default: beside LAYERS.csv, else in
PHOTO_DIR) gives the markers on the cell rim and the calibrated camera.

Writes into OUT/ (:func:`granmri.report.save_excavation`): ``field.nc`` (stitched
D(y, z)), ``profiles/layer_NN.csv`` (per image row: y, x_b, x_b_err, D, D_err,
valid_frac, flag), ``summary.json`` (per layer: height, marker residual, rows read, zone
centre(s) and width(s) from erf fits; x0, S, palette), and the figures ``montage.png`` (rectified layers with the detected boundaries),
``field.png`` (the D(y, z) map) and ``profiles.png`` (D(y) per layer with erf fits).
With ``--truth`` the errors against a known field are printed and stored too.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granmri.cli import require_positive, run_cli  # noqa: E402


def parse(argv):
    ap = argparse.ArgumentParser(prog="analyze_excavation.py", description=__doc__.splitlines()[1])
    ap.add_argument("photo_dir", help="folder of the layer photos")
    ap.add_argument("layers", help="layer table CSV: photo, z_mm, S_mm")
    ap.add_argument("-o", "--out", required=True, help="output folder")
    ap.add_argument("--rig", help="rig JSON (markers + camera); default rig.json beside LAYERS.csv or in PHOTO_DIR")
    ap.add_argument("--x0", type=float, help="stripe boundary before shear, mm (default: from the unmoved part)")
    ap.add_argument("--res", type=float, default=0.1,
                    help="rectified pixel size, mm (default 0.1; the library's pixel_size)")
    ap.add_argument("--dy", type=float, default=0.5, help="output grid spacing in y, mm (default 0.5)")
    ap.add_argument("--dz", type=float, default=0.5, help="output grid spacing in z, mm (default 0.5)")
    ap.add_argument("--workers", type=int, default=2, help="threads (default 2)")
    ap.add_argument("--truth", help="true field (.nc) to score the result against")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)
    for k in ("res", "dy", "dz"):
        require_positive(f"--{k}", getattr(a, k))
    return a


def main(argv):
    args = parse(argv)
    from granmri.excavation import analyze
    from granmri.fields import Grid, load_field
    from granmri.report import save_excavation

    out = Path(args.out)
    truth = load_field(args.truth) if args.truth else None
    result = analyze(args.photo_dir, args.layers, rig=args.rig, pixel_size=args.res, x0=args.x0,
                     grid=Grid(dy=args.dy, dz=args.dz), workers=args.workers, progress=not args.quiet)
    opts = {k: v for k, v in vars(args).items() if k not in ("out",)}
    summ = save_excavation(result, out, options=opts, truth=truth, truth_file=args.truth,
                           figures=not args.no_figures)
    for w in result.warnings:
        print(f"analyze_excavation.py: warning: {w}", file=sys.stderr)
    L = result.layers
    print(f"analyze_excavation.py: {len(L)} layers z = {L['z_mm'].min():.2f}..{L['z_mm'].max():.2f} mm, "
          f"x0 = {result.x0:.2f} mm, marker residual max {L['marker_max_mm'].max():.3f} mm, "
          f"rows read {L['rows_ok'].sum()}/{sum(len(p) for p in result.profiles)} -> {out}/")
    if truth is not None:
        t = summ["truth"]
        print(f"analyze_excavation.py: stitched D(y,z) vs {args.truth}: RMS {t['rms']:.4f} over {t['n_cells']} "
              f"cells, zone centre (along {t['along']}) max |diff| {t['zone_center_max_abs_diff']:.3f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="analyze_excavation.py"))
