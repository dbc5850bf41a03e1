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
    """Row "predict_table (400 values, noise 0.01 mm) ..." of docs/test-tolerances.md."""
    t, n, err = predict_table_errors(PREDICT_SEED)
    assert isinstance(t, DisplacementTable) and t.dx.shape == (t.z.size, t.y.size) == t.n.shape
    assert t.n.sum() == n
    assert err < PREDICT_BAR


PREDICT_BAR = 0.012  # 4-sigma bound over seeds 0-9: 0.0057 +- 0.0016 mm (was 0.02)
PREDICT_SEED = 0  # the rng seed of the test above; the benchmark varies it over 0..9


def predict_table_errors(seed):
    """predict_table of 400 displacements (a step 0 -> 2.5 mm at y = 5 mm, normal noise
    0.01 mm, seed ``seed``) in 1 x 2 mm cells: (the table, the number of values, the largest
    |cell median - truth| away from the step and |interpolated - truth| at two points, mm).
    Also used by benchmarks/bench_test_tolerances.py."""
    rng = np.random.default_rng(seed)
    y = rng.uniform(0, 10, 400)
    z = rng.uniform(0, 4, 400)
    dx = np.where(y > 5, 2.5, 0.0) + rng.normal(0, 0.01, y.size)
    t = predict_table(dx, y, z, bin_y=1.0, bin_z=2.0, yz_range=((0, 10), (0, 4)))
    err = max(np.abs(t.dx[:, t.y > 5.5] - 2.5).max(), np.abs(t.dx[:, t.y < 4.5]).max(),
              np.abs(t.interpolator()([9.0, 1.0], [1.0, 3.0]) - [2.5, 0.0]).max())
    return t, y.size, float(err)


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
