#!/usr/bin/env python3
"""Fit a series of measured fields: the paper's quantitative results from measurements.

    fit_series.py SERIES.toml -o OUT/ [--cache DIR | --no-cache] [--no-critical] [--no-band-fit]

SERIES.toml lists the experiments (each a measured field.nc of analyze_mri.py or
analyze_excavation.py, its scene and method; README "Fitting a series"). For each: the
zone centre lines (both branches where it splits), the angles from the interface
normal, the branch fraction and zone widths, each with its uncertainty and beside the
Monte Carlo model of its scene (the model's own noise counted in every difference);
for the series: the friction ratio mu_h/mu_l three ways (closed form 1/sin(beta) with
its systematic error on each geometry measured on the model field, the narrow band's
path fitted to the centre lines with its gap to the model field divided out, the Monte
Carlo surrogate of model.surrogate where installed), where the series switches branch (h_c, y_c) beside
the closed form, the narrow band and the Monte Carlo, and the a/d calibrations the file
asks for. Writes report.html (self-contained: open it from disk), report.json,
summary.md and the figures (PNG and PDF) into OUT/. Model fields and critical
geometries are kept in a cache keyed by scene, settings and code version (default
$XDG_CACHE_HOME/granmri or ~/.cache/granmri). OUT/ is written as a whole at the end.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granmri.cli import check_output, command_line, help_text, output_folder, run_cli  # noqa: E402


def parse(argv):
    ap = argparse.ArgumentParser(prog="fit_series.py", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("series", help="series file (SERIES.toml)")
    ap.add_argument("-o", "--out", required=True,
                    help="output folder (new, or one written by a granmri program before: it is replaced)")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--cache", help="folder of the model cache (default $XDG_CACHE_HOME/granmri or ~/.cache/granmri)")
    g.add_argument("--no-cache", action="store_true", help="keep no model fields (recompute every run)")
    ap.add_argument("--no-critical", action="store_true",
                    help="skip the narrow band's critical geometries (a bisection per cell kind, cached)")
    ap.add_argument("--no-band-fit", action="store_true",
                    help="skip the narrow-band path fit of the friction ratio (a few seconds per closed cell)")
    args = ap.parse_args(argv)
    check_output(args.out, inputs=[args.series])
    return args


def main(argv):
    args = parse(argv)
    from model.series_fit import default_cache, fit_series, read_series
    from model.series_report import format_estimate as est, write_series_report

    t0 = time.perf_counter()
    spec = read_series(args.series)
    cache = None if args.no_cache else Path(args.cache) if args.cache else default_cache()
    inputs = [args.series] + [e.field for e in spec.experiments]
    check_output(args.out, inputs=inputs)
    fit = fit_series(spec, cache=cache, critical=not args.no_critical, band_fit=not args.no_band_fit, progress=True)
    cmd = command_line("fit_series.py", argv)
    with output_folder(args.out, inputs=inputs, note=cmd) as tmp:
        doc = write_series_report(fit, tmp, command=cmd)
    fr = doc["friction_ratio"]
    for w in doc["warnings"]:
        print(f"fit_series.py: warning: {w}", file=sys.stderr)

    sw = "; ".join(f"{'h_c' if c == 'closed' else 'y_c'} {est(s['measured'])} mm" for c, s in doc["switch"].items())
    cal = "".join(f"; a/d of {c['material']} {est(c['a_over_d'])} (scene {c['scene_a_over_d']})"
                  for c in doc["calibration"])
    print(f"fit_series.py: {len(spec.experiments)} experiments; mu_h/mu_l (a) {est(fr['angle'])}, "
          f"(b) {est(fr['band_corrected'])} (raw fit {est(fr['band'])}), (c) {est(fr['mc'])}; {sw}{cal} "
          f"({time.perf_counter() - t0:.0f} s); wrote {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="fit_series.py"))
