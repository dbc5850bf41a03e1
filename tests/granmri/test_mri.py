"""D(y, z) from synthetic scan series of known truth (data_synthetic.mri.render_series)."""

import numpy as np
import pytest
from scipy.special import erf

from data_synthetic.mri import render_series
from granmri.fields import Grid, field_rms_difference, make_field
from granmri.io import Scan, ScanError, ScanSeries
from granmri.mri import analyze, displacement_field, link_displacements
from granmri.profiles import zone_table
from model import load_scene

SCENE = load_scene("open_y066")
Z_RANGE = (10.0, 13.2)  # 5 slices: a band of heights keeps the tests fast
MRI_SEED = 11  # render seed of the module's series (+1, +2, +3 for the other renders); the benchmark varies it


def toy_field(slope=0.3, width=1.5, moving=True):
    y = np.linspace(0, 40, 81)
    z = np.linspace(0, 34, 35)
    Y, Z = np.meshgrid(y, z)
    D = 0.5 * (1 + erf((Y - (20 + slope * Z)) / width)) if moving else np.zeros_like(Y)
    return make_field(y, z, D, source="toy erf field")


@pytest.fixture(scope="module")
def field():
    return toy_field()


@pytest.fixture(scope="module")
def rendered(field):
    return render_series(field, SCENE, seed=MRI_SEED, n_scans=6, z_range=Z_RANGE, fov_x=25.0)


@pytest.fixture(scope="module")
def result(rendered):
    series = rendered.series
    return analyze(series)


def field_checks(fld, field):
    """The measured field ``fld`` against the true ``field``: share of cells with D, field
    RMS, median |zone-centre error| (mm), whether every height's zones fit, and the median
    |D - truth| / D_sem on the plateaus."""
    fd = field_rms_difference(fld, field)
    zt = zone_table(fld)
    zr = zone_table(field.interp(z=fld["z"]))
    ok = zt["ok"].to_numpy() & zr["ok"].to_numpy()
    truth = field["D"].interp(y=fld["y"], z=fld["z"]).values
    flat = (np.abs(truth - 0.5) > 0.49) & np.isfinite(fld["D"].values)
    pull = np.abs(fld["D"].values - truth)[flat] / fld["D_sem"].values[flat]
    return dict(n_frac=fd.n_cells / fld["D"].size, rms=fd.rms, zones_ok=bool(ok.all()),
                center_median=float(np.median(np.abs(zt["center"] - zr["center"])[ok])), pull_median=float(np.median(pull)))


def test_field_matches_truth(result, field):
    """docs/test-tolerances.md rows "MRI field RMS of D", "MRI zone centre (median ...),
    test_mri" and "MRI series (test_mri.py): plateau pull ..."."""
    e = field_checks(result.field, field)
    # the fixed side has ~2.5 tracers per 1 x 0.8 mm cell in a 25 mm field of view,
    # each seen in every scan: a few cells stay below min_count
    assert e["n_frac"] >= 0.794  # 0.8905 +- 0.024 over seeds 0..9 (rows "MRI series (test_mri.py): ..."): mean - 4 sd
    assert e["rms"] <= 0.0142, e  # 0.0075 +- 0.0017 over 10 seeds: docs/test-tolerances.md row "MRI field RMS of D"
    assert e["zones_ok"]
    # the largest error over the heights is heavy-tailed (0.78 mm for one seed in ten, an empty
    # cell at the zone centre): the median is checked, row "MRI zone centre (median ...), test_mri"
    assert e["center_median"] <= 0.094, e  # 0.031 +- 0.016 over 10 seeds
    # error bars: the fixed and moving plateaus scatter by about D_sem (median |pull| 0.67 for
    # Gaussian errors; 0.593 +- 0.069 over seeds 0..9, bars mean -+ 4 sd: an inflated D_sem
    # fails the lower one; the former bar was 2.0)
    assert 0.35 < e["pull_median"] < 0.75, e


def test_links_mostly_right(result, rendered):
    """docs/test-tolerances.md rows "MRI series (test_mri.py): links ..."."""
    e = link_checks(result, rendered)
    assert e["known"] > 0.865  # 0.905 +- 0.010 over seeds 0..9: mean - 4 sd
    assert e["wrong"] <= 0.01
    # no link from a seed that left the imaged volume, none to a seed that just entered it
    assert e["from_left"] == 0 and e["to_entered"] == 0
    assert e["entering"] > 50  # there were seeds entering


def link_checks(result, rendered):
    """Links of ``result`` against the render's truth: share of links whose both ends are
    known seeds, share of those joining two different seeds, links from a seed absent in the
    next scan or to one absent in this, seeds entering after the first scan."""
    from scipy.spatial import cKDTree

    truth = rendered.truth
    tk = result.tracks.copy()
    tk["tid"] = -1
    for s in tk["scan"].unique():
        a = tk["scan"] == s
        b = truth[truth["scan"] == s]
        d, i = cKDTree(b[["x", "y", "z"]].to_numpy()).query(tk.loc[a, ["x", "y", "z"]].to_numpy())
        tk.loc[a, "tid"] = np.where(d < 0.5, b["particle"].to_numpy()[i], -1)
    o = tk[tk["particle"] >= 0].sort_values(["particle", "frame"])
    same = o["particle"].to_numpy()[1:] == o["particle"].to_numpy()[:-1]
    ta, tb = o["tid"].to_numpy()[:-1][same], o["tid"].to_numpy()[1:][same]
    known = (ta >= 0) & (tb >= 0)
    present = set(zip(truth["particle"], truth["scan"]))
    fa = o["frame"].to_numpy()[:-1][same]
    return dict(known=float(known.mean()), wrong=float(np.mean(ta[known] != tb[known])),
                from_left=sum((a, f + 1) not in present for a, f in zip(ta, fa) if a >= 0),
                to_entered=sum((b, f) not in present for b, f in zip(tb, fa) if b >= 0),
                entering=int((truth.groupby("particle")["scan"].min() > 0).sum()))


def test_outliers_do_not_drag_a_cell(result):
    import pandas as pd

    tracks = result.tracks
    links = link_displacements(tracks, 2.5)
    assert np.allclose(links["D"], links["dx"] / 2.5)
    # controlled: 12 tracers per cell, each linked over 2 steps with D ~ 0 +- 0.01, plus
    # one mislinked tracer jumping a full step (D = 1) in every cell
    rng = np.random.default_rng(1)
    rows = []
    pid = 0
    for yc in np.arange(0.5, 10, 1.0):
        for k in range(13):
            x0, y0, z0 = rng.uniform(0, 20), yc + rng.uniform(-0.4, 0.4), 10.0 + rng.uniform(-0.3, 0.3)
            d = 2.5 if k == 12 else rng.normal(0, 0.025)
            rows += [dict(x=x0, y=y0, z=z0, frame=0, particle=pid),
                     dict(x=x0 + d, y=y0, z=z0, frame=1, particle=pid)]
            pid += 1
    t = pd.DataFrame(rows)
    kw = dict(step=2.5, cell_width=10.0, slice_z=[10.0])
    robust = displacement_field(t, **kw)
    plain = displacement_field(t, clip=np.inf, **kw)
    assert np.nanmax(np.abs(robust["D"].values)) < 0.01
    assert np.all(np.abs(plain["D"].values - 1 / 13) < 0.01)  # the plain mean is dragged by 1/13
    assert np.all(robust["outliers"].values == 1) and np.all(robust["count"].values == 12)
    # a float grid is shorthand for Grid(dy=g, dz=g)
    np.testing.assert_array_equal(displacement_field(t, grid=1.0, **kw)["D"].values,
                                  displacement_field(t, grid=Grid(dy=1.0, dz=1.0), **kw)["D"].values)
    # realistic: rows "MRI series (test_mri.py): mislinks ..." of docs/test-tolerances.md
    good_rob, good_pln = mislink_fractions(tracks, rng)
    # gap 0.68 +- 0.058 over render seeds 0-9: its 4-sigma bound 0.44 (was 0.2)
    assert good_rob > 0.95 and good_pln < good_rob - 0.44, (good_rob, good_pln)


def mislink_fractions(tracks, rng):
    """Share of the fixed side's cells (y < 15 mm) whose robust and whose plain (clip = inf)
    D stay within 0.02 of the clean field's when 5 % of the fixed side's links of
    ``tracks`` (drawn with ``rng``) are mislinked three steps away: (robust, plain).  Also
    used by benchmarks/bench_test_tolerances.py."""
    # mislink 5 % of the fixed side's tracers in the analysed series, to a seed
    # three steps away (a one-step jump drags a cell of n links by 1 / n only, below the
    # 0.02 bar once locate finds more than 50 links per cell)
    bad = tracks.copy()
    fixed = (bad["y"] < 15) & (bad["particle"] >= 0) & (bad["frame"] > 0)
    hit = fixed & (rng.random(len(bad)) < 0.05)
    # a mislink: the track jumps onto another seed and stays there (its later frames move
    # with it), so exactly one link of the track is 7.5 mm off
    bad = bad.sort_values(["particle", "frame"])
    jumps = hit.reindex(bad.index).astype(int).groupby(bad["particle"]).cumsum()
    bad["x"] += 7.5 * jumps
    bad = bad.sort_index()
    z = np.arange(10.0, 13.3, 0.8)
    clean = displacement_field(tracks, step=2.5, cell_width=40.0, slice_z=z)["D"].sel(y=slice(0, 15)).values
    rob = displacement_field(bad, step=2.5, cell_width=40.0, slice_z=z)["D"].sel(y=slice(0, 15)).values
    pln = displacement_field(bad, step=2.5, cell_width=40.0, slice_z=z, clip=np.inf)["D"].sel(y=slice(0, 15)).values
    ok = np.isfinite(clean) & np.isfinite(rob) & np.isfinite(pln)
    good_rob = np.mean(np.abs(rob - clean)[ok] < 0.02)
    good_pln = np.mean(np.abs(pln - clean)[ok] < 0.02)
    return float(good_rob), float(good_pln)


def test_series_and_table_give_the_same_field(rendered, result):
    """displacement_field of a series is analyze's field; gradient_correction reaches it."""
    series = rendered.series
    kw = dict(step=series.step, cell_width=result.summary["cell_width_mm"], slice_z=series.slice_z)
    np.testing.assert_array_equal(displacement_field(result.tracks, **kw)["D"].values, result.field["D"].values)
    plain = displacement_field(series, gradient_correction=False)["D"].values
    np.testing.assert_array_equal(plain, displacement_field(result.tracks, gradient_correction=False, **kw)["D"].values)
    assert not np.array_equal(plain, result.field["D"].values, equal_nan=True)
    # the x/y view of the slice figure's scan is kept from the location (loaded once)
    v = result.view
    assert v.index == 3 and v.data.shape[0] == len(series.slice_z)
    np.testing.assert_array_equal(v.data, series.image_xy(series.load(3).data))


@pytest.mark.parametrize("dy", [10.0, 5.0])
def test_gradient_correction_in_height(dy):
    """D = 0.1 z and every tracer in the upper half of its layer (the same height offsets
    in every cell): the plain cell mean is 0.1 (z_c + 0.2 mm); moved along the gradient,
    each sample gives D at the cell centre, also with one cell across (dy = the cell width)."""
    import pandas as pd

    rng = np.random.default_rng(2)
    zc = 10.0 + 0.8 * np.arange(5)
    off = np.tile(np.linspace(0.01, 0.39, 20), 2)  # 20 tracers in each half of the cell's width
    z = (zc[:, None] + off[None, :]).ravel()
    y = (np.repeat([0.0, 5.0], 20)[None, :] + rng.uniform(0.5, 4.5, (5, 40))).ravel()
    x = rng.uniform(0.0, 20.0, z.size)
    n = z.size
    t = pd.DataFrame(dict(x=np.r_[x, x + 0.25 * z], y=np.r_[y, y], z=np.r_[z, z], frame=np.repeat([0, 1], n),
                          particle=np.r_[np.arange(n), np.arange(n)]))
    kw = dict(grid=Grid(dy=dy), step=2.5, cell_width=10.0, slice_z=zc)
    plain = displacement_field(t, gradient_correction=False, **kw)["D"].values
    fld = displacement_field(t, **kw)
    assert fld["D"].shape == (5, int(10.0 / dy)) and np.all(fld["outliers"].values == 0)
    np.testing.assert_allclose(plain, np.broadcast_to(0.1 * (zc[:, None] + 0.2), plain.shape), atol=1e-9)
    np.testing.assert_allclose(fld["D"].values, np.broadcast_to(0.1 * zc[:, None], plain.shape), atol=1e-9)


def binarized_series(seed):
    """(binary images?, cells, field RMS) of a 4-scan series binarized at 0.3."""
    f = toy_field()
    rendered = render_series(f, SCENE, seed=seed, n_scans=4, z_range=Z_RANGE, fov_x=25.0, binarize=0.3)
    series = rendered.series
    fd = field_rms_difference(analyze(series).field, f)
    return set(np.unique(series.load(0).data)) <= {0.0, 1.0}, fd.n_cells, fd.rms


def test_binarized_series():
    """docs/test-tolerances.md row "MRI series (test_mri.py): binarized ..."."""
    binary, n, rms = binarized_series(MRI_SEED + 1)
    assert binary
    assert n > 100 and rms <= 0.0232, rms  # 0.0102 +- 0.0032 over seeds 0..9: mean + 4 sd (was 0.05)


def no_moving_series(seed):
    """A series of a field without motion: dict share of cells with D, largest |D|, links /
    (2 x the fewest tracers per scan)."""
    f = toy_field(moving=False)
    rendered = render_series(f, SCENE, seed=seed, n_scans=3, z_range=(10.0, 11.6), fov_x=25.0)
    res = analyze(rendered.series, min_count=2)
    D = res.field["D"].values
    return dict(finite=float(np.isfinite(D).mean()), max_abs=float(np.nanmax(np.abs(D))),
                links=res.summary["n_links"] / (min(res.summary["tracers_per_scan"]) * 2))


def test_no_moving_tracers():
    """docs/test-tolerances.md rows "MRI series (test_mri.py): no motion ..."."""
    e = no_moving_series(MRI_SEED + 2)
    # seeds 0..9: 0.934 +- 0.022, 0.0163 +- 0.0033, 0.992 +- 0.005 (bars were 0.8, 0.03, 0.9)
    assert e["finite"] > 0.846
    assert e["max_abs"] < 0.0276, e
    assert e["links"] > 0.971, e


def missing_scan(rendered, field):
    """(result, field RMS) of the series with scan 2 lost."""
    series = rendered.series
    scans = [series.load(i) for i in (0, 1, 3, 4)]  # scan 2 lost: meta["scan"] keeps the step numbers
    gap = ScanSeries(scans=tuple(scans), step=series.step, walls_px=series.walls_px, slice_z=series.slice_z)
    res = analyze(gap)
    return res, field_rms_difference(res.field, field).rms


def test_missing_scan_and_single_scan(rendered, field):
    """docs/test-tolerances.md row "MRI series (test_mri.py): a scan missing ..."."""
    series = rendered.series
    res, rms = missing_scan(rendered, field)
    assert res.summary["frames"] == [0, 1, 3, 4]
    assert rms <= 0.0153, rms  # 0.0087 +- 0.0024 over seeds 0..9: mean + 4 sd (was 0.03)
    one = ScanSeries(scans=(series.load(0),), step=series.step, walls_px=series.walls_px, slice_z=series.slice_z)
    res1 = analyze(one)
    assert "single scan" in res1.summary["warning"]
    assert not np.isfinite(res1.field["D"].values).any()
    assert len(res1.tracks) > 100


def test_zero_or_missing_step(result):
    with pytest.raises(ValueError, match="step"):
        link_displacements(result.tracks, 0.0)
    with pytest.raises(ValueError, match="step"):
        displacement_field(result.tracks)  # a table needs the step
    with pytest.raises(ScanError, match="step"):
        ScanSeries(scans=(Scan(np.zeros((1, 8, 8)), (0.156, 0.156), [0.0], 0.8),), step=0.0)


def walls_from_tracers(rendered, field):
    """The series analysed without walls: dict estimated?, |cell width - 40| (mm), largest
    wall miss (px), field RMS."""
    series = rendered.series
    nowalls = ScanSeries(scans=series.scans, step=series.step, walls_px=None, slice_z=series.slice_z)
    res = analyze(nowalls, grid=Grid(dy=1.0))
    return dict(estimated=res.summary["walls_estimated"], width=abs(res.summary["cell_width_mm"] - 40.0),
                walls=float(np.max(np.abs(np.subtract(res.summary["walls_px"], series.walls_px)))),
                rms=field_rms_difference(res.field, field).rms)


def test_walls_estimated_from_tracers(rendered, field):
    """docs/test-tolerances.md rows "MRI series (test_mri.py): walls from the tracers ..."."""
    e = walls_from_tracers(rendered, field)
    assert e["estimated"]
    # seeds 0..9: |width - 40| 0.142 +- 0.093 mm (up to 0.345: the former 0.3 failed a seed),
    # walls 0.68 +- 0.49 px, RMS 0.0101 +- 0.0050 (bar was 0.04); bars mean + 4 sd
    assert e["width"] < 0.515, e
    assert e["walls"] <= 2.0, e
    assert e["rms"] <= 0.030, e


def test_blank_and_saturated_slices(rendered, field):
    """docs/test-tolerances.md row "MRI series (test_mri.py): blank and saturated slices ..."."""
    e = blank_slices(rendered, field)
    # seeds 0..9: 114.5 +- 2.1 cells, RMS 0.0055 +- 0.0013 (bars were 60 and 0.05); mean -+ 4 sd
    assert e["n"] > 106 and e["rms"] <= 0.0106, e
    assert e["tracers0"] > 300


def blank_slices(rendered, field):
    """The series with slice 1 blank and slice 3 saturated: cells and field RMS of the good
    slices, tracers in the first scan."""
    series = rendered.series
    scans = []
    for i in range(len(series)):
        s = series.load(i)
        d = np.array(s.data)
        d[1] = 0.0  # a slice without tracers (empty image)
        d[3] = d.max()  # a saturated slice
        scans.append(Scan(d, s.pixel_size, s.slice_z, s.slice_thickness, s.meta))
    bad = ScanSeries(scans=tuple(scans), step=series.step, walls_px=series.walls_px, slice_z=series.slice_z)
    res = analyze(bad)
    D = res.field["D"]
    # the good slices still give the field; the lost ones are not invented
    good = D.sel(z=[10.0, 11.6, 13.2], method="nearest")
    fd = field_rms_difference(good.to_dataset(name="D"), field)
    return dict(n=fd.n_cells, rms=fd.rms, tracers0=res.summary["tracers_per_scan"][0])


def rows_series(seed, field):
    """(rows are x?, cells, field RMS) of a 4-scan series with the shear down the columns."""
    rendered = render_series(field, SCENE, seed=seed, n_scans=4, z_range=(10.0, 12.4), fov_x=25.0, x_axis="rows")
    series = rendered.series
    fd = field_rms_difference(analyze(series).field, field)
    return series.x_axis == "rows" and series.load(0).shape[1] == 160, fd.n_cells, fd.rms


def test_shear_along_image_rows(field):
    """x_axis = "rows" (the shear runs down the image columns): the same field comes out.
    docs/test-tolerances.md row "MRI series (test_mri.py): shear along rows ..."."""
    rows_are_x, n, rms = rows_series(MRI_SEED + 3, field)
    assert rows_are_x  # rows are x
    assert n > 100 and rms <= 0.0234, rms  # 0.0084 +- 0.0042 over seeds 0..9: mean + 4 sd (was 0.03)


# --- geometry checks against the data (issue 11 item 3) -------------------------------------------

def _tracer_table(rng, step=2.5, n=600, moving=True, swap=False):
    """Two scans of tracers in 3 slices; those at y > 20 mm move by ``step`` along x."""
    import pandas as pd

    rows = []
    for sl in range(3):
        x, y = rng.uniform(0, 25, n), rng.uniform(0, 40, n)
        x2 = x + (step * (y > 20) if moving else 0.0) + 0.02 * rng.standard_normal(n)
        y2 = y + 0.02 * rng.standard_normal(n)
        for f, (a, b) in enumerate(((x, y), (x2, y2))):
            if swap:
                a, b = b, a
            rows.append(pd.DataFrame(dict(x=a, y=b, slice=sl, frame=f)))
    return pd.concat(rows, ignore_index=True)


@pytest.mark.parametrize("step, swap, seen", [(2.5, False, "+x"), (-2.5, False, "+x"), (2.5, True, "+y")])
def test_check_motion_finds_the_direction(step, swap, seen):
    """The motion seen in tracer pairs, whatever the step the user gave: a wrong sign or a
    swapped axis is seen as a disagreement; the moving tracers' displacement is measured."""
    from granmri.mri import check_motion

    for seed in range(3):
        t = _tracer_table(np.random.default_rng(seed), swap=swap)
        mc = check_motion(t, step)
        assert mc.direction == seen and mc.expected == ("+x" if step > 0 else "-x")
        assert mc.agrees == (seen == mc.expected)
        # the random pairs pull the median: -0.0086 +- 0.0010 mm over rng seeds 0..9 (+x, docs/test-tolerances.md
        # rows "check_motion ..."), bar |mean| + 4 sd (was 0.02); the sector holds 2108 +- 36 pairs
        assert abs(mc.displacement_mm - 2.5) < 0.013
        assert mc.counts[seen] > 800


def test_check_motion_none_without_motion():
    from granmri.mri import check_motion

    for seed in range(3):
        mc = check_motion(_tracer_table(np.random.default_rng(seed), moving=False), 2.5)
        assert mc.direction is None and not mc.agrees


def test_analyze_refuses_wrong_sign_and_axis(rendered, result):
    """A wrong step sign or x axis is a GeometryError naming the option and what the data
    show, not a confident field (the issue: mean D 0.085 with the sign wrong, D = 0 with
    the axis wrong)."""
    import dataclasses

    from granmri.mri import GeometryError

    series = rendered.series
    assert result.summary["motion_check"]["direction"] == "+x" and result.summary["warnings"] == []
    with pytest.raises(GeometryError, match=r"step's sign is wrong: the tracers that move go \+2\.\d+ mm along x.*"
                                            r"use --step 2\.5 \(experiment.toml: step_mm = 2\.5\)"):
        analyze(series, step=-series.step)
    rows = dataclasses.replace(series, x_axis="rows")
    with pytest.raises(GeometryError, match=r"x axis is wrong: .* along y .*not along x_axis = 'rows'.*"
                                            r"use --x-axis cols"):
        analyze(rows)


def test_field_warnings_each_check():
    """Each check of the field fires on its defect and stays quiet on a clean erf field."""
    from granmri.mri import field_warnings

    y = np.arange(0.5, 40, 1.0)
    z = np.arange(0.4, 4.5, 0.8)
    Y, Z = np.meshgrid(y, z)
    good = 0.5 * (1 + erf((Y - 20) / 2.0))
    sem = np.full_like(good, 0.01)

    def fld(D, yy=y):
        return make_field(yy, z, D, sem[:, : len(yy)], np.full(D.shape, 20), source="test")

    assert field_warnings(fld(good), n_links=5000, n_linkable=6000) == []
    w = field_warnings(fld(good), n_links=1000, n_linkable=6000)
    assert len(w) == 1 and w[0].startswith("few links: 1000 links for 6000 tracers")
    high = good.copy()
    high[:, -4:] = 1.3  # 10 % of the cells
    w = field_warnings(fld(high), n_links=5000, n_linkable=6000)
    assert any("D outside [-0.1, 1.1] in 10 %" in s for s in w)
    bumpy = good.copy()
    bumpy[2, 30] = 0.5  # a fall of 0.5 in a rising profile at z = 2.0
    w = field_warnings(fld(bumpy), n_links=5000, n_linkable=6000)
    assert len(w) == 1 and "do not rise monotonically at 1 of 6 heights (z = 2 mm)" in w[0]
    flat = np.zeros_like(good)  # no rise at all
    assert any("6 of 6 heights" in s for s in field_warnings(fld(flat), n_links=5000, n_linkable=6000))
    coarse = fld(good[:, ::5], y[::5])  # 8 cells across
    assert any("only 8 cells across" in s for s in field_warnings(coarse, n_links=5000, n_linkable=6000))


def test_phantom_without_tracers_is_flagged():
    """The real banana phantom (tests/data/bruker_banana, no tracers) as a series of three
    identical scans: "tracers" found in its texture and linked (1439 per scan and 2878 links
    before locate measured the spots; about 90 per scan and 170 links now), but no motion of
    the step's size: a warning, and an error with strict=True (the issue: 2,878 'tracers'
    and a confident field)."""
    from pathlib import Path

    from granmri.io import read_scan
    from granmri.mri import GeometryError

    banana = read_scan(Path(__file__).resolve().parents[1] / "data" / "bruker_banana" / "good")
    cell_z = banana.slice_z - banana.slice_z.min() + 1.0
    series = ScanSeries(scans=(banana,) * 3, step=2.5, slice_z=cell_z, frames=(0, 1, 2))
    res = analyze(series)
    w = res.summary["warnings"]
    # a field from nothing without the checks: locate, which measures the spots (issue 12),
    # takes far fewer of the phantom's texture for tracers than the 1439 per scan it took
    # before (about 90 per scan), and the motion check flags them
    assert res.summary["n_links"] > 100
    assert res.summary["motion_check"]["direction"] is None
    assert any(s.startswith("no tracer motion of the step's size") for s in w), w
    with pytest.raises(GeometryError, match="check\\(s\\) failed \\(strict\\): no tracer motion"):
        analyze(series, strict=True)


def test_bottom_row_measures_the_mean_over_the_part_tracers_reach():
    """The ramp of test_cell_means_over_the_part_of_a_wall_cell_that_tracers_reach as the
    motion (D = 0 below z = 0.475 mm, 1 above 0.725 mm), 0.75 mm tracers on a lattice
    filling only what their centres reach: the bottom row from 0.375 mm (85 heights every
    0.005 mm, the ramp's kinks on sub-interval edges, so the tracers' mean D is exactly the
    ramp's mean over 0.375 .. 0.8 mm, 0.2 / 0.425), the row above whole.  The field records
    that reach, its gradient correction moves the samples to the reach's centre (their mean
    height: no change), and the comparison averages the reference over the same part:
    no difference.  Averaged over the whole bottom cell (``reach=False``, the comparison
    before) the reference is 0.2 / 0.775 and the measured row looks 0.21 too high."""
    import pandas as pd

    from granmri.compare import compare_fields

    zt = np.r_[0.375 + 0.005 * (np.arange(85) + 0.5), 0.8 + 0.01 * (np.arange(80) + 0.5)]
    yt = 0.5 + np.arange(4) * 1.0                   # one tracer column per cell centre
    Y, Z = np.meshgrid(yt, zt)
    y, z = Y.ravel(), Z.ravel()
    n = y.size
    D = np.clip((z - 0.475) / 0.25, 0, 1)
    t = pd.DataFrame(dict(x=np.r_[np.zeros(n), 2.5 * D], y=np.r_[y, y], z=np.r_[z, z],
                          frame=np.repeat([0, 1], n), particle=np.r_[np.arange(n), np.arange(n)]))
    scene = {"cell": "closed", "name": "ramp", "width": 4.0, "height": 20.0}
    fld = displacement_field(t, step=2.5, cell_width=4.0, slice_z=[0.4, 1.2], scene=scene)
    np.testing.assert_allclose(fld["z_reach_lo"].values, [0.375, 0.8])
    np.testing.assert_allclose(fld["y_reach_lo"].values, [0.375, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(fld["D"].values[0], 0.2 / 0.425, atol=1e-12)
    np.testing.assert_allclose(fld["D"].values[1], 1.0, atol=1e-12)
    yr, zr = np.arange(0.025, 4.0, 0.05), np.arange(0.025, 3.2, 0.05)
    ref = make_field(yr, zr, np.tile(np.clip((zr - 0.475) / 0.25, 0, 1)[:, None], (1, yr.size)), scene=scene)
    c = compare_fields(fld, ref)
    assert c["rms"] < 1e-12 and c["n_cells"] == 8
    old = compare_fields(fld, ref, reach=False)
    assert old["max_abs"] == pytest.approx(0.2 / 0.425 - 0.2 / 0.775, abs=1e-12)
    # without a diameter the cells are whole (no reach coordinates), as before
    assert "z_reach_lo" not in displacement_field(t, step=2.5, cell_width=4.0, slice_z=[0.4, 1.2],
                                                   diameter=None).coords
