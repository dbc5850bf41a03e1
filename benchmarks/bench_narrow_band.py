#!/usr/bin/env python3
"""Narrow-band solver: strength error against exact answers, and time, for each grid
resolution and stencil (the speed-accuracy trade of ``model.narrow_band.narrow_band``).

References: the hydrostatic closed_h14 arch against the solver itself at 0.1 mm and
stencil 12 (self-convergence); exact answers for the gedankenexperiment (two legs at the critical angle plus the run
along the interface), the tilted-interface refraction scene (two straight segments,
crossing point found by a 1-D minimisation) and the single-material open cell (vertical
band, mu * rho * H^2 / 2).

    python3 run.py bench benchmarks/bench_narrow_band.py
"""

import math
import os
import platform
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar

from granmri.report import write_text
from model import load_scene
from model.narrow_band import default_resolution, narrow_band


def exact_refraction():
    A, B = np.array([0.0, 36.0]), np.array([45.0, 4.0])
    P0, P1 = np.array([0.0, 10.0]), np.array([45.0, 30.0])
    f = lambda t: 0.4020 * np.hypot(*(P0 + t * (P1 - P0) - A)) + 0.6544 * np.hypot(*(B - P0 - t * (P1 - P0)))  # noqa: E731
    return minimize_scalar(f, bounds=(0, 1), method="bounded", options={"xatol": 1e-12}).fun


CASES = {
    "gedanken_reflection": 0.4020 * 45 + 2 * 10 * math.sqrt(0.6544 ** 2 - 0.4020 ** 2),
    "refraction_tilted": exact_refraction(),
    "split_corundum": 0.6544 * 2.0 * 34 ** 2 / 2,
    "closed_h14": None,  # hydrostatic arch: no closed form; reference = 0.1 mm grid, stencil 12, polished
}


def main():
    head = (f"narrow-band speed-accuracy, {time.strftime('%Y-%m-%d')}, {platform.machine()}, "
            f"{os.cpu_count()} cores (load average {os.getloadavg()[0]:.1f} at start)")
    print(head)
    rows = ["| scene | resolution (mm) | stencil | polish | time (s) | grid strength error (%) | strength error (%) |",
            "|---|---|---|---|---|---|---|"]
    print(f"{'scene':22s} {'res mm':>7s} {'stencil':>7s} {'polish':>6s} {'time s':>7s} {'grid err %':>10s} {'err %':>8s}")
    for name, exact in CASES.items():
        sc = load_scene(name)
        if exact is None:
            exact = narrow_band(sc, 0.1, stencil=12).strength
            print(f"{name}: reference strength {exact:.8g} (resolution 0.1 mm, stencil 12, polished)")
        for res in (1.0, 0.5, default_resolution(sc)):
            for K in (4, 8):
                for refine in (False, True):
                    t = time.perf_counter()
                    b = narrow_band(sc, res, stencil=K, refine=refine)
                    dt = time.perf_counter() - t
                    ge, e = 100 * (b.grid_strength / exact - 1), 100 * (b.strength / exact - 1)
                    print(f"{name:22s} {res:7.3f} {K:7d} {str(refine):>6s} {dt:7.2f} {ge:10.4f} {e:8.4f}")
                    rows.append(f"| {name} | {res:.3f} | {K} | {refine} | {dt:.2f} | {ge:.4f} | {e:.4f} |")
    out = Path(__file__).resolve().parents[1] / "docs" / "narrow-band-speed-accuracy.md"
    text = ("# Narrow-band solver: speed and accuracy\n\n" + head + "\n\nWritten by "
            "`python3 run.py bench benchmarks/bench_narrow_band.py`. Errors are relative to the "
            "exact strength of each scene; the default is resolution = max(W, H)/160 "
            "(each scene's last resolution: 0.281 mm for the 45 mm cells, 0.25 mm for the "
            "40 mm open cell), stencil 8, polish on.\n\n" + "\n".join(rows) + "\n")
    write_text(out, text)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
