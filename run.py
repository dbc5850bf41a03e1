#!/usr/bin/env python3
"""Set-up and entry point: ``python3 run.py demo`` or ``python3 run.py test``.

Creates (or reuses) the virtual environment ``.venv`` inside the checkout, installs
the project with the lower-bounded dependencies of ``pyproject.toml`` (reinstalling
only when ``pyproject.toml`` changed), then runs the demo or the test suite.  Needs
only Python 3.11+ and the package registries.
"""

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
PY = VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
STAMP = VENV / ".granmri-installed"


def ensure_env(extras="test"):
    if sys.version_info < (3, 11):
        sys.exit(f"run.py: Python 3.11 or newer is needed, this is {sys.version.split()[0]}")
    if not PY.exists():
        print(f"run.py: creating virtual environment {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    want = hashlib.sha256((ROOT / "pyproject.toml").read_bytes() + extras.encode()).hexdigest()
    if not STAMP.exists() or STAMP.read_text().strip() != want:
        print("run.py: installing granmri and its dependencies into .venv", flush=True)
        subprocess.check_call([str(PY), "-m", "pip", "install", "-q", "--upgrade", "pip"])
        subprocess.check_call([str(PY), "-m", "pip", "install", "-q", "-e", f".[{extras}]"], cwd=ROOT)
        STAMP.write_text(want)


def env():
    e = dict(os.environ)
    e.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))
    e.setdefault("MPLBACKEND", "Agg")
    e["PYTHONPATH"] = str(ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


def main(argv):
    if not argv or argv[0] not in ("demo", "test", "bench", "python"):
        print("usage: python3 run.py demo [demo options] | test [pytest options] | "
              "bench [benchmark script] | python [args]")
        return 2
    cmd, rest = argv[0], argv[1:]
    if cmd == "bench" and not rest:
        names = " ".join(sorted(p.name for p in (ROOT / "benchmarks").glob("bench_*.py")))
        print(f"run.py: error: bench needs a benchmark script, one of benchmarks/: {names}", file=sys.stderr)
        return 2
    ensure_env("test,bench" if cmd == "bench" else "test")
    if cmd == "demo":
        args = [str(PY), str(ROOT / "pipelines" / "demo.py"), *rest]
    elif cmd == "test":
        # the test files run in parallel, one worker per core (at most 4), each file in one
        # worker (module-scoped fixtures are built once); ``-n 0`` runs them in this process
        par = [] if any(a == "-n" or a.startswith(("-n=", "--numprocesses")) for a in rest) else \
            ["-n", str(max(1, min(4, os.cpu_count() or 1))), "--dist", "loadfile"]
        args = [str(PY), "-m", "pytest", "-q", *par, *rest]
    elif cmd == "bench":
        args = [str(PY), *rest]
    else:
        args = [str(PY), *rest]
    return subprocess.call(args, cwd=ROOT, env=env())


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
