"""The README's Python quick start runs as written and prints what the README says."""

import re

import pandas as pd

from tests.pipelines.programs import ROOT


def quick_start_code():
    text = (ROOT / "README.md").read_text()
    sec = text[text.index("## Python quick start"):]
    m = re.search(r"```python\n(.*?)```", sec, re.S)
    assert m, "no python block in the quick start"
    claim = re.search(r"It prints `(.*?)`", sec).group(1)
    return m.group(1), claim


def test_quick_start_runs_and_prints_the_claimed_numbers(tmp_path, monkeypatch, capsys):
    """Catches a quick start that no longer runs (a renamed function, a changed
    argument) and numbers in the README that the code does not give."""
    code, claim = quick_start_code()
    (tmp_path / "data_synthetic").symlink_to(ROOT / "data_synthetic")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md quick start", "exec"), {})
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-1] == claim
    tab = pd.read_csv(tmp_path / "field.csv")
    assert list(tab.columns) == ["y", "z", "D", "D_sem", "count"]
    assert int(tab["D"].notna().sum()) == int(re.search(r"over (\d+) cells", claim).group(1))
    assert tab["D"].min() > -0.1 and tab["D"].max() < 1.1
