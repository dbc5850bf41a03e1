"""data_synthetic/series/: the committed synthetic series (series.toml, measured fields, the
surrogate cache) and the friction ratio the surrogate fits to its measured fields."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from granmri.compare import check_field_scene
from granmri.fields import load_field
from model import load_scene
from model.surrogate import cache_key, fit_friction_ratio_mc, series_settings

ROOT = Path(__file__).resolve().parents[2]
SERIES = ROOT / "data_synthetic" / "series"
TOML = SERIES / "series.toml"
PAPER_RATIO = 0.6544 / 0.4020
SCENES = ["closed_h05", "closed_h08", "closed_h10", "closed_h11", "closed_h125", "closed_h14",
          "open_y030", "open_y066", "open_y094"]


@pytest.fixture(scope="module")
def plan():
    with open(TOML, "rb") as f:
        return tomllib.load(f)


def test_series_toml_lists_every_scene_as_mri_and_excavation(plan):
    assert plan["title"]
    exps = plan["experiment"]
    names = [e["name"] for e in exps]
    assert len(set(names)) == len(names) == 18
    assert {(e["scene"], e["method"]) for e in exps} == {(s, m) for s in SCENES for m in ("mri", "excavation")}
    for e in exps:
        assert set(e) == {"name", "field", "scene", "method", "seed"}, e
        assert isinstance(e["seed"], int)


@pytest.mark.parametrize("i", range(18))
def test_every_field_exists_matches_its_cell_and_is_a_displacement(plan, i):
    e = plan["experiment"][i]
    path = TOML.parent / e["field"]
    field = load_field(path)
    scene = load_scene(e["scene"])
    check_field_scene(field, scene, name=str(path))       # raises on another cell
    D = field["D"].values
    assert np.isfinite(D).sum() > 300, e["name"]
    assert -0.1 <= np.nanmin(D) and np.nanmax(D) <= 1.1, (e["name"], np.nanmin(D), np.nanmax(D))
    meta = json.loads((path.parent / "meta.json").read_text())
    assert meta["seed"] == e["seed"] and meta["scene"] == e["scene"] and meta["method"] == e["method"]
    # the pipeline measured the truth: D within 0.03 RMS of it (the MRI and excavation
    # pipelines reach about 0.01 on the reference datasets)
    assert meta["measured_vs_truth"]["rms_D"] < 0.03, meta["measured_vs_truth"]


def test_calibration_fields_exist_and_corundum_is_calibrated_on_the_split_cell(plan):
    """[[calibration]]: glass on open_y030 (excavation, MRI), corundum on the paper's own
    calibration cell (split_corundum, corundum only, Fig. 4), made for it alone: measured
    from its truth as the experiments are (D within 0.03 RMS), not an [[experiment]]."""
    cals = {(c["scene"], c["material"], c["field"]) for c in plan["calibration"]}
    assert cals == {("open_y030", "glass", "open_y030_excavation/field.nc"),
                    ("open_y030", "glass", "open_y030_mri/field.nc"),
                    ("split_corundum", "corundum", "split_corundum_excavation/field.nc")}
    assert "split_corundum" not in {e["scene"] for e in plan["experiment"]}
    path = TOML.parent / "split_corundum_excavation" / "field.nc"
    field = load_field(path)
    check_field_scene(field, load_scene("split_corundum"), name=str(path))
    meta = json.loads((path.parent / "meta.json").read_text())
    assert meta["scene"] == "split_corundum" and meta["method"] == "excavation"
    assert meta["seed"] not in {e["seed"] for e in plan["experiment"]}       # an independent truth
    assert meta["truth"]["realizations"] == 1000 and meta["truth"]["scale"] == plan["model"]["scale"]
    assert meta["measured_vs_truth"]["rms_D"] < 0.03, meta["measured_vs_truth"]


def test_committed_surrogate_cache_covers_every_scene(plan):
    kw = series_settings(TOML)
    for s in SCENES:
        key = cache_key(load_scene(s), kw["ratios"], n=kw["n"], seed=kw["seed"], scale=kw["scale"],
                        grid=kw["grid"], splits=kw["splits"])
        assert (kw["cache_dir"] / f"{s}-{key[:16]}.nc").is_file(), s


def test_committed_model_cache_matches_the_code(plan):
    """The demo's series report reads the Monte Carlo model field of each scene from
    data_synthetic/series/model_cache/, keyed by the scene, the [model] settings and a hash
    of model/montecarlo/*.py: a change of the Monte Carlo code (or of a scene) without
    regenerating the cache would make the demo compute every field (minutes)."""
    from model.series_fit import model_cache_file, read_series

    spec = read_series(TOML)
    # the series' surrogate cache is the committed one, relative to the file wherever it is read from
    assert spec.surrogate["cache_dir"] == str((SERIES / "surrogate_cache").resolve())
    assert read_series(Path("data_synthetic") / "series" / "series.toml" if Path.cwd() == ROOT else TOML
                       ).surrogate["cache_dir"] == spec.surrogate["cache_dir"]
    stale = [s for s in SCENES if not model_cache_file(SERIES / "model_cache", load_scene(s), spec.model).is_file()]
    assert not stale, ("data_synthetic/series/model_cache/ is stale for " + ", ".join(stale) + "; regenerate: "
                       "rm -r data_synthetic/series/model_cache && python3 run.py python pipelines/fit_series.py "
                       "data_synthetic/series/series.toml -o out/series --cache data_synthetic/series/model_cache")
    # the a/d calibrations of series.toml and the demo's narrow band (bands, critical geometries)
    from model.montecarlo.calibrate import calibration_material
    from model.report import paper_cache_files
    from model.series_fit import calibration_key, calibration_settings

    cals = [SERIES / "model_cache" / (calibration_key(c.field, sc, calibration_material(sc, c.material),
                                                      calibration_settings(c, spec.model)) + ".json")
            for c in spec.calibrations for sc in [load_scene(c.scene)]]
    assert len(cals) == 3
    missing = [p.name for p in cals + paper_cache_files(SERIES / "model_cache") if not p.is_file()]
    assert not missing, ("data_synthetic/series/model_cache/ lacks " + ", ".join(missing) + "; regenerate: "
                         "python3 run.py python pipelines/demo.py --model-cache data_synthetic/series/model_cache")
    # and nothing else is kept there (the critical geometries are small JSON files)
    extra = [p.name for p in (SERIES / "model_cache").iterdir()
             if not (p.name.startswith("field-") and p.name.endswith(".nc.gz")) and p.suffix != ".json"]
    assert not extra, extra


def test_committed_data_stay_small():
    size = sum(p.stat().st_size for p in SERIES.rglob("*") if p.is_file())
    cache = sum(p.stat().st_size for p in (SERIES / "surrogate_cache").glob("*.nc"))
    assert size < 3.0e6 and cache < 1.5e6, (size, cache)


@pytest.mark.parametrize("name", ["closed_h10_mri", "open_y066_excavation"])
def test_surrogate_recovers_the_paper_ratio_from_a_measured_field(plan, name):
    # a field rendered from an independent truth (other seeds and meshes) and measured by
    # the pipelines; the fit reads the committed cache (no Monte Carlo).  The truth's own
    # Monte Carlo noise is not in the error bar, so the bar is 3 error bars, and 3 %
    e = next(x for x in plan["experiment"] if x["name"] == name)
    fit = fit_friction_ratio_mc(load_field(TOML.parent / e["field"]), load_scene(e["scene"]),
                                **series_settings(TOML))
    assert fit.cache_hit
    assert abs(fit.value - PAPER_RATIO) <= 3 * fit.error, (fit.value, fit.error)
    assert abs(fit.value / PAPER_RATIO - 1) <= 0.03, fit.value
