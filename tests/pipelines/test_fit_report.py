"""pipelines/fit_report.py: experiment beside model, end to end and bad input."""

import json
import shutil

import pytest

from tests.pipelines.programs import ROOT, run_program


def run(*args):
    return run_program("fit_report.py", *args, timeout=600)


@pytest.fixture(scope="module")
def model_run(tmp_path_factory):
    """The model of split_glass run once (coarse mesh), compared with itself."""
    out = tmp_path_factory.mktemp("fit")
    data = out / "data"   # the reference field, with a series-style meta.json: truth made at mesh scale 1
    data.mkdir()
    shutil.copy(ROOT / "data_synthetic" / "reference" / "mri_open_y066" / "field.nc", data / "field.nc")
    (data / "meta.json").write_text(json.dumps({"truth": {"scale": 1.0}}))
    r = run(data / "field.nc", "split_glass", "-o", out / "a", "-n", "16", "--scale", "3")  # 16: the checks need no converged field
    assert r.returncode == 0, r.stderr
    return out, r


def test_truth_at_another_mesh_scale_is_warned(model_run):
    """The ensemble runs at --scale 3, the field's truth was made at 1: one warning line
    naming both, and the run still succeeds."""
    _, r = model_run
    (w,) = [line for line in r.stderr.splitlines() if "warning" in line]
    assert w.startswith("fit_report.py: warning: field.nc: ") and "scale 1.0" in w and "--scale uses 3.0" in w


def test_report_files_and_self_comparison(model_run):
    out, r = model_run
    a = out / "a"
    for f in ("comparison.png", "summary.md", "summary.png", "band.png", "report.json", "model_field.nc"):
        assert (a / f).stat().st_size > 0
    # the model field compared with itself: no difference at all
    r2 = run(a / "model_field.nc", "split_glass", "-o", out / "b", "--model", a / "model_field.nc")
    assert r2.returncode == 0, r2.stderr
    rep = json.loads((out / "b" / "report.json").read_text())
    assert rep["comparison"]["rms"] == 0.0
    assert rep["comparison"]["zone_center_max_abs_diff"] == 0.0
    # the narrow band of a single-material split cell is vertical from the split to the top
    assert rep["narrow_band"]["end"] == [20.0, 34.0]


def test_open_y066_reference_differs_from_a_glass_cell(model_run):
    out, _ = model_run
    rep = json.loads((out / "a" / "report.json").read_text())
    # the layered open_y066 field is not a pure-glass split cell: its zone sits far off the split
    assert rep["comparison"]["zone_center_max_abs_diff"] > 2.0


def test_bad_input(tmp_path):
    out = tmp_path / "out"
    r = run(tmp_path / "nope.nc", "split_glass", "-o", out)
    assert r.returncode == 2 and "nope.nc" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    bad = tmp_path / "bad.nc"
    bad.write_text("not netcdf")
    r = run(bad, "split_glass", "-o", out)
    assert r.returncode == 2 and "bad.nc" in r.stderr and "Traceback" not in r.stderr
    r = run(bad, "split_glass", "-o", out, "-n", "0")
    assert r.returncode == 2 and "-n" in r.stderr
    assert not out.exists()  # refused before the output folder is made
