#!/usr/bin/env python3
"""Analyse an MRI scan series or a ParaVision study: tracers -> links -> D(y, z).

    analyze_mri.py DATASET -o OUT/ [--dy MM] [--dz MM] [--min-count N] [--search-range MM]
                   [--compare FIELD.nc] [--strict] [--csv] [--per-step]
    analyze_mri.py STUDY_DIR --step MM [--scans 5-24] [--bottom MM] [--up +z|-z]
                   [--x-axis cols|rows] [--write-experiment FILE] -o OUT/ [...]
    analyze_mri.py --list STUDY_DIR

DATASET is a series folder (``experiment.toml`` plus one scan per slider step in any
format ``granmri.io.read_series`` reads), STUDY_DIR a Bruker ParaVision study (a
``subject`` file and numbered scan folders, no experiment.toml): its image scans of
one geometry are analysed in acquisition order, localizers and scans of another
geometry are skipped and named in the summary.  Slice heights come from the scanner
coordinate of the cell bottom along the slice normal (``--bottom``; without it, from a
localizer of the study, with its uncertainty) and ``--up``.  Writes
``OUT/field.nc``, ``tracks.csv``, ``summary.json`` and the figures ``field.png``,
``profiles.png``, ``slice_tracks.png`` and ``subpixel.png``.  With ``--compare`` the
RMS difference from a reference field goes into the summary.  The geometry is checked
against the data: a motion along another axis or against the step's sign is an error;
the field's checks are warnings (errors with ``--strict``).  ``--csv`` also writes
``field.csv`` (y, z, D, D_sem, count).  With ``--per-step`` ``field.nc`` also holds the
field of every step, and ``zones_per_step.csv``, ``zone_steps.png``, ``field_steps.png``
and the summary's ``per_step`` give the zone per step and the end of the initial
transient (``granmri.transient``).  OUT/ is written as a whole at the end: an
interrupted run leaves the previous output or none.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granmri.cli import (InputError, check_output, command_line, help_text, output_folder,  # noqa: E402
                         require_positive, run_cli)

STUDY_OPTIONS = ("step", "scans", "bottom", "up", "x_axis")


def parse(argv):
    ap = argparse.ArgumentParser(prog="analyze_mri.py", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset", help="scan series folder (experiment.toml + scans) or ParaVision study folder")
    ap.add_argument("-o", "--out", default=None,
                    help="output folder (required unless --list; new, or one written by a granmri program "
                         "before: it is replaced)")
    ap.add_argument("--list", action="store_true", help="print the table of the study's scans and exit")
    ap.add_argument("--step", type=float, default=None,
                    help="study: slider displacement between successive scans, mm (signed; required)")
    ap.add_argument("--scans", default=None, help="study: scan numbers to consider, e.g. 5-24 or 5,7,9-12 (default all)")
    ap.add_argument("--bottom", type=float, default=None,
                    help="study: scanner coordinate of the cell bottom along the slice normal, mm "
                         "(default: found in a localizer of the study)")
    ap.add_argument("--up", default=None, choices=("+z", "-z"),
                    help="study: the cell's up along the slice normal (default +z)")
    ap.add_argument("--x-axis", dest="x_axis", default=None, choices=("cols", "rows"),
                    help="study: image axis along the shear direction (default cols)")
    ap.add_argument("--write-experiment", default=None, metavar="FILE",
                    help="write the experiment.toml this run used (edit numbers, not syntax)")
    ap.add_argument("--strict", action="store_true", help="the field's check warnings are errors")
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
    ap.add_argument("--csv", action="store_true", help="also write field.csv (y, z, D, D_sem, count)")
    args = ap.parse_args(argv)
    if args.list:
        return args
    if args.out is None:
        raise InputError("-o/--out OUT is required (the output folder)")
    check_options(dy=args.dy, dz=args.dz, min_count=args.min_count, search_range=args.search_range,
                  diameter=args.diameter, step=args.step)
    check_output(args.out, inputs=[args.dataset, args.compare])
    return args


def check_options(*, dy, dz, min_count, search_range, diameter, step=None):
    """Refuse bad option values (one-line :class:`InputError`) before any work."""
    for name, v in (("--dy", dy), ("--search-range", search_range), ("--diameter", diameter), ("--dz", dz)):
        if v is not None:
            require_positive(name, v, "a positive length in mm")
    if min_count < 1:
        raise InputError(f"--min-count must be >= 1, got {min_count}")
    if step is not None and (step == 0 or step != step or abs(step) == float("inf")):
        raise InputError(f"--step must be a non-zero displacement in mm, got {step}")


def list_study(dataset):
    """The table of a study's scans as text (``--list``)."""
    from granmri.io import read_study

    t = read_study(dataset)
    lines = [f"{'scan':>4}  {'kind':<11}  {'geom':>4}  {'acquired':<19}  {'frames':>6}  {'matrix':<9}  "
             f"{'pixel mm':<13}  {'slices (scanner mm)':<22}  protocol / note"]
    for r in t.itertuples():
        mat = f"{r.matrix[0]}x{r.matrix[1]}" if r.matrix else "-"
        px = f"{r.pixel_size_mm[0]:.4g}x{r.pixel_size_mm[1]:.4g}" if r.pixel_size_mm else "-"
        sp = r.slice_pos_mm or ()
        sl = f"{sp[0]:.4g} .. {sp[-1]:.4g} ({len(sp)})" if len(sp) > 1 else (f"{sp[0]:.4g}" if sp else "-")
        when = "-" if r.acq_time is None or str(r.acq_time) == "NaT" else f"{r.acq_time:%Y-%m-%d %H:%M:%S}"
        geom = str(r.geometry) if r.geometry >= 0 else "-"
        note = r.protocol + (f" ({r.note})" if r.note else "")
        lines.append(f"{r.scan:>4}  {r.kind:<11}  {geom:>4}  {when:<19}  {r.frames:>6}  {mat:<9}  {px:<13}  "
                     f"{sl:<22}  {note}")
    return "\n".join(lines)


def study_input(dataset, *, step, scans, bottom, up, x_axis, diameter, progress):
    """The series of a ParaVision study and what the summary says about it."""
    from granmri.io import image_stacks, parse_scan_list, read_study, study_series
    from granmri.mri import GeometryError, localizer_bottom

    if step is None:
        raise InputError(f"{dataset}: a ParaVision study needs --step MM (the slider displacement between scans)")
    if step == 0 or step != step:
        raise InputError(f"--step must be a non-zero displacement in mm, got {step}")
    up = up or "+z"
    table = read_study(dataset)
    wanted = None if scans is None else parse_scan_list(scans)
    use, _ = image_stacks(table, wanted)
    bottom_info = dict(source="--bottom")
    if bottom is None:
        locs = table[table["kind"] == "localizer"]
        if locs.empty:
            raise InputError(f"{dataset}: no localizer in the study to find the cell bottom in; give the scanner "
                             "coordinate of the cell bottom along the slice normal with --bottom MM")
        first_t = use["acq_time"].min()
        before = locs[locs["acq_time"] <= first_t] if str(first_t) != "NaT" else locs
        loc = (before if not before.empty else locs).iloc[-1]
        try:
            est = localizer_bottom(loc["path"], use.iloc[0]["normal"], up=up, diameter=diameter)
        except GeometryError as exc:
            raise InputError(str(exc)) from None
        bottom = est.bottom_mm
        bottom_info = dict(est.to_dict(), source=f"localizer scan {int(loc['scan'])} ({loc['protocol']})")
        print(f"analyze_mri.py: cell bottom from localizer scan {int(loc['scan'])}: {est.bottom_mm:.3f} "
              f"+- {est.sd_mm:.3f} mm (scanner coordinate along the slice normal; {est.n_tracers} tracers); "
              "give --bottom to override", file=sys.stderr)
    ss = study_series(dataset, step=step, bottom=bottom, up=up, scans=wanted, x_axis=x_axis or "cols", table=table)
    info = dict(path=str(dataset), scans=list(ss.scans), skipped=list(ss.skipped), bottom_mm=float(bottom),
                bottom=bottom_info, up=up, slice_normal=list(ss.normal))
    return ss.series, info


def write_used_experiment(path, series, result):
    """``--write-experiment``: the experiment.toml of this run (scans relative to its folder)."""
    from granmri.io import write_experiment

    p = Path(path)
    if p.is_dir():
        p = p / "experiment.toml"
    base = p.resolve().parent
    names = [os.path.relpath(Path(s).resolve(), base) for s in series.scans]
    meta = {k: v for k, v in series.meta.items() if isinstance(v, (str, int, float, bool))}
    meta["walls_estimated"] = bool(result.summary["walls_estimated"])
    return write_experiment(p, step_mm=series.step, x_axis=series.x_axis, walls_px=result.summary["walls_px"],
                            slice_z_mm=series.slice_z, scans=names, frames=result.summary["frames"], meta=meta)


def run(dataset, out, *, dy=1.0, dz=None, min_count=5, search_range=0.7, diameter=0.75, compare=None,
        progress=True, step=None, scans=None, bottom=None, up=None, x_axis=None, strict=False,
        write_experiment=None, csv=False, per_step=False):
    """Analyse ``dataset`` into ``out``; returns the summary dict (also written to summary.json)."""
    from granmri.fields import Grid, load_field
    from granmri.io import is_study, read_series
    from granmri.compare import compare_fields
    from granmri.mri import analyze
    from granmri.report import save_mri_analysis

    check_options(dy=dy, dz=dz, min_count=min_count, search_range=search_range, diameter=diameter, step=step)
    ref = load_field(compare) if compare else None
    study = None
    if is_study(dataset):
        series, study = study_input(dataset, step=step, scans=scans, bottom=bottom, up=up, x_axis=x_axis,
                                    diameter=diameter, progress=progress)
    else:
        given = [f"--{k.replace('_', '-')}" for k, v in zip(STUDY_OPTIONS, (step, scans, bottom, up, x_axis))
                 if v is not None]
        if given:
            raise InputError(f"{dataset}: {', '.join(given)}: option(s) of a ParaVision study (a subject file and numbered "
                             "scan folders, no experiment.toml); this is a series folder: edit its experiment.toml")
        series = read_series(dataset)
    t0 = time.perf_counter()
    res = analyze(series, grid=Grid(dy=dy, dz=dz), diameter=diameter, min_count=min_count,
                  link_kw=dict(search_range=search_range), strict=strict, progress=progress)
    n_tr = len(res.tracks)
    if n_tr == 0:
        raise InputError(f"{dataset}: no tracers found in any scan (blank or saturated images?)")
    extra = {"dataset": str(dataset)}
    if study is not None:
        extra["study"] = study
    if ref is not None:
        extra["comparison"] = dict(reference=str(compare), **compare_fields(res.field, ref))
        if not extra["comparison"]["n_cells"]:
            z, zr = res.field["z"].values, ref["z"].values
            raise InputError(f"{compare}: the field (z {z.min():g} ... {z.max():g} mm) and the reference (z "
                             f"{zr.min():g} ... {zr.max():g} mm) share no cell with data; are the slice heights "
                             "in the cell frame (slice_z_mm, --bottom)?")
    per = None
    if per_step:
        from granmri.transient import analyze_per_step

        per = analyze_per_step(res)
    extra["seconds"] = dict(res.summary["seconds"], analysis_wall=round(time.perf_counter() - t0, 3))
    summary = save_mri_analysis(res, out, extra=extra, per_step=per)
    if csv:
        from granmri.fields import save_field_csv

        save_field_csv(res.field, Path(out) / "field.csv")
    if write_experiment:
        write_used_experiment(write_experiment, series, res)
    return summary, res, series


def main(argv):
    args = parse(argv)
    if args.list:
        print(list_study(args.dataset))
        return 0
    with output_folder(args.out, inputs=[args.dataset, args.compare],
                       note=command_line("analyze_mri.py", argv)) as tmp:
        summary, res, _ = run(args.dataset, tmp, dy=args.dy, dz=args.dz, min_count=args.min_count,
                              search_range=args.search_range, diameter=args.diameter, compare=args.compare,
                              progress=not args.no_progress, step=args.step, scans=args.scans,
                              bottom=args.bottom, up=args.up, x_axis=args.x_axis, strict=args.strict,
                              write_experiment=args.write_experiment, csv=args.csv, per_step=args.per_step)
    for w in summary.get("warnings", []):
        print(f"analyze_mri.py: warning: {w}", file=sys.stderr)
    msg = (f"analyze_mri.py: {summary['n_scans']} scans, {len(res.tracks)} tracers, {summary['n_links']} links, "
           f"{summary['cells_with_data']} cells in {summary['seconds']['total']:.1f} s")
    if "study" in summary and summary["study"]["skipped"]:
        msg += "; skipped scans " + ", ".join(f"{d['scan']} ({d['reason']})" for d in summary["study"]["skipped"])
    if "comparison" in summary:
        msg += f"; RMS vs reference {summary['comparison']['rms']:.4f}"
    print(msg + f"; wrote {Path(args.out)}/")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="analyze_mri.py"))
