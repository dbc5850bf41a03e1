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


def test_compact_field_keeps_the_reach_and_the_zone_fits(make_synthetic):
    """The part of each cell tracer centres reach and the per-profile zone fits survive
    compact_field: the measured cells' values exactly, an added cell its whole extent
    (it has no data), an added profile NaN / 0; the per-tracer points are dropped."""
    from granmri.fields import add_reach, cell_edges, cell_reach, make_field, validate_field
    from granmri.profiles import POINT_VARS, ZONE_VARS, stored_zones
    from model import load_scene

    scene = load_scene("open_y066")
    r = 0.5 * 1.5                                           # tracers 1.5 mm across
    y = np.arange(0.25, scene.width, 0.5)
    z = 1.16 + 0.8 * np.arange(20)                          # slices 1.16 .. 16.36 mm only
    D = np.random.default_rng(1).uniform(0, 1, (z.size, y.size))
    m = add_reach(make_field(y, z, D, np.full(D.shape, 0.01), scene={}), y=(r, scene.width - r), z=(1.0, 10.0))
    rng = np.random.default_rng(2)
    for var in ZONE_VARS:
        m[var] = (("z",), rng.integers(0, 9, z.size) if var in ("zone_n", "zone_ok", "zone_resolved")
                  else rng.uniform(0, 10, z.size))
    m["point_y"] = (("point",), np.arange(5.0))
    m.attrs["zone_along"] = "y"
    f = make_synthetic.compact_field(m, scene)
    validate_field(f)
    assert not any(v in f for v in POINT_VARS)
    i0 = int(np.argmin(np.abs(f["z"].values - z[0])))
    assert i0 > 0 and np.allclose(f["z"].values[i0:i0 + z.size], z)
    for c, n in (("y", y.size), ("z", z.size)):
        j = i0 if c == "z" else 0
        lo, hi, _ = cell_reach(f, c)
        lo_m, hi_m, _ = cell_reach(m, c)
        assert np.array_equal(lo[j:j + n], lo_m) and np.array_equal(hi[j:j + n], hi_m)
        e = cell_edges(f[c].values)
        out = np.r_[0:j, j + n:f[c].size]
        assert np.allclose(lo[out], e[:-1][out]) and np.allclose(hi[out], e[1:][out])
    assert hi_m[-1] == lo_m[-1] < 16.36 and hi_m[0] - lo_m[0] < 0.8   # the reach clips (1 <= z <= 10 mm)
    zm, zf = stored_zones(m), stored_zones(f)
    rows = zf.iloc[i0:i0 + z.size].reset_index(drop=True)
    for col in ("center", "center_err", "width", "width_err", "chi2"):
        assert f[ZONE_VARS[("center", "center_err", "width", "width_err", "n", "chi2").index(col)]].dtype == np.float32
        assert np.allclose(rows[col], zm[col].astype(np.float32)) and zf[col].drop(range(i0, i0 + z.size)).isna().all()
    for col in ("n", "ok", "resolved"):
        assert np.array_equal(rows[col], zm[col]) and not zf[col].drop(range(i0, i0 + z.size)).any()
