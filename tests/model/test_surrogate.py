"""model.surrogate: the friction ratio from a field the surrogate did not make, the cache and its key."""

import numpy as np
import pytest

import granmri
import granmri.fields
from model import load_scene
from model import surrogate as S
from model.montecarlo import simulate

PAPER_RATIO = 0.6544 / 0.4020      # mu_corundum / mu_glass of the shipped scenes, 1.628


@pytest.fixture(scope="module")
def coarse_fit(tmp_path_factory):
    """A cold fit at a coarse mesh (scale 4) on an ensemble of other seeds and meshes
    (the truth: 1600 realizations on a pool of 8 meshes, seed 11; the surrogate: 16
    sub-ensembles of 10, seeds 0..15), then the same fit from the cache it wrote."""
    cache = tmp_path_factory.mktemp("surrogate_cache")
    cold = coarse_ratio_fit(11, 0, cache)
    warm = coarse_ratio_fit(11, 0, cache)
    return cold, warm, cache


def coarse_ratio_fit(truth_seed, seed, cache_dir=None):
    """fit_friction_ratio_mc at scale 4 of a closed_h10 Monte Carlo field (1600 realizations
    on a pool of 8 meshes, seed ``truth_seed``) from :data:`model.surrogate.DEFAULT_SPLITS`
    = 16 sub-ensembles of 10 per ratio (seed ``seed``).  Also used by
    benchmarks/bench_test_tolerances.py."""
    scene = load_scene("closed_h10")
    truth = simulate(scene, 1600, seed=truth_seed, scale=4.0, mesh_policy="pool:8")
    return S.fit_friction_ratio_mc(truth, scene, ratios=(1.3, 1.45, 1.6, 1.75, 1.9, 2.05), n=160, seed=seed,
                                   scale=4.0, cache_dir=cache_dir)


def test_recovers_the_ratio_of_an_independent_monte_carlo_field(coarse_fit):
    """Rows "coarse surrogate fit ..." of docs/test-tolerances.md (truth seeds 20-29): pull
    -0.31 +- 0.95 (-1.53..1.69) with 16 sub-ensembles; 1.28 +- 3.3, up to 9.7, with 4."""
    # the truth is the Monte Carlo field at the paper's ratio with another seed and other
    # meshes; its own noise is not in the error bar (0.009 against the surrogate's 0.023 over
    # 10 x 10 truth-surrogate pairs: 8 % on the pull's sd), so 4 error bars, the statistical
    # bar of the suite
    cold, _, _ = coarse_fit
    assert cold.bounded
    assert abs(cold.value - PAPER_RATIO) <= 4 * cold.error, (cold.value, cold.error)
    assert abs(cold.value / PAPER_RATIO - 1) <= 0.05
    # the error is the Monte Carlo part and the chi2 part in quadrature, both positive
    assert cold.error == pytest.approx(np.hypot(cold.error_chi2, cold.error_mc))
    assert cold.error_mc > 0 and cold.error_chi2 > 0
    # chi2 is smallest at the grid ratio next to the paper's
    assert cold.ratios[np.argmin(cold.chi2)] in (1.6, 1.75)


# A surrogate of known noise: realization k's band lies at H0 + SLOPE (r - PAPER_RATIO) +
# SIGMA xi_k + TAU eta_k(y) (the same xi, eta at every grid ratio: seeded alike, as the Monte
# Carlo's are), a cell moving when it lies below it; the truth is the exact ensemble mean.
# One band moves every cell of the zone at once, as the Monte Carlo's does, so the cells'
# binomial errors say nothing of the ratio's: only the sub-ensembles' spread does.
BAND_Y = np.array([7.5, 22.5, 37.5])            # mm, three 15 mm columns of closed_h10's 45 mm
BAND_Z = np.arange(40) + 0.5                     # mm, 1 mm rows of its 40 mm
BAND_RATIOS = np.array([1.3, 1.45, 1.6, 1.75, 1.9, 2.05])
H0, SLOPE, SIGMA, TAU = 12.0, 8.0, 1.5, 0.5      # mm, mm per unit ratio, mm, mm


def band_surrogate(seed, n=160, splits=S.DEFAULT_SPLITS):
    """A model.surrogate.Surrogate of the rigid band above, ``splits`` sub-ensembles of n / splits."""
    rng = np.random.default_rng(seed)
    h = SIGMA * rng.standard_normal((n, 1)) + TAU * rng.standard_normal((n, BAND_Y.size))     # (n, ny) mm
    hr = H0 + SLOPE * (BAND_RATIOS - PAPER_RATIO)[:, None, None] + h[None]                     # (k, n, ny)
    below = BAND_Z[None, None, :, None] < hr[:, :, None, :]                                     # (k, n, nz, ny)
    moved = below.reshape(BAND_RATIOS.size, splits, n // splits, BAND_Z.size, BAND_Y.size).sum(axis=2)
    return S.Surrogate(BAND_RATIOS, moved.transpose(1, 0, 2, 3).astype(np.int64), BAND_Y, BAND_Z, n, seed, splits,
                       1.0, 1.0, "", False, "", 0.0)


def band_truth(scene, height=H0):
    """The exact ensemble mean of the rigid band above, its mean height ``height`` (mm; H0 at
    PAPER_RATIO), as a measured field of ``scene`` with D_sem 0.005."""
    from scipy.special import ndtr

    D = ndtr((height - BAND_Z[:, None]) / np.hypot(SIGMA, TAU)) * np.ones((1, BAND_Y.size))
    return granmri.fields.make_field(BAND_Y, BAND_Z, D, np.full(D.shape, 0.005), scene=scene)


def jackknife_honesty(seed, splits=S.DEFAULT_SPLITS, fits=40):
    """Fits of the exact truth (D_sem 0.005) to ``fits`` band surrogates (seeds 1000 seed + i):
    the coefficient of variation of their Monte Carlo errors, their RMS over the actual
    spread of the fitted values, and how many fall below half that spread.  Also used by
    benchmarks/bench_test_tolerances.py."""
    scene = load_scene("closed_h10")
    truth = band_truth(scene)
    res = [S.fit_to_surrogate(truth, scene, band_surrogate(1000 * seed + i, splits=splits)) for i in range(fits)]
    v = np.array([f.value for f in res])
    e = np.array([f.error_mc for f in res])
    sd = v.std(ddof=1)
    return dict(cv=float(e.std(ddof=1) / e.mean()), ratio=float(np.sqrt(np.mean(e ** 2)) / sd),
                half=float(np.sum(e < 0.5 * sd)))


def test_the_monte_carlo_error_is_honest_and_steady_on_a_band_of_known_noise():
    """Rows "surrogate jackknife on a rigid band ..." of docs/test-tolerances.md (seeds 0-9).
    With 4 sub-ensembles (3 degrees of freedom) the error's coefficient of variation is
    0.43 +- 0.05 (0.34-0.54) and 14 % of the fits quote less than half the actual spread
    (chi-square, 3 dof): the confident wrong answers of the coarse fit above."""
    h = jackknife_honesty(0)
    assert h["cv"] < 0.288, h              # 16 sub-ensembles: 0.208 +- 0.020 (0.18-0.24) over seeds 0-9
    assert 0.63 < h["ratio"] < 1.43, h     # 1.026 +- 0.101: honest on average
    assert h["half"] <= 2, h               # 0.3 +- 0.5 of 40


def test_leave_one_out_fits_near_the_minimum_are_those_of_the_whole_grid(monkeypatch):
    """The leave-one-out fits scan a window around the full fit's minimum (LOO_WINDOW steps),
    the whole grid where theirs reaches its end: any window gives the whole grid's values."""
    scene = load_scene("closed_h10")
    truth = band_truth(scene, H0 + 3.0)   # ratio 2.0
    sur = band_surrogate(5)
    got = {}
    for w in (1, 3, 10 ** 4):
        monkeypatch.setattr(S, "LOO_WINDOW", w)
        got[w] = S.fit_to_surrogate(truth, scene, sur).split_values
    assert np.array_equal(got[1], got[10 ** 4]) and np.array_equal(got[3], got[10 ** 4])
    assert np.ptp(got[1]) > 0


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


def test_a_hand_built_surrogate_that_contradicts_itself_is_refused():
    """fit_to_surrogate checks a given Surrogate's counts against its own n, splits and
    ratios (a jackknife over the wrong number of sub-ensembles would quote a wrong error
    without complaint), and the field against the scene."""
    import dataclasses

    scene = load_scene("closed_h10")
    sur = band_surrogate(5)
    D = np.full((BAND_Z.size, BAND_Y.size), 0.5)
    field = granmri.fields.make_field(BAND_Y, BAND_Z, D, np.full(D.shape, 0.01), scene=scene)
    with pytest.raises(ValueError, match="must be a multiple of splits"):
        S.fit_to_surrogate(field, scene, dataclasses.replace(sur, n=sur.n + 1))
    with pytest.raises(ValueError, match="moved must have shape"):
        S.fit_to_surrogate(field, scene, dataclasses.replace(sur, splits=sur.splits // 2, n=sur.n))
