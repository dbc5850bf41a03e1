"""model.solve: the cheapest model within a tolerance, and its recorded choices."""

import json
import math

import pytest

from model import load_scene
from model.analytic import critical_thickness_closed
from model.solve import ensemble_plan, feature_size, solve


def test_homogeneous_open_cell_band_is_the_closed_form():
    """split_glass: one material, pressure linear in depth: the vertical band, strength
    mu rho H^2 / 2 exactly, without the grid search (catches a solver that runs the
    narrow band where the answer is closed-form, or a wrong integral)."""
    sol = solve(load_scene("split_glass"), "band", 1e-9)
    assert sol.method == "closed-form" and sol.result.stencil == 0
    assert sol.result.strength == pytest.approx(0.4020 * 1.5 * 34 ** 2 / 2, rel=1e-12)
    assert "exact" in sol.choices[0].expected_error


def test_uniform_closed_cell_critical_thickness_is_the_closed_form():
    s = load_scene("closed_h10").replace(pressure="uniform", load=0.0)
    sol = solve(s, "critical")
    assert sol.method == "closed-form" and sol.result.evaluations == 0
    assert sol.result.value == pytest.approx(critical_thickness_closed(45.0, 0.4020, 0.6544), rel=1e-12)


def test_band_tolerance_picks_grid_or_polish_and_refuses_the_unreachable():
    s = load_scene("gedanken_reflection").replace(width=12.0, height=10.0, band={"start": [0.0, 2.0], "end": [12.0, 2.0]},
                                                  layers=[{"material": "corundum", "below": 5.0}, {"material": "glass"}])
    coarse = solve(s, "band", 1e-2)
    assert coarse.method == "narrow-band" and coarse.choices[-1].value == "False"
    with pytest.raises(ValueError, match=r"tolerance >= 5e-05"):
        solve(s, "band", 1e-7)
    with pytest.raises(ValueError, match="want"):
        solve(s, "strain")


def test_ensemble_plan_from_tolerance_and_features():
    """n from D_sem <= 0.5/sqrt(n - 1); the grid from the largest grain and the tolerance
    (0.02 (dx/w)^2 <= tol/4: 0.379 mm for w = 0.48 mm at 0.05) and from the smallest
    feature (a 1 mm layer: 0.125 mm); paper resolution while the coarser scales' bias
    (0.04 at scale 2) does not fit in the tolerance."""
    s = load_scene("closed_h10")
    assert feature_size(s) == pytest.approx(10.0)
    kw, choices = ensemble_plan(s, "field", 0.05)
    assert kw["n"] == 101 and 0.5 / math.sqrt(kw["n"] - 1) <= 0.05 and kw["scale"] == 1.0
    assert kw["grid"] == pytest.approx(0.48 * math.sqrt(0.05 / 0.08), abs=1e-3)
    thin = s.replace(layers=[{"material": "corundum", "below": 1.0}, {"material": "glass"}])
    assert ensemble_plan(thin, "field", 0.05)[0]["grid"] == pytest.approx(0.125)
    with pytest.raises(ValueError, match="tolerance >="):
        ensemble_plan(s, "field", 1e-4)


def test_auto_report_writes_the_choices(tmp_path):
    from model.report import auto_report

    line = auto_report(load_scene("split_corundum"), tmp_path, "band")
    assert "closed-form" in line
    ch = json.loads((tmp_path / "choices.json").read_text())
    assert ch["method"] == "closed-form" and ch["choices"][0]["what"] == "model"
    assert json.loads((tmp_path / "band.json").read_text())["choices"]


def test_looser_tolerances_choose_cheaper_models():
    """The plans follow the tolerance: the band's grid alone at 1 mm for 1e-2, polished at
    0.5 mm for 1e-4..1e-3, at max(W, H)/160 below (down to 5e-5); the ensemble's mesh scale coarsens
    as the tolerance makes room for its measured bias (scale 2: 0.04, 3: 0.09, 4: 0.18,
    each within tol/sqrt(2)), with bias and standard error together within the tolerance."""
    from model.solve import SCALE_BIAS, band_plan

    s = load_scene("refraction_tilted")
    tols = (1e-2, 1e-3, 5e-4, 1e-4, 7e-5, 5e-5)
    plans = [band_plan(s, t) for t in tols]
    assert [p[1] for p in plans] == [False, False, True, True, True, True]
    assert [p[0] for p in plans] == pytest.approx([1.0, 1.0, 0.5, 0.5, 45 / 160, 45 / 160])
    assert all(p[2] <= t for p, t in zip(plans, tols))
    scales, ns = [], []
    for tol in (0.02, 0.06, 0.13, 0.26):
        kw, ch = ensemble_plan(s, "branch_fractions", tol)
        bias = SCALE_BIAS[kw["scale"]]
        assert math.hypot(bias, 0.5 / math.sqrt(kw["n"] - 1)) <= tol + 1e-12
        scales.append(kw["scale"])
        ns.append(kw["n"])
        assert {c.what for c in ch} >= {"mesh scale", "realizations", "grid"}
    assert scales == [1.0, 2.0, 3.0, 4.0]
    assert ns == sorted(ns, reverse=True)
