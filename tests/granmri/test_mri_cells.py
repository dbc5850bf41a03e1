"""The per-cell pass of granmri.mri's binning (clipped mean, tracer jackknife, kept offsets), computed for
every cell at once (``_cell_stats``), against its slow reference: ``_clipped_stats`` cell by cell
(``_cell_stats_loop``, the implementation before 2026-12-20)."""

from pathlib import Path

import numpy as np
import pytest

from data_synthetic.mri import Acquisition, true_tracks
from granmri._robust import group_median as _group_median
from granmri._robust import median_spread
from granmri.fields import Grid, load_field
from granmri.mri import _bin_links, _cell_stats, _cell_stats_loop, link_displacements
from model import load_scene

ROOT = Path(__file__).resolve().parents[2]

# Both sum the same values in another order (bincount's running sum against numpy's pairwise
# mean): D is O(1) and a cell has at most a few hundred links, so the sums differ by a few
# hundred ulp at most (measured on the demo's 33760 links: D by 5.6e-16 absolute,
# 1.7e-13 relative, D_sem by 4.9e-14 relative); the clip's medians are the same numbers
# (median and tracer means in the same order), so the kept links and the counts are equal.
RTOL, ATOL = 1e-12, 1e-14


@pytest.fixture(scope="module")
def tracks():
    """True tracks of the reference dataset's Monte Carlo field (10 scans, its 20 slices),
    with location noise (0.02 mm in x and y, 0.05 mm in z) and 1 % mislocated rows (x off by
    1.5 mm sd: two outlier links each): every branch of the pass (one, two, three or more
    tracers per cell; links clipped; the tracers' spread and the change of D across the cell
    setting the clip)."""
    scene = load_scene("open_y066")
    field = load_field(ROOT / "data_synthetic" / "reference" / "mri_open_y066" / "field.nc")
    t = true_tracks(field, scene, seed=0, acquisition=Acquisition(n_scans=10, z_range=(0.4, 15.6)))
    rng = np.random.default_rng(1)
    for c, sd in (("x", 0.02), ("y", 0.02), ("z", 0.05)):
        t[c] = t[c] + rng.normal(0.0, sd, len(t))
    bad = rng.random(len(t)) < 0.01
    t.loc[bad, "x"] += rng.normal(0.0, 1.5, int(bad.sum()))
    return t, scene


@pytest.mark.parametrize("gradient_correction", [True, False])
def test_field_of_the_vectorised_pass_is_the_loops(tracks, gradient_correction):
    t, scene = tracks
    kw = dict(grid=Grid(), cell_width=40.0, slice_z=np.arange(0.4, 15.7, 0.8), min_count=5, clip=3.0, min_spread=0.02,
              gradient_correction=gradient_correction, scene=scene.to_dict(), source="test", diameter=0.75)
    links = link_displacements(t, 2.5)
    fast = _bin_links(links, t, **kw)
    slow = _bin_links(links, t, cell_stats=_cell_stats_loop, **kw)
    n = slow["n_tracks"].values
    # the table exercises every branch
    assert len(links) > 25000 and slow["outliers"].values.sum() > 300
    assert (n == 1).sum() > 10 and (n == 2).sum() > 30 and (n >= 3).sum() > 500
    for v in ("count", "n_tracks", "outliers"):
        assert np.array_equal(fast[v].values, slow[v].values), v
    for v in ("D", "D_sem"):
        assert np.array_equal(np.isfinite(fast[v].values), np.isfinite(slow[v].values)), v
        np.testing.assert_allclose(fast[v].values, slow[v].values, rtol=RTOL, atol=ATOL, err_msg=v)
    for c in fast.coords:
        assert np.array_equal(fast[c].values, slow[c].values), c


def test_cells_of_every_kind_against_the_loop():
    # hand-made cells: one value; one tracer of many links; two tracers; a tracer holding most
    # of the links beside a few others at another D (the tracers' spread sets the clip); a
    # mislinked value; equal values with no spread floor; a cell whose floor comes from
    # ``spread``; ties at an even count (the median of the two middle values)
    rng = np.random.default_rng(7)
    cells = [
        (np.array([0.3]), [5]),
        (0.5 + rng.normal(0, 0.01, 12), [2] * 12),
        (np.r_[0.2 + rng.normal(0, 0.01, 6), 0.3 + rng.normal(0, 0.01, 5)], [1] * 6 + [9] * 5),
        (np.r_[0.1 + rng.normal(0, 0.005, 19), 0.4, 0.45, 0.5], [3] * 19 + [4, 6, 8]),
        (np.r_[0.7 + rng.normal(0, 0.01, 15), 3.0], list(range(16))),
        (np.full(6, 0.25), [0, 0, 1, 1, 2, 2]),
        (np.r_[0.6 + rng.normal(0, 0.002, 8), 0.75], [1] * 4 + [2] * 5),
        (np.array([0.1, 0.1, 0.2, 0.2, 0.9, 0.9]), [4, 5, 4, 5, 4, 5]),
    ]
    key = np.concatenate([np.full(len(v), 3 * i + 1) for i, (v, _) in enumerate(cells)])
    v = np.concatenate([c[0] for c in cells])
    g = np.concatenate([np.asarray(c[1]) for c in cells])
    spread = np.zeros(3 * len(cells) + 2)
    spread[3 * 6 + 1] = 0.1
    off = (rng.uniform(-0.5, 0.5, v.size), rng.uniform(-0.4, 0.4, v.size))
    for min_spread in (0.0, 0.02):
        fast = _cell_stats(key, v, g, 3.0, min_spread, spread, off)
        slow = _cell_stats_loop(key, v, g, 3.0, min_spread, spread, off)
        for a, b in zip(fast[:7], slow[:7]):
            assert np.array_equal(np.isfinite(a), np.isfinite(b))
            np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL)
        for a, b in zip(fast[7], slow[7]):
            np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL)
        assert fast[4][4] == 1 and fast[4].sum() >= 1          # the mislinked value is dropped
        assert np.isnan(fast[2][0]) and np.isnan(fast[2][1])    # one tracer: no own estimate


def test_group_median_is_numpys():
    rng = np.random.default_rng(0)
    label = rng.integers(0, 50, 2000)
    x = np.round(rng.normal(size=2000), 2)                      # ties
    m = _group_median(x, label, 52)
    ref = np.array([np.median(x[label == i]) if np.any(label == i) else np.nan for i in range(52)])
    assert np.array_equal(m, ref, equal_nan=True)


def test_median_spread_is_the_median_and_mad_clip_of_each_group():
    """granmri._robust.median_spread (behind the cells' clip and tracer_points'): per value its
    distance from its group's median, per group 1.4826 MAD floored at min_spread, as numpy
    computes them group by group (bit for bit)."""
    rng = np.random.default_rng(1)
    label = rng.integers(0, 40, 1500)
    x = np.round(rng.standard_t(3, size=1500), 3)
    dev, s = median_spread(x, label, 41, 0.5)
    for i in range(40):
        g = label == i
        d = np.abs(x[g] - np.median(x[g]))
        assert np.array_equal(dev[g], d)
        assert s[i] == max(1.4826 * np.median(d), 0.5)
    assert np.isnan(s[40])                                        # a group without values
