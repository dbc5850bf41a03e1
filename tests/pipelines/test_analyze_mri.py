"""pipelines/analyze_mri.py end to end on a small synthetic dataset, and its bad input."""

import contextlib
import io
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.special import erf

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "pipelines"))

import analyze_mri  # noqa: E402

from data_synthetic.mri import make_dataset  # noqa: E402
from granmri.cli import run_cli  # noqa: E402
from granmri.fields import load_field, make_field  # noqa: E402
from granmri.io import read_experiment, write_experiment  # noqa: E402
from model import load_scene  # noqa: E402


DATASET_SEED = 3  # the dataset's render seed; benchmarks/bench_test_tolerances.py varies it over 0..9


def make_small_dataset(out, seed=DATASET_SEED):
    """The module's dataset (5 scans, 4 slices, 25 mm field of view of a toy erf field) in ``out``."""
    scene = load_scene("open_y066")
    y = np.linspace(0, 40, 81)
    z = np.linspace(0, 34, 35)
    Y, Z = np.meshgrid(y, z)
    f = make_field(y, z, 0.5 * (1 + erf((Y - (20 + 0.3 * Z)) / 1.5)), source="toy")
    make_dataset(f, scene, out, n_scans=5, z_range=(10.0, 12.4), fov_x=25.0, progress=False, seed=seed,
                 npz_dtype="uint16")
    return out


def pipeline_stats(dataset, out):
    """Numbers of an ``analyze_mri.py DATASET -o OUT --compare DATASET/field.nc`` run: located /
    true tracers per scan (smallest, largest), the comparison's RMS and largest zone-centre
    difference (mm), the smallest linked share of a scan pair, D's range.
    docs/test-tolerances.md rows "analyze_mri pipeline ..."."""
    summary = json.loads((out / "summary.json").read_text())
    truth = pd.read_csv(dataset / "truth.csv")
    n_true = truth.groupby("scan").size().to_numpy()  # seeds seen by any slice, caps included
    located = np.asarray(summary["tracers_per_scan"]) / n_true
    fld = load_field(out / "field.nc")
    return dict(summary=summary, located_min=float(located.min()), located_max=float(located.max()),
                rms=summary["comparison"]["rms"], zone_max=summary["comparison"]["zone_center_max_abs_diff"],
                linked=min(p["linked"] / p["n_a"] for p in summary["link_pairs"]),
                D_max=float(np.nanmax(fld["D"].values)), D_min=float(np.nanmin(fld["D"].values)))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_small_dataset(tmp_path_factory.mktemp("mri") / "ds")


def _run(args, capsys=None):
    """analyze_mri.py ``args``: (return code, stdout, stderr), read from pytest's ``capsys``
    or, without it (a benchmark's call), caught by redirecting both streams."""
    if capsys is None:
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            rc = run_cli(analyze_mri.main, args, prog="analyze_mri.py")
        return rc, out.getvalue(), err.getvalue()
    rc = run_cli(analyze_mri.main, args, prog="analyze_mri.py")
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_pipeline_outputs(dataset, tmp_path, capsys):
    out = tmp_path / "res"
    rc, so, se = _run([str(dataset), "-o", str(out), "--compare", str(dataset / "field.nc"), "--no-progress",
                       "--csv"], capsys)
    assert rc == 0, se
    tab = pd.read_csv(out / "field.csv")  # the same field as field.nc, one row per cell
    nc = load_field(out / "field.nc")
    assert len(tab) == nc["D"].size and list(tab.columns) == ["y", "z", "D", "D_sem", "count"]
    np.testing.assert_allclose(tab["D"].to_numpy(), nc["D"].transpose("z", "y").values.ravel(), rtol=1e-5,
                               equal_nan=True)
    assert (tab["count"].to_numpy() == nc["count"].transpose("z", "y").values.ravel()).all()
    for name in ("field.nc", "tracks.csv", "summary.json", "field.png", "profiles.png", "slice_tracks.png",
                 "subpixel.png"):
        assert (out / name).is_file(), name
    assert not list(out.glob(".*.tmp"))  # no half-written files left
    e = pipeline_stats(dataset, out)
    summary = e["summary"]
    assert summary["n_scans"] == 5 and len(summary["tracers_per_scan"]) == 5
    # over dataset seeds 0..9 (docs/test-tolerances.md rows "analyze_mri pipeline ..."):
    # located 0.866 +- 0.010 .. 0.889 +- 0.009, RMS 0.0093 +- 0.0042 (the bar was 0.03), the
    # largest zone-centre difference 0.092 +- 0.079 mm, up to 0.268 (0.161 +- 0.091 before the
    # D_sem and gradient mends of 2026-12-20), linked 0.932 +- 0.005, largest D 1.008 +-
    # 0.003, smallest -0.0072 +- 0.0019; bars at mean -+ 4 sd
    assert e["located_min"] > 0.825 and e["located_max"] < 0.915, e
    assert e["rms"] <= 0.019, e
    assert e["zone_max"] <= 0.33, e
    assert len(summary["zones"]) == 4 and all(z["ok"] for z in summary["zones"])
    assert e["linked"] > 0.915, e
    assert e["D_max"] > 0.992 and e["D_min"] < 0.0003, e
    assert "RMS vs reference" in so


def missing_scan_run(dataset, tmp):
    """The dataset copied into ``tmp``/gap without scan_002 (and its experiment.toml line),
    analysed with ``--compare`` into ``tmp``/o.  Returns (exit status, stderr, summary or
    None).  Also used by benchmarks/bench_test_tolerances.py."""
    import contextlib
    import io

    ds = tmp / "gap"
    shutil.copytree(dataset, ds)
    (ds / "scan_002.npz").unlink()
    exp = read_experiment(ds)
    write_experiment(ds, step_mm=exp.step_mm, x_axis=exp.x_axis, walls_px=exp.walls_px,
                     slice_z_mm=exp.slice_z_mm, scans=[s for s in exp.scans if s != "scan_002.npz"])
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = run_cli(analyze_mri.main, [str(ds), "-o", str(tmp / "o"), "--compare", str(ds / "field.nc"),
                                        "--no-progress"], prog="analyze_mri.py")
    summary = json.loads((tmp / "o" / "summary.json").read_text()) if rc == 0 else None
    return rc, se.getvalue(), summary


def test_pipeline_scan_missing_from_series(dataset, tmp_path):
    """Bar: docs/test-tolerances.md row "analyze_mri pipeline, a scan missing: RMS"."""
    rc, se, summary = missing_scan_run(dataset, tmp_path)
    assert rc == 0, se
    assert summary["frames"] == [0, 1, 3, 4]  # the gap is seen from the file names: a double step
    assert summary["comparison"]["rms"] <= 0.0186  # 0.0079 +- 0.0033 over seeds 0..9 (was 0.04)


@pytest.mark.parametrize("case, expect", [
    ("no_folder", "no such scan series folder"),
    ("no_experiment", "experiment.toml"),
    ("listed_scan_missing", "scan_001.npz"),
    ("step_zero", "step_mm"),
    ("step_missing", "step_mm"),
    ("bad_option", "--dy"),
])
def test_pipeline_bad_input_one_line(dataset, tmp_path, capsys, case, expect):
    ds = tmp_path / "ds"
    args_extra = []
    if case != "no_folder":
        shutil.copytree(dataset, ds)
    toml = ds / "experiment.toml"
    if case == "no_experiment":
        toml.unlink()
    elif case == "listed_scan_missing":
        (ds / "scan_001.npz").unlink()
    elif case in ("step_zero", "step_missing"):
        text = toml.read_text().splitlines()
        text = [("step_mm = 0.0" if case == "step_zero" else "") if ln.startswith("step_mm") else ln for ln in text]
        toml.write_text("\n".join(text) + "\n")
    elif case == "bad_option":
        args_extra = ["--dy", "0"]
    rc, so, se = _run([str(ds), "-o", str(tmp_path / "o"), "--no-progress", *args_extra], capsys)
    assert rc == 2
    lines = [ln for ln in se.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("analyze_mri.py: error:"), se
    assert expect in lines[0], lines[0]
    assert "Traceback" not in se


def test_pipeline_blank_dataset(dataset, tmp_path, capsys):
    from granmri.io import Scan, read_scan, write_scan

    ds = tmp_path / "blank"
    shutil.copytree(dataset, ds)
    for f in sorted(ds.glob("scan_*.npz")):
        s = read_scan(f)
        write_scan(Scan(np.zeros_like(s.data), s.pixel_size, s.slice_z, s.slice_thickness), f, format="npz")
    rc, so, se = _run([str(ds), "-o", str(tmp_path / "o"), "--no-progress"], capsys)
    assert rc == 2 and "no tracers" in se


REFERENCE = ROOT / "data_synthetic" / "reference" / "mri_open_y066"


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    """The committed reference series analysed once (output folder), shared by two tests."""
    out = tmp_path_factory.mktemp("ref") / "ref"
    rc = run_cli(analyze_mri.main, [str(REFERENCE), "-o", str(out), "--compare", str(REFERENCE / "field.nc"),
                                    "--no-progress"], prog="analyze_mri.py")
    assert rc == 0
    return out


@pytest.mark.skipif(not (REFERENCE / "experiment.toml").is_file(), reason="reference dataset not present")
def test_reference_dataset_matches_its_model_field(reference_run):
    """The issue's bar: D(y,z) of the committed reference dataset within RMS 0.03 of the
    model field it was rendered from, the zone centre within 0.3 mm at every height."""
    cmp = json.loads((reference_run / "summary.json").read_text())["comparison"]
    assert cmp["rms"] <= 0.03 and cmp["n_cells"] > 500
    assert cmp["zone_center_max_abs_diff"] <= 0.3
    assert len(cmp["zone_center_diff"]) >= 0.9 * len(read_experiment(REFERENCE).slice_z_mm)


# --- ParaVision studies (issue 11 items 1-3, 6) ---------------------------------------------------

@pytest.fixture(scope="module")
def study(dataset, tmp_path_factory):
    """The 5-scan dataset written as a ParaVision study: localizer = scan 1, the scans 2, 3,
    5, 6, 7, and scan 4 of another geometry (11 -> here 4 slices, 2 x 2 binned pixels)."""
    from data_synthetic.study import write_reference_study

    return write_reference_study(dataset, tmp_path_factory.mktemp("pv") / "study", other_after=2)


def _summary(out):
    return json.loads((out / "summary.json").read_text())


def study_args(study, dataset, out, exp):
    """analyze_mri.py's arguments for the study of ``dataset`` (the ``study`` fixture's
    write_reference_study), compared with the dataset's field, into ``out``, writing the
    experiment ``exp``.  Also used by benchmarks/bench_test_tolerances.py."""
    return [str(study.path), "--step", "2.5", "--bottom", f"{study.bottom_mm}", "-o", str(out),
            "--compare", str(dataset / "field.nc"), "--write-experiment", str(exp), "--no-progress"]


def test_study_end_to_end_and_written_experiment(study, dataset, tmp_path, capsys):
    """STUDY --step --bottom: the image scans of one geometry in acquisition order, the
    localizer and the scan of another geometry skipped and named, heights in the cell
    frame; --write-experiment gives an experiment.toml whose series run gives the same
    field (catches wrong scans, frames or heights in it).  Bar of the RMS:
    docs/test-tolerances.md row "analyze_mri pipeline, the study: RMS"."""
    out, exp = tmp_path / "o", tmp_path / "exp" / "experiment.toml"
    rc, so, se = _run(study_args(study, dataset, out, exp), capsys)
    assert rc == 0, se
    s = _summary(out)
    assert s["study"]["scans"] == [2, 3, 5, 6, 7] and s["frames"] == [0, 1, 2, 3, 4]
    reasons = {d["scan"]: d["reason"] for d in s["study"]["skipped"]}
    assert reasons[1] == "localizer" and reasons[4].startswith("another geometry than scan 2 (matrix, pixel size")
    assert "skipped scans 1 (localizer), 4 (another geometry" in so
    fld = load_field(out / "field.nc")
    assert np.allclose(fld["z"].values, read_experiment(dataset).slice_z_mm, atol=1e-9)  # 10.0 ... 12.4 mm
    assert s["comparison"]["rms"] <= 0.03 and s["warnings"] == []
    e = read_experiment(exp)
    assert e.step_mm == 2.5 and e.frames == (0, 1, 2, 3, 4) and [Path(n).name for n in e.scans] == ["2", "3", "5", "6",
                                                                                                  "7"]
    rc, so, se = _run([str(exp.parent), "-o", str(tmp_path / "o2"), "--no-progress"], capsys)
    assert rc == 0, se
    f2 = load_field(tmp_path / "o2" / "field.nc")
    assert np.allclose(f2["D"].values, fld["D"].values, equal_nan=True, atol=1e-12)


def test_study_list(study, capsys):
    rc, so, se = _run(["--list", str(study.path)], capsys)
    assert rc == 0, se
    lines = so.splitlines()
    assert len(lines) == 1 + 7
    assert lines[1].split()[:3] == ["1", "localizer", "-"] and "1_Tripilot" in lines[1]
    assert lines[2].split()[:4] == ["2", "image", "stack", "0"] and "FLASH_tracers_20sl" in lines[2]
    assert lines[4].split()[:4] == ["4", "image", "stack", "1"] and "FLASH_overview_11sl" in lines[4]


@pytest.mark.parametrize("case, expect", [
    ("no_step", "needs --step MM"),
    ("wrong_sign", "the step's sign is wrong: the tracers that move go +2."),
    ("wrong_axis", "use --x-axis cols"),
    ("no_localizer", "--bottom MM"),
    ("bad_scans", "--scans lists scan(s) [99]"),
    ("series_with_step", "--step: option(s) of a ParaVision study"),
])
def test_study_bad_input_one_line(study, dataset, tmp_path, capsys, case, expect):
    path, b = study.path, ["--bottom", f"{study.bottom_mm}"]
    args = {"no_step": b, "wrong_sign": ["--step", "-2.5", *b], "wrong_axis": ["--step", "2.5", "--x-axis", "rows", *b],
            "no_localizer": ["--step", "2.5"], "bad_scans": ["--step", "2.5", "--scans", "2-3,99", *b],
            "series_with_step": ["--step", "2.5"]}[case]
    if case == "no_localizer":
        path = tmp_path / "st"
        shutil.copytree(study.path, path)
        shutil.rmtree(path / "1")
    if case == "series_with_step":
        path = dataset
    rc, so, se = _run([str(path), *args, "-o", str(tmp_path / "o"), "--no-progress"], capsys)
    assert rc == 2
    lines = [ln for ln in se.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("analyze_mri.py: error:"), se
    assert expect in lines[0], lines[0]


def test_warnings_on_stderr_errors_with_strict(dataset, tmp_path, capsys):
    """--dy 50 (one cell across): a warning on stderr and in summary.json, exit 0; with
    --strict an error naming the check."""
    rc, so, se = _run([str(dataset), "-o", str(tmp_path / "o"), "--dy", "50", "--no-progress"], capsys)
    assert rc == 0, se
    assert "analyze_mri.py: warning: only 1 cells across the cell" in se
    assert any(w.startswith("only 1 cells across") for w in _summary(tmp_path / "o")["warnings"])
    rc, so, se = _run([str(dataset), "-o", str(tmp_path / "o2"), "--dy", "50", "--strict", "--no-progress"], capsys)
    assert rc == 2 and "check(s) failed (strict): only 1 cells across" in se


LOCALIZER_SEED = 5  # the dataset seed of the test below; the benchmark varies it over 0..9


def localizer_bottom(tmp, seed):
    """analyze_mri.py on a reference study (toy erf field, 2 scans, render ``seed``) written
    into ``tmp`` without --bottom: (the summary's bottom dict, the true bottom in mm, the
    return code, stderr).  Also used by benchmarks/bench_test_tolerances.py."""
    from data_synthetic.mri import make_dataset
    from data_synthetic.study import write_reference_study

    tmp = Path(tmp)
    y = np.linspace(0, 40, 81)
    z = np.linspace(0, 34, 35)
    Y, Z = np.meshgrid(y, z)
    f = make_field(y, z, 0.5 * (1 + erf((Y - 20) / 1.5)), source="toy")
    make_dataset(f, load_scene("open_y066"), tmp / "ds", n_scans=2, z_range=(0.4, 2.0), fov_x=25.0, seed=seed)
    st = write_reference_study(tmp / "ds", tmp / "study", other_after=0)
    rc, _, err = _run([str(st.path), "--step", "2.5", "-o", str(tmp / "o"), "--no-progress"])
    return _summary(tmp / "o")["study"]["bottom"] if rc == 0 else None, st.bottom_mm, rc, err


def test_bottom_from_the_localizer(tmp_path):
    """Without --bottom the cell bottom comes from the study's TriPilot localizer, with its
    uncertainty, in summary.json; it agrees with the true one.  docs/test-tolerances.md rows
    "localizer bottom through analyze_mri ..." (seeds 0..9): sd 0.203 +- 0.024 mm, pull
    (bottom - true) / sd -0.53 +- 0.40, so the quoted sd is about 2.5 times the bottom's
    seed-to-seed spread (cautious, not confident); bars at the 4-sigma bounds (were 0.05-0.6 mm
    and 4 sd, not derived)."""
    b, true, rc, se = localizer_bottom(tmp_path, LOCALIZER_SEED)
    assert rc == 0, se
    assert b["source"] == "localizer scan 1 (1_Tripilot)" and b["frames"] == [0, 1]  # the two vertical planes
    assert 0.11 < b["sd_mm"] < 0.297 and abs(b["bottom_mm"] - true) <= 2.13 * b["sd_mm"]
    assert "cell bottom from localizer scan 1:" in se


@pytest.mark.skipif(not (REFERENCE / "experiment.toml").is_file(), reason="reference dataset not present")
def test_reference_as_study_matches_the_series(reference_run, tmp_path, capsys):
    """Issue 11 item 6: the reference dataset written as a ParaVision study (int16 with
    per-frame slope, scanner offsets, a localizer and a scan of another geometry) and
    analysed with --step 2.5 --bottom B only gives the npz series' field: the two measured
    fields within RMS 0.006 of each other (measured 0.0043 over 739 cells, 0.0044 before the
    bottom row's reach of 2026-12-20, from the int16 rounding and the walls
    estimated from the tracers; the study's field shifted by 0.05 mm in y gives 0.0078, by
    0.1 mm 0.0118, so a geometry error of a few hundredths of a mm fails), and their RMS
    from the model field within 0.003 of each other (measured 0.0087 vs 0.0062 with the
    model averaged over the part of each cell tracer centres reach; before 2026-12-20
    0.0120 vs 0.0095 over whole cells; 0.0156 vs 0.0136 with the model at the cell
    centres; data_synthetic/reference/README.md)."""
    from data_synthetic.study import write_reference_study
    from granmri.compare import compare_fields

    st = write_reference_study(REFERENCE, tmp_path / "study")
    model = load_field(REFERENCE / "field.nc")
    rc, so, se = _run([str(st.path), "--step", "2.5", "--bottom", f"{st.bottom_mm}", "-o", str(tmp_path / "s"),
                       "--no-progress"], capsys)
    assert rc == 0, se
    a = compare_fields(load_field(tmp_path / "s" / "field.nc"), model)
    b = compare_fields(load_field(reference_run / "field.nc"), model)
    assert a["n_cells"] > 700 and abs(a["rms"] - b["rms"]) <= 0.003, (a["rms"], b["rms"])
    same = compare_fields(load_field(tmp_path / "s" / "field.nc"), load_field(reference_run / "field.nc"))
    assert same["n_cells"] > 600 and same["rms"] <= 0.006, same


def test_scanner_heights_in_a_series_refused(dataset, tmp_path, capsys):
    """An experiment.toml that lists a study's scans without slice_z_mm: the heights are the
    scanner's (-10.0 ... -7.6 mm here), an error naming slice_z_mm and --bottom (the issue:
    "RMS null over 0 cells" with exit 0)."""
    from data_synthetic.study import write_reference_study
    from granmri.io import write_experiment

    st = write_reference_study(dataset, tmp_path / "st", bottom_mm=-20.0, other_after=0)
    write_experiment(tmp_path, step_mm=2.5, scans=[str(st.path / n) for n in ("2", "3", "4")])
    rc, so, se = _run([str(tmp_path), "-o", str(tmp_path / "o"), "--no-progress"], capsys)
    assert rc == 2 and "below the cell bottom (z = 0): they are scanner coordinates" in se and "slice_z_mm" in se
