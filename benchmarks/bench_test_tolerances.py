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
the date it was re-measured (rows the doc does not have yet are added to its table); the
other rows stay as they were.  A row may name a physical bound (the claim the test
checks), which its bar may take instead of the 4-sigma bound.  The doc's hand-written
inventory of the statistical tests (its last section) is kept by every run.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests package of this checkout

from granmri.report import write_text  # noqa: E402
from tests.granmri.excavation.test_profiles import oblique_boundary_rms, smeared_boundary_bias, x0_shear_errors  # noqa: E402
from tests.granmri.test_mri_accuracy import WIDTH, mri_accuracy  # noqa: E402
from tests.granmri.tracers.test_anisotropic import anisotropic_errors  # noqa: E402
from tests.granmri.tracers.test_location import (  # noqa: E402
    FAMILIES,
    RMS_BAR,
    SNR3_BARS,
    artificial_style_errors,
    family_errors,
    ring_polish_gain,
    snr10_image_set,
    snr10_shape_stats,
    snr10_stats,
)
from tests.granmri.tracers.test_mutants_location import undersampled_errors  # noqa: E402
from tests.granmri import test_mri as _tm  # noqa: E402
from tests.granmri.test_mri_sem import sem_ratio, step_pulls  # noqa: E402
from tests.granmri.test_transient import false_alarm_ends, transient_decision  # noqa: E402
from tests.model.fit_fields import RATIO  # noqa: E402
from tests.model.test_fit import band_fit, open_bent_measurement, split_closed_measurement, straight_closed_fit  # noqa: E402
from tests.model.montecarlo.test_ensemble_physics import (  # noqa: E402
    closed_series,
    d_sem_honesty,
    incidence_excess,
    open_branches,
    open_exit,
    snell_ratios,
    split_glass,
)
from tests.granmri.tracers.test_scan import (  # noqa: E402
    realistic_height_errors,
    scan_height_errors,
    thick_slice_height_errors,
)
from tests.granmri.tracers.test_subpixel import faint_fraction_errors, faint_refit_errors  # noqa: E402
from tests.granmri.test_profiles_tracers import known_points, step_comparison, tracer_fit_pulls  # noqa: E402

def _family(seed, family):
    e = family_errors(seed, family)
    lo, se_lo, hi, se_hi = e["frac"]
    pulls = [abs(b) / se for b, se in zip(e["bias"], e["se"])] + [abs(lo) / se_lo, abs(hi) / se_hi]
    return dict(rms=e["rms"], found=e["found"], false=e["false"], pull=max(pulls))


def _snr3(seed, family):
    """The SNR-3 test's three pooled images 3 seed .. 3 seed + 2."""
    es = [family_errors(3 * seed + k, family, snr=3.0) for k in range(3)]
    return dict(found=float(np.mean([e["found"] for e in es])),
                false=sum(e["false"] for e in es) / sum(e["n"] for e in es))


def _fit_straight(seed):
    m, a = straight_closed_fit(seed)
    return dict(pull=(a.value - RATIO) / a.error, rel=a.value / RATIO - 1, err=a.error, frac=m.fraction.value)


_BAND = []


def _fit_band(seed):
    if not _BAND:
        from model import load_scene
        from model.narrow_band import narrow_band
        _BAND.append(narrow_band(load_scene("closed_h10"), 0.6, stencil=6))
    m, f = band_fit(seed, _BAND[0])
    e = f.estimate
    from model.fit import ratio_from_angle
    return dict(pull=(e.value - RATIO) / e.error, rel=e.value / RATIO - 1, cost=f.cost_s,
                angle_rel=ratio_from_angle(m).value / RATIO - 1)


def _fit_split(seed):
    m = split_closed_measurement(seed)
    f = m.fraction
    t = m.branches.table
    mid = t[(t["other"] > 20) & (t["other"] < 25)]
    return dict(dev=f.value - 0.4, pull=(f.value - 0.4) / f.error, c1=float(np.max(np.abs(mid["centre_1"] - 3.0))),
                c2=float(np.max(np.abs(mid["centre_2"] - 12.5))))


def _fit_open(seed):
    f = open_bent_measurement(seed).fraction
    return dict(dev=f.value - 0.3, pull=(f.value - 0.3) / f.error)


def _mri_suite(seed):
    """test_mri.py's measurements with its render seed MRI_SEED replaced by ``seed``."""
    from data_synthetic.mri import render_series
    from granmri.mri import analyze

    field = _tm.toy_field()
    rendered = render_series(field, _tm.SCENE, seed=seed, n_scans=6, z_range=_tm.Z_RANGE, fov_x=25.0)
    result = analyze(rendered.series)
    out = {f"field_{k}": v for k, v in _tm.field_checks(result.field, field).items()}
    out.update({f"links_{k}": v for k, v in _tm.link_checks(result, rendered).items()})
    out["links_strangers"] = out["links_from_left"] + out["links_to_entered"]
    out["missing_rms"] = _tm.missing_scan(rendered, field)[1]
    out.update({f"walls_{k}": v for k, v in _tm.walls_from_tracers(rendered, field).items()})
    out.update({f"blank_{k}": v for k, v in _tm.blank_slices(rendered, field).items()})
    _, out["bin_n"], out["bin_rms"] = _tm.binarized_series(seed + 1)
    out.update({f"still_{k}": v for k, v in _tm.no_moving_series(seed + 2).items()})
    _, out["rows_n"], out["rows_rms"] = _tm.rows_series(seed + 3, field)
    return out


def _pipeline_mri(seed):
    """tests/pipelines/test_analyze_mri.py::test_pipeline_outputs's run with dataset seed ``seed``."""
    import contextlib
    import io
    import tempfile

    from granmri.cli import run_cli
    from tests.pipelines import test_analyze_mri as tp

    with tempfile.TemporaryDirectory() as tmp:
        ds = tp.make_small_dataset(Path(tmp) / "ds", seed)
        out = Path(tmp) / "res"
        with contextlib.redirect_stdout(io.StringIO()):
            rc = run_cli(tp.analyze_mri.main, [str(ds), "-o", str(out), "--compare", str(ds / "field.nc"),
                                               "--no-progress"], prog="analyze_mri.py")
        if rc != 0:
            raise SystemExit(f"bench_test_tolerances.py: analyze_mri.py failed for seed {seed}")
        e = tp.pipeline_stats(ds, out)
    e.pop("summary")
    return e


def _pipeline_mri_gaps(seed):
    """tests/pipelines/test_analyze_mri.py's scan-missing and study runs with dataset seed ``seed``."""
    import contextlib
    import io
    import tempfile

    from data_synthetic.study import write_reference_study
    from granmri.cli import run_cli
    from tests.pipelines import test_analyze_mri as tp

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ds = tp.make_small_dataset(tmp / "ds", seed)
        rc, se, summary = tp.missing_scan_run(ds, tmp / "gap")
        if rc != 0:
            raise SystemExit(f"bench_test_tolerances.py: analyze_mri.py (a scan missing) failed for seed {seed}: {se}")
        study = write_reference_study(ds, tmp / "pv" / "study", other_after=2)
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            rc = run_cli(tp.analyze_mri.main, tp.study_args(study, ds, tmp / "o", tmp / "exp" / "experiment.toml"),
                         prog="analyze_mri.py")
        if rc != 0:
            raise SystemExit(f"bench_test_tolerances.py: analyze_mri.py (the study) failed for seed {seed}")
        study_rms = json.loads((tmp / "o" / "summary.json").read_text())["comparison"]["rms"]
    return dict(missing_rms=summary["comparison"]["rms"], study_rms=study_rms)


def _per_step(seed):
    """tests/pipelines/test_per_step.py's make_synthetic.py --transient and analyze_mri.py
    --per-step run with render seed ``seed``."""
    import contextlib
    import io
    import tempfile

    from granmri.cli import run_cli
    from tests.pipelines import test_per_step as tp

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            ds = tp.make_transient_dataset(tmp, seed)
            rc = run_cli(tp.analyze_mri.main, [str(ds), "-o", str(tmp / "res"), "--per-step", "--no-progress"],
                         prog="analyze_mri.py")
        if rc != 0:
            raise SystemExit(f"bench_test_tolerances.py: analyze_mri.py --per-step failed for seed {seed}")
        return tp.per_step_stats(tmp / "res")[1]


def _format_ratio(seed):
    """tests/pipelines/test_make_synthetic_mri.py::test_make_dataset_every_format_reads_back's
    median written signal / true peak, per format, render seed ``seed``."""
    import tempfile

    from tests.pipelines import test_make_synthetic_mri as tm

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ff = tm.write_field_file(tmp / "erf.nc")
        return {fmt: tm.format_signal_ratio(ff, tmp / fmt, fmt, seed)[3] for fmt in ("npz", "nifti", "dicom", "tiff")}


def _transient_render(seed):
    from tests.data_synthetic import test_transient_render as tt

    tf, _, _, ps = tt.transient_render(seed)
    return tt.transient_render_stats(tf, ps)


def _erf_fit(seed):
    from tests.granmri.test_profiles import noisy_erf_fit

    f = noisy_erf_fit(seed)
    return dict(c_pull=(f.center - 23.4) / f.center_err, w_pull=(f.width - 2.5) / f.width_err,
                c_err=f.center_err, rms=f.rms / 0.03)


def _seed_shapes(seed, n=20000):
    """The quantities of tests/data_synthetic/test_mri_seeds.py::test_seed_shape_distributions
    (rng seed ``seed`` in place of its 7), each as (value - expected) / the test's bar."""
    from scipy import stats

    from data_synthetic import mri

    s = mri.seed_shapes(n, np.random.default_rng(seed))
    amp = s.amplitude / 1000.0
    cz = np.abs(s.rotation[:, 2, 0])
    return dict(aspect=(s.aspect.mean() - 1.25) / (4 * (0.5 / np.sqrt(12)) / np.sqrt(n)),
                ks=stats.kstest((s.aspect - 1.0) / 0.5, "uniform").pvalue,
                diameter=(s.diameter.mean() - 0.75) / (4 * 0.06 / np.sqrt(n)),
                diameter_sd=(s.diameter.std() / 0.06 - 1) / (4 / np.sqrt(2 * n)),
                amp=(amp.mean() - 1.0) / (4 * 0.15 / np.sqrt(n)), amp_sd=amp.std() / 0.15 - 1,
                cz=(cz.mean() - 0.5) / (4 / np.sqrt(12 * n)))


def _rician(seed):
    from tests.data_synthetic.test_mri import rician_samples

    bg, hi = rician_samples(seed)
    return dict(bg_mean=bg.mean() / (3 * np.sqrt(np.pi / 2)) - 1, bg_sq=np.mean(bg.astype(float) ** 2) / 18 - 1,
                hi_mean=hi.mean() - (60 + 9 / 120), hi_sd=hi.std() / 3 - 1)


def _check_motion(seed):
    """check_motion on the tables of test_mri.py::test_check_motion_finds_the_direction (step
    2.5 mm) and test_mutants_mri.py::test_check_motion_across_tolerance_grows_with_the_step
    (6 mm with 0.45 mm across), rng seed ``seed``."""
    from granmri.mri import check_motion
    from tests.granmri.test_mutants_mri import _moving

    a = check_motion(_tm._tracer_table(np.random.default_rng(seed)), 2.5)
    b = check_motion(_moving(np.random.default_rng(seed), 6.0, 0.45, n=200), 6.0)
    return dict(disp=a.displacement_mm - 2.5, count=a.counts["+x"], right=float(a.direction == "+x"),
                disp6=b.displacement_mm - 6.0, right6=float(b.direction == "+x"))


def _texture(seed):
    from tests.data_synthetic.test_excavation_render import texture_boundary_errors

    return texture_boundary_errors(seed)


def _small_series(seed):
    from model import load_scene
    from tests.data_synthetic import test_mri as td

    scene = load_scene("open_y066")
    ser = td.render_small_series(td.open_erf_field(scene), scene, seed)
    slice_pull, scan_pull = td.tracer_count_pulls(ser, scene)
    resid = td.jitter_residuals(ser[1])
    n, sigma_rel, snr_rel = td.measured_noise_and_snr(ser)
    return dict(slice_pull=slice_pull, scan_pull=scan_pull, jit_mean=resid.mean() / (0.02 / np.sqrt(len(resid))),
                jit_sd=resid.std() / 0.02 - 1, n=n, sigma=sigma_rel, snr=snr_rel)


def _excavation(seed):
    import tempfile

    from tests.data_synthetic import test_excavation_render as te

    closed = te.render_closed(seed)
    found, rms, err = te.marker_errors(closed)
    with tempfile.TemporaryDirectory() as tmp:
        res, sc = te.analyze_closed(closed, Path(tmp))
    return dict(found=float(found), marker_rms=rms, corner=err, x0=abs(res.x0 - 30.0), marker_max=sc.marker_err_max_mm,
                D_rms=sc.D_rms_max, zone=sc.zone_err_max_mm)


def _excavation_more(seed):
    """tests/data_synthetic/test_excavation_render.py's other-colours, hidden-marker,
    EXIF-rotated and boundary-beyond-the-view checks, render seed ``seed``."""
    import tempfile

    from tests.data_synthetic import test_excavation_render as te

    c = te.render_closed(seed)
    out = dict(colours=te.other_colours_error(c))
    found, out["hidden"] = te.hidden_marker_shift(c)
    out["hidden_found"] = float(found == (0, 2, 3, 4, 5))
    with tempfile.TemporaryDirectory() as tmp:
        out.update(te.rotated_photo_errors(c, te.rotated_back(c[2][3], Path(tmp))))
    out.update({f"far_{k}": v for k, v in te.far_boundary_errors(seed)[2].items()})
    out["gap_sd"] = te.layer_gaps(seed)[1]
    with tempfile.TemporaryDirectory() as tmp:
        out["frames_marker_max"] = te.tagged_frames_marker_max(c, Path(tmp))[2]
    return out


def _lens(seed):
    """tests/data_synthetic/test_excavation_render.py::test_lens_distortion_rendered_and_undistorted's
    measurements, render seed ``seed``."""
    import tempfile

    from granmri.excavation import read_photo
    from tests.data_synthetic import test_excavation_render as te

    _, r = te.render_phone_set(seed)
    with tempfile.TemporaryDirectory() as tmp:
        d = te._write(Path(tmp), r.photos, r.layers, r.truth)
        return te.lens_errors(r, d, read_photo(d / "layer_01.jpg", sensor_frame=True))[2]


def _calib_pipeline(seed):
    """tests/pipelines/test_calibrate_camera.py's calibration into a rig and its
    uncalibrated-then-calibrated analysis, board and layer render seeds ``seed``."""
    import contextlib
    import io
    import tempfile

    from granmri.cli import run_cli
    from tests.pipelines import test_calibrate_camera as tc

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "boards").mkdir()
        tc.write_boards(tmp / "boards", seed)
        tc._rig(tmp / "rig0.json")
        with contextlib.redirect_stdout(io.StringIO()):
            rc = run_cli(tc.calibrate_camera.main, [str(tmp / "boards"), "--board", "chessboard:7x5:8", "--rig",
                                                    str(tmp / "rig0.json")])
        if rc != 0:
            raise SystemExit(f"bench_test_tolerances.py: calibrate_camera.py failed for seed {seed}")
        out = tc.calibrated_rig_errors(tmp / "rig0.json")[1]
        runs, _, _, e = tc.lens_warning_run(tmp / "boards", tmp, seed)
        if any(rc for rc, _ in runs):
            raise SystemExit(f"bench_test_tolerances.py: the lens-warning run failed for seed {seed}")
    return {**out, **e, "ratio": e["uncal"] / e["cal"]}


def _pipeline_excavation(seed):
    """tests/pipelines/test_analyze_excavation.py::test_analyze_pipeline's run with dataset seed ``seed``."""
    import contextlib
    import io
    import tempfile

    from granmri.cli import run_cli
    from tests.pipelines import test_analyze_excavation as tp

    with tempfile.TemporaryDirectory() as tmp:
        out, res = Path(tmp) / "closed", Path(tmp) / "res"
        tp.make_closed_dataset(out, seed)
        with contextlib.redirect_stdout(io.StringIO()):
            rc = run_cli(tp.analyze_excavation.main, [str(out / "photos"), str(out / "layers.csv"), "-o", str(res),
                                                      "--truth", str(out / "truth" / "field.nc"), "-q"])
        if rc != 0:
            raise SystemExit(f"bench_test_tolerances.py: analyze_excavation.py failed for seed {seed}")
        e = tp.excavation_pipeline_stats(out, res)
    return {k: v for k, v in e.items() if k not in ("field", "summary")}


def _calib_chess(seed):
    from tests.granmri.excavation import test_calibration as tc

    rb, items = tc.chess_photos(seed)
    return {**tc.chess_calibration_errors(rb, items)[1], "large": tc.large_chess_corner_error(rb, items)}


def _calib_charuco(seed):
    from tests.granmri.excavation.test_calibration import charuco_errors

    return charuco_errors(seed)[1]


def _closed_bottom(seed):
    from tests.model.montecarlo.test_ensemble import closed_bottom_and_top

    return closed_bottom_and_top(seed)


def _linking(seed):
    from tests.granmri.tracers import test_linking as tl

    e = tl.paper_density_links(tl._tracks_truth(seed))
    (e["gap_wrong"], e["gap_made"]), (e["still_wrong"], e["still_made"]) = tl.gap_and_still_links(seed, seed + 10)
    return e


def _transient(seed):
    z, st, truth = transient_decision(seed)
    return dict(end=st.end, p=st.p_value, end_err=st.end_err, support=st.end_support,
                change=float(np.max(np.abs(st.width_change - 1.0))), amp_w=st.amplitude_width,
                amp_c=st.amplitude_center, err_ratio=float(np.median(st.width_change_err) / truth))


def _snr10(seed):
    images = snr10_image_set(seed)
    out = {**snr10_stats(images), **snr10_shape_stats(images)}
    return {k: v for k, v in out.items() if np.ndim(v) == 0 and not hasattr(v, "columns")}


def _tolb_location(seed):
    """The kernel tests' accuracy checks of tests/granmri/tracers/test_location.py."""
    from tests.granmri.tracers import test_location as tl

    r, e = tl.profile_fit_error(seed)
    return dict(prof_r=r, prof_e=e, surface=tl.surface_fit_error(seed), background=tl.background_surface_rms(seed))


def _tolb_profile(seed):
    from tests.granmri.tracers.test_location import profile_errors

    g = profile_errors(seed, "gauss3")
    d = profile_errors(seed, "disc15")
    return dict(g_rms=g[2], g_R_minus_s=g[0] - g[1], d_R=d[0], d_s=d[1])


def _tolb_scan(seed):
    from tests.granmri.tracers.test_mutants_scan import mass_noise_ratio
    from tests.granmri.tracers.test_scan import height_kernel_rms

    return dict(kernel_rms=height_kernel_rms(seed), mass_noise=mass_noise_ratio(seed)[1])


def _tolb_mutants_location(seed):
    from tests.granmri.tracers import test_mutants_location as tm

    out = {f"grad_{k}": v for k, v in tm.gradient_surface_errors(seed).items()}
    out["centroid"] = tm.centroid_window_error(seed)
    img, truth = tm._lattice_image(seed, 2.2, 3.2)
    out.update({f"faint_{k}": v for k, v in tm.lattice_detections(img, truth).items()})
    out["faint_gain"] = out["faint_found"] / len(tm.locate(img, min_snr=4.5))
    out.update({f"rayleigh_{k}": v for k, v in
                tm.lattice_detections(*tm._lattice_image(seed, 2.4, 3.6, rician=True)).items()})
    out.update({f"wrong_{k}": v for k, v in tm.wrong_scale_detections(seed).items()})
    return out


def _tolb_strangers(seed):
    from tests.granmri.tracers import test_linking as tl

    e = tl.stranger_links(tl._tracks_truth(seed))
    e["strangers"] = e["from_left"] + e["to_entered"]
    return e


def _tolb_predict(seed):
    from tests.granmri.tracers.test_predict import predict_table_errors

    from tests.granmri.tracers.test_mutants_predict import smoothed_tables

    raw, sm = smoothed_tables(seed)
    return dict(err=predict_table_errors(seed)[2], smooth=float(np.abs(sm.dx - raw.dx).max()))


def _tolb_mesh(seed):
    from model import load_scene
    from model.montecarlo.mesh import build_mesh
    from tests.model.montecarlo.test_mesh import node_count_ratio, orientation_anisotropy

    dev, n = orientation_anisotropy(build_mesh(load_scene("closed_h10"), seed, scale=3.0))
    return dict(iso=dev, bonds=n, nodes=node_count_ratio(seed))


def _tolb_directions(seed):
    """check_motion on test_mutants_mri.py::test_check_motion_sees_every_direction's tables."""
    from granmri.mri import check_motion
    from tests.granmri.test_mutants_mri import _moving

    out = {}
    for name, (dx, dy) in (("-x", (-2.5, 0.0)), ("-y", (0.0, -2.5)), ("+y", (0.0, 2.5))):
        mc = check_motion(_moving(np.random.default_rng(seed), dx, dy), 2.5)
        out[f"{name}_disp"] = mc.displacement_mm - 2.5
        out[f"{name}_count"] = mc.counts[name]
        out[f"{name}_right"] = float(mc.direction == name)
    return out


def _tolb_localizer(seed):
    import tempfile

    from tests.granmri.test_mutants_mri import localizer_errors, write_localizer

    with tempfile.TemporaryDirectory() as tmp:
        e = localizer_errors(*write_localizer(Path(tmp), seed))
    e["frames"] = float(e["frames"] == (0, 1))
    return e


def _lead_localizer_bottom(seed):
    """tests/pipelines/test_analyze_mri.py::test_bottom_from_the_localizer's bottom, dataset
    seed ``seed``: its sd (mm) and (bottom - true) / sd."""
    import tempfile

    from tests.pipelines.test_analyze_mri import localizer_bottom

    with tempfile.TemporaryDirectory() as tmp:
        b, true, rc, _ = localizer_bottom(tmp, seed)
    if rc != 0:
        return dict(sd=math.nan, pull=math.nan, ok=0.0)
    return dict(sd=float(b["sd_mm"]), pull=float((b["bottom_mm"] - true) / b["sd_mm"]), ok=1.0)


def _tolb_series(seed):
    from tests.granmri.tracers.test_series import series_checks, small_series

    return series_checks(small_series(seed))


def _tolb_friction(seed):
    from tests.model.montecarlo.test_band import friction_run

    return dict(median_end=float(np.median(friction_run(1.0, seed).y_end)))


def _tolb_friction20(seed):
    from model.measure import centre_line
    from tests.model.montecarlo.test_band import friction_run

    res = friction_run(20.0, seed)
    yc = centre_line(res.field, along="y")
    z = res.field["z"].values
    return dict(end=float(np.min(res.y_end)), centre=float(np.min(yc[(z > 3) & (z < 30)])))


def _tolb_stand_in(seed):
    from tests.model.montecarlo.test_calibrate import mesh_scale_trials

    return mesh_scale_trials(seed, cal_seed=1000 + seed)


def _tolb_calibrate(seed):
    from tests.model.montecarlo.test_calibrate import material_row_errors, width_ratio

    out = dict(zip(("c_lo", "c_hi", "g_lo", "g_hi"), material_row_errors(seed)))
    out["ratio"] = width_ratio(seed)
    return out


def _zonefit_known(seed):
    """tests/granmri/test_profiles_tracers.py's known-erf fits: the pulls of draw ``seed`` (its
    three rows), its middle row's centre error, and the sd of the 30 centre / width pulls of
    draws seed*1000 .. + 29 (test_tracer_fit_errors_are_honest)."""
    from granmri.profiles import tracer_zone_table

    pts, like = known_points(seed)
    t = tracer_zone_table(pts, like)
    from tests.granmri.test_profiles_tracers import C0, W0

    pc, pw = tracer_fit_pulls(seed, draws=30)
    return dict(c_pull=float(np.max(np.abs((t["center"] - C0) / t["center_err"]))),
                w_pull=float(np.nanmax(np.abs((t["width"] - W0) / t["width_err"]))),
                c_err=float(t["center_err"].iloc[1]) if t["resolved"].iloc[1] else float("nan"),
                sd30=float(np.std(pc, ddof=1)), mean30=float(np.mean(pc)), wsd30=float(np.nanstd(pw, ddof=1)))


def _tolb_mislinks(seed):
    """test_mri.py::test_outliers_do_not_drag_a_cell's realistic part on render seed ``seed``."""
    from data_synthetic.mri import render_series
    from granmri.mri import analyze

    rendered = render_series(_tm.toy_field(), _tm.SCENE, seed=seed, n_scans=6, z_range=_tm.Z_RANGE, fov_x=25.0)
    rob, pln = _tm.mislink_fractions(analyze(rendered.series).tracks, np.random.default_rng(seed))
    return dict(robust=rob, gap=rob - pln)


def _tolb_recover(seed):
    from tests.model.montecarlo.test_calibrate import recovery_errors

    return recovery_errors(seed)


def _tolb_surrogate(seed):
    """tests/model/test_surrogate.py's coarse fit with truth seed 20 + ``seed`` (the test's 11
    and the 11-15 of its comment left out) and surrogate seed 100 + ``seed``."""
    from tests.model.test_surrogate import PAPER_RATIO, coarse_ratio_fit

    f = coarse_ratio_fit(20 + seed, 100 + seed)
    return dict(pull=(f.value - PAPER_RATIO) / f.error, rel=f.value / PAPER_RATIO - 1, err=f.error / PAPER_RATIO,
                bounded=float(f.bounded))


def _surr_jackknife(seed, splits=None):
    """tests/model/test_surrogate.py's band surrogates of known noise (40 fits, seed ``seed``)."""
    from model.surrogate import DEFAULT_SPLITS
    from tests.model.test_surrogate import jackknife_honesty

    return jackknife_honesty(seed, splits=DEFAULT_SPLITS if splits is None else splits)


def _tolb_compare(seed):
    from tests.granmri.test_compare import noise_rms_error

    return dict(rel=noise_rms_error(seed))


# helper tolD (2026-12-20): tests/model, tests/data_synthetic, tests/pipelines


def _told_empty(seed):
    """tests/data_synthetic/test_mri.py::test_empty_cell_renders_pure_noise, render seed ``seed``."""
    from model import load_scene
    from tests.data_synthetic import test_mri as td

    scene = load_scene("open_y066")
    n, rel, npx = td.empty_cell_sigma(td.open_erf_field(scene), scene, seed)
    return dict(tracers=n, rel=rel, pull=rel * 2 * np.sqrt(npx))


def _flat_field():
    from granmri.fields import make_field
    from model import load_scene

    scene = load_scene("open_y066")
    y, z = np.linspace(0, scene.width, 5), np.linspace(0, scene.height, 5)
    return make_field(y, z, np.zeros((5, 5)), source="test: no motion", scene=scene), scene


def _told_rician_bg(seed):
    """tests/data_synthetic/test_mri_seeds.py::test_rician_background_statistics, render seed ``seed``:
    each moment's relative error in units of its standard error RICIAN_SE / sqrt(n)."""
    from tests.data_synthetic import test_mri_seeds as ts

    n_tr, n, rel = ts.rician_background(*_flat_field(), seed)
    return {"tracers": n_tr, **{k: v * np.sqrt(n) / ts.RICIAN_SE[k] for k, v in rel.items()}}


def _told_series_truth(seed):
    """tests/data_synthetic/test_mri_seeds.py::test_series_truth_matches_its_images, render seed ``seed``."""
    from tests.data_synthetic import test_mri_seeds as ts

    inner, e = ts.series_truth_errors(*_flat_field(), seed)
    inplane = np.abs(np.concatenate([e["dy"], e["dx"]]))
    r = e["ratio"]
    return dict(n=len(inner), coil=float(inner.coil.max() - inner.coil.min()), px_max=inplane.max(),
                px_median=float(np.median(inplane)), z_max=float(np.abs(e["dz"]).max()), ratio_sd=r.std(),
                ratio_mean=r.mean(), coil_gain=float((r * inner.coil.to_numpy()).std() / r.std()))


_MESH4 = []


def _told_hashed_R(seed):
    """tests/model/montecarlo/test_band.py::test_hashed_R_is_uniform_and_reproducible with ensemble
    seed ``seed`` (realizations 17, 18) on its closed_h10 mesh (seed 3, scale 4)."""
    from tests.model.montecarlo.test_band import hashed_R_pulls

    if not _MESH4:
        from model import load_scene
        from model.montecarlo.mesh import build_mesh

        _MESH4.append(build_mesh(load_scene("closed_h10"), 3, scale=4.0))
    return hashed_R_pulls(_MESH4[0], seed)[1]


def _told_node_density(seed):
    """tests/model/montecarlo/test_mesh.py::test_node_density_follows_each_material, mesh seed ``seed``."""
    from model import load_scene
    from model.montecarlo.mesh import build_mesh
    from tests.model.montecarlo.test_mesh import node_density_pulls

    scene = load_scene("closed_h10")
    return node_density_pulls(scene, build_mesh(scene, seed, scale=3.0))


def _told_counts(seed):
    """tests/data_synthetic/test_mri.py's small series (render seed ``seed``): the spread of the
    signed per-slice count pulls within one render, and scan 0's pull (all its slices)."""
    from model import load_scene
    from tests.data_synthetic import test_mri as td

    scene = load_scene("open_y066")
    per_slice, per_scan = td.signed_count_pulls(td.render_small_series(td.open_erf_field(scene), scene, seed), scene)
    return dict(slice_sd=float(per_slice.std(ddof=1)), slice_mean=float(per_slice.mean()), scan0=float(per_scan[0]))


def _told_erf_v(seed):
    """tests/model/test_measure.py::test_erf_centres_give_the_same_angles, rng seed ``seed``."""
    from tests.model.test_measure import erf_incidence_pulls

    p = erf_incidence_pulls(seed)
    return dict(pull_l=p["pull"][0], pull_r=p["pull"][1], half_l=p["half_pull"][0], half_r=p["half_pull"][1],
                pull_max=max(map(abs, p["pull"])), ratio_max=max(p["err_ratio"]),
                between_max=max(map(abs, p["between"])), between_l=p["between"][0])


def _told_gappy(seed):
    """tests/model/test_fit.py::test_cells_without_data_do_not_lose_the_profiles, seed ``seed``."""
    from tests.model.test_fit import gappy_ratio

    kept, a = gappy_ratio(seed)
    return dict(kept=kept, pull=(a.value - RATIO) / a.error, rel=a.value / RATIO - 1)


def _told_fit_series(seed):
    """tests/pipelines/test_fit_series.py's series report with field seeds 10 ``seed`` + k and
    model seeds 10 ``seed`` + 5 + k."""
    import contextlib
    import io
    import tempfile

    from tests.pipelines import test_fit_series as tf

    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()), \
            contextlib.redirect_stderr(io.StringIO()):
        rc, out, _ = tf.series_report(Path(tmp), 10 * seed, 10 * seed + 5)
        if rc != 0:
            raise SystemExit(f"bench_test_tolerances.py: fit_series.py failed for seed {seed}")
        return tf.series_numbers(out)


def _told_centroids(seed):
    """tests/data_synthetic/test_mri_seeds.py::test_truth_is_the_seed_centroid, rng seed ``seed``."""
    from tests.data_synthetic.test_mri_seeds import seed_centroid_errors

    return seed_centroid_errors(seed)


def _told_make_mri(seed):
    """tests/pipelines/test_make_synthetic_mri.py::test_make_synthetic_mri_dataset's tracers per
    slice: make_dataset (the renderer make_synthetic.py --mri calls; npz, the format does not
    change the truth) of 2 scans, seed ``seed``."""
    import tempfile

    import pandas as pd

    from data_synthetic.mri import make_dataset
    from granmri.fields import load_field
    from model import load_scene
    from tests.pipelines import test_make_synthetic_mri as tm

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        make_dataset(load_field(tm.write_field_file(tmp / "erf.nc")), load_scene("open_y066"), tmp / "ds",
                     format="npz", seed=seed, n_scans=2)
        n, pull = tm.slice_count_pull(pd.read_csv(tmp / "ds" / "truth.csv"))
    return dict(slices=n, pull=pull)
def _tolc_noise(seed):
    """tests/granmri/tracers/test_location.py::test_expected_noise_detections_match_noise_images's
    counts on 30 noise images (rng seed ``seed``): per bar, |n - e| / the test's bar
    (4 sqrt(e) + 0.2 e), the Poisson pull (n - e) / sqrt(e) and n / e."""
    from tests.granmri.tracers.test_location import noise_detection_counts

    out = {}
    for u, (n, e) in noise_detection_counts(seed).items():
        out[f"{u:.1f}_bar"] = abs(n - e) / (4 * math.sqrt(e) + 0.2 * e)
        out[f"{u:.1f}_pull"] = (n - e) / math.sqrt(e)
        out[f"{u:.1f}_ratio"] = n / e
    return out


def _tolc_blank(seed):
    """test_location.py::test_locate_blank_and_saturated_slices's noise slice (seed ``seed``),
    and the detections on ten more slices (seeds 100 + 10 seed + k) for the rate."""
    from tests.granmri.tracers.test_location import blank_false_maxima

    return dict(n=blank_false_maxima(seed), n10=sum(blank_false_maxima(100 + 10 * seed + k) for k in range(10)))


def _locdet_few_spots(seed):
    """test_location.py::test_a_slice_with_a_few_spots_keeps_them's slices (seed 1000 + ``seed``):
    2 seeds at SNR 4 and 3 at SNR 5, the spots found and the other detections."""
    from tests.granmri.tracers.test_location import few_spot_slice

    f2, x2 = few_spot_slice(1000 + seed, 2, 4.0)
    f3, x3 = few_spot_slice(1000 + seed, 3, 5.0)
    return dict(found2=f2, extra2=x2, found3=f3, extra3=x3)


def _locdet_rayleigh(seed):
    """test_location.py::test_expected_noise_detections_on_a_rayleigh_floor's counts (seed
    ``seed``): n / e of the Rayleigh model and n / e of the Gaussian model."""
    from tests.granmri.tracers.test_location import rayleigh_noise_counts

    n, e, eg = rayleigh_noise_counts(seed)
    return dict(ratio=n / e, ratio_gauss=n / eg)


def _tolc_falling(seed):
    """tests/granmri/test_mutants_profiles.py::test_falling_profile_with_fixed_levels's fit
    (noise seed ``seed``): centre and width pulls (value - truth) / the fit's error."""
    from tests.granmri.test_mutants_profiles import FALLING_CENTRE, FALLING_WIDTH, falling_profile_fit

    f = falling_profile_fit(seed)
    return dict(c_pull=(f.center - FALLING_CENTRE) / f.center_err, w_pull=(f.width - FALLING_WIDTH) / f.width_err,
                c_err=f.center_err, ok=float(f.ok and f.low == 1.0 and f.high == 0.0))


def _tolc_bottom(seed):
    from tests.granmri.tracers.test_scan import bottom_checks

    return bottom_checks(seed)


def _tolc_end_slabs(seed):
    from tests.granmri.tracers.test_mutants_scan import end_slab_errors

    return end_slab_errors(seed)


def _tolc_cap(seed):
    from tests.granmri.tracers.test_mutants_location import cap_lattice_detections

    return cap_lattice_detections(seed)


MEASUREMENTS = {
    "oblique": lambda s: {"rms": oblique_boundary_rms(s)},
    "x0_shear": x0_shear_errors,
    "smeared": smeared_boundary_bias,
    "calib_chess": _calib_chess,
    "calib_charuco": _calib_charuco,
    "heights": lambda s: (lambda f, r, w: dict(found=f, rms=r, wrong=w, gap=w - r))(
        *thick_slice_height_errors(s, paired=True)),
    "heights08": scan_height_errors,
    "aniso_cols": lambda s: anisotropic_errors(s, "cols"),
    "aniso_rows": lambda s: anisotropic_errors(s, "rows"),
    "ring": lambda s: dict(zip(("gauss", "ring", "ratio"), ring_polish_gain(s))),
    "mri": mri_accuracy,
    "real12": lambda s: dict(zip(("found", "rms", "bias"), realistic_height_errors(s, 1.2))),
    "real06": lambda s: dict(zip(("found", "rms", "bias"), realistic_height_errors(s, 0.6))),
    "undersampled": undersampled_errors,
    "faint": faint_fraction_errors,
    "faint_refit": lambda s: {"rms_ratio": faint_refit_errors(s)["rms_ratio"]},
    # tracer location (tests/granmri/tracers/test_location.py)
    **{f"fam_{f}": (lambda s, f=f: _family(s, f)) for f in FAMILIES},
    **{f"snr3_{f}": (lambda s, f=f: _snr3(s, f)) for f in SNR3_BARS},
    "snr10": lambda s: _snr10(s),
    "trackpy_style": lambda s: {f"{k[0]}_{k[1]}_{q}": v[i] for k, v in artificial_style_errors(s).items()
                                for i, q in enumerate(("rms", "found", "false"))},
    "sem": lambda s: {"ratio": sem_ratio(s)[0]},
    "sem_step": lambda s: (lambda ps, p1: {"rms": float(np.sqrt(np.mean(ps ** 2))), "median": float(np.median(np.abs(ps))),
                                           "rms1": float(np.sqrt(np.mean(p1 ** 2)))})(*step_pulls(s)),
    "mri_suite": _mri_suite,
    "pipeline_mri": _pipeline_mri,
    "pipeline_mri_gaps": _pipeline_mri_gaps,
    "per_step": _per_step,
    "format_ratio": _format_ratio,
    "transient_render": _transient_render,
    "linking": _linking,
    "erf_fit": _erf_fit,
    "seed_shapes": _seed_shapes,
    "rician": _rician,
    "check_motion": _check_motion,
    "small_series": _small_series,
    "excavation": _excavation,
    "excavation_more": _excavation_more,
    "lens": _lens,
    "calib_pipeline": _calib_pipeline,
    "pipeline_excavation": _pipeline_excavation,
    "texture": lambda s: dict(zip(("mean", "sd"), _texture(s))),
    "mc_bottom": lambda s: dict(zip(("bottom", "top"), _closed_bottom(s))),
    # the stationarity test (tests/granmri/test_transient.py)
    "transient": _transient,
    "false_alarms": lambda s: {"n": sum(e > 0 for e in false_alarm_ends(s))},
    # the fits on synthetic fields (tests/model/test_fit.py)
    "fit_straight": _fit_straight,
    "fit_band": _fit_band,
    "fit_split": _fit_split,
    "fit_open": _fit_open,
    # Monte Carlo physics at CI scale (tests/model/montecarlo/test_ensemble_physics.py)
    "mc_closed": closed_series,
    "mc_incidence": lambda s: {"rel": incidence_excess(s)[0]},
    "mc_exit": open_exit,
    "mc_branches": open_branches,
    "mc_split": split_glass,
    "mc_snell": lambda s: {"mean": float(np.mean(snell_ratios(s)))},
    "mc_dsem": d_sem_honesty,
    # helper tolB (2026-12-20): kernel-test accuracy checks, fitted profiles, scan noise, compare
    "kernels_location": _tolb_location,
    "profile": _tolb_profile,
    "scan_kernels": _tolb_scan,
    "compare_noise": _tolb_compare,
    "mutants_location": _tolb_mutants_location,
    "linking_strangers": _tolb_strangers,
    "predict": _tolb_predict,
    "mesh": _tolb_mesh,
    "check_motion_dirs": _tolb_directions,
    "localizer": _tolb_localizer,
    "tracer_series": _tolb_series,
    "friction1": _tolb_friction,
    "friction20": _tolb_friction20,
    "stand_in_calibration": _tolb_stand_in,
    "calibrate_rows": _tolb_calibrate,
    "mri_mislinks": _tolb_mislinks,
    "recover_ad": _tolb_recover,
    "surrogate_coarse": _tolb_surrogate,
    "localizer_bottom": _lead_localizer_bottom,
    # helper tolD (2026-12-20)
    "told_empty": _told_empty,
    "told_rician_bg": _told_rician_bg,
    "told_series_truth": _told_series_truth,
    "told_hashed_R": _told_hashed_R,
    "told_node_density": _told_node_density,
    "told_counts": _told_counts,
    "told_erf_v": _told_erf_v,
    "told_gappy": _told_gappy,
    "told_fit_series": _told_fit_series,
    "told_make_mri": _told_make_mri,
    "told_centroids": _told_centroids,
    # helper tolC (2026-12-20): the analytic and comment-only bars of tests/granmri
    "tolc_noise_detections": _tolc_noise,
    "tolc_blank": _tolc_blank,
    # helper locdet (2026-12-20): blank slices, a few spots, the Rayleigh floor's noise model
    "locdet_few_spots": _locdet_few_spots,
    "locdet_rayleigh": _locdet_rayleigh,
    "tolc_falling": _tolc_falling,
    "tolc_bottom": _tolc_bottom,
    "tolc_end_slabs": _tolc_end_slabs,
    "tolc_cap": _tolc_cap,
    "surrogate_jackknife": _surr_jackknife,
    "surrogate_jackknife4": lambda s: _surr_jackknife(s, splits=4),
    # helper zonefit (2026-12-20): the zone centre fitted to the tracers (tests/granmri/test_profiles_tracers.py)
    "zonefit_known": _zonefit_known,
    "zonefit_step": lambda s: step_comparison(s)[0],
}


@dataclass(frozen=True)
class Row:
    """One tolerance: the measurement and key it reads, the test's bar and its sense
    (``upper``: value < bar; ``lower``: value > bar; ``abs``: |value - expected| < bar;
    ``range``: bar < value < hi).  ``physical`` names a bound the physics sets (the claim
    the test checks, e.g. "more than half escape"), which a bar may take instead of the
    4-sigma bound."""

    name: str
    measurement: str
    key: str
    bar: float
    kind: str
    test: str
    expected: float = 0.0
    hi: float = math.nan
    physical: str = ""


def _none_of(n, what, fail_at):
    """The physical bound of a count that was 0 on every seed (sd 0, the 4-sigma bound
    degenerate): none of 10 x ``n`` ``what`` over seeds 0..9 puts the rate below 3 / (10 n)
    at 95 % (the rule of three); at that rate a test's ``fail_at`` of ``n`` (the first
    count its bar fails) have the Poisson probability p (tolC)."""
    lam = 0.3  # n x 3 / (10 n)
    p = 1.0 - sum(math.exp(-lam) * lam ** k / math.factorial(k) for k in range(fail_at))
    return (f"binomial: 0 {what} in 10 x {n} over seeds 0..9, a rate below {3 / (10 * n):.2g} (95 %); "
            f"{fail_at} of {n} (the bar fails) then have p {p:.1g}")


_MRI = "tests/granmri/test_mri_accuracy.py::"
_CAL = "tests/granmri/excavation/test_calibration.py::"
_H08 = "tests/granmri/tracers/test_scan.py::test_locate_scan_heights_within_quarter_spacing"
ROWS = [
    Row("excavation oblique boundary RMS (mm)", "oblique", "rms", 0.396, "upper",
        "tests/granmri/excavation/test_profiles.py::test_oblique_boundary_read_at_the_counting_noise_floor"),
    Row("x0 from noisy boundaries (500 + 500 at 0.2 mm, 300 between): error (mm)", "x0_shear", "x0", 0.039, "abs",
        "tests/granmri/excavation/test_profiles.py::test_x0_and_shear_estimates"),
    Row("shear from noisy boundaries (500 + 500 at 0.2 mm, 300 between): error (mm)", "x0_shear", "shear", 0.053,
        "abs", "tests/granmri/excavation/test_profiles.py::test_x0_and_shear_estimates"),
    Row("smeared grain boundary (0.4 mm grains, 0.6 grain smear): |mean x_b - truth| / its standard error", "smeared",
        "pull", 4.0, "abs", "tests/granmri/excavation/test_profiles.py::test_layer_profile_unbiased_for_a_randomly_smeared_boundary",
        physical="no bias: 4 of its own standard errors"),
    Row("smeared grain boundary: standard error of the mean x_b (mm), for reference", "smeared", "err", math.nan,
        "info", "-"),
    Row("chessboard calibration (10 photos, 800 x 600): reprojection RMS (px)", "calib_chess", "rms", 0.058, "upper",
        _CAL + "test_calibration_recovers_the_lens_and_matches_opencv"),
    Row("chessboard calibration: largest |fitted - true| / std of the camera and lens", "calib_chess", "pull", 5.0,
        "upper", _CAL + "test_calibration_recovers_the_lens_and_matches_opencv",
        physical="5 of OpenCV's own standard deviations (the corner noise is not white)"),
    Row("chessboard calibration: OpenCV textbook recipe's RMS (px)", "calib_chess", "cv_rms", 0.053, "upper",
        _CAL + "test_calibration_recovers_the_lens_and_matches_opencv"),
    Row("chessboard calibration: camera against OpenCV's, / max(std cx, std fx)", "calib_chess", "cv_camera", 1.55,
        "upper", _CAL + "test_calibration_recovers_the_lens_and_matches_opencv"),
    Row("chessboard calibration: k1, k2 against OpenCV's, / std k2", "calib_chess", "cv_k", 1.93, "upper",
        _CAL + "test_calibration_recovers_the_lens_and_matches_opencv"),
    Row("chessboard photo upsampled 3x (2400 px, searched at 1000): largest corner error (px)", "calib_chess",
        "large", 0.63, "upper", _CAL + "test_find_board_on_a_large_photo_refines_at_full_resolution"),
    Row("ChArUco calibration (6 photos): reprojection RMS (px)", "calib_charuco", "rms", 0.118, "upper",
        _CAL + "test_charuco_and_refusals"),
    Row("ChArUco calibration: |k1 - true| / std k1", "calib_charuco", "k1_pull", 5.0, "upper",
        _CAL + "test_charuco_and_refusals", physical="5 of OpenCV's own standard deviations"),
    Row("ChArUco calibration: |fx - true| / std fx", "calib_charuco", "fx_pull", 5.0, "upper",
        _CAL + "test_charuco_and_refusals", physical="5 of OpenCV's own standard deviations"),
    Row("ChArUco photo at its own size: corner RMS (px)", "calib_charuco", "e1", 0.18, "upper",
        _CAL + "test_charuco_and_refusals"),
    Row("ChArUco photo upsampled 3x: corners found", "calib_charuco", "n3", 16, "lower",
        _CAL + "test_charuco_and_refusals"),
    Row("ChArUco photo upsampled 3x: corner RMS (px of the large photo)", "calib_charuco", "e3", 0.247, "upper",
        _CAL + "test_charuco_and_refusals"),
    Row("ChArUco photo upsampled 3x: corner RMS - 3 x the RMS at its own size (px)", "calib_charuco", "e3_excess",
        0.338, "upper", _CAL + "test_charuco_and_refusals"),
    Row("tracer heights, thickness 1.2 mm, spacing 0.8 mm: RMS (mm)", "heights", "rms", 0.153, "upper",
        "tests/granmri/tracers/test_scan.py::test_heights_use_the_slice_thickness_not_the_spacing"),
    Row("tracer heights, thickness 1.2 mm, spacing 0.8 mm: found fraction", "heights", "found", 0.905, "lower",
        "tests/granmri/tracers/test_scan.py::test_heights_use_the_slice_thickness_not_the_spacing"),
    Row("tracer heights, thickness 1.2 mm, spacing 0.8 mm: RMS located as 0.8 mm slices - RMS (mm)", "heights",
        "gap", 0.0, "lower", "tests/granmri/tracers/test_scan.py::test_heights_use_the_slice_thickness_not_the_spacing",
        physical="the true thickness fits better; exactly 0 if the fit takes the spacing for it"),
    Row("tracer heights, thickness 1.2 mm, spacing 0.8 mm: RMS located as 0.8 mm slices (mm), for reference",
        "heights", "wrong", math.nan, "info", "-"),
    Row("tracer heights, thickness = spacing 0.8 mm: found fraction", "heights08", "found", 0.895, "lower", _H08),
    Row("tracer heights, thickness = spacing 0.8 mm: RMS (mm)", "heights08", "rms", 0.135, "upper", _H08),
    Row("tracer heights, thickness = spacing 0.8 mm: within a quarter spacing", "heights08", "quarter", 0.85,
        "lower", _H08),
    Row("tracer heights, thickness = spacing 0.8 mm: bias (mm)", "heights08", "bias", 0.0209, "abs", _H08),
    Row("tracer heights, thickness = spacing 0.8 mm: median in-plane error (px)", "heights08", "xy_median_px", 0.085,
        "upper", _H08),
    Row("tracer heights, thickness = spacing 0.8 mm: plain centroid RMS (mm), for reference", "heights08",
        "centroid_rms", math.nan, "info", "-"),
    Row("non-square pixels, x along columns: x RMS (mm)", "aniso_cols", "x_rms", 0.0155, "upper",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[cols]"),
    Row("non-square pixels, x along columns: y RMS (mm)", "aniso_cols", "y_rms", 0.0145, "upper",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[cols]"),
    Row("non-square pixels, x along columns: x slope", "aniso_cols", "x_slope", 3.2e-3, "abs",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[cols]", 1.0),
    Row("non-square pixels, x along columns: y slope", "aniso_cols", "y_slope", 3.2e-3, "abs",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[cols]", 1.0),
    Row("non-square pixels, x along rows: x RMS (mm)", "aniso_rows", "x_rms", 0.0155, "upper",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[rows]"),
    Row("non-square pixels, x along rows: y RMS (mm)", "aniso_rows", "y_rms", 0.0145, "upper",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[rows]"),
    Row("non-square pixels, x along rows: x slope", "aniso_rows", "x_slope", 3.2e-3, "abs",
        "tests/granmri/tracers/test_anisotropic.py::test_locate_series_non_square_pixels_x_and_y_in_mm[rows]", 1.0),
    Row("ring polish gain (ring RMS / Gaussian RMS)", "ring", "ratio", 0.967, "upper",
        "tests/granmri/tracers/test_location.py::test_ring_polish_gains_what_it_claims"),
    Row("ring polish: ring RMS (px)", "ring", "ring", 0.095, "upper",
        "tests/granmri/tracers/test_location.py::test_ring_polish_gains_what_it_claims"),
    Row("Gaussian centroid alone: RMS (px), for reference", "ring", "gauss", math.nan, "info", "-"),
    Row("MRI moving plateau", "mri", "moving", 0.0024, "abs", _MRI + "test_plateaus_at_zero_and_one", 1.0),
    Row("MRI fixed plateau", "mri", "fixed", 0.001, "abs", _MRI + "test_plateaus_at_zero_and_one", 0.0),
    Row("MRI zone width (median over heights), error (mm)", "mri", "width_median", 0.084, "abs",
        _MRI + "test_zone_centres_and_widths", math.sqrt(WIDTH ** 2 + 1 / 6) - WIDTH),
    Row("MRI zone centre (median over heights), |error| (mm)", "mri", "center_median", 0.094, "upper",
        _MRI + "test_zone_centres_and_widths"),
    Row("MRI zone centre (largest over heights), |error| (mm), not tested", "mri", "center_max", math.nan, "info", "-"),
    Row("MRI zone width (largest over heights), |error| (mm), not tested", "mri", "width_max", math.nan, "info", "-"),
    Row("MRI field RMS of D", "mri", "rms", 0.0142, "upper", "tests/granmri/test_mri.py::test_field_matches_truth"),
    Row("MRI zone centre (median over heights), |error| (mm), test_mri", "mri", "center_median", 0.094, "upper",
        "tests/granmri/test_mri.py::test_field_matches_truth"),
]
_LOC = "tests/granmri/tracers/test_location.py::"
for _f in FAMILIES:
    _t = f"{_LOC}test_locate_measures_every_spot_family_without_bias[{_f}]"
    ROWS += [
        Row(f"spot family {_f} at SNR 10: radial RMS (px)", f"fam_{_f}", "rms", RMS_BAR[_f], "upper", _t),
        Row(f"spot family {_f} at SNR 10: found fraction", f"fam_{_f}", "found", 0.99, "lower", _t,
            physical=_none_of(200, "misses", 3)),
        Row(f"spot family {_f} at SNR 10: false detections (of 200)", f"fam_{_f}", "false", 2.5, "upper", _t,
            physical="at most 1 % false spots (2 of 200); " + _none_of(200, "false spots", 3)),
        Row(f"spot family {_f} at SNR 10: largest |mean error| / standard error", f"fam_{_f}", "pull", 4.0, "upper",
            _t, physical="no bias: 4 standard errors of each image's own mean"),
    ]
_T = {k: f"{_LOC}test_locate_{k}" for k in ("snr10_rms_error_below_0p1_px", "no_subpixel_bias",
                                                 "pixel_size_and_columns", "binarized_blob_centroids",
                                                 "clipped_tracer_peaks")}
ROWS += [
    Row("SNR-10 images (4 x 200 paper seeds): radial RMS (px)", "snr10", "rms", 0.093, "upper",
        _T["snr10_rms_error_below_0p1_px"]),
    Row("SNR-10 images: found fraction", "snr10", "found", 0.996, "lower", _T["snr10_rms_error_below_0p1_px"],
        physical=_none_of(800, "misses", 4)),
    Row("SNR-10 images: detections / seeds", "snr10", "detections", 1.005, "upper",
        _T["snr10_rms_error_below_0p1_px"], physical="no false detection (1 % slack)"),
    Row("SNR-10 images: chi-square p of the fractional positions", "snr10", "p_frac", 0.01, "lower",
        _T["no_subpixel_bias"], physical="a uniformity test at the 1 % level"),
    Row("SNR-10 images: mean x error, true fraction 0.1-0.4 (px)", "snr10", "lo", 0.017, "abs",
        _T["no_subpixel_bias"]),
    Row("SNR-10 images: mean x error, true fraction 0.6-0.9 (px)", "snr10", "hi", 0.0146, "abs",
        _T["no_subpixel_bias"]),
    Row("SNR-10 images: median mass / (pi R^2)", "snr10", "mass", 0.7, "range", _T["pixel_size_and_columns"],
        hi=1.15, physical="the disc's area minus what the PSF spills"),
    Row("SNR-10 images: median size / R", "snr10", "size", 0.35, "range", _T["pixel_size_and_columns"], hi=0.75,
        physical="a disc's radius of gyration per axis R / 2"),
    Row("SNR-10 images: binarized clean image, found fraction", "snr10", "bin_found", 0.99, "lower",
        _T["binarized_blob_centroids"], physical=_none_of(200, "blobs missed", 3)),
    Row("SNR-10 images: binarized clean image, radial RMS (px)", "snr10", "bin_rms", 0.127, "upper",
        _T["binarized_blob_centroids"]),
    Row("SNR-10 images: clipped at 0.6, found fraction", "snr10", "clip_found", 0.989, "lower",
        _T["clipped_tracer_peaks"], physical="binomial: at most 2 misses of 200 (0.13 per 800 over seeds "
        "0..29; P(>= 3) = 4e-4)"),
    Row("SNR-10 images: clipped at 0.6, radial RMS (px)", "snr10", "clip_rms", 0.122, "upper",
        _T["clipped_tracer_peaks"]),
]
for _f, (_bf, _bx) in SNR3_BARS.items():
    _t = f"{_LOC}test_locate_detects_faint_small_spots[{_f}]"
    ROWS += [Row(f"spot family {_f} at SNR 3 (3 images): found fraction", f"snr3_{_f}", "found", _bf, "lower", _t),
             Row(f"spot family {_f} at SNR 3 (3 images): false share", f"snr3_{_f}", "false", _bx, "upper", _t)]
for _n, _b in ((400, 0.038), (1200, 0.116), (2400, 0.264)):
    _t = f"{_LOC}test_locate_on_trackpy_artificial_style_spots"
    for _d in (None, 7):
        ROWS += [Row(f"trackpy-style spots, noise {_n}, diameter {_d}: radial RMS (px)", "trackpy_style",
                     f"{_n}_{_d}_rms", _b, "upper", _t),
                 Row(f"trackpy-style spots, noise {_n}, diameter {_d}: found fraction", "trackpy_style",
                     f"{_n}_{_d}_found", 0.99, "lower", _t, physical=_none_of(120, "misses", 2)),
                 Row(f"trackpy-style spots, noise {_n}, diameter {_d}: false detections (of 120)", "trackpy_style",
                     f"{_n}_{_d}_false", 1.5, "upper", _t,
                     physical="at most 1 false spot; " + _none_of(120, "false spots", 2))]
ROWS.append(Row("D_sem of correlated links (800 cells x 6 tracers x 12 links): var(D) / mean(D_sem^2)", "sem",
                 "ratio", 4 * math.sqrt(2 / 799 + 2 / (5 * 800)), "abs",
                 "tests/granmri/test_mri_sem.py::test_sem_matches_the_spread_of_correlated_cells", 1.0,
                 physical="4 sigma of the chi-square spread of the variances"))
_SP = "tests/granmri/test_mri_sem.py::test_sem_honest_in_steep_cells_of_few_tracers"
ROWS += [Row("D_sem in steep cells of few tracers (erf step 0.35 mm, ~4 tracers per 1 x 0.8 mm cell): pull RMS",
             "sem_step", "rms", 2.5, "upper", _SP),
         Row("D_sem in steep cells of few tracers: median |pull|", "sem_step", "median", 0.45, "range", _SP, hi=0.90),
         Row("D_sem in steep cells of few tracers: pull RMS of the cells of one tracer", "sem_step", "rms1", 0.57,
             "range", _SP, hi=1.20)]
_M = "tests/granmri/test_mri.py::"
_MS = "MRI series (test_mri.py): "
ROWS += [
    Row(_MS + "plateau pull, median |D - truth| / D_sem", "mri_suite", "field_pull_median", 0.75, "upper",
        _M + "test_field_matches_truth"),
    Row(_MS + "plateau pull, median |D - truth| / D_sem: not inflated", "mri_suite", "field_pull_median", 0.35,
        "lower", _M + "test_field_matches_truth"),
    Row(_MS + "share of cells with D", "mri_suite", "field_n_frac", 0.794, "lower", _M + "test_field_matches_truth"),
    Row(_MS + "links with both ends known", "mri_suite", "links_known", 0.865, "lower",
        _M + "test_links_mostly_right"),
    Row(_MS + "links joining two different seeds", "mri_suite", "links_wrong", 0.01, "upper",
        _M + "test_links_mostly_right", physical="the 1 % of issue 12"),
    Row(_MS + "links from a seed that left / to one that entered", "mri_suite", "links_strangers", 0.5, "upper",
        _M + "test_links_mostly_right", physical="none"),
    Row(_MS + "seeds entering after the first scan", "mri_suite", "links_entering", 50, "lower",
        _M + "test_links_mostly_right", physical="some seeds enter (the check is not empty)"),
    Row(_MS + "a scan missing: field RMS", "mri_suite", "missing_rms", 0.0153, "upper",
        _M + "test_missing_scan_and_single_scan"),
    Row(_MS + "walls from the tracers: |cell width - 40 mm|", "mri_suite", "walls_width", 0.515, "upper",
        _M + "test_walls_estimated_from_tracers"),
    Row(_MS + "walls from the tracers: largest wall miss (px)", "mri_suite", "walls_walls", 2.0, "upper",
        _M + "test_walls_estimated_from_tracers"),
    Row(_MS + "walls from the tracers: field RMS", "mri_suite", "walls_rms", 0.030, "upper",
        _M + "test_walls_estimated_from_tracers"),
    Row(_MS + "blank and saturated slices: field RMS of the good slices", "mri_suite", "blank_rms", 0.0106, "upper",
        _M + "test_blank_and_saturated_slices"),
    Row(_MS + "blank and saturated slices: cells", "mri_suite", "blank_n", 106, "lower",
        _M + "test_blank_and_saturated_slices"),
    Row(_MS + "binarized at 0.3 (render seed + 1): field RMS", "mri_suite", "bin_rms", 0.0232, "upper",
        _M + "test_binarized_series"),
    Row(_MS + "no motion (render seed + 2): largest |D|", "mri_suite", "still_max_abs", 0.0276, "upper",
        _M + "test_no_moving_tracers"),
    Row(_MS + "no motion: share of cells with D", "mri_suite", "still_finite", 0.846, "lower",
        _M + "test_no_moving_tracers"),
    Row(_MS + "no motion: links / (2 x tracers per scan)", "mri_suite", "still_links", 0.971, "lower",
        _M + "test_no_moving_tracers"),
    Row(_MS + "shear along rows (render seed + 3): field RMS", "mri_suite", "rows_rms", 0.0234, "upper",
        _M + "test_shear_along_image_rows"),
]
_LK = "tests/granmri/tracers/test_linking.py::"
ROWS += [
    Row("linking at paper density (6 frames, 2.5 mm steps): wrong / made links", "linking", "wrong", 0.01, "upper",
        _LK + "test_link_paper_density_16px_steps", physical="the 1 % of issue 12"),
    Row("linking at paper density: made / possible links", "linking", "made", 0.9994, "lower",
        _LK + "test_link_paper_density_16px_steps", physical=_none_of(5750, "links missed", 4)),
    Row("linking at paper density: prediction, largest |dx| fixed side (mm)", "linking", "dx_fixed", 0.0399, "upper",
        _LK + "test_link_paper_density_16px_steps"),
    Row("linking at paper density: prediction, largest |dx - 2.5| moving side (mm)", "linking", "dx_moving", 0.0526,
        "upper", _LK + "test_link_paper_density_16px_steps"),
    Row("linking at paper density: plain nearest neighbour, wrong share", "linking", "nn_wrong", 0.05, "lower",
        _LK + "test_link_paper_density_16px_steps", physical="nearest neighbour fails (why we predict)"),
    Row("linking, a scan missing: wrong / made links", "linking", "gap_wrong", 0.01, "upper",
        _LK + "test_link_missing_scan_and_no_moving_tracers", physical="the 1 % of issue 12"),
    Row("linking, a scan missing: made / possible links", "linking", "gap_made", 0.9995, "lower",
        _LK + "test_link_missing_scan_and_no_moving_tracers"),
    Row("linking, no motion (seed + 10): wrong / made links", "linking", "still_wrong", 0.01, "upper",
        _LK + "test_link_missing_scan_and_no_moving_tracers", physical="the 1 % of issue 12"),
    Row("linking, no motion: made / possible links", "linking", "still_made", 0.999, "lower",
        _LK + "test_link_missing_scan_and_no_moving_tracers", physical=_none_of(3590, "links missed", 4)),
]
_SM = "tests/data_synthetic/test_mri.py::"
ROWS += [Row("small series (4 scans, 6 slices): largest |n - expected| / sqrt(expected) per slice", "small_series",
             "slice_pull", 2.93, "upper", _SM + "test_tracer_count_per_slice_matches_density"),
         Row("small series: largest |n - expected| / sqrt(expected) per scan", "small_series", "scan_pull", 3.0,
             "upper", _SM + "test_tracer_count_per_slice_matches_density", physical="3 Poisson sigma of 4 scans"),
         Row("small series: jitter mean / its standard error", "small_series", "jit_mean", 4.0, "abs",
             _SM + "test_truth_displacement_is_field_times_step", physical="4 standard errors"),
         Row("small series: jitter sd / 0.02 mm - 1", "small_series", "jit_sd", 0.1, "abs",
             _SM + "test_truth_displacement_is_field_times_step"),
         Row("small series: measured / requested noise sigma - 1", "small_series", "sigma", 0.00359, "abs",
             _SM + "test_measured_snr_matches_request"),
         Row("small series: measured / requested SNR - 1", "small_series", "snr", 0.0091, "abs",
             _SM + "test_measured_snr_matches_request")]
_EX = "tests/data_synthetic/test_excavation_render.py::"
ROWS += [Row("excavation photos (4 layers, 900 x 600): largest marker RMS (mm)", "excavation", "marker_rms", 0.0606,
             "upper", _EX + "test_markers_and_rectification_accuracy"),
         Row("excavation photos: largest corner error through the rim homography (mm)", "excavation", "corner", 0.0358,
             "upper", _EX + "test_markers_and_rectification_accuracy"),
         Row("excavation photos, analysed: |x0 - 30 mm|", "excavation", "x0", 0.16, "upper",
             _EX + "test_end_to_end_small_photos"),
         Row("excavation photos, analysed: largest marker error (mm)", "excavation", "marker_max", 0.0358, "upper",
             _EX + "test_end_to_end_small_photos"),
         Row("excavation photos, analysed: largest D RMS of a layer", "excavation", "D_rms", 0.0178, "upper",
             _EX + "test_end_to_end_small_photos"),
         Row("excavation photos, analysed: largest zone-centre error (mm)", "excavation", "zone", 0.2, "upper",
             _EX + "test_end_to_end_small_photos")]
_PE = "tests/pipelines/test_analyze_excavation.py::test_analyze_pipeline"
ROWS += [Row("analyze_excavation pipeline (20 layers, 720 x 480): field RMS of D", "pipeline_excavation", "rms", 0.0116,
             "upper", _PE),
         Row("analyze_excavation pipeline: cells compared", "pipeline_excavation", "n", 4660, "lower", _PE),
         Row("analyze_excavation pipeline: |x0 - 30 mm|", "pipeline_excavation", "x0", 0.0929, "upper", _PE),
         Row("analyze_excavation pipeline: largest marker RMS (mm)", "pipeline_excavation", "marker_rms", 0.0897,
             "upper", _PE),
         Row("analyze_excavation pipeline: largest marker error (mm)", "pipeline_excavation", "marker_max", 0.19,
             "upper", _PE),
         Row("analyze_excavation pipeline: layers with two zones", "pipeline_excavation", "two", 0.5, "lower", _PE,
             physical="some layer lies below the apex"),
         Row("analyze_excavation pipeline: largest |mean of the two centres - W/2| (mm)", "pipeline_excavation", "sym",
             0.592, "upper", _PE)]
_TX = "tests/data_synthetic/test_excavation_render.py::test_texture_boundary_is_unbiased"
ROWS += [Row("layer texture (400 rows, 0.05 mm pixels): mean of area - x_b (mm)", "texture", "mean", 0.095, "abs", _TX),
         Row("layer texture: sd of area - x_b (mm)", "texture", "sd", 0.28, "upper", _TX)]
_CM = "tests/granmri/test_mri.py::test_check_motion_finds_the_direction[2.5-False-+x]"
_CM6 = "tests/granmri/test_mutants_mri.py::test_check_motion_across_tolerance_grows_with_the_step"
ROWS += [Row("check_motion (600 x 3 tracers, step 2.5 mm): displacement - 2.5 (mm)", "check_motion", "disp", 0.013,
             "abs", _CM),
         Row("check_motion (step 2.5 mm): pairs in the +x sector", "check_motion", "count", 800, "lower", _CM,
             physical="the moving tracers' pairs stand out (2108 +- 36 counted)"),
         Row("check_motion (step 6 mm, 0.45 mm across): displacement - 6 (mm)", "check_motion", "disp6", 0.025, "abs",
             _CM6),
         Row("check_motion (step 6 mm, 0.45 mm across): +x found", "check_motion", "right6", 0.5, "lower", _CM6,
             physical="the direction is found")]
_RI = "tests/data_synthetic/test_mri.py::test_rician_noise_statistics"
_AN = "4 sigma of n = 160000 samples"
ROWS += [Row("Rician noise (400 x 400, sigma 3): background mean / sigma sqrt(pi/2) - 1", "rician", "bg_mean", 0.0053,
             "abs", _RI, physical=_AN),
         Row("Rician noise: background mean square / 2 sigma^2 - 1", "rician", "bg_sq", 0.01, "abs", _RI, physical=_AN),
         Row("Rician noise: mean on 60 - (60 + sigma^2 / 120)", "rician", "hi_mean", 0.03, "abs", _RI, physical=_AN),
         Row("Rician noise: sd on 60 / sigma - 1", "rician", "hi_sd", 0.0071, "abs", _RI, physical=_AN)]
_SS = "tests/data_synthetic/test_mri_seeds.py::test_seed_shape_distributions"
ROWS += [Row(f"seed shapes (n = 20000): {_q} mean - truth, in units of the test's 4-SE bar", "seed_shapes", _k, 1.0,
             "abs", _SS, physical="4 standard errors of the mean")
         for _q, _k in (("aspect", "aspect"), ("diameter", "diameter"), ("amplitude", "amp"), ("|cos| of the long axis", "cz"))]
ROWS += [Row("seed shapes: diameter sd / 0.06 - 1, in units of the test's bar 4 / sqrt(2n)", "seed_shapes",
             "diameter_sd", 1.0, "abs", _SS, physical="4 standard errors of the sd"),
         Row("seed shapes: amplitude sd / 0.15 - 1", "seed_shapes", "amp_sd", 0.0206, "abs", _SS),
         Row("seed shapes: KS p of the aspect", "seed_shapes", "ks", 1e-4, "lower", _SS,
             physical="a uniformity test at 1e-4")]
_EF = "tests/granmri/test_profiles.py::test_fit_recovers_centre_and_width_within_errors"
ROWS += [Row("erf fit of a noisy step (161 samples, noise 0.03): (centre - truth) / error", "erf_fit", "c_pull", 4.0,
             "abs", _EF, physical="4 of the fit's own errors"),
         Row("erf fit of a noisy step: (width - truth) / error", "erf_fit", "w_pull", 4.0, "abs", _EF,
             physical="4 of the fit's own errors"),
         Row("erf fit of a noisy step: centre error (mm)", "erf_fit", "c_err", 0.0439, "upper", _EF),
         Row("erf fit of a noisy step: residual RMS / noise", "erf_fit", "rms", 0.2, "abs", _EF, 1.0)]
_ZK = "tests/granmri/test_profiles_tracers.py::test_tracer_fit_recovers_a_known_centre_within_its_error"
_ZH = "tests/granmri/test_profiles_tracers.py::test_tracer_fit_errors_are_honest"
_ZS = "tests/granmri/test_profiles_tracers.py::test_cell_fit_is_biased_by_where_the_tracers_sit_and_the_tracer_fit_is_not"
ROWS += [Row("tracer zone fit of a known erf (3 rows of 150 tracers, D and y errors): largest |centre - truth| / error",
             "zonefit_known", "c_pull", 4.0, "upper", _ZK, physical="4 of the fit's own errors"),
         Row("tracer zone fit of a known erf: largest |width - truth| / error", "zonefit_known", "w_pull", 4.0, "upper",
             _ZK, physical="4 of the fit's own errors"),
         Row("tracer zone fit of a known erf: centre error (mm) where the width is resolved", "zonefit_known", "c_err",
             0.054, "upper", _ZK),
         Row("tracer zone fit of a known erf: sd of 30 centre pulls", "zonefit_known", "sd30", 0.35, "range", _ZH,
             hi=1.41),
         Row("tracer zone fit of a known erf: mean of 30 centre pulls", "zonefit_known", "mean30", 0.73, "abs", _ZH,
             physical="4 / sqrt(30) of unit pulls"),
         Row("tracer zone fit of a known erf: sd of 30 width pulls", "zonefit_known", "wsd30", 0.28, "range", _ZH,
             hi=1.63),
         Row("near-step with the step cell's tracers on one side (6 rows): tracer fits' largest |diff| / s.e.",
             "zonefit_step", "pull", 4.0, "upper", _ZS, physical="4 of the comparison's own errors"),
         Row("near-step with the step cell's tracers on one side: tracer fits' largest |diff| (mm)", "zonefit_step",
             "diff", 0.012, "upper", _ZS),
         Row("near-step with the step cell's tracers on one side: cell fits' mean diff (mm)", "zonefit_step",
             "cells_mean", 0.05, "lower", _ZS)]
_EN = "tests/model/montecarlo/test_ensemble.py::test_closed_cell_moving_part_is_below_the_band"
ROWS += [Row("closed_h10 (n = 24, scale 4): mean D of the bottom row", "mc_bottom", "bottom", 0.997, "lower", _EN),
         Row("closed_h10 (n = 24, scale 4): largest D of the top row", "mc_bottom", "top", 1e-12, "upper", _EN,
             physical="the top row never moves")]
_PM = "tests/pipelines/test_analyze_mri.py::test_pipeline_outputs"
ROWS += [
    Row("analyze_mri pipeline (5 scans, 4 slices): smallest located / true tracers", "pipeline_mri", "located_min",
        0.825, "lower", _PM),
    Row("analyze_mri pipeline: largest located / true tracers", "pipeline_mri", "located_max", 0.915, "upper", _PM),
    Row("analyze_mri pipeline: comparison RMS of D", "pipeline_mri", "rms", 0.019, "upper", _PM),
    Row("analyze_mri pipeline: largest zone-centre difference (mm)", "pipeline_mri", "zone_max", 0.33, "upper", _PM),
    Row("analyze_mri pipeline: smallest linked share of a scan pair", "pipeline_mri", "linked", 0.915, "lower", _PM),
    Row("analyze_mri pipeline: largest D", "pipeline_mri", "D_max", 0.992, "lower", _PM,
        physical="the moving plateau is reached"),
    Row("analyze_mri pipeline: smallest D", "pipeline_mri", "D_min", 0.0003, "upper", _PM,
        physical="the fixed plateau is reached"),
    Row("analyze_mri pipeline, a scan missing: RMS", "pipeline_mri_gaps", "missing_rms", 0.0186, "upper",
        "tests/pipelines/test_analyze_mri.py::test_pipeline_scan_missing_from_series"),
    Row("analyze_mri pipeline, the study: RMS", "pipeline_mri_gaps", "study_rms", 0.03, "upper",
        "tests/pipelines/test_analyze_mri.py::test_study_end_to_end_and_written_experiment"),
    Row("per-step pipeline (make_synthetic --transient 3, 12 scans): end of the transient (step)", "per_step", "end",
        0.5, "abs", "tests/pipelines/test_per_step.py::test_transient_dataset_and_per_step_analysis", 3.0,
        physical="a whole number of steps: exactly the true end"),
    Row("per-step pipeline: mean centre shift (mm, 4 mm true)", "per_step", "shift", 0.41, "abs",
        "tests/pipelines/test_per_step.py::test_transient_dataset_and_per_step_analysis", 4.0),
    *[Row(f"written signal / true peak, {_fmt} (median over the bright tracers)", "format_ratio", _fmt, 0.05, "abs",
          f"tests/pipelines/test_make_synthetic_mri.py::test_make_dataset_every_format_reads_back[{_fmt}]", 1.0)
      for _fmt in ("npz", "nifti", "dicom", "tiff")],
]
_ER = "tests/data_synthetic/test_excavation_render.py::"
ROWS += [
    Row("excavation photos, the glass layer read with every layer's palette: largest |D - truth|", "excavation_more",
        "colours", 0.0135, "upper", _ER + "test_a_layer_of_the_other_materials_colours"),
    Row("excavation photos, a marker hidden: markers 0, 2-5 found", "excavation_more", "hidden_found", 0.5, "lower",
        _ER + "test_hidden_marker", physical="every visible marker found"),
    Row("excavation photos, a marker hidden: median |x_b - x_b with every marker| (mm)", "excavation_more",
        "hidden", 0.0105, "upper", _ER + "test_hidden_marker"),
    Row("excavation photos, EXIF-rotated JPEG read back: marker RMS (mm)", "excavation_more", "marker_rms", 0.059,
        "upper", _ER + "test_grey_scale_and_exif_rotated_photos"),
    Row("excavation photos, EXIF-rotated JPEG read back: median |D - D of the original|", "excavation_more",
        "D_median", 0.0011, "upper", _ER + "test_grey_scale_and_exif_rotated_photos"),
    Row("excavation photo, boundary beyond the view (S = 100 mm): rows flagged beyond_right", "excavation_more",
        "far_beyond", 77.1, "lower", _ER + "test_boundary_leaves_the_photo"),
    Row("excavation photo, boundary beyond the view: rows ok", "excavation_more", "far_ok", 273, "lower",
        _ER + "test_boundary_leaves_the_photo"),
    Row("excavation photo, boundary beyond the view: median |x_b error| of the ok rows (mm)", "excavation_more",
        "far_median", 0.3, "upper", _ER + "test_boundary_leaves_the_photo"),
    Row("excavation photo, boundary beyond the view: 90th percentile |x_b error| (mm)", "excavation_more",
        "far_p90", 0.99, "upper", _ER + "test_boundary_leaves_the_photo"),
    Row("excavation photo, boundary beyond the view: largest distance of a > 3 mm error from y = 26.6 mm",
        "excavation_more", "far_big_off", 0.3, "upper", _ER + "test_boundary_leaves_the_photo",
        physical="only the row that straddles the material interface (0.3 mm)"),
    Row("excavation photos, EXIF-tagged sensor / software-rotated frames analysed: largest marker error (mm)",
        "excavation_more", "frames_marker_max", 0.1, "upper",
        _ER + "test_analyze_reads_the_frame_that_fits_the_calibration"),
    Row("layer heights (20, 22, 25 layers in 40 mm): smallest sd of the gaps (mm)", "excavation_more", "gap_sd",
        0.223, "lower", _ER + "test_layer_heights_uneven_and_apart"),
]
_LBA = "tests/pipelines/test_analyze_mri.py::test_bottom_from_the_localizer"
ROWS += [Row("localizer bottom through analyze_mri (study of 2 scans, toy field): analysed", "localizer_bottom", "ok",
             0.5, "lower", _LBA, physical="the study is read"),
         Row("localizer bottom through analyze_mri: its sd (mm)", "localizer_bottom", "sd", 0.11, "lower", _LBA),
         Row("localizer bottom through analyze_mri: its sd (mm), upper", "localizer_bottom", "sd", 0.297, "upper", _LBA),
         Row("localizer bottom through analyze_mri: (bottom - true) / sd", "localizer_bottom", "pull", 2.13, "abs", _LBA,
             0.0)]
_LN = _ER + "test_lens_distortion_rendered_and_undistorted"
ROWS += [
    Row("phone lens (1 MP): largest marker-corner error (px)", "lens", "corner_max", 0.49, "upper", _LN),
    Row("phone lens: marker-corner RMS (px)", "lens", "corner_rms", 0.318, "upper", _LN),
    Row("phone lens: rectification's largest marker error through the lens (mm)", "lens", "marker_max", 0.0908,
        "upper", _LN),
    Row("phone lens: pinhole rig's marker error / the lens rig's", "lens", "pin_ratio", 6.82, "lower", _LN),
    Row("phone lens, analysed: largest marker error (mm)", "lens", "marker_err", 0.027, "upper", _LN),
    Row("phone lens, analysed: largest D RMS of a layer", "lens", "D_rms", 0.0186, "upper", _LN),
    Row("phone lens, analysed as a pinhole: marker z of the lens check", "lens", "marker_z", 6, "lower", _LN,
        physical="the lens check's own threshold"),
    Row("phone lens, analysed as a pinhole: rim z of the lens check", "lens", "rim_z", 6, "lower", _LN,
        physical="the lens check's own threshold"),
    Row("phone lens, analysed as a pinhole: rim bow (mm)", "lens", "rim_bow", 0.0, "upper", _LN,
        physical="barrel: the rim bows inwards"),
    Row("phone lens, analysed as a pinhole: k1 the lens check adds", "lens", "k1_extra", -0.16, "upper", _LN),
    Row("phone lens, analysed as a pinhole: marker error / the lens analysis's", "lens", "score_ratio", 6.48,
        "lower", _LN),
]
_CC = "tests/pipelines/test_calibrate_camera.py::"
ROWS += [
    Row("calibrate_camera.py (8 photos of a 7x5 board, 720 x 480): recorded RMS (px)", "calib_pipeline", "rms", 0.054,
        "upper", _CC + "test_calibrates_into_the_rig_in_place"),
    Row("calibrate_camera.py: |fx - true| / recorded std", "calib_pipeline", "fx_pull", 5.0, "upper",
        _CC + "test_calibrates_into_the_rig_in_place", physical="5 of OpenCV's own standard deviations"),
    Row("calibrate_camera.py: |k1 - true| / recorded std", "calib_pipeline", "k1_pull", 5.0, "upper",
        _CC + "test_calibrates_into_the_rig_in_place", physical="5 of OpenCV's own standard deviations"),
    Row("calibrate_camera.py then analyze_excavation.py: largest marker error, calibrated (mm)", "calib_pipeline",
        "cal", 0.15, "upper", _CC + "test_uncalibrated_warning_then_calibrated"),
    Row("calibrate_camera.py then analyze_excavation.py: uncalibrated / calibrated marker error", "calib_pipeline",
        "ratio", 1.5, "lower", _CC + "test_uncalibrated_warning_then_calibrated"),
    Row("calibrate_camera.py then analyze_excavation.py: the pinhole run's lens-check k1", "calib_pipeline",
        "k1_extra", -0.255, "upper", _CC + "test_uncalibrated_warning_then_calibrated"),
]
_TRR = "tests/data_synthetic/test_transient_render.py::test_per_step_field_end_and_excavation"
ROWS += [
    Row("transient render (12 scans, K = 3, 4 slices): share of step cells with data", "transient_render", "cells",
        0.635, "lower", _TRR),
    Row("transient render: per-step D RMS against each step's truth averaged over the cells", "transient_render",
        "rms", 0.0249, "upper", _TRR),
    Row("transient render: first step's zones fitted (of 4)", "transient_render", "first_n", 2.5, "lower", _TRR,
        physical="most heights fitted"),
    Row("transient render: first step, median zone-centre error (mm)", "transient_render", "first_median", 0.379,
        "upper", _TRR),
    Row("transient render: first step, largest zone-centre error (mm)", "transient_render", "first_max", 1.37,
        "upper", _TRR),
    Row("transient render: last step's zones fitted (of 4)", "transient_render", "last_n", 2.5, "lower", _TRR,
        physical="most heights fitted"),
    Row("transient render: last step, median zone-centre error (mm)", "transient_render", "last_median", 0.22,
        "upper", _TRR),
    Row("transient render: last step, largest zone-centre error (mm)", "transient_render", "last_max", 1.13,
        "upper", _TRR),
    Row("transient render: end of the transient (step), where not flagged", "transient_render", "end", 0.5, "abs",
        _TRR, 3.0, physical="a whole number of steps: exactly the true end"),
    Row("transient render: a wrong end not flagged by its bootstrap", "transient_render", "confident_wrong", 0.5,
        "upper", _TRR, physical="none: a wrong end carries the warning"),
    Row("transient render: ends flagged (bootstrap support below 1/2), for reference", "transient_render",
        "flagged", math.nan, "info", "-"),
    Row("transient render: p-value / alpha of the end", "transient_render", "p", 1.0, "upper", _TRR,
        physical="significant at the test's alpha"),
    Row("transient render: mean centre shift (mm, 4 mm true)", "transient_render", "shift", 0.38, "abs", _TRR, 4.0),
    Row("transient render: excavation comparison, RMS difference from the stationary MRI field",
        "transient_render", "rms_difference", 0.0397, "lower", _TRR),
    Row("transient render: excavation comparison, share explained by the transient", "transient_render",
        "explained", 0.70, "lower", _TRR, physical="heavy-tailed: one unflagged seed of 0..29 (0.703) lies 4.5 sd "
        "below the mean; the bar includes it"),
    Row("transient render: excavation comparison, RMS residual", "transient_render", "rms_residual", 0.032, "upper",
        _TRR, physical="heavy-tailed: the same seed (0.0316) lies 4.2 sd above the mean; the bar includes it"),
]
_TR = "tests/granmri/test_transient.py::test_transient_end_and_amplitude"
ROWS += [
    Row("transient (4 steps, width +1 mm): detected end (step)", "transient", "end", 1.5, "abs", _TR, 4.0,
        physical="within one step of the truth"),
    Row("transient: p-value", "transient", "p", 0.01, "upper", _TR, physical="significant at 1 %"),
    Row("transient: end error (steps)", "transient", "end_err", 1.5, "upper", _TR,
        physical="an error below 1.5 steps"),
    Row("transient: end support (bootstrap share within one step)", "transient", "support", 0.5, "lower", _TR,
        physical="below 1/2 analyze_per_step warns"),
    Row("transient: largest |width change - 1 mm| over heights (mm)", "transient", "change", 0.5, "upper", _TR,
        physical="5 sigma of the steps' scatter (0.1 mm)"),
    Row("transient: |width amplitude - 1 mm|", "transient", "amp_w", 0.15, "abs", _TR, 1.0),
    Row("transient: centre amplitude (mm)", "transient", "amp_c", 0.184, "upper", _TR),
    Row("transient: median width-change error / truth", "transient", "err_ratio", 0.52, "range", _TR,
        hi=1.38),
    Row("transient: false alarms of 25 stationary series at alpha 0.05", "false_alarms", "n", 5.5, "upper",
        "tests/granmri/test_transient.py::test_false_alarm_rate_of_stationary_series",
        physical="binomial 1.25 + 4 sd (1.1) = 5.6"),
]
_FIT = "tests/model/test_fit.py::"
_PULL = "4 of the estimate's own standard errors"
ROWS += [
    Row("fit, straight closed zone: (ratio - truth) / error", "fit_straight", "pull", 4.0, "abs",
        _FIT + "test_closed_form_ratio_on_straight_segments", physical=_PULL),
    Row("fit, straight closed zone: ratio / truth - 1", "fit_straight", "rel", 0.00938, "abs",
        _FIT + "test_closed_form_ratio_on_straight_segments"),
    Row("fit, straight closed zone: error of the ratio", "fit_straight", "err", 0.021, "upper",
        _FIT + "test_closed_form_ratio_on_straight_segments"),
    Row("fit, straight closed zone: escaped fraction", "fit_straight", "frac", 0.01, "abs",
        _FIT + "test_closed_form_ratio_on_straight_segments", 1.0, physical="every band escapes (exactly 1 here)"),
    Row("fit, narrow-band zone: (ratio - truth) / error", "fit_band", "pull", 4.0, "abs",
        _FIT + "test_band_fit_on_a_finer_narrow_band_field", physical=_PULL),
    Row("fit, narrow-band zone: ratio / truth - 1", "fit_band", "rel", 0.0179, "abs",
        _FIT + "test_band_fit_on_a_finer_narrow_band_field"),
    Row("fit, narrow-band zone: closed form on the curved zone / truth - 1", "fit_band", "angle_rel", 0.01,
        "lower", _FIT + "test_band_fit_on_a_finer_narrow_band_field",
        physical="the closed form reads a curved zone high"),
    Row("fit, split closed zone: escaped fraction - 0.4", "fit_split", "dev", 0.00756, "abs",
        _FIT + "test_branch_fraction_and_both_branches_of_a_split_closed_zone"),
    Row("fit, split closed zone: (fraction - 0.4) / error", "fit_split", "pull", 4.0, "abs",
        _FIT + "test_branch_fraction_and_both_branches_of_a_split_closed_zone", physical=_PULL),
    Row("fit, split closed zone: largest |lower centre - 3 mm| (mm)", "fit_split", "c1", 0.5, "upper",
        _FIT + "test_branch_fraction_and_both_branches_of_a_split_closed_zone"),
    Row("fit, split closed zone: largest |upper centre - 12.5 mm| (mm)", "fit_split", "c2", 0.238, "upper",
        _FIT + "test_branch_fraction_and_both_branches_of_a_split_closed_zone"),
    Row("fit, open bent fraction - 0.3", "fit_open", "dev", 0.00989, "abs",
        _FIT + "test_open_cell_bent_fraction_and_no_closed_form"),
    Row("fit, open bent fraction: (fraction - 0.3) / error", "fit_open", "pull", 4.0, "abs",
        _FIT + "test_open_cell_bent_fraction_and_no_closed_form", physical=_PULL),
]
_PH = "tests/model/montecarlo/test_ensemble_physics.py::"
_BIN = "more (fewer) than half of the bands, 3 binomial sigma of n = 100 from 1/2"
ROWS += [
    Row("closed series (n = 100, scale 4): thickness where the escaping fraction crosses 1/2 (mm)", "mc_closed",
        "h_half", 10.47, "range", _PH + "test_closed_series_escape_and_critical_thickness", hi=12.95),
    Row("closed series (n = 100, scale 4): escaping fraction at h = 5 mm", "mc_closed", "f5", 0.65, "lower",
        _PH + "test_closed_series_escape_and_critical_thickness", physical=_BIN),
    Row("closed series (n = 100, scale 4): escaping fraction at h = 8 mm", "mc_closed", "f8", 0.65, "lower",
        _PH + "test_closed_series_escape_and_critical_thickness", physical=_BIN),
    Row("closed series (n = 100, scale 4): escaping fraction at h = 10 mm", "mc_closed", "f10", 0.65, "lower",
        _PH + "test_closed_series_escape_and_critical_thickness", physical=_BIN),
    Row("closed series (n = 100, scale 4): escaping fraction at h = 14 mm", "mc_closed", "f14", 0.35, "upper",
        _PH + "test_closed_series_escape_and_critical_thickness", physical=_BIN),
    Row("closed_h08 incidence (n = 200, scale 3): mean 1/sin beta / (mu_h / mu_l) - 1", "mc_incidence", "rel",
        -0.092, "range", _PH + "test_closed_cell_angle_of_incidence_fig7", hi=0.020),
    Row("open_y066 exit (n = 300, scale 3): sin of the exit angle", "mc_exit", "sine", 0.67, "range",
        _PH + "test_open_cell_exit_angle_against_the_paper_resolution_value", hi=0.93),
    Row("open_y066 exit (n = 300, scale 3): standard error of the sine", "mc_exit", "sine_err", 0.00897, "upper",
        _PH + "test_open_cell_exit_angle_against_the_paper_resolution_value"),
    Row("open_y066 exit (n = 300, scale 3): share of bands ending in the glass", "mc_exit", "in_glass", 0.835,
        "lower", _PH + "test_open_cell_exit_angle_against_the_paper_resolution_value"),
    Row("open branches (n = 300, scale 3): open_y094 share ending in the glass", "mc_branches", "y094", 0.10,
        "range", _PH + "test_open_cell_both_branches_at_9_4_mm", hi=0.50),
    Row("open branches (n = 300, scale 3): open_y094, per-column pressure, share in the glass", "mc_branches",
        "y094_column", 0.811, "lower", _PH + "test_open_cell_both_branches_at_9_4_mm",
        physical="the per-column pressure sends most bands into the glass"),
    Row("open branches (n = 100, scale 3): open_y030 share ending in the glass", "mc_branches", "y030", 0.892,
        "lower", _PH + "test_open_cell_both_branches_at_9_4_mm"),
    Row("split_glass (n = 300 fresh meshes, scale 3): mirror chi2 per cell", "mc_split", "chi2", 0.5, "range",
        _PH + "test_single_material_split_cell_symmetric_and_widening", hi=5.3,
        physical="below: D_sem at most 1.4x too large (mean - 4 sd is negative)"),
    Row("split_glass (n = 300 fresh meshes, scale 3): largest |centre - split| / (3 err + 0.3 mm)", "mc_split",
        "pull_max", 2.04, "upper", _PH + "test_single_material_split_cell_symmetric_and_widening"),
    Row("split_glass (n = 300 fresh meshes, scale 3): smaller width ratio of successive heights", "mc_split",
        "w_ratio", 1.0, "lower", _PH + "test_single_material_split_cell_symmetric_and_widening",
        physical="the zone widens upwards"),
    Row("refraction_tilted Snell ratio, mean of 8 ensembles of 150 (scale 4)", "mc_snell", "mean", 0.84, "range",
        _PH + "test_refraction_scene_obeys_snell", hi=1.0, physical="above: 1, the bias only lowers the ratio"),
    Row("split_glass D_sem honesty (20 x 25 bands, fresh meshes): spread / mean D_sem", "mc_dsem", "ratio", 0.20,
        "abs", _PH + "test_d_sem_is_honest_for_fresh_meshes", 1.0),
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
    Row("faint spots (Gaussian 1-1.5 px, peak SNR 3-8): found fraction", "faint", "found", 0.993, "lower", _FAINT),
    Row("faint sharp discs refitted with a smoother template (smooth_faint): RMS ratio to the first fit",
        "faint_refit", "rms_ratio", 1.20, "upper",
        "tests/granmri/tracers/test_subpixel.py::test_faint_centres_are_refitted_with_a_smoother_template"),
]
_REAL = "tests/granmri/tracers/test_scan.py::test_realistic_seed_heights_within_a_quarter_spacing"
for _t, _key, _m, _b in (("1.2", "real12", "rms", 0.0997), ("1.2", "real12", "found", 0.939),
                         ("1.2", "real12", "bias", 0.0166), ("0.6", "real06", "rms", 0.197),
                         ("0.6", "real06", "found", 0.90), ("0.6", "real06", "bias", 0.0349)):
    ROWS.append(Row(f"realistic seeds, thickness {_t} mm, spacing 0.8 mm: height {_m}" + (" (mm)" if _m != "found" else ""),
                    _key, _m, _b, {"rms": "upper", "found": "lower", "bias": "abs"}[_m], f"{_REAL}[{_t}]"))

_TL = "tests/granmri/tracers/test_location.py::"
ROWS += [Row("profile fit kernel (40 bins, noise 0.01): |radius - 3| (px)", "kernels_location", "prof_r", 0.026, "upper",
             _TL + "test_fit_kernels_match_numpy_reference"),
         Row("profile fit kernel (40 bins, noise 0.01): |edge - 0.7| (px)", "kernels_location", "prof_e", 0.024, "upper",
             _TL + "test_fit_kernels_match_numpy_reference"),
         Row("robust quadratic surface (80 points, noise 0.01): largest |coefficient - truth|", "kernels_location",
             "surface", 0.013, "upper", _TL + "test_surface_and_robust_stats_kernels_match_numpy_reference"),
         Row("background surface of block medians (256 x 256, noise 0.1): RMS against the smooth background",
             "kernels_location", "background", 0.0136, "upper",
             _TL + "test_background_surface_interpolation_kernel_matches_numpy_reference"),
         Row("spot family gauss3 at SNR 10: profile rms radius (px)", "profile", "g_rms", 0.15, "abs",
             _TL + "test_locate_measures_the_profile", 3.0),
         Row("spot family gauss3 at SNR 10: profile disc radius - edge blur (px)", "profile", "g_R_minus_s", 0.0,
             "upper", _TL + "test_locate_measures_the_profile", physical="a Gaussian: the disc part below the blur"),
         Row("spot family disc15 at SNR 10: profile disc radius (px)", "profile", "d_R", 0.05, "abs",
             _TL + "test_locate_measures_the_profile", 7.5),
         Row("spot family disc15 at SNR 10: profile edge blur (px)", "profile", "d_s", 0.68, "range",
             _TL + "test_locate_measures_the_profile", hi=0.75,
             physical="about the PSF plus the pixel, sqrt(0.64^2 + 1/12) = 0.70"),
         Row("height fit kernel (300 seeds, 2 % mass noise): RMS (mm)", "scan_kernels", "kernel_rms", 0.065, "upper",
             "tests/granmri/tracers/test_scan.py::test_height_fit_kernel_matches_numpy_reference"),
         Row("aperture mass noise (64 x 64 x 4 scan): given noise / measured sd of 196 masses", "scan_kernels",
             "mass_noise", 0.205, "abs",
             "tests/granmri/tracers/test_mutants_scan.py::test_mass_noise_is_the_spread_of_one_aperture_mass", 1.0),
         Row("compare_fields: RMS of added noise 0.02 (2720 cells) / 0.02 - 1", "compare_noise", "rel", 0.05, "abs",
             "tests/granmri/test_compare.py::test_identical_fields_and_noise_level",
             physical="3.7 sigma of 1 / sqrt(2 N) = 1.36 %")]
_TM = "tests/granmri/tracers/test_mutants_location.py::"
ROWS += [Row("background surface of a 0.5-sigma ramp (192 x 192): range of the fitted profile", "mutants_location",
             "grad_ptp", 0.268, "abs", _TM + "test_background_surface_sees_a_gradient_of_half_a_noise_sigma", 0.5),
         Row("background surface of a 0.5-sigma ramp: correlation with the ramp", "mutants_location", "grad_corr",
             0.95, "lower", _TM + "test_background_surface_sees_a_gradient_of_half_a_noise_sigma"),
         Row("centroid window (gauss kernel, weight 4 px, a 10x spot 16 px away): |error| (px)", "mutants_location",
             "centroid", 0.0173, "upper", _TM + "test_centroid_window_stops_at_three_weight_sigmas"),
         Row("faint lattice (225 spots, SNR 3.9-5.7): adaptive bar", "mutants_location", "faint_min_snr", 4.0,
             "upper", _TM + "test_bar_drops_where_many_faint_spots_outnumber_the_noise_maxima",
             physical="the bar drops below 4 from its cap 4.5"),
         Row("faint lattice: detections / detections at the bar 4.5", "mutants_location", "faint_gain", 1.17, "lower",
             _TM + "test_bar_drops_where_many_faint_spots_outnumber_the_noise_maxima"),
         Row("faint lattice: detections away from a true spot", "mutants_location", "faint_unmatched", 2.5, "upper",
             _TM + "test_bar_drops_where_many_faint_spots_outnumber_the_noise_maxima",
             physical="at most 2 false detections (about 1 %)"),
         Row("Rayleigh lattice (225 spots, magnitude image): adaptive bar", "mutants_location", "rayleigh_min_snr",
             4.0, "lower", _TM + "test_bar_on_a_rayleigh_floor_counts_its_skewed_noise"),
         Row("Rayleigh lattice: detections away from a true spot", "mutants_location", "rayleigh_unmatched", 4.05,
             "upper", _TM + "test_bar_on_a_rayleigh_floor_counts_its_skewed_noise"),
         Row("wrong autocorrelation scale (x 2.5, 361 spots 6 px apart): found fraction", "mutants_location",
             "wrong_found", 0.99, "lower", _TM + "test_a_wrong_autocorrelation_scale_is_remeasured_from_the_profile",
             physical="every spot found; " + _none_of(361, "misses", 4)),
         Row("wrong autocorrelation scale: detections away from a true spot", "mutants_location", "wrong_unmatched",
             0.5, "upper", _TM + "test_a_wrong_autocorrelation_scale_is_remeasured_from_the_profile",
             physical="no false detection")]
_LS = "tests/granmri/tracers/test_linking.py::test_link_leaving_and_entering_tracers_never_linked_to_strangers"
ROWS += [Row("linking, leaving and entering (paper density): tracers entered after the first scan", "linking_strangers",
             "entered", 141, "lower", _LS),
         Row("linking, leaving and entering: links to or from a stranger", "linking_strangers", "strangers", 0.5,
             "upper", _LS, physical="none")]
ROWS += [Row("predict_table (400 values, noise 0.01 mm, 1 x 2 mm cells): largest |median - truth| (mm)", "predict",
             "err", 0.012, "upper", "tests/granmri/tracers/test_predict.py::test_predict_table_medians_and_counts"),
         Row("predict_table smoothing (dx = y z, one cell): largest change of the table (mm)", "predict", "smooth",
             3.12, "lower",
             "tests/granmri/tracers/test_mutants_predict.py::test_predict_table_defaults_min_count_and_smoothing")]
_CD = "tests/granmri/test_mutants_mri.py::test_check_motion_sees_every_direction"
for _d in ("-x", "-y", "+y"):
    ROWS += [Row(f"check_motion along {_d} (600 x 3 tracers, step 2.5 mm): displacement - 2.5 (mm)", "check_motion_dirs",
                 f"{_d}_disp", {"-x": 0.0141, "-y": 0.0132, "+y": 0.0125}[_d], "abs", _CD),
             Row(f"check_motion along {_d}: pairs in its sector", "check_motion_dirs", f"{_d}_count", 800, "lower", _CD,
                 physical="the moving tracers' pairs stand out"),
             Row(f"check_motion along {_d}: direction found", "check_motion_dirs", f"{_d}_right", 0.5, "lower", _CD,
                 physical="the direction is found")]
_LB = "tests/granmri/test_mutants_mri.py::test_localizer_bottom_from_the_vertical_frames"
ROWS += [Row("localizer bottom (2 x 20 tracers, 0.25 mm pixels): estimate outside the true centres' estimator (mm)",
             "localizer", "vs_centres", 0.099, "upper", _LB),
         Row("localizer bottom: sd outside the true centres' sqrt(3) / lam, relative", "localizer", "sd_rel", 0.31,
             "upper", _LB),
         Row("localizer bottom: (estimate - true bottom) / sd", "localizer", "pull", 3.0, "abs", _LB,
             physical="3 sd of the estimator"),
         Row("localizer bottom: true tracers not counted", "localizer", "missing", 0.5, "upper", _LB,
             physical="every tracer counted")]
_TS = "tests/granmri/tracers/test_series.py::test_locate_series_cell_frame_columns_and_views"
ROWS += [Row("small series (2 scans, one slice, open_y066): cell width - 40 (mm)", "tracer_series", "width", 1e-9, "abs",
             _TS, physical="exact (the walls are given)"),
         Row("small series (2 scans, one slice): fewest tracers in a scan", "tracer_series", "least", 43.4, "lower", _TS)]
ROWS += [Row("friction ratio 1 (open_y066, n = 40, scale 4): median band end y (mm)", "friction1", "median_end", 17.7,
             "range", "tests/model/montecarlo/test_band.py::test_friction_ratio_extremes[1.0]", hi=22.4),
         Row("friction ratio 20: smallest band end y (mm)", "friction20", "end", 26.6 - 0.1452, "lower",
             "tests/model/montecarlo/test_band.py::test_friction_ratio_extremes[20.0]",
             physical="every band ends in the glass (y > 26.6 mm) to one corundum mesh spacing (0.145 mm)"),
         Row("friction ratio 20: smallest zone centre y at z 3-30 mm (mm)", "friction20", "centre", 26.6, "lower",
             "tests/model/montecarlo/test_band.py::test_friction_ratio_extremes[20.0]",
             physical="the zone is in the glass from 3 mm up")]
_SI = "tests/model/montecarlo/test_calibrate.py::test_trials_run_at_the_mesh_scale_asked"
ROWS += [Row("stand-in trials at the mesh scale (scale 2): a/d / 0.42 - 1", "stand_in_calibration", "at2_rel", 0.03,
             "abs", _SI),
         Row("stand-in trials at the mesh scale (scale 2): (a/d - 0.42) / error", "stand_in_calibration", "at2_pull",
             3.0, "abs", _SI, physical="3 errors"),
         Row("stand-in trials at scale 1: a/d / 0.84 - 1", "stand_in_calibration", "at1_rel", 0.03, "abs", _SI),
         Row("stand-in trials at the mesh scale (scale 2): exponent", "stand_in_calibration", "exponent", 0.0074, "abs",
             _SI, 0.4)]
_CR = "tests/model/montecarlo/test_calibrate.py::test_material_rows_are_where_the_zone_runs_inside_the_material"
ROWS += [Row("zone width ratio, a/d 3.2 over 0.8 (split_glass, n = 150)", "calibrate_rows", "ratio", 1.3, "lower",
             "tests/model/montecarlo/test_calibrate.py::test_zone_width_grows_with_a")]
ROWS += [Row(f"material rows (open_y066, slope 2 zone): {_q} (mm)", "calibrate_rows", _k, 1.0, "abs", _CR,
             physical="one row of the field (1 mm)")
         for _q, _k in (("corundum from - 0.2 H", "c_lo"), ("corundum to - 2 (6.6 - w)", "c_hi"),
                        ("glass from - 2 (6.6 + w)", "g_lo"), ("glass to - 0.8 H", "g_hi"))]
_OD = "tests/granmri/test_mri.py::test_outliers_do_not_drag_a_cell"
ROWS += [Row("MRI series (test_mri.py): mislinks 5 %, robust cells within 0.02 of the clean field", "mri_mislinks",
             "robust", 0.95, "lower", _OD),
         Row("MRI series (test_mri.py): mislinks 5 %, robust minus plain share within 0.02", "mri_mislinks", "gap",
             0.44, "lower", _OD)]
_RA = "tests/model/montecarlo/test_calibrate.py::test_recovers_the_a_over_d_of_a_synthetic_field"
ROWS += [Row("a/d 1.6 recovered (split_glass, n = 400; trials 3 x 250): (a/d - 1.6) / (error + the truth's own term)",
             "recover_ad", "pull", 3.0, "abs", _RA, physical="3 errors"),
         Row("a/d 1.6 recovered: (a/d - 1.6) / the quoted error alone (no bar: the truth's own term missing)",
             "recover_ad", "pull_quoted", math.nan, "info", _RA),
         Row("a/d 1.6 recovered: stand-in truth's width / 6.40 mm - 1 (its sd is the truth's own term)", "recover_ad",
             "truth_w", 0.14, "abs", _RA),
         Row("a/d 1.6 recovered: error / 1.6", "recover_ad", "err", 0.3, "upper", _RA,
             physical="informative: the widths' errors over the exponent"),
         Row("a/d 1.6 recovered: a/d / 1.6 - 1", "recover_ad", "rel", 0.47, "abs", _RA),
         Row("a/d 1.6 recovered: exponent", "recover_ad", "exponent", 0.1, "lower", _RA,
             physical="wider zones on coarser meshes"),
         Row("a/d 1.6 recovered: the trials' error / the error", "recover_ad", "trials", 1.0, "upper", _RA,
             physical="the trials' error is part of the error")]
_SU = "tests/model/test_surrogate.py::test_recovers_the_ratio_of_an_independent_monte_carlo_field"
ROWS += [Row("coarse surrogate fit (closed_h10, scale 4): (ratio - 1.628) / error", "surrogate_coarse", "pull", 4.0,
             "abs", _SU, physical="4 error bars"),
         Row("coarse surrogate fit: ratio / 1.628 - 1", "surrogate_coarse", "rel", 0.05, "abs", _SU),
         Row("coarse surrogate fit: error / 1.628, for reference", "surrogate_coarse", "err", math.nan, "info", "-"),
         Row("coarse surrogate fit: bounded", "surrogate_coarse", "bounded", 0.5, "lower", _SU,
             physical="the minimum inside the grid")]
_SJ = "tests/model/test_surrogate.py::test_the_monte_carlo_error_is_honest_and_steady_on_a_band_of_known_noise"
ROWS += [Row("surrogate jackknife on a rigid band (40 fits, 16 sub-ensembles): coefficient of variation of the "
             "Monte Carlo error", "surrogate_jackknife", "cv", 0.288, "upper", _SJ,
             physical="1 / sqrt(2 x 15 dof) = 0.18 for chi-square errors"),
         Row("surrogate jackknife on a rigid band: RMS Monte Carlo error / spread of the fitted ratios",
             "surrogate_jackknife", "ratio", 0.63, "range", _SJ, hi=1.43, physical="1: an honest error"),
         Row("surrogate jackknife on a rigid band: fits quoting less than half the spread (of 40)",
             "surrogate_jackknife", "half", 2.2, "upper", _SJ, physical="0.2 % of fits for 15 dof"),
         Row("surrogate jackknife on a rigid band with 4 sub-ensembles: coefficient of variation, for reference",
             "surrogate_jackknife4", "cv", math.nan, "info", "-"),
         Row("surrogate jackknife on a rigid band with 4 sub-ensembles: fits below half the spread (of 40), "
             "for reference", "surrogate_jackknife4", "half", math.nan, "info", "-")]
_ME = "tests/model/montecarlo/test_mesh.py::"
ROWS += [Row("mesh bond orientations (closed_h10, scale 3, corundum): largest |bin / mean - 1| of 12", "mesh", "iso",
             0.034, "upper", _ME + "test_bond_orientations_are_isotropic"),
         Row("mesh bond orientations: bonds counted, for reference", "mesh", "bonds", math.nan, "info", "-"),
         Row("mesh nodes / estimate_mesh (closed_h10, scale 4)", "mesh", "nodes", 0.029, "abs",
             _ME + "test_scale_sets_the_resolution", 1.0)]

# helper tolD (2026-12-20): the "not derived" and "analytic" bars of tests/model, tests/data_synthetic,
# tests/pipelines
_EC = "tests/data_synthetic/test_mri.py::test_empty_cell_renders_pure_noise"
ROWS += [Row("empty cell (1 slice, 5 mm view): (measured / requested noise sigma - 1) / (1 / 2 sqrt(n))",
             "told_empty", "pull", 4.0, "abs", _EC, physical="4 sigma of sqrt(mean M^2 / 2), n = 8416 pixels"),
         Row("empty cell: measured / requested noise sigma - 1 (the test's bar: 4 / (2 sqrt(8416)))", "told_empty",
             "rel", 0.0218, "abs", _EC, physical="4 sigma of sqrt(mean M^2 / 2), n = 8416 pixels")]
_RB = "tests/data_synthetic/test_mri_seeds.py::test_rician_background_statistics"
ROWS += [Row(f"empty-cell Rayleigh background (2 scans, 3 slices, n = 100992): {_q} - 1, in standard errors", "told_rician_bg",
             _k, 4.0, "abs", _RB, physical="4 standard errors of n independent pixels")
         for _q, _k in (("mean / sigma sqrt(pi/2)", "mean"), ("mean square / 2 sigma^2", "square"),
                        ("sd / sigma sqrt(2 - pi/2)", "sd"))]
_ST = "tests/data_synthetic/test_mri_seeds.py::test_series_truth_matches_its_images"
ROWS += [Row("noise-free series truth (0.1 mm slices, seeds 3 mm apart): largest in-plane |moment - truth| (px)",
             "told_series_truth", "px_max", 0.442, "upper", _ST),
         Row("noise-free series truth: median in-plane |moment - truth| (px)", "told_series_truth", "px_median", 0.0289,
             "upper", _ST),
         Row("noise-free series truth: largest |z moment - truth| (mm)", "told_series_truth", "z_max", 0.0124, "upper", _ST),
         Row("noise-free series truth: sd of image mass / (amplitude x coil x volume)", "told_series_truth", "ratio_sd",
             0.0239, "upper", _ST),
         Row("noise-free series truth: mean of image mass / (amplitude x coil x volume)", "told_series_truth",
             "ratio_mean", 1.07, "range", _ST, hi=1.09),
         Row("noise-free series truth: sd of the ratio x coil / sd of the ratio", "told_series_truth", "coil_gain", 2.0,
             "lower", _ST, physical="the coil factor explains most of the spread"),
         Row("noise-free series truth: seeds measured", "told_series_truth", "n", 15, "lower", _ST,
             physical="enough seeds for a spread"),
         Row("noise-free series truth: coil range under them", "told_series_truth", "coil", 0.15, "lower", _ST,
             physical="the coil varies")]
_HR = "tests/model/montecarlo/test_band.py::test_hashed_R_is_uniform_and_reproducible"
ROWS += [Row(f"hashed R (71353 bonds, realizations 17, 18): {_q}, in standard errors", "told_hashed_R", _k, 5.0, "abs",
             _HR, physical="5 standard errors of independent uniforms")
         for _q, _k in (("mean - 1/2", "mean"), ("variance - 1/12", "var"), ("correlation of the two", "corr"))]
_ND = "tests/model/montecarlo/test_mesh.py::test_node_density_follows_each_material"
ROWS += [Row(f"mesh node density (closed_h10, scale 3): {_m} (count - area / a^2) / sqrt(area / a^2)",
             "told_node_density", _m, _b, "abs", _ND) for _m, _b in (("corundum", 0.577), ("glass", 0.635))]
_TC = "tests/data_synthetic/test_mri.py::test_tracer_count_per_slice_matches_density"
ROWS += [Row("small series: sd of the 24 signed per-slice count pulls of one render", "told_counts", "slice_sd",
             math.nan, "info", "-"),
         Row("small series: mean of the 24 signed per-slice count pulls of one render", "told_counts", "slice_mean",
             math.nan, "info", "-"),
         Row("small series: scan 0's count pull (6 slices together)", "told_counts", "scan0", 3.0, "abs", _TC,
             physical="3 Poisson sigma")]
_EV = "tests/model/test_measure.py::test_erf_centres_give_the_same_angles"
ROWS += [Row("erf centres of a noisy V zone (D_sem 0.02): erf reading's (angle - beta) / error, left", "told_erf_v",
             "pull_l", math.nan, "info", "-"),
         Row("erf centres of a noisy V zone: erf reading's (angle - beta) / error, right", "told_erf_v", "pull_r",
             math.nan, "info", "-"),
         Row("erf centres of a noisy V zone: D = 1/2 reading's (angle - beta) / error, left", "told_erf_v", "half_l",
             math.nan, "info", "-"),
         Row("erf centres of a noisy V zone: D = 1/2 reading's (angle - beta) / error, right", "told_erf_v", "half_r",
             math.nan, "info", "-"),
         Row("erf centres of a noisy V zone: largest |erf pull| of the two sides", "told_erf_v", "pull_max", 1.95,
             "upper", _EV),
         Row("erf centres of a noisy V zone: largest erf error / D = 1/2 error", "told_erf_v", "ratio_max", 1.05,
             "upper", _EV),
         Row("erf centres of a noisy V zone: largest |erf - D = 1/2 reading| / hypot of their errors", "told_erf_v",
             "between_max", 1.73, "upper", _EV),
         Row("erf centres of a noisy V zone: (erf - D = 1/2 reading) / hypot of their errors, left", "told_erf_v",
             "between_l", math.nan, "info", "-")]
_GP = "tests/model/test_fit.py::test_cells_without_data_do_not_lose_the_profiles"
ROWS += [Row("fit, gappy closed zone (6 % empty cells, rows above 30 mm empty): profiles kept / columns", "told_gappy",
             "kept", 0.9, "lower", _GP, physical="most profiles kept"),
         Row("fit, gappy closed zone: (ratio - truth) / error", "told_gappy", "pull", 4.0, "abs", _GP,
             physical="4 of the estimate's own standard errors"),
         Row("fit, gappy closed zone: ratio / truth - 1", "told_gappy", "rel", 0.0157, "abs", _GP)]
_FS = "tests/pipelines/test_fit_series.py::test_files_and_figures"
ROWS += [Row("fit_series.py (h08, h125, y066 fields; cached models): closed-form ratio / scenes' ratio - 1",
             "told_fit_series", "angle_rel", 0.0152, "abs", _FS),
         Row("fit_series.py: closed series' measured switch (mm)", "told_fit_series", "switch", 11.18, "range", _FS,
             hi=11.25),
         Row("fit_series.py: the switch's error (mm), for reference", "told_fit_series", "switch_err", math.nan, "info",
             "-")]
_SC = "tests/data_synthetic/test_mri_seeds.py::test_truth_is_the_seed_centroid"
ROWS += [Row("isolated seed centroids (12 seeds, noise-free, 0.05 mm slabs): largest in-plane |moment - truth| (px)",
             "told_centroids", "px", 0.03, "upper", _SC),
         Row("isolated seed centroids: largest |z moment - truth| (mm)", "told_centroids", "z", 0.00094, "upper", _SC),
         Row("isolated seed centroids: largest |image mass / (amplitude x volume) - 1|", "told_centroids", "mass", 0.01,
             "upper", _SC, physical="the fine grid's 1 %")]
ROWS += [Row("make_synthetic.py --mri (2 scans, 42 slices): (mean tracers per inner slice - 157) / (Poisson sd of "
             "the mean, 2)", "told_make_mri", "pull", 3.0, "abs",
             "tests/pipelines/test_make_synthetic_mri.py::test_make_synthetic_mri_dataset[paravision]",
             physical="3 Poisson sigma")]


_NZ = "tests/granmri/tracers/test_location.py::test_expected_noise_detections_match_noise_images"
for _u in ("4.0", "4.3"):
    ROWS += [Row(f"noise detections (30 noise images 256 x 256, fixed bar {_u}): |n - e| / (4 sqrt(e) + 0.2 e)",
                 "tolc_noise_detections", f"{_u}_bar", 1.0, "upper", _NZ,
                 physical="4 Poisson sigma of the model's count plus its 20 % error (measured: 10 % and 18 % low)"),
             Row(f"noise detections, fixed bar {_u}: Poisson pull (n - e) / sqrt(e), for reference",
                 "tolc_noise_detections", f"{_u}_pull", math.nan, "info", "-"),
             Row(f"noise detections, fixed bar {_u}: n / e, for reference", "tolc_noise_detections", f"{_u}_ratio",
                 math.nan, "info", "-")]
ROWS += [Row("blank slice (128 x 128 Rician noise, sigma 0.1): detections", "tolc_blank", "n", 1.5, "upper",
             "tests/granmri/tracers/test_location.py::test_locate_blank_and_saturated_slices",
             physical="Poisson: 0.015 per slice over seeds 0..199, 0.027 over seeds 100..399 (locdet), "
                      "two in a slice then p 4e-4"),
         Row("blank slice: detections on 10 slices, for reference", "tolc_blank", "n10", math.nan, "info", "-")]
_FEW = "tests/granmri/tracers/test_location.py::test_a_slice_with_a_few_spots_keeps_them"
ROWS += [Row("slice of 2 seeds at SNR 4 (128 x 128 Rician): seeds found", "locdet_few_spots", "found2", 0.5, "abs",
             _FEW, 2.0, physical="both, exactly"),
         Row("slice of 2 seeds at SNR 4: other detections", "locdet_few_spots", "extra2", 1.5, "upper", _FEW,
             physical="Poisson: 0.075 per slice over seeds 1000..1039, two then p 0.003"),
         Row("slice of 3 seeds at SNR 5: seeds found", "locdet_few_spots", "found3", 0.5, "abs", _FEW, 3.0,
             physical="all three, exactly"),
         Row("slice of 3 seeds at SNR 5: other detections", "locdet_few_spots", "extra3", 1.5, "upper", _FEW,
             physical="Poisson: 0.05 per slice over seeds 1000..1039, two then p 0.001")]
_RF = "tests/granmri/tracers/test_location.py::test_expected_noise_detections_on_a_rayleigh_floor"
ROWS += [Row("Rayleigh-floor noise detections (10 blank 256 x 256 Rician slices, bar 4.5): n / e", "locdet_rayleigh",
             "ratio", 0.67, "range", _RF, hi=1.81),
         Row("Rayleigh-floor noise detections: n / e of the Gaussian model, for reference", "locdet_rayleigh",
             "ratio_gauss", math.nan, "info", "-")]
_FP = "tests/granmri/test_mutants_profiles.py::test_falling_profile_with_fixed_levels"
ROWS += [Row("falling erf step (41 samples, noise 0.01, fixed levels): (centre - 12.3) / error", "tolc_falling",
             "c_pull", 4.0, "abs", _FP, physical="4 of the fit's own errors (the test adds 1e-3 mm)"),
         Row("falling erf step: (width - 1.7) / error", "tolc_falling", "w_pull", 4.0, "abs", _FP,
             physical="4 of the fit's own errors (the test adds 1e-3 mm)"),
         Row("falling erf step: centre error (mm), for reference", "tolc_falling", "c_err", math.nan, "info", "-"),
         Row("falling erf step: ok with the levels 1 and 0", "tolc_falling", "ok", 0.5, "lower", _FP,
             physical="the fit is ok")]
_BT = "tests/granmri/tracers/test_scan.py::test_a_seed_inside_the_lowest_slab_rests_on_the_bottom"
ROWS += [Row("seeds in the lowest slab (bottom 0): height RMS (mm)", "tolc_bottom", "rms", 0.197, "upper", _BT),
         Row("seeds in the lowest slab (bottom 0): height bias (mm)", "tolc_bottom", "bias", 0.055, "abs", _BT),
         Row("seeds in the lowest slab (bottom 0): share placed below 0.2 mm", "tolc_bottom", "below", 1e-12, "upper",
             _BT, physical="none: the bottom holds them"),
         Row("seeds in the lowest slab (bottom 0): lowest height - 0.65 x 0.75 / 2 (mm)", "tolc_bottom",
             "lowest_margin", -1e-9, "lower", _BT, physical="never below half the smallest effective diameter"),
         Row("seeds in the lowest slab (no bottom): share placed below 0.2 mm", "tolc_bottom", "below0", 0.05,
             "lower", _BT),
         Row("seeds in the lowest slab (no bottom): bias - the bias with bottom 0 (mm)", "tolc_bottom", "bias_gap",
             -0.02, "upper", _BT),
         Row("seeds in the lowest slab (no bottom): lowest height (mm)", "tolc_bottom", "lowest0", 1e-12, "upper", _BT,
             physical="the fit's first optimum, the slab's lower edge z = 0"),
         Row("seeds in the lowest slab (no bottom): height RMS (mm), for reference", "tolc_bottom", "rms0", math.nan,
             "info", "-")]
_ES = "tests/granmri/tracers/test_mutants_scan.py::test_seeds_in_the_end_slabs_keep_their_height"
ROWS += [Row("end-slab seeds (4 slabs of 0.8 mm, SNR 30): top seed z - 2.2 (mm)", "tolc_end_slabs", "top", 0.036,
             "abs", _ES),
         Row("end-slab seeds: bottom seed z - 0.2 (mm)", "tolc_end_slabs", "bottom", 0.0322, "abs", _ES),
         Row("end-slab seeds: seeds located", "tolc_end_slabs", "n", 0.5, "abs", _ES, 2.0, physical="both, exactly"),
         Row("end-slab seeds: other detections (noise maxima)", "tolc_end_slabs", "extra", 1.5, "upper", _ES,
             physical="the blank slice's bound (at most 1)")]
_CP = "tests/granmri/tracers/test_mutants_location.py::test_bar_stays_at_its_cap_when_lowering_adds_no_spot"
ROWS += [Row("bright lattice at the cap (105 spots, SNR ~14, 10 px apart): bar - 4.5", "tolc_cap", "min_snr", 1e-9,
             "abs", _CP, 4.5, physical="the cap itself"),
         Row("bright lattice at the cap: true spots missed", "tolc_cap", "missed", 0.5, "upper", _CP,
             physical="none: a spot of SNR ~14 falls below the bar 4.5 with p ~ 1e-21 (9.5 sigma)"),
         Row("bright lattice at the cap: detections away from a true spot", "tolc_cap", "unmatched", 1.36, "upper", _CP,
             physical="at most 1 of 105 (1 %); 0 on every seed since locdet's noise area; " +
             _none_of(105, "false detections", 2))]
ROWS += [Row("undersampled spots (Gaussian 0.6 px, SNR 100): found fraction", "undersampled", "found", 0.985, "lower",
             _US, physical=_none_of(225, "misses", 4))]


def _bound(row, mean, sd):
    if row.kind == "range":
        return (mean - 4 * sd, mean + 4 * sd)
    if row.kind == "upper":
        return mean + 4 * sd
    if row.kind == "lower":
        return mean - 4 * sd
    if row.kind == "abs":
        return abs(mean - row.expected) + 4 * sd
    return math.nan


def _passes(row, v):
    if row.kind == "range":
        return row.bar < v < row.hi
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
    if row.kind == "range":
        width = bound[1] - bound[0]
        tight = row.bar >= bound[0] - 0.05 * width and row.hi <= bound[1] + 0.05 * width
    elif row.kind == "lower":
        tight = row.bar >= bound - 0.05 * abs(bound)
    else:
        tight = row.bar <= bound + 0.05 * abs(bound) + 1e-12  # (bound * 1.05 misjudged negative bounds)
    verdict = "every seed passes" if ok_seeds else "A SEED FAILS"
    if row.physical and np.ptp(values) == 0:  # sd 0: the 4-sigma bound is the value itself (tolC)
        tight = False
    if not tight:
        verdict += f"; physical bound: {row.physical}" if row.physical else "; BAR WIDER THAN 4 SIGMA"
    return verdict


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
        n_all = v.size
        v = v[np.isfinite(v)]  # a quantity undefined for a seed (e.g. a flagged transient end) is left out
        mean, sd = float(v.mean()), float(v.std(ddof=1))
        bound = _bound(row, mean, sd)
        bar = bar_text(row)
        shown = f"{bound[0]:.4g} .. {bound[1]:.4g}" if row.kind == "range" else f"{bound:.4g}"
        verdict = _verdict(row, v, bound)
        if v.size < n_all:
            verdict = f"{verdict} (defined for {v.size} of {n_all} seeds)"
        lines.append(f"| {row.name.replace('|', chr(92) + '|')} | `{row.test}` | {mean:.5g} | {sd:.2g} | {v.min():.5g} | {v.max():.5g} | {bar} "
                     f"| {shown} | {verdict} |")
        print(f"{row.name:70s} mean {mean:.5g} sd {sd:.2g} [{v.min():.5g}, {v.max():.5g}] bar {bar} "
              f"4-sigma {shown}  {verdict}")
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
    old = out.read_text() if out.exists() else ""
    if INVENTORY in old:  # the inventory of the statistical tests is kept as it is (edited by hand)
        text = text.rstrip("\n") + "\n\n" + old[old.index(INVENTORY):]
    write_text(out, text)
    print(f"wrote {out}")


def bar_text(row):
    """The bar column of ``row`` in docs/test-tolerances.md (also read by
    tests/test_tolerance_rows.py)."""
    if row.kind == "range":
        return f"{row.bar:.4g} .. {row.hi:.4g}"
    if row.kind == "info":
        return "-"
    sense = {"upper": "< ", "lower": "> ", "abs": f"\\|v - {row.expected:.4g}\\| < "}[row.kind]
    return f"{sense}{row.bar:.4g}"


def doc_row_name(cell):
    """A row's name from the first cell of its line in docs/test-tolerances.md: without its
    date mark or the escapes of its "|" (also read by tests/test_tolerance_rows.py)."""
    return re.sub(r" \((re-)?measured [^)]*\)$", "", cell).replace("\\|", "|")


def _replace_rows(path, new_lines, mark):
    """Replace in the doc at ``path`` the table rows named like ``new_lines`` (the first
    cell), each name marked with ``mark``; rows the doc does not have yet are added at the
    end of its (first) table."""
    text = path.read_text()
    lines = text.split("\n")
    end = lines.index(INVENTORY) if INVENTORY in lines else len(lines)  # the inventory's table is not the rows'
    key = doc_row_name
    index = {key(ln.split(" | ")[0]): i for i, ln in enumerate(lines[:end]) if ln.startswith("| ")}
    last = max(index.values())
    added = []
    for new in new_lines:
        name = new.split(" | ")[0]
        if key(name) in index:
            lines[index[key(name)]] = new.replace(name, f"{name} ({mark})", 1)
        else:
            added.append(new.replace(name, f"{name} (measured {mark.split(' ', 1)[1]})", 1))
    lines[last + 1:last + 1] = added
    write_text(path, "\n".join(lines))


INVENTORY = "## Inventory of the statistical tests"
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
- **Physical bounds.** A row whose verdict says "physical bound: ..." has a bar wider than
  its 4-sigma bound because the bar is the claim the test checks (e.g. "more than half of
  the bands escape", "at most 1 false spot", "4 of the estimate's own standard errors");
  a row without it and wider than 4 sigma is marked "BAR WIDER THAN 4 SIGMA".  A bar
  narrower than its 4-sigma bound is accepted when every seed passes (e.g. the D_sem
  honesty 20 %, the closed_h08 incidence window from docs/physics-paper-resolution.md).
- **Seeds of the tests.** Each test keeps its own seed (e.g. MRI_SEED = 11 in
  tests/granmri/test_mri.py, SNR10_SEED = 10 in tests/granmri/tracers/test_location.py,
  seed 1 of the closed series); the benchmark calls the same measurement function with
  seeds 0..9 in its place, so "every seed passes" means the test passes for any of them.
  Where a test draws several sets, the benchmark's seed offsets them: Snell ensembles
  10 + 8 seed + k, the D_sem ensembles 100 + 20 seed + k, the SNR-3 images 3 seed + k,
  the trackpy-style images noise + seed, the MRI renders seed, seed + 1, + 2, + 3.
- **Bars that failed a seed (2026-12-19, fixed in the tests at the 4-sigma bound):** the
  closed series' crossing (11.71 +- 0.31 mm at scale 4, n = 100; 11.1 mm for one seed,
  the window 11.5-13.5 was the paper's 12.5 +- 1); split_glass's mirror chi2 (1.47 +-
  0.96, up to 3.73: the cells a band crosses are strongly correlated, so the mean chi2 of
  one ensemble is heavy-tailed; the check has little power now, and a decorrelated
  statistic is open) and its centre pulls (up to 1.28 of 3 err + 0.3 mm); the walls
  estimated from the tracers (|cell width - 40| up to 0.345 mm against 0.3); the
  trackpy-style RMS at noise 2400 (0.2236 +- 0.014, seed 9 0.2529 against 0.252: the RMS
  of 120 spots scatters by RMS / sqrt(240) = 0.014, the docstring's 0.0076 was
  optimistic); the split closed zone's lower centre (up to 0.326 mm against 0.3).
- **Bars close to failing, widened to 4 sigma:** the open_y066 exit sine (0.797 +- 0.033
  over fixed meshes; the bar 0.742 was 1.7 sd below the mean) and open_y094's share in
  the glass (0.303 +- 0.050; the bar 0.20 was 2 sd below).  Both still reject the
  per-column pressure (0.640, 0.91) and total reflection.
- **Errors that are too large (for the owners of model/fit.py):** the branch fractions'
  reported errors are 10-15 times their seed-to-seed scatter (pull sd 0.068 for the split
  closed zone, 0.10 for the open bent fraction), the closed-form ratio's about 3 times
  (pull sd 0.35); "within 4 errors" is therefore a weak check there, and the tests now
  also bound the miss by 4 sd of the scatter.
- **transient error ratio:** the median width-change error / truth is 0.953 +- 0.11 over
  rng seeds 0..9 (2026-12-20, mend), the bar its 4-sigma range 0.52-1.38.  It had been
  0.797 +- 0.12 (bar 0.33-1.27) since da69d0c made `_standardize` drop the first third of
  the steps it is given, so that `stationarity` dropped a third of the stationary steps
  a second time; one trim restores about a353d0a's 0.963 +- 0.134 (seeds 0..39).
- **ChArUco corners on a large photo (fixed 2026-12-20, tolA):** `find_board` refined the
  corners of a photo searched at a reduced size with a cornerSubPix window of a third of
  the corner spacing; on the 3x-upsampled ChArUco photo that window (25 px half-width)
  reached the ArUco markers' edges 20 px from each corner, and the corner RMS was
  0.40 +- 0.32 px (up to 1.17, seeds 0..9), failing "as good as at the photo's own size"
  (e3 < 3 e1 + 0.1) for seeds 0, 1, 2, 6, 9 (the test's seed 4 passed).  The window is now
  also kept within 0.8 of the white margin between the corner and the markers: 0.149 +-
  0.025 px, every seed passes.
- **D_sem of correlated links:** the test's bar is analytic (4 sigma of the chi-square
  spread, 0.219); the measured spread, 0.041, is within the sampling error of 10 seeds of
  the analytic 0.055.
- **Zero-spread rows (tolC):** where a count or fraction is the same on every seed (every
  spot found, no false detection: sd 0), the 4-sigma bound is the value itself; such a
  row names its binomial bound instead (`_none_of` in the benchmark): none in 10 x N over
  the seeds puts the rate below 3 / (10 N) at 95 % (the rule of three), and at that rate
  the count at which the test's bar fails has the Poisson probability the row states
  (0.0003 for 4 of N; the spot families' 0.99 of 200 fail at 3, p 0.004; the
  trackpy-style 0.99 of 120 at 2, p 0.04).  Bars that allowed more were tightened so that
  the fourth miss fails: SNR-10 found 0.99 -> 0.996 (of 800), linking made 0.98 -> 0.9994
  and 0.999, the wrong-scale lattice 0.98 -> 0.99, the undersampled lattice 0.98 -> 0.985.
  The verdict shows a row's physical bound whenever its values do not vary.
- **Blank slice (tolC, then locdet):** on a 128 x 128 slice of Rician noise alone (sigma
  0.1) `locate` kept its bar at the cap of 5 sigma and found 1.1 +- 1.6 detections (0-5)
  over seeds 0..9: the template fitted to noise candidates and the Rayleigh floor's bright
  tail, far heavier than the Gaussian the 5 sigma assume.  Now (locdet, 2026-12-20) the
  noise model on a Rayleigh floor is the saddlepoint tail of the matched filter's pixel
  weights, in units of the robust level and noise (n / e 1.10-1.31 over bars 4-5, as on
  Gaussian noise), only candidates above 5 smoothed sigma are stacked for the profile,
  and where even the cap leaves the detections mostly noise the bar rises above it until
  the expected noise maxima are at most 0.9 % of the detections above it, on a blank
  slice to none: 0.015 per slice over seeds 0..199, 0.027 over the 300 slices of seeds
  100..399 (0.015-0.02 on Gaussian noise and on 256 x 256 slices).  The bar is now at
  most one (two in a slice: p 4e-4).  Slices
  with 1-3 seeds at SNR 3-5 keep every seed on 40 of 40 seeds 1000..1039 (before: 36-40
  of 40), with 0.03-0.08 other detections per slice (before 0.15-0.68).
- **Noise-detection model (tolC):** the Euler-characteristic count of noise maxima behind
  the adaptive bar reads low: n / e = 1.10 +- 0.11 at the bar 4.0 and 1.18 +- 0.13 at 4.3
  (30 images of 256 x 256 per seed, seeds 0..9; the Poisson pulls scatter by 0.98 and
  0.64).  At these bars the Euler characteristic counts maxima minus saddles, fewer than
  the maxima.  The test allowed the model 10 %, now 20 %; every seed passed either bar.
- **Re-measured (tolC, 2026-12-20):** the tracer-height, non-square-pixel and
  realistic-seed rows moved a little since they were written (the changes to `locate`):
  the y RMS on non-square pixels 0.0089 +- 0.0009 -> 0.0098 +- 0.0012 mm, the realistic
  0.6 mm height bias -0.006 +- 0.008 -> -0.007 +- 0.007 mm; the bars follow the new bounds
  (y RMS 0.013 -> 0.0145, the one bar made wider).
"""


if __name__ == "__main__":
    main()
