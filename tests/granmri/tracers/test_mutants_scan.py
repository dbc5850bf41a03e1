"""Tests killing survivors of the mutation run of granmri/tracers/scan.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes."""

import numpy as np
import pandas as pd
import pytest

from granmri.tracers import locate_scan
from granmri.tracers.scan import _chain_slices, _split_chains
from tests.granmri.tracers.test_scan import _render_scan


def test_chains_join_mutual_nearest_neighbours_only():
    """Two seeds 1.5 px apart in slice 0, one of them continues into slice 1 (0.4 px
    from it): the detection of slice 1 joins its mutual nearest neighbour, not the other
    seed that merely has it as its nearest."""
    det = pd.DataFrame({"_j": [0, 0, 1], "y_px": [10.0, 10.0, 10.0], "x_px": [20.0, 21.5, 20.4]})
    g = _chain_slices(det, 2, 2.0)
    assert g[2] == g[0] and g[1] != g[0]


def _chain(xy, mass, g=0):
    return pd.DataFrame({"_g": g, "mass": mass, "x_px": [p[0] for p in xy], "y_px": [p[1] for p in xy]})


@pytest.mark.parametrize("toward, seeds", [("up", [0, 0, 1, 1, 1]), ("down", [0, 0, 0, 1, 1])])
def test_a_mass_minimum_splits_the_chain_toward_the_closer_neighbour(toward, seeds):
    """A chain of five slices whose mass dips in the middle is two seeds above each
    other; the faint middle slice goes with the neighbour closer to it in the image
    plane (slices 0.4 mm apart: a 0.75 mm seed in 0.8 mm slabs spans up to 4 slices, so
    no length cut)."""
    mid = (5.3, 5.0) if toward == "up" else (4.7, 5.0)
    det = _chain([(4.0, 5.0), (4.5, 5.0), mid, (5.5, 5.0), (6.0, 5.0)], [5.0, 8.0, 2.0, 8.0, 5.0])
    np.testing.assert_array_equal(_split_chains(det, 0.4, 0.75, 0.8), seeds)


def test_a_chain_too_long_for_one_seed_is_cut_at_its_jumps():
    """Six slices 0.8 mm apart with 0.8 mm slabs: a 0.75 mm seed spans at most 2, so the
    first chain of the scan is three seeds, cut at its two in-plane jumps (1.6 and 2.0 px;
    the steps between a seed's own slices are 0.1 px), and the shorter chain after it is
    left whole."""
    xy = [(0.0, 0.0), (0.1, 0.0), (1.7, 0.0), (1.8, 0.0), (3.8, 0.0), (3.9, 0.0)]
    det = pd.concat([_chain(xy, [5.0, 6.0, 7.0, 8.0, 9.0, 10.0]),
                     _chain([(30.0, 0.0), (30.1, 0.0)], [5.0, 6.0], g=1)], ignore_index=True)
    np.testing.assert_array_equal(_split_chains(det, 0.8, 0.75, 0.8), [0, 0, 1, 1, 2, 2, 3, 3])


PX = 0.156
DIAM = 0.75


def _scan(P, diam, slice_z, thickness, seed, shape=(48, 48), snr=30.0):
    """A small scan from the renderer's building blocks (test_scan's composer)."""
    return _render_scan(P, diam, slice_z, thickness, np.random.default_rng(seed), shape=shape, snr=snr)


@pytest.fixture(scope="module")
def edge_seeds():
    """Four slices of 0.8 mm at 0, 0.8, 1.6, 2.4 mm (slabs -0.4 ... 2.8 mm); one seed in
    the top slab below its centre (z = 2.2 mm, its lower cap in the slab below) and one
    in the bottom slab above its centre (z = 0.2 mm)."""
    return _edge_scan(EDGE_SEED)


EDGE_SEED = 0  # the noise seed of the end-slab scan; the benchmark varies it over 0..9


def _edge_scan(seed):
    P = np.array([[2.0, 2.0, 2.2], [5.0, 5.0, 0.2]])
    return _scan(P, np.full(2, DIAM), [0.0, 0.8, 1.6, 2.4], 0.8, seed=seed), P


def end_slab_errors(seed):
    """Height errors (mm) of locate_scan for the two end-slab seeds of _edge_scan(seed):
    top (z 2.2 mm), bottom (z 0.2 mm) and the number located.  Also used by
    benchmarks/bench_test_tolerances.py (rows "end-slab seeds ...")."""
    scan, P = _edge_scan(seed)
    return _end_slab_match(locate_scan(scan, DIAM), P)


def _end_slab_match(t, P):
    """The detections of ``t`` nearest (in-plane, within 0.3 mm) each seed of ``P``:
    dict of n (seeds matched), extra (other detections: noise maxima, e.g. render seed 10's
    one of mass 0.34 against the seeds' 13), top and bottom height errors (mm)."""
    xy = t[["x_image", "y_image"]].to_numpy() if "x_image" in t else t[["x", "y"]].to_numpy()
    d = np.hypot(xy[:, None, 0] - P[None, :, 0], xy[:, None, 1] - P[None, :, 1])
    j = d.argmin(axis=0)
    ok = d[j, np.arange(len(P))] < 0.3
    if not ok.all():
        return dict(n=int(ok.sum()), extra=len(t) - int(ok.sum()), top=np.nan, bottom=np.nan)
    z = t["z"].to_numpy()[j]
    return dict(n=2, extra=len(t) - 2, top=float(z[0] - P[0, 2]), bottom=float(z[1] - P[1, 2]))


def test_seeds_in_the_end_slabs_keep_their_height(edge_seeds):
    """The seeds of the end slabs are placed at their heights: the heights are clipped to
    the imaged slabs' outer faces (-0.4 and 2.8 mm), not to half a slab inside them (the
    top one at 2.0 mm, 0.2 mm below the seed).  Over noise seeds 0-9 the errors are
    -0.006 +- 0.008 (top) and 0.004 +- 0.008 mm (bottom), at most 0.017 (seeds 0-29: see
    END_SLAB_BARS); docs/test-tolerances.md
    rows "end-slab seeds ..." (tolC): bars at the 4-sigma bounds (were 0.05 mm for both,
    "with room")."""
    scan, P = edge_seeds
    e = _end_slab_match(locate_scan(scan, DIAM), P)
    # both seeds found; a noise maximum may be added (render seed 10 of 0..29: one, mass 0.34;
    # a blank 128 x 128 slice gives 0.015 +- 0.12 since locate recognises one, rows "blank
    # slice ..."; here 0.03 +- 0.18 over seeds 0..29, at most 1), so at most 1
    assert e["n"] == 2 and e["extra"] <= 1, e
    assert abs(e["top"]) < END_SLAB_BARS["top"] and abs(e["bottom"]) < END_SLAB_BARS["bottom"], e


# 4-sigma bounds over noise seeds 0-29 (top -0.0045 +- 0.0078, bottom 0.0046 +- 0.0069 mm;
# were 0.05, then 0.0389 / 0.0383 from seeds 0-9)
END_SLAB_BARS = {"top": 0.036, "bottom": 0.0322}


def test_an_unknown_z_method_is_refused(edge_seeds):
    scan, _ = edge_seeds
    with pytest.raises(ValueError, match="z_method must be 'fit', 'sphere', 'centroid' or 'peak', got 'auto'"):
        locate_scan(scan, DIAM, z_method="auto")


def test_extent_fit_recovers_a_vertical_extent_the_profile_determines():
    """Exact mass profiles (amplitude 20, noise 0.01) of seeds 0.68, 0.85 and 0.95 mm
    high in 0.3 mm slices (each seed spans 3-4 slices, so the profile tells extent from
    height; in 0.8 mm slices a seed spans two and only the prior decides): without a
    model error the fit returns the trial diameter nearest the truth (grid step 0.046
    mm), with the default 5 % one step of it towards the nominal 0.75 mm (the prior),
    the height to 0.005 mm either way; a fit the prior alone decided would return the
    nominal trial diameter, 0.761 mm, for all three."""
    from granmri.tracers.scan import _fit_extents, slab_mass_model

    zs = np.arange(14) * 0.3
    z_true, d_true = np.array([2.1, 2.2, 2.25]), np.array([0.68, 0.85, 0.95])
    k_lo = np.full(3, 4)
    ks = k_lo[:, None] + np.arange(6)[None, :]
    M = 20.0 * slab_mass_model(z_true[:, None] - zs[ks], d_true[:, None], 0.3)
    grid = 0.75 * np.linspace(0.65, 1.5, 15)
    near = np.array([np.argmin(np.abs(grid - v)) for v in d_true])
    z0, d0 = _fit_extents(M, zs, k_lo, 0.75, 0.3, np.full(3, 0.01), model_error=0.0)
    np.testing.assert_allclose(d0, grid[near], atol=1e-12)
    z, d = _fit_extents(M, zs, k_lo, 0.75, 0.3, np.full(3, 0.01))
    np.testing.assert_allclose(d, grid[near + np.sign(6 - near)], atol=1e-12)
    np.testing.assert_allclose(z0, z_true, atol=0.005)
    np.testing.assert_allclose(z, z_true, atol=0.005)


def test_mass_noise_is_the_spread_of_one_aperture_mass():
    """The noise given to the extent fit is the standard deviation of one aperture mass
    (sigma sqrt(pi) r for a disc of radius r px in noise of sd sigma per pixel): here
    compared with the spread of the aperture masses at 49 empty places 6 px apart (their
    apertures do not overlap) in each of the scan's 4 background-subtracted slices (the sd
    of 196 masses scatters by 1 / sqrt(392) = 5 %).  Row "aperture mass noise ..." of
    docs/test-tolerances.md (mass_noise_ratio, noise seeds 0-9): the bar is the bias plus
    4 sd."""
    n, ratio = mass_noise_ratio(1)
    assert n == 1
    assert abs(ratio - 1.0) < MASS_NOISE_BAR


MASS_NOISE_BAR = 0.205  # 4-sigma bound (was 0.25)


def mass_noise_ratio(seed):
    """(number of noise values, the noise locate_scan gives the extent fit of one seed /
    the measured sd of the aperture masses at empty places) on a 64 x 64 x 4 scan of
    noise seed ``seed``.  Also used by benchmarks/bench_test_tolerances.py."""
    import granmri.tracers.scan as S

    P = np.array([[2.0, 2.0, 1.2]])
    scan = _scan(P, np.full(1, DIAM), [0.0, 0.8, 1.6, 2.4], 0.8, seed=seed, shape=(64, 64))
    seen = {}
    real = S._seed_heights

    def spy(*args, **kw):
        seen["noise"] = np.asarray(args[-1], float)
        return real(*args, **kw)

    S._seed_heights = spy
    try:
        locate_scan(scan, DIAM)
    finally:
        S._seed_heights = real
    aperture = 0.5 * DIAM / PX + 0.5
    g = np.arange(22.0, 60.0, 6.0)                   # away from the seed at (12.8, 12.8) px
    r, c = (v.ravel() for v in np.meshgrid(g, g))
    masses = []
    for img in scan.data.astype(float):
        masses.append(S._aperture_mass(img - S.robust_background(img).level, r, c, aperture))
    return seen["noise"].size, float(seen["noise"][0] / np.std(np.concatenate(masses)))
