"""Zone centres fitted to the tracers at their own positions (granmri.profiles.tracer_points,
tracer_zone_table, add_tracer_zones) and compare_fields' use of them (issue 12 item 4)."""

import functools

import numpy as np
import pandas as pd
import pytest

from granmri.compare import compare_fields
from granmri.fields import load_field, make_field, save_field
from granmri.mri import displacement_field
from granmri.profiles import (FIT_VARS, erf_step, stored_points, stored_residuals, stored_zones, tracer_points,
                              tracer_zone_table)

C0, W0 = 20.3, 0.5      # the known zone: centre and erf width (mm)


def row_like(z=(0.4, 1.2, 2.0), dz=0.8):
    """An empty open-cell field of 1 mm cells across 0..40 mm and rows at ``z`` (mm)."""
    y = np.arange(0.5, 40, 1.0)
    z = np.asarray(z, float)
    return make_field(y, z, np.full((z.size, y.size), np.nan), scene={"cell": "open", "name": "o"})


def known_points(seed, *, n=150, slope=0.0, z_offset=None, sig_d=(0.005, 0.03), sig_y=0.01, like=None):
    """Tracers of the rows of ``like`` (default :func:`row_like`) at uniform random y (and z
    inside each row's cell, or at ``z_offset`` above the row's centre), sampling the known
    erf (centre C0 + slope z, width W0) with a known error of D per tracer (uniform in
    ``sig_d``) and of y (``sig_y`` mm), as :func:`tracer_points` reports them."""
    like = row_like() if like is None else like
    rng = np.random.default_rng(seed)
    out = []
    for i, zc in enumerate(like["z"].values):
        y = rng.uniform(0.4, 39.6, n)
        z = np.full(n, zc + z_offset) if z_offset is not None else zc + rng.uniform(-0.4, 0.4, n)
        sd = rng.uniform(*sig_d, n)
        D = erf_step(y, C0 + slope * z, W0) + rng.normal(0, 1, n) * sd
        out.append(pd.DataFrame({"row": i, "particle": np.arange(n), "y": y + rng.normal(0, sig_y, n), "z": z,
                                 "D": D, "D_err": sd, "y_err": sig_y, "z_err": 0.0, "links": 10, "outliers": 0}))
    return pd.concat(out, ignore_index=True), like


def tracer_fit_pulls(seed, draws=1):
    """(centre - truth) / error and (width - truth) / error (NaN where the width is not
    resolved) of the tracer fits of :func:`known_points` (one row per draw: the middle row of
    draws seed*1000 .. + draws - 1)."""
    pc, pw = [], []
    for k in range(draws):
        pts, like = known_points(seed * 1000 + k)
        t = tracer_zone_table(pts, like)
        r = t.iloc[1]
        pc.append((r.center - C0) / r.center_err)
        pw.append((r.width - W0) / r.width_err if r.resolved else np.nan)
    return np.array(pc), np.array(pw)


PULL_SEED = 4   # the draw of test_tracer_fit_recovers_a_known_centre; the benchmark varies it


def test_tracer_fit_recovers_a_known_centre_within_its_error():
    """docs/test-tolerances.md rows "tracer zone fit of a known erf ..." (seeds 0..29): the
    fit's own errors (4 of them, the analytic bar) with D and y errors per tracer."""
    pts, like = known_points(PULL_SEED)
    t = tracer_zone_table(pts, like)
    assert t["ok"].all()
    for r in t.itertuples():
        assert abs(r.center - C0) < 4 * r.center_err
        if r.resolved:
            assert abs(r.width - W0) < 4 * r.width_err
            assert r.center_err < 0.054     # row "... centre error": 0.016 +- 0.009 (seeds 0..29): mean + 4 sd
        else:   # a gap wider than twice the width with fewer than two tracers inside the step
            assert np.isnan(r.width_err) and r.center_err > 0.1


def test_tracer_fit_errors_are_honest():
    """The sd of 30 pulls of the centre and of the width (draws 1000 PULL_SEED ..): rows
    "tracer zone fit of a known erf: sd of 30 ... pulls" (seeds 0..29: centre 0.88 +- 0.13,
    width 0.96 +- 0.17: the errors are honest, the centre's 12 % on the safe side, the larger
    of the fit's and the sandwich error; bars mean -+ 4 sd, 0.341 .. 1.417 and 0.276 .. 1.636:
    until 2026-12-20 |sd - 1| < |mean - 1| + 4 sd, 0.66 and 0.73, which let the centre's sd
    reach 1.66), and their mean (-0.01 +- 0.16; bar 4 / sqrt(30) of unit pulls)."""
    pc, pw = tracer_fit_pulls(PULL_SEED, draws=30)
    assert 0.35 < np.std(pc, ddof=1) < 1.41
    assert abs(np.mean(pc)) < 4 / np.sqrt(30)
    assert 0.28 < np.nanstd(pw, ddof=1) < 1.63


def test_slope_moves_the_tracers_to_the_rows_height():
    """All tracers 0.3 mm above their rows' centres on a zone tilted by 0.5 mm / mm: without
    the slope the centre is that of z + 0.3 (0.15 mm off); with it the row's own."""
    pts, like = known_points(1, slope=0.5, z_offset=0.3, sig_y=0.0)
    with_s = tracer_zone_table(pts, like)
    without = tracer_zone_table(pts, like, slope=False)
    truth = C0 + 0.5 * like["z"].values
    assert np.allclose(with_s["slope"], 0.5, atol=0.05)
    assert np.all(np.abs(with_s["center"] - truth) < 4 * with_s["center_err"])
    assert np.all(np.abs(without["center"] - truth - 0.15) < 4 * without["center_err"])
    assert np.all(without["center_err"] < 0.03)


def _links(rows):
    return pd.DataFrame(rows, columns=["particle", "frame", "y", "z", "D"])


def test_tracer_points_mean_clip_and_errors():
    like = row_like(z=(0.4, 1.2))
    # tracer 0: 10 links of D 0.3 +- 0.01 alternating (anticorrelated, as location noise
    # makes them) and one mislinked link; tracer 1: one link; tracer 2 in the second row
    d = 0.3 + 0.01 * np.array([1, -1] * 5)
    rows = [(0, f, 10.0 + 0.001 * f, 0.45, v) for f, v in enumerate(d)] + [(0, 10, 10.01, 0.45, 0.9)]
    rows += [(1, 3, 30.0, 0.5, 0.7), (2, 0, 5.0, 1.3, 0.1), (2, 1, 5.0, 1.3, 0.1), (-1, 0, 7.0, 0.5, 0.2)]
    assert set(tracer_points(_links(rows), like)["particle"]) == {0}   # fewer than 3 links: no point
    p = tracer_points(_links(rows), like, min_links=1).set_index("particle")
    assert p.loc[0, "D"] == pytest.approx(0.3) and p.loc[0, "links"] == 10 and p.loc[0, "outliers"] == 1
    assert p.loc[0, "y"] == pytest.approx(10.0045) and p.loc[0, "row"] == 0 and p.loc[2, "row"] == 1
    assert -1 not in p.index                                       # unlinked rows are ignored
    # the anticorrelation (lag-1 of -0.9 here, clipped to -0.5) shrinks the mean's variance:
    # (g0 + 2 g1 (1 - 1/n)) / n with g0 mixed from its own (1.11e-4, 9 dof) and the pool
    g0 = 1e-4 * 10 / 9
    assert p.loc[0, "D_err"] == pytest.approx(np.sqrt(g0 * (1 - 0.9) / 10), rel=1e-6)
    assert p.loc[0, "D_err"] < np.sqrt(g0 / 10)
    assert np.isfinite(p.loc[1, "D_err"]) and p.loc[1, "D_err"] > 0   # one link: the pooled variance
    assert p.loc[0, "y_err"] == pytest.approx(np.sqrt(2 * 1e-6 / 10), rel=1e-6)


def step_tracks(seed, *, noise=0.01, frames=10, step=2.5):
    """Tracks of tracers on a near-step (centre C0, width 0.35 mm) in six rows; in the step
    cell (20 .. 21 mm) its three tracers sit in the left 0.45 mm (D 0 .. 0.6): the cell's
    mean is low, the tracers are where they are."""
    rng = np.random.default_rng(seed)
    out, pid = [], 0
    zr = np.arange(0.4, 4.5, 0.8)
    for z in zr:
        y = np.arange(0.6, 39.5, 0.27) + rng.uniform(-0.05, 0.05)
        y = np.r_[y[(y < 20) | (y > 21)], 20.0 + 0.45 * np.sort(rng.uniform(size=3))]
        for yy in y:
            zz = z + rng.uniform(-0.3, 0.3)
            D = erf_step(yy, C0, 0.35)
            f = np.arange(frames)
            out.append(pd.DataFrame({"particle": pid, "frame": f, "x": D * step * f + rng.normal(0, noise, frames),
                                     "y": yy + rng.normal(0, noise, frames), "z": zz + rng.normal(0, noise, frames)}))
            pid += 1
    return pd.concat(out, ignore_index=True), zr


@functools.lru_cache(maxsize=2)
def step_comparison(seed):
    """compare_fields of the field binned from :func:`step_tracks` against the step, with the
    tracer fits and with the cell fits: (largest |diff / s.e.|, largest |diff| mm) of the
    tracer fits, (mean, smallest diff mm) of the cell fits, and the two results."""
    t, zr = step_tracks(seed)
    fld = displacement_field(t, step=2.5, cell_width=40.0, slice_z=zr, diameter=None,
                             scene={"cell": "open", "name": "o"})
    yy, zz = np.arange(0.05, 40, 0.1), np.arange(0.0, 4.85, 0.1)
    model = make_field(yy, zz, np.broadcast_to(erf_step(yy, C0, 0.35), (zz.size, yy.size)), scene={"cell": "open"})
    a, b = compare_fields(fld, model), compare_fields(fld, model, tracers=False)
    da = np.array([r["diff"] for r in a["zone_center_diff"]])
    pa = np.array([r["z_score"] for r in a["zone_center_diff"]])
    db = np.array([r["diff"] for r in b["zone_center_diff"]])
    return dict(pull=float(np.max(np.abs(pa))), diff=float(np.max(np.abs(da))), cells_mean=float(db.mean()),
                cells_min=float(db.min()), n=(da.size, db.size)), a, b, fld, model


STEP_SEED = 2


def test_cell_fit_is_biased_by_where_the_tracers_sit_and_the_tracer_fit_is_not():
    """docs/test-tolerances.md rows "near-step with the step cell's tracers on one side ..."
    (seeds 0..29): the tracer fits within 4 of their errors (largest of six rows: 1.7 +- 0.6)
    and 0.012 mm (0.0047 +- 0.0019: mean + 4 sd); the cell fits off by 0.161 +- 0.028 mm on
    the mean of the six rows (bar > 0.05, mean - 4 sd: four times the tracer fits' bar)."""
    m, a, b, fld, model = step_comparison(STEP_SEED)
    assert a["zone_estimator"] == "tracers" and b["zone_estimator"] == "cells"
    assert m["n"] == (6, 6)
    assert m["pull"] < 4 and m["diff"] < 0.012
    assert m["cells_mean"] > 0.05


def test_tracer_zones_round_trip_and_the_fallbacks(tmp_path):
    _, a, _, fld, model = step_comparison(STEP_SEED)
    assert stored_zones(fld) is not None and stored_zones(fld, "z") is None
    save_field(fld, tmp_path / "f.nc")
    back = load_field(tmp_path / "f.nc")
    pts, pts_back = stored_points(fld), stored_points(back)
    assert np.array_equal(pts.to_numpy(), pts_back.to_numpy())
    c = compare_fields(back, model)
    assert c["zone_estimator"] == "tracers"
    assert [r["diff"] for r in c["zone_center_diff"]] == pytest.approx([r["diff"] for r in a["zone_center_diff"]])
    # a reference on the measured cells (cell values: no value at a tracer): the cell fits
    on_cells = model.interp(y=fld["y"], z=fld["z"])
    assert compare_fields(fld, on_cells)["zone_estimator"] == "cells"
    # a reference with its own tracer fits is compared by them (itself: no difference;
    # another seed's field on the same rows: the difference of the two fits, its errors theirs)
    own = compare_fields(fld, fld)
    assert own["zone_estimator"] == "tracers" and own["zone_center_max_abs_diff"] == 0.0
    other = step_comparison(STEP_SEED + 1)[3]
    zm, zo = stored_zones(fld), stored_zones(other)
    np.testing.assert_allclose(zm["z"], zo["z"])
    two = compare_fields(fld, other)
    assert two["zone_estimator"] == "tracers" and two["zone_center_max_abs_diff"] > 0
    np.testing.assert_allclose([r["diff"] for r in two["zone_center_diff"]], zm["center"] - zo["center"], rtol=1e-12)
    np.testing.assert_allclose([r["reference_err"] for r in two["zone_center_diff"]], zo["center_err"], rtol=1e-12)
    # without tracer fits in the measured field: the cell fits
    plain = fld.drop_vars([v for v in fld.data_vars if v.startswith(("zone_", "point_"))])
    assert compare_fields(plain, model)["zone_estimator"] == "cells"


def test_closed_cell_columns_are_fitted_along_z():
    """A closed cell's profiles are D(z) in each column y, falling across the band: the
    tracers of a column at their own z, moved along the band's slope in y to the column's
    centre (an arch top(y), slope 0.2 mm / mm at the columns' offsets)."""
    rng = np.random.default_rng(3)
    y = np.arange(0.5, 10, 1.0)
    like = make_field(y, np.arange(0.5, 20, 1.0), np.full((20, y.size), np.nan), scene={"cell": "closed"})
    out = []
    for i, yc in enumerate(y):
        yy = yc + rng.uniform(-0.5, 0.5, 120)
        z = rng.uniform(0.4, 19.6, 120)
        top = 8.0 + 0.2 * yy
        D = 1 - erf_step(z, top, 0.8) + rng.normal(0, 0.01, 120)
        out.append(pd.DataFrame({"row": i, "particle": np.arange(120), "y": yy, "z": z, "D": D, "D_err": 0.01,
                                 "y_err": 0.0, "z_err": 0.005, "links": 10, "outliers": 0}))
    t = tracer_zone_table(pd.concat(out, ignore_index=True), like, along="z")
    assert list(t.columns[:2]) == ["y", "at"] and t["ok"].all()
    # the slope between neighbouring columns' first-pass centres: sd 0.015 per column, 0.0017
    # for the mean of the eight inner ones (rng seeds 0..9, by hand 2026-12-20; largest
    # deviation of 80 columns 0.053): bars about 4 sd
    assert np.all(np.abs(t["slope"][1:-1] - 0.2) < 0.07) and abs(t["slope"][1:-1].mean() - 0.2) < 0.01
    truth = 8.0 + 0.2 * y
    assert np.all(np.abs(t["center"] - truth) < 4 * t["center_err"])
    assert np.all(t["high"] < t["low"])


def test_stored_fits_that_do_not_follow_from_the_stored_tracers_are_not_trusted():
    """A field edited or cut after analyze: its stored zone fits no longer follow from its
    stored tracer points (moved centres), or its points name rows of another grid (cut in
    z or in y).  Comparing by them would be confidently wrong: compare_fields warns and falls
    back to the cell fits, also against a reference with stored fits of its own;
    stored_points gives no points of rows or spans the field does not have."""
    _, _, _, fld, model = step_comparison(STEP_SEED)
    moved = fld.assign(zone_centre=fld["zone_centre"] + 0.3)
    with pytest.warns(RuntimeWarning, match="do not follow from its stored tracer points"):
        c = compare_fields(moved, model)
    assert c["zone_estimator"] == "cells"
    cut = fld.isel(z=slice(0, 3))
    assert stored_points(fld)["row"].max() >= 3 and stored_points(cut) is None
    with pytest.warns(RuntimeWarning, match="outside its grid"):
        assert compare_fields(cut, model)["zone_estimator"] == "cells"
    # cut along the profile (y <= 14.5 mm, short of the step at 20.3): the points beyond are
    # not the field's, and its stored fits of the whole width are not trusted
    cut_y = fld.isel(y=slice(0, 15))
    assert stored_points(cut_y) is None
    with pytest.warns(RuntimeWarning, match="outside its grid"):
        assert compare_fields(cut_y, model)["zone_estimator"] == "cells"
    # against a reference with stored fits of its own (another measured field), the edited
    # field's fits are checked first: not compared by them (they would differ by the edit, 0.3 mm)
    with pytest.warns(RuntimeWarning, match="do not follow from its stored tracer points"):
        c = compare_fields(moved, fld)
    assert c["zone_estimator"] == "cells"
    assert compare_fields(fld, fld)["zone_estimator"] == "tracers"


def test_stored_residuals_are_the_refits_and_a_changed_field_is_fitted_again(tmp_path):
    """add_tracer_zones stores the fits' residuals beside them (FIT_VARS) so that
    compare_fields need not fit the tracers again: they are the refit's own numbers (to
    1e-12), survive a file (the digest matches after save and load), and a field whose
    stored numbers changed is fitted again (the comparison is the refit's, not the edited
    residuals')."""
    _, a, _, fld, model = step_comparison(STEP_SEED)
    err_fit, res = stored_residuals(fld)
    t, r = tracer_zone_table(stored_points(fld), fld, residuals=True)
    np.testing.assert_allclose(err_fit, t["center_err_fit"], rtol=1e-12, atol=0)
    for c in ("r", "influence", "leverage"):
        np.testing.assert_allclose(res[c], r[c], rtol=1e-12, atol=1e-15)
    save_field(fld, tmp_path / "f.nc")
    assert stored_residuals(load_field(tmp_path / "f.nc")) is not None
    refit = fld.drop_vars(list(FIT_VARS))          # an older field: the refit path
    edited = fld.assign(point_influence=fld["point_influence"] * 3)
    assert stored_residuals(refit) is None and stored_residuals(edited) is None
    for other in (refit, edited):
        c = compare_fields(other, model)
        assert c["zone_estimator"] == "tracers"
        for x, y in zip(a["zone_center_diff"], c["zone_center_diff"]):
            assert x["measured_err"] == pytest.approx(y["measured_err"], rel=1e-12)
            assert x["diff"] == pytest.approx(y["diff"], rel=1e-12)


def test_a_reference_without_data_at_the_tracers_is_not_filled():
    """A reference with a hole over one row's tracers (z 2.0 +- 0.3 mm; no data within 0.45 mm
    of 2.0): read NaN there (granmri.fields.values_at), that row is compared by neither
    estimator (the cell path's cell means are NaN there too; before 2026-12-20 the tracer path
    filled the hole from the nearest node and compared it).  The rows whose tracers and
    centre-line neighbours the hole does not touch keep their reference centres (to 1e-9 mm);
    the two next to it only change the neighbours of their slope (the model has none: by
    under 0.01 mm)."""
    _, a, _, fld, model = step_comparison(STEP_SEED)
    z = fld["z"].values
    D = model["D"].values.copy()
    D[np.abs(model["z"].values - z[2]) < 0.45, :] = np.nan
    holed = model.assign(D=(("z", "y"), D))
    for kw in ({}, dict(tracers=False)):
        c = compare_fields(fld, holed, **kw)
        assert c["zone_estimator"] == ("tracers" if not kw else "cells")
        assert [r["z"] for r in c["zone_center_diff"]] == pytest.approx(list(np.delete(z, 2)))
    before = {round(r["z"], 6): r["reference"] for r in a["zone_center_diff"]}
    after = {round(r["z"], 6): r["reference"] for r in compare_fields(fld, holed)["zone_center_diff"]}
    for i in (0, 4, 5):
        assert after[round(z[i], 6)] == pytest.approx(before[round(z[i], 6)], abs=1e-9)
    for i in (1, 3):
        assert after[round(z[i], 6)] == pytest.approx(before[round(z[i], 6)], abs=0.01)
