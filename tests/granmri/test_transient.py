"""Time-resolved MRI (granmri.transient, granmri.mri.displacement_field_per_step): the field of
every step, the stationarity test, MRI beside excavation."""

import numpy as np
import pandas as pd
import pytest
from scipy.special import erf

from granmri.fields import FieldError, add_steps, load_field, make_field, save_field, validate_field
from granmri.mri import displacement_field, displacement_field_per_step
from granmri.transient import excavation_comparison, stationarity, step_field, zones_per_step


def _toy(center=20.0, width=1.5):
    y = np.arange(0.5, 40, 1.0)
    z = np.array([10.0, 10.8, 11.6])
    D = 0.5 * (1 + erf((y[None, :] - center) / width)) * np.ones((z.size, 1))
    return make_field(y, z, D, source="toy")


# ------------------------------------------------------------------ the schema with a step dimension


def test_step_dimension_round_trip_and_refusals(tmp_path):
    f = _toy()
    D = np.stack([f["D"].values + 0.01 * k for k in range(3)])
    g = add_steps(f, [0, 1, 2], D, count_step=np.full(D.shape, 4))
    p = save_field(g, tmp_path / "f.nc")
    back = load_field(p)
    np.testing.assert_array_equal(back["step"].values, [0, 1, 2])
    np.testing.assert_allclose(back["D_step"].values, D)
    assert back["count_step"].dtype == np.int64 and back["D"].dims == ("z", "y")
    np.testing.assert_allclose(step_field(back, 2)["D"].values, D[2])
    # today's files stay valid; a step dimension needs its coordinate, integer and ascending
    validate_field(f)
    with pytest.raises(FieldError, match="coordinate 'step'"):
        validate_field(g.drop_vars("step"))
    with pytest.raises(FieldError, match="integer"):
        validate_field(g.assign_coords(step=[0.0, 0.5, 1.0]))
    with pytest.raises(FieldError, match="ascending"):
        validate_field(g.assign_coords(step=[0, 2, 1]))
    bad = g.copy()
    bad["D"] = g["D_step"]  # the average must stay D(z, y)
    with pytest.raises(FieldError, match="'D' has dims"):
        validate_field(bad)
    with pytest.raises(FieldError, match="shape"):
        add_steps(f, [0, 1], D)


# ------------------------------------------------------------------ binning per step


def test_per_step_binning_of_a_known_table():
    """Tracers on a fixed grid moving by 0.1 k * step in step k: every step's D is 0.1 k exactly,
    the average the mean; a link across a missing scan stays out of the steps."""
    rng = np.random.default_rng(0)
    n = 400
    y = rng.uniform(0.0, 10.0, n)
    z = 10.0 + rng.uniform(-0.39, 0.39, n)
    x = rng.uniform(0, 20, n)
    rows = []
    for k in range(5):
        rows.append(pd.DataFrame(dict(x=x + 2.5 * 0.1 * k * (k - 1) / 2 * 1.0, y=y, z=z, frame=k,
                                      particle=np.arange(n))))
    t = pd.concat(rows, ignore_index=True)
    # x_k = x + 2.5 * 0.1 * (0 + 1 + ... + (k - 1)): step k moves by 0.1 k * 2.5
    avg = displacement_field(t, step=2.5, cell_width=10.0, slice_z=[10.0], gradient_correction=False)
    ps = displacement_field_per_step(t, avg, step=2.5, min_count=3, gradient_correction=False)
    np.testing.assert_array_equal(ps["step"].values, [0, 1, 2, 3])
    for k in range(4):
        np.testing.assert_allclose(ps["D_step"].values[k], 0.1 * k, atol=1e-12)
    assert ps["count_step"].values.sum() == 4 * n
    np.testing.assert_allclose(avg["D"].values, 0.15, atol=1e-12)
    # scan 2 lost: steps 1 and 2 have no single-step links; the others keep theirs
    gap = t[t["frame"] != 2]
    ps2 = displacement_field_per_step(gap, avg, step=2.5, min_count=3, gradient_correction=False)
    np.testing.assert_array_equal(ps2["step"].values, [0, 3])
    np.testing.assert_allclose(ps2["D_step"].values[1], 0.3, atol=1e-12)
    with pytest.raises(ValueError, match="min_count"):
        displacement_field_per_step(t, avg, step=2.5, min_count=0)


# ------------------------------------------------------------------ the stationarity test


def _zones(rng, n=19, m=12, K=0, amp=0.0, rho=0.6, sd=0.1):
    """Zone centres and widths of n steps at m heights: AR(1) noise between steps (successive
    steps share tracers), a width larger by amp * (1 - k / K) in the first K steps."""
    e = np.zeros((n, m, 2))
    e[0] = rng.normal(0, sd, (m, 2))
    for k in range(1, n):
        e[k] = rho * e[k - 1] + np.sqrt(1 - rho ** 2) * rng.normal(0, sd, (m, 2))
    rows = []
    for k in range(n):
        a = max(0.0, 1 - k / K) if K else 0.0
        for j in range(m):
            rows.append(dict(step=k, z=0.8 * j, center=20 + e[k, j, 0], width=1.0 + amp * a + e[k, j, 1],
                             center_err=sd, width_err=sd, n=30, ok=True))
    return pd.DataFrame(rows)


def test_false_alarm_rate_of_stationary_series():
    """25 stationary series with correlated noise: false alarms at alpha = 0.05 stay within
    4 sigma of the binomial mean (1.25 +- 1.1); a test that ignored the correlation between
    steps or the scale's noise fires in a third of them.  docs/test-tolerances.md row
    "transient: false alarms of 25 stationary series" (seeds 0..9)."""
    ends = false_alarm_ends(5)
    assert sum(e > 0 for e in ends) <= 5, ends


def false_alarm_ends(seed):
    """The detected ends of 25 stationary series (rng seed ``seed``), alpha = 0.05."""
    rng = np.random.default_rng(seed)
    return [stationarity(_zones(rng), n_boot=0, n_null=100, seed=i).end for i in range(25)]


def transient_decision(seed):
    """stationarity (n_null 400, n_boot 50, seed 1) of a 4-step transient of amplitude 1 mm in
    the width (rng seed ``seed``): (zones, result, truth of the change's error)."""
    rng = np.random.default_rng(seed)
    z = _zones(rng, K=4, amp=1.0)
    st = stationarity(z, seed=1, n_null=400, n_boot=50)
    return z, st, 0.1 * np.sqrt(1 + 1 / (19 - st.end))


def test_transient_end_and_amplitude():
    """docs/test-tolerances.md rows "transient: ..." (seeds 0..9)."""
    z, st, truth = transient_decision(6)
    assert abs(st.end - 4) <= 1 and st.p_value < 0.01
    assert 0 <= st.end_err < 1.5 and st.end_interval[0] <= st.end <= st.end_interval[1] + 1
    assert st.end_support >= 0.5  # the bootstrap reproduces the end (0.92-1.0 over rng seeds 0-5)
    # the first step's width departs by amp = 1 mm at every height, its centre not
    np.testing.assert_allclose(st.width_change, 1.0, atol=5 * 0.1)
    # centre amplitude 0.108 +- 0.019 mm over rng seeds 0..9: bar mean + 4 sd
    assert abs(st.amplitude_width - 1.0) < 0.15 and st.amplitude_center < 0.184
    # the change's error: the scatter of the stationary steps (sd 0.1) times sqrt(1 + 1/m),
    # m the stationary steps.  Per height it is a MAD over few correlated steps (log spread
    # 0.37); their median over the 12 heights / that truth is 0.953 +- 0.11 over seeds 0..9
    # (docs/test-tolerances.md row "transient: median width-change error / truth"; the bar is
    # 4 sigma; 0.797 +- 0.12 while the first third of the stationary steps was trimmed a second
    # time).  Estimated from all steps, the transient inflated it to 1.6x (seeds 0, 2, 8, 9
    # of 0-9 failed the old bar of 0.3 per height).
    assert np.all(np.isfinite(st.width_change_err)) and np.all(st.width_change_err > 0)
    assert 0.52 <= np.median(st.width_change_err) / truth <= 1.38
    d = st.to_dict()
    assert d["end"] == st.end and len(d["width_change_mm"]) == 12


def test_change_errors_come_from_every_stationary_step():
    """The errors of the first step's change are the scatter of all the stationary steps: the
    same steps in reverse order (the same differences at every lag) give the same errors and
    the same end.  While _standardize trimmed the first third of the stationary part a second
    time, they depended on which steps came first (a reversal moved them by up to 200 % at rng
    seed 6)."""
    z, st, _ = transient_decision(6)
    last = int(z["step"].max())
    late = z["step"] >= st.end
    rev = z.assign(step=np.where(late, last + st.end - z["step"], z["step"])).sort_values(["step", "z"])
    back = stationarity(rev.reset_index(drop=True), seed=1, n_null=400, n_boot=50)
    assert back.end == st.end
    np.testing.assert_allclose(back.width_change_err, st.width_change_err, rtol=1e-9)
    np.testing.assert_allclose(back.center_shift_err, st.center_shift_err, rtol=1e-9)


def test_stationarity_refuses_what_it_cannot_test():
    rng = np.random.default_rng(7)
    with pytest.raises(ValueError, match="at least 4"):
        stationarity(_zones(rng, n=3), n_null=200)
    with pytest.raises(ValueError, match="alpha"):
        stationarity(_zones(rng), alpha=0.0)
    with pytest.raises(ValueError, match="n_null"):
        stationarity(_zones(rng), alpha=0.05, n_null=10)
    z = _zones(rng)
    z["ok"] = False
    with pytest.raises(ValueError, match="no height"):
        stationarity(z, n_null=200)


def test_zones_per_step_of_a_moving_zone():
    f = _toy()
    D = np.stack([_toy(center=18.0 + k)["D"].values for k in range(4)])
    zt = zones_per_step(add_steps(f, np.arange(4), D, count_step=np.full(D.shape, 5)))
    assert len(zt) == 4 * 3 and zt["ok"].all()
    np.testing.assert_allclose(zt.groupby("step")["center"].mean().to_numpy(), 18.0 + np.arange(4), atol=1e-3)
    np.testing.assert_allclose(zt["width"], 1.5, atol=1e-3)
    with pytest.raises(ValueError, match="no step dimension"):
        zones_per_step(f)


# ------------------------------------------------------------------ MRI beside excavation


def test_excavation_comparison_of_a_known_transient():
    """The transient's steps and the stationary steps as fields: the excavation of the same
    shear (the steps' integral) differs from the stationary field by exactly the part the
    transient explains."""
    from granmri.transient import PerStepResult, Stationarity

    f = _toy()
    start = _toy(center=23.0)["D"].values
    n, K = 10, 3
    Dk = np.stack([start + (f["D"].values - start) * min(k / K, 1) for k in range(n)])
    ps_field = add_steps(f, np.arange(n), Dk)
    tr = make_field(f["y"].values, f["z"].values, Dk[:K].mean(axis=0), source="transient steps")
    st = Stationarity(end=K, end_err=0.0, end_interval=(K, K), alpha=0.05, p_value=0.001, threshold=1.0,
                      statistic=np.zeros(n - 1), steps=np.arange(n), n_features=6, center_shift=np.zeros(3),
                      center_shift_err=np.zeros(3), width_change=np.zeros(3), width_change_err=np.zeros(3),
                      heights=f["z"].values, amplitude_center=3.0, amplitude_width=0.0)
    ps = PerStepResult(field=ps_field, zones=pd.DataFrame(), stationarity=st, stationary=f, transient=tr, along="y",
                       seconds=0.0)
    exc = make_field(f["y"].values, f["z"].values, Dk.mean(axis=0), source="excavation of the same shear")
    c = excavation_comparison(ps, exc, step=2.5)
    assert c.shear == pytest.approx(25.0) and c.end == K
    np.testing.assert_allclose(c.maps["integral"].values, exc["D"].values, atol=1e-12)
    assert c.rms_residual < 1e-12 and c.explained == pytest.approx(1.0) and c.rms_difference > 0.02
    # an excavation sheared twice as far: the transient weighs half
    exc2 = make_field(f["y"].values, f["z"].values, f["D"].values + 0.5 * (Dk.mean(axis=0) - f["D"].values),
                      source="longer shear")
    c2 = excavation_comparison(ps, exc2, step=2.5, shear=50.0)
    assert c2.rms_residual < 1e-12
    np.testing.assert_allclose(c2.rms_transient, 0.5 * c.rms_transient)
    with pytest.raises(ValueError, match="shear"):
        excavation_comparison(ps, exc, step=2.5, shear=5.0)  # shorter than the transient's 3 x 2.5 mm


def test_excavation_comparison_reads_a_finer_field_as_cell_means():
    """An excavation field finer than the MRI cells is read as the cells see it, averaged over
    each cell (granmri.fields.cell_means, as granmri.compare does), not at the cell centres:
    a step at y = 20.3 mm, narrower than the 1 mm cells, fills 0.7 of the cell 20..21 mm, and
    an MRI field holding exactly those fractions differs from it by nothing (point values at
    the centres differed by 0.3 in that cell, an RMS difference of 0.047 over the 40 columns)."""
    from granmri.transient import PerStepResult, Stationarity

    f = _toy()
    y = f["y"].values
    frac = np.clip(y + 0.5 - 20.3, 0.0, 1.0)  # the share of each 1 mm cell above the step
    mri = make_field(y, f["z"].values, frac[None, :] * np.ones((f["z"].size, 1)), source="cell fractions")
    yf, zf = np.linspace(0.0, 40.0, 4001), np.linspace(9.6, 12.0, 13)
    exc = make_field(yf, zf, 0.5 * (1 + erf((yf[None, :] - 20.3) / 0.002)) * np.ones((zf.size, 1)),
                     source="a sharp excavation step")
    n = 6
    st = Stationarity(end=0, end_err=0.0, end_interval=(0, 0), alpha=0.05, p_value=0.5, threshold=1.0,
                      statistic=np.zeros(n - 1), steps=np.arange(n), n_features=3, center_shift=np.zeros(3),
                      center_shift_err=np.zeros(3), width_change=np.zeros(3), width_change_err=np.zeros(3),
                      heights=f["z"].values, amplitude_center=0.0, amplitude_width=0.0)
    ps = PerStepResult(field=add_steps(mri, np.arange(n), np.stack([mri["D"].values] * n)), zones=pd.DataFrame(),
                       stationarity=st, stationary=mri, transient=None, along="y", seconds=0.0)
    c = excavation_comparison(ps, exc, step=2.5)
    np.testing.assert_allclose(c.maps["excavation"].sel(y=20.5).values, 0.7, atol=2e-3)
    assert c.rms_difference < 1e-3 and c.n_cells == 3 * y.size, c


def test_per_step_refuses_a_series_without_steps():
    from granmri.mri import MRIResult
    from granmri.transient import analyze_per_step

    f = _toy()
    one_scan = pd.DataFrame(dict(x=[1.0, 2.0], y=[3.0, 4.0], z=[10.0, 10.0], frame=[0, 0], particle=[-1, -1]))
    res = MRIResult(field=f, tracks=one_scan, links=pd.DataFrame(), summary=dict(step_mm=2.5))
    with pytest.raises(ValueError, match="fewer than 2 scans"):
        analyze_per_step(res)
    with pytest.raises(ValueError, match="no link"):
        displacement_field_per_step(one_scan, f, step=2.5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_late_marginal_crossing_is_flagged_by_its_bootstrap(seed):
    """A benchmark series (transient_data/README.md: a true transient of 4 steps) whose
    detection ends at step 15, one late step crossing the threshold by a little: its
    bootstrap replicates end at steps 4-5, so the end's support (replicates within one
    step of it) is 0.24-0.34 over bootstrap seeds 0-5 (0.06-0.18 while the stationary
    steps were trimmed twice), below the 1/2 at which analyze_per_step warns; on the
    clean transient of test_transient_end_and_amplitude it is 0.92-1.0 over rng seeds 0-5.  Catches an end reported with a small error
    where its own bootstrap disagrees with it."""
    from pathlib import Path

    z = pd.read_csv(Path(__file__).parent / "transient_data" / "zones_bench_seed0.csv")
    st = stationarity(z, seed=seed, n_null=400, n_boot=50)
    assert st.end == 15
    assert st.end_support < 0.5
    assert st.end_interval[0] <= 5
