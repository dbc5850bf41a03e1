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


def make_transient_dataset(base, seed=4):
    """make_synthetic.py --transient 3 on open_y066 in ``base``/ds (12 scans of 4 slices, a
    zone 4 mm off at the start relaxing to y = 20 + 0.3 z), render seed ``seed``."""
    from model import load_scene

    scene = load_scene("open_y066")
    y = np.linspace(0, scene.width, 161)
    z = np.linspace(0, scene.height, 69)
    f = base / "erf.nc"
    save_field(make_field(y, z, erf_step(y[None, :], (20 + 0.3 * z)[:, None], 1.0), source="erf", scene=scene), f)
    s = base / "start.nc"
    save_field(make_field(y, z, erf_step(y[None, :], (24 + 0.3 * z)[:, None], 1.0), source="erf 4 mm off",
                          scene=scene), s)
    out = base / "ds"
    rc = run_cli(make_synthetic.main, ["open_y066", "--mri", "--field", str(f), "--transient", "3",
                                       "--transient-start", str(s), "--scans", "12", "--z-range", "10", "12.4",
                                       "--fov-x", "25", "--seed", str(seed), "-o", str(out)], prog="make_synthetic.py")
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_transient_dataset(tmp_path_factory.mktemp("per_step"))


def per_step_stats(out):
    """The stationarity decision of an ``analyze_mri.py --per-step`` run into ``out``: the
    summary's block, its ``end`` (step) and ``shift`` the mean centre shift (mm).  Also used
    by benchmarks/bench_test_tolerances.py."""
    st = json.loads((out / "summary.json").read_text())["per_step"]["stationarity"]
    return st, dict(end=st["end"], shift=float(np.mean(st["center_shift_mm"])))


def test_transient_dataset_and_per_step_analysis(dataset, tmp_path, capsys):
    """Bars: docs/test-tolerances.md rows "per-step pipeline ..."."""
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
    st, e = per_step_stats(out)
    assert e["end"] == 3 and st["alpha"] == 0.05  # was 3 +- 1 step
    assert abs(e["shift"] - 4.0) < 0.41  # was 0.5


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
