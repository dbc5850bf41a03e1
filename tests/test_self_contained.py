"""The repository is self-contained: no code or test reads files outside the checkout."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_no_paths_outside_checkout():
    pat = re.compile(r"\.\./shared|/work/shared|\.\./\.library")
    offenders = []
    for sub in ("granmri", "model", "data_synthetic", "pipelines", "tests", "benchmarks"):
        for p in (ROOT / sub).rglob("*.py"):
            if p.resolve() == Path(__file__).resolve():
                continue
            if pat.search(p.read_text(errors="ignore")):
                offenders.append(str(p.relative_to(ROOT)))
    assert offenders == []


def test_run_py_and_ci_agree():
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci == "python3 run.py test"
    assert ci in (ROOT / "README.md").read_text()
