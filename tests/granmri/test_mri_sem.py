"""D_sem of granmri.mri: over the tracers, not the links (a tracer's links are not independent), pooled with
the cells of like gradient where a cell has few tracers, with the gradient correction's own error."""

import numpy as np
import pandas as pd
import pytest

from scipy.special import erf

from granmri.fields import Grid
from granmri.mri import _POOL_DOF, _clipped_stats, _gradient, _gradient_variance, displacement_field

D0 = 0.5


def _tracks(rng, cells, tracers, links, sd_tracer, sd_link):
    """``cells`` cells 1 mm wide in y, each with ``tracers`` tracers of ``links`` links
    (slider step 1 mm): a link's D is D0 + the tracer's offset (sd ``sd_tracer``, shared
    by its links) + its own noise (sd ``sd_link``)."""
    n = cells * tracers
    off = rng.normal(0.0, sd_tracer, n)
    d = D0 + off[:, None] + rng.normal(0.0, sd_link, (n, links))
    x = np.concatenate([np.zeros((n, 1)), np.cumsum(d, axis=1)], axis=1)
    y = np.repeat(np.arange(cells), tracers) + rng.uniform(0.1, 0.9, n)
    f = links + 1
    return pd.DataFrame({"x": x.ravel(), "y": np.repeat(y, f), "z": 0.0, "frame": np.tile(np.arange(f), n),
                         "particle": np.repeat(np.arange(n), f)}), d


def _field(t, cells):
    return displacement_field(t, step=1.0, grid=Grid(dy=1.0, dz=0.8), cell_width=float(cells), slice_z=[0.0],
                              min_count=2, clip=50.0, gradient_correction=False)


def sem_ratio(seed, N=800, G=6, L=12):
    """var(D) over N cells of G tracers of L correlated links / mean(D_sem^2): (ratio, field,
    link values)."""
    rng = np.random.default_rng(seed)
    t, d = _tracks(rng, N, G, L, 0.05, 0.05)
    fld = _field(t, N)
    return float(np.var(fld["D"].values[0], ddof=1) / np.mean(fld["D_sem"].values[0] ** 2)), fld, d


@pytest.mark.parametrize("seed", [0, 1])
def test_sem_matches_the_spread_of_correlated_cells(seed):
    # N cells of G tracers of L links with a per-tracer offset as large as the link noise:
    # the cells' D scatter by var = (sd_b^2 + sd_e^2 / L) / G.  With equal tracers per cell
    # the cluster-robust variance s_g^2 / G (s_g^2 the spread of the G tracer means) is
    # unbiased, so var_hat(D) / mean(D_sem^2) = 1 within 4 sigma of its relative spread
    # sqrt(2 / (N - 1) + 2 / ((G - 1) N)) (normal variances: chi^2 with N - 1 and, per
    # cell, G - 1 degrees of freedom).  The links-as-samples formula sd_links / sqrt(n)
    # is too small here: var(D) = (1 + 1/L) sd^2 / G = 0.181 sd^2 against its expected
    # (sd^2 (n - L) / (n - 1) + sd^2) / n = 0.0256 sd^2 (n = G L), a ratio of ~ 7.
    # docs/test-tolerances.md row "D_sem of correlated links ..." (seeds 0..9)
    N, G, L = 800, 6, 12
    ratio, fld, d = sem_ratio(seed, N, G, L)
    D = fld["D"].values[0]
    assert np.all(fld["n_tracks"].values[0] == G) and np.all(fld["count"].values[0] == G * L)
    tol = 4 * np.sqrt(2 / (N - 1) + 2 / ((G - 1) * N))
    assert abs(ratio - 1) < tol, (ratio, tol)
    links = d.reshape(N, G * L)
    old = links.std(axis=1, ddof=1) / np.sqrt(G * L)
    assert np.allclose(D, links.mean(axis=1))
    assert np.var(D, ddof=1) / np.mean(old ** 2) > 4


def test_own_estimate_is_the_tracer_jackknife():
    # a cell's own variance estimate against the explicit leave-one-tracer-out jackknife
    # (G - 1) / G * sum_g (D_(-g) - D)^2; one link per tracer: the links' sd^2 / n exactly
    rng = np.random.default_rng(3)
    v = rng.normal(0.5, 0.05, 30)
    groups = np.repeat([0, 1, 2, 3], [19, 1, 6, 4])
    m, var, n, nout, G, w, keep = _clipped_stats(v, 50.0, 0.02, groups)
    loo = np.array([v[groups != g].mean() for g in range(4)])
    assert (n, nout, G) == (30, 0, 4) and np.isclose(m, v.mean())
    assert np.isclose(var, 3 / 4 * np.sum((loo - m) ** 2), rtol=1e-12)
    assert np.isclose(w, (19 ** 2 + 1 + 36 + 16) / 30 ** 2)
    # the sandwich without the leverage term, G / (G - 1) sum n_g^2 (m_g - D)^2 / n^2, is
    # smaller here: the tracer of 19 links pulls the mean to itself
    mg = np.array([v[groups == g].mean() for g in range(4)])
    ng = np.bincount(groups)
    assert var > 1.5 * 4 / 3 * np.sum(ng ** 2 * (mg - m) ** 2) / 30 ** 2
    _, var1, *_ = _clipped_stats(v, 50.0, 0.02, np.arange(30))
    assert np.isclose(var1, v.var(ddof=1) / 30, rtol=1e-12)


def test_single_tracer_cells_get_the_pooled_tracer_variance():
    # cells of six tracers beside cells of one: a tracer's offset (sd 0.05) is shared by
    # its links (sd 0.005), so the one-tracer cells' error is about 0.05, not their links'
    # spread.  Their D_sem is the pooled per-tracer variance of the six-tracer cells (sum
    # over cells of (G - 1) own / w over sum of G - 1, w = 1 / G): computed here by hand
    rng = np.random.default_rng(4)
    t6, _ = _tracks(rng, 40, 6, 8, 0.05, 0.005)
    t1, d1 = _tracks(rng, 10, 1, 8, 0.05, 0.005)
    t1 = t1.assign(y=t1["y"] + 40, particle=t1["particle"] + t6["particle"].max() + 1)
    fld = _field(pd.concat([t6, t1], ignore_index=True), 50)
    T = fld["n_tracks"].values[0]
    assert np.all(T[:40] == 6) and np.all(T[40:] == 1)
    own = np.array([_clipped_stats(v, 50.0, 0.02, g)[1] for v, g in (_cell_values(t6, c) for c in range(40))])
    pooled = np.sum(5 * own * 6) / (5 * 40)
    assert np.allclose(fld["D_sem"].values[0, 40:], np.sqrt(pooled), rtol=1e-9)
    assert 0.035 < np.sqrt(pooled) < 0.07                      # about the tracers' 0.05
    assert np.all(fld["D_sem"].values[0, 40:] > 4 * d1.std(axis=1, ddof=1))   # not the links' spread
    # a six-tracer cell: its own estimate and the pooled one, weighted 5 : _POOL_DOF
    S6 = fld["D_sem"].values[0, :40]
    assert np.allclose(S6 ** 2, (5 * own + _POOL_DOF * pooled / 6) / (5 + _POOL_DOF), rtol=1e-9)


def _cell_values(t, cell):
    """Link D values and their tracer labels of cell ``cell`` (1 mm in y) of a table of _tracks."""
    from granmri.mri import link_displacements

    ln = link_displacements(t, 1.0)
    m = np.floor(ln["y"].to_numpy()) == cell
    return ln["D"].to_numpy()[m], ln["particle"].to_numpy()[m]


def test_gradient_and_its_variance_against_numpy_gradient():
    # with every cell known: numpy.gradient, and the variance of independent cells sum_k
    # a_ik^2 V_k with a the gradient's matrix, built here column by column from
    # numpy.gradient itself
    rng = np.random.default_rng(5)
    x = np.cumsum(rng.uniform(0.5, 1.5, 7))
    F = rng.normal(0, 1, (3, 7))
    V = rng.uniform(0.1, 1.0, (3, 7))
    A = np.stack([np.gradient(e, x) for e in np.eye(7)], axis=1)          # g = A f
    g, w = _gradient(F, np.ones(F.shape, bool), x, 1)
    assert np.allclose(g, np.gradient(F, x, axis=1), rtol=1e-12, atol=1e-12)
    assert np.allclose(_gradient_variance(w, V, 1), V @ (A ** 2).T, rtol=1e-12)
    gT, wT = _gradient(F.T, np.ones(F.T.shape, bool), x, 0)
    assert np.allclose(gT, g.T) and np.allclose(_gradient_variance(wT, V.T, 0), (V @ (A ** 2).T).T, rtol=1e-12)
    # a neighbour without a value (filled from a farther cell) is not used: one-sided to the
    # other, 0 with neither
    known = np.ones(7, bool)
    known[[2, 5]] = False
    F1 = np.where(known, F[0], 99.0)
    g1, w1 = _gradient(F1, known, x, 0)
    assert np.isclose(g1[1], (F1[1] - F1[0]) / (x[1] - x[0])) and np.isclose(g1[3], (F1[4] - F1[3]) / (x[4] - x[3]))
    assert np.isclose(g1[4], (F1[4] - F1[3]) / (x[4] - x[3])) and np.isclose(g1[6], 0.0)
    assert np.isclose(g1[2], np.gradient(F1, x)[2])          # a cell without a value: from both neighbours
    assert np.isclose(_gradient_variance(w1, V[0], 0)[1], (V[0, 0] + V[0, 1]) / (x[1] - x[0]) ** 2)


def _step_tracks(rng, rows=120, width_y=12.0, per_cell=4.0, links=10, erf_width=0.35, sd_link=0.01):
    """Tracers uniform over y in 0 .. ``width_y`` and z in ``rows`` rows of 0.8 mm (about
    ``per_cell`` in a 1 x 0.8 mm cell), each of ``links`` links of slider step 1 with D the
    erf step at y = width_y / 2 (erf width ``erf_width`` mm, sharper than the 1 mm cells,
    as at the bottom of a split-bottom cell) plus link noise."""
    n = rng.poisson(per_cell / 0.8 * width_y * 0.8 * rows)
    y = rng.uniform(0, width_y, n)
    z = rng.uniform(0, 0.8 * rows, n)
    d = 0.5 * (1 + erf((y - 0.5 * width_y) / erf_width))[:, None] + rng.normal(0, sd_link, (n, links))
    x = np.concatenate([np.zeros((n, 1)), np.cumsum(d, axis=1)], axis=1)
    f = links + 1
    return pd.DataFrame({"x": x.ravel(), "y": np.repeat(y, f), "z": np.repeat(z, f), "frame": np.tile(np.arange(f), n),
                         "particle": np.repeat(np.arange(n), f)})


def step_pulls(seed, rows=120, width_y=12.0, erf_width=0.35):
    """(D - truth) / D_sem of the step cells (cell mean of the truth 0.02 .. 0.98) and of the
    cells of one tracer, on a field of ``_step_tracks`` binned with the gradient correction
    (1 x 0.8 mm cells)."""
    rng = np.random.default_rng(seed)
    t = _step_tracks(rng, rows=rows, width_y=width_y, erf_width=erf_width)
    fld = displacement_field(t, step=1.0, grid=Grid(dy=1.0, dz=0.8, z_range=(0.0, 0.8 * rows)), cell_width=width_y,
                             diameter=None, min_count=2)
    yy = np.linspace(0, 1, 2001)[:-1] + 0.5 / 2000
    truth = np.array([np.mean(0.5 * (1 + erf((a + yy - 0.5 * width_y) / erf_width))) for a in range(int(width_y))])
    p = (fld["D"].values - truth[None, :]) / fld["D_sem"].values
    step = (truth > 0.02) & (truth < 0.98)
    ps = p[:, step]
    return ps[np.isfinite(ps)], p[(fld["n_tracks"].values == 1) & np.isfinite(p)]


@pytest.mark.parametrize("seed", [0, 1])
def test_sem_honest_in_steep_cells_of_few_tracers(seed):
    """A step sharper than the cells, about four tracers per cell (the bottom row of the
    full-height series): the gradient correction's linear model leaves each tracer a
    residual that depends on where it sits, and the tracer with most links used to make
    the others outliers and carry the cell (the clip on the links' spread), with a
    sandwich error that lost the leverage.  docs/test-tolerances.md rows "D_sem in steep
    cells of few tracers ..." (seeds 0..9): step cells' pull RMS 1.50 +- 0.42 (the old
    estimate 7.5 +- 0.6), median |pull| 0.675 +- 0.059 (Gaussian 0.674); one-tracer
    cells' pull RMS 0.89 +- 0.08 (the old 3.5 +- 0.5).  Bars at 4 sd.  The pull RMS of
    the step cells stays above 1 (heavy tails: a variance estimate from a few tracers)."""
    ps, p1 = step_pulls(seed)
    assert ps.size > 200 and p1.size > 80
    rms, med, rms1 = np.sqrt(np.mean(ps ** 2)), np.median(np.abs(ps)), np.sqrt(np.mean(p1 ** 2))
    assert rms < 2.5, rms
    assert 0.45 < med < 0.90, med
    assert 0.57 < rms1 < 1.20, rms1
