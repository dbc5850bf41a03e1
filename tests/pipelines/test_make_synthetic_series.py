"""make_synthetic.py --series: its options are checked while parsing (the series itself is
tested on the committed data, tests/data_synthetic/test_series.py)."""

import importlib
import re

import numpy as np
import pytest

from granmri.cli import InputError
from tests.pipelines.programs import ROOT

BAD = [
    (["closed_h10", "--series"], "give no SCENE"),
    (["--series", "--only", "closed_h99_*"], "matches no experiment"),
    (["--series", "--seed", "3"], "--seed does not apply"),
    (["--series", "--scans", "4"], "--scans does not apply"),
    (["--series", "--scale", "0"], "--scale"),
    (["--series", "--surrogate-n", "10"], "multiple of 20"),
    (["closed_h10", "--mri", "--only", "x"], "--only applies to --series only"),
    (["closed_h10", "--mri", "--surrogate"], "--series only"),
]


@pytest.fixture()
def make_synthetic(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "pipelines"))
    return importlib.import_module("make_synthetic")


@pytest.mark.parametrize("args, what", BAD)
def test_series_options_refused_while_parsing(tmp_path, make_synthetic, args, what):
    with pytest.raises(InputError, match=re.escape(what)):
        make_synthetic.parse([*args, "-o", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()


def test_only_picks_experiments_by_pattern(tmp_path, make_synthetic):
    args = make_synthetic.parse(["--series", "--only", "*_mri,open_y066_excavation", "-o", str(tmp_path / "s")])
    names = [e["name"] for e in args.plan]
    assert len(names) == 10 and "open_y066_excavation" in names and all(
        n.endswith("_mri") for n in names if n != "open_y066_excavation")
    assert args.realizations == make_synthetic.SERIES_REALIZATIONS and args.scale == make_synthetic.SERIES_SCALE


def test_compact_field_spans_the_cell_and_keeps_the_data(make_synthetic):
    from granmri.compare import check_field_scene
    from granmri.fields import make_field
    from model import load_scene

    scene = load_scene("closed_h10")                       # 45 x 40 mm
    y = np.arange(0.25, 45, 0.5)
    z = 1.16 + 0.5 * np.arange(60)                          # layers 1.16 .. 30.66 mm only
    D = np.random.default_rng(0).uniform(0, 1, (z.size, y.size))
    f = make_synthetic.compact_field(make_field(y, z, D, np.full(D.shape, 0.01), scene={}), scene)
    check_field_scene(f, scene)
    assert f["D"].dtype == np.float32 and set(f.data_vars) == {"D", "D_sem", "count"}
    inner = f["D"].sel(z=slice(1.0, 31.0)).values
    assert np.allclose(inner, D.astype(np.float32)) and np.isnan(f["D"].sel(z=slice(31.0, None)).values).all()
    assert f["z"].values.min() <= 0.5 + 1e-6 and f["z"].values.max() >= 39.5 - 1e-6
