"""pipelines/fit_series.py: a small series on the fly (fields of known geometry, model
fields put into the cache beforehand so no ensemble runs), the self-contained page and
its numbers against report.json, and one-line errors on bad input."""

import importlib.util
import json
import math
import re
import sys
import types
from dataclasses import dataclass

import numpy as np
import pytest

from granmri.cli import run_cli
from granmri.fields import save_field
from model import load_scene
from model.series_fit import ModelSettings, model_cache_file
from tests.model.fit_fields import open_zone, straight_closed
from tests.pipelines.programs import ROOT, run_program

EXPERIMENTS = [  # name, scene, method, field maker
    ("h08_mri", "closed_h08", "mri", lambda sc, seed: straight_closed(sc, 8.0, seed=seed)),
    ("h125_exc", "closed_h125", "excavation", lambda sc, seed: straight_closed(sc, 12.5, fraction=0.3, seed=seed,
                                                                                lower=3.0)),
    ("y066_mri", "open_y066", "mri", lambda sc, seed: open_zone(sc, seed=seed)),
]
SETTINGS = ModelSettings(n=50, seed=1, scale=4.0, grid=1.0)
DATA_SEED = 20   # experiment k's field seed is DATA_SEED + k; benchmarks/bench_test_tolerances.py uses 10 s
MODEL_SEED = 90  # and its cached model field's MODEL_SEED + k; the benchmark uses 10 s + 5 (s = 0..9)


def _main():
    spec = importlib.util.spec_from_file_location("fit_series_prog", ROOT / "pipelines" / "fit_series.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.main


def write_series(folder, experiments=EXPERIMENTS, extra="", seed=DATA_SEED):
    folder.mkdir(parents=True, exist_ok=True)
    lines = ['title = "test series"', "[model]", f"n = {SETTINGS.n}", f"seed = {SETTINGS.seed}",
             f"scale = {SETTINGS.scale}", f"grid = {SETTINGS.grid}", ""]
    for k, (name, scene, method, make) in enumerate(experiments):
        sc = load_scene(scene)
        (folder / name).mkdir(exist_ok=True)
        save_field(make(sc, seed + k), folder / name / "field.nc")
        lines += ["[[experiment]]", f'name = "{name}"', f'field = "{name}/field.nc"', f'scene = "{scene}"',
                  f'method = "{method}"', f"seed = {seed + k}", ""]
    (folder / "SERIES.toml").write_text("\n".join(lines) + extra)
    return folder / "SERIES.toml"


def fill_cache(cache, experiments=EXPERIMENTS, seed=MODEL_SEED):
    """The 'model' of each scene: the same geometry with other noise, stored under the key
    fit_series looks for, so no Monte Carlo ensemble runs in the test."""
    for k, (name, scene, method, make) in enumerate(experiments):
        sc = load_scene(scene)
        save_field(make(sc, seed + k), model_cache_file(cache, sc, SETTINGS))


@dataclass(frozen=True)
class _StubResult:
    value: float
    error: float
    ratios: np.ndarray
    cost_s: float
    cache_hit: bool


def _stub_surrogate(calls):
    """A stand-in for model.surrogate (helper `series`): fit_friction_ratio_mc(field, scene,
    **options) -> frozen dataclass with value, error, ratios, cost_s, cache_hit."""
    mod = types.ModuleType("model.surrogate")

    def fit_friction_ratio_mc(field, scene, **options):
        calls.append((scene.name, options))
        return _StubResult(1.62 if scene.cell == "closed" else 1.64, 0.02, np.linspace(1.4, 1.9, 6), 0.5, True)

    def series_settings(path):   # the stand-in's own options, read as they stand
        import tomllib

        with open(path, "rb") as f:
            return dict(tomllib.load(f).get("surrogate", {}))

    mod.fit_friction_ratio_mc = fit_friction_ratio_mc
    mod.series_settings = series_settings
    return mod


def series_report(base, data_seed=DATA_SEED, model_seed=MODEL_SEED):
    """fit_series.py on the series of EXPERIMENTS (field seeds ``data_seed`` + k, cached
    model fields ``model_seed`` + k, the surrogate stubbed, a reused a/d calibration) into
    ``base``/out.  Returns (exit status, out folder, the stub's calls).  Also used by
    benchmarks/bench_test_tolerances.py."""
    cal = {"material": "glass", "a_over_d": 0.41, "a_over_d_err": 0.03, "scene_a_over_d": 0.42,
           "width_measured_mm": 1.2, "width_measured_err_mm": 0.05, "exponent": 0.5,
           "trials": [{"a_over_d": a, "width": 1.2 * (a / 0.41) ** 0.5, "width_err": 0.04} for a in (0.21, 0.42, 0.84)]}
    (base / "data").mkdir()
    (base / "data" / "cal.json").write_text(json.dumps(cal))
    series = write_series(base / "data", extra='\n[surrogate]\ngrid_points = 6\n\n[[calibration]]\nreport = "cal.json"\n',
                          seed=data_seed)
    # the first experiment's synthetic truth made at another mesh scale than [model]'s
    (base / "data" / EXPERIMENTS[0][0] / "meta.json").write_text(json.dumps({"truth": {"scale": 2.0}}))
    cache = base / "cache"
    cache.mkdir()
    fill_cache(cache, seed=model_seed)
    out = base / "out"
    calls = []
    import model

    with pytest.MonkeyPatch.context() as mp:
        stub = _stub_surrogate(calls)
        mp.setitem(sys.modules, "model.surrogate", stub)
        mp.setattr(model, "surrogate", stub, raising=False)
        rc = run_cli(_main(), [str(series), "-o", str(out), "--cache", str(cache), "--no-critical", "--no-band-fit"],
                     prog="fit_series.py")
    return rc, out, calls


def series_numbers(out):
    """report.json's closed-form ratio / the scenes' ratio - 1 and the closed series'
    measured switch (value, error in mm) of a series_report folder ``out``."""
    doc = json.loads((out / "report.json").read_text())
    fr = doc["friction_ratio"]
    sw = doc["switch"]["closed"]["measured"]
    return dict(angle_rel=fr["angle"]["value"] / fr["scene"]["value"] - 1, switch=sw["value"], switch_err=sw["error"])


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    rc, out, calls = series_report(tmp_path_factory.mktemp("series"))
    assert rc == 0
    # the surrogate was called once per experiment with the [surrogate] options of the file
    assert calls == [(e[1], {"grid_points": 6}) for e in EXPERIMENTS]
    return out


def test_files_and_figures(report):
    for name in ("report.html", "report.json", "summary.md", "fig7.png", "fig7.pdf", "paths.png", "widths.png",
                 "fractions.png", "ratio.png", "calibration.png", "calibration.pdf"):
        assert (report / name).stat().st_size > 0, name
    doc = json.loads((report / "report.json").read_text())
    assert doc["figure_problems"] == {}
    # the reused a/d calibration, in summary.md and report.json
    assert doc["calibration"][0]["a_over_d"]["value"] == 0.41
    assert "| glass | 0.410 ± 0.030 |" in (report / "summary.md").read_text()
    # what its error bar holds is stated (the trials' meshes are in it, a synthetic truth's own offset is not)
    for name in ("summary.md", "report.html"):
        text = (report / name).read_text()
        assert "lower bound" not in text and "independent sub-ensembles" in text, name
        assert "truth's own Monte Carlo offset" in text.replace("&#x27;", "'"), name
    # every model field came from the cache
    assert all(x["model"]["cache_hit"] for x in doc["experiments"])
    # the closed form on the straight zone of h = 8 mm recovers the ratio; docs/test-tolerances.md
    # rows "fit_series.py ..." (field and model seeds 10 s, 10 s + 5, s = 0..9)
    num = series_numbers(report)
    assert abs(num["angle_rel"]) < SERIES_BARS["angle_rel"]
    fr = doc["friction_ratio"]
    # the surrogate's estimates (a stub here) combined with their errors, cost and cache state kept
    assert fr["mc"]["value"] == pytest.approx((2 * 1.62 + 1.64) / 3)
    assert fr["mc"]["error"] == pytest.approx(0.02 / math.sqrt(3))
    assert all(x["ratio_mc"]["cache_hit"] and x["ratio_mc"]["cost_s"] == 0.5 for x in doc["experiments"])
    # the closed series switches between 8 mm (escaped) and 12.5 mm (30 % escaped)
    lo, hi = SERIES_BARS["switch"]
    assert lo < num["switch"] < hi and num["switch_err"] > 0


# 4-sigma bounds over field / model seeds 10 s, 10 s + 5 (s = 0..9), docs/test-tolerances.md rows
# "fit_series.py ...": the closed form 0.0041 +- 0.0028 (was 3 %); the switch 11.216 +- 0.010 mm (was
# 8-12.5 mm, the two experiments' heights; the line through their escaped fractions, 1.0 at 8 mm and
# 0.3 at 12.5 mm, crosses 1/2 at 8 + 4.5 / 1.4 = 11.21 mm)
SERIES_BARS = dict(angle_rel=0.0152, switch=(11.18, 11.25))


def test_html_self_contained_and_numbers_match_report_json(report):
    page = (report / "report.html").read_text()
    doc = json.loads((report / "report.json").read_text())
    # nothing outside the page: no external src/href, every image a data: URI
    assert not re.search(r'\b(src|href)\s*=\s*"(?!data:)', page)
    imgs = re.findall(r'<img src="([^"]*)"', page)
    assert len(imgs) >= 5 and all(s.startswith("data:image/png;base64,") for s in imgs)
    assert "<script" not in page and "<link" not in page
    spans = re.findall(r'<span class="num" data-key="([^"]+)" data-value="([^"]*)"(?: data-error="([^"]*)")?>'
                       r'([^<]*)</span>', page)
    assert len(spans) > 30
    for key, value, error, shown in spans:
        node = doc
        for part in key.split("."):
            node = node[int(part)] if isinstance(node, list) else node[part]
        v, e = (node.get("value"), node.get("error")) if isinstance(node, dict) else (node, None)
        if value == "":
            assert v is None or (isinstance(v, float) and math.isnan(v)), key
            assert shown == "n/a"
            continue
        assert float(value) == pytest.approx(v, rel=1e-12, abs=1e-12), key
        if error:
            assert float(error) == pytest.approx(e, rel=1e-12, abs=1e-12), key
        # the number shown is the value rounded
        first = float(shown.split(" ")[0])
        digits = len(shown.split(" ")[0].partition(".")[2])
        assert first == pytest.approx(v, abs=0.51 * 10 ** -digits + 1e-12), key
    # the command and the versions are on the page
    assert "fit_series.py" in page and doc["versions"]["numpy"] in page


def _err(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_bad_input_one_line(tmp_path, capsys):
    main = _main()
    out = tmp_path / "out"
    assert run_cli(main, [str(tmp_path / "nope.toml"), "-o", str(out)], prog="fit_series.py") == 2
    assert "nope.toml" in _err(capsys)
    # an unknown scene
    s = write_series(tmp_path / "a", EXPERIMENTS[:1])
    s.write_text(s.read_text().replace('scene = "closed_h08"', 'scene = "closed_h99"'))
    assert run_cli(main, [str(s), "-o", str(out), "--no-cache"], prog="fit_series.py") == 2
    assert "closed_h99" in _err(capsys)
    # a field of an open cell given the closed scene: both named
    s = write_series(tmp_path / "b", EXPERIMENTS[2:])
    s.write_text(s.read_text().replace('scene = "open_y066"', 'scene = "closed_h10"'))
    assert run_cli(main, [str(s), "-o", str(out), "--no-cache"], prog="fit_series.py") == 2
    msg = _err(capsys)
    assert "y066_mri" in msg and "closed_h10" in msg and "open_y066" in msg
    # a missing field file and an unknown key
    s = write_series(tmp_path / "c", EXPERIMENTS[:1])
    s.write_text(s.read_text().replace('field = "h08_mri/field.nc"', 'field = "gone.nc"'))
    assert run_cli(main, [str(s), "-o", str(out), "--no-cache"], prog="fit_series.py") == 2
    assert "gone.nc" in _err(capsys)
    s.write_text(s.read_text().replace('field = "gone.nc"', 'field = "h08_mri/field.nc"\ncolour = 1'))
    assert run_cli(main, [str(s), "-o", str(out), "--no-cache"], prog="fit_series.py") == 2
    assert "colour" in _err(capsys)
    assert not out.exists()


def test_program_bad_input_exit_status(tmp_path):
    r = run_program("fit_series.py", tmp_path / "missing.toml", "-o", tmp_path / "out", timeout=120)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "missing.toml" in r.stderr and "Traceback" not in r.stderr


def test_fit_report_calibration_in_summary_and_figure(tmp_path):
    """fit_report.py --calibrate: the a/d calibration in summary.md and calibration.png
    (not only report.json)."""
    import pandas as pd

    from model.montecarlo.calibrate import Calibration
    from model.report import _write_calibration

    trials = pd.DataFrame({"a_over_d": [0.21, 0.42, 0.84], "width": [0.9, 1.2, 1.6], "width_err": [0.04] * 3})
    cal = Calibration(material="glass", a_over_d=0.41, a_over_d_err=0.03, exponent=0.41, width_measured=1.19,
                      width_measured_err=0.05, trials=trials, z_range=(6.8, 27.2))
    (tmp_path / "summary.md").write_text("# fit\n")
    _write_calibration(cal, load_scene("split_glass"), tmp_path)
    md = (tmp_path / "summary.md").read_text()
    assert md.startswith("# fit\n") and "| a/d fitted | **0.410 ± 0.030** (scene: 0.42) |" in md
    assert (tmp_path / "calibration.png").stat().st_size > 0


def test_a_truth_made_at_another_mesh_scale_is_warned_in_every_output(report):
    """The first experiment's meta.json says its truth was made at mesh scale 2, the
    series' [model] runs at 4: report.json, summary.md and report.html carry one warning
    naming that experiment and both scales; the others (no meta.json) carry none."""
    doc = json.loads((report / "report.json").read_text())
    assert len(doc["warnings"]) == 1
    w = doc["warnings"][0]
    assert w.startswith(f"{EXPERIMENTS[0][0]}: ") and "scale 2.0" in w and f"uses {SETTINGS.scale}" in w
    md = (report / "summary.md").read_text()
    assert "## Warnings" in md and w in md
    assert "<h2>Warnings</h2>" in (report / "report.html").read_text()


def test_provenance_warnings_compare_scale_and_mesh_policy(tmp_path):
    """Each recorded truth setting is compared with the series' own: the same scale and
    policy give nothing, a policy pooling another number of meshes where either has fewer
    than 10, or a [surrogate] scale, is named, an unreadable meta.json is no record."""
    from model.series_fit import provenance_warnings, read_series

    s = write_series(tmp_path / "a", EXPERIMENTS[2:])
    meta = tmp_path / "a" / EXPERIMENTS[2][0] / "meta.json"
    assert provenance_warnings(read_series(s)) == ()
    meta.write_text(json.dumps({"truth": {"scale": SETTINGS.scale, "mesh_policy": SETTINGS.mesh_policy}}))
    assert provenance_warnings(read_series(s)) == ()
    meta.write_text(json.dumps({"truth": {"scale": SETTINGS.scale, "mesh_policy": "fixed"}}))
    (w,) = provenance_warnings(read_series(s))
    assert "mesh_policy fixed" in w and f"uses {SETTINGS.mesh_policy}" in w
    # a truth pooling more meshes than the model's 10 (sub-ensembles, or one per band) is alike;
    # one pooling fewer is not
    for truth in ({"mesh_policy": "pool:8", "groups": 100}, {"mesh_policy": "fresh", "realizations": 400},
                  {"mesh_policy": "pool:30"}):
        meta.write_text(json.dumps({"truth": {"scale": SETTINGS.scale, **truth}}))
        assert provenance_warnings(read_series(s)) == (), truth
    meta.write_text(json.dumps({"truth": {"scale": SETTINGS.scale, "mesh_policy": "pool:2", "groups": 3}}))
    (w,) = provenance_warnings(read_series(s))
    assert "mesh_policy pool:2" in w
    meta.write_text(json.dumps({"truth": {"scale": SETTINGS.scale}}))
    s.write_text(s.read_text() + "\n[surrogate]\nscale = 2.0\n")
    (w,) = provenance_warnings(read_series(s))
    assert "[surrogate] uses 2.0" in w
    meta.write_text("{not json")
    assert provenance_warnings(read_series(s)) == ()
    # a calibration on that field is checked against its trials' own scale, not [model]'s
    meta.write_text(json.dumps({"truth": {"scale": 1.0, "mesh_policy": "pool:10"}}))
    cal = f'\n[[calibration]]\nfield = "{EXPERIMENTS[2][0]}/field.nc"\nscene = "open_y066"\nmaterial = "glass"\n'
    s2 = write_series(tmp_path / "b", EXPERIMENTS[2:], extra=cal + "scale = 1.0\n")
    (tmp_path / "b" / EXPERIMENTS[2][0] / "meta.json").write_text(meta.read_text())
    ws = provenance_warnings(read_series(s2))
    assert [w for w in ws if w.startswith("calibration")] == []      # trials at 1.0, as the truth
    assert any(w.startswith(EXPERIMENTS[2][0]) for w in ws)         # the experiment's [model] at 4.0
    s2.write_text(s2.read_text().replace("scale = 1.0\n", "scale = 2.0\n").replace(
        f"scale = {SETTINGS.scale}", "scale = 1.0"))
    (w,) = provenance_warnings(read_series(s2))
    assert w.startswith("calibration glass: ") and "calibration's trials uses 2.0" in w


def test_calibration_settings_follow_the_model_and_bad_ones_are_named(tmp_path):
    """A [[calibration]] runs its trials with [model]'s n, seed and mesh scale, in 10
    sub-ensembles of one mesh each, unless it says otherwise; a bad key is one error naming
    the file and key."""
    from model.series_fit import SeriesError, calibration_settings, read_series

    cal = '\n[[calibration]]\nfield = "y066_mri/field.nc"\nscene = "open_y066"\nmaterial = "glass"\n'
    s = write_series(tmp_path / "a", EXPERIMENTS[2:], extra=cal)
    spec = read_series(s)
    st = calibration_settings(spec.calibrations[0], spec.model)
    assert st == {"n": SETTINGS.n, "seed": SETTINGS.seed, "scale": SETTINGS.scale, "grid": None,
                  "mesh_policy": "fixed", "groups": 10, "trials": None}
    base = s.read_text()
    s.write_text(base + "n = 20\nscale = 1.0\ntrials = [0.2, 0.4, 0.8]\ngroups = 4\nmesh_policy = 'pool:3'\n")
    st = calibration_settings(read_series(s).calibrations[0], spec.model)
    assert (st["n"], st["scale"], st["trials"], st["seed"], st["groups"], st["mesh_policy"]) == (
        20, 1.0, [0.2, 0.4, 0.8], SETTINGS.seed, 4, "pool:3")
    for bad, key in (("trials = [0.2]", "trials"), ("scale = -1", "scale"), ("seed = 1.5", "seed"),
                     ("groups = 1", "groups"), ("n = 5\ngroups = 10", "groups")):
        s.write_text(base + bad + "\n")
        with pytest.raises(SeriesError, match=key):
            read_series(s)
