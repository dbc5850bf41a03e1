#!/usr/bin/env python3
"""Benchmark: the friction-ratio estimators of model.fit on truths of known ratio
(mu_h / mu_l = 0.6544 / 0.4020 = 1.6279): (a) the closed form 1/sin(beta) and (b) the
narrow band's path fitted to the centre line, on

- straight segments at the critical angle (the paper's picture), erf-smoothed, noisy;
- a narrow band solved finer than the fit solves it, erf-smoothed, noisy;
- Monte Carlo fields (the fluctuating narrow band) at mesh scale 1 (paper resolution)
  and 3, the closed cells below the split (h = 5, 8, 10, 11 mm);

with the cost of each path fit.  Written to docs/fit-estimators.md and printed.

    python benchmarks/bench_fit.py [--n 600] [--scales 1 3] [--cache DIR]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

from benchmarks._doc import recorder, write_doc_section  # noqa: E402
from model import load_scene  # noqa: E402
from model.fit import combine, fit_ratio_narrow_band, measure_experiment, ratio_from_angle  # noqa: E402
from model.narrow_band import narrow_band  # noqa: E402
from model.series_fit import ModelSettings, model_field  # noqa: E402
from tests.model.fit_fields import RATIO, band_closed, straight_closed  # noqa: E402

SCENES = ("closed_h05", "closed_h08", "closed_h10", "closed_h11")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=600)
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 3.0])
    ap.add_argument("--cache", default=str(ROOT / ".bench_cache"))
    args = ap.parse_args(argv)
    lines = []

    out = recorder(lines)

    out(f"bench_fit, {platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start "
        "(a shared machine: times are pessimistic).")
    out("")
    out(f"Truth mu_h / mu_l = {RATIO:.4f}. (a) closed form 1/sin(beta), both sides weighted; (b) narrow-band path "
        "fit (grid 1 mm, stencil 4, free offset per side, 0.2 h < z < 0.9 h). Deviation = estimate / truth - 1; "
        "z = (estimate - truth) / error.")
    out("")
    out("| truth | scene | (a) | (a) dev. | (a) z | (b) | (b) dev. | (b) z | (b) time (s) |")
    out("|---|---|---|---|---|---|---|---|---|")
    per = {}

    def row(kind, name, ds, sc, cost=""):
        m = measure_experiment(ds, sc, name=name)
        a = ratio_from_angle(m)
        f = fit_ratio_narrow_band(m, start=a.value if a.ok else None)
        b = f.estimate
        per.setdefault(kind, []).append((a, b))

        def cols(e):
            if not e.ok:
                return f"n/a ({e.note})", "", ""
            return f"{e.value:.4f} +- {e.error:.4f}", f"{e.value / RATIO - 1:+.1%}", f"{(e.value - RATIO) / e.error:+.1f}"

        out(f"| {kind} | {name}{cost} | " + " | ".join(cols(a)) + " | " + " | ".join(cols(b)) + f" | {f.cost_s:.1f} |")

    for name in SCENES:
        sc = load_scene(name)
        h = float(sc.to_dict()["layers"][0]["below"])
        row("straight segments", name, straight_closed(sc, h, seed=1, grid=0.5), sc)
        row("narrow band 0.4 mm", name, band_closed(sc, narrow_band(sc, 0.4, stencil=8).path, seed=1, grid=0.5), sc)
    for scale in args.scales:
        st = ModelSettings(n=args.n, seed=3, scale=scale, grid=0.5)
        for name in SCENES:
            sc = load_scene(name)
            t0 = time.perf_counter()
            got = model_field(sc, st, cache=args.cache)
            row(f"Monte Carlo scale {scale:g} (n {args.n})", name, got.field, sc,
                " (cached)" if got.cache_hit else f" ({time.perf_counter() - t0:.0f} s)")
    out("")
    out("Combined over the four scenes (weighted mean, errors scaled by sqrt(chi2/dof) where the scenes scatter):")
    out("")
    out("| truth | (a) | (a) dev. | (b) | (b) dev. |")
    out("|---|---|---|---|---|")
    for kind, ab in per.items():
        a = combine([x for x, _ in ab])
        b = combine([y for _, y in ab])

        def both(e):
            if not e.ok:
                return "n/a | "
            return f"{e.value:.4f} +- {e.error:.4f} ({e.n} scenes) | {e.value / RATIO - 1:+.1%}"

        out(f"| {kind} | {both(a)} | {both(b)} |")
    write_doc_section(ROOT / "docs" / "fit-estimators.md", "Friction-ratio estimators on known truths", lines,
                      verbatim=True)


if __name__ == "__main__":
    main()
