#!/usr/bin/env python3
"""Mutation testing of the core modules with cosmic-ray (issue 18 item 6; a benchmark,
not part of the test suite).

For each module of ``TARGETS`` (or those named on the command line) the checkout is
copied to a temporary folder (cosmic-ray edits the source in place), cosmic-ray
mutates the module one operator site at a time and runs the module's own test files
(``pytest -x -q``) against each mutant.  A mutant is *killed* when the tests fail, it
*survives* when they pass.  The score (killed / run) and every survivor (line, operator,
the source line) are written to ``docs/mutation-testing.md`` (one section per module).

    python3 run.py bench benchmarks/bench_mutation.py [MODULE ...] [--max-mutants N] [--timeout S]

A full run over every target takes hours on 2 cores (a few seconds per mutant and
hundreds of mutants per module); ``--max-mutants`` samples that many mutants per module
(every k-th, deterministic) for a quicker estimate, and the section says so.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _doc import write_doc_section  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

TARGETS = {  # module -> the test files that exercise it
    "granmri/profiles.py": ["tests/granmri/test_profiles.py"],
    "granmri/excavation/stitch.py": ["tests/granmri/excavation/test_stitch.py"],
    "granmri/excavation/profiles.py": ["tests/granmri/excavation/test_profiles.py"],
    "granmri/tracers/location.py": ["tests/granmri/tracers/test_location.py"],
    "granmri/tracers/scan.py": ["tests/granmri/tracers/test_scan.py"],
    "granmri/tracers/series.py": ["tests/granmri/tracers/test_series.py", "tests/granmri/tracers/test_anisotropic.py"],
    "granmri/tracers/linking.py": ["tests/granmri/tracers/test_linking.py"],
    "granmri/tracers/predict.py": ["tests/granmri/tracers/test_predict.py"],
    "granmri/mri.py": ["tests/granmri/test_mri.py", "tests/granmri/test_mri_accuracy.py"],
    "granmri/io/paravision.py": ["tests/granmri/io/test_paravision.py", "tests/granmri/io/test_real_files.py",
                                 "tests/granmri/io/test_third_party_geometry.py"],
    "model/narrow_band.py": ["tests/model/test_narrow_band.py", "tests/model/test_narrow_band_pinned.py"],
    "model/montecarlo/band.py": ["tests/model/montecarlo/test_band.py"],
    "model/measure.py": ["tests/model/test_narrow_band.py", "tests/model/montecarlo/test_ensemble.py"],
}

DOC = ROOT / "docs" / "mutation-testing.md"


def _config(module, tests, timeout):
    cmd = f"{sys.executable} -m pytest -x -q -p no:cacheprovider " + " ".join(tests)
    return (f'[cosmic-ray]\nmodule-path = "{module}"\ntimeout = {timeout}\nexcluded-modules = []\n'
            f'test-command = "{cmd}"\n\n[cosmic-ray.distributor]\nname = "local"\n')


def _sample(db, keep):
    """Keep every k-th pending work item so that ``keep`` remain (deterministic)."""
    con = sqlite3.connect(db)
    ids = [r[0] for r in con.execute("SELECT job_id FROM work_items ORDER BY job_id")]
    if keep and len(ids) > keep:
        step = len(ids) / keep
        chosen = {ids[int(i * step)] for i in range(keep)}
        drop = [i for i in ids if i not in chosen]
        con.executemany("DELETE FROM mutation_specs WHERE job_id = ?", [(i,) for i in drop])
        con.executemany("DELETE FROM work_items WHERE job_id = ?", [(i,) for i in drop])
        con.commit()
    con.close()
    return len(ids)


def _results(db, src):
    """(killed, survived, other, survivors[(line, operator, occurrence, source line)])."""
    con = sqlite3.connect(db)
    rows = con.execute(
        "SELECT m.start_pos_row, m.operator_name, m.occurrence, r.test_outcome, r.worker_outcome "
        "FROM mutation_specs m JOIN work_results r ON m.job_id = r.job_id").fetchall()
    con.close()
    lines = src.splitlines()
    killed = survived = other = 0
    surv = []
    for row, op, occ, test_outcome, worker_outcome in rows:
        t = str(test_outcome).lower()
        if "killed" in t:
            killed += 1
        elif "survived" in t:
            survived += 1
            surv.append((row, op.split("/")[-1], occ, lines[row - 1].strip() if 0 < row <= len(lines) else ""))
        else:
            other += 1   # incompetent (the mutant did not run) or timeout
    return killed, survived, other, sorted(surv)


def run_module(module, tests, *, max_mutants, timeout):
    with tempfile.TemporaryDirectory(prefix="granmri-mut-") as tmp:
        work = Path(tmp) / "repo"
        shutil.copytree(ROOT, work, ignore=shutil.ignore_patterns(".git", ".venv", "out", "__pycache__",
                                                                  ".numba_cache", "*.sqlite"))
        cfg = work / "cosmic-ray.toml"
        cfg.write_text(_config(module, tests, timeout))
        db = work / "session.sqlite"
        env = dict(os.environ, PYTHONPATH=str(work), MPLBACKEND="Agg", NUMBA_CACHE_DIR=str(work / ".numba_cache"))
        cr = [sys.executable, "-m", "cosmic_ray.cli"]
        subprocess.run(cr + ["init", str(cfg), str(db)], cwd=work, env=env, check=True, capture_output=True)
        total = _sample(db, max_mutants)
        t0 = time.perf_counter()
        subprocess.run(cr + ["exec", str(cfg), str(db)], cwd=work, env=env, check=True, capture_output=True)
        dt = time.perf_counter() - t0
        src = (ROOT / module).read_text()
        return total, dt, *_results(db, src)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help="modules of TARGETS (default: all)")
    ap.add_argument("--max-mutants", type=int, default=0, help="sample at most N mutants per module (0: all)")
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per mutant's test run")
    args = ap.parse_args(argv)
    mods = args.modules or list(TARGETS)
    for m in mods:
        if m not in TARGETS:
            raise SystemExit(f"bench_mutation.py: unknown module {m!r}; expected one of {', '.join(TARGETS)}")
        total, dt, k, s, o, surv = run_module(m, TARGETS[m], max_mutants=args.max_mutants, timeout=args.timeout)
        run = k + s
        score = k / run if run else float("nan")
        sampled = f"{k + s + o} of {total} mutants (every {total / max(k + s + o, 1):.1f}-th)" \
            if args.max_mutants and total > args.max_mutants else f"all {total} mutants"
        lines = [f"module {m}; tests: {' '.join(TARGETS[m])}",
                 f"{sampled}; {dt:.0f} s",
                 f"killed {k}, survived {s}, not run (incompetent or timeout) {o}: score {score:.3f}",
                 "survivors (line, operator, occurrence: source line):"]
        lines += [f"  {r:4d} {op} #{occ}: {txt}" for r, op, occ, txt in surv] or ["  none"]
        for ln in lines:
            print(ln, flush=True)
        write_doc_section(DOC, f"cosmic-ray: {m}", lines)
    print(f"wrote {DOC}")
    print(json.dumps({"modules": mods}))


if __name__ == "__main__":
    main()
