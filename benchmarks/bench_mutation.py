#!/usr/bin/env python3
"""Mutation testing of the core modules with cosmic-ray's operators (issue 18 item 6; a
benchmark, not part of the test suite).

For each module of ``TARGETS`` (or those named on the command line) cosmic-ray
enumerates the mutants (one operator applied at one site; ``cosmic-ray init``), the
mutants inside figure code (``EXCLUDED``: functions that only draw) are dropped, a
uniform random sample is drawn (``--max-mutants``, fixed ``--seed``; all when the module
has fewer), and each mutant is written into a copy of the checkout and tested.  A mutant
is *killed* when a test fails (or the run exceeds ``--timeout``), it *survives* when the
tests pass.

Speed (a few hundred mutants per module on 2 shared cores): the mutants are tested in
processes forked from a parent that has already imported the third-party libraries
(numpy, scipy, pandas, xarray, numba, matplotlib, pytest), and only against the tests
that execute the mutated statement: one traced run of the module's test files first
records, per test, the lines of the module it executes (with the lines its fixtures
execute; lines run at import time select every test), and the tests are run fastest
first, stopping at the first failure.  A mutant whose statement no test executes
survives without a run.  Every survivor is then run again against all of the module's
test files when those take at most ``--confirm-max`` seconds (the section says whether
it did), so the result is that of running the whole files.

The score (killed / tested) and every survivor (line, operator, occurrence, the source
line) are written to ``docs/mutation-testing.md`` (one section per module).

    python3 run.py bench benchmarks/bench_mutation.py [MODULE ...] [--max-mutants N]
        [--budget S] [--jobs J] [--timeout S] [--seed K]

``--rerun-survivors [--tests FILE ...] [--lines L,...]`` instead re-runs the survivors
listed in each module's section of the doc (same fork and mutation code) against the
given test files, to check that new tests kill them (``--from-log FILE``: the survivors
of a run's saved output instead, e.g. one made with ``--no-doc``); it prints the outcome
per mutant and writes nothing.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import random
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

TARGETS = {  # module -> the test files that exercise it
    "granmri/profiles.py": ["tests/granmri/test_profiles.py", "tests/granmri/test_profiles_resolved.py",
                            "tests/granmri/test_mutants_profiles.py"],
    "granmri/excavation/stitch.py": ["tests/granmri/excavation/test_stitch.py",
                                     "tests/granmri/excavation/test_mutants_stitch.py"],
    "granmri/excavation/profiles.py": ["tests/granmri/excavation/test_profiles.py",
                                       "tests/granmri/excavation/test_mutants_profiles.py"],
    "granmri/tracers/series.py": ["tests/granmri/tracers/test_series.py", "tests/granmri/tracers/test_anisotropic.py",
                                  "tests/granmri/tracers/test_mutants_series.py"],
    "granmri/tracers/linking.py": ["tests/granmri/tracers/test_linking.py",
                                   "tests/granmri/tracers/test_mutants_linking.py"],
    "granmri/tracers/predict.py": ["tests/granmri/tracers/test_predict.py",
                                   "tests/granmri/tracers/test_mutants_predict.py"],
    "granmri/tracers/scan.py": ["tests/granmri/tracers/test_scan.py", "tests/granmri/tracers/test_mutants_scan.py"],
    "granmri/tracers/location.py": ["tests/granmri/tracers/test_location.py",
                                    "tests/granmri/tracers/test_mutants_location.py"],
    "granmri/mri.py": ["tests/granmri/test_mri.py", "tests/granmri/test_mri_accuracy.py",
                       "tests/granmri/test_mutants_mri.py", "tests/granmri/test_transient.py"],
    "granmri/io/paravision.py": ["tests/granmri/io/test_paravision.py", "tests/granmri/io/test_real_files.py",
                                 "tests/granmri/io/test_third_party_geometry.py",
                                 "tests/granmri/io/test_mutants_paravision.py"],
    "granmri/io/jcamp.py": ["tests/granmri/io/test_jcamp.py", "tests/granmri/io/test_paravision.py",
                            "tests/granmri/io/test_real_files.py", "tests/granmri/io/test_mutants_jcamp.py"],
    "model/narrow_band.py": ["tests/model/test_narrow_band.py", "tests/model/test_narrow_band_pinned.py",
                             "tests/model/test_mutants_narrow_band.py"],
    "model/montecarlo/band.py": ["tests/model/montecarlo/test_band.py",
                                 "tests/model/montecarlo/test_mutants_band.py"],
    "model/measure.py": ["tests/model/test_measure.py", "tests/model/montecarlo/test_ensemble_physics.py",
                         "tests/model/test_mutants_measure.py"],
}
# Not run: granmri/tracers/_kernels.py (numba kernels: their numpy references are what
# the tests compare; location.py is run since the evening session of 2026-12-19).

# Figure code: functions that only draw (colours, limits, labels); checked by eye in the
# pipelines' figures, not by value.  Mutants inside them are not generated.
FIGURE_FUNCTION = re.compile(r"^_?(plot|draw)")

DOC = ROOT / "docs" / "mutation-testing.md"
PRELOAD = ["numpy", "scipy", "scipy.optimize", "scipy.special", "scipy.ndimage", "scipy.interpolate",
           "scipy.spatial", "scipy.stats", "scipy.sparse", "scipy.sparse.linalg", "scipy.signal", "pandas",
           "xarray", "numba", "matplotlib", "matplotlib.pyplot", "pytest", "h5netcdf", "netCDF4", "tifffile",
           "pydicom", "nibabel", "skimage", "trackpy", "tqdm", "PIL", "dask", "distributed", "hypothesis"]


# ---------------------------------------------------------------------------------------------
# which mutants
# ---------------------------------------------------------------------------------------------

def _figure_ranges(src):
    """[(name, first line, last line)] of the module's figure functions."""
    out = []
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and FIGURE_FUNCTION.match(node.name):
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
            out.append((node.name, first, node.end_lineno))
    return out


def _statement_lines(src):
    """line -> (first, last) lines of the innermost statement starting the mutation there;
    for a compound statement only its header (up to its body), for a function its
    signature (defaults and decorators run at import)."""
    spans = {}
    for node in ast.walk(ast.parse(src)):
        if not isinstance(node, ast.stmt):
            continue
        first = node.lineno
        body = getattr(node, "body", None)
        last = (body[0].lineno - 1 if body and isinstance(body, list) and hasattr(body[0], "lineno") else node.end_lineno)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
        last = max(last, first)
        for ln in range(first, last + 1):
            old = spans.get(ln)
            if old is None or (last - first) < (old[1] - old[0]):
                spans[ln] = (first, last)
    return spans


def _enumerate(work, module, timeout):
    """All mutation specs of ``module`` (cosmic-ray init): [(job_id, operator, occurrence, line)]."""
    cfg = work / "cosmic-ray.toml"
    cfg.write_text(f'[cosmic-ray]\nmodule-path = "{module}"\ntimeout = {timeout}\nexcluded-modules = []\n'
                   f'test-command = "true"\n\n[cosmic-ray.distributor]\nname = "local"\n')
    db = work / f"session-{module.replace('/', '_')}.sqlite"
    if db.exists():
        db.unlink()
    subprocess.run([sys.executable, "-m", "cosmic_ray.cli", "init", str(cfg), str(db)], cwd=work, check=True,
                   capture_output=True)
    con = sqlite3.connect(db)
    rows = con.execute("SELECT job_id, operator_name, occurrence, start_pos_row FROM mutation_specs "
                       "ORDER BY job_id").fetchall()
    con.close()
    db.unlink()
    return rows


# ---------------------------------------------------------------------------------------------
# running tests in forked children
# ---------------------------------------------------------------------------------------------

class _Tracer:
    """A pytest plugin recording, per test, the lines of one file it executes (its
    fixtures' lines separately, attributed to every test using the fixture)."""

    def __init__(self, target):
        self.target = str(target)
        self.ctx = "<import>"
        self.hits = {}
        self.fixture_hits = {}
        self.uses = {}
        self.dur = {}

    def _local(self, frame, event, arg):
        if event == "line":
            self.hits.setdefault(self.ctx, set()).add(frame.f_lineno)
        return self._local

    def _global(self, frame, event, arg):
        if frame.f_code.co_filename == self.target:
            self.hits.setdefault(self.ctx, set()).add(frame.f_lineno)
            return self._local
        return None

    def start(self):
        import threading
        threading.settrace(self._global)
        sys.settrace(self._global)

    def pytest_runtest_protocol(self, item, nextitem):
        self.ctx = item.nodeid
        keys = []
        for name in item.fixturenames:
            defs = item._fixtureinfo.name2fixturedefs.get(name)
            if defs:
                keys.append(f"{defs[-1].baseid}::{name}")
        self.uses[item.nodeid] = keys

    import pytest as _pt  # noqa: E402  (the parent preloads pytest anyway)

    @_pt.hookimpl(hookwrapper=True)
    def pytest_fixture_setup(self, fixturedef, request):
        prev = self.ctx
        self.ctx = f"fixture:{fixturedef.baseid}::{fixturedef.argname}"
        yield
        self.ctx = prev

    def pytest_runtest_logreport(self, report):
        self.dur[report.nodeid] = self.dur.get(report.nodeid, 0.0) + report.duration


def _child(slot, args, result=None, tracer=None):
    """In a forked child: run pytest in the slot's copy and leave with its exit code."""
    try:
        os.chdir(slot)
        sys.path.insert(0, str(slot))
        import pytest
        if tracer is not None:
            tracer.start()
        code = pytest.main(args + ["-x", "-q", "-p", "no:cacheprovider", "-o", "addopts=", "--no-header",
                                   "-W", "ignore"], plugins=[tracer] if tracer else [])
        if tracer is not None and result is not None:
            sys.settrace(None)
            fix = {k: sorted(v) for k, v in tracer.hits.items() if k.startswith("fixture:")}
            tests = {k: sorted(v) for k, v in tracer.hits.items() if not k.startswith("fixture:")}
            Path(result).write_text(json.dumps({"tests": tests, "fixtures": fix, "uses": tracer.uses,
                                                "durations": tracer.dur}))
        os._exit(int(code))
    except BaseException:   # noqa: BLE001 - a child must never return into the parent's loop
        import traceback
        traceback.print_exc()
        os._exit(99)


def _fork(slot, args, log, **kw):
    pid = os.fork()
    if pid == 0:
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.setpgid(0, 0)
        _child(slot, args, **kw)
    return pid


def _wait(pid, timeout):
    """Exit code of the child, or None after ``timeout`` s (the child's group is killed)."""
    t0 = time.monotonic()
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() - t0 > timeout:
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.waitpid(pid, 0)
            return None
        time.sleep(0.02)


# ---------------------------------------------------------------------------------------------
# one module
# ---------------------------------------------------------------------------------------------

def run_module(module, tests, slots, *, max_mutants, budget, timeout, seed, confirm, log=print):
    import cosmic_ray.plugins
    from cosmic_ray.mutating import mutate_code

    tests = [t for t in tests if (Path(slots[0]) / t).exists()]   # the copies made at the start
    src = (ROOT / module).read_text()
    lines = src.splitlines()
    figures = _figure_ranges(src)
    spans = _statement_lines(src)
    specs = _enumerate(slots[0], module, timeout)
    total = len(specs)
    in_fig = [s for s in specs if any(a <= s[3] <= b for _, a, b in figures)]
    pool = [s for s in specs if s not in in_fig]
    rng = random.Random(seed)
    rng.shuffle(pool)
    chosen = pool[:max_mutants] if max_mutants else pool

    # the traced run of the module's tests
    tmp = Path(slots[0]).parent
    res = tmp / "trace.json"
    t0 = time.perf_counter()
    pid = _fork(slots[0], list(tests), tmp / "trace.log", result=str(res), tracer=_Tracer(Path(slots[0]) / module))
    code = _wait(pid, 20 * timeout)
    base_s = time.perf_counter() - t0
    if code != 0:
        raise SystemExit(f"bench_mutation.py: the tests of {module} fail unmutated (exit {code}); "
                         f"see {tmp / 'trace.log'}:\n" + (tmp / "trace.log").read_text()[-3000:])
    tr = json.loads(res.read_text())
    hits = {k: set(v) for k, v in tr["tests"].items()}
    fhits = {k: set(v) for k, v in tr["fixtures"].items()}
    for t, keys in tr["uses"].items():
        for k in keys:
            hits.setdefault(t, set()).update(fhits.get("fixture:" + k, ()))
    at_import = hits.pop("<import>", set())
    dur = tr["durations"]
    order = sorted((t for t in hits if t in dur), key=lambda t: dur[t])
    log(f"  {module}: {total} mutants, {len(in_fig)} in figure code, {len(chosen)} sampled; "
        f"traced test run {base_s:.0f} s, {len(order)} tests")

    def select(row):
        a, b = spans.get(row, (row, row))
        want = set(range(a, b + 1))
        if want & at_import:
            return list(order)
        return [t for t in order if hits[t] & want]

    outcome = {}   # job_id -> "killed" | "timeout" | "survived" | "uncovered" | "incompetent"
    busy = {}      # pid -> (slot, job, started)
    free = list(slots)
    queue = list(chosen)
    t_start = time.perf_counter()
    stopped = False

    def launch(slot, spec, test_ids):
        job, op, occ, row = spec
        operator = cosmic_ray.plugins.get_operator(op)()
        mutated = mutate_code(src, operator, occ)
        if mutated is None:
            outcome[job] = "incompetent"
            return False
        (Path(slot) / module).write_text(mutated)
        pid = _fork(slot, test_ids, Path(slot).parent / f"{Path(slot).name}.log")
        busy[pid] = (slot, spec, time.monotonic(), test_ids)
        return True

    def reap(block_timeout):
        for pid, (slot, spec, started, ids) in list(busy.items()):
            done, status = os.waitpid(pid, os.WNOHANG)
            limit = min(timeout, 15 + 4 * sum(dur.get(t, 1.0) for t in ids))
            if not done and time.monotonic() - started > limit:
                try:
                    os.killpg(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                os.waitpid(pid, 0)
                outcome[spec[0]] = "timeout"
            elif done:
                c = os.waitstatus_to_exitcode(status)
                outcome[spec[0]] = "survived" if c == 0 else "killed"
            else:
                continue
            (Path(slot) / module).write_text(src)
            del busy[pid]
            free.append(slot)
        time.sleep(block_timeout)

    while queue or busy:
        while free and queue and not stopped:
            if budget and time.perf_counter() - t_start > budget:
                stopped = True
                break
            spec = queue.pop(0)
            ids = select(spec[3])
            if not ids:
                outcome[spec[0]] = "uncovered"
                continue
            slot = free.pop()
            if not launch(slot, spec, ids):
                free.append(slot)
        if stopped and not busy:
            break
        if not busy and not queue:
            break
        reap(0.02)
    tested = [s for s in chosen if s[0] in outcome]

    # survivors again against the whole test files
    confirmed = False
    if confirm and base_s > confirm:
        log(f"  {module}: survivors not re-run against the whole files (their traced run took {base_s:.0f} s "
            f"> --confirm-max {confirm:g} s)")
    elif confirm:
        confirmed = True
        for spec in tested:
            if outcome[spec[0]] not in ("survived", "uncovered"):
                continue
            slot = slots[0]
            operator = cosmic_ray.plugins.get_operator(spec[1])()
            (Path(slot) / module).write_text(mutate_code(src, operator, spec[2]))
            pid = _fork(slot, list(tests), Path(slot).parent / "confirm.log")
            c = _wait(pid, 3 * base_s + timeout)
            (Path(slot) / module).write_text(src)
            if c is None:
                outcome[spec[0]] = "timeout"
            elif c != 0:
                log(f"    line {spec[3]} {spec[1]} #{spec[2]}: killed by the whole files "
                    f"(not by the tests tracing selected)")
                outcome[spec[0]] = "killed"
    dt = time.perf_counter() - t_start + base_s
    surv = sorted((s[3], s[1].split("/")[-1], s[2], lines[s[3] - 1].strip(), outcome[s[0]])
                  for s in tested if outcome[s[0]] in ("survived", "uncovered"))
    counts = {k: sum(1 for s in tested if outcome[s[0]] == k)
              for k in ("killed", "timeout", "survived", "uncovered", "incompetent")}
    return dict(total=total, figures=figures, n_fig=len(in_fig), n_pool=len(pool), n_chosen=len(chosen),
                tested=len(tested), counts=counts, survivors=surv, seconds=dt, confirmed=confirmed,
                stopped=stopped)


def _doc_survivors(module, log=None):
    """The survivors listed in the module's section of the doc (or in ``log``, the saved
    output of a run of that module): [(line, operator, occurrence, source line)]."""
    if log is not None:
        text = Path(log).read_text()
        head = f"module {module};"
        if head not in text:
            raise SystemExit(f"bench_mutation.py: {log} holds no run of {module}")
        body = text.split(head, 1)[1].split("\nmodule ", 1)[0]
    else:
        text = DOC.read_text() if DOC.exists() else ""
        head = f"## cosmic-ray: {module}\n"
        if head not in text:
            raise SystemExit(f"bench_mutation.py: {DOC} has no section '{head.strip()}'; run the module first")
        body = text.split(head, 1)[1].split("\n## ", 1)[0]
    pat = re.compile(r"^\s+(\d+) (\w+) #(\d+)(?: \[no test executes it\])?: (.*)$")
    return [(int(m[1]), m[2], int(m[3]), m[4].strip()) for m in map(pat.match, body.splitlines()) if m]


def _moved(specs, src_lines, op, txt):
    """(line, occurrence) of a survivor whose line moved (edits above it): the only line of
    the module reading ``txt`` and the only ``op`` mutant on it; None when ambiguous."""
    rows = [i + 1 for i, t in enumerate(src_lines) if t.strip() == txt]
    if len(rows) != 1:
        return None
    occs = [o for (o_op, o), (_, row) in specs.items() if o_op == op and row == rows[0]]
    return (rows[0], occs[0]) if len(occs) == 1 else None


def rerun_survivors(module, tests, slots, *, timeout, lines=None, survivors_log=None, log=print):
    """Re-run the survivors listed in the doc's section of ``module`` (the same mutation
    code, in forked children) against the test files ``tests`` (all of each file, stopping
    at the first failure).  Returns [(line, operator, occurrence, outcome)], outcome
    "killed", "timeout", "survived" or "stale" (the module's line no longer reads as in the
    doc, or the operator has no such occurrence: the mutant cannot be reproduced; a line
    that only moved is followed where its text and operator are unambiguous, see
    :func:`_moved`)."""
    import cosmic_ray.plugins
    from cosmic_ray.mutating import mutate_code

    src = (ROOT / module).read_text()
    src_lines = src.splitlines()
    specs = {(op.split("/")[-1], occ): (op, row) for _, op, occ, row in _enumerate(slots[0], module, timeout)}
    todo = [s for s in _doc_survivors(module, survivors_log) if lines is None or s[0] in lines]
    out, busy, free, queue = [], {}, list(slots), list(todo)
    while queue or busy:
        while free and queue:
            ln, op, occ, txt = queue.pop(0)
            full = specs.get((op, occ))
            if full is None or full[1] != ln or src_lines[ln - 1].strip() != txt:
                moved = _moved(specs, src_lines, op, txt)
                if moved is None:
                    out.append((ln, op, occ, "stale"))
                    continue
                log(f"  {ln} {op} #{occ}: moved to line {moved[0]} #{moved[1]}")
                ln, occ = moved
                full = specs[(op, occ)]
            mutated = mutate_code(src, cosmic_ray.plugins.get_operator(full[0])(), occ)
            slot = free.pop()
            (Path(slot) / module).write_text(mutated)
            pid = _fork(slot, list(tests), Path(slot).parent / f"{Path(slot).name}-rerun.log")
            busy[pid] = (slot, (ln, op, occ), time.monotonic())
        for pid, (slot, key, started) in list(busy.items()):
            done, status = os.waitpid(pid, os.WNOHANG)
            if not done and time.monotonic() - started <= timeout:
                continue
            if not done:
                try:
                    os.killpg(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                os.waitpid(pid, 0)
                how = "timeout"
            else:
                how = "survived" if os.waitstatus_to_exitcode(status) == 0 else "killed"
            (Path(slot) / module).write_text(src)
            del busy[pid]
            free.append(slot)
            out.append(key + (how,))
            log(f"  {key[0]:4d} {key[1]} #{key[2]}: {how}")
        time.sleep(0.02)
    return sorted(out)


def _section(module, tests, r, seed):
    c = r["counts"]
    killed = c["killed"] + c["timeout"]
    surv = c["survived"] + c["uncovered"]
    run = killed + surv
    score = killed / run if run else float("nan")
    figs = ", ".join(f"{n} (lines {a}-{b})" for n, a, b in r["figures"]) or "none"
    if r["tested"] == r["n_pool"]:
        which = f"all {r['n_pool']} mutants outside figure code"
    else:
        which = (f"{r['tested']} of the {r['n_pool']} mutants outside figure code (uniform random sample, "
                 f"seed {seed}{', stopped by the time budget' if r['stopped'] else ''})")
    out = [f"module {module}; tests: {' '.join(tests)}",
           f"{r['total']} mutants; figure code excluded: {figs}: {r['n_fig']} mutants",
           f"{which}; {r['seconds']:.0f} s",
           f"killed {killed} (of them by timeout {c['timeout']}), survived {surv} (of them executed by no test "
           f"{c['uncovered']}), not applicable {c['incompetent']}: score {score:.3f}",
           "survivors " + ("(each confirmed against the whole test files)" if r["confirmed"] else
                           "(against the tests executing the line; not re-run against the whole files)")
           + " (line, operator, occurrence: source line):"]
    out += [f"  {ln:4d} {op} #{occ}{' [no test executes it]' if how == 'uncovered' else ''}: {txt}"
            for ln, op, occ, txt, how in r["survivors"]] or ["  none"]
    return out, score


def _write_section(title, lines):
    """Write a section of the doc from a forked child: the parent must never import granmri
    (the forked test runs would inherit the unmutated modules)."""
    pid = os.fork()
    if pid == 0:
        try:
            sys.path.insert(0, str(ROOT / "benchmarks"))
            sys.path.insert(0, str(ROOT))
            from _doc import write_doc_section
            write_doc_section(DOC, title, lines)
            os._exit(0)
        except BaseException:   # noqa: BLE001
            import traceback
            traceback.print_exc()
            os._exit(1)
    if os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) != 0:
        raise SystemExit(f"bench_mutation.py: could not write {DOC}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help="modules of TARGETS (default: all)")
    ap.add_argument("--max-mutants", type=int, default=0, help="sample at most N mutants per module (0: all)")
    ap.add_argument("--budget", type=float, default=0.0, help="seconds per module; stop sampling after it (0: none)")
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per mutant's test run")
    ap.add_argument("--jobs", type=int, default=2, help="mutants tested at once")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sample")
    ap.add_argument("--confirm-max", type=float, default=40.0,
                    help="re-run survivors against the whole files when their traced run took at most this "
                         "many seconds (0: never)")
    ap.add_argument("--no-doc", action="store_true", help="print only")
    ap.add_argument("--rerun-survivors", action="store_true",
                    help="re-run the survivors listed in each module's section of the doc against --tests "
                         "(default: the module's TARGETS) and print killed / survived per mutant; the doc is "
                         "not written")
    ap.add_argument("--tests", nargs="+", default=None, help="with --rerun-survivors: the test files to run")
    ap.add_argument("--from-log", default=None,
                    help="with --rerun-survivors: take the survivors from this saved output of a run (e.g. one "
                         "made with --no-doc) instead of the doc")
    ap.add_argument("--lines", default=None,
                    help="with --rerun-survivors: only the survivors on these lines (comma-separated)")
    args = ap.parse_args(argv)
    mods = args.modules or list(TARGETS)
    if "granmri" in sys.modules or "model" in sys.modules:
        raise SystemExit("bench_mutation.py: granmri was imported before the forks")
    for m in mods:
        if m not in TARGETS:
            raise SystemExit(f"bench_mutation.py: unknown module {m!r}; expected one of {', '.join(TARGETS)}")
    os.environ.update(MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1", OMP_NUM_THREADS="1",
                      OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1", NUMBA_NUM_THREADS="1", TQDM_DISABLE="1")
    sys.dont_write_bytecode = True
    with tempfile.TemporaryDirectory(prefix="granmri-mut-") as tmp:
        os.environ["NUMBA_CACHE_DIR"] = str(Path(tmp) / "numba_cache")
        slots = []
        for j in range(max(1, args.jobs)):
            s = Path(tmp) / f"repo{j}"
            shutil.copytree(ROOT, s, ignore=shutil.ignore_patterns(".git", ".venv", "out", "__pycache__",
                                                                    ".numba_cache", "*.sqlite"))
            slots.append(s)
        for name in PRELOAD:   # imported once here, inherited by every forked test run
            try:
                __import__(name)
            except Exception:   # noqa: BLE001 - an optional library missing is fine
                pass
        if args.rerun_survivors:
            only = {int(v) for v in args.lines.split(",")} if args.lines else None
            summary = {}
            for m in mods:
                tests = args.tests or [t for t in TARGETS[m] if (ROOT / t).exists()]
                print(f"{m}: survivors of the doc re-run against {' '.join(tests)}", flush=True)
                res = rerun_survivors(m, tests, slots, timeout=args.timeout, lines=only,
                                      survivors_log=args.from_log)
                summary[m] = {k: sum(1 for r in res if r[3] == k) for k in ("killed", "timeout", "survived", "stale")}
                for ln, op, occ, how in res:
                    if how in ("survived", "stale"):
                        print(f"  {how}: {ln} {op} #{occ}", flush=True)
            print(json.dumps({"rerun": summary}))
            return
        scores = {}
        for m in mods:
            r = run_module(m, TARGETS[m], slots, max_mutants=args.max_mutants, budget=args.budget,
                           timeout=args.timeout, seed=args.seed, confirm=args.confirm_max)
            lines, scores[m] = _section(m, [t for t in TARGETS[m] if (ROOT / t).exists()], r, args.seed)
            for ln in lines:
                print(ln, flush=True)
            if not args.no_doc:
                _write_section(f"cosmic-ray: {m}", lines)
    if not args.no_doc:
        print(f"wrote {DOC}")
    print(json.dumps({"scores": scores}))


if __name__ == "__main__":
    main()
