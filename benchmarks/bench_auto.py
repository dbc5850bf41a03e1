#!/usr/bin/env python3
"""Benchmark: model.solve's automatic choice against the fixed defaults, for every
shipped scene, and the tolerance driving the choice.  Written to docs/auto-vs-fixed.md
and printed.

1. Band (want="band", default tolerance 1e-4), every shipped scene: auto against the
   fixed default (narrow band at max(W, H)/160, polished), time and error of each
   against a reference (polished narrow band at 0.7 times the default resolution,
   cached in out/bench_auto_refs.json; the closed form where one is exact).
2. The band at tolerances 1e-2 ... 5e-5, every shipped scene the narrow band solves:
   resolution, polish, time and measured error; a tighter tolerance must give an error
   no larger (and within the tolerance), a looser one a run no slower.
3. Branch fractions of open_y094 with the per-column pressure (the scene whose fraction
   moves most with the mesh scale) at tolerances 0.26 ... 0.03: scale, realizations,
   grid, time and measured error against the paper-resolution value of
   docs/physics-paper-resolution.md section 1.
4. The uniform closed cell's critical thickness: closed form against the bisection.

    python benchmarks/bench_auto.py [--section 1,2,3,4]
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

import numpy as np  # noqa: E402

from benchmarks._doc import recorder, write_doc_section  # noqa: E402
from model import list_scenes, load_scene  # noqa: E402
from model.narrow_band import critical_thickness, default_resolution, narrow_band  # noqa: E402
from model.solve import SCALE_BIAS, solve  # noqa: E402

DOC = ROOT / "docs" / "auto-vs-fixed.md"
TOLERANCES = (1e-2, 1e-3, 1e-4, 5e-5)
BRANCH_REF = (0.993, 0.004)
"""open_y094 per-column pressure, fraction of the bands ending in the glass at scale 1
(n = 400, seed 2, pool:10) and its standard error: docs/physics-paper-resolution.md
section 1."""


def _timed(f, *a, **k):
    t = time.perf_counter()
    r = f(*a, **k)
    return r, time.perf_counter() - t


REF_FACTOR = 0.7
"""The reference band's resolution, as a fraction of the default (polished: within 1e-5
of the exact strength at the default and finer, docs/narrow-band-speed-accuracy.md)."""


def references(names, cache=None):
    """Reference strength of each scene: the closed form where solve finds one exact,
    else the polished narrow band at ``REF_FACTOR`` times the default resolution (read
    from the JSON file ``cache`` where it holds the scene, and written back)."""
    import json

    cache = Path(cache) if cache else None
    ref = json.loads(cache.read_text()) if cache is not None and cache.exists() else {}
    for name in names:
        if name in ref:
            continue
        s = load_scene(name)
        sol = solve(s, "band")
        ref[name] = (sol.result.strength if sol.method == "closed-form"
                     else narrow_band(s, REF_FACTOR * default_resolution(s)).strength)
        if cache is not None:
            cache.parent.mkdir(parents=True, exist_ok=True)
            cache.write_text(json.dumps(ref, indent=1))
    return ref


def section_band(out, ref):
    out(f"Band (want = \"band\", tolerance 1e-4): auto against the fixed default (narrow band at max(W, H)/160, "
        "polished). Error = (S - S_ref) / S_ref against the reference: the closed form where it is exact, else the "
        f"polished narrow band at {REF_FACTOR:g} times the default resolution (a positive error: a band weaker than "
        "the one found exists).")
    out("")
    out("| scene | auto method | auto resolution (mm) | auto time (s) | auto error | fixed time (s) | fixed error |")
    out("|---|---|---|---|---|---|---|")
    for name in list_scenes():
        s = load_scene(name)
        sol, ta = _timed(solve, s, "band")
        fixed, tf = _timed(narrow_band, s)
        ea = (sol.result.strength - ref[name]) / ref[name]
        ef = (fixed.strength - ref[name]) / ref[name]
        res = "-" if sol.method == "closed-form" else f"{sol.result.resolution:.3g}"
        out(f"| {name} | {sol.method} | {res} | {ta:.2f} | {ea:+.1e} | {tf:.2f} | {ef:+.1e} |")
    out("")


def section_tolerance(out, ref):
    out("The band at each tolerance (`model.solve.band_plan`): resolution, polish, time and the error against the "
        "reference of section 1. Monotone: the error does not grow as the tolerance tightens (beyond 5e-5, "
        "the polish's own accuracy: the reference and the default differ by up to 4.3e-5 on the open cells) and stays within it; the time does not drop where the plan changes (beyond 30 % + 0.3 s, the shared "
        "machine's noise; 1e-2 and 1e-3 share a plan).")
    out("")
    out("| scene | tolerance | resolution (mm) | polish | time (s) | error | within tolerance |")
    out("|---|---|---|---|---|---|---|")
    bad = []
    for name in list_scenes():
        s = load_scene(name)
        errs, times, plans = [], [], []
        for tol in TOLERANCES:
            sol, t = _timed(solve, s, "band", tol)
            if sol.method == "closed-form":
                break
            e = abs(sol.result.strength - ref[name]) / ref[name]
            errs.append(e)
            times.append(t)
            plans.append((sol.result.resolution, sol.choices[2].value))
            out(f"| {name} | {tol:g} | {sol.result.resolution:.3g} | {sol.choices[2].value} | {t:.2f} | {e:.1e} | "
                f"{'yes' if e <= tol else 'NO'} |")
            if e > tol:
                bad.append(f"{name} error {e:.1e} above tolerance {tol:g}")
        for i in range(1, len(errs)):
            if errs[i] > errs[i - 1] + 5e-5:
                bad.append(f"{name}: error grew from {errs[i - 1]:.1e} to {errs[i]:.1e} at tolerance {TOLERANCES[i]:g}")
            if plans[i] != plans[i - 1] and times[i] < 0.7 * times[i - 1] - 0.3:
                bad.append(f"{name}: tolerance {TOLERANCES[i]:g} ran faster than {TOLERANCES[i - 1]:g}")
    out("")
    out("Monotone in every scene: " + ("yes." if not bad else "no: " + "; ".join(bad) + "."))
    out("")


def section_branches(out):
    ref, ref_err = BRANCH_REF
    out("Branch fractions (want = \"branch_fractions\"), open_y094 with the per-column (hydrostatic) pressure: "
        "fraction of the bands ending in the glass (y_end > 29.4 mm) against the paper-resolution value "
        f"{ref:.3f} +- {ref_err:.3f} (docs/physics-paper-resolution.md section 1); seed 0. The plan "
        "(`model.solve.ensemble_plan`) spends the tolerance on the mesh scale's measured bias and the standard error.")
    out("")
    out("| tolerance | mesh scale | realizations | grid (mm) | wall time (s) | CPU time (s) | fraction in the glass | error | expected error | error / tolerance | within 2 tolerances |")
    out("|---|---|---|---|---|---|---|---|---|---|---|")
    s = load_scene("open_y094").replace(pressure="hydrostatic")
    solve(s, "branch_fractions", 0.5, seed=0)      # compile and import before the clock runs
    rows = []
    for tol in (0.26, 0.13, 0.06, 0.03):
        c0 = time.process_time()
        sol, t = _timed(solve, s, "branch_fractions", tol, seed=0)
        cpu = time.process_time() - c0
        r = sol.result
        f = float(np.mean(r.y_end > 29.4))
        ch = {c.what: c.value for c in sol.choices}
        e = abs(f - ref)
        scale = float(ch["mesh scale"].split()[0])
        expected = float(np.hypot(SCALE_BIAS[scale], 0.5 / np.sqrt(max(1, r.n - 1))))
        out(f"| {tol:g} | {ch['mesh scale']} | {ch['realizations']} | {ch['grid']} | {t:.1f} | {cpu:.1f} | {f:.3f} | "
            f"{e:.3f} | {expected:.3f} | {e / tol:.2f} | {'yes' if e <= 2 * tol + ref_err else 'NO'} |")
        rows.append((tol, e, cpu, expected))
    out("")
    times = [t for _, _, t, _ in rows]
    exp = [x for *_, x in rows]
    out("The tolerance is a standard-error budget (1 sigma: hypot(bias, standard error) <= tolerance), so a "
        "measured error is within it about two times in three and within twice it 19 times in 20. Expected "
        "error: the plan's budget hypot(the scale's bias, 0.5 / sqrt(n - 1)). "
        f"Tighter tolerance, smaller expected error: {'yes' if all(b <= a for a, b in zip(exp, exp[1:])) else 'no'}; "
        f"looser tolerance, faster run (CPU time, which the shared machine's load does not inflate): "
        f"{'yes' if all(b >= a for a, b in zip(times, times[1:])) else 'no'}.")
    out("")


def section_critical(out):
    s = load_scene("closed_h10").replace(pressure="uniform", load=0.0)
    a, ta = _timed(solve, s, "critical")
    b, tb = _timed(critical_thickness, s, resolution=0.5)
    out(f"Critical thickness, closed_h10 with uniform pressure: auto ({a.method}) {a.result.value:.3f} mm in "
        f"{ta:.2g} s; fixed bisection {b.value:.3f} mm (bracket {b.bracket[0]:.3f}-{b.bracket[1]:.3f}) in {tb:.1f} s.")
    out("")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--section", default="1,2,3,4", help="comma-separated sections to run (default all)")
    args = ap.parse_args(argv)
    titles = {"1": "model.solve against fixed choices", "2": "The band's tolerance drives its resolution",
              "3": "The ensemble's tolerance drives mesh scale, realizations and grid",
              "4": "Critical thickness: closed form against the bisection"}
    ref = None
    for sec in args.section.split(","):
        if sec not in titles:
            raise SystemExit(f"unknown section {sec!r} (1-4)")
        lines = []

        out = recorder(lines)

        t0 = time.perf_counter()
        out(f"bench_auto section {sec}, {platform.machine()}, {os.cpu_count()} cores, load average "
            f"{os.getloadavg()[0]:.1f} at start (a shared machine: times are pessimistic).")
        out("")
        if sec in ("1", "2") and ref is None:
            ref = references(list_scenes(), ROOT / "out" / "bench_auto_refs.json")
        if sec == "1":
            section_band(out, ref)
        elif sec == "2":
            section_tolerance(out, ref)
        elif sec == "3":
            section_branches(out)
        else:
            section_critical(out)
        out(f"section {sec}: {time.perf_counter() - t0:.0f} s, load average at end {os.getloadavg()[0]:.1f}")
        write_doc_section(DOC, titles[sec], lines, verbatim=True)
    print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
