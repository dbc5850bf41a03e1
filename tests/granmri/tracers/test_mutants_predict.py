"""Tests killing the survivors of the mutation run of granmri/tracers/predict.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes."""

import numpy as np
from scipy import ndimage

from granmri.tracers import predict_table, table_interpolator, vote_table


def test_predict_table_cells_exact_medians_and_edges():
    """A 3 x 4 grid of cells, each holding its own value (10 iz + iy) three times: the
    table is exactly those values, the cell centres those of equal bins spanning the
    range ((hi - lo) / ceil(span / bin) wide: 2.2 mm in 0.5 mm bins are 5 of 0.44 mm,
    4 mm in 1.6 mm bins 3 of 1.33 mm)."""
    yc = np.array([0.22, 0.66, 1.10, 1.54, 1.98])
    zc = np.array([2, 6, 10]) / 3
    y, z, v = [], [], []
    for iz, zz in enumerate(zc):
        for iy, yy in enumerate(yc):
            for k in range(3):
                y.append(yy + 0.1 * (k - 1))
                z.append(zz + 0.4 * (k - 1))
                v.append(10 * iz + iy + 0.01 * (k - 1))
    t = predict_table(np.array(v), np.array(y), np.array(z), bin_y=0.5, bin_z=1.6, yz_range=((0, 2.2), (0, 4.0)))
    np.testing.assert_allclose(t.y, yc, atol=1e-12)
    np.testing.assert_allclose(t.z, zc, atol=1e-12)
    np.testing.assert_allclose(t.dx, 10 * np.arange(3)[:, None] + np.arange(5)[None, :], atol=1e-12)
    assert (t.n == 3).all()


def test_predict_table_defaults_min_count_and_smoothing():
    """Defaults: 0.5 mm bins in y, 1.6 mm in z, the data's range; a cell with fewer than
    3 values takes its neighbour's median (not its own); ``smooth`` is
    ndimage.gaussian_filter(mode="nearest") of the filled table."""
    y = np.r_[np.full(3, 0.1), np.full(2, 0.9), 1.0]        # cell 0: three 1.0; cell 1: two 5.0 (+ a 2.0)
    z = np.zeros(y.size)
    z[-1] = 0.0
    dx = np.r_[np.full(3, 1.0), np.full(2, 5.0), 2.0]
    t = predict_table(dx, y, z)
    np.testing.assert_allclose(t.y, [0.325, 0.775])         # 0.1..1.0 in 2 bins of 0.45 mm
    np.testing.assert_allclose(t.z, [0.0])                  # one value in z: a 1.6 mm cell around it
    np.testing.assert_array_equal(t.n, [[3, 3]])
    np.testing.assert_allclose(t.dx, [[1.0, 5.0]])          # three values: the median 5.0
    spread = predict_table(np.ones(4), np.array([0.0, 0.9, 0.0, 0.9]), np.array([0.0, 0.0, 3.0, 3.0]))
    np.testing.assert_allclose(spread.z, [0.75, 2.25])      # 3 mm in bins of about 1.6 mm: 2 of 1.5
    np.testing.assert_allclose(spread.y, [0.225, 0.675])    # 0.9 mm in bins of about 0.5 mm: 2 of 0.45
    few = predict_table(dx[:5], y[:5], z[:5])
    np.testing.assert_allclose(few.dx, [[1.0, 1.0]])        # two values < min_count 3: filled
    raw, sm = smoothed_tables(SMOOTH_SEED)
    np.testing.assert_allclose(sm.dx, ndimage.gaussian_filter(raw.dx, 1.0, mode="nearest"), atol=1e-12)
    # row "predict_table smoothing ..." of docs/test-tolerances.md
    assert np.abs(sm.dx - raw.dx).max() > 3.12  # 4-sigma bound over seeds 0-9: 4.01 +- 0.22, 3.117 (was 0.5, then 3.1)


SMOOTH_SEED = 2  # the rng seed of the test above; the benchmark varies it over 0..9


def smoothed_tables(seed):
    """predict_table of dx = y z at 600 random points (seed ``seed``) in 1 x 2 mm cells, raw
    and smoothed by one cell: (raw, smoothed).  Also used by
    benchmarks/bench_test_tolerances.py."""
    rng = np.random.default_rng(seed)
    yy, zz = rng.uniform(0, 4, 600), rng.uniform(0, 6, 600)
    vv = yy * zz
    raw = predict_table(vv, yy, zz, bin_y=1.0, bin_z=2.0, yz_range=((0, 4), (0, 6)), min_count=1)
    return raw, predict_table(vv, yy, zz, bin_y=1.0, bin_z=2.0, yz_range=((0, 4), (0, 6)), min_count=1, smooth=1.0)


def test_predict_table_values_on_the_top_edges_go_to_the_last_cells():
    """The data's own range: the largest y and z lie on the last edges and belong to the
    last cells (2 x 2 cells: y edges 0, 0.5, 1; z edges 0, 1.5, 3)."""
    t = predict_table(np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.5, 1.0]), np.array([0.0, 1.0, 3.0]),
                      bin_y=0.6, bin_z=1.6, min_count=1)
    np.testing.assert_allclose(t.y, [0.25, 0.75])
    np.testing.assert_allclose(t.z, [0.75, 2.25])
    np.testing.assert_array_equal(t.n, [[1, 1], [0, 1]])
    assert t.dx[0, 0] == 1.0 and t.dx[0, 1] == 2.0 and t.dx[1, 1] == 3.0


def test_predict_table_without_values():
    """No displacements: a table of zeros over (0, 1) x (0, 1), centres of its bins."""
    t = predict_table(np.zeros(0), np.zeros(0), np.zeros(0), bin_y=0.4, bin_z=1.5)
    np.testing.assert_allclose(t.y, [1 / 6, 0.5, 5 / 6])
    np.testing.assert_allclose(t.z, [0.5])
    np.testing.assert_array_equal(t.dx, np.zeros((1, 3)))


def test_table_interpolator_single_row_or_column_is_constant_across_it():
    """A table one cell wide in y is constant in y and linear in z (and vice versa)."""
    f = table_interpolator(np.array([3.0]), np.array([0.0, 2.0, 4.0]), np.array([[1.0], [2.0], [4.0]]))
    np.testing.assert_allclose(f([-10.0, 3.0, 50.0, 3.0], [1.0, 1.0, 3.0, 9.0]), [1.5, 1.5, 3.0, 4.0])
    g = table_interpolator(np.array([0.0, 1.0, 2.0]), np.array([5.0]), np.array([[0.0, 2.0, 3.0]]))
    np.testing.assert_allclose(g([0.5, 1.5, 7.0, 0.25], [-3.0, 5.0, 99.0, 5.0]), [1.0, 2.5, 3.0, 0.5])


def _pairs(rng, n, shift_of):
    A = np.column_stack([rng.uniform(0, 40, n), rng.uniform(0, 20, n), rng.uniform(0, 6, n)])
    B = A.copy()
    B[:, 0] += shift_of(A)
    return A, B


def test_vote_table_per_cell_modes_window_and_grid():
    """Displacements that differ per (y, z) cell (0.6 + 0.15 iy + 0.3 iz per frame, two
    frames apart, 4 x 3 cells) are found in every cell to a histogram bin; four copies of
    every tracer displaced by 1.95 per frame (four times as many votes, just outside
    ``dx_range``), and four copies displaced 0.25 per frame more but 1.5 ``r_y`` away in y
    (not candidates), must not win."""
    rng = np.random.default_rng(4)
    dframe = 2.0
    W, H = 19.99, 5.99       # 4 x 3 cells of about 5 x 2 mm

    def shift(P):
        iy = np.clip((P[:, 1] // (W / 4)).astype(int), 0, 3)
        iz = np.clip((P[:, 2] // (H / 3)).astype(int), 0, 2)
        return dframe * (0.6 + 0.15 * iy + 0.3 * iz)

    A, B = _pairs(rng, 1500, shift)
    keep = (A[:, 1] < W) & (A[:, 2] < H)
    A, B = A[keep], B[keep]
    corner = np.array([[20.0, W, H]])             # a pair on the top edges: the last cell
    A, B = np.vstack([A, corner]), np.vstack([B, corner + [dframe * 1.65, 0.0, 0.0]])
    ghosts = [A + [dframe * 1.95 + 0.003 * k, 0.0, 0.0] for k in range(4)]
    # and four copies 1.5 r_y away in y (no pairs: |dy| > r_y) displaced 0.25 more
    ghosts += [A + np.column_stack([shift(A) + dframe * 0.25 + 0.003 * k, np.full(len(A), 0.075),
                                    np.zeros(len(A))]) for k in range(4)]
    t = vote_table(A, np.vstack([B, *ghosts]), dframe, dx_range=(0.5, 1.8), r_y=0.05, r_z=0.05, bin_y=5.0,
                   bin_z=2.0, yz_range=((0, W), (0, H)))
    assert t.dx.shape == (3, 4)
    np.testing.assert_allclose(t.y, W / 8 * np.array([1, 3, 5, 7]))
    np.testing.assert_allclose(t.z, H / 6 * np.array([1, 3, 5]))
    expect = 0.6 + 0.15 * np.arange(4)[None, :] + 0.3 * np.arange(3)[:, None]
    # to one histogram bin (the 0.7-cell smoothing across cells moves a mode by one)
    assert np.abs(t.dx - expect).max() <= 0.05 + 1e-9


def test_predict_table_span_of_whole_bins():
    """A range of exactly k bin widths is k bins of that width (10 mm in 1 mm bins: 10 cells
    centred at 0.5 ... 9.5 mm; the mutation run found 11 cells of 0.91 mm)."""
    y = np.arange(0.5, 10.0, 1.0)
    z = np.full(y.size, 0.5)
    t = predict_table(y.copy(), y, z, bin_y=1.0, bin_z=1.0, yz_range=((0, 10.0), (0, 1.0)), min_count=1)
    np.testing.assert_allclose(t.y, y, atol=1e-12)
    np.testing.assert_allclose(t.dx[0], y, atol=1e-12)
