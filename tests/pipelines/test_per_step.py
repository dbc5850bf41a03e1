"""make_synthetic.py --transient K and analyze_mri.py --per-step end to end on a thin slab, and
their bad input (one line, exit status 2)."""

import json
import sys

import numpy as np
import pytest

from granmri.cli import run_cli
from granmri.fields import load_field, make_field, save_field
from granmri.profiles import erf_step
from tests.pipelines.programs import ROOT

sys.path.insert(0, str(ROOT / "pipelines"))

import analyze_mri  # noqa: E402
import make_synthetic  # noqa: E402


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from model import load_scene

    scene = load_scene("open_y066")
    y = np.linspace(0, scene.width, 161)
    z = np.linspace(0, scene.height, 69)
    base = tmp_path_factory.mktemp("per_step")
    f = base / "erf.nc"
    save_field(make_field(y, z, erf_step(y[None, :], (20 + 0.3 * z)[:, None], 1.0), source="erf", scene=scene), f)
    s = base / "start.nc"
    save_field(make_field(y, z, erf_step(y[None, :], (24 + 0.3 * z)[:, None], 1.0), source="erf 4 mm off",
                          scene=scene), s)
    out = base / "ds"
    rc = run_cli(make_synthetic.main, ["open_y066", "--mri", "--field", str(f), "--transient", "3",
                                       "--transient-start", str(s), "--scans", "12", "--z-range", "10", "12.4",
                                       "--fov-x", "25", "--seed", "4", "-o", str(out)], prog="make_synthetic.py")
    assert rc == 0
    return out


def test_transient_dataset_and_per_step_analysis(dataset, tmp_path, capsys):
    truth = load_field(dataset / "field.nc")
    assert truth["D_step"].shape[0] == 11  # the truth of every step travels with the dataset
    np.testing.assert_allclose(truth["D"].values, truth["D_step"].values.mean(axis=0))
    out = tmp_path / "res"
    rc = run_cli(analyze_mri.main, [str(dataset), "-o", str(out), "--per-step", "--no-progress"],
                 prog="analyze_mri.py")
    assert rc == 0, capsys.readouterr().err
    for name in ("field.nc", "zones_per_step.csv", "zone_steps.png", "field_steps.png", "field.png"):
        assert (out / name).is_file(), name
    fld = load_field(out / "field.nc")
    assert fld["D_step"].shape[0] == 11 and fld["D"].dims == ("z", "y")
    s = json.loads((out / "summary.json").read_text())
    st = s["per_step"]["stationarity"]
    assert abs(st["end"] - 3) <= 1 and st["alpha"] == 0.05
    assert abs(np.mean(st["center_shift_mm"]) - 4.0) < 0.5


@pytest.mark.parametrize("args, expect", [
    (["--mri", "--transient", "9", "--scans", "10"], "--transient must be"),
    (["--excavation", "--transient", "2"], "give --mri"),
    (["--mri", "--transient-start", "x.nc"], "needs --transient"),
    (["--mri", "--transient", "2", "--transient-widen", "0"], "--transient-widen"),
])
def test_make_synthetic_transient_bad_input(dataset, tmp_path, capsys, args, expect):
    rc = run_cli(make_synthetic.main, ["open_y066", "--field", str(dataset / "field.nc"), *args, "-o",
                                       str(tmp_path / "o")], prog="make_synthetic.py")
    err = capsys.readouterr().err
    assert rc == 2 and expect in err and len(err.strip().splitlines()) == 1, err
