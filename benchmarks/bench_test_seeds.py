#!/usr/bin/env python3
"""Run the statistical tests of tests/granmri (outside test_mri*.py and test_transient.py)
with each of the seeds 0..9 in place of their own (issue 18 item 2: no test depends on its
seed).

    python3 run.py bench benchmarks/bench_test_seeds.py [--seeds N] [--first K] [--only WORD,...]

``--first K`` runs the seeds K..K+N-1 instead: seeds that the tolerance benchmark did not
measure, to check that the bars set from seeds 0..9 hold for others.

Each test keeps its seed as a module constant (e.g. FAMILY_SEED in
tests/granmri/tracers/test_location.py) or a parameter; here the constant is set to each
seed in turn (fixtures rebuilt with it) and the test function is called as pytest would.
benchmarks/bench_test_tolerances.py measures each bar's quantity over the same seeds;
this runs the tests themselves, every assertion of each, so that a test combining several
checks is seen to pass as a whole.  Prints one line per test (the seeds that fail, with
the assertion) and exits non-zero when a seed fails.  About 1.5 minutes of CPU.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests package of this checkout


def _with(mod, name, seed, fn, *args):
    """Call ``fn(*args)`` with ``mod.name`` set to ``seed`` (restored afterwards)."""
    old = getattr(mod, name)
    setattr(mod, name, seed)
    try:
        return fn(*args)
    finally:
        setattr(mod, name, old)


def _in_tmp(fn):
    """``fn(directory)`` in a temporary directory removed afterwards."""
    with tempfile.TemporaryDirectory() as d:
        return fn(Path(d))


def cases():
    """[(label, f(seed))] of the tests run by this benchmark."""
    from tests.granmri import test_mutants_mri as tmm
    from tests.granmri import test_mutants_profiles as tmpr
    from tests.granmri import test_profiles as tpr
    from tests.granmri.excavation import test_calibration as ec
    from tests.granmri.excavation import test_profiles as ep
    from tests.granmri.tracers import test_anisotropic as ta
    from tests.granmri.tracers import test_linking as tk
    from tests.granmri.tracers import test_location as tl
    from tests.granmri.tracers import test_mutants_location as tml
    from tests.granmri.tracers import test_mutants_predict as tmp
    from tests.granmri.tracers import test_mutants_scan as tms
    from tests.granmri.tracers import test_predict as tp
    from tests.granmri.tracers import test_scan as ts
    from tests.granmri.tracers import test_series as tse
    from tests.granmri.tracers import test_subpixel as tsp

    def snr10(s):
        im = tl.snr10_image_set(s)
        for t in (tl.test_locate_snr10_rms_error_below_0p1_px, tl.test_locate_no_subpixel_bias,
                  tl.test_locate_binarized_blob_centroids, tl.test_locate_clipped_tracer_peaks,
                  tl.test_locate_pixel_size_and_columns):
            t(im)

    def links(s):
        tr = tk._tracks_truth(s)
        tk.test_link_paper_density_16px_steps(tr)
        tk.test_link_leaving_and_entering_tracers_never_linked_to_strangers(tr)

    def chess(s):
        c = ec.chess_photos(s)
        ec.test_calibration_recovers_the_lens_and_matches_opencv(c)
        ec.test_find_board_on_a_large_photo_refines_at_full_resolution(c)
        ec.test_apply_calibration_keeps_the_markers(c)

    out = [
        ("test_scan: heights, thickness = spacing", ts.test_locate_scan_heights_within_quarter_spacing),
        ("test_scan: heights, thickness 1.2 mm", ts.test_heights_use_the_slice_thickness_not_the_spacing),
        *[(f"test_scan: realistic seeds, {th} mm",
           lambda s, th=th: _with(ts, "REALISTIC_SEED", s, ts.test_realistic_seed_heights_within_a_quarter_spacing, th))
          for th in (1.2, 0.6)],
        ("test_scan: lowest slab", lambda s: _with(ts, "BOTTOM_SEED", s, ts.test_a_seed_inside_the_lowest_slab_rests_on_the_bottom)),
        *[(f"test_anisotropic: x along {ax}",
           lambda s, ax=ax: _with(ta, "ANISO_SEED", s, ta.test_locate_series_non_square_pixels_x_and_y_in_mm, ax))
          for ax in ("cols", "rows")],
        ("test_subpixel: faint spots", lambda s: _with(tsp, "FAINT_SEED", s, tsp.test_faint_spots_fractional_positions_are_flat)),
        ("test_subpixel: faint refit", lambda s: _with(tsp, "REFIT_SEED", s,
                                                       tsp.test_faint_centres_are_refitted_with_a_smoother_template)),
        ("test_location: SNR-10 images (5 tests)", snr10),
        ("test_location: blank slice", lambda s: _with(tl, "BLANK_SEED", s, tl.test_locate_blank_and_saturated_slices)),
        *[(f"test_location: family {f}",
           lambda s, f=f: _with(tl, "FAMILY_SEED", s, tl.test_locate_measures_every_spot_family_without_bias, f))
          for f in tl.FAMILIES],
        *[(f"test_location: SNR 3 {f}", lambda s, f=f: tl.test_locate_detects_faint_small_spots(f, seed=s))
          for f in tl.SNR3_BARS],
        ("test_location: trackpy-style", lambda s: _with(tl, "TRACKPY_SEED", s, tl.test_locate_on_trackpy_artificial_style_spots)),
        ("test_location: noise detections",
         lambda s: _with(tl, "NOISE_SEED", s, tl.test_expected_noise_detections_match_noise_images)),
        ("test_location: Rayleigh-floor noise detections",
         lambda s: _with(tl, "RAYLEIGH_SEED", s, tl.test_expected_noise_detections_on_a_rayleigh_floor)),
        ("test_location: a slice with a few spots",
         lambda s: _with(tl, "FEW_SEED", 1000 + s, tl.test_a_slice_with_a_few_spots_keeps_them)),
        ("test_linking: paper density, strangers", links),
        ("test_linking: a scan missing, no motion",
         lambda s: _with(tk, "GAP_SEED", s, tk.test_link_missing_scan_and_no_moving_tracers)),
        ("test_mutants_location: wrong scale", tml.test_a_wrong_autocorrelation_scale_is_remeasured_from_the_profile),
        ("test_mutants_location: undersampled", tml.test_undersampled_spots_profile_and_positions_are_not_pixel_locked),
        ("test_mutants_location: bar at its cap",
         lambda s: _with(tml, "CAP_SEED", s, tml.test_bar_stays_at_its_cap_when_lowering_adds_no_spot)),
        ("test_mutants_location: centroid window",
         lambda s: _with(tml, "CENTROID_SEED", s, tml.test_centroid_window_stops_at_three_weight_sigmas)),
        ("test_mutants_scan: end slabs", lambda s: tms.test_seeds_in_the_end_slabs_keep_their_height(tms._edge_scan(s))),
        *[(f"test_mutants_mri: check_motion {seen}",
           lambda s, a=(dx, dy, seen): _with(tmm, "DIRECTION_SEED", s, tmm.test_check_motion_sees_every_direction, *a))
          for dx, dy, seen in ((-2.5, 0.0, "-x"), (0.0, -2.5, "-y"), (0.0, 2.5, "+y"))],
        ("test_mutants_mri: across tolerance",
         lambda s: _with(tmm, "ACROSS_SEED", s, tmm.test_check_motion_across_tolerance_grows_with_the_step)),
        ("test_mutants_predict: smoothing",
         lambda s: _with(tmp, "SMOOTH_SEED", s, tmp.test_predict_table_defaults_min_count_and_smoothing)),
        ("test_predict: medians", lambda s: _with(tp, "PREDICT_SEED", s, tp.test_predict_table_medians_and_counts)),
        ("test_series: cell frame", lambda s: tse.test_locate_series_cell_frame_columns_and_views(tse.small_series(s))),
        ("test_mutants_profiles: falling step",
         lambda s: _with(tmpr, "FALLING_SEED", s, tmpr.test_falling_profile_with_fixed_levels)),
        ("test_profiles: erf fit", lambda s: _with(tpr, "ERF_SEED", s, tpr.test_fit_recovers_centre_and_width_within_errors)),
        ("excavation/test_profiles: smeared boundary",
         lambda s: _with(ep, "SMEARED_SEED", s, ep.test_layer_profile_unbiased_for_a_randomly_smeared_boundary)),
        ("excavation/test_profiles: x0 and shear", lambda s: _with(ep, "X0_SEED", s, ep.test_x0_and_shear_estimates)),
        ("excavation/test_profiles: oblique boundary", ep.test_oblique_boundary_read_at_the_counting_noise_floor),
        ("excavation/test_calibration: chessboard (3 tests)", chess),
        ("excavation/test_calibration: ChArUco",
         lambda s: _in_tmp(lambda d: _with(ec, "CHARUCO_SEED", s, ec.test_charuco_and_refusals, d))),
    ]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    ap.add_argument("--first", type=int, default=0, help="first seed (default 0)")
    ap.add_argument("--only", default=None, help="comma-separated words; run the tests whose label has one")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error(f"--seeds: expected at least 1, got {args.seeds}")
    if args.first < 0:
        ap.error(f"--first: expected a seed >= 0, got {args.first}")
    seeds = range(args.first, args.first + args.seeds)
    words = None if args.only is None else [w.strip() for w in args.only.split(",") if w.strip()]
    warnings.simplefilter("ignore")
    failed = 0
    for label, fn in cases():
        if words and not any(w in label for w in words):
            continue
        t = time.process_time()
        bad = []
        for s in seeds:
            try:
                fn(s)
            except AssertionError as e:
                bad.append((s, str(e).splitlines()[0][:160] if str(e) else "assert"))
        failed += len(bad)
        verdict = f"every seed {seeds[0]}..{seeds[-1]} passes" if not bad else f"SEEDS FAIL: {[b[0] for b in bad]}"
        print(f"{label:52s} {verdict}  ({time.process_time() - t:.1f} s CPU)", flush=True)
        for s, m in bad:
            print(f"    seed {s}: {m}")
    print(f"{failed} failing test-seed pairs")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
