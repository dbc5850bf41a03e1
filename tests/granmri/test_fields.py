"""The displacement-field container: build, validate, save, load, plot."""

import json

import numpy as np
import pytest
import xarray as xr

from granmri.fields import FieldError, field_rms_difference, load_field, make_field, plot_field, save_field


def small_field():
    y = np.linspace(0.5, 44.5, 45)
    z = np.linspace(0.5, 39.5, 40)
    D = np.clip((y[None, :] - 20) / 5 + 0 * z[:, None], 0, 1)
    D[0, 0] = np.nan
    return make_field(y, z, D, np.full(D.shape, 0.01), np.full(D.shape, 7), source="unit test",
                      history="made", scene={"name": "x"}, band_density=np.zeros(D.shape))


def test_round_trip(tmp_path):
    ds = small_field()
    p = save_field(ds, tmp_path / "f.nc")
    back = load_field(p)
    assert np.array_equal(back["D"].values, ds["D"].values, equal_nan=True)
    assert np.array_equal(back["y"].values, ds["y"].values)
    assert back["count"].dtype == np.int64 and int(back["count"].max()) == 7
    assert json.loads(back.attrs["scene"]) == {"name": "x"}
    assert "band_density" in back
    assert not list(tmp_path.glob(".*tmp"))  # no temporary left


def test_gzip_round_trip(tmp_path):
    """NAME.nc.gz is the same NetCDF file gzip-compressed: identical values and attributes,
    smaller; a damaged one is a FieldError naming it."""
    ds = small_field()
    plain, packed = save_field(ds, tmp_path / "f.nc"), save_field(ds, tmp_path / "f.nc.gz")
    back = load_field(packed)
    assert np.array_equal(back["D"].values, ds["D"].values, equal_nan=True)
    assert back.attrs == load_field(plain).attrs
    assert packed.stat().st_size < plain.stat().st_size / 3
    assert packed.read_bytes()[:2] == b"\x1f\x8b"
    bad = tmp_path / "bad.nc.gz"
    bad.write_bytes(packed.read_bytes()[:100])
    with pytest.raises(FieldError, match="bad.nc.gz"):
        load_field(bad)


def test_save_is_atomic_on_failure(tmp_path, monkeypatch):
    ds = small_field()
    target = tmp_path / "f.nc"
    target.write_bytes(b"old")

    def boom(self, path, **kw):
        open(path, "wb").write(b"partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", boom)
    with pytest.raises(RuntimeError):
        save_field(ds, target)
    assert target.read_bytes() == b"old"
    assert list(tmp_path.iterdir()) == [target]


def test_load_rejects_non_field_files(tmp_path):
    txt = tmp_path / "notes.nc"
    txt.write_text("hello")
    with pytest.raises(FieldError, match="notes.nc.*not a NetCDF"):
        load_field(txt)
    with pytest.raises(FileNotFoundError, match="missing.nc"):
        load_field(tmp_path / "missing.nc")


def test_load_names_missing_variable(tmp_path):
    ds = small_field().drop_vars("D_sem")
    p = tmp_path / "nosem.nc"
    ds.to_netcdf(p, engine="scipy")
    with pytest.raises(FieldError, match="nosem.nc.*D_sem"):
        load_field(p)


def test_load_names_wrong_dims(tmp_path):
    ds = small_field()
    ds["D"] = ds["D"].transpose("y", "z")
    p = tmp_path / "dims.nc"
    ds.to_netcdf(p, engine="scipy")
    with pytest.raises(FieldError, match="dims.nc.*'D'.*dims"):
        load_field(p)


def test_load_names_non_ascending(tmp_path):
    ds = small_field().isel(y=slice(None, None, -1))
    p = tmp_path / "desc.nc"
    ds.to_netcdf(p, engine="scipy")
    with pytest.raises(FieldError, match="desc.nc.*'y' is not strictly ascending"):
        load_field(p)


def test_rms_difference():
    a = small_field()
    b = a.copy(deep=True)
    b["D"] = b["D"] + 0.1
    fd = field_rms_difference(a, b)
    rms, n = fd.rms, fd.n_cells
    assert rms == pytest.approx(0.1)
    assert n == a["D"].size - 1


def test_plot_field_draws_interfaces():
    import matplotlib

    matplotlib.use("Agg")
    from model import load_scene

    ax = plot_field(small_field(), scene=load_scene("closed_h10"))
    assert ax.get_xlabel() == "y (mm)"
    assert len(ax.collections) >= 2  # the map and the interface contour
    # the colour bar spans D = 0..1
    assert ax.collections[0].get_clim() == (0.0, 1.0)


def test_on_grid_relabels_the_same_grid_and_interpolates_another():
    from granmri.fields import on_grid

    a = small_field()
    # the same grid up to rounding: values kept, coordinates taken from the target
    b = a.assign_coords(y=a["y"].values + 1e-12)
    same = on_grid(b, a)
    assert np.array_equal(same["D"].values, a["D"].values, equal_nan=True)
    assert np.array_equal(same["y"].values, a["y"].values)
    # another grid: linear interpolation (D is linear in y on 20..25), NaN outside
    like = make_field([21.0, 22.5, 50.0], [5.0, 6.5], np.zeros((2, 3)))
    got = on_grid(a["D"], like).values
    np.testing.assert_allclose(got[:, :2], [[0.2, 0.5], [0.2, 0.5]], atol=1e-12)
    assert np.isnan(got[:, 2]).all()


def test_field_csv_round_trip(tmp_path):
    """save_field_csv: one row per cell, z-major, NaN as an empty cell; the values come
    back to the CSV's 6 significant digits (catches a transposed or shifted table)."""
    import pandas as pd

    from granmri.fields import save_field_csv

    y = np.array([0.5, 1.5, 2.5])
    z = np.array([1.0, 3.0])
    D = np.array([[0.0, 0.25, np.nan], [0.5, 0.75, 1.0]])
    f = make_field(y, z, D, np.full(D.shape, 0.01), np.array([[4, 5, 0], [6, 7, 8]]), source="t")
    save_field_csv(f, tmp_path / "f.csv")
    text = (tmp_path / "f.csv").read_text().splitlines()
    assert text[0] == "y,z,D,D_sem,count" and text[3] == "2.5,1,,0.01,0"
    tab = pd.read_csv(tmp_path / "f.csv")
    assert list(tab["z"]) == [1, 1, 1, 3, 3, 3] and list(tab["y"]) == [0.5, 1.5, 2.5] * 2
    np.testing.assert_allclose(tab["D"], D.ravel(), equal_nan=True)
    assert list(tab["count"]) == [4, 5, 0, 6, 7, 8]


def test_cell_means_of_a_step_narrower_than_a_cell_is_the_fraction_on_each_side():
    """A reference on a 0.05 mm grid with a unit step at y = s (midway between two nodes,
    where the bilinear interpolant's ramp has the step's own integral) averaged over 1 mm
    cells: the cell holding the step gets exactly the fraction of the cell beyond it, the
    others 0 or 1; over z the step does not vary, and a z-linear term averages to its
    value at the cell centre.  The old comparison (the value at the centre) gives 1 or 0."""
    from granmri.fields import cell_means, on_grid

    yr = np.arange(0.025, 10.0, 0.05)
    zr = np.arange(0.025, 4.0, 0.05)
    s = 4.3                                           # between nodes 4.275 and 4.325
    Dr = (yr[None, :] > s) + 0.01 * zr[:, None]
    ref = make_field(yr, zr, Dr)
    cells = make_field(np.arange(0.5, 10.0, 1.0), np.arange(0.4, 4.0, 0.8), np.zeros((5, 10)))
    got = cell_means(ref, cells)["D"].values
    want = np.clip(np.arange(0.5, 10.0, 1.0) + 0.5 - s, 0, 1)[None, :] + 0.01 * cells["z"].values[:, None]
    # the outer cells' edges (y 0, 10; z 0, 4) lie beyond the reference's outer nodes: the
    # mean is over the covered part, which is exact for a field constant in y and linear in z
    # except the top and bottom rows (z 0..0.025 missing: 0.01 * 0.0125 / 0.8 off at most)
    np.testing.assert_allclose(got, want, atol=2e-4)
    assert got[2, 4] == pytest.approx(0.7 + 0.01 * 2.0, abs=1e-12)
    assert on_grid(ref, cells)["D"].values[2, 4] == pytest.approx(1.0 + 0.02)
    # a measured field holding these cell means differs by nothing
    meas = cells.copy(deep=True)
    meas["D"] = (("z", "y"), want)
    assert field_rms_difference(meas, ref).rms < 2e-4


def test_measured_cell_means_are_the_cell_means_at_the_cells_with_data():
    """The reference as the measured field sees it: its cell means (the fraction of the cell
    beyond a step at y = 4.3 mm) wherever the measurement has data, NaN where it has none, in
    every variable with both dims (D, D_sem, one with a step dimension too)."""
    from granmri.fields import measured_cell_means

    yr, zr = np.arange(0.025, 10.0, 0.05), np.arange(0.025, 4.0, 0.05)
    ref = make_field(yr, zr, (yr[None, :] > 4.3) * np.ones((zr.size, 1)), np.full((zr.size, yr.size), 0.01))
    ref["D_step"] = (("step", "z", "y"), np.stack([ref["D"].values, 2 * ref["D"].values]))
    D = np.zeros((5, 10))
    D[1, 4] = D[3, 0] = np.nan
    meas = make_field(np.arange(0.5, 10.0, 1.0), np.arange(0.4, 4.0, 0.8), D)
    got = measured_cell_means(ref, meas)
    frac = np.clip(np.arange(0.5, 10.0, 1.0) + 0.5 - 4.3, 0, 1)
    for k, want in (("D", frac), ("D_sem", 0.01 + 0 * frac)):
        v = got[k].values
        assert np.isnan(v[1, 4]) and np.isnan(v[3, 0]) and np.isfinite(v).sum() == D.size - 2
        np.testing.assert_allclose(v[2], want, atol=1e-9)
    assert got["D_step"].dims == ("step", "z", "y") and np.isnan(got["D_step"].values[:, 1, 4]).all()
    np.testing.assert_allclose(got["D_step"].values[1, 2], 2 * frac, atol=1e-9)
    # a DataArray is masked alike
    assert np.isnan(measured_cell_means(ref["D"], meas).values[1, 4])


def test_cell_means_keeps_the_same_grid_and_skips_uncovered_cells():
    from granmri.fields import cell_edges, cell_means

    a = small_field()
    same = cell_means(a.assign_coords(y=a["y"].values + 1e-12), a)
    assert np.array_equal(same["D"].values, a["D"].values, equal_nan=True)
    np.testing.assert_allclose(cell_edges([1.0, 2.0, 4.0]), [0.5, 1.5, 3.0, 5.0])
    # D is linear in y on 20..25: a cell mean there is the value at its centre
    like = make_field([21.0, 22.0, 23.0], [5.0, 6.0], np.zeros((2, 3)))
    np.testing.assert_allclose(cell_means(a["D"], like).values, [[0.2, 0.4, 0.6]] * 2, atol=1e-12)
    # cells beyond the field's last node (y 44.5) are NaN, the one across it the mean of its covered part
    like = make_field([44.0, 46.0, 48.0], [5.0, 6.0], np.zeros((2, 3)))
    got = cell_means(a["D"], like).values
    np.testing.assert_allclose(got[:, 0], 1.0, atol=1e-12)
    assert np.isnan(got[:, 1:]).all()


def test_cell_means_interpolates_a_field_no_finer_than_the_cells():
    """A field of 1 mm cells shifted by 0.3 mm holds cell values itself: it is interpolated
    at the cell centres (as on_grid), not smoothed by averaging its interpolant."""
    from granmri.fields import cell_means, on_grid

    a = small_field()
    b = a.assign_coords(y=a["y"].values + 0.3)
    got, want = cell_means(b["D"], a).values, on_grid(b["D"], a).values
    ok = np.isfinite(want)   # on_grid is NaN beside the NaN node; cell_means the mean of the rest
    assert ok.sum() > 0.9 * ok.size
    np.testing.assert_allclose(got[ok], want[ok], atol=1e-12)


def test_cell_means_over_the_part_of_a_wall_cell_that_tracers_reach():
    """A ramp beside the bottom: D = 0 below z = 0.475 mm, rising linearly to 1 at 0.725 mm
    (both kinks at nodes of the 0.05 mm reference grid, so its bilinear interpolant is the
    ramp itself), averaged over 0.8 mm rows.  Tracers of 0.75 mm keep their centres
    0.375 mm above the bottom: the bottom cell's reach is 0.375 .. 0.8 mm, over which the
    ramp's mean is exactly (0.125 + 0.075) / 0.425; over the whole (covered) cell,
    0.025 .. 0.8 mm, it is 0.2 / 0.775.  Rows above are unchanged; a side wall's reach
    (y 0.375 ..) does not change a field constant in y; ``reach=False`` and a field without
    the coordinates give the whole cell."""
    from granmri.fields import REACH_COORDS, add_reach, cell_means, cell_reach

    yr = np.arange(0.025, 4.0, 0.05)
    zr = np.arange(0.025, 3.2, 0.05)
    Dr = np.tile(np.clip((zr - 0.475) / 0.25, 0, 1)[:, None], (1, yr.size))
    ref = make_field(yr, zr, Dr)
    cells = make_field(np.arange(0.5, 4.0, 1.0), np.arange(0.4, 3.2, 0.8), np.zeros((4, 4)))
    reached = add_reach(cells, y=(0.375, 4.0 - 0.375), z=(0.375, np.inf))
    assert set(reached.coords) >= set(REACH_COORDS["y"] + REACH_COORDS["z"])
    np.testing.assert_allclose(reached["z_reach_lo"].values, [0.375, 0.8, 1.6, 2.4])
    np.testing.assert_allclose(reached["z_reach_hi"].values, [0.8, 1.6, 2.4, 3.2])
    np.testing.assert_allclose(reached["y_reach_lo"].values, [0.375, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(reached["y_reach_hi"].values, [1.0, 2.0, 3.0, 3.625])
    got = cell_means(ref, reached)["D"].values
    np.testing.assert_allclose(got[0], 0.2 / 0.425, atol=1e-12)
    np.testing.assert_allclose(got[1:], 1.0, atol=1e-12)
    whole = 0.2 / 0.775
    np.testing.assert_allclose(cell_means(ref, reached, reach=False)["D"].values[0], whole, atol=1e-12)
    np.testing.assert_allclose(cell_means(ref, cells)["D"].values[0], whole, atol=1e-12)
    lo, hi, mid = cell_reach(reached, "z")
    np.testing.assert_allclose(mid, [0.5875, 1.2, 2.0, 2.8])
    np.testing.assert_allclose(cell_reach(cells, "z")[2], cells["z"].values)


def test_add_reach_bounds_and_file_round_trip(tmp_path):
    """A cell wholly beyond the range shrinks to zero extent at its edge nearest the range,
    a range bound inside a cell clips that cell only; a reversed range is an error naming it; the
    coordinates survive save/load and leave the data unchanged."""
    from granmri.fields import add_reach

    a = small_field()
    r = add_reach(a, y=(1.2, 2.7), z=None)
    np.testing.assert_allclose(r["y_reach_lo"].values[:4], [1.0, 1.2, 2.0, 3.0])
    np.testing.assert_allclose(r["y_reach_hi"].values[:4], [1.0, 2.0, 2.7, 3.0])
    np.testing.assert_array_equal(r["y_reach_lo"].values[3:], r["y_reach_hi"].values[3:])
    np.testing.assert_array_equal(r["y_reach_lo"].values[3:], a["y"].values[3:] - 0.5)
    np.testing.assert_array_equal(r["z_reach_lo"].values, a["z"].values - 0.5)
    with pytest.raises(FieldError, match="z range .* lo <= hi"):
        add_reach(a, z=(3.0, 1.0))
    back = load_field(save_field(r, tmp_path / "f.nc"))
    for c in ("y_reach_lo", "y_reach_hi", "z_reach_lo", "z_reach_hi"):
        np.testing.assert_array_equal(back[c].values, r[c].values)
    assert np.array_equal(back["D"].values, a["D"].values, equal_nan=True)


def test_cell_means_of_a_measured_field_on_another_grid_keeps_its_wall_rows():
    """Two measured fields with the bottom row's reach 0.375 .. 0.8 mm, one on a grid shifted
    by 0.3 mm in y (not the same grid, no finer: interpolated): each bottom-row value is the
    mean over the same 0.375 .. 0.8 mm, so it is compared with the other's bottom row (0.3),
    not with a value interpolated at 0.5875 mm between the other's rows at 0.4 and 1.2 mm
    (0.3 + 0.7 * 0.1875 / 0.8 = 0.464)."""
    from granmri.fields import add_reach, cell_means

    y, z = np.arange(0.5, 10.0, 1.0), np.arange(0.4, 3.2, 0.8)
    D = np.tile(np.array([0.3, 1.0, 1.0, 1.0])[:, None], (1, y.size))
    a = add_reach(make_field(y, z, D), y=(0.375, 9.625), z=(0.375, np.inf))
    b = add_reach(make_field(y + 0.3, z, D), y=(0.675, 9.925), z=(0.375, np.inf))
    got = cell_means(b["D"], a).values
    np.testing.assert_allclose(got[0, 1:-1], 0.3, atol=1e-12)
    np.testing.assert_allclose(got[1:, 1:-1], 1.0, atol=1e-12)
    assert cell_means(b["D"], a, reach=False).values[0, 1] == pytest.approx(0.3, abs=1e-12)


def test_values_at_is_bilinear_clamped_and_leaves_holes_empty():
    """values_at: exact on a bilinear field inside the grid, the edge nodes' value beyond
    them (a model covering the cell), a point beside a hole read from the finite nodes with
    the interpolant's weights, NaN where those carry less than half the weight."""
    from granmri.fields import same_grid, values_at

    y, z = np.array([0.5, 1.5, 2.5, 3.5]), np.array([0.25, 0.75, 1.25])
    D = 0.2 * y[None, :] + 0.4 * z[:, None] + 0.1 * y[None, :] * z[:, None]
    f = make_field(y, z, D)
    yp, zp = np.array([1.0, 2.2, 3.4, 0.1, 3.9]), np.array([0.5, 1.0, 0.3, 0.6, 1.4])
    yc, zc = np.clip(yp, 0.5, 3.5), np.clip(zp, 0.25, 1.25)
    np.testing.assert_allclose(values_at(f, yp, zp), 0.2 * yc + 0.4 * zc + 0.1 * yc * zc, rtol=0, atol=1e-12)
    H = D.copy()
    H[1, 1] = np.nan
    h = make_field(y, z, H)
    # (1.0, 0.5): weights 1/4 each on (0.5|1.5) x (0.25|0.75); the NaN node's quarter left out
    fin = [D[0, 0], D[0, 1], D[1, 0]]
    got = values_at(h, [1.0, 1.4, 3.0], [0.5, 0.7, 1.0])
    assert got[0] == pytest.approx(np.mean(fin), abs=1e-12)
    assert np.isnan(got[1])                      # 0.81 of its weight on the hole
    assert got[2] == pytest.approx(values_at(f, [3.0], [1.0])[0], abs=1e-12)   # away from it: unchanged
    assert same_grid(f, h) and not same_grid(f, f.isel(y=slice(1, None)))


def test_values_at_reads_nothing_beyond_the_outer_cells():
    """values_at clamps a point between the outer nodes and the cell's edge (a model field's
    strip up to the wall) but gives NaN beyond the field's outer cell edges: a field cut short
    (nodes up to y = 20.55 mm, its cells up to 20.6) has no value at y = 21 or 30, where
    clamping would read the edge's value as if it were there (and the same in z)."""
    from granmri.fields import make_field, values_at

    y, z = np.arange(0.05, 20.6, 0.1), np.arange(0.05, 5.0, 0.1)
    D = np.broadcast_to(y / 20.6, (z.size, y.size))
    f = make_field(y, z, D)
    v = values_at(f, np.array([0.0, 10.0, 20.58, 20.62, 21.0, 30.0, 10.0, 10.0]),
                  np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 4.99, 5.2]))
    np.testing.assert_allclose(v[:3], [0.05 / 20.6, 10.0 / 20.6, 20.55 / 20.6], rtol=1e-12)
    assert np.isnan(v[3:6]).all() and np.isfinite(v[6]) and np.isnan(v[7])
    holed = f.assign(D=f["D"].where(f["y"] < 15))   # the hole path keeps the same bounds
    w = values_at(holed, np.array([5.0, 21.0]), np.array([1.0, 1.0]))
    assert np.isfinite(w[0]) and np.isnan(w[1])
