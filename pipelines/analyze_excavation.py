#!/usr/bin/env python3
"""Analyse excavation layer photos into a displacement field D(y, z): rectify each photo
from the rim markers, read the colour boundaries, stitch the layers.

    analyze_excavation.py PHOTO_DIR LAYERS.csv -o OUT/ [--rig RIG.json] [--x0 MM] [--res MM]
                          [--truth FIELD.nc] [--csv]

LAYERS.csv has a header line and one line per photo, in the order the layers were
excavated (heights strictly decreasing) or the reverse (strictly increasing):
``photo`` (file name in PHOTO_DIR; every photo of that type in the folder must be
listed), ``z_mm`` (layer height above the cell bottom, mm) and, optionally, ``S_mm``
(total shear of that layer, mm; an empty cell or no column: estimated from the part
that moved fully).  RIG.json (default: beside LAYERS.csv, else in PHOTO_DIR) gives the
markers on the cell rim and the calibrated camera.

Writes into OUT/ (:func:`granmri.report.save_excavation`): ``field.nc`` (stitched
D(y, z)), ``profiles/layer_NN.csv`` (per image row: y, x_b, x_b_err, D, D_err,
valid_frac, flag), ``summary.json`` (per layer: height, marker residual, rows read, zone
centre(s) and width(s) from erf fits; x0, S, palette), and the figures ``montage.png``
(rectified layers with the detected boundaries), ``field.png`` (the D(y, z) map) and
``profiles.png`` (D(y) per layer with erf fits); ``--csv`` also writes ``field.csv``.
With ``--truth`` the errors against a known field are printed and stored too.  OUT/ is
written as a whole at the end: an interrupted run leaves the previous output or none.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granmri.cli import (check_output, command_line, help_text, output_folder, require_int,  # noqa: E402
                         require_positive, run_cli)


def parse(argv):
    ap = argparse.ArgumentParser(prog="analyze_excavation.py", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("photo_dir", help="folder of the layer photos")
    ap.add_argument("layers", help="layer table CSV: photo, z_mm[, S_mm] (see above)")
    ap.add_argument("-o", "--out", required=True,
                    help="output folder (new, or one written by a granmri program before: it is replaced)")
    ap.add_argument("--rig", help="rig JSON (markers + camera); default rig.json beside LAYERS.csv or in PHOTO_DIR")
    ap.add_argument("--x0", type=float, help="stripe boundary before shear, mm (default: from the unmoved part)")
    ap.add_argument("--res", type=float, default=0.1,
                    help="rectified pixel size, mm (default 0.1; the library's pixel_size)")
    ap.add_argument("--dy", type=float, default=0.5, help="output grid spacing in y, mm (default 0.5)")
    ap.add_argument("--dz", type=float, default=0.5, help="output grid spacing in z, mm (default 0.5)")
    ap.add_argument("--workers", type=int, default=2, help="threads reading the photos (default 2)")
    ap.add_argument("--truth", help="true field (.nc) to score the result against")
    ap.add_argument("--csv", action="store_true", help="also write field.csv (y, z, D, D_sem, count)")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)
    for k in ("res", "dy", "dz"):
        require_positive(f"--{k}", getattr(a, k))
    require_int("--workers", a.workers, 1)
    check_output(a.out, inputs=[a.photo_dir, a.layers, a.rig, a.truth])
    return a


def main(argv):
    args = parse(argv)
    from granmri.excavation import analyze
    from granmri.fields import Grid, load_field, save_field_csv
    from granmri.report import save_excavation

    out = Path(args.out)
    truth = load_field(args.truth) if args.truth else None
    result = analyze(args.photo_dir, args.layers, rig=args.rig, pixel_size=args.res, x0=args.x0,
                     grid=Grid(dy=args.dy, dz=args.dz), workers=args.workers, progress=not args.quiet)
    opts = {k: v for k, v in vars(args).items() if k not in ("out",)}
    with output_folder(out, inputs=[args.photo_dir, args.layers, args.rig, args.truth],
                       note=command_line("analyze_excavation.py", argv)) as tmp:
        summ = save_excavation(result, tmp, options=opts, truth=truth, truth_file=args.truth,
                               figures=not args.no_figures)
        if args.csv:
            save_field_csv(result.field, tmp / "field.csv")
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
