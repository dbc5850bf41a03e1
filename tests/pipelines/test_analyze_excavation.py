"""pipelines/analyze_excavation.py and make_synthetic.py --excavation end to end: a
20-layer synthetic dataset (small photos) analysed within the issue's tolerances, the
outputs present and well formed, bad input answered with one line and exit status 2."""

import json
import sys

import numpy as np
import pandas as pd
import pytest

from data_synthetic.excavation import Camera, demo_field, make_dataset
from granmri.cli import run_cli
from granmri.fields import FieldDifference, field_rms_difference, load_field, save_field
from model import load_scene
from tests.pipelines.programs import ROOT

sys.path.insert(0, str(ROOT / "pipelines"))
import analyze_excavation  # noqa: E402


DATASET_SEED = 7  # the dataset's render seed; benchmarks/bench_test_tolerances.py varies it over 0..9


def make_closed_dataset(out, seed=DATASET_SEED):
    """closed_h10's 20-layer dataset of 720 x 480 photos in ``out``: the make_dataset summary line."""
    scene = load_scene("closed_h10")
    return make_dataset(demo_field(scene), scene, out, seed=seed, n_layers=20, camera=Camera(image_size=(720, 480)),
                        progress=False)


def excavation_pipeline_stats(out, res):
    """Numbers of an ``analyze_excavation.py`` run on the dataset ``out`` written to ``res``:
    field RMS against the truth and its cells, |x0 - 30| (mm), the largest marker RMS and
    error (mm), the two-zone layers and the largest |mean of their two centres - W/2| (mm).
    docs/test-tolerances.md rows "analyze_excavation pipeline ..."."""
    f = load_field(res / "field.nc")
    fd = field_rms_difference(f, load_field(out / "truth" / "field.nc"))
    summ = json.loads((res / "summary.json").read_text())
    two = [L for L in summ["layers"] if [z["part"] for z in L["zones"]] == ["left", "right"]
           and all(z["ok"] for z in L["zones"])]
    sym = [abs((L["zones"][0]["center"] + L["zones"][1]["center"]) / 2 - 22.5) for L in two]
    return dict(field=f, summary=summ, rms=fd.rms, n=fd.n_cells, x0=abs(summ["x0_mm"] - 30.0),
                marker_rms=max(L["marker_rms_mm"] for L in summ["layers"]),
                marker_max=max(L["marker_max_mm"] for L in summ["layers"]), two=len(two),
                sym=max(sym) if sym else float("nan"))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("exc") / "closed"
    return out, make_closed_dataset(out)


def test_dataset_layout(dataset):
    out, info = dataset
    assert info.startswith("20 layers")
    layers = pd.read_csv(out / "layers.csv")
    assert list(layers.columns) == ["photo", "z_mm", "S_mm"]
    assert len(layers) == 20 and (np.diff(layers["z_mm"]) <= -1.0 + 1e-9).all()
    assert 50 <= layers["S_mm"].iloc[0] <= 60
    for n in layers["photo"]:
        assert (out / "photos" / n).read_bytes()[:2] == b"\xff\xd8"  # JPEG
    b = pd.read_csv(out / "truth" / "boundaries.csv")
    assert set(b["photo"]) == set(layers["photo"])
    f = load_field(out / "truth" / "field.nc")
    for _, lay in layers.iloc[::5].iterrows():
        t = b[b["photo"] == lay["photo"]]
        D = f["D"].interp(z=lay["z_mm"], y=t["y_mm"].clip(f.y.values[0], f.y.values[-1])).values
        np.testing.assert_allclose(t["D"], D, atol=2e-6)  # CSV keeps 6 digits
    params = json.loads((out / "truth" / "params.json").read_text())
    assert params["seed"] == DATASET_SEED and params["camera"]["jpeg_quality"] == 85
    assert (out / "preview.png").stat().st_size > 10000


def test_read_truth_gives_back_what_was_rendered(dataset):
    from data_synthetic.excavation import ExcavationTruth, read_truth, render_layers

    out, _ = dataset
    scene = load_scene("closed_h10")
    rendered = render_layers(demo_field(scene), scene, seed=DATASET_SEED, n_layers=20,
                             camera=Camera(image_size=(720, 480)))  # as the fixture made it
    layers, truth = rendered.layers, rendered.truth
    back = read_truth(out)
    assert isinstance(back, ExcavationTruth) and isinstance(truth, ExcavationTruth)
    assert back.rig == truth.rig
    assert back.x0 == truth.x0 and back.S == truth.S == layers["S_mm"].iloc[0]
    assert field_rms_difference(back.field, truth.field) == FieldDifference(0.0, truth.field["D"].size)
    for key in ("boundaries", "markers", "poses"):
        assert list(getattr(back, key).columns) == list(getattr(truth, key).columns)
        assert len(getattr(back, key)) == len(getattr(truth, key))
    # the CSV files keep 6 significant digits
    np.testing.assert_allclose(back.markers["u_px"], truth.markers["u_px"], rtol=1e-5)


def test_analyze_pipeline(dataset, tmp_path, capsys):
    out, _ = dataset
    res = tmp_path / "res"
    rc = run_cli(analyze_excavation.main, [str(out / "photos"), str(out / "layers.csv"), "-o", str(res),
                                           "--truth", str(out / "truth" / "field.nc"), "-q"])
    assert rc == 0, capsys.readouterr().err
    e = excavation_pipeline_stats(out, res)
    f, summ = e["field"], e["summary"]
    # over dataset seeds 0..9 (docs/test-tolerances.md rows "analyze_excavation pipeline ..."): RMS
    # 0.0082 +- 0.0009 over 5541 +- 220 cells, |x0 - 30| 0.054 +- 0.010 mm, marker RMS 0.0808 +-
    # 0.0022 and max 0.135 +- 0.014 mm, centre symmetry 0.15 +- 0.11 mm; bars mean -+ 4 sd (they
    # were 0.03 / 2000, 0.3, 0.1, 0.2 and 1.0)
    assert e["rms"] < 0.0116 and e["n"] > 4660, e  # 4-sigma bound 0.01165 (was 0.0117)
    assert f.z.values[0] == pytest.approx(pd.read_csv(out / "layers.csv")["z_mm"].min())
    assert summ["truth"]["field_rms"] == pytest.approx(e["rms"])
    assert e["x0"] < 0.0929, e  # 4-sigma bound 0.09299 (was 0.093)
    assert len(summ["layers"]) == 20
    # 720 px photos: 0.25 mm per pixel, so 0.1 mm is 0.4 px (12 MP photos: benchmark)
    assert e["marker_rms"] < 0.0897 and e["marker_max"] < 0.19, e  # 4-sigma bound 0.08977 (was 0.09)
    # a layer below the arched band's apex has two zone centres, symmetric about W/2
    assert e["two"] > 0 and e["sym"] < 0.592, e  # 4-sigma bound 0.5928 (was 0.6)
    p = pd.read_csv(res / "profiles" / "layer_01.csv")
    assert list(p.columns) == ["y", "x_b", "x_b_err", "D", "D_err", "valid_frac", "flag"]
    for fig in ("montage.png", "field.png", "profiles.png"):
        assert (res / fig).stat().st_size > 20000
    assert "RMS" in capsys.readouterr().out


@pytest.mark.parametrize("opt, value", [("--res", "0"), ("--dy", "-0.5"), ("--dz", "inf")])
def test_bad_grid_option_one_line(tmp_path, capsys, opt, value):
    rc = run_cli(analyze_excavation.main, [str(tmp_path), str(tmp_path / "layers.csv"), "-o", str(tmp_path / "o"),
                                           opt, value], prog="analyze_excavation.py")
    assert rc == 2
    assert capsys.readouterr().err == (f"analyze_excavation.py: error: {opt} must be a positive number of mm, "
                                       f"got {float(value)}\n")
    assert not (tmp_path / "o").exists()


class _Result:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def _run(args, capsys):
    """The program in this process (run_cli, as its __main__ does; a program start costs 1-2 s
    CPU of imports; test_shell_behaviour.py runs every program's bad options as processes)."""
    rc = run_cli(analyze_excavation.main, [str(a) for a in args], prog="analyze_excavation.py")
    out = capsys.readouterr()
    return _Result(rc, out.out, out.err)


def test_bad_input_one_line(dataset, tmp_path, capsys):
    out, _ = dataset
    lay = pd.read_csv(out / "layers.csv")
    bad = tmp_path / "missing.csv"
    lay2 = lay.copy()
    lay2.loc[3, "photo"] = "layer_99.jpg"
    lay2.to_csv(bad, index=False)
    (tmp_path / "rig.json").write_bytes((out / "rig.json").read_bytes())
    r = _run([str(out / "photos"), str(bad), "-o", str(tmp_path / "o1"), "-q"], capsys)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "line 5: photo" in r.stderr and "layer_99.jpg is listed but missing" in r.stderr
    rep = tmp_path / "rep.csv"
    lay3 = lay.copy()
    lay3.loc[6, "z_mm"] = lay3.loc[5, "z_mm"]
    lay3.to_csv(rep, index=False)
    r = _run([str(out / "photos"), str(rep), "-o", str(tmp_path / "o2"), "-q"], capsys)
    assert r.returncode == 2 and "repeats line 7" in r.stderr and r.stderr.count("\n") == 1
    norig = tmp_path / "norig"
    norig.mkdir()
    lay.to_csv(norig / "layers.csv", index=False)
    r = _run([str(out / "photos"), str(norig / "layers.csv"), "-o", str(tmp_path / "o3"), "-q"], capsys)
    assert r.returncode == 2 and "no rig.json" in r.stderr
    assert not (tmp_path / "o1" / "field.nc").exists()


def test_make_synthetic_excavation(tmp_path, capsys):
    import make_synthetic

    scene = load_scene("open_y066")
    fpath = tmp_path / "f.nc"
    save_field(demo_field(scene), fpath)
    out = tmp_path / "ds"
    # in this process (run_cli, as the program's __main__; saves a program start)
    rc = run_cli(make_synthetic.main, ["open_y066", "--excavation", "--field", str(fpath), "--layers", "2", "-o",
                                       str(out)], prog="make_synthetic.py")
    r = capsys.readouterr()
    assert rc == 0, r.err
    assert "2 layers" in r.out and "seed 0" in r.out
    assert len(list((out / "photos").glob("*.jpg"))) == 2
    assert (out / "rig.json").is_file() and (out / "truth" / "field.nc").is_file()
