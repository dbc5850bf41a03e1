#!/usr/bin/env python3
"""Benchmark: the paper's physics at paper resolution (mesh scale 1) and the bias of each
coarser scale, written to docs/physics-paper-resolution.md and printed.

1. The open cell at y = 9.4 mm (open_y094): fraction of the bands ending in the glass
   (bent branch) and in the corundum (vertical branch) per mesh scale, for the
   laterally equilibrated pressure (the shipped scene, the paper's assumption) and the
   per-column hydrostatic pressure (bar at scale 1: >= 20 % in each branch for the
   shipped scene).
2. The open cell at y = 6.6 mm (open_y066): the angle from the interface normal at
   which the zone leaves the split (``model.measure.exit_angle``, with its standard
   error) against the narrow band's own prediction for the same scene and pressure.
3. Paper Fig. 7: the angle of incidence on each side of the closed-cell zone
   (``model.measure.incidence_angles``), 1/sin beta against h for the closed series,
   against mu_h/mu_l for h below the split (bar: within 3 % at scale 1); and the
   closed-series split height (escaping fraction through 1/2) per scale.
4. Snell's law on refraction_tilted per scale (bar: within 2 % at scale 1), beside the
   ratio the finite-size law of section 5 predicts.
5. The effective friction of the fluctuating band against L/a (homogeneous chords): the
   finite-size law that biases refraction towards the material of the finer mesh.

Ensembles are cached as checkpoints in ``--cache`` (default out/bench_physics_cache), so
a rerun of a section reads back what an earlier run computed.

The CI tests (tests/model/montecarlo/test_ensemble_physics.py) run at scale 3-4; their
tolerances are taken from the bias measured here.

    python benchmarks/bench_physics.py [--quick] [--section 1,2,3,4,5] [--cache DIR]
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

import numpy as np  # noqa: E402

from benchmarks._doc import recorder, write_doc_section  # noqa: E402
from model import load_scene  # noqa: E402
from model.measure import (escaping_fraction, exit_angle, half_crossing, incidence_angles,  # noqa: E402
                           refraction_angles, resample_path, snell_ratio)
from model.montecarlo.band import realization_R, weakest_band  # noqa: E402
from model.montecarlo.ensemble import mesh_for  # noqa: E402
from model.montecarlo.ensemble import run as _run_ensemble  # noqa: E402
from model.narrow_band import narrow_band  # noqa: E402

CACHE = None
"""Folder of ensemble checkpoints (``--cache``): an ensemble already run with the same
scene, seed, policy, grid and scale is read back instead of rerun."""


def run(scene, n, **kw):
    """model.montecarlo.ensemble.run, through the checkpoint cache when there is one."""
    if CACHE is None:
        return _run_ensemble(scene, n, **kw)
    key = json.dumps([scene.to_dict(), n, sorted((k, str(v)) for k, v in kw.items())], sort_keys=True)
    path = Path(CACHE) / f"{scene.name}-{hashlib.sha256(key.encode()).hexdigest()[:16]}.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    return _run_ensemble(scene, n, checkpoint=path, **kw)

CLOSED = {"closed_h05": 5.0, "closed_h08": 8.0, "closed_h10": 10.0, "closed_h11": 11.0,
          "closed_h125": 12.5, "closed_h14": 14.0}
DOC = ROOT / "docs" / "physics-paper-resolution.md"
POLICY = "pool:10"
"""Mesh policy of every ensemble here but Snell's (section 4: fixed, seeds differ): a fixed mesh biases D by its own
disorder beyond D_sem (docs/speed-accuracy.md section 2), ten meshes average most of it."""


def section_branches(out, scales, n):
    out("open_y094: fraction of the bands ending beyond the interface (y_end > 29.4 mm, the bent branch "
        f"into the glass) and in the corundum (the vertical branch), n = {n}, seed 2, mesh policy {POLICY}; "
        "binomial standard error in brackets.")
    out("")
    out("| pressure | scale | in the glass | in the corundum | time (s) |")
    out("|---|---|---|---|---|")
    for pm in ("equilibrated", "hydrostatic"):
        s = load_scene("open_y094").replace(pressure=pm)
        for sc in scales:
            t = time.perf_counter()
            r = run(s, n, seed=2, scale=sc, grid=0.5, mesh_policy=POLICY)
            f = float(np.mean(r.y_end > 29.4))
            e = math.sqrt(f * (1 - f) / n)
            out(f"| {pm} | {sc:g} | {f:.3f} ({e:.3f}) | {1 - f:.3f} ({e:.3f}) | {time.perf_counter() - t:.1f} |")
    out("")


def _nb_exit(s):
    """The narrow band's own exit for scene ``s``: sin at the interface (path 0.5-6 mm
    before its crossing), sin of the chord split -> crossing, the crossing height, and
    the same measurement as the ensemble's (``exit_angle`` on the path drawn as a sharp
    field on the same 0.25 mm grid)."""
    from granmri.fields import make_field
    from scipy.special import erf

    nb = narrow_band(s)
    q = resample_path(nb.path, 0.02)
    k = int(np.argmax(q[:, 0] >= 26.6 - 1e-6))      # first point on the interface
    P = q[k]
    dist = np.hypot(*(q[:k] - P).T)
    v = (P - q[:k][(dist > 0.5) & (dist < 6.0)]).mean(axis=0)
    sin_if = abs(v[1]) / np.hypot(*v)                # from the horizontal normal
    chord = math.sin(math.atan2(P[1], P[0] - s.split))
    y = np.arange(0.125, s.width, 0.25)
    z = np.arange(0.125, s.height, 0.25)
    o = np.argsort(q[:, 1])
    yz = np.interp(z, q[o, 1], q[o, 0])
    D = 0.5 * (1 + erf((y[None, :] - yz[:, None]) / 0.05))
    same = exit_angle(s, make_field(y, z, D, np.full(D.shape, 0.01), np.full(D.shape, 100)), 26.6)
    return sin_if, chord, float(P[1]), same.sine


def _crossings(s, n, scale, seed=1, policy=POLICY):
    """Each band's first crossing of the interface y = 26.6 mm: (z of the crossing,
    sin of its chord from the split), NaN where it does not cross; the bands of the
    ensemble ``run(s, n, seed=seed, scale=scale, mesh_policy=policy)`` redone one by one."""
    cache = None
    if CACHE is not None:
        key = json.dumps([s.to_dict(), n, scale, seed, policy], sort_keys=True)
        cache = Path(CACHE) / f"crossings-{hashlib.sha256(key.encode()).hexdigest()[:16]}.npy"
        if cache.exists():
            zc, sn = np.load(cache)
            return zc, sn
    meshes, zc, sn = {}, [], []
    for i in range(n):
        mid = i % int(policy.split(":")[1])
        if mid not in meshes:
            meshes[mid] = mesh_for(s, seed, policy, i, scale=scale)
        m = meshes[mid]
        q = resample_path(weakest_band(m, realization_R(m, seed, i)).path, 0.02)
        k = np.nonzero(q[:, 0] >= 26.6)[0]
        if k.size == 0:
            zc.append(np.nan)
            sn.append(np.nan)
            continue
        P = q[k[0]]
        zc.append(P[1])
        sn.append(P[1] / math.hypot(P[1], P[0] - s.split))
    if cache is not None:
        np.save(cache, np.array([zc, sn]))
    return np.array(zc), np.array(sn)


def _landscape(s, zs):
    """Strength of the best path through (26.6, zP) for each zP of ``zs`` (mm): a
    corundum piece from the split (straight plus the best sine bulge) and the vertical
    in the glass from zP to the free surface (total reflection: the glass piece of the
    narrow band is vertical), pressure units * mm."""
    from scipy.optimize import minimize_scalar

    t = np.linspace(0.0, 1.0, 201)
    zz = None

    def strength(zp, bulge):
        pc = np.column_stack([np.minimum(s.split + (26.6 - s.split) * t, 26.6 - 1e-7),
                              zp * t + bulge * np.sin(np.pi * t)])
        return float(np.sum(s.segment_strength(pc[:-1], pc[1:])))

    out = []
    for zp in zs:
        zz = np.linspace(zp, s.height, 400)
        pg = np.column_stack([np.full_like(zz, 26.6 + 1e-7), zz])
        g = float(np.sum(s.segment_strength(pg[:-1], pg[1:])))
        out.append(minimize_scalar(lambda b: strength(zp, b), bounds=(-3, 3), method="bounded").fun + g)
    return np.array(out)


def section_exit(out, scales, n):
    out(f"open_y066: angle from the interface normal (the horizontal) at which the zone leaves the split "
        f"(`model.measure.exit_angle`, weighted line fit to the zone's centre line between y = 20.5 and 25.9 mm, "
        f"standard error), from the D = 1/2 line and from the erf centres, n = {n}, seed 1, grid 0.25 mm, mesh "
        f"policy {POLICY}; beside the narrow band's own path for the same scene: its sin 0.5-6 mm before the "
        "interface, the sin of its chord from the split to the crossing, and the same measurement as the "
        "ensemble's (`exit_angle` on the path drawn as a field on the same grid); mu_l/mu_h = 0.614 (total "
        "reflection).")
    out("")
    out("| pressure | narrow band: sin at the interface | narrow band: sin of the chord | narrow band: exit_angle of its field | scale | ensemble: sin, D = 1/2 line | ensemble: sin, erf centres | ensemble - narrow band (same measurement) | bands ending in the glass |")
    out("|---|---|---|---|---|---|---|---|---|")
    nbs = {}
    for pm in ("equilibrated", "hydrostatic"):
        s = load_scene("open_y066").replace(pressure=pm)
        sin_if, chord, zP, same = nbs[pm] = _nb_exit(s)
        for sc in scales:
            r = run(s, n, seed=1, scale=sc, grid=0.25, mesh_policy=POLICY)
            m = exit_angle(s, r.field, 26.6)
            e = exit_angle(s, r.field, 26.6, centres="erf")
            out(f"| {pm} | {sin_if:.3f} | {chord:.3f} | {same:.3f} | {sc:g} | {m.sine:.3f} +- {m.sine_err:.3f} | "
                f"{e.sine:.3f} +- {e.sine_err:.3f} | {m.sine - same:+.3f} | {np.mean(r.y_end > 26.6):.3f} |")
    out("")
    if 1.0 not in scales:
        return
    out("Why the ensemble's zone leaves the split more steeply than the narrow band (scale 1, the same 300 bands "
        "redone one by one; zP = the height at which a band first reaches the interface):")
    out("")
    out("| pressure | narrow band zP (mm) | bands: median zP (mm) | bands: sd of zP (mm) | bands: median sin of the chord | bands: mean sin | landscape model: median sin | landscape model: sd of zP (mm) |")
    out("|---|---|---|---|---|---|---|---|")
    zs = np.arange(1.0, 30.01, 0.25)
    land = {}
    for pm in ("equilibrated", "hydrostatic"):
        s = load_scene("open_y066").replace(pressure=pm)
        zc, sn = _crossings(s, n, 1.0)
        land[pm] = (_landscape(s, zs), zc, sn)
    # one "temperature" T for the landscape model, from the spread of the per-column bands
    # (whose landscape is the steeper one), applied to both pressures
    sin_z = zs / np.hypot(zs, 6.6)

    def model_of(S, T):
        w = np.exp(-(S - S.min()) / T)
        w /= w.sum()
        c = np.cumsum(w)
        mz = float((w * zs).sum())
        return float(np.interp(0.5, c, sin_z)), math.sqrt(float((w * (zs - mz) ** 2).sum()))

    sd_h = float(np.nanstd(land["hydrostatic"][1]))
    Ts = np.linspace(0.5, 40, 400)
    T = float(Ts[np.argmin([abs(model_of(land["hydrostatic"][0], t)[1] - sd_h) for t in Ts])])
    for pm in ("equilibrated", "hydrostatic"):
        S, zc, sn = land[pm]
        med, sdz = model_of(S, T)
        out(f"| {pm} | {nbs[pm][2]:.2f} | {np.nanmedian(zc):.2f} | {np.nanstd(zc):.2f} | {np.nanmedian(sn):.3f} | "
            f"{np.nanmean(sn):.3f} | {med:.3f} | {sdz:.2f} |")
    out("")
    Se = land["equilibrated"][0]
    i0 = int(np.argmin(Se))
    out(f"Landscape model: P(zP) proportional to exp(-(S(zP) - S_min) / T), S(zP) the strength of the best path "
        f"through (26.6, zP) (narrow band units), T = {T:.1f} fitted to the per-column bands' spread. The "
        f"equilibrated landscape is flat: S rises by {np.interp(zs[i0] + 1.5, zs, Se) - Se[i0]:.2f} 1.5 mm above "
        f"its minimum and {np.interp(zs[i0] - 1.5, zs, Se) - Se[i0]:.2f} 1.5 mm below it "
        f"(S_min = {Se[i0]:.1f}; the per-column landscape: "
        f"{np.interp(zs[int(np.argmin(land['hydrostatic'][0]))] + 1.5, zs, land['hydrostatic'][0]) - land['hydrostatic'][0].min():.2f} above).")
    out("")
    # control: the same a in both materials
    out("Control, equilibrated pressure, both materials on one lattice constant (n = 300, seed 1, pool:10):")
    out("")
    out("| meshes | a glass (mm) | a corundum (mm) | ensemble: sin, D = 1/2 line |")
    out("|---|---|---|---|")
    base = load_scene("open_y066")
    for label, sc, ag, ac in (("as shipped", 1.0, 0.42, 0.11), ("glass as fine as corundum", 2.0, 0.11 * 0.33 / 0.48, 0.11),
                              ("corundum as coarse as glass", 1.0, 0.42, 0.42 * 0.48 / 0.33)):
        s = base if label == "as shipped" else base.replace(materials={"corundum": {"mu": 0.6544, "density": 2.0, "grain": 0.33, "a_over_d": ac},
                                    "glass": {"mu": 0.4020, "density": 1.5, "grain": 0.48, "a_over_d": ag}})
        m = exit_angle(s, run(s, n, seed=1, scale=sc, grid=0.25, mesh_policy=POLICY).field, 26.6)
        out(f"| {label} (scale {sc:g}) | {ag * 0.48 * sc:.3f} | {ac * 0.33 * sc:.3f} | {m.sine:.3f} +- {m.sine_err:.3f} |")
    out("")


def section_fig7(out, scales, n):
    mu = load_scene("closed_h10").mu_values
    ratio = max(mu) / min(mu)
    out(f"Closed series (paper Fig. 7): 1/sin beta of the angle of incidence beta (from the interface normal, "
        f"the vertical) on each side of the zone, from the D = 1/2 line between 0.3 h and 0.9 h, n = {n}, "
        f"seed 1, grid 0.25 mm, mesh policy {POLICY}; mu_h/mu_l = {ratio:.4f}. Escaping fraction: bands reaching 1 mm into the glass.")
    out("")
    out("| scale | scene | h (mm) | escaping fraction | 1/sin beta left | 1/sin beta right | mean / (mu_h/mu_l) - 1 |")
    out("|---|---|---|---|---|---|---|")
    for sc in scales:
        frac = {}
        for name, h in CLOSED.items():
            r = run(load_scene(name), n, seed=1, scale=sc, grid=0.25, mesh_policy=POLICY)
            frac[h] = escaping_fraction(r, h)
            try:
                L, R = incidence_angles(load_scene(name), r.field, h)
                (il, el), (ir, er) = L.inverse_sine, R.inverse_sine
                mean = 0.5 * (il + ir)
                em = 0.5 * math.hypot(el, er)
                cells = (f"{il:.3f} +- {el:.3f} | {ir:.3f} +- {er:.3f} | "
                         f"{100 * (mean / ratio - 1):+.1f} % +- {100 * em / ratio:.1f} %")
            except ValueError as exc:
                cells = f"- | - | ({exc})"
            out(f"| {sc:g} | {name} | {h:g} | {frac[h]:.3f} | {cells} |")
        hh = half_crossing(list(frac), list(frac.values()))
        out(f"| {sc:g} | split height | {hh:.2f} | 1/2 | | | |")
    out("")


LAW_CHORDS = ((20.0, 20.0, (0.0, 16.0), (20.0, 4.0)), (10.0, 10.0, (0.0, 8.0), (10.0, 2.0)))
"""Homogeneous closed cells (W, H, start, end), mm, whose straight chords (23.3 and 11.7 mm)
measure the effective friction of the fluctuating band (section 5)."""


def finite_size_law(out=None, n=200):
    """The fluctuating band's effective friction per unit length: c = <strength> / (mu p L)
    of homogeneous glass chords (uniform pressure) over L/a = 14-460 (mesh scales 4-0.25),
    fitted with c(x) = c_inf + b x^(-2/3), x = L/a, and checked on a corundum chord at
    scale 1; returns (c_inf, b) and writes the table through ``out`` if given."""
    rt = load_scene("refraction_tilted")
    rows = []
    for mat, scales in (("glass", (4.0, 2.0, 1.0, 0.5, 0.25)), ("corundum", (1.0,))):
        a_mm = rt.material(mat).a_over_d * rt.material(mat).grain
        for sc in scales:
            for W, H, p0, p1 in LAW_CHORDS:
                s = rt.replace(width=W, height=H, band={"start": list(p0), "end": list(p1)}, layers=[{"material": mat}])
                r = run(s, n, seed=5, scale=sc, grid=1.0, mesh_policy=POLICY)
                path = np.array([p0, p1], dtype=float)
                c = r.strength / float(np.sum(s.segment_strength(path[:-1], path[1:])))
                L = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
                rows.append((mat, sc, L, L / (a_mm * sc), c.mean(), c.std(ddof=1) / math.sqrt(n)))
    g = [r for r in rows if r[0] == "glass"]
    x = np.array([r[3] for r in g]) ** (-2.0 / 3.0)
    w = 1.0 / np.array([r[5] for r in g]) ** 2
    A = np.column_stack([np.ones_like(x), x])
    cinf, b = np.linalg.solve(A.T @ (A * w[:, None]), A.T @ (w * np.array([r[4] for r in g])))
    if out is not None:
        out(f"Effective friction of the fluctuating band: c = mean strength / (mu p L) of a straight chord of length L "
            f"in one material (uniform pressure, fixed ends on the walls), n = {n}, seed 5, {POLICY}, against "
            "L/a (a = a/d x grain x scale). Fit to the glass rows: c = c_inf + b (L/a)^(-2/3).")
        out("")
        out("| material | scale | L (mm) | L/a | c | fit |")
        out("|---|---|---|---|---|---|")
        for mat, sc, L, xa, cm, ce in rows:
            out(f"| {mat} | {sc:g} | {L:.1f} | {xa:.0f} | {cm:.4f} +- {ce:.4f} | {cinf + b * xa ** (-2 / 3):.4f} |")
        out("")
        out(f"c_inf = {cinf:.4f}, b = {b:.3f}. c depends on L/a alone (the meshes are self-similar; the corundum "
            "row is a prediction of the glass fit), so a band is relatively stronger in the material of the coarser "
            "mesh (glass: a = 0.20 mm at scale 1, corundum 0.036 mm), by (b/3) (L/a)^(-2/3) / c_inf at the margin "
            "(d(c L)/dL), which is what refraction and the exit angle feel.")
        out("")
    return float(cinf), float(b)


def _snell_prediction(cinf, b, scale, *, a=None):
    """Chord ratio mu_g sin(theta_g) / (mu_c sin(theta_c)) of refraction_tilted's band
    when each material's strength is mu p (c_inf L + b a^(2/3) L^(1/3)) (the finite-size
    law of section 5), at mesh ``scale`` (or with one lattice constant ``a`` mm in both)."""
    from scipy.optimize import minimize_scalar

    rt = load_scene("refraction_tilted")
    A, B = (np.array(p, dtype=float) for p in rt.band_ends)
    p0 = np.array([0.0, 10.0])
    t = np.array([45.0, 20.0]) / math.hypot(45.0, 20.0)
    nrm = np.array([-t[1], t[0]])
    g, c = rt.material("glass"), rt.material("corundum")
    ag, ac = (g.a_over_d * g.grain * scale, c.a_over_d * c.grain * scale) if a is None else (a, a)

    def cost(u):
        P = p0 + u * t
        Lg, Lc = np.linalg.norm(P - A), np.linalg.norm(B - P)
        return (g.mu * (cinf * Lg + b * ag ** (2 / 3) * Lg ** (1 / 3))
                + c.mu * (cinf * Lc + b * ac ** (2 / 3) * Lc ** (1 / 3)))

    P = p0 + minimize_scalar(cost, bounds=(1.0, 48.0), method="bounded", options={"xatol": 1e-9}).x * t
    ta = math.acos(abs((P - A) @ nrm) / np.linalg.norm(P - A))
    tb = math.acos(abs((B - P) @ nrm) / np.linalg.norm(B - P))
    return g.mu * math.sin(ta) / (c.mu * math.sin(tb))


def section_snell(out, scales, m, m1):
    rt = load_scene("refraction_tilted")
    cinf, b = finite_size_law()
    out("refraction_tilted, Snell's law: mu_g sin(theta_g) / (mu_c sin(theta_c)) from the chords of the fixed "
        f"band ends to the interface crossing of D = 1/2; mean and standard error over ensembles of 200 bands "
        f"(seeds 10...; {m} ensembles, {m1} at scale 1).")
    out("")
    out("Second and third ratio: from the refraction angles of the zone's centre line itself "
        "(`model.measure.refraction_angles`, weighted line fits 1-9 mm from the interface on each side, angles from "
        "the interface normal), the D = 1/2 line and the erf centres; exact narrow band 37.8 deg in the glass, 22.1 "
        "deg in the corundum. Predicted: the chord ratio of the band whose strength in each material follows the "
        f"finite-size law of section 5 (c_inf = {cinf:.4f}, b = {b:.3f}); 1 at a -> 0.")
    out("")
    out("| scale | ensembles | chord ratio | chord ratio - 1 | predicted (finite-size law) | chord / predicted - 1 | theta_glass (deg) | theta_corundum (deg) | D = 1/2 line ratio | erf-centre ratio |")
    out("|---|---|---|---|---|---|---|---|---|---|")
    line = ((0.0, 10.0), (45.0, 30.0))
    for sc in scales:
        rr, ra, re = [], [], []
        mm = m1 if sc == 1.0 else m
        for k in range(mm):
            f = run(rt, 200, seed=10 + k, scale=sc).field
            rr.append(snell_ratio(rt, f, line).ratio)
            ra.append(refraction_angles(rt, f, line))
            re.append(refraction_angles(rt, f, line, centres="erf").ratio[0])
        rr = np.array(rr)
        q = np.array([a.ratio[0] for a in ra])
        re = np.array(re)
        pred = _snell_prediction(cinf, b, sc)
        se = rr.std(ddof=1) / math.sqrt(mm)
        out(f"| {sc:g} | {mm} | {rr.mean():.3f} +- {se:.3f} | {rr.mean() - 1:+.3f} | {pred:.3f} | "
            f"{rr.mean() / pred - 1:+.3f} +- {se / pred:.3f} | "
            f"{np.degrees(np.mean([a.before.angle for a in ra])):.1f} | "
            f"{np.degrees(np.mean([a.after.angle for a in ra])):.1f} | {q.mean():.3f} +- {q.std(ddof=1) / math.sqrt(mm):.3f} | "
            f"{re.mean():.3f} +- {re.std(ddof=1) / math.sqrt(mm):.3f} |")
    out("")
    # control: both materials on one lattice constant (glass as fine as corundum): the
    # finite-size law then predicts almost no bias
    g, c = rt.material("glass"), rt.material("corundum")
    same = rt.replace(materials={"corundum": {"mu": c.mu, "density": c.density, "grain": c.grain, "a_over_d": c.a_over_d},
                                 "glass": {"mu": g.mu, "density": g.density, "grain": g.grain,
                                           "a_over_d": c.a_over_d * c.grain / g.grain}})
    mc = m1 if m1 <= 4 else 8
    rr = np.array([snell_ratio(same, run(same, 200, seed=10 + k, scale=2.0).field, line).ratio for k in range(mc)])
    a2 = c.a_over_d * c.grain * 2.0
    out(f"Control: glass on the corundum's lattice constant (a = {a2:.3f} mm in both at scale 2), {mc} ensembles: "
        f"chord ratio {rr.mean():.3f} +- {rr.std(ddof=1) / math.sqrt(mc):.3f}; the finite-size law predicts "
        f"{_snell_prediction(cinf, b, 2.0, a=a2):.3f}.")
    out("")


def section_law(out):
    cinf, b = finite_size_law(out)
    # the open cell's exit with the effective frictions: glass runs ~26 mm up the interface,
    # corundum ~10 mm from the split to it (the narrow band's pieces at equilibrated pressure)
    out("The open cell's exit (open_y066) by the narrow band with each material's friction times its effective "
        "factor at scale 1 (glass piece 26 mm, corundum piece 10.4 mm; marginal: c_inf + (b/3) x, average: c_inf + b x, "
        "x = (L/a)^(-2/3)); sin of the chord from the split to the interface crossing:")
    out("")
    out("| pressure | nominal frictions | marginal factors | average factors |")
    out("|---|---|---|---|")
    base = load_scene("open_y066")
    g, c = base.material("glass"), base.material("corundum")
    xg = (26.0 / (g.a_over_d * g.grain)) ** (-2 / 3)
    xc = (10.4 / (c.a_over_d * c.grain)) ** (-2 / 3)
    for pm in ("equilibrated", "hydrostatic"):
        cells = []
        for fg, fc in ((1.0, 1.0), (cinf + b / 3 * xg, cinf + b / 3 * xc), (cinf + b * xg, cinf + b * xc)):
            s = base.replace(pressure=pm, materials={
                "corundum": {"mu": c.mu, "density": c.density, "grain": c.grain, "a_over_d": c.a_over_d},
                "glass": {"mu": g.mu * fg / fc, "density": g.density, "grain": g.grain, "a_over_d": g.a_over_d}})
            cells.append(f"{_nb_exit(s)[1]:.3f} (glass x {fg / fc:.3f})")
        out(f"| {pm} | " + " | ".join(cells) + " |")
    out("")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--quick", action="store_true", help="coarse meshes only (scales 4, 3) and fewer realizations")
    ap.add_argument("--section", default="1,2,3,4,5", help="comma-separated sections to run (default all)")
    ap.add_argument("--out", default=str(DOC))
    ap.add_argument("--cache", default=str(ROOT / "out" / "bench_physics_cache"),
                    help="folder of ensemble checkpoints reused by later runs ('' for none)")
    ap.add_argument("--snell-scale1", type=int, default=12, help="ensembles of 200 bands at scale 1 in section 4")
    args = ap.parse_args(argv)
    global CACHE
    CACHE = args.cache or None
    scales = (4.0, 3.0) if args.quick else (4.0, 3.0, 2.0, 1.0)
    titles = {"1": "1. open_y094: both branches", "2": "2. open_y066: exit angle against the narrow band",
              "3": "3. Closed series: Fig. 7 and the split height", "4": "4. Snell's law on refraction_tilted",
              "5": "5. The effective friction of the fluctuating band: finite-size law"}
    for sec in args.section.split(","):
        lines = []

        out = recorder(lines)

        t0 = time.perf_counter()
        out(f"bench_physics {'--quick ' if args.quick else ''}section {sec}, {datetime.date.today().isoformat()}, "
            f"{platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start")
        out("")
        if sec == "1":
            section_branches(out, scales, 400 if not args.quick else 200)
        elif sec == "2":
            section_exit(out, scales, 300 if not args.quick else 150)
        elif sec == "3":
            section_fig7(out, scales, 400 if not args.quick else 100)
        elif sec == "4":
            section_snell(out, scales, 4 if not args.quick else 2, args.snell_scale1 if not args.quick else 2)
        elif sec == "5":
            section_law(out)
        else:
            raise SystemExit(f"unknown section {sec!r} (1-5)")
        out(f"section {sec}: {time.perf_counter() - t0:.0f} s")
        if not Path(args.out).exists():
            Path(args.out).write_text("# The paper's physics at paper resolution, and the bias of coarser meshes\n\n"
                                      "Written by `python3 benchmarks/bench_physics.py` (one section per run with "
                                      "`--section N`); mesh scale 1 is the paper's resolution (a = a/d times the "
                                      "grain). Angles from the interface normal.\n")
        # the printout as plain markdown (tables stay tables)
        write_doc_section(args.out, titles[sec], lines, verbatim=True)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
