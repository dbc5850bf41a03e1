#!/usr/bin/env python3
"""Benchmark (c): the speed-accuracy table of the fluctuating narrow band, written to
docs/speed-accuracy.md (with the date and the machine) and printed.

1. D_sem and time against n (closed_h10, fixed mesh).
2. Mesh reuse: bias of ``fixed`` and ``pool:10`` against ``fresh`` (largest |dD| with its
   statistical error) and their times; how far D_sem falls short of the true spread
   across seeds for each policy.
3. Mesh scale against zone width and time.
4. Physics at (near) paper resolution: closed-series escape fractions, the open cell's
   critical angle and branches, Snell's law on refraction_tilted.

    python benchmarks/bench_speed_accuracy.py [--quick]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

import numpy as np  # noqa: E402

from benchmarks._doc import recorder  # noqa: E402
from granmri.report import write_text  # noqa: E402
from granmri.profiles import fit_erf  # noqa: E402
from model import load_scene  # noqa: E402
from model.measure import escaping_fraction, exit_angle, half_crossing, snell_ratio  # noqa: E402
from model.montecarlo.ensemble import run  # noqa: E402

CLOSED = {"closed_h05": 5.0, "closed_h08": 8.0, "closed_h10": 10.0, "closed_h11": 11.0,
          "closed_h125": 12.5, "closed_h14": 14.0}


def timed(fn, *a, **k):
    t = time.perf_counter()
    r = fn(*a, **k)
    return r, time.perf_counter() - t


def column_width(ds, y):
    """Erf width (mm) of D(z) in the column nearest y."""
    k = int(np.argmin(np.abs(ds["y"].values - y)))
    f = fit_erf(ds["z"].values, ds["D"].values[:, k], ds["D_sem"].values[:, k], fix_levels=True)
    return f.width, f.width_err, f.center


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--quick", action="store_true", help="coarser meshes and fewer realizations")
    ap.add_argument("--out", default=str(ROOT / "docs" / "speed-accuracy.md"))
    args = ap.parse_args(argv)
    q = args.quick
    lines = []

    out = recorder(lines)

    load0 = os.getloadavg()[0]
    out("# Fluctuating narrow band: speed and accuracy")
    out()
    out(f"bench_speed_accuracy, {datetime.date.today().isoformat()}, {platform.machine()}, "
        f"{os.cpu_count()} cores, numba threads = all, load average {load0:.1f} at start. "
        "The machine was shared with other jobs, so the times are pessimistic.")
    out()
    out("Written by `python3 benchmarks/bench_speed_accuracy.py`" + (" --quick" if q else "") +
        ". Kernel and whole-ensemble speed: `benchmarks/bench_band.py`, `benchmarks/bench_ensemble.py`.")
    out()

    # 1. D_sem and time against n
    s = load_scene("closed_h10")
    sc1 = 2.0 if not q else 4.0
    out(f"## 1. Realizations: D_sem and time against n (closed_h10, scale {sc1:g}, mesh fixed)")
    out()
    out("| n | time (s) | max D_sem | median D_sem in the zone (0.05 < D < 0.95) |")
    out("|---|---|---|---|")
    for n in ((100, 300, 1000, 3000) if not q else (100, 300)):
        res, dt = timed(run, s, n, seed=1, scale=sc1, progress=False)
        D, S = res.field["D"].values, res.field["D_sem"].values
        zone = (D > 0.05) & (D < 0.95)
        out(f"| {n} | {dt:.1f} | {S.max():.4f} | {np.median(S[zone]):.4f} |")
    out()
    out("D_sem falls as 1/sqrt(n): about 0.5/sqrt(n) at the zone centre. The fixed mesh is built once and kept "
        "between calls (same scene, seed and scale), so only the first row includes building it.")
    out()

    # 2. mesh reuse
    sc2 = 4.0
    n2 = 400 if not q else 150
    out(f"## 2. Mesh reuse: fixed and pool:10 against fresh (closed_h10, scale {sc2:g}, n = {n2})")
    out()
    ref, t_fresh = timed(run, s, n2, seed=11, scale=sc2, mesh_policy="fresh", progress=False)
    out("| policy | time (s) | largest abs(D - D_fresh) | its standard error | (D - D_fresh) / error, largest |")
    out("|---|---|---|---|---|")
    out(f"| fresh | {t_fresh:.1f} | - | - | - |")
    for pol in ("fixed", "pool:10"):
        r, dt = timed(run, s, n2, seed=12, scale=sc2, mesh_policy=pol, progress=False)
        d = r.field["D"].values - ref.field["D"].values
        e = np.hypot(r.field["D_sem"].values, ref.field["D_sem"].values)
        k = np.unravel_index(np.argmax(np.abs(d)), d.shape)
        z = np.where(e > 0, np.abs(d) / np.where(e > 0, e, 1), 0)
        out(f"| {pol} | {dt:.1f} | {abs(d[k]):.3f} | {e[k]:.3f} | {z.max():.1f} |")
    out()
    # honesty of D_sem across seeds
    sg = load_scene("split_glass")
    m_seeds, n_each = (20, 100) if not q else (10, 50)
    out(f"D_sem honesty (split_glass, scale 4, {m_seeds} ensembles of n = {n_each} with different seeds): "
        "spread of D across the ensembles / mean D_sem, in the zone (0.15 < D < 0.85). 1 is honest.")
    out()
    out("| policy | time per ensemble (s) | spread / mean D_sem |")
    out("|---|---|---|")
    for pol in ("fresh", "pool:10", "fixed"):
        Ds, Ss, ts = [], [], []
        for k in range(m_seeds):
            r, dt = timed(run, sg, n_each, seed=500 + k, scale=4.0, grid=1.0, mesh_policy=pol, progress=False)
            Ds.append(r.field["D"].values)
            Ss.append(r.field["D_sem"].values)
            ts.append(dt)
        Ds, Ss = np.array(Ds), np.array(Ss)
        zone = (Ds.mean(0) > 0.15) & (Ds.mean(0) < 0.85)
        ratio = Ds.std(0, ddof=1)[zone].mean() / Ss.mean(0)[zone].mean()
        out(f"| {pol} | {np.median(ts):.2f} | {ratio:.2f} |")
    out()
    out("With a fixed mesh every realization shares the mesh's disorder, so D carries a "
        "mesh-specific bias that D_sem does not count; the ratio above says by how much the "
        "true error exceeds D_sem.")
    out()

    # 3. mesh scale
    scales = ((4.0, 500), (2.0, 500), (1.0, 500), (0.5, 200)) if not q else ((4.0, 200), (2.0, 200))
    out("## 3. Mesh scale against zone width and time (closed_h10, fixed mesh; time includes the mesh)")
    out()
    out("| scale | nodes | n | time (s) | time per realization (ms) | zone width at y = W/2 (mm) | zone centre z (mm) |")
    out("|---|---|---|---|---|---|---|")
    for sc, n3 in scales:
        from model.montecarlo.mesh import estimate_mesh

        r, dt = timed(run, s, n3, seed=2, scale=sc, progress=False)
        w, we, c = column_width(r.field, s.width / 2)
        out(f"| {sc:g} | {estimate_mesh(s, scale=sc).nodes} | {n3} | {dt:.1f} | {1e3 * dt / n3:.0f} | "
            f"{w:.2f} +- {we:.2f} | {c:.2f} |")
    out()
    out("The zone width is set by a (the calibration a/d): halving a narrows the zone.")
    out()

    # 4. physics
    sc4 = 1.0 if not q else 3.0
    n4 = 200 if not q else 100
    out(f"## 4. Physics at scale {sc4:g} (n = {n4} unless said)")
    out()
    out("Closed series: fraction of bands reaching 1 mm into the glass.")
    out()
    out("| scene | h (mm) | escaping fraction |")
    out("|---|---|---|")
    frac = {}
    for name, h in CLOSED.items():
        r = run(load_scene(name), n4, seed=1, scale=sc4, grid=0.5, progress=False)
        frac[h] = escaping_fraction(r, h)
        out(f"| {name} | {h:g} | {frac[h]:.2f} |")
    h_half = half_crossing(list(frac), list(frac.values()))
    if np.isfinite(h_half):
        out()
        out(f"The escaping fraction crosses 1/2 at h = {h_half:.2f} mm (bar: 11.5-13.5 mm; paper 12.5 mm).")
    out()
    o = load_scene("open_y066")
    r = run(o, 300, seed=1, scale=sc4, progress=False)
    m = exit_angle(o, r.field, 26.6)
    ratio = o.material("glass").mu / o.material("corundum").mu
    out(f"open_y066 (n = 300, pressure {o.pressure}): sine of the angle (from the interface normal) at which the "
        f"zone leaves the split {m.sine:.3f} +- {m.sine_err:.3f}, mu_l/mu_h = {ratio:.3f}; the narrow band's own "
        "prediction for the scene is in docs/physics-paper-resolution.md (benchmarks/bench_physics.py).")
    r = run(load_scene("open_y094"), 300, seed=2, scale=sc4, progress=False)
    out(f"open_y094 (n = 300): {np.mean(r.y_end > 29.4):.2f} of the bands end in the glass, "
        f"{np.mean(r.y_end <= 29.4):.2f} in the corundum (both branches).")
    rt = load_scene("refraction_tilted")
    out()
    out("refraction_tilted, Snell's law: mu_g sin(theta_g) / (mu_c sin(theta_c)) from the chords of the fixed "
        "band ends to the interface crossing of D = 1/2 (exact narrow band: 37.8 and 22.1 deg, ratio 1), "
        "mean and standard error over ensembles of 200 bands with different seeds (bar: within 5 % of 1).")
    out()
    out("| scale | ensembles | theta_glass (deg) | theta_corundum (deg) | ratio |")
    out("|---|---|---|---|---|")
    for sc, m in (((4.0, 10), (2.0, 6), (1.0, 4)) if not q else ((4.0, 4),)):
        vals = [snell_ratio(rt, run(rt, 200, seed=10 + k, scale=sc, progress=False).field,
                            ((0.0, 10.0), (45.0, 30.0))) for k in range(m)]
        rr = np.array([v.ratio for v in vals])
        out(f"| {sc:g} | {m} | {np.degrees(np.mean([v.theta_start for v in vals])):.1f} | "
            f"{np.degrees(np.mean([v.theta_end for v in vals])):.1f} | {rr.mean():.3f} +- {rr.std(ddof=1) / np.sqrt(m):.3f} |")
    out()
    out(f"load average at end {os.getloadavg()[0]:.1f}")
    text = "\n".join(lines) + "\n"
    # keep the sections written by bench_band.py / bench_ensemble.py --doc
    prev = Path(args.out).read_text() if Path(args.out).exists() else ""
    cut = [i for i in (prev.find("\n## Kernel against scipy"), prev.find("\n## Whole ensemble")) if i >= 0]
    if cut:
        text += prev[min(cut):]
    write_text(args.out, text)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
