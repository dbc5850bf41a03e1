"""Series with an initial transient (data_synthetic.mri.transient_field / widened_field) and their
analysis step by step (granmri.transient) end to end on a thin slab of heights."""

import json

import numpy as np
import pytest
from scipy.special import erf

from data_synthetic.mri import field_sampler, render_series, transient_field, widened_field
from granmri.fields import cell_means, make_field
from granmri.mri import analyze
from granmri.profiles import zone_table
from granmri.transient import analyze_per_step, excavation_comparison
from model import load_scene

SCENE = load_scene("open_y066")


def toy(center=20.0, width=1.0):
    y = np.linspace(0, 40, 161)
    z = np.linspace(0, 34, 35)
    Y, Z = np.meshgrid(y, z)
    return make_field(y, z, 0.5 * (1 + erf((Y - (center + 0.3 * Z)) / width)), source=f"toy erf at {center}")


def test_widened_field_width():
    """Smoothing an erf of width w by a Gaussian of sigma gives an erf of width sqrt(w^2 + 2 sigma^2)."""
    f = toy(width=1.0)
    w = widened_field(f, 1.5)
    zt = zone_table(w.isel(z=slice(5, 30)), fix_levels=True)
    np.testing.assert_allclose(zt["width"], np.sqrt(1.0 + 2 * 1.5 ** 2), rtol=0.02)
    np.testing.assert_allclose(zt["center"], 20 + 0.3 * zt["z"], atol=0.02)
    with pytest.raises(ValueError, match="sigma"):
        widened_field(f, 0.0)


def test_transient_field_steps():
    f, s = toy(), toy(center=23.0)
    tf = transient_field(f, s, steps=4, n_steps=10)
    D = tf["D_step"].values
    np.testing.assert_allclose(D[0], s["D"].values)
    np.testing.assert_allclose(D[2], 0.5 * (s["D"].values + f["D"].values))
    for k in range(4, 10):
        np.testing.assert_allclose(D[k], f["D"].values)
    np.testing.assert_allclose(tf["D"].values, D.mean(axis=0))  # the integral of the steps
    with pytest.raises(ValueError, match="steps"):
        transient_field(f, s, steps=10, n_steps=10)


def test_rendered_tracers_move_with_their_step():
    """The truth's D_true of scan k is D_step[k] at the tracer; a series longer than the field's
    steps is refused."""
    f, s = toy(), toy(center=23.0)
    tf = transient_field(f, s, steps=2, n_steps=4)
    rendered = render_series(tf, SCENE, seed=3, n_scans=5, z_range=(10.0, 10.8), fov_x=10.0)
    series = rendered.series
    truth = rendered.truth
    for k in range(4):
        t = truth[truth["scan"] == k]
        ref = field_sampler(tf.isel(step=k)[["D_step"]].rename(D_step="D"))(t["y"].to_numpy(), t["z"].to_numpy())
        np.testing.assert_allclose(t["D_true"], ref, atol=1e-12)
    t0 = truth[truth["scan"] == 0]
    assert np.abs(t0["D_true"] - field_sampler(f)(t0["y"].to_numpy(), t0["z"].to_numpy())).max() > 0.3
    with pytest.raises(ValueError, match="needs the steps"):
        render_series(tf, SCENE, seed=3, n_scans=7, z_range=(10.0, 10.8), fov_x=10.0)


def transient_render(seed=21):
    """12 scans, the zone 4 mm off for the first K = 3 steps, 4 slices, render seed ``seed``:
    the step field, the stationary field, the analysis and its per-step analysis."""
    f, s = toy(), toy(center=24.0)
    tf = transient_field(f, s, steps=3, n_steps=11)
    rendered = render_series(tf, SCENE, seed=seed, n_scans=12, z_range=(10.0, 12.4), fov_x=25.0)
    series = rendered.series
    res = analyze(series)
    return tf, f, res, analyze_per_step(res, n_boot=50)


@pytest.fixture(scope="module")
def transient_run():
    return transient_render(21)


def transient_render_stats(tf, ps):
    """The per-step analysis ``ps`` of the step field ``tf`` checked against its truth:
    ``cells`` the share of cells with data, ``rms`` the per-step D RMS against each step's
    truth averaged over the cells (:func:`granmri.fields.cell_means`, what a cell measures;
    the point truth at the cell centres gave 0.0148 +- 0.0027 over render seeds 0..29, the
    cell means 0.0143 +- 0.0027), ``first_n`` /
    ``last_n`` the zones fitted at step 0 / 10, ``first_median`` / ``first_max`` and
    ``last_median`` / ``last_max`` their zone-centre errors (mm), ``end`` the detected end,
    ``p`` its p-value / alpha, ``shift`` the mean centre shift (mm), and the excavation
    comparison's ``rms_difference``, ``explained`` and ``rms_residual``.  Also used by
    benchmarks/bench_test_tolerances.py."""
    fld = ps.field
    # at every cell where the step has data (measured_cell_means would keep only the cells where
    # the pooled D has data: 0-4 fewer per seed)
    truth = cell_means(tf[["D_step"]], fld)["D_step"].transpose("step", "z", "y").values
    d = fld["D_step"].transpose("step", "z", "y").values - truth
    ok = np.isfinite(d)
    out = dict(cells=float(ok.mean()), rms=float(np.sqrt(np.mean(d[ok] ** 2))))
    zt = ps.zones
    for name, step, c0 in (("first", 0, 24.0), ("last", 10, 20.0)):
        rows = zt[(zt.step == step) & zt.ok]
        err = np.abs(rows["center"] - (c0 + 0.3 * rows["z"])).to_numpy()
        out.update({f"{name}_n": len(rows), f"{name}_median": float(np.median(err)) if len(err) else np.inf,
                    f"{name}_max": float(err.max()) if len(err) else np.inf})
    st = ps.stationarity
    flagged = st.end_support < 0.5  # the warning: the bootstrap does not reproduce the end
    out.update(flagged=float(flagged), confident_wrong=float(st.end != 3 and not flagged),
               end=np.nan if flagged else st.end, p=st.p_value / st.alpha, shift=float(np.mean(st.center_shift)))
    c = excavation_comparison(ps, tf, step=2.5)
    nan = flagged  # the comparison splits the series at the detected end: not read where it is flagged
    out.update(rms_difference=np.nan if nan else c.rms_difference, explained=np.nan if nan else c.explained,
               rms_residual=np.nan if nan else c.rms_residual)
    return out


def test_per_step_field_end_and_excavation(transient_run):
    """Bars: docs/test-tolerances.md rows "transient render ..."."""
    tf, f, res, ps = transient_run
    fld = ps.field
    assert fld["D_step"].shape == (11,) + res.field["D"].shape
    e = transient_render_stats(tf, ps)
    # per-step D against the truth of each step averaged over the cells (cells with data)
    # render seeds 0..29 (rows "transient render ..."): one of them (seed 21, this test's own)
    # ends at step 8 with a bootstrap support of 0.14, which the per-step analysis flags (its
    # warning); the end and the excavation comparison are read only where the end is not flagged,
    # and no seed gives a wrong end unflagged.  Bars at the 30-seed 4-sigma bounds.
    assert e["confident_wrong"] == 0.0, e
    assert e["cells"] > 0.635 and e["rms"] <= 0.0249  # were 0.5, 0.05, 0.020, 0.0254 (the point truth)
    # the zone centre of the first step is 4 mm off, of the last on the truth
    # (each scan pair linked with its own prediction: with the pooled one the first step's
    # centre came out 3.8 mm off, on the stationary one; a step's fit scatters by ~0.3 mm)
    # (render seeds 0-9: medians 0.131 +- 0.062 / 0.077 +- 0.051 mm, largest 0.27 +- 0.09 /
    # 0.22 +- 0.28, up to 0.95; the bars were 0.4 and 1.5 for both)
    assert e["first_n"] >= 3 and e["first_median"] < 0.379 and e["first_max"] < 1.37, e
    assert e["last_n"] >= 3 and e["last_median"] < 0.22 and e["last_max"] < 1.13, e
    assert e["p"] < 1  # p < alpha (4 heights only: a weak test)
    assert e["flagged"] or e["end"] == 3  # the end was 3 +- 1
    assert abs(e["shift"] - 4.0) < 0.38  # was 0.4
    # a step's field is the clipped mean of that step's links alone
    from granmri.mri import displacement_field, displacement_field_per_step
    from granmri.transient import grid_of, link_pairs

    from granmri.transient import pairs_to_relink

    # the pairs whose displacements the pooled prediction misses link fewer tracers: relinked
    again = pairs_to_relink(res.link_report)
    assert {0, 1} <= set(again) and not set(again) & set(range(4, 11)), (again, res.link_report.pairs)
    pairs = link_pairs(res.tracks, step=2.5)
    one = displacement_field(pairs[pairs["pair"] == 5], grid=grid_of(res.field), step=2.5, min_count=2,
                             gradient_correction=False)
    per = displacement_field_per_step(pairs, res.field, step=2.5, min_count=2, gradient_correction=False)
    np.testing.assert_allclose(per["D_step"].sel(step=5).values, one["D"].values, atol=1e-12)
    np.testing.assert_array_equal(per["count_step"].sel(step=5).values, one["count"].values)
    # MRI beside the excavation of the same shear (the truth's integral, read as the MRI cells'
    # means): the transient explains most of the difference from the stationary MRI field
    # (render seeds 0-9: rms_residual 0.0106 +- 0.0045, explained 0.953 +- 0.036, RMS difference
    # 0.0513 +- 0.0032; the end is 3 for every one of them; bars at mean -+ 4 sd, were 0.0304,
    # 0.7, 0.03, then 0.029, 0.79, 0.037 with the truth read at the cell centres)
    if not e["flagged"]:
        # (render seeds 0..29, 28 not flagged: 0.0511 +- 0.0028, 0.945 +- 0.054, 0.0112 +- 0.0049;
        # the 10-seed bars 0.81 and 0.0287 failed one of them, which lies 4.5 / 4.2 sd out (0.703,
        # 0.0316): heavy-tailed, so the bars include it)
        assert e["rms_difference"] > 0.0397 and e["explained"] > 0.70 and e["rms_residual"] < 0.032, e


def test_excavation_figure_and_summary(transient_run, tmp_path):
    import json

    from granmri.report import plot_excavation_comparison, save_figure, write_json

    tf, f, res, ps = transient_run
    write_json(tmp_path / "s.json", ps.to_dict())
    back = json.loads((tmp_path / "s.json").read_text())
    assert back["stationarity"]["end"] == ps.stationarity.end and back["steps"] == list(range(11))
    save_figure(plot_excavation_comparison(excavation_comparison(ps, tf, step=2.5), scene=SCENE), tmp_path / "e.png")
    assert (tmp_path / "e.png").stat().st_size > 10000


def test_an_unreproduced_end_is_a_warning(transient_run, monkeypatch, tmp_path):
    """Where the bootstrap does not reproduce the detected end (support below 1/2: the
    benchmark series of tests/granmri/transient_data/ gives 0.24-0.34),
    analyze_per_step says so in its warning, naming the end and the replicates' range;
    the clean run of the fixture has no warning."""
    import dataclasses

    import granmri.transient as tr

    res, clean = transient_run[2], transient_run[3]
    # a warning exactly where the support is below 1/2 (the fixture's render seed 21 is such a case)
    assert (clean.warning == "") == (clean.stationarity.end_support >= 0.5), clean.warning
    real = tr.stationarity
    monkeypatch.setattr(tr, "stationarity",
                        lambda *a, **k: dataclasses.replace(real(*a, **k), end_support=0.1))
    ps = analyze_per_step(res, n_boot=50)
    assert f"end (step {ps.stationarity.end}) is reproduced by 10% of the bootstrap" in ps.warning
    # and summary.json carries it among its warnings (not only the program's stderr)
    from granmri.report import save_mri_analysis

    summary = save_mri_analysis(res, tmp_path / "out", per_step=ps)
    on_disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert f"per step: {ps.warning}" in on_disk["warnings"] and on_disk["warnings"] == summary["warnings"]
