#!/usr/bin/env python3
"""The seed-to-seed spread behind the statistical tests' tolerances (issue 18 item 2).

Runs each statistical test's measurement (the same function the test calls) over the
seeds 0..9 and writes, per row, the mean, the standard deviation, the range, the test's
bar and the 4-sigma bound to ``docs/test-tolerances.md``, and whether every seed passes
the bar.  A bar is acceptable when it is no wider than the 4-sigma bound of the measured
spread (or a physical bound named in the test) and every seed passes it; the printout
marks rows that break either rule.  Each test names its row in its docstring.

    python3 run.py bench benchmarks/bench_test_tolerances.py [--seeds N] [--only NAME,...]

``--only`` re-measures the named measurements (keys of ``MEASUREMENTS``, e.g.
``mri,heights08``) and replaces only their rows in the existing doc, each marked with
the date it was re-measured; the other rows stay as they were.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests package of this checkout

from granmri.report import write_text  # noqa: E402
from tests.granmri.excavation.test_profiles import oblique_boundary_rms  # noqa: E402
from tests.granmri.test_mri_accuracy import WIDTH, mri_accuracy  # noqa: E402
from tests.granmri.tracers.test_anisotropic import anisotropic_errors  # noqa: E402
from tests.granmri.tracers.test_location import ring_polish_gain  # noqa: E402
from tests.granmri.tracers.test_mutants_location import undersampled_errors  # noqa: E402
from tests.granmri.tracers.test_scan import (  # noqa: E402
    realistic_height_errors,
    scan_height_errors,
    thick_slice_height_errors,
)
from tests.granmri.tracers.test_subpixel import faint_fraction_errors  # noqa: E402

MEASUREMENTS = {
    "oblique": lambda s: {"rms": oblique_boundary_rms(s)},
    "heights": lambda s: dict(zip(("found", "rms"), thick_slice_height_errors(s))),
    "heights08": scan_height_errors,
    "aniso_cols": lambda s: anisotropic_errors(s, "cols"),
    "aniso_rows": lambda s: anisotropic_errors(s, "rows"),
    "ring": lambda s: dict(zip(("gauss", "ring", "ratio"), ring_polish_gain(s))),
    "mri": mri_accuracy,
    "real12": lambda s: dict(zip(("found", "rms", "bias"), realistic_height_errors(s, 1.2))),
    "real06": lambda s: dict(zip(("found", "rms", "bias"), realistic_height_errors(s, 0.6))),
    "undersampled": undersampled_errors,
    "faint": faint_fraction_errors,
}


@dataclass(frozen=True)
class Row:
    """One tolerance: the measurement and key it reads, the test's bar and its sense
    (``upper``: value < bar; ``lower``: value > bar; ``abs``: |value - expected| < bar)."""

    name: str
    measurement: str
    key: str
    bar: float
    kind: str
    test: str
    expected: float = 0.0


_MRI = "tests/granmri/test_mri_accuracy.py::"
_H08 = "tests/granmri/tracers/test_scan.py::test_locate_scan_heights_within_quarter_spacing"
ROWS = [
    Row("excavation oblique boundary RMS (mm)", "oblique", "rms", 0.396, "upper",
        "tests/granmri/excavation/test_profiles.py::test_oblique_boundary_read_at_the_counting_noise_floor"),
    Row("tracer heights, thickness 1.2 mm, spacing 0.8 mm: RMS (mm)", "heights", "rms", 0.116, "upper",
        "tests/granmri/tracers/test_scan.py::test_heights_use_the_slice_thickness_not_the_spacing"),
    Row("tracer heights, thickness 1.2 mm, spacing 0.8 mm: found fraction", "heights", "found", 0.91, "lower",
        "tests/granmri/tracers/test_scan.py::test_heights_use_the_slice_thickness_not_the_spacing"),
    Row("tracer heights, thickness = spacing 0.8 mm: found fraction", "heights08", "found", 0.88, "lower", _H08),
    Row("tracer heights, thickness = spacing 0.8 mm: RMS (mm)", "heights08", "rms", 0.135, "upper", _H08),
    Row("tracer heights, thickness = spacing 0.8 mm: within a quarter spacing", "heights08", "quarter", 0.85,
        "lower", _H08),
    Row("tracer heights, thickness = spacing 0.8 mm: bias (mm)", "heights08", "bias", 0.022, "abs", _H08),
    Row("tracer heights, thickness = spacing 0.8 mm: median in-plane error (px)", "heights08", "xy_median_px", 0.085,
        "upper", _H08),
    Row("tracer heights, thickness = spacing 0.8 mm: plain centroid RMS (mm), for reference", "heights08",
        "centroid_rms", math.nan, "info", "-"),
    Row("non-square pixels, x along columns: x RMS (mm)", "aniso_cols", "x_rms", 0.016, "upper",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[cols]"),
    Row("non-square pixels, x along columns: y RMS (mm)", "aniso_cols", "y_rms", 0.013, "upper",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[cols]"),
    Row("non-square pixels, x along columns: x slope", "aniso_cols", "x_slope", 3.2e-3, "abs",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[cols]", 1.0),
    Row("non-square pixels, x along columns: y slope", "aniso_cols", "y_slope", 3.2e-3, "abs",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[cols]", 1.0),
    Row("non-square pixels, x along rows: x RMS (mm)", "aniso_rows", "x_rms", 0.016, "upper",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[rows]"),
    Row("non-square pixels, x along rows: y RMS (mm)", "aniso_rows", "y_rms", 0.013, "upper",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[rows]"),
    Row("non-square pixels, x along rows: x slope", "aniso_rows", "x_slope", 3.2e-3, "abs",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[rows]", 1.0),
    Row("ring polish gain (ring RMS / Gaussian RMS)", "ring", "ratio", 0.967, "upper",
        "tests/granmri/tracers/test_location.py::test_ring_polish_gains_what_it_claims"),
    Row("ring polish: ring RMS (px)", "ring", "ring", 0.095, "upper",
        "tests/granmri/tracers/test_location.py::test_ring_polish_gains_what_it_claims"),
    Row("Gaussian centroid alone: RMS (px), for reference", "ring", "gauss", math.nan, "info", "-"),
    Row("MRI moving plateau", "mri", "moving", 0.0026, "abs", _MRI + "test_plateaus_at_zero_and_one", 1.0),
    Row("MRI fixed plateau", "mri", "fixed", 0.001, "abs", _MRI + "test_plateaus_at_zero_and_one", 0.0),
    Row("MRI zone width (median over heights), error (mm)", "mri", "width_median", 0.11, "abs",
        _MRI + "test_zone_centres_and_widths", math.sqrt(WIDTH ** 2 + 1 / 6) - WIDTH),
    Row("MRI zone centre (median over heights), |error| (mm)", "mri", "center_median", 0.118, "upper",
        _MRI + "test_zone_centres_and_widths"),
    Row("MRI zone centre (largest over heights), |error| (mm), not tested", "mri", "center_max", math.nan, "info", "-"),
    Row("MRI zone width (largest over heights), |error| (mm), not tested", "mri", "width_max", math.nan, "info", "-"),
    Row("MRI field RMS of D", "mri", "rms", 0.0167, "upper", "tests/granmri/test_mri.py::test_field_matches_truth"),
    Row("MRI zone centre (median over heights), |error| (mm), test_mri", "mri", "center_median", 0.118, "upper",
        "tests/granmri/test_mri.py::test_field_matches_truth"),
]
_US = "tests/granmri/tracers/test_mutants_location.py::test_undersampled_spots_profile_and_positions_are_not_pixel_locked"
_FAINT = "tests/granmri/tracers/test_subpixel.py::test_faint_spots_fractional_positions_are_flat"
ROWS += [
    Row("undersampled spots (Gaussian 0.6 px, SNR 100): profile rms, relative error", "undersampled", "width",
        0.012, "abs", _US),
    Row("undersampled spots (Gaussian 0.6 px, SNR 100): error slope on the offset from the pixel centre",
        "undersampled", "lock_slope", 0.012, "abs", _US),
    Row("undersampled spots (Gaussian 0.6 px, SNR 100): RMS radial error (px)", "undersampled", "rms", 0.014,
        "upper", _US),
    Row("faint spots (Gaussian 1-1.5 px, peak SNR 3-8): excess in the half pixel around integers", "faint",
        "excess", 0.073, "abs", _FAINT),
    Row("faint spots (Gaussian 1-1.5 px, peak SNR 3-8): error slope on the offset from the pixel centre", "faint",
        "lock_slope", 0.022, "abs", _FAINT),
    Row("faint spots (Gaussian 1-1.5 px, peak SNR 3-8): found fraction", "faint", "found", 0.992, "lower", _FAINT),
]
_REAL = "tests/granmri/tracers/test_scan.py::test_realistic_seed_heights_within_a_quarter_spacing"
for _t, _key, _m, _b in (("1.2", "real12", "rms", 0.103), ("1.2", "real12", "found", 0.935),
                         ("1.2", "real12", "bias", 0.017), ("0.6", "real06", "rms", 0.196),
                         ("0.6", "real06", "found", 0.90), ("0.6", "real06", "bias", 0.040)):
    ROWS.append(Row(f"realistic seeds, thickness {_t} mm, spacing 0.8 mm: height {_m}" + (" (mm)" if _m != "found" else ""),
                    _key, _m, _b, {"rms": "upper", "found": "lower", "bias": "abs"}[_m], f"{_REAL}[{_t}]"))


def _bound(row, mean, sd):
    if row.kind == "upper":
        return mean + 4 * sd
    if row.kind == "lower":
        return mean - 4 * sd
    if row.kind == "abs":
        return abs(mean - row.expected) + 4 * sd
    return math.nan


def _passes(row, v):
    if row.kind == "upper":
        return v < row.bar
    if row.kind == "lower":
        return v > row.bar
    if row.kind == "abs":
        return abs(v - row.expected) < row.bar
    return True


def _verdict(row, values, bound):
    if row.kind == "info":
        return "-"
    ok_seeds = all(_passes(row, v) for v in values)
    if row.kind == "lower":
        tight = row.bar >= bound - 0.05 * abs(bound)
    else:
        tight = row.bar <= bound * 1.05 + 1e-12
    return ("every seed passes" if ok_seeds else "A SEED FAILS") + ("" if tight else "; BAR WIDER THAN 4 SIGMA")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    ap.add_argument("--only", default=None,
                    help=f"comma-separated measurements to re-measure ({', '.join(MEASUREMENTS)}); their rows are "
                         "replaced in the existing doc, the others kept")
    args = ap.parse_args(argv)
    only = None if args.only is None else [m.strip() for m in args.only.split(",") if m.strip()]
    if only is not None and (not only or set(only) - set(MEASUREMENTS)):
        ap.error(f"--only: expected names among {', '.join(MEASUREMENTS)}, got {args.only!r}")
    seeds = range(args.seeds)
    values = {}
    for name, fn in MEASUREMENTS.items():
        if only is not None and name not in only:
            continue
        t = time.perf_counter()
        values[name] = [fn(s) for s in seeds]
        print(f"{name}: {args.seeds} seeds in {time.perf_counter() - t:.1f} s", flush=True)
    lines = ["| row | test | mean | sd | min | max | bar | 4-sigma bound | seeds |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in ROWS:
        if row.measurement not in values:
            continue
        v = np.array([d[row.key] for d in values[row.measurement]], float)
        mean, sd = float(v.mean()), float(v.std(ddof=1))
        bound = _bound(row, mean, sd)
        sense = {"upper": "< ", "lower": "> ", "abs": f"\\|v - {row.expected:.4g}\\| < ", "info": ""}[row.kind]
        bar = "-" if row.kind == "info" else f"{sense}{row.bar:.4g}"
        verdict = _verdict(row, v, bound)
        lines.append(f"| {row.name} | `{row.test}` | {mean:.5g} | {sd:.2g} | {v.min():.5g} | {v.max():.5g} | {bar} "
                     f"| {bound:.4g} | {verdict} |")
        print(f"{row.name:70s} mean {mean:.5g} sd {sd:.2g} [{v.min():.5g}, {v.max():.5g}] bar {bar} "
              f"4-sigma {bound:.4g}  {verdict}")
    out = Path(__file__).resolve().parents[1] / "docs" / "test-tolerances.md"
    if only is not None:
        _replace_rows(out, lines[2:], f"re-measured {time.strftime('%Y-%m-%d')} with --only")
        print(f"wrote {len(lines) - 2} rows into {out}")
        return
    text = ("# Tolerances of the statistical tests\n\n"
            f"Written by `python3 run.py bench benchmarks/bench_test_tolerances.py` on {time.strftime('%Y-%m-%d')}, "
            f"seeds 0..{args.seeds - 1}; each measurement is the function the test itself calls. "
            "sd is the seed-to-seed standard deviation; the 4-sigma bound is mean + 4 sd (upper bars), "
            "mean - 4 sd (lower bars) or |mean - expected| + 4 sd (two-sided bars). "
            "A test's bar must not be wider than its 4-sigma bound (or a physical bound the test names) "
            "and every seed must pass it.\n\n" + "\n".join(lines) + "\n\n" + NOTES)
    write_text(out, text)
    print(f"wrote {out}")


def _replace_rows(path, new_lines, mark):
    """Replace in the doc at ``path`` the table rows named like ``new_lines`` (the first
    cell), each name marked with ``mark``; rows the doc does not have (a new row of
    ``ROWS``) are added at the end of its table."""
    text = path.read_text()
    lines = text.split("\n")
    index = {ln.split(" | ")[0].split(" (re-measured ")[0]: i for i, ln in enumerate(lines) if ln.startswith("| ")}
    last = max(index.values()) if index else len(lines) - 1
    for new in new_lines:
        name = new.split(" | ")[0]
        if name not in index:
            last += 1
            lines.insert(last, new.replace(name, f"{name} ({mark})", 1))
            continue
        lines[index[name]] = new.replace(name, f"{name} ({mark})", 1)
    write_text(path, "\n".join(lines))


NOTES = """## Notes

- **Expected values.** The excavation oblique-boundary RMS has a physical floor: summing
  Bernoulli area fractions gives sqrt(pixel_size * sx / sqrt(pi)) = 0.341 mm for a smear
  sx = 0.5 sqrt(17) mm at 0.1 mm pixels; the reading sits at it.  The MRI zone width of a
  1 mm-binned erf of width 1.5 mm is sqrt(1.5^2 + 1/6) = 1.5546 mm (a box average adds
  dy^2 / 12 to the variance), the "expected" of its row.
- **Heavy tails.** The largest zone-centre and zone-width errors over the heights of an
  MRI field are not tested: at seed 1, height 12.4 mm, the cell at the zone centre is
  empty and the weighted erf fit puts a step sharper than the 1 mm cells exactly on the
  neighbouring cell (width 0.002 mm, "ok"), because that cell's D_sem (0.00x) is far
  below the model error of fitting cell means with a point erf.  The medians over the
  heights are tested instead.  Since then `granmri.profiles.fit_erf` flags such a fit
  (`resolved=False`: a width below half the gap around the centre, reported as that
  upper bound, the centre error at least gap / sqrt(12)); the rows above were measured
  before that change.
- **What each bar catches** (each bug planted alone, the test failing): the oblique-window
  widening dropped (RMS 0.439 +- 0.018 mm); the slice spacing taken for the thickness in
  the height fit (0.130 +- 0.007 mm over seeds 0..9, smallest 0.117, with the
  effective-diameter fit of issue 12; 0.134 +- 0.007, smallest 0.125, before); x from the row pixel size or a 2 % x pixel size
  (slope 1.02); the ring polish dropped (ratio 1); the slider step 2 % off (moving
  plateau 0.98).
"""


if __name__ == "__main__":
    main()
