"""Tests killing the survivors of the mutation run of granmri/excavation/stitch.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes."""

import numpy as np
import pandas as pd
import pytest

from granmri.excavation import stitch
from granmri.fields import Grid


def _profile(y, D):
    return pd.DataFrame({"y": y, "D": D, "x_b": D, "x_b_err": 0.1, "D_err": 0.01, "valid_frac": 1.0, "flag": "ok"})


Y = np.arange(0.05, 4, 0.1)    # 0.1 mm rows over 0..4 mm


def test_default_grid_is_half_a_millimetre_and_history_names_it():
    """grid defaults to 0.5 mm (cells in y, nodes at most 0.5 mm apart in z); the history
    names the number of layers, their z range, the method and the y spacing."""
    profs = [_profile(Y, np.full(Y.size, v)) for v in (0.2, 0.4, 0.6)]
    ds = stitch(profs, [3.0, 1.0, 2.0], width=4.0, method="linear")
    np.testing.assert_allclose(ds.y.values, np.arange(0.25, 4.0, 0.5))
    np.testing.assert_allclose(ds.z.values, np.arange(1.0, 3.01, 0.5))
    h = ds.attrs["history"]
    assert "stitched 3 layers z = 1.00..3.00 mm, linear in z between layers, dy = 0.5 mm" in h


def test_history_y_spacing_is_that_of_the_cells():
    """The y spacing in the history is the cells' own (4 mm over 3 cells of about 1.2 mm
    are 1.33 mm; over 2 cells of about 1.8 mm 2 mm), and the grid's dy for a single cell."""
    profs = [_profile(Y, np.full(Y.size, v)) for v in (0.2, 0.6)]
    ds = stitch(profs, [1.0, 2.0], grid=Grid(dy=1.2, dz=0.5), width=4.0)
    assert ds.sizes["y"] == 3 and "dy = 1.33 mm" in ds.attrs["history"]
    two = stitch(profs, [1.0, 2.0], grid=Grid(dy=1.8, dz=0.5), width=4.0)
    assert two.sizes["y"] == 2 and "dy = 2 mm" in two.attrs["history"]
    one = stitch(profs, [1.0, 2.0], grid=Grid(dy=4.0, dz=0.5), width=4.0)
    assert one.sizes["y"] == 1 and "dy = 4 mm" in one.attrs["history"]


def test_profiles_and_heights_must_match_in_number():
    profs = [_profile(Y, np.full(Y.size, v)) for v in (0.2, 0.4, 0.6)]
    with pytest.raises(ValueError, match="3 profiles but 2 layer heights"):
        stitch(profs, [1.0, 2.0])
    with pytest.raises(ValueError, match="2 profiles but 3 layer heights"):
        stitch(profs[:2], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="at least 2 layers"):
        stitch(profs[:1], [1.0])
    two = stitch(profs[:2], [1.0, 2.0], width=4.0)    # two layers are enough
    assert np.isfinite(two.D.values).all()


def test_a_column_without_data_does_not_end_the_stitching():
    """A y column with no data in any layer, and one with data in a single layer between
    nodes, are left NaN; the columns after them are still filled."""
    D0 = np.full(Y.size, 0.2)
    D1 = np.full(Y.size, 0.5)
    D2 = np.full(Y.size, 0.8)
    for D in (D0, D1, D2):
        D[Y < 1] = np.nan                    # column 0 (0..1 mm): no data at all
    D0[(Y > 1) & (Y < 2)] = np.nan           # column 1: data only in the layer at 1.3 mm,
    D2[(Y > 1) & (Y < 2)] = np.nan           # which is no node of the 1 mm grid
    profs = [_profile(Y, D) for D in (D0, D1, D2)]
    ds = stitch(profs, [0.0, 1.3, 3.0], grid=Grid(dy=1.0, dz=1.0), width=4.0, method="linear")
    np.testing.assert_allclose(ds.z.values, [0.0, 1.0, 2.0, 3.0])
    assert np.isnan(ds.D.values[:, 0]).all() and np.isnan(ds.D.values[:, 1]).all()
    assert (ds["count"].values[:, :2] == 0).all()
    for j in (2, 3):
        np.testing.assert_allclose(ds.D.values[:, j], [0.2, 0.2 + 0.3 / 1.3, 0.5 + 0.3 * 0.7 / 1.7, 0.8])


def test_linear_never_extrapolates_past_a_column_s_own_layers():
    """Linear interpolation at a column whose lowest and highest layers have no data: the
    nodes below its lowest and above its highest finite layer are NaN (not the straight
    line continued)."""
    D = [np.full(Y.size, v) for v in (0.1, 0.3, 0.5, 0.7)]
    D[0][Y > 2] = np.nan
    D[3][Y > 2] = np.nan
    profs = [_profile(Y, d) for d in D]
    ds = stitch(profs, [0.0, 1.0, 2.0, 3.0], grid=Grid(dy=1.0, dz=0.5), width=4.0, method="linear")
    col = ds.D.values[:, 3]
    np.testing.assert_allclose(ds.z.values, np.arange(0.0, 3.01, 0.5))
    assert np.isnan(col[:2]).all() and np.isnan(col[-2:]).all()
    np.testing.assert_allclose(col[2:5], [0.3, 0.4, 0.5])
    np.testing.assert_allclose(ds.D.values[:, 0], np.linspace(0.1, 0.7, 7))


def test_count_at_a_layer_node_is_that_layer_s_rows():
    """At a node on a layer (the lowest and the highest included) only that layer is
    used: its rows per cell (10 rows of 0.1 mm in a 1 mm cell); between layers both."""
    profs = [_profile(Y, np.full(Y.size, v)) for v in (0.2, 0.4, 0.6)]
    ds = stitch(profs, [1.0, 2.0, 3.0], grid=Grid(dy=1.0, dz=0.5), width=4.0, method="linear")
    np.testing.assert_allclose(ds.z.values, [1.0, 1.5, 2.0, 2.5, 3.0])
    np.testing.assert_array_equal(ds["count"].values[:, 0], [10, 20, 10, 20, 10])
