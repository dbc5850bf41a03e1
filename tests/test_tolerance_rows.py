"""Each statistical bar is written twice: in its test and in its Row of
benchmarks/bench_test_tolerances.py (which measures it over seeds and writes
docs/test-tolerances.md).  This checks that the two still agree: for every Row that names a
test and a bar, the test's code still holds the bar's number.

What "holds" means (conservative: a bar counts as found only in code, never in a comment or
docstring):

- the numbers are the numeric literals (a unary minus included) of the test function and of
  everything in its file it reaches by name: module constants, helper functions, fixtures of
  the file, transitively (so a bar kept in ``RMS_BAR = {...}`` or in a measurement helper
  counts);
- a bar is found if it is one of those numbers (to 1e-9 relative); a range row needs both
  ends; a two-sided row (``|v - e| < b``) also matches ``e - b < v < e + b`` written out;
- a count's bar is a half-integer or a 4-sigma bound between integers (``<= 7`` for the
  bound 7.48; ``>= 3`` for 2.5): above 1 it is found as ``<= floor(b)`` (upper) or
  ``>= ceil(b)`` (lower) in a comparison of the test's code, an upper 0.5 (none) as
  ``<= 0`` or ``== 0``, a lower 0.5 (at least one) as ``>= 1`` or ``> 0``, and a two-sided
  0.5 about a whole number ``e`` (an exact count) as ``== e``;
- the bars the test computes rather than writes (an analytic bound, a bar from the mesh
  spacing, a boolean) are listed in ``COMPUTED`` with the test's expression, which must
  still be in its code.

What it cannot see: a bar changed on one side while the old number still appears elsewhere
in the test's reachable code (for small round bars such as 0.5 or 1 that is likely), and a
test that compares with a number from another module.  Rows whose ``test`` is ``-`` and
``info`` rows (no bar) are not checked.  Measured 2026-12-20 (helper mend): each of the 384
checked bars outside ``COMPUTED`` changed alone by +10 % is reported for 360 of them; of the
24 others 15 are counts whose whole-number test stays the same (1.5 -> 1.65 is still
``<= 1``), 9 a number the test's code holds elsewhere (the pull bars 5 -> 5.5, for one).

A third test checks the doc's table against the Rows: one line per Row, with its test and
bar (a Row renamed leaves its old line behind under ``--only``).
"""

from __future__ import annotations

import ast
import importlib.util
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Rows whose bar the test computes: row name -> (expression in the test's code, why it is
#: the row's bar).  The expression is matched with whitespace removed.
COMPUTED = {
    "D_sem of correlated links (800 cells x 6 tracers x 12 links): var(D) / mean(D_sem^2)":
        ("4 * np.sqrt(2 / (N - 1) + 2 / ((G - 1) * N))", "4 sigma of the chi-square spread, N = 800, G = 6"),
    **{f"closed series (n = 100, scale 4): escaping fraction at h = {h} mm":
       (f"0.5 {sign} err", f"err = 3 * np.sqrt(0.25 / n), n = 100: 0.5 {sign} 0.15")
       for h, sign in ((5, "+"), (8, "+"), (10, "+"), (14, "-"))},
    "friction ratio 20: smallest band end y (mm)":
        ('26.6 - 4.0 * sc.material("corundum").a', "four corundum mesh spacings of 0.0363 mm: 26.4548"),
    "empty cell: measured / requested noise sigma - 1 (the test's bar: 4 / (2 sqrt(8416)))":
        ("4 / (2 * np.sqrt(n_px))", "n_px = 8416: 0.0218"),
    "check_motion (step 6 mm, 0.45 mm across): +x found": ('mc.direction == "+x"', "a boolean: found (1) > 0.5"),
    **{f"check_motion along {d}: direction found": ("mc.direction == seen", "a boolean: found (1) > 0.5")
       for d in ("-x", "-y", "+y")},
    "coarse surrogate fit: bounded": ("assert cold.bounded", "a boolean: bounded (1) > 0.5"),
    # (until 2026-12-20 found only by chance: the width pulls' bar was 0.73 too)
    "tracer zone fit of a known erf: mean of 30 centre pulls":
        ("abs(np.mean(pc)) < 4 / np.sqrt(30)", "4 / sqrt(30) of unit pulls: 0.7303"),
    "excavation photos, a marker hidden: markers 0, 2-5 found":
        ("markers_found == (0, 2, 3, 4, 5)", "a boolean: found (1) > 0.5"),
    "seeds in the lowest slab (no bottom): bias - the bias with bottom 0 (mm)":
        ("bias0 < bias - 0.02", "bias0 - bias < -0.02 written out"),
    "seeds in the lowest slab (bottom 0): lowest height - 0.65 x 0.75 / 2 (mm)":
        ("lowest >= 0.5 * 0.65 * 0.75 - 1e-9", "lowest - 0.65 x 0.75 / 2 > -1e-9 written out"),
    **{f"spot family {f} at SNR 10: false detections (of 200)":
       ('e["false"] <= max(1, 0.01 * e["n"])', "a count: at most 1 % of the 200 spots, 2 (< 2.5)")
       for f in ("gauss1", "gauss3", "disc3", "disc15", "ellipse", "ellipse_bg_invert")},
}


def _bench():
    """benchmarks/bench_test_tolerances.py as a module (it measures nothing when imported)."""
    spec = importlib.util.spec_from_file_location("bench_test_tolerances_rows",
                                                  ROOT / "benchmarks" / "bench_test_tolerances.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod   # its dataclasses need their module
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.modules.pop(spec.name, None)
    return mod


def _rows():
    return _bench().ROWS


def _number(node):
    """The value of a numeric literal (``-x`` included), else None."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = _number(node.operand)
        return None if v is None else (-v if isinstance(node.op, ast.USub) else v)
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return float(node.value)
    return None


_FLIP = {ast.Lt: ast.Gt, ast.Gt: ast.Lt, ast.LtE: ast.GtE, ast.GtE: ast.LtE, ast.Eq: ast.Eq}


@dataclass(frozen=True)
class _TestCode:
    """What a test function and everything of its file it reaches by name hold: the numeric
    literals, the (comparison, number) pairs, the source text without whitespace."""

    numbers: tuple
    compares: frozenset
    text: str

    def has(self, value):
        return any(math.isclose(x, value, rel_tol=1e-9, abs_tol=1e-12) for x in self.numbers)

    def compares_with(self, op, value):
        return any(o is op and math.isclose(v, value, rel_tol=1e-9, abs_tol=1e-12) for o, v in self.compares)


def _module_defs(path):
    """(source lines, name -> top-level node) of a test file: its functions, classes and
    assigned names."""
    src = path.read_text()
    defs = {}
    for node in ast.parse(src).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            defs[node.name] = node
        elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            for tg in (node.targets if isinstance(node, ast.Assign) else [node.target]):
                for n in ast.walk(tg):
                    if isinstance(n, ast.Name):
                        defs.setdefault(n.id, node)
    return src.splitlines(), defs


def _test_code(lines, defs, name):
    """The :class:`_TestCode` of test ``name`` (``func`` or ``Class::method``), None if the
    file has no such test."""
    node, scope = None, defs
    for part in name.split("::"):
        node = scope.get(part)
        if node is None:
            return None
        scope = {n.name: n for n in getattr(node, "body", []) if isinstance(n, ast.FunctionDef)}
    numbers, compares, texts = [], set(), []
    seen, todo = set(), [node]
    while todo:
        n = todo.pop()
        if id(n) in seen:
            continue
        seen.add(id(n))
        texts += lines[n.lineno - 1:n.end_lineno]
        names = [a.arg for a in getattr(getattr(n, "args", None), "args", [])]   # the file's fixtures
        for sub in ast.walk(n):
            v = _number(sub)
            if v is not None:
                numbers.append(v)
            if isinstance(sub, ast.Name):
                names.append(sub.id)
            if isinstance(sub, ast.Compare):
                operands = [sub.left, *sub.comparators]
                for op, left, right in zip(sub.ops, operands, operands[1:]):
                    if type(op) in _FLIP:
                        if _number(right) is not None:
                            compares.add((type(op), _number(right)))
                        if _number(left) is not None:
                            compares.add((_FLIP[type(op)], _number(left)))
        todo += [defs[k] for k in names if k in defs]
    return _TestCode(tuple(numbers), frozenset(compares), re.sub(r"\s+", "", "".join(texts)))


def _count_bar(row, code):
    """The bar of a count written with whole numbers (see the module's docstring)."""
    b = row.bar
    if float(b).is_integer():
        return False
    if b == 0.5 and row.kind == "upper":   # none
        return code.compares_with(ast.LtE, 0) or code.compares_with(ast.Eq, 0)
    if b == 0.5 and row.kind == "lower":   # at least one
        return code.compares_with(ast.GtE, 1) or code.compares_with(ast.Gt, 0)
    if b > 1 and row.kind == "upper":
        return code.compares_with(ast.LtE, math.floor(b))
    if b > 1 and row.kind == "lower":
        return code.compares_with(ast.GtE, math.ceil(b))
    if row.kind == "abs" and b == 0.5 and float(row.expected).is_integer():
        return code.compares_with(ast.Eq, row.expected)
    return False


def mismatches(rows=None):
    """(row name, test, what is wrong) for every checked row whose bar its test no longer
    holds, and the number of rows checked."""
    rows = _rows() if rows is None else rows
    bad, checked, files, codes = [], 0, {}, {}
    for row in rows:
        if row.kind == "info" or row.test.strip() in ("", "-"):
            continue
        path, _, name = row.test.partition("::")
        name = re.sub(r"\[.*\]$", "", name)
        if not (ROOT / path).is_file():
            bad.append((row.name, row.test, f"no file {path}"))
            continue
        if path not in files:
            files[path] = _module_defs(ROOT / path)
        if (path, name) not in codes:
            codes[path, name] = _test_code(*files[path], name)
        code = codes[path, name]
        if code is None:
            bad.append((row.name, row.test, f"no test {name} in {path}"))
            continue
        checked += 1
        if row.name in COMPUTED:
            expr = COMPUTED[row.name][0]
            if re.sub(r"\s+", "", expr) not in code.text:
                bad.append((row.name, row.test, f"its computed bar {expr!r} is no longer in the test"))
            continue
        wanted = [row.bar, row.hi] if row.kind == "range" else [row.bar]
        if all(code.has(v) for v in wanted):
            continue
        if row.kind == "abs" and code.has(row.expected - row.bar) and code.has(row.expected + row.bar):
            continue
        if _count_bar(row, code):
            continue
        shown = f"{row.bar:.6g} .. {row.hi:.6g}" if row.kind == "range" else f"{row.kind} {row.bar:.6g}"
        bad.append((row.name, row.test, f"the row's bar ({shown}) is not in the test's code"))
    return bad, checked


@pytest.fixture(scope="module")
def bench():
    return _bench()


@pytest.fixture(scope="module")
def rows(bench):
    return bench.ROWS


def test_every_row_bar_is_the_tests_bar(rows):
    bad, checked = mismatches(rows)
    assert checked > 350   # every row naming a test but the info rows (405 on 2026-12-20)
    assert not set(COMPUTED) - {r.name for r in rows}, "COMPUTED names a row that is gone"
    assert not bad, "\n".join(f"{n} [{t}]: {why}" for n, t, why in bad)


def test_the_checker_sees_a_bar_changed_on_one_side(rows):
    """A row whose bar no longer appears in its test, a test that is gone, and a computed
    bar whose expression is gone are each reported; the row's own bar is found."""
    import dataclasses

    rows = {r.name: r for r in rows}
    row = rows["transient render: mean centre shift (mm, 4 mm true)"]          # |shift - 4| < 0.38
    assert mismatches([row])[0] == []
    moved = dataclasses.replace(row, bar=0.39)
    gone = dataclasses.replace(row, test=row.test + "_renamed")
    assert [why for *_, why in mismatches([moved, gone])[0]] == [
        "the row's bar (abs 0.39) is not in the test's code",
        f"no test {gone.test.partition('::')[2]} in {gone.test.partition('::')[0]}"]
    count = rows["blank slice (128 x 128 Rician noise, sigma 0.1): detections"]   # the test: <= 7
    assert mismatches([count])[0] == [] and mismatches([dataclasses.replace(count, bar=8.48)])[0]
    computed = rows["friction ratio 20: smallest band end y (mm)"]
    assert mismatches([dataclasses.replace(computed, name="not in COMPUTED")])[0]
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(COMPUTED, computed.name, ("26.6 - 5.0 * sc.material('corundum').a", "a changed bar"))
        assert mismatches([computed])[0]


def test_the_docs_table_is_the_rows(bench):
    """docs/test-tolerances.md's table holds one line per Row, with the Row's test and bar:
    a bar changed in the Row but not re-measured, or a renamed Row whose old line
    ``--only`` left behind (it adds the new name and keeps the old), is reported."""
    lines = (ROOT / "docs" / "test-tolerances.md").read_text().split("\n")
    end = lines.index(bench.INVENTORY)
    table = {}
    for ln in lines[:end]:
        cells = ln.split(" | ")
        if ln.startswith("| ") and len(cells) >= 9 and cells[0] != "| row":
            table[bench.doc_row_name(cells[0][2:])] = cells
    wrong = []
    for row in bench.ROWS:
        cells = table.pop(row.name, None)
        if cells is None:
            wrong.append(f"{row.name}: not in the doc (run the benchmark with --only {row.measurement})")
        elif (cells[1], cells[6]) != (f"`{row.test}`", bench.bar_text(row)):
            wrong.append(f"{row.name}: the doc says {cells[1]} {cells[6]!r}, the Row `{row.test}` "
                         f"{bench.bar_text(row)!r}")
    wrong += [f"{name}: in the doc, but no Row has that name (renamed?)" for name in table]
    assert not wrong, "\n".join(wrong)
