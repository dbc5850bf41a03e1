"""Physics of the fluctuating narrow band on coarse meshes (scale 3-4, CI-sized).

The same figures at paper resolution (scale 1), and the bias of each coarser scale, are
measured by benchmarks/bench_physics.py and written to docs/physics-paper-resolution.md;
the tolerances here are taken from that table (quoted in each test)."""

import numpy as np
import pytest

from granmri.profiles import fit_erf
from model import load_scene
from model.measure import escaping_fraction, exit_angle, half_crossing, incidence_angles, snell_ratio
from model.montecarlo.ensemble import run

INTERFACE = ((0.0, 10.0), (45.0, 30.0))  # refraction_tilted's tilted interface, mm

CLOSED = {"closed_h05": 5.0, "closed_h08": 8.0, "closed_h10": 10.0, "closed_h11": 11.0,
          "closed_h125": 12.5, "closed_h14": 14.0}


def closed_series(seed, n=100):
    """The escaping fraction (bands reaching 1 mm into the glass) of each closed scene,
    n realizations at scale 4, and the thickness where it crosses 1/2: dict ``frac`` (h ->
    fraction), ``h_half`` (mm), ``f10`` and ``f14`` (the fractions at 10 and 14 mm).  Also
    measured over seeds by benchmarks/bench_test_tolerances.py."""
    frac = {}
    for name, h in CLOSED.items():
        res = run(load_scene(name), n, seed=seed, scale=4.0, grid=0.5, progress=False)
        frac[h] = escaping_fraction(res, h)     # reaches at least 1 mm into the glass
    h_half = half_crossing(list(frac), list(frac.values()))
    return dict(frac=frac, h_half=float(h_half), f10=frac[10.0], f14=frac[14.0], f8=frac[8.0], f5=frac[5.0])


def test_closed_series_escape_and_critical_thickness():
    """The band escapes the corundum for h = 5, 8, 10 mm and stays in it at 14 mm; the
    escaping fraction crosses 1/2 at 11.71 +- 0.31 mm at this scale and n (seeds 0..9,
    docs/test-tolerances.md rows "closed series ..."; the paper: 12.5 mm, the closed form
    11.01 mm, scale 1 in docs/physics-paper-resolution.md).  Bars: the binomial 3 sigma
    from 1/2 on the fractions, mean +- 4 sd on the crossing (the former 11.5-13.5 mm
    failed for a seed at 11.1 mm)."""
    n = 100
    m = closed_series(1, n)
    frac = m["frac"]
    err = 3 * np.sqrt(0.25 / n)
    for h in (5.0, 8.0, 10.0):
        assert frac[h] > 0.5 + err, frac
    assert frac[14.0] < 0.5 - err, frac
    h_half = m["h_half"]
    assert 10.47 <= h_half <= 12.95, (h_half, frac)


def test_closed_cell_angle_of_incidence_fig7():
    """Paper Fig. 7 at CI scale: closed_h08 (below the split), the angle of incidence beta
    from the interface normal on each side of the zone, 1/sin beta against mu_h/mu_l =
    1.628.  docs/physics-paper-resolution.md section 3 (n = 400, pool:10): -3.6 % +- 1.0 %
    at scale 3, within 3 % at scale 1.  Bar at scale 3, n = 200 (fit error about 1.4 %):
    the bias plus 4 sigma, -9.2 % .. +2.0 %; an angle from the horizontal would be -22 %.
    Row "closed_h08 incidence ..." of docs/test-tolerances.md (seeds 0..9)."""
    rel, (L, R) = incidence_excess(1)
    assert -0.092 < rel < 0.020, (L, R)


def incidence_excess(seed):
    """(mean 1/sin beta of both sides / (mu_h / mu_l) - 1, (left, right) measurements) of
    closed_h08, n = 200 at scale 3, pool:10.  docs/test-tolerances.md row "closed_h08
    incidence"."""
    s = load_scene("closed_h08")
    res = run(s, 200, seed=seed, scale=3.0, grid=0.25, mesh_policy="pool:10", progress=False)
    L, R = incidence_angles(s, res.field, 8.0)
    ratio = s.material("corundum").mu / s.material("glass").mu
    mean = 0.5 * (L.inverse_sine[0] + R.inverse_sine[0])
    return float(mean / ratio - 1), (L, R)


def test_open_cell_exit_angle_against_the_paper_resolution_value():
    """open_y066 (equilibrated pressure): the angle (from the interface normal, the
    horizontal) at which the zone leaves the split.  docs/physics-paper-resolution.md
    section 2 (pool:10): sin = 0.772 +- 0.003 at scale 1, 0.801 at scale 3 (bias
    +0.03; a fixed mesh with this seed: 0.839, +0.067); the narrow band's own chord
    0.700, total reflection 0.614; the per-column pressure gives 0.640 at scale 3.  Bar:
    0.772 - 0.03 .. 0.772 + 0.067 + 0.03 (the fixed-mesh bias plus about 6 sigma of the
    fit); it fails for the per-column pressure or an angle measured from the vertical
    (sin 0.54)."""
    e = open_exit(1)
    m = e["m"]
    # over seeds 0..9 (a fixed mesh each, docs/test-tolerances.md rows "open_y066 exit ..."):
    # sin 0.797 +- 0.033 (0.752-0.839), its error 0.0046 +- 0.0011, in the glass 0.900 +-
    # 0.016; bars mean +- 4 sd (the former 0.742 was 1.7 sd below the mean; the error's and the
    # share's bars rounded toward the mean, 0.009 -> 0.00897, 0.83 -> 0.835).  They still
    # reject the per-column pressure (0.640), total reflection (0.614) and the vertical (0.54).
    assert 0.67 < m.sine < 0.93, m
    assert 0 < m.sine_err < 0.00897
    assert e["in_glass"] > 0.835


def open_exit(seed):
    """open_y066, n = 300 at scale 3 on a fixed mesh: dict ``m`` (exit_angle), ``sine``,
    ``sine_err`` and ``in_glass`` (share of bands ending beyond the interface).
    docs/test-tolerances.md rows "open_y066 exit ..."."""
    s = load_scene("open_y066")
    res = run(s, 300, seed=seed, scale=3.0, grid=0.25, progress=False)
    m = exit_angle(s, res.field, 26.6)
    return dict(m=m, sine=float(m.sine), sine_err=float(m.sine_err), in_glass=float(np.mean(res.y_end > 26.6)))


def test_open_cell_both_branches_at_9_4_mm():
    """open_y094 (interface just beyond y_c = 9.67 mm of the equilibrated pressure): both
    branches.  docs/physics-paper-resolution.md section 1 (n = 400, pool:10): the
    fraction ending in the glass is 0.305 +- 0.023 at scale 1, 0.295 at scale 3 (0.25-0.31
    over scales 1-4; a fixed mesh: 0.347 and 0.330); with the per-column pressure 0.993 at
    scale 1, 0.905 at scale 3.  Bar at scale 3, n = 300 (sigma 0.027): at
    least 20 % in each branch for the shipped scene, more than 80 % in the glass for the
    per-column pressure (so the scene's pressure model is what decides)."""
    b = open_branches(2)
    # over seeds 0..9 (docs/test-tolerances.md rows "open branches ..."): 0.303 +- 0.050
    # (0.223-0.377; a fixed mesh each), per column 0.912 +- 0.025; bars mean +- 4 sd (the
    # former 20 % was 2 sd below the mean; per column mean - 4 sd 0.811, was 0.80)
    assert 0.10 < b["y094"] < 0.50, b
    assert b["y094_column"] > 0.811, b
    # and far from the interface (y030 reaches the glass almost at once) almost only the
    # bent branch (0.98 +- 0.022 over seeds 0..9; mean - 4 sd 0.892, was 0.89)
    assert b["y030"] > 0.892, b


def open_branches(seed):
    """Shares of bands ending in the glass at scale 3: open_y094 (n = 300), the same with
    the per-column pressure, open_y030 (n = 100).  docs/test-tolerances.md rows "open
    branches ..."."""
    s = load_scene("open_y094")
    res = run(s, 300, seed=seed, scale=3.0, grid=0.5, progress=False)
    col = run(s.replace(pressure="hydrostatic"), 300, seed=seed, scale=3.0, grid=0.5, progress=False)
    r3 = run(load_scene("open_y030"), 100, seed=seed, scale=3.0, grid=0.5, progress=False)
    return dict(y094=float(np.mean(res.y_end > 29.4)), y094_column=float(np.mean(col.y_end > 29.4)),
                y030=float(np.mean(r3.y_end > 23.0)))


def split_glass(seed):
    """split_glass, n = 300 fresh meshes at scale 3: dict ``chi2`` (mean squared mirror
    residual / its error), ``widths`` (z -> erf width), ``pull_max`` (largest
    |centre - split| / (3 centre_err + 0.3)) and ``fits_ok``.  docs/test-tolerances.md rows
    "split_glass ..."."""
    s = load_scene("split_glass")
    # a fixed mesh has its own small asymmetry (beyond D_sem, see the D_sem test);
    # fresh meshes average it out
    res = run(s, 300, seed=seed, scale=3.0, grid=0.5, mesh_policy="fresh", progress=False)
    ds = res.field
    D, sem, y, z = ds["D"].values, ds["D_sem"].values, ds["y"].values, ds["z"].values
    # mirror about the split: D(split + d) = 1 - D(split - d) within the statistical error
    k = len(y) // 2
    left, right = D[:, :k][:, ::-1], D[:, k:]
    e = np.hypot(sem[:, :k][:, ::-1], sem[:, k:])
    zone = (e > 0)
    chi2 = np.mean(((left - (1 - right))[zone] / e[zone]) ** 2)
    widths, pulls, ok = {}, [], True
    for zz in (4.0, 16.0, 30.0):
        j = int(np.argmin(np.abs(z - zz)))
        fit = fit_erf(y, D[j], sem[j], fix_levels=True)
        ok = ok and fit.ok
        pulls.append(abs(fit.center - s.split) / (3 * fit.center_err + 0.3))
        widths[zz] = fit.width
    return dict(chi2=float(chi2), widths=widths, pull_max=float(max(pulls)), fits_ok=bool(ok),
                w_ratio=float(min(widths[16.0] / widths[4.0], widths[30.0] / widths[16.0])))


def test_single_material_split_cell_symmetric_and_widening():
    """Mirror symmetry about the split within D_sem and a zone widening upwards.
    docs/test-tolerances.md rows "split_glass ..."."""
    m = split_glass(3)
    # neighbouring cells are correlated (a band crosses many), so chi2/dof scatters far more
    # than for independent cells: 1.47 +- 0.96 (0.69-3.73) over seeds 0..9, where the
    # former bar 0.5-1.6 failed; now mean + 4 sd above, D_sem no more than 1.4x too large
    # below.  The centres: largest |centre - split| / (3 err + 0.3 mm) 0.64 +- 0.35 (up to
    # 1.28, the former bar 1); bar mean + 4 sd (2.048, rounded toward the mean; was 2.05).
    assert 0.5 < m["chi2"] < 5.3, m
    assert m["fits_ok"] and m["pull_max"] < 2.04, m
    widths = m["widths"]
    assert widths[4.0] < widths[16.0] < widths[30.0], widths


def test_refraction_scene_obeys_snell():
    """refraction_tilted: mu_g sin(theta_g) = mu_c sin(theta_c) for the ensemble's zone.

    One ensemble of a few hundred bands scatters by about 8 % in this ratio, so 8 are
    averaged.  At scale 4 the mean is 0.89-0.94 (+- 0.03): the glass mesh is 5.5 times
    coarser than the corundum one, and the finite-size excess of the effective friction
    is larger on the coarser mesh, so the zone bends a little less than Snell's law
    says; at scale 2 it is 0.98 +- 0.03 (docs/physics-paper-resolution.md, bench_physics.py
    sections 4-5: 0.966 +- 0.008 at scale 1, the finite-size law of the effective friction
    predicts 0.984).
    The CI tolerance at scale 4 is therefore 16 % below 1; the bias only lowers the ratio,
    so the upper bar is 1.  The 5 % bar holds at scale <= 2."""
    ratios = snell_ratios(0)
    # over seeds 0..9 of snell_ratios (docs/test-tolerances.md row "refraction_tilted Snell
    # ratio"): 0.921 +- 0.021; bars mean - 4 sd and 1 (the bias only lowers the ratio)
    assert 0.84 < np.mean(ratios) < 1.0, ratios


def snell_ratios(seed):
    """The Snell ratio of 8 ensembles of 150 bands at scale 4, seeds 10 + 8 seed + k (seed 0:
    10..17).  docs/test-tolerances.md row "refraction_tilted Snell ratio"."""
    s = load_scene("refraction_tilted")
    return [snell_ratio(s, run(s, 150, seed=10 + 8 * seed + k, scale=4.0, progress=False).field, INTERFACE).ratio
            for k in range(8)]


def test_d_sem_is_honest_for_fresh_meshes():
    """Across 20 ensembles with different seeds, the spread of D agrees with the mean
    D_sem within 20 % (mesh_policy = "fresh").  Row "split_glass D_sem honesty ..." of
    docs/test-tolerances.md (seeds 0..9; the bar is narrower than its 4-sigma bound and
    every seed passes)."""
    m = d_sem_honesty(0)
    assert m["zone_cells"] > 30
    assert m["ratio"] == pytest.approx(1.0, rel=0.20), m


def d_sem_honesty(seed):
    """20 ensembles of 25 bands (seeds 100 + 20 seed + k, fresh meshes): dict ``ratio`` (mean
    spread of D / mean D_sem over the zone's cells) and ``zone_cells``.
    docs/test-tolerances.md row "split_glass D_sem honesty"."""
    s = load_scene("split_glass")
    Ds, sems = [], []
    for k in range(20):
        f = run(s, 25, seed=100 + 20 * seed + k, scale=4.0, grid=1.0, mesh_policy="fresh", progress=False).field
        Ds.append(f["D"].values)
        sems.append(f["D_sem"].values)
    Ds, sems = np.array(Ds), np.array(sems)
    zone = (Ds.mean(0) > 0.15) & (Ds.mean(0) < 0.85)
    spread = Ds.std(0, ddof=1)[zone]
    mean_sem = sems.mean(0)[zone]
    return dict(ratio=float(np.mean(spread) / np.mean(mean_sem)), zone_cells=int(zone.sum()))
