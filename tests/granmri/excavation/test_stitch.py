"""granmri.excavation.stitch on profiles built in the test: interpolation between layers
only, never beyond them, and the output grid (granmri.fields.Grid)."""

import numpy as np
import pandas as pd
import pytest

from granmri.excavation import stitch
from granmri.fields import Grid


def _profile(y, D):
    return pd.DataFrame({"y": y, "D": D, "x_b": D, "x_b_err": 0.1, "D_err": 0.01, "valid_frac": 1.0, "flag": "ok"})


def test_stitch_interpolates_between_layers_only():
    y = np.arange(0.05, 10, 0.1)
    zs = [8.0, 5.0, 2.0, 1.0]  # excavation order (top first)
    f = lambda yy, zz: 0.1 * zz + 0.01 * yy  # noqa: E731  linear: both methods exact
    profs = [_profile(y, f(y, z)) for z in zs]
    profs[1].loc[profs[1]["y"] > 5, "D"] = np.nan  # half of the z=5 layer hidden
    for method in ("linear", "pchip"):
        ds = stitch(profs, zs, grid=0.5, width=10.0, method=method)
        assert ds.z.values[0] == 1.0 and ds.z.values[-1] == 8.0
        Y, Z = np.meshgrid(ds.y.values, ds.z.values)
        good = np.isfinite(ds.D.values)
        assert good.all()  # the hidden half is bridged from z=2 to z=8 (no max_gap)
        # bin averages of a linear function = value at the bin centre
        np.testing.assert_allclose(ds.D.values, f(Y, Z), atol=1e-9)
    ds = stitch(profs, zs, grid=Grid(dy=0.5, dz=0.5), width=10.0, max_gap=4.0, method="linear")
    gap = (ds.y.values[None, :] > 5) & (ds.z.values[:, None] > 2) & (ds.z.values[:, None] < 8)
    assert np.isnan(ds.D.values[gap]).all()
    assert np.isfinite(ds.D.values[~gap]).all()
    # count: rows of the layers used (5 rows per 0.5 mm bin; two layers between heights)
    assert ds["count"].sel(z=8.0).values[0] == 5
    assert ds["count"].values[1, 0] == 10


def test_stitch_never_extrapolates():
    y = np.arange(0.05, 4, 0.1)
    profs = [_profile(y, np.full(y.size, 0.3)), _profile(y, np.full(y.size, 0.7))]
    # a grid beyond the layers in z (0..9 mm, nodes 1.5 mm apart), two 1-mm cells in y
    ds = stitch(profs, [3.0, 6.0], grid=Grid(dy=1.0, dz=1.5, y_range=(0.5, 2.5), z_range=(0.0, 9.0)),
                method="linear")
    np.testing.assert_array_equal(ds.y.values, [1.0, 2.0])
    np.testing.assert_allclose(ds.z.values, [0.0, 1.5, 3.0, 4.5, 6.0, 7.5, 9.0])
    D = ds.D.values[:, 0]
    assert np.isnan(D[:2]).all() and np.isnan(D[-2:]).all()
    np.testing.assert_allclose(D[2:5], [0.3, 0.5, 0.7])
    with pytest.raises(ValueError, match="repeated"):
        stitch(profs, [3.0, 3.0])


def test_stitch_grid_rule():
    # y: cells of about dy over 0..width (Grid.edges); z: nodes from the lowest to the
    # highest layer, ceil(span / dz) + 1 of them, so at most dz apart
    y = np.arange(0.05, 45, 0.1)
    zs = [8.3, 4.0, 1.0]
    profs = [_profile(y, np.full(y.size, 0.1 * z)) for z in zs]
    for grid in (0.5, Grid(dy=0.5, dz=0.5)):
        ds = stitch(profs, zs, grid=grid, width=45.0)
        edges = np.linspace(0.0, 45.0, 91)
        np.testing.assert_array_equal(ds.y.values, 0.5 * (edges[1:] + edges[:-1]))
        np.testing.assert_array_equal(ds.z.values, np.linspace(1.0, 8.3, 16))
    ds = stitch(profs, zs, grid=Grid(dy=0.7, dz=2.0), width=45.0)
    np.testing.assert_array_equal(ds.z.values, np.linspace(1.0, 8.3, 5))
    assert len(ds.y) == 64
    with pytest.raises(ValueError, match="grid"):
        stitch(profs, zs, grid=-1.0)


def test_stitch_pchip_sem_and_default_width():
    """Survivors of the mutation run (docs/mutation-testing.md): with four layers and a
    curved D(z) the "pchip" method is scipy's PchipInterpolator through the layer values
    (and differs from straight lines); D_sem between two layers is propagated with the
    linear weights, sqrt(((1 - t) s_lo)^2 + (t s_hi)^2); without ``width`` the y range
    ends half a row beyond the last profile row (0.1 mm rows up to y = 9.95: width 10)."""
    from scipy.interpolate import PchipInterpolator

    y = np.arange(0.05, 10, 0.1)
    zs = np.array([1.0, 2.0, 4.0, 8.0])
    g = lambda z: z ** 2 / 64  # noqa: E731  curved in z, flat in y
    rng = np.random.default_rng(0)
    profs = []
    for k, z in enumerate(zs):  # row scatter grows with k: different D_sem per layer
        profs.append(_profile(y, g(z) + rng.normal(0, 0.002 * (k + 1), y.size)))
    pch = stitch(profs, zs, grid=0.5, method="pchip")
    lin = stitch(profs, zs, grid=0.5, method="linear")
    assert pch.y.values[-1] == pytest.approx(9.75) and pch.sizes["y"] == 20  # 0..10 in 0.5 mm cells
    at = {float(z): i for i, z in enumerate(pch.z.values)}
    for j in (0, 7, 19):
        dk = np.array([pch.D.values[at[z], j] for z in zs])
        sk = np.array([pch.D_sem.values[at[z], j] for z in zs])
        assert np.all(sk > 0)
        ref = PchipInterpolator(zs, dk)(pch.z.values)
        np.testing.assert_allclose(pch.D.values[:, j], ref, atol=1e-12)
        z = 6.0  # midway between the layers at 4 and 8 mm: t = 0.5
        np.testing.assert_allclose(lin.D.values[at[z], j], 0.5 * (dk[2] + dk[3]), atol=1e-12)
        assert abs(pch.D.values[at[z], j] - lin.D.values[at[z], j]) > 0.01
        expect = np.sqrt((0.5 * sk[2]) ** 2 + (0.5 * sk[3]) ** 2)
        assert pch.D_sem.values[at[z], j] == pytest.approx(expect, rel=1e-12)
        z = 5.0  # t = 0.25
        expect = np.sqrt((0.75 * sk[2]) ** 2 + (0.25 * sk[3]) ** 2)
        assert lin.D_sem.values[at[z], j] == pytest.approx(expect, rel=1e-12)
