"""model.surrogate: the friction ratio from a field the surrogate did not make, the cache and its key."""

import numpy as np
import pytest

import granmri
from model import load_scene
from model import surrogate as S
from model.montecarlo import simulate

PAPER_RATIO = 0.6544 / 0.4020      # mu_corundum / mu_glass of the shipped scenes, 1.628


@pytest.fixture(scope="module")
def coarse_fit(tmp_path_factory):
    """A cold fit at a coarse mesh (scale 4) on an ensemble of other seeds and meshes
    (the truth: 1600 realizations on a pool of 8 meshes, seed 11; the surrogate: 4
    sub-ensembles of 40, seeds 0..3), then the same fit from the cache it wrote."""
    cache = tmp_path_factory.mktemp("surrogate_cache")
    cold = coarse_ratio_fit(11, 0, cache)
    warm = coarse_ratio_fit(11, 0, cache)
    return cold, warm, cache


def coarse_ratio_fit(truth_seed, seed, cache_dir=None):
    """fit_friction_ratio_mc at scale 4 of a closed_h10 Monte Carlo field (1600 realizations
    on a pool of 8 meshes, seed ``truth_seed``) from 4 sub-ensembles of 40 per ratio (seed
    ``seed``).  Also used by benchmarks/bench_test_tolerances.py."""
    scene = load_scene("closed_h10")
    truth = simulate(scene, 1600, seed=truth_seed, scale=4.0, mesh_policy="pool:8")
    return S.fit_friction_ratio_mc(truth, scene, ratios=(1.3, 1.45, 1.6, 1.75, 1.9, 2.05), n=160, seed=seed,
                                   scale=4.0, cache_dir=cache_dir)


def test_recovers_the_ratio_of_an_independent_monte_carlo_field(coarse_fit):
    """Rows "coarse surrogate fit ..." of docs/test-tolerances.md (truth seeds 20-29)."""
    # the truth is the Monte Carlo field at the paper's ratio with another seed and other
    # meshes; its own noise is not in the error bar (truth seeds 11-15: deviations -1.2,
    # 2.1, -0.6, 0.9, 1.0 error bars), so 4 error bars, the statistical bar of the suite
    cold, _, _ = coarse_fit
    assert cold.bounded
    assert abs(cold.value - PAPER_RATIO) <= 4 * cold.error, (cold.value, cold.error)
    assert abs(cold.value / PAPER_RATIO - 1) <= 0.05
    # the error is the Monte Carlo part and the chi2 part in quadrature, both positive
    assert cold.error == pytest.approx(np.hypot(cold.error_chi2, cold.error_mc))
    assert cold.error_mc > 0 and cold.error_chi2 > 0
    # chi2 is smallest at the grid ratio next to the paper's
    assert cold.ratios[np.argmin(cold.chi2)] in (1.6, 1.75)


def test_second_fit_reads_the_cache(coarse_fit):
    cold, warm, cache = coarse_fit
    assert not cold.cache_hit and warm.cache_hit
    assert warm.value == cold.value and warm.error == cold.error
    assert warm.cost_s < cold.cost_s
    files = list(cache.glob("closed_h10-*.nc"))
    assert len(files) == 1 and str(files[0]) == warm.cache_file


def test_cache_key_changes_with_scene_seed_n_scale_ratios_and_version(monkeypatch):
    scene = load_scene("closed_h10")
    kw = dict(n=400, seed=0, scale=2.0)
    k0 = S.cache_key(scene, None, **kw)
    assert S.cache_key(load_scene("closed_h10"), None, **kw) == k0
    others = [S.cache_key(load_scene("closed_h11"), None, **kw),
              S.cache_key(S.with_ratio(scene, 1.5), None, **kw),
              S.cache_key(scene, None, n=400, seed=1, scale=2.0),
              S.cache_key(scene, None, n=800, seed=0, scale=2.0),
              S.cache_key(scene, None, n=400, seed=0, scale=1.0),
              S.cache_key(scene, (1.4, 1.6, 1.8), **kw),
              S.cache_key(scene, None, splits=2, **kw)]
    monkeypatch.setattr(S, "SURROGATE_VERSION", S.SURROGATE_VERSION + 1)
    others.append(S.cache_key(scene, None, **kw))
    monkeypatch.setattr(S, "SURROGATE_VERSION", S.SURROGATE_VERSION - 1)
    monkeypatch.setattr(granmri, "__version__", granmri.__version__ + ".post1")
    others.append(S.cache_key(scene, None, **kw))
    assert len(set(others)) == len(others) and k0 not in others


def test_with_ratio_keeps_the_lower_friction():
    scene = load_scene("open_y066")
    high, mu_h, low, mu_l = S.friction_pair(scene)
    assert (high, low) == ("corundum", "glass")
    sc = S.with_ratio(scene, 1.9)
    mats = {m.name: m.mu for m in sc.materials}
    assert mats["glass"] == mu_l and mats["corundum"] == pytest.approx(1.9 * mu_l)


def test_bad_arguments_are_named():
    scene = load_scene("closed_h10")
    with pytest.raises(ValueError, match="ratios"):
        S.cache_key(scene, (1.5, 1.4, 1.6), n=4, seed=0, scale=4.0)
    with pytest.raises(ValueError, match="splits"):
        S.surrogate(scene, n=10, seed=0, scale=4.0, splits=4)
    with pytest.raises(ValueError, match="two materials"):
        S.friction_pair(load_scene("split_glass"))
    open_field = simulate(load_scene("open_y066"), 2, seed=0, scale=4.0)
    with pytest.raises(ValueError, match="another cell"):
        S.fit_friction_ratio_mc(open_field, scene, n=8, scale=4.0)
