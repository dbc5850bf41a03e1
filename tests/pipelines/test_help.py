"""``--help`` of every program: says what the program does, explains every option and
names every default (simulate.py's --method, --seed, --target-sem, --workers and
--checkpoint had no help; --mesh-policy and --grid no default)."""

import argparse
import importlib
import sys

import pytest

from tests.pipelines.programs import ROOT

PROGRAMS = ["simulate", "make_synthetic", "analyze_mri", "analyze_excavation", "fit_report", "fit_series", "demo"]


class Captured(Exception):
    pass


def parser_of(name, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "pipelines"))
    mod = importlib.import_module(name)

    def grab(self, args=None, namespace=None):
        raise Captured(self)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", grab)
    with pytest.raises(Captured) as exc:
        (getattr(mod, "parse", None) or mod.main)(["x"])
    return exc.value.args[0]


@pytest.mark.parametrize("name", PROGRAMS)
def test_help_teaches(name, monkeypatch):
    ap = parser_of(name, monkeypatch)
    assert ap.description and len(ap.description.split()) >= 12, "the help must say what the program does"
    for a in ap._actions:
        if isinstance(a, argparse._HelpAction):
            continue
        opt = a.option_strings[0] if a.option_strings else a.dest
        assert a.help and len(a.help.split()) >= 2, f"{name} {opt}: no help"
        if a.option_strings and not a.required and a.default not in (None, False) and a.nargs != 0:
            assert "default" in a.help, f"{name} {opt}: default {a.default!r} not named"
    if name in ("simulate", "make_synthetic"):
        assert "closed_h10" in ap.epilog and "open_y066" in ap.epilog  # the shipped scenes are listed
    if name == "analyze_excavation":
        assert "S_mm" in ap.description and "strictly decreasing" in ap.description
    sys.modules.pop(name, None)
