"""Checking every figure a program writes: a fixture that runs
:func:`granmri.report.figure_problems` on each figure as it is saved."""

import contextlib
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402

from granmri.report import figure_problems  # noqa: E402


def figure_name(fname):
    """``field.png`` for the temporary name ``.field.png.abc123.tmp`` the atomic writer uses."""
    if not isinstance(fname, (str, Path)):
        return "preview.png"  # a figure rendered into a buffer (the synthetic datasets' previews)
    name = Path(str(fname)).name
    m = re.fullmatch(r"\.(.+)\.[^.]+\.tmp", name)
    return m.group(1) if m else name


@contextlib.contextmanager
def checked_figures(monkeypatch):
    """Within the block every ``Figure.savefig`` first records ``figure_problems`` of the
    figure; yields the dict {figure file name: list of problems}."""
    found = {}
    orig = Figure.savefig

    def savefig(self, fname, *a, **k):
        found[figure_name(fname)] = figure_problems(self)
        return orig(self, fname, *a, **k)

    monkeypatch.setattr(Figure, "savefig", savefig)
    yield found
    monkeypatch.setattr(Figure, "savefig", orig)
