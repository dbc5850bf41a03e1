"""model.fit: the zone of one experiment measured with errors, the model beside it, and
the friction ratio mu_h / mu_l estimated from fields the fitted function did not make
(straight critical-angle segments for the closed form; a finer narrow band for the path
fit; mixtures of two zones for the branch fractions)."""

import math
import time

import numpy as np
import pandas as pd
import pytest

from model import load_scene
from model.fit import (compare_experiment, fit_ratio_narrow_band, measure_experiment, ratio_from_angle,
                       split_profile, switch_position)
from model.narrow_band import narrow_band
from tests.model.fit_fields import RATIO, band_closed, open_zone, straight_closed


@pytest.mark.parametrize("seed", [0, 1])
def test_closed_form_ratio_on_straight_segments(seed):
    """A zone rising at the critical angle (straight, the paper's picture) with binomial
    noise: 1/sin(beta) gives mu_h/mu_l within its error bar (4 sigma) and within 3 %.
    docs/test-tolerances.md rows "fit, straight closed zone ..." (seeds 0..9)."""
    m, a = straight_closed_fit(seed)
    assert m.fraction.value == pytest.approx(1.0, abs=0.01)
    assert abs(a.value - RATIO) < 4 * a.error
    assert abs(a.value / RATIO - 1) < 0.00938  # 0.0002 +- 0.0023 over seeds 0..9: |mean| + 4 sd (0.009388; was 0.0094)
    assert 0 < a.error < 0.021  # 0.0111 +- 0.0025 over seeds 0..9: mean + 4 sd


def straight_closed_fit(seed):
    """(measurement, closed-form estimate) of closed_h10's straight zone, field seed ``seed``."""
    sc = load_scene("closed_h10")
    m = measure_experiment(straight_closed(sc, 10.0, seed=seed), sc, name="straight")
    return m, ratio_from_angle(m)


def band_fit(seed, band=None):
    """(measurement, narrow-band fit) of closed_h10's zone along a finer narrow band (0.6 mm,
    stencil 6; pass ``band`` to reuse it), field seed ``seed``."""
    sc = load_scene("closed_h10")
    band = narrow_band(sc, 0.6, stencil=6) if band is None else band
    m = measure_experiment(band_closed(sc, band.path, seed=seed), sc, name="band")
    return m, fit_ratio_narrow_band(m)


def test_band_fit_on_a_finer_narrow_band_field():
    """The narrow band solved finer (0.6 mm, stencil 6) than the fit solves it (1 mm,
    stencil 4), erf-smoothed and noisy: the path fit recovers 1.63 within its error bar
    (4 sigma) and 3 %, in less than 10 s; the closed form on the same (curved) zone reads
    it 3-4 % high, the curvature of the band under hydrostatic pressure.
    docs/test-tolerances.md rows "fit, narrow-band zone ..." (seeds 0..9)."""
    cpu = time.process_time()
    m, f = band_fit(3)
    cpu = time.process_time() - cpu   # CPU, not f.cost_s (wall): the bar must not move with the load
    e = f.estimate
    assert e.ok, e.note
    assert abs(e.value - RATIO) < 4 * e.error
    assert abs(e.value / RATIO - 1) < 0.0179  # 0.0033 +- 0.0037 over seeds 0..9: |mean| + 4 sd (0.01793; was 0.018)
    assert cpu < 10 and f.cost_s > 0
    assert ratio_from_angle(m).value / RATIO - 1 > 0.01


def test_branch_fraction_and_both_branches_of_a_split_closed_zone():
    """A closed cell's zone of which 40 % escaped and 60 % run flat 3 mm above the bottom: the
    fraction is 0.40 within 4 sigma (and 0.03), both centre lines are found in the middle
    columns, and the estimators refuse (the zone is not one branch).
    docs/test-tolerances.md rows "fit, split closed zone ..." (seeds 0..9)."""
    m = split_closed_measurement(5)
    f = m.fraction
    # -0.0009 +- 0.0017 over seeds 0..9 (bar |mean| + 4 sd); the reported error is about 15x
    # that scatter (pull sd 0.07), so 4 errors alone would allow 0.1
    assert abs(f.value - 0.4) < min(4 * f.error, 0.00756)  # (4-sigma bound 0.007565; was 0.0076)
    t = m.branches.table
    mid = t[(t["other"] > 20) & (t["other"] < 25)]
    assert mid["split"].all()
    # largest misses over the middle columns, seeds 0..9: 0.139 +- 0.095 (up to 0.326) and
    # 0.103 +- 0.034 mm; bars at mean + 4 sd (the upper 0.2389 -> 0.238; was 0.24)
    assert np.allclose(mid["centre_1"], 3.0, atol=0.5)
    assert np.abs(mid["centre_2"] - 12.5).max() < 0.238
    assert not ratio_from_angle(m).ok and "fraction" in ratio_from_angle(m).note
    assert not fit_ratio_narrow_band(m).estimate.ok


def split_closed_measurement(seed):
    """measure_experiment of closed_h125's zone, 40 % escaped and 60 % flat at 3 mm."""
    sc = load_scene("closed_h125")
    return measure_experiment(straight_closed(sc, 12.5, fraction=0.4, seed=seed, lower=3.0), sc, name="split")


def open_bent_measurement(seed):
    """measure_experiment of open_y094's zone, 30 % bent."""
    sc = load_scene("open_y094")
    return measure_experiment(open_zone(sc, fraction=0.3, seed=seed), sc, name="open")


def test_split_profile_single_step_stays_single():
    x = np.arange(0, 20, 0.5)
    from granmri.profiles import erf_step

    d = erf_step(x, 9.3, 1.2)
    sp = split_profile(x, d, np.full(x.size, 0.01))
    assert not sp.split and sp.centres[0] == pytest.approx(9.3, abs=0.01)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_split_profile_window_starting_inside_the_first_step(seed):
    """A profile whose window begins above most of its first step (an excavation's rows
    start 2.75 mm above the bottom, where closed_h11's staying branch lies): the two steps
    are still found, and the fraction is the plateau's (it was read as one 9 mm wide step,
    escaped fraction 1.000 +- 0.005 against a true 0.8).  Noise 0.02 on the 11 plateau
    points: q's error ~0.006, bar 0.03 (5 sigma)."""
    from granmri.profiles import erf_step

    x = np.arange(2.75, 20.0, 0.5)
    u = 0.2 * erf_step(x, 1.5, 1.5) + 0.8 * erf_step(x, 13.5, 1.5)
    u = u + np.random.default_rng(seed).normal(0, 0.02, x.size)
    assert u[0] > 0.1   # the window starts above the 10 % crossing
    sp = split_profile(x, 1 - u, np.full(x.size, 0.02), rising=False)
    assert sp.split and sp.fraction == pytest.approx(0.2, abs=0.03)
    assert sp.centres[1] == pytest.approx(13.5, abs=0.2)


def test_open_cell_bent_fraction_and_no_closed_form():
    """docs/test-tolerances.md row "fit, open bent fraction ..." (seeds 0..9)."""
    m = open_bent_measurement(2)
    # -0.0003 +- 0.0024 over seeds 0..9, bar |mean| + 4 sd 0.009897 -> 0.00989 (was 0.01; the
    # reported error is ~10x the scatter)
    assert abs(m.fraction.value - 0.3) < min(4 * m.fraction.error, 0.00989)
    assert not ratio_from_angle(m).ok and "open cell" in ratio_from_angle(m).note
    assert not fit_ratio_narrow_band(m).estimate.ok


def test_cell_mismatch_names_both():
    """An open-cell field against a closed scene is an error naming the field and the scene."""
    field = open_zone(load_scene("open_y066"), seed=0)
    with pytest.raises(ValueError) as err:
        measure_experiment(field, load_scene("closed_h10"), name="exp.nc")
    msg = str(err.value)
    assert "exp.nc" in msg and "closed_h10" in msg and "open_y066" in msg


def test_model_noise_counts_in_the_comparison():
    """The same zone measured twice (independent noise): every difference is within
    4 sigma of the combined error; a model shifted by 1 mm is flagged."""
    sc = load_scene("closed_h08")
    a = measure_experiment(straight_closed(sc, 8.0, seed=10, n=200), sc, name="a")
    b = measure_experiment(straight_closed(sc, 8.0, seed=11, n=200), sc, name="b")
    c = compare_experiment(a, b)
    assert c.centre_summary["verdict"] == "consistent", c.centre_summary
    assert all(q.verdict == "consistent" for q in c.quantities), [q.to_dict() for q in c.quantities]
    # the difference's error holds both errors
    row = c.centre.iloc[len(c.centre) // 2]
    assert row["error"] == pytest.approx(math.hypot(row["measured_err"], row["model_err"]))
    shifted = measure_experiment(straight_closed(sc, 9.0, seed=11, n=200), sc, name="shifted")
    assert compare_experiment(a, shifted).centre_summary["verdict"] == "differs"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_synthetic_fields_own_ensemble_noise_counts_in_the_comparison(seed):
    """A synthetic field is rendered from a finite Monte Carlo truth: its centre line
    carries the truth's own offsets (here as large as the model's, n_truth = n_model),
    which its small measurement error (an excavation's 0.025 mm) does not see.  Without
    ``own_noise`` the pulls' sd is sqrt(2) (closed_h08_mri and closed_h11_mri read
    "differs" at max |z| 4.1, 4.2 on fields rendered from their model); with it 1.  400
    columns: the sd's error 1/sqrt(800) = 0.035, bar 0.14 (4 sigma)."""
    from dataclasses import replace

    sc = load_scene("closed_h08")
    a = measure_experiment(straight_closed(sc, 8.0, seed=10, n=200), sc, name="a")
    rng = np.random.default_rng(seed)
    y = np.arange(400) * 0.1
    line = 5 + 0.1 * y
    s_meas, s_model = 0.025, 0.14
    truth = line + rng.normal(0, s_model, y.size)   # the truth's own ensemble (n_truth = n_model)
    meas = replace(a, centre=pd.DataFrame({"other": y, "centre": truth + rng.normal(0, s_meas, y.size),
                                           "error": np.full(y.size, s_meas)}))
    model = replace(a, centre=pd.DataFrame({"other": y, "centre": line + rng.normal(0, s_model, y.size),
                                            "error": np.full(y.size, s_model)}))
    without = compare_experiment(meas, model).centre["z"].std()
    assert without == pytest.approx(math.sqrt(2), abs=0.14 * math.sqrt(2))
    c = compare_experiment(meas, model, own_noise=1.0)
    assert c.centre["z"].std() == pytest.approx(1.0, abs=0.14)
    assert c.centre_summary["own_noise"] == 1.0
    with pytest.raises(ValueError, match="own_noise"):
        compare_experiment(meas, model, own_noise=-1)


def test_truth_realizations_from_meta_json(tmp_path):
    """The series fit reads a synthetic truth's realizations from meta.json beside its
    field; a measured field (no meta.json, or no record) has none."""
    from model.series_fit import truth_realizations

    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "meta.json").write_text('{"truth": {"realizations": 1000, "mesh_policy": "pool:10"}}')
    assert truth_realizations(tmp_path / "a" / "field.nc") == 1000
    assert truth_realizations(tmp_path / "field.nc") is None
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "meta.json").write_text('{"render": {}}')
    assert truth_realizations(tmp_path / "b" / "field.nc") is None
    # a real field beside a synthetic experiment's meta.json, a meta.json of another
    # experiment, a count that is not one: none of them gets the truth's noise
    assert truth_realizations(tmp_path / "a" / "real.nc") is None
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "meta.json").write_text('{"name": "other", "truth": {"realizations": 1000}}')
    assert truth_realizations(tmp_path / "c" / "field.nc") is None
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "meta.json").write_text('{"name": "d", "truth": {"realizations": true}}')
    assert truth_realizations(tmp_path / "d" / "field.nc") is None


def test_switch_position():
    e = switch_position([5, 8, 10, 11, 12.5, 14], [1, 1, 1, 0.8, 0.3, 0.0], [0.01] * 6)
    # linear between (11, 0.8) and (12.5, 0.3): 0.5 at 11.9
    assert e.value == pytest.approx(11.9)
    # error: the fractions' (0.4 and 0.6 of 0.01, through the slope) and the interpolation's:
    # probit(0.8) = 0.8416, probit(0.3) = -0.5244 put 1/2 at 11 + 1.5 * 0.8416 / 1.3660
    stat = math.hypot(0.4 * 0.01, 0.6 * 0.01) / (0.5 / 1.5)
    probit = 11 + 1.5 * 0.841621 / (0.841621 + 0.524401)
    assert e.error == pytest.approx(math.hypot(stat, probit - 11.9), rel=1e-5)
    assert not switch_position([3, 6.6], [1.0, 0.9], [0.01, 0.01], what="y").ok
    # MRI and excavation at the same thickness: one point, their weighted mean
    d = switch_position([11, 11, 12.5, 12.5], [0.7, 0.9, 0.3, 0.3], [0.02, 0.02, 0.01, 0.03])
    assert d.value == pytest.approx(11 + 0.3 / 0.5 * 1.5)


GAPPY_SEED = 4  # field and gap seed of gappy_ratio; benchmarks/bench_test_tolerances.py varies it over 0..9


def gappy_ratio(seed=GAPPY_SEED):
    """An MRI-like field: straight_closed (closed_h10, h = 10 mm, field seed ``seed``) with 6 %
    of the cells without a tracer (NaN, rng seed ``seed``) and empty rows above the packing
    (z > 30 mm), as analyze_mri.py writes it spanning the cell.  Returns (profiles kept /
    columns, ratio_from_angle's estimate).  Also used by benchmarks/bench_test_tolerances.py."""
    sc = load_scene("closed_h10")
    ds = straight_closed(sc, 10.0, seed=seed)
    D = ds["D"].values.copy()
    rng = np.random.default_rng(seed)
    D[rng.random(D.shape) < 0.06] = np.nan
    D[ds["z"].values > 30, :] = np.nan
    ds["D"] = (ds["D"].dims, D)
    m = measure_experiment(ds, sc, name="gappy")
    return len(m.centre) / ds["y"].size, ratio_from_angle(m)


def test_cells_without_data_do_not_lose_the_profiles():
    """The centre line of a field with empty cells and rows keeps most profiles and the
    closed form still recovers the ratio within 4 of its errors and GAPPY_REL; docs/test-tolerances.md
    rows "fit, gappy closed zone ..." (seeds 0..9)."""
    kept, a = gappy_ratio()
    assert kept >= 0.9
    assert abs(a.value - RATIO) < 4 * a.error and abs(a.value / RATIO - 1) < GAPPY_REL


GAPPY_REL = 0.0157  # 4-sigma bound over seeds 0..9: -0.0005 +- 0.0038 (was 0.03); the pull's sd is 0.42


def test_combine_counts_a_shared_systematic_error_once():
    """Two experiments of one scene share the systematic error measured on the same model
    field: it is not halved by averaging them; two scenes' systematics are independent."""
    from model.fit import Estimate, combine

    a = Estimate(1.605, math.hypot(0.01, 0.04))   # closer than their statistical errors: no Birge scaling
    b = Estimate(1.615, math.hypot(0.01, 0.04))
    same = combine([a, b], systematic=[0.04, 0.04], groups=["s", "s"])
    indep = combine([a, b], systematic=[0.04, 0.04], groups=["s", "t"])
    plain = combine([a, b])
    # GLS with cov = diag(stat^2) + sys^2 (all ones within a group): error^2 = stat^2/2 + sys^2
    assert same.value == pytest.approx(1.61)
    assert same.error == pytest.approx(math.hypot(0.01 / math.sqrt(2), 0.04), rel=1e-9)
    # independent groups: the plain weighted mean of the total errors
    assert indep.error == pytest.approx(plain.error, rel=1e-9) == pytest.approx(a.error / math.sqrt(2), rel=1e-9)
    assert indep.value == pytest.approx(plain.value)
    with pytest.raises(ValueError, match="systematic"):
        combine([a, b], systematic=[0.04])
    # errors that are all one shared systematic: no LinAlgError; agreeing estimates keep it
    # (the systematic is not halved), disagreeing ones are flagged by a huge Birge factor
    c = combine([Estimate(1.6, 0.1), Estimate(1.6, 0.1)], systematic=[0.1, 0.1], groups=["s", "s"])
    assert c.value == pytest.approx(1.6) and c.error == pytest.approx(0.1, rel=1e-6)
    d = combine([Estimate(1.6, 0.1), Estimate(1.7, 0.1)], systematic=[0.1, 0.1], groups=["s", "s"])
    assert d.value == pytest.approx(1.65) and d.error > 100 and "scaled" in d.note


def test_closed_form_systematic_from_the_model_field():
    """(a)'s systematic error on a geometry: the closed form on the model field of the same
    scene (ratio known) is 2 % low +- 1.5 %: sys = value x hypot(0.02, 0.015)."""
    from model.fit import Estimate
    from model.series_fit import _with_model_systematic

    e, sys_ = _with_model_systematic(Estimate(1.60, 0.01, "closed form"), Estimate(0.98 * RATIO, 0.015 * RATIO), RATIO)
    assert sys_ == pytest.approx(1.60 * 0.025, rel=1e-9)
    assert e.value == 1.60 and e.error == pytest.approx(math.hypot(0.01, 1.60 * 0.025), rel=1e-9)
    missing, s0 = _with_model_systematic(Estimate(1.60, 0.01, "closed form"), Estimate.missing("m", "no escape"), RATIO)
    assert not missing.ok and "model field" in missing.note and s0 == 0.0


def test_model_at_measured_cells_is_read_as_the_measurement():
    """A model zone narrower than the measured cells (erf width 0.4 mm on a 0.25 mm grid;
    cells 1 mm x 0.8 mm, as the MRI series'), measured as cells measure it: each cell the
    mean of 16 x 16 samples spread over it of the model's bilinear interpolant (not
    cell_means), and no data above z = 30 mm.  at_measured_cells gives those means (to
    the midpoint rule's 5e-4 over a cell: bar 1e-3) with the same empty cells, and the
    model read there has the measurement's zone width and centre line (bars 5 and 2 um,
    from that 5e-4 over the erf's slope of ~1 per mm); read at its own nodes it is 0.2 mm
    narrower (the cells' binning) and its D = 1/2 line 0.03 mm away."""
    from granmri.fields import make_field
    from granmri.profiles import erf_step
    from model.fit import at_measured_cells

    sc = load_scene("closed_h08")
    beta = math.asin(1 / RATIO)
    g = 0.25
    ym, zm = np.arange(g / 2, sc.width, g), np.arange(g / 2, sc.height, g)
    zc = np.minimum(8.0, np.minimum(ym, sc.width - ym) / math.tan(beta))
    model = make_field(ym, zm, 1 - erf_step(zm[:, None], zc[None, :], 0.4), np.full((zm.size, ym.size), 0.01),
                       scene=sc)
    yc, zcs, k = np.arange(0.5, sc.width, 1.0), np.arange(0.4, sc.height, 0.8), 16
    u = (np.arange(k) + 0.5) / k - 0.5
    Y, Z = (yc[:, None] + u[None, :]).ravel(), (zcs[:, None] + 0.8 * u[None, :]).ravel()
    Dm = model["D"].interp(y=Y, z=Z).values.reshape(zcs.size, k, yc.size, k).mean(axis=(1, 3))
    Dm[zcs > 30] = np.nan
    meas = make_field(yc, zcs, Dm, np.full(Dm.shape, 0.01), scene=sc)
    cells = at_measured_cells(model, meas)
    assert set(cells.data_vars) == {"D", "D_sem"}
    assert np.array_equal(np.isnan(cells["D"].values), np.isnan(Dm))
    assert np.nanmax(np.abs(cells["D"].values - Dm)) < 1e-3
    assert np.nanmax(np.abs(cells["D_sem"].values - 0.01)) < 1e-9
    a, b, c = (measure_experiment(f, sc) for f in (meas, cells, model))
    assert abs(b.mean_width.value - a.mean_width.value) < 0.005
    ca, cb = a.centre.set_index("other")["centre"], b.centre.set_index("other")["centre"]
    assert len(ca) == len(cb) >= 40 and np.max(np.abs(ca - cb)) < 0.002
    # what the cells change: read at the model's own nodes the zone is the erf's 0.4 mm
    assert a.mean_width.value - c.mean_width.value > 0.15
    cn = np.interp(ca.index, c.centre["other"], c.centre["centre"])
    assert np.max(np.abs(ca.values - cn)) > 0.02
