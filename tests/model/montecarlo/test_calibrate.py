"""a/d calibration: recover the a/d a synthetic measured field was made with."""

import numpy as np
import pytest

from model import load_scene
from model.montecarlo.calibrate import calibrate_a_over_d, mean_zone_width
from model.montecarlo.ensemble import run


def _glass(ad):
    s = load_scene("split_glass")
    mats = s.to_dict()["materials"]
    mats["glass"]["a_over_d"] = ad
    return s.replace(materials=mats)


def test_recovers_the_a_over_d_of_a_synthetic_field():
    """A field made with a/d = 1.6 (a coarse stand-in for 0.42 at scale 3.8) is fitted
    back from trials 0.8, 1.6, 3.2 made with other seeds, each 5 sub-ensembles of 50
    realizations on their own mesh (their jackknife is the trials' error).

    The stand-in truth is itself one Monte Carlo ensemble (400 realizations on 10 meshes):
    its width is off that of the mean ensemble by its own meshes' disorder, which the
    calibration's error does not hold (a real experiment has no such term, and the rows'
    scatter of one field cannot see it).  The miss is read against the error with that
    term added in quadrature to the measured width's error (``TRUTH_WIDTH_SD``)."""
    truth = 1.6
    cal = recovered_a_over_d(99, 5)  # rows "a/d 1.6 recovered ..." of docs/test-tolerances.md
    assert cal.material == "glass" and cal.groups == 5
    assert cal.exponent > 0.1                       # wider zones on coarser meshes
    # the stand-in's width is the ensemble's (rows "stand-in truth's width ...")
    assert abs(cal.width_measured / TRUTH_WIDTH - 1) < TRUTH_WIDTH_BAR
    # the error with the truth's own term covers the miss (3 sigma: the pull is -0.07 +- 1.0,
    # -2.14..1.99, over seeds 0-29; against the quoted error alone its sd is 1.8) and the calibration's own error is informative (the widths' errors
    # divided by the exponent, about 0.3)
    assert abs(cal.a_over_d - truth) < 3 * error_with_truth_term(cal)
    assert 0 < cal.a_over_d_err_trials < cal.a_over_d_err < 0.3 * truth
    assert cal.a_over_d == pytest.approx(truth, rel=REL_BAR)
    assert list(cal.trials.columns) == ["a_over_d", "width", "width_err", "width_err_rows"]
    # the simulated width grows monotonically with a/d
    assert np.all(np.diff(cal.trials["width"]) > 0)


TRUTH_WIDTH = 6.40
"""Mean zone width (mm, z = 6.8-27.2 mm) of the stand-in truth, run(_glass(1.6), 400,
grid=0.5, mesh_policy="pool:10"): 6.396 +- 0.034 over ensemble seeds 100-159 (6.381 +- 0.042
over seeds 0-29)."""

TRUTH_WIDTH_SD = 0.040
"""The stand-in truth's own relative width spread beyond the rows' error the calibration
already holds: over ensemble seeds 100-159 (not the benchmark's 0-29) the width's relative
sd is 0.0408 +- 0.0038 and the rows' error 0.0090 (rms), so sqrt(0.0408^2 - 0.0090^2) =
0.040 (seeds 0-29: 0.0356 and 0.0093, 0.034; benchmarks/bench_calibration_bias.py, part
"truth").  In a/d it is 0.040 / exponent (0.36),
about 11 % of the truth, as large as the calibration's own error (13 %)."""

TRUTH_WIDTH_BAR = 0.14
"""|width / TRUTH_WIDTH - 1| of the stand-in truth: 4 sd of its spread over ensemble seeds 0-29
(-0.003 +- 0.036, -0.098..0.060); 3.4 sd of seeds 100-159's (0.041)."""

REL_BAR = 0.47
"""|a/d / 1.6 - 1|: 3 sd of its spread over ensemble seeds 0-29 (0.018 +- 0.158, -0.21..0.36)."""


def error_with_truth_term(cal):
    """The a/d error of ``cal`` (a :class:`model.montecarlo.calibrate.Calibration` of the
    stand-in) with the stand-in truth's own width term ``TRUTH_WIDTH_SD`` added in
    quadrature to the measured width's error, propagated through the same fit."""
    from model.montecarlo.calibrate import fit_power_law

    w = cal.width_measured
    return fit_power_law(cal.trials, w, float(np.hypot(cal.width_measured_err, TRUTH_WIDTH_SD * w)))[1]


def recovered_a_over_d(seed, cal_seed):
    """calibrate_a_over_d of a split_glass field made with a/d = 1.6 (n = 400, ensemble seed
    ``seed``) from trials 0.8, 1.6, 3.2 (n = 250 in 5 groups, seed ``cal_seed``).  Also
    used by benchmarks/bench_test_tolerances.py."""
    measured = run(_glass(1.6), 400, seed=seed, grid=0.5, mesh_policy="pool:10", progress=False).field
    return calibrate_a_over_d(measured, _glass(0.42), trial_values=(0.8, 1.6, 3.2), n=250, seed=cal_seed, groups=5)


def recovery_errors(seed):
    """How :func:`recovered_a_over_d` at ensemble seed ``seed`` (trial seed 1000 + ``seed``)
    misses the true a/d 1.6: ``pull`` against :func:`error_with_truth_term`, ``pull_quoted``
    against the quoted error, ``err`` the quoted error / 1.6, ``rel`` a/d / 1.6 - 1,
    ``truth_w`` the stand-in truth's width / ``TRUTH_WIDTH`` - 1, ``exponent`` and ``trials``
    (the trials' share of the error).  Also used by benchmarks/bench_test_tolerances.py and
    benchmarks/bench_calibration_bias.py (part ``standin``)."""
    c = recovered_a_over_d(seed, 1000 + seed)
    return dict(pull=(c.a_over_d - 1.6) / error_with_truth_term(c), pull_quoted=(c.a_over_d - 1.6) / c.a_over_d_err,
                err=c.a_over_d_err / 1.6, rel=c.a_over_d / 1.6 - 1, truth_w=c.width_measured / TRUTH_WIDTH - 1,
                exponent=c.exponent, trials=c.a_over_d_err_trials / c.a_over_d_err)


def test_zone_width_grows_with_a():
    """Row "zone width ratio, a/d 3.2 over 0.8 ..." of docs/test-tolerances.md (ensemble
    seeds 0-9)."""
    assert width_ratio(1) > WIDTH_RATIO_BAR


WIDTH_RATIO_BAR = 1.3


def width_ratio(seed):
    """Mean zone width (z 8-26 mm) of split_glass ensembles (n = 150, ensemble seed
    ``seed``) with a/d 3.2 over that with a/d 0.8.  Also used by
    benchmarks/bench_test_tolerances.py."""
    w = [mean_zone_width(run(_glass(ad), 150, seed=seed, grid=0.5, progress=False).field, (8, 26)).width
         for ad in (0.8, 3.2)]
    return w[1] / w[0]


def test_bad_input_is_refused():
    closed = load_scene("closed_h10")
    f = run(_glass(3.2), 10, seed=1, grid=1.0, progress=False).field
    with pytest.raises(ValueError, match="open"):
        calibrate_a_over_d(f, closed)
    with pytest.raises(ValueError, match="no material"):
        calibrate_a_over_d(f, _glass(3.2), material="steel")
    with pytest.raises(ValueError, match="trial_values"):
        calibrate_a_over_d(f, _glass(3.2), trial_values=(1.0,))
    with pytest.raises(ValueError, match="groups"):
        calibrate_a_over_d(f, _glass(3.2), groups=1)
    with pytest.raises(ValueError, match="n .realizations"):
        calibrate_a_over_d(f, _glass(3.2), n=5, groups=10)


def test_material_rows_are_where_the_zone_runs_inside_the_material():
    """A zone rising from the split at slope dz/dy = 2 across open_y066's interface
    (y = 26.6 mm) with erf width 0.8 mm: its profile lies in the corundum (y < 26.6) up to
    z = 2 (6.6 - w_fit) and in the glass from z = 2 (6.6 + w_fit), each cut to 0.2-0.8 H;
    a material the zone never runs in is refused."""
    from granmri.profiles import erf_step, zone_table
    from model.montecarlo.calibrate import material_z_range
    from tests.model.fit_fields import _noisy

    sc = load_scene("open_y066")
    y = np.arange(0.25, sc.width, 0.5)
    z = np.arange(0.5, sc.height, 1.0)
    # to one row of the field (1 mm); rows "material rows ..." of docs/test-tolerances.md
    for miss in material_row_errors(4):
        assert abs(miss) < 1.0
    vertical = _noisy(sc, y, z, erf_step(y[None, :], np.full_like(z, sc.split)[:, None], 0.8), 2000, 4)
    vertical = _noisy(sc, y, z, erf_step(y[None, :], np.full_like(z, sc.split)[:, None], 0.8), 2000, 4)
    with pytest.raises(ValueError, match="glass"):
        material_z_range(vertical, sc, "glass")


def material_row_errors(seed):
    """material_z_range on the zone of test_material_rows_are_where_the_zone_runs_inside_the_material
    (noise seed ``seed``): the four misses (mm) of the corundum's and the glass's z range
    against 0.2 H, 2 (6.6 - w), 2 (6.6 + w) and 0.8 H (w the erf fit's median width).
    Also used by benchmarks/bench_test_tolerances.py."""
    from granmri.profiles import erf_step, zone_table
    from model.montecarlo.calibrate import material_z_range
    from tests.model.fit_fields import _noisy

    sc = load_scene("open_y066")
    y = np.arange(0.25, sc.width, 0.5)
    z = np.arange(0.5, sc.height, 1.0)
    ds = _noisy(sc, y, z, erf_step(y[None, :], (sc.split + 0.5 * z)[:, None], 0.8), 2000, seed)
    w = float(np.median(zone_table(ds, along="y", fix_levels=True)["width"]))   # the erf fit's width
    (lo1, hi1), (lo2, hi2) = material_z_range(ds, sc, "corundum"), material_z_range(ds, sc, "glass")
    return (lo1 - 0.2 * sc.height, hi1 - 2 * (6.6 - w), lo2 - 2 * (6.6 + w), hi2 - 0.8 * sc.height)


def test_power_law_fit_follows_a_curved_law():
    """Trials on a law whose exponent grows with a/d (log w quadratic in log a/d, as the
    Monte Carlo's): the a/d of a width between two trials is found exactly, where one power
    through the three trials misses it by several per cent; the error is the width's
    relative error over the local exponent."""
    import pandas as pd

    from model.montecarlo.calibrate import fit_power_law

    def law(ad):
        x = np.log(ad / 0.42)
        return 3.1 * np.exp(0.36 * x + 0.055 * x ** 2)

    ads = np.array([0.21, 0.42, 0.84])
    tab = pd.DataFrame({"a_over_d": ads, "width": law(ads), "width_err": 0.001 * law(ads)})
    for truth in (0.3, 0.45, 0.7):
        ad, err, k = fit_power_law(tab, law(truth), 0.01 * law(truth))
        assert ad == pytest.approx(truth, rel=1e-6)
        slope = 0.36 + 2 * 0.055 * np.log(truth / 0.42)
        assert k == pytest.approx(slope, rel=1e-6)
        assert err == pytest.approx(truth * np.hypot(0.01, 0.001 * 0.75) / slope, rel=0.3)
    with pytest.raises(ValueError, match="grow"):
        fit_power_law(tab.assign(width=tab["width"][::-1].to_numpy()), 3.0, 0.03)


def test_trials_run_at_the_mesh_scale_asked():
    """A stand-in ensemble whose zone width is 1.2 (scale a/d)^0.4 mm (scale multiplies a):
    a field made at scale 2 with a/d 0.42 is recovered as 0.42 by trials at scale 2, and as
    0.84 (the same a) by trials at scale 1.  Rows "stand-in trials at the mesh scale ..."
    of docs/test-tolerances.md (noise seeds 0-9)."""
    e = mesh_scale_trials(99)
    assert abs(e["at2_rel"]) < STAND_IN_BARS["at2_rel"] and abs(e["at2_pull"]) < 3
    assert abs(e["at1_rel"]) < STAND_IN_BARS["at1_rel"]
    assert abs(e["exponent"] - 0.4) < STAND_IN_BARS["exponent"]


STAND_IN_BARS = {"at2_rel": 0.03, "at1_rel": 0.03, "exponent": 0.0074}  # exponent: 4-sigma bound (was 0.05)


def mesh_scale_trials(seed, cal_seed=0):
    """calibrate_a_over_d of a stand-in field (noise seed ``seed``) with ensemble.run
    replaced by noisy erf fields of width 1.2 (scale a/d)^0.4 mm (trial seeds from
    ``cal_seed``): dict of at2_rel, at2_pull (trials at scale 2: a/d / 0.42 - 1 and
    (a/d - 0.42) / error), at1_rel (trials at scale 1: a/d / 0.84 - 1) and exponent (at
    scale 2).  Also used by benchmarks/bench_test_tolerances.py."""
    from types import SimpleNamespace

    from granmri.profiles import erf_step
    from model.montecarlo import ensemble
    from tests.model.fit_fields import _noisy

    sc = _glass(0.42)
    y = np.arange(0.25, sc.width, 0.5)
    z = np.arange(0.5, sc.height, 1.0)

    def field(ad, scale, seed):
        return _noisy(sc, y, z, erf_step(y[None, :], sc.split + 0.2 * z[:, None], 1.2 * (scale * ad) ** 0.4),
                      4000, seed)

    def fake_run(scene, n, *, seed=0, scale=1.0, **kw):
        return SimpleNamespace(field=field(scene.material("glass").a_over_d, scale, seed))

    real = ensemble.run
    ensemble.run = fake_run
    try:
        measured = field(0.42, 2.0, seed)
        at2 = calibrate_a_over_d(measured, sc, scale=2.0, n=10, groups=2, seed=cal_seed)
        at1 = calibrate_a_over_d(measured, sc, trial_values=(0.42, 0.84, 1.68), n=10, groups=2, seed=cal_seed)
    finally:
        ensemble.run = real
    return dict(at2_rel=at2.a_over_d / 0.42 - 1, at2_pull=(at2.a_over_d - 0.42) / at2.a_over_d_err,
                at1_rel=at1.a_over_d / 0.84 - 1, exponent=at2.exponent)


def test_pooled_width_error_sees_an_offset_common_to_all_rows():
    """Sub-ensembles whose zones differ in width by an offset common to all their rows (as
    a mesh's disorder makes them): the jackknife error of the pooled width is the groups'
    standard error, SD(w_g) / sqrt(G) (exact for an estimator linear in the groups, to a
    few per cent for the pooled erf fit at 3 % spread), while the rows' scatter of the
    pooled field, which sees only row-to-row noise, is several times smaller.  Any seed."""
    from granmri.profiles import erf_step
    from model.montecarlo.calibrate import pooled_zone_width, subensemble_seeds
    from tests.model.fit_fields import _noisy

    sc = _glass(0.42)
    y = np.arange(0.25, sc.width, 0.5)
    z = np.arange(8.5, 26.0, 2.0)
    rng = np.random.default_rng(11)
    G = 8
    w = 2.0 * (1 + 0.03 * rng.standard_normal(G))
    fields = [_noisy(sc, y, z, erf_step(y[None, :], sc.split + 0.2 * z[:, None], wg), 20000, s)
              for wg, s in zip(w, subensemble_seeds(3, 0, G))]
    zw, rows_err = pooled_zone_width(fields, [100] * G, (8, 26))
    se = w.std(ddof=1) / np.sqrt(G)
    assert zw.width == pytest.approx(w.mean(), abs=2 * se)
    assert zw.sem == pytest.approx(se, rel=0.15)
    assert rows_err < 0.5 * zw.sem
    with pytest.raises(ValueError, match="2 sub-ensembles"):
        pooled_zone_width(fields[:1], [100], (8, 26))
    # every sub-ensemble its own seed, none a small integer (a truth's)
    seeds = subensemble_seeds(1, 0, 10) + subensemble_seeds(1, 1, 10) + subensemble_seeds(2, 0, 10)
    assert len(set(seeds)) == 30 and min(seeds) > 1000


def test_pooled_sub_ensembles_are_one_ensemble_of_all_their_realizations(tmp_path):
    """pool_fields: one field comes back unchanged (D, D_sem, count, band_density of
    ensemble.run); two are their realizations together: D and band_density weighted by the
    counts, count the sum N, D_sem the binomial sqrt(D (1 - D) / (N - 1)) of run.  A pool of
    sub-ensembles with 32-bit seeds (subensemble_seeds) saves as a field (a seed above 2^31
    is no netCDF-3 attribute)."""
    from granmri.fields import load_field, save_field
    from model.montecarlo.calibrate import pool_fields, subensembles

    sc = _glass(3.2)
    a = run(sc, 12, seed=1, grid=1.0).field
    b = run(sc, 20, seed=2, grid=1.0).field
    one = pool_fields([a], [12])
    for v in ("D", "D_sem", "count", "band_density"):
        np.testing.assert_allclose(one[v].values, a[v].values, rtol=1e-12, atol=0)
    ab = pool_fields([a, b], [12, 20])
    D = (12 * a["D"].values + 20 * b["D"].values) / 32
    np.testing.assert_allclose(ab["D"].values, D, rtol=1e-12)
    np.testing.assert_allclose(ab["band_density"].values,
                               (12 * a["band_density"].values + 20 * b["band_density"].values) / 32, rtol=1e-12)
    np.testing.assert_allclose(ab["D_sem"].values, np.sqrt(D * (1 - D) / 31), rtol=1e-12)
    assert int(ab["count"].max()) == 32 == ab.attrs["n_realizations"]
    assert 0 < (D * (1 - D)).max()        # the fields are not trivially 0 / 1
    with pytest.raises(ValueError, match="count"):
        pool_fields([a, b], [12])
    fields, sizes = subensembles(sc, 6, groups=2, seed=30, grid=1.0)
    assert sizes == [3, 3] and max(f.attrs["seed"] for f in fields) > 2**31   # this set's seeds
    save_field(pool_fields(fields, sizes), tmp_path / "pooled.nc")
    back = load_field(tmp_path / "pooled.nc")
    assert back.attrs["n_realizations"] == 6 and "seed" not in back.attrs


def test_trials_are_read_on_the_measured_cells():
    """A zone of erf width 2 mm measured on 1 mm cells (the cell means of the step, as an
    MRI's cells hold the mean of their tracers; two cells empty) is 2 % wider than the step
    itself (to first order the step's variance w^2 / 2 grows by 1/12 mm^2: sqrt(1 + 2 / 12 / 4) - 1).  Trials on a
    0.25 mm grid read with ``like`` = the measured field give its width to the fit's
    precision; read at their own points they miss it by the cells' widening."""
    from granmri.fields import make_field, measured_cell_means
    from granmri.profiles import erf_step
    from model.montecarlo.calibrate import mean_zone_width, pooled_zone_width

    sc = _glass(0.42)
    yf = np.arange(0.125, sc.width, 0.25)
    z = np.arange(8.5, 26.0, 1.0)
    fine = make_field(yf, z, erf_step(yf[None, :], sc.split + 0.2 * z[:, None], 2.0), scene=sc)
    yc = np.arange(0.5, sc.width, 1.0)
    coarse = make_field(yc, z, np.zeros((z.size, yc.size)), scene=sc)
    measured = measured_cell_means(fine[["D"]], coarse)
    measured["D"][3, 20] = np.nan
    measured["D"][7, 21] = np.nan
    w_meas = mean_zone_width(measured, (8, 26)).width
    read, _ = pooled_zone_width([fine, fine], [10, 10], (8, 26), like=measured)
    point, _ = pooled_zone_width([fine, fine], [10, 10], (8, 26))
    assert read.width == pytest.approx(w_meas, rel=1e-6)
    # to first order (2.1 %); the erf fit of the box-averaged profile, no longer an erf, reads 2.3 %
    assert w_meas / point.width - 1 == pytest.approx(np.sqrt(1 + 2 / 12 / 4) - 1, rel=0.2)


def test_a_second_calibration_reuses_the_trials():
    """With a ``trial_cache`` the second calibration of the same scene and material (another
    measured field, other rows) runs no ensemble and reads the same trial fields; other
    settings (n) run their own."""
    from types import SimpleNamespace

    from granmri.profiles import erf_step
    from model.montecarlo import ensemble
    from tests.model.fit_fields import _noisy

    sc = _glass(0.42)
    y = np.arange(0.25, sc.width, 0.5)
    z = np.arange(0.5, sc.height, 1.0)
    calls = []

    def fake_run(scene, n, *, seed=0, scale=1.0, **kw):
        calls.append(seed)
        w = 1.2 * (scale * scene.material("glass").a_over_d) ** 0.4
        return SimpleNamespace(field=_noisy(sc, y, z, erf_step(y[None, :], sc.split + 0.2 * z[:, None], w), 4000, seed))

    m1 = _noisy(sc, y, z, erf_step(y[None, :], sc.split + 0.2 * z[:, None], 1.2 * 0.84 ** 0.4), 4000, 5)
    m2 = _noisy(sc, y, z, erf_step(y[None, :], sc.split + 0.2 * z[:, None], 1.2 * 0.84 ** 0.4), 4000, 6)
    cache = {}
    real = ensemble.run
    ensemble.run = fake_run
    try:
        c1 = calibrate_a_over_d(m1, sc, scale=2.0, n=10, groups=2, seed=3, trial_cache=cache)
        first = len(calls)
        c2 = calibrate_a_over_d(m2, sc, scale=2.0, n=10, groups=2, seed=3, trial_cache=cache, z_range=(10, 30))
        again = len(calls) - first
        calibrate_a_over_d(m2, sc, scale=2.0, n=12, groups=2, seed=3, trial_cache=cache)
    finally:
        ensemble.run = real
    assert first == 6 and again == 0 and len(calls) == 12 and len(cache) == 6
    assert c1.width_measured != c2.width_measured
    assert c1.a_over_d == pytest.approx(0.42, rel=0.05) and c2.a_over_d == pytest.approx(0.42, rel=0.05)
