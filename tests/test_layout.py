"""The import graph of the library: one direction, no private names across modules.

Direction (DESIGN section 1): ``granmri`` <- ``model`` <- ``data_synthetic`` <-
``pipelines``: a package may import only the packages to its left.  No library module
imports another module's private name (one starting with ``_``); a private module of a
package (``granmri/tracers/_kernels.py``) may be imported, with its names, by the
modules of that same package only.  Tests may import anything.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ORDER = ["granmri", "model", "data_synthetic", "pipelines"]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _package_of(module: str, path: Path) -> str:
    """The package a module belongs to (itself for an ``__init__``)."""
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def _imports(path: Path, source=None):
    """(line, imported module, imported names) of every import in ``path`` (or in
    ``source``, read as if it were that file)."""
    module = _module_name(path)
    package = _package_of(module, path)
    tree = ast.parse(path.read_text() if source is None else source, filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, []
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            yield node.lineno, target, [a.name for a in node.names]


def _library_files():
    for top in ORDER:
        yield from sorted((ROOT / top).rglob("*.py"))


def _violations(path: Path, source=None):
    module = _module_name(path)
    package = _package_of(module, path)
    top = module.split(".")[0]
    where = f"{path.relative_to(ROOT)}"
    out = []
    for line, target, names in _imports(path, source):
        ttop = target.split(".")[0]
        if ttop in ORDER and ORDER.index(ttop) > ORDER.index(top):
            out.append(f"{where}:{line}: {top} imports {target} against the direction "
                       f"{' <- '.join(ORDER)}")
        if ttop not in ORDER:
            continue
        tparts = target.split(".")
        private_mod = next((i for i, p in enumerate(tparts) if p.startswith("_")), None)
        if private_mod is not None:
            owner = ".".join(tparts[:private_mod])   # the package the private module belongs to
            if owner != package:
                out.append(f"{where}:{line}: imports the private module {target} of another package")
            continue                                 # names of an own private module are fine
        for n in names:
            if n.startswith("_") and not n.startswith("__") and target != package:   # own package's private module
                out.append(f"{where}:{line}: imports the private name {n} from {target}")
    return out


def test_no_private_cross_imports_and_one_direction():
    found = [v for p in _library_files() for v in _violations(p)]
    assert found == []


@pytest.mark.parametrize("source, expected", [
    ("from model.scene import Scene\n", "against the direction"),
    ("from granmri.tracers import _fill_table\n", "private name _fill_table"),
    ("from granmri.io._jcamp import parse\n", "private module granmri.io._jcamp"),
    ("from .io._jcamp import parse\n", "private module granmri.io._jcamp"),
])
def test_the_walker_sees_each_kind_of_violation(source, expected):
    """A planted violation in a granmri module is reported (the check itself can fail)."""
    found = _violations(ROOT / "granmri" / "probe.py", source)
    assert len(found) == 1 and expected in found[0]


def test_own_private_module_is_allowed():
    """A package's module may import its own private kernel module and its names."""
    source = ("from granmri.tracers._kernels import locate_kernel\nfrom ._kernels import _x\n"
              "from granmri.tracers import _kernels as K\n")
    assert _violations(ROOT / "granmri" / "tracers" / "locate.py", source) == []
def test_every_package_lists_its_public_names():
    """Each package ``__init__`` defines ``__all__``, and every listed name exists (a
    top-level package lists its modules)."""
    import importlib
    import importlib.util

    missing = []
    for top in ORDER[:-1]:
        for init in sorted((ROOT / top).rglob("__init__.py")):
            name = _module_name(init)
            mod = importlib.import_module(name)
            if not hasattr(mod, "__all__"):
                missing.append(f"{name}: no __all__")
                continue
            for n in mod.__all__:
                if not hasattr(mod, n) and importlib.util.find_spec(f"{name}.{n}") is None:
                    missing.append(f"{name}: __all__ lists {n!r}, which is neither a name nor a submodule")
    assert missing == []
