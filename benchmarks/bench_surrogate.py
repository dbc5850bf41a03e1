#!/usr/bin/env python3
"""Benchmark: the friction ratio mu_h/mu_l fitted through the Monte Carlo surrogate
(model.surrogate.fit_friction_ratio_mc) on the committed synthetic series
(data_synthetic/series/: the paper's scenes at ratio 0.6544/0.4020 = 1.628, rendered as
MRI and as excavation and measured by the project's pipelines).  Prints one row per
experiment (value +- error, its parts, deviation from 1.628 in % and in error bars) and
the cost (the cold run of each scene's surrogate, from its cache file; the cached fit),
and writes the table into docs/friction-ratio-mc.md.

    python benchmarks/bench_surrogate.py [SERIES.toml] [--cold SCENE] [--no-doc]

``--cold SCENE`` also times a cold run of that scene's surrogate into a temporary cache.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

from benchmarks._doc import recorder, write_doc_section  # noqa: E402
from granmri.fields import load_field  # noqa: E402
from model import load_scene  # noqa: E402
from model.surrogate import fit_friction_ratio_mc, series_settings  # noqa: E402

TRUE_RATIO = 0.6544 / 0.4020


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("series", nargs="?", default=str(ROOT / "data_synthetic" / "series" / "series.toml"))
    ap.add_argument("--cold", default=None, metavar="SCENE")
    ap.add_argument("--no-doc", action="store_true")
    args = ap.parse_args(argv)
    toml = Path(args.series)
    with open(toml, "rb") as f:
        plan = tomllib.load(f)
    kw = series_settings(toml)
    lines = []

    out = recorder(lines)

    out(f"bench_surrogate, {platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at "
        "start (a shared machine: times are pessimistic).")
    out("")
    out(f"Series `{toml.relative_to(ROOT) if ROOT in toml.resolve().parents else toml}`; surrogate: ratios "
        f"{kw['ratios'][0]:g}..{kw['ratios'][-1]:g} ({len(kw['ratios'])} grid ratios), n = {kw['n']} realizations "
        f"per ratio in {kw.get('splits', 4)} sub-ensembles, seed {kw['seed']}, mesh scale {kw['scale']:g} (that of "
        f"the truth fields), output grid {kw['grid']:g} mm, cache `{kw['cache_dir'].name}/`. True ratio "
        f"{TRUE_RATIO:.4f}. error = sqrt(error_chi2^2 + error_mc^2); |dev|/error: deviation in error bars.")
    out("")
    out("| experiment | value +- error | error_chi2 | error_mc | dev (%) | abs(dev)/error | cells | chi2/dof | "
        "cached fit (s) | cold surrogate (s) |")
    out("|---|---|---|---|---|---|---|---|---|---|")
    import xarray as xr

    pulls, devs, rows = [], [], []
    for e in plan["experiment"]:
        field = load_field(toml.parent / e["field"])
        scene = load_scene(e["scene"])
        fit = fit_friction_ratio_mc(field, scene, **kw)
        cold = float("nan")
        if fit.cache_file:
            with xr.open_dataset(fit.cache_file, engine="scipy") as c:
                cold = float(c.attrs.get("cost_s", float("nan")))
        dev = fit.value - TRUE_RATIO
        pulls.append(abs(dev) / fit.error)
        devs.append(abs(dev) / TRUE_RATIO)
        rows.append((e["name"], fit))
        out(f"| {e['name']} | {fit.value:.3f} +- {fit.error:.3f} | {fit.error_chi2:.3f} | {fit.error_mc:.3f} | "
            f"{100 * dev / TRUE_RATIO:+.1f} | {abs(dev) / fit.error:.2f} | {fit.n_cells} | {fit.birge ** 2:.2f} | "
            f"{fit.cost_s:.2f}{'' if fit.cache_hit else ' (cold)'} | {cold:.0f} |")
    out("")
    n = len(pulls)
    within1 = sum(p <= 1 for p in pulls)
    within3pc = sum(d <= 0.03 for d in devs)
    both = sum(p <= 1 and d <= 0.03 for p, d in zip(pulls, devs))
    rms_pull = (sum(p * p for p in pulls) / n) ** 0.5
    out(f"{within1} of {n} within one error bar ({n * 0.683:.1f} expected of honest errors), {within3pc} of {n} "
        f"within 3 %, {both} of {n} both; RMS of dev/error {rms_pull:.2f} (1 for honest errors).")
    if args.cold:
        scene = load_scene(args.cold)
        e = next(x for x in plan["experiment"] if x["scene"] == args.cold)
        field = load_field(toml.parent / e["field"])
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            fit = fit_friction_ratio_mc(field, scene, **{**kw, "cache_dir": tmp})
            cold_s = time.perf_counter() - t
            t = time.perf_counter()
            fit2 = fit_friction_ratio_mc(field, scene, **{**kw, "cache_dir": tmp})
            warm_s = time.perf_counter() - t
        out("")
        out(f"Cold run of {args.cold}'s surrogate ({len(kw['ratios'])} ratios x {kw['n']} realizations): "
            f"{cold_s:.1f} s; the same fit from the cache it wrote: {warm_s:.2f} s (values {fit.value:.4f}, "
            f"{fit2.value:.4f}).")
    out("")
    out(f"load average at end {os.getloadavg()[0]:.1f}")
    if not args.no_doc:
        write_doc_section(ROOT / "docs" / "friction-ratio-mc.md", "The synthetic series (bench_surrogate.py)", lines,
                          verbatim=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
