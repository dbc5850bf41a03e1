#!/usr/bin/env python3
"""Benchmark: model.solve's automatic choice against the fixed defaults, for every
shipped scene: time and strength difference of the band (want="band", default
tolerance), and of the uniform closed cell's critical thickness (closed form against the
bisection).  Written to docs/auto-vs-fixed.md and printed.

    python benchmarks/bench_auto.py
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

from benchmarks._doc import write_doc_section  # noqa: E402
from model import list_scenes, load_scene  # noqa: E402
from model.narrow_band import critical_thickness, narrow_band  # noqa: E402
from model.solve import solve  # noqa: E402


def main():
    lines = []

    def out(s=""):
        print(s, flush=True)
        lines.append(s)

    out(f"bench_auto, {platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start "
        "(a shared machine: times are pessimistic).")
    out("")
    out("Band (want = \"band\", tolerance 1e-4): auto against the fixed default (narrow band at max(W, H)/160, "
        "polished). Difference = (S_auto - S_fixed) / S_fixed; negative: auto found a weaker band.")
    out("")
    out("| scene | auto method | auto resolution (mm) | auto time (s) | fixed time (s) | difference |")
    out("|---|---|---|---|---|---|")
    for name in list_scenes():
        s = load_scene(name)
        t = time.perf_counter()
        sol = solve(s, "band")
        ta = time.perf_counter() - t
        t = time.perf_counter()
        fixed = narrow_band(s)
        tf = time.perf_counter() - t
        d = (sol.result.strength - fixed.strength) / fixed.strength
        res = "-" if sol.method == "closed-form" else f"{sol.result.resolution:.3g}"
        out(f"| {name} | {sol.method} | {res} | {ta:.2f} | {tf:.2f} | {d:+.2e} |")
    out("")
    s = load_scene("closed_h10").replace(pressure="uniform", load=0.0)
    t = time.perf_counter()
    a = solve(s, "critical")
    ta = time.perf_counter() - t
    t = time.perf_counter()
    b = critical_thickness(s, resolution=0.5)
    tb = time.perf_counter() - t
    out(f"Critical thickness, closed_h10 with uniform pressure: auto ({a.method}) {a.result.value:.3f} mm in "
        f"{ta:.2g} s; fixed bisection {b.value:.3f} mm (bracket {b.bracket[0]:.3f}-{b.bracket[1]:.3f}) in {tb:.1f} s.")
    out(f"load average at end {os.getloadavg()[0]:.1f}")
    write_doc_section(ROOT / "docs" / "auto-vs-fixed.md", "model.solve against fixed choices", lines, verbatim=True)
    print("wrote docs/auto-vs-fixed.md")


if __name__ == "__main__":
    main()
