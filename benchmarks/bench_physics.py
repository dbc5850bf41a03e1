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
4. Snell's law on refraction_tilted per scale (bar: within 2 % at scale 1).

The CI tests (tests/model/montecarlo/test_ensemble_physics.py) run at scale 3-4; their
tolerances are taken from the bias measured here.

    python benchmarks/bench_physics.py [--quick] [--section 1,2,3,4]
"""

from __future__ import annotations

import argparse
import datetime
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

from benchmarks._doc import write_doc_section  # noqa: E402
from model import load_scene  # noqa: E402
from model.measure import (escaping_fraction, exit_angle, half_crossing, incidence_angles,  # noqa: E402
                           refraction_angles, resample_path, snell_ratio)
from model.montecarlo.ensemble import run  # noqa: E402
from model.narrow_band import narrow_band  # noqa: E402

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


def section_exit(out, scales, n):
    out(f"open_y066: angle from the interface normal (the horizontal) at which the zone leaves the split, "
        f"from the D = 1/2 line (weighted line fit, standard error), n = {n}, seed 1, grid 0.25 mm, mesh policy {POLICY}; "
        "beside the "
        "narrow band's own path for the same scene (angles of the polished path on the corundum side of "
        "the interface, 0.5-6 mm from its crossing; the chord from the split to the crossing) and "
        "mu_l/mu_h (total reflection).")
    out("")
    out("| pressure | narrow band: sin at the interface | narrow band: sin of the chord | scale | ensemble: sin(exit angle) | ensemble - narrow band chord | bands ending in the glass |")
    out("|---|---|---|---|---|---|---|")
    for pm in ("equilibrated", "hydrostatic"):
        s = load_scene("open_y066").replace(pressure=pm)
        nb = narrow_band(s)
        q = resample_path(nb.path, 0.05)
        k = int(np.argmax(q[:, 0] >= 26.6 - 1e-6))      # first point on the interface
        P = q[k]
        dist = np.hypot(*(q[:k] - P).T)
        v = (P - q[:k][(dist > 0.5) & (dist < 6.0)]).mean(axis=0)
        sin_if = abs(v[1]) / np.hypot(*v)                # from the horizontal normal
        chord = math.sin(math.atan2(P[1], P[0] - s.split))
        for sc in scales:
            r = run(s, n, seed=1, scale=sc, grid=0.25, mesh_policy=POLICY)
            m = exit_angle(s, r.field, 26.6)
            out(f"| {pm} | {sin_if:.3f} | {chord:.3f} | {sc:g} | {m.sine:.3f} +- {m.sine_err:.3f} | "
                f"{m.sine - chord:+.3f} | {np.mean(r.y_end > 26.6):.3f} |")
    mu = load_scene("open_y066").mu_values
    out("")
    out(f"mu_l/mu_h = {min(mu) / max(mu):.3f}.")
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


def section_snell(out, scales, m):
    rt = load_scene("refraction_tilted")
    out("refraction_tilted, Snell's law: mu_g sin(theta_g) / (mu_c sin(theta_c)) from the chords of the fixed "
        "band ends to the interface crossing of D = 1/2; mean and standard error over ensembles of 200 bands "
        "(seeds 10...).")
    out("")
    out("Second ratio: from the refraction angles of the D = 1/2 line itself (`model.measure.refraction_angles`, "
        "weighted line fits 1-9 mm from the interface on each side, angles from the interface normal; exact "
        "narrow band 37.8 deg in the glass, 22.1 deg in the corundum).")
    out("")
    out("| scale | ensembles | chord ratio | chord ratio - 1 | theta_glass (deg) | theta_corundum (deg) | D = 1/2 line ratio |")
    out("|---|---|---|---|---|---|---|")
    line = ((0.0, 10.0), (45.0, 30.0))
    for sc in scales:
        rr, ra = [], []
        for k in range(m):
            f = run(rt, 200, seed=10 + k, scale=sc).field
            rr.append(snell_ratio(rt, f, line).ratio)
            ra.append(refraction_angles(rt, f, line))
        rr = np.array(rr)
        q = np.array([a.ratio[0] for a in ra])
        out(f"| {sc:g} | {m} | {rr.mean():.3f} +- {rr.std(ddof=1) / math.sqrt(m):.3f} | {rr.mean() - 1:+.3f} | "
            f"{np.degrees(np.mean([a.before.angle for a in ra])):.1f} | "
            f"{np.degrees(np.mean([a.after.angle for a in ra])):.1f} | {q.mean():.3f} +- {q.std(ddof=1) / math.sqrt(m):.3f} |")
    out("")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--quick", action="store_true", help="coarse meshes only (scales 4, 3) and fewer realizations")
    ap.add_argument("--section", default="1,2,3,4", help="comma-separated sections to run (default all)")
    ap.add_argument("--out", default=str(DOC))
    args = ap.parse_args(argv)
    scales = (4.0, 3.0) if args.quick else (4.0, 3.0, 2.0, 1.0)
    titles = {"1": "1. open_y094: both branches", "2": "2. open_y066: exit angle against the narrow band",
              "3": "3. Closed series: Fig. 7 and the split height", "4": "4. Snell's law on refraction_tilted"}
    for sec in args.section.split(","):
        lines = []

        def out(s=""):
            print(s, flush=True)
            lines.append(s)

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
            section_snell(out, scales, 4 if not args.quick else 2)
        else:
            raise SystemExit(f"unknown section {sec!r} (1-4)")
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
