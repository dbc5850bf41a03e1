"""pipelines/analyze_mri.py end to end on a small synthetic dataset, and its bad input."""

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


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    scene = load_scene("open_y066")
    y = np.linspace(0, 40, 81)
    z = np.linspace(0, 34, 35)
    Y, Z = np.meshgrid(y, z)
    f = make_field(y, z, 0.5 * (1 + erf((Y - (20 + 0.3 * Z)) / 1.5)), source="toy")
    out = tmp_path_factory.mktemp("mri") / "ds"
    make_dataset(f, scene, out, n_scans=5, z_range=(10.0, 12.4), fov_x=25.0, progress=False, seed=3,
                 npz_dtype="uint16")
    return out


def _run(args, capsys):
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
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_scans"] == 5 and len(summary["tracers_per_scan"]) == 5
    truth = pd.read_csv(dataset / "truth.csv")
    n_true = truth.groupby("scan").size().to_numpy()  # seeds seen by any slice, caps included
    located = np.asarray(summary["tracers_per_scan"])
    assert np.all(located > 0.8 * n_true) and np.all(located < 1.02 * n_true), (located, n_true)
    assert summary["comparison"]["rms"] <= 0.03
    assert summary["comparison"]["zone_center_max_abs_diff"] <= 0.3
    assert len(summary["zones"]) == 4 and all(z["ok"] for z in summary["zones"])
    assert all(p["linked"] > 0.9 * p["n_a"] for p in summary["link_pairs"])
    fld = load_field(out / "field.nc")
    assert np.nanmax(fld["D"].values) > 0.95 and np.nanmin(fld["D"].values) < 0.05
    assert "RMS vs reference" in so


def test_pipeline_scan_missing_from_series(dataset, tmp_path, capsys):
    ds = tmp_path / "gap"
    shutil.copytree(dataset, ds)
    (ds / "scan_002.npz").unlink()
    exp = read_experiment(ds)
    write_experiment(ds, step_mm=exp.step_mm, x_axis=exp.x_axis, walls_px=exp.walls_px,
                     slice_z_mm=exp.slice_z_mm, scans=[s for s in exp.scans if s != "scan_002.npz"])
    rc, so, se = _run([str(ds), "-o", str(tmp_path / "o"), "--compare", str(ds / "field.nc"), "--no-progress"],
                      capsys)
    assert rc == 0, se
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["frames"] == [0, 1, 3, 4]  # the gap is seen from the file names: a double step
    assert summary["comparison"]["rms"] <= 0.04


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


@pytest.mark.skipif(not (REFERENCE / "experiment.toml").is_file(), reason="reference dataset not present")
def test_reference_dataset_matches_its_model_field(tmp_path, capsys):
    """The issue's bar: D(y,z) of the committed reference dataset within RMS 0.03 of the
    model field it was rendered from, the zone centre within 0.3 mm at every height."""
    rc, so, se = _run([str(REFERENCE), "-o", str(tmp_path / "ref"), "--compare", str(REFERENCE / "field.nc"),
                       "--no-progress"], capsys)
    assert rc == 0, se
    cmp = json.loads((tmp_path / "ref" / "summary.json").read_text())["comparison"]
    assert cmp["rms"] <= 0.03 and cmp["n_cells"] > 500
    assert cmp["zone_center_max_abs_diff"] <= 0.3
    assert len(cmp["zone_center_diff"]) >= 0.9 * len(read_experiment(REFERENCE).slice_z_mm)
