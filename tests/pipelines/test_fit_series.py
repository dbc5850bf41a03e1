"""pipelines/fit_series.py: a small series on the fly (fields of known geometry, model
fields put into the cache beforehand so no ensemble runs), the self-contained page and
its numbers against report.json, and one-line errors on bad input."""

import importlib.util
import json
import math
import re

import pytest

from granmri.cli import run_cli
from granmri.fields import save_field
from model import load_scene
from model.series_fit import ModelSettings, cache_key
from tests.model.fit_fields import open_zone, straight_closed
from tests.pipelines.programs import ROOT, run_program

EXPERIMENTS = [  # name, scene, method, field maker
    ("h08_mri", "closed_h08", "mri", lambda sc, seed: straight_closed(sc, 8.0, seed=seed)),
    ("h125_exc", "closed_h125", "excavation", lambda sc, seed: straight_closed(sc, 12.5, fraction=0.3, seed=seed,
                                                                                lower=3.0)),
    ("y066_mri", "open_y066", "mri", lambda sc, seed: open_zone(sc, seed=seed)),
]
SETTINGS = ModelSettings(n=50, seed=1, scale=4.0, grid=1.0)


def _main():
    spec = importlib.util.spec_from_file_location("fit_series_prog", ROOT / "pipelines" / "fit_series.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.main


def write_series(folder, experiments=EXPERIMENTS, extra=""):
    folder.mkdir(parents=True, exist_ok=True)
    lines = ['title = "test series"', "[model]", f"n = {SETTINGS.n}", f"seed = {SETTINGS.seed}",
             f"scale = {SETTINGS.scale}", f"grid = {SETTINGS.grid}", ""]
    for k, (name, scene, method, make) in enumerate(experiments):
        sc = load_scene(scene)
        (folder / name).mkdir(exist_ok=True)
        save_field(make(sc, 20 + k), folder / name / "field.nc")
        lines += ["[[experiment]]", f'name = "{name}"', f'field = "{name}/field.nc"', f'scene = "{scene}"',
                  f'method = "{method}"', f"seed = {20 + k}", ""]
    (folder / "SERIES.toml").write_text("\n".join(lines) + extra)
    return folder / "SERIES.toml"


def fill_cache(cache, experiments=EXPERIMENTS):
    """The 'model' of each scene: the same geometry with other noise, stored under the key
    fit_series looks for, so no Monte Carlo ensemble runs in the test."""
    for k, (name, scene, method, make) in enumerate(experiments):
        sc = load_scene(scene)
        save_field(make(sc, 90 + k), cache / f"field-{sc.name}-{cache_key(sc, SETTINGS)}.nc")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    base = tmp_path_factory.mktemp("series")
    series = write_series(base / "data")
    cache = base / "cache"
    cache.mkdir()
    fill_cache(cache)
    out = base / "out"
    rc = run_cli(_main(), [str(series), "-o", str(out), "--cache", str(cache), "--no-critical", "--no-band-fit"],
                 prog="fit_series.py")
    assert rc == 0
    return out


def test_files_and_figures(report):
    for name in ("report.html", "report.json", "summary.md", "fig7.png", "fig7.pdf", "paths.png", "widths.png",
                 "fractions.png", "ratio.png"):
        assert (report / name).stat().st_size > 0, name
    doc = json.loads((report / "report.json").read_text())
    assert doc["figure_problems"] == {}
    # every model field came from the cache
    assert all(x["model"]["cache_hit"] for x in doc["experiments"])
    # the closed form on the straight zone of h = 8 mm recovers the ratio within 3 %
    fr = doc["friction_ratio"]
    assert abs(fr["angle"]["value"] / fr["scene"]["value"] - 1) < 0.03
    assert fr["mc"]["value"] is None  # no model.surrogate here: the reason is given
    assert fr["mc"]["note"]
    # the closed series switches between 8 mm (escaped) and 12.5 mm (30 % escaped)
    sw = doc["switch"]["closed"]["measured"]
    assert 8.0 < sw["value"] < 12.5 and sw["error"] > 0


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
