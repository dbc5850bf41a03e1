"""The numba kernels of locate's refinement against their slow numpy references (the
kernels of granmri/tracers/_spot_kernels.py and _kernels.py added for speed; the older
ones are compared in test_location.py)."""

import numpy as np

from granmri.tracers import _kernels as K0
from granmri.tracers import _spot_kernels as K
from granmri.tracers.location import (
    SpotProfile,
    _block_surface_span_numpy,
    _nearest_distances_numpy,
    _template_tables,
    _weighted_centroid_numpy,
    _window_integrals,
)


def test_nearest_distances_match_the_kd_tree():
    """Nearest-neighbour distances (sorted scan) equal the k-d tree's, with ties, a
    duplicate point, one point and none."""
    rng = np.random.default_rng(3)
    for n in (0, 1, 2, 40, 400):
        r, c = rng.uniform(0, 200, n), rng.uniform(0, 200, n)
        if n > 10:
            r[3], c[3] = r[4], c[4]  # a duplicate: distance 0
            r[5] = r[6]  # a tie in the sort key
        got = K.nearest_distances(r, c)
        if n < 2:
            assert np.all(np.isinf(got)) and got.size == n
        else:
            np.testing.assert_allclose(got, _nearest_distances_numpy(r, c), rtol=0, atol=1e-12)


def test_template_tables_and_window_integrals_match_numpy():
    """The fit's template tables and its window integrals (bar, tilt, false-detection
    model): the kernels equal the numpy expressions for a Gaussian, a disc and a disc
    smaller than its blur (the Gaussian limit)."""
    for prof in (SpotProfile(0.0, 0.7), SpotProfile(2.9, 0.8), SpotProfile(7.0, 0.64), SpotProfile(0.001, 2.0)):
        a = _template_tables(prof)
        b = _template_tables(prof, engine="numpy")
        assert a[0].size == b[0].size and a[2:] == b[2:]
        np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-12)
        ia, ib = _window_integrals(prof, a[:3]), _window_integrals(prof, b[:3], engine="numpy")
        assert ia.keys() == ib.keys()
        for k in ia:
            np.testing.assert_allclose(ia[k], ib[k], rtol=1e-12)


def test_block_surface_span_matches_numpy():
    """The background surface's flatness test (range and scatter of a quadratic surface
    over the block medians): kernel against numpy, square and oblong block grids."""
    rng = np.random.default_rng(4)
    for shape in ((4, 3), (8, 8), (3, 12)):
        med = rng.normal(size=shape) + np.linspace(0, 1, shape[1])[None, :] ** 2
        got, want = K.block_surface_span(med), _block_surface_span_numpy(med)
        assert got[0] and want[0]
        np.testing.assert_allclose(got[1:], want[1:], rtol=1e-10)


def test_gaussian_centroid_recurrence_matches_numpy():
    """The Gaussian-weighted centroid with its weights by recurrence (separable row sums)
    equals the numpy mean shift, windows cut by the border included."""
    rng = np.random.default_rng(5)
    yy, xx = np.mgrid[0:64, 0:64]
    r, c = rng.uniform(2, 62, 25), rng.uniform(2, 62, 25)
    r[:2], c[:2] = [0.4, 63.2], [30.0, 1.0]
    sig = sum(np.exp(-((yy - y) ** 2 + (xx - x) ** 2) / (2 * 1.3 ** 2)) for y, x in zip(r, c))
    sig = sig + rng.normal(0, 0.05, sig.shape)
    r0, c0 = np.rint(r).astype(np.int64), np.rint(c).astype(np.int64)
    for sw, half, it in ((1.3, 4, 4), (2.2, 9, 20), (0.7, 3, 1)):
        a = K0.weighted_centroid(sig, r0, c0, sw, half, it, 1e-3, 0.0)
        b = _weighted_centroid_numpy(sig, r0, c0, sw, half, it, 1e-3, 0.0)
        np.testing.assert_allclose(np.r_[a], np.r_[b], rtol=0, atol=1e-10)


def test_autocorrelation_halfwidth_matches_numpy():
    """The spot scale's half-maximum lag: the kernel (lags computed until the profile
    falls to a quarter of lag 1) against the numpy loop, on Gaussian spots of 1 and 2.5
    px and on pure noise (undefined: nan in both)."""
    from granmri.tracers.location import _autocorrelation_halfwidth_numpy

    rng = np.random.default_rng(6)
    yy, xx = np.mgrid[0:96, 0:96]
    for s in (1.0, 2.5):
        img = sum(np.exp(-((yy - y) ** 2 + (xx - x) ** 2) / (2 * s * s)) for y, x in rng.uniform(5, 91, (30, 2)))
        a = (img + rng.normal(0, 0.1, img.shape)).astype(np.float32)
        a -= np.float32(a.mean())
        got, want = K.autocorrelation_halfwidth(a, 32), _autocorrelation_halfwidth_numpy(a, 32)
        assert 1.0 * s < got < 2.5 * s  # the half maximum of a Gaussian's autocorrelation: 1.665 s
        np.testing.assert_allclose(got, want, rtol=1e-5)
    a = rng.normal(size=(96, 96)).astype(np.float32)
    a -= np.float32(a.mean())
    assert np.isnan(K.autocorrelation_halfwidth(a, 32)) == np.isnan(_autocorrelation_halfwidth_numpy(a, 32))
