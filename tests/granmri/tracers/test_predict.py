"""The displacement tables of the linker (granmri.tracers.predict)."""

import numpy as np
import pytest

from granmri.tracers import DisplacementTable, fill_table, predict_table, table_interpolator, vote_table


def test_fill_table_nearest_and_degenerate():
    T = np.array([[1.0, np.nan, np.nan], [np.nan, np.nan, 3.0]])
    F = fill_table(T)
    assert np.isfinite(F).all()
    assert F[0, 0] == 1.0 and F[1, 2] == 3.0 and F[0, 1] == 1.0 and F[1, 1] == 3.0
    full = np.ones((2, 2))
    assert fill_table(full) is full  # nothing to fill: the table itself
    np.testing.assert_array_equal(fill_table(np.full((2, 3), np.nan)), np.zeros((2, 3)))


def test_table_interpolator_bilinear_and_clamped():
    y = np.array([0.0, 10.0])
    z = np.array([0.0, 5.0])
    f = table_interpolator(y, z, np.array([[0.0, 1.0], [2.0, 3.0]]))
    np.testing.assert_allclose(f([5.0, 0.0, -4.0, 99.0], [0.0, 2.5, 0.0, 99.0]), [0.5, 1.0, 0.0, 3.0])
    one = table_interpolator(np.array([2.0]), np.array([1.0]), np.array([[4.0]]))  # one cell: a constant
    np.testing.assert_allclose(one([0.0, 7.0], [3.0, -1.0]), [4.0, 4.0])


def test_predict_table_medians_and_counts():
    rng = np.random.default_rng(0)
    y = rng.uniform(0, 10, 400)
    z = rng.uniform(0, 4, 400)
    dx = np.where(y > 5, 2.5, 0.0) + rng.normal(0, 0.01, y.size)
    t = predict_table(dx, y, z, bin_y=1.0, bin_z=2.0, yz_range=((0, 10), (0, 4)))
    assert isinstance(t, DisplacementTable) and t.dx.shape == (t.z.size, t.y.size) == t.n.shape
    assert t.n.sum() == y.size
    np.testing.assert_allclose(t.dx[:, t.y > 5.5], 2.5, atol=0.02)
    np.testing.assert_allclose(t.dx[:, t.y < 4.5], 0.0, atol=0.02)
    np.testing.assert_allclose(t.interpolator()([9.0, 1.0], [1.0, 3.0]), [2.5, 0.0], atol=0.02)


def test_vote_table_finds_the_step():
    rng = np.random.default_rng(1)
    A = np.column_stack([rng.uniform(0, 40, 300), rng.uniform(0, 20, 300), rng.uniform(0, 3, 300)])
    B = A + np.where(A[:, 1:2] > 10, [2.5, 0.0, 0.0], [0.0, 0.0, 0.0])
    t = vote_table(A, B, 1.0, dx_range=(-0.75, 3.25), r_y=0.3, r_z=0.5, bin_y=2.0, bin_z=3.0,
                   yz_range=((0, 20), (0, 3)))
    assert t.n is None and np.isfinite(t.dx).all()
    assert np.all(np.abs(t.dx[:, t.y > 12] - 2.5) <= 0.05) and np.all(np.abs(t.dx[:, t.y < 8]) <= 0.05)
    with pytest.raises(Exception):
        t.y = None  # frozen
