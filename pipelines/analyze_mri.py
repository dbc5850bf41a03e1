#!/usr/bin/env python3
"""Analyse an MRI scan series: tracers -> links -> D(y, z).

    analyze_mri.py DATASET -o OUT/ [--dy MM] [--dz MM] [--min-count N] [--search-range MM]
                   [--compare FIELD.nc] [--per-step]

DATASET is a series folder (``experiment.toml`` plus one scan per slider step in any
format ``granmri.io.read_series`` reads).  Writes ``OUT/field.nc``, ``tracks.csv``,
``summary.json`` and the figures ``field.png``, ``profiles.png``,
``slice_tracks.png`` and ``subpixel.png``.  With ``--compare`` the RMS difference
from a reference field (for example the model field a synthetic dataset was
rendered from) goes into the summary.  With ``--per-step`` ``field.nc`` also holds the
field of every step, and ``zones_per_step.csv``, ``zone_steps.png``, ``field_steps.png``
and the summary's ``per_step`` give the zone per step and the end of the initial
transient (``granmri.transient``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granmri.cli import InputError, require_positive, run_cli  # noqa: E402


def parse(argv):
    ap = argparse.ArgumentParser(prog="analyze_mri.py", description=__doc__.splitlines()[1])
    ap.add_argument("dataset", help="scan series folder (experiment.toml + scans)")
    ap.add_argument("-o", "--out", required=True, help="output folder")
    ap.add_argument("--dy", type=float, default=1.0, help="cell size across the cell, mm (default 1.0)")
    ap.add_argument("--dz", type=float, default=None, help="cell size in height, mm (default: slice spacing)")
    ap.add_argument("--min-count", type=int, default=5, help="fewest samples for a cell to get a value (default 5)")
    ap.add_argument("--search-range", type=float, default=0.7,
                    help="largest distance between a tracer's predicted and found position, mm (default 0.7)")
    ap.add_argument("--diameter", type=float, default=0.75, help="tracer diameter, mm (default 0.75)")
    ap.add_argument("--compare", default=None, help="reference field (.nc) to compare the result with")
    ap.add_argument("--per-step", action="store_true",
                    help="also the field of every step, the zone against step and the end of the initial transient")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    return ap.parse_args(argv)


def run(dataset, out, *, dy=1.0, dz=None, min_count=5, search_range=0.7, diameter=0.75, compare=None,
        progress=True, per_step=False):
    """Analyse ``dataset`` into ``out``; returns the summary dict (also written to summary.json)."""
    from granmri.fields import Grid, load_field
    from granmri.io import read_series
    from granmri.compare import compare_fields
    from granmri.mri import analyze
    from granmri.report import save_mri_analysis, write_json

    for name, v in (("--dy", dy), ("--search-range", search_range), ("--diameter", diameter), ("--dz", dz)):
        if v is not None:
            require_positive(name, v, "a positive length in mm")
    if min_count < 1:
        raise InputError(f"--min-count must be >= 1, got {min_count}")
    ref = load_field(compare) if compare else None
    series = read_series(dataset)
    t0 = time.perf_counter()
    res = analyze(series, grid=Grid(dy=dy, dz=dz), diameter=diameter, min_count=min_count,
                  link_kw=dict(search_range=search_range), progress=progress)
    n_tr = len(res.tracks)
    if n_tr == 0:
        raise InputError(f"{dataset}: no tracers found in any scan (blank or saturated images?)")
    summary = save_mri_analysis(res, out)
    if per_step:
        from granmri.report import save_mri_per_step
        from granmri.transient import analyze_per_step

        summary["per_step"] = save_mri_per_step(analyze_per_step(res), out)
    summary["dataset"] = str(dataset)
    summary["seconds"]["analysis_wall"] = round(time.perf_counter() - t0, 3)
    if ref is not None:
        summary["comparison"] = dict(reference=str(compare), **compare_fields(res.field, ref))
    write_json(Path(out) / "summary.json", summary)
    return summary, res, series


def main(argv):
    args = parse(argv)
    summary, res, _ = run(args.dataset, args.out, dy=args.dy, dz=args.dz, min_count=args.min_count,
                          search_range=args.search_range, diameter=args.diameter, compare=args.compare,
                          progress=not args.no_progress, per_step=args.per_step)
    msg = (f"analyze_mri.py: {summary['n_scans']} scans, {len(res.tracks)} tracers, {summary['n_links']} links, "
           f"{summary['cells_with_data']} cells in {summary['seconds']['total']:.1f} s")
    if "comparison" in summary:
        msg += f"; RMS vs reference {summary['comparison']['rms']:.4f}"
    print(msg + f"; wrote {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="analyze_mri.py"))
