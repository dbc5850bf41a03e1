"""D_sem of granmri.mri: cluster-robust over the tracers (a tracer's links are not independent)."""

import numpy as np
import pandas as pd
import pytest

from granmri.fields import Grid
from granmri.mri import displacement_field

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


def test_sem_of_independent_links_and_of_a_single_tracer():
    rng = np.random.default_rng(3)
    # one link per tracer: the cluster-robust error is the links' sd / sqrt(n) exactly
    N, G = 50, 9
    t, d = _tracks(rng, N, G, 1, 0.0, 0.05)
    fld = _field(t, N)
    v = d.reshape(N, G)
    assert np.allclose(fld["D_sem"].values[0], v.std(axis=1, ddof=1) / np.sqrt(G), rtol=1e-10, atol=0)
    assert np.all(fld["n_tracks"].values[0] == G)
    # a cell seen by one tracer only: no spread between tracers, the whole cell is one
    # sample with the links' standard deviation
    t, d = _tracks(rng, 3, 1, 8, 0.05, 0.05)
    fld = _field(t, 3)
    assert np.all(fld["n_tracks"].values[0] == 1)
    assert np.allclose(fld["D_sem"].values[0], d.std(axis=1, ddof=1), rtol=1e-10, atol=0)
