"""A JCAMP-DX parameter-file parser and writer for Bruker ParaVision files
(``visu_pars``, ``acqp``, ``method``, ``reco``); used by :mod:`granmri.io.paravision`.

Supported syntax:

* records ``##KEY=value`` (header) and ``##$KEY=value`` (parameters); a value runs
  over the following lines until the next ``##`` record; ``##END=`` ends the file;
* comment lines starting with ``$$`` (ignored);
* arrays: ``##$KEY=( d1, d2, ... )`` on the record line, the values on the
  following lines (numbers, enumeration words, ``<strings>``, or structures);
* strings in ``<angle brackets>`` (a ``( n )`` char array holding one string is
  returned as that string);
* run lengths ``@N*(v)`` (N copies of v) inside numeric arrays;
* structures in parentheses, nested: ``(5, <FG_SLICE>, <>, 0, 2)`` -> a tuple.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

__all__ = ["JcampError", "parse_jcamp", "read_jcamp", "format_jcamp", "write_jcamp"]

_DIMS = re.compile(r"^\(\s*(\d+(?:\s*,\s*\d+)*)\s*\)$")
_NUM = re.compile(r"^[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$")
_INT = re.compile(r"^[+-]?\d+$")
_RUN = re.compile(r"@(\d+)\*\(([^()]*)\)")


class JcampError(ValueError):
    """A malformed JCAMP-DX parameter file; the message names the file and key."""


def _number(tok):
    if _INT.match(tok):
        return int(tok)
    return float(tok)


def _tokenize(text, where):
    """Split a value text into tokens: '<string>', '(', ')', ',', words."""
    toks = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c.isspace():
            i += 1
        elif c == "<":
            j = text.find(">", i + 1)
            if j < 0:
                raise JcampError(f"{where}: unterminated <string>")
            toks.append(("str", text[i + 1 : j]))
            i = j + 1
        elif c in "(),":
            toks.append((c, c))
            i += 1
        else:
            j = i
            while j < n and not text[j].isspace() and text[j] not in "(),<":
                j += 1
            toks.append(("word", text[i:j]))
            i = j
    return toks


def _atom(tok):
    kind, v = tok
    if kind == "str":
        return v
    return _number(v) if _NUM.match(v) else v


def _parse_structs(toks, where):
    """Parse a sequence of parenthesised structures (possibly nested)."""
    pos = 0

    def parse_group():
        nonlocal pos
        assert toks[pos][0] == "("
        pos += 1
        items, cur = [], []
        while True:
            if pos >= len(toks):
                raise JcampError(f"{where}: unbalanced parentheses")
            kind = toks[pos][0]
            if kind == "(":
                cur.append(parse_group())
            elif kind == ")":
                pos += 1
                if cur or items:
                    items.append(cur[0] if len(cur) == 1 else tuple(cur))
                return tuple(items)
            elif kind == ",":
                pos += 1
                items.append(cur[0] if len(cur) == 1 else tuple(cur) if cur else "")
                cur = []
            else:
                cur.append(_atom(toks[pos]))
                pos += 1

    out = []
    while pos < len(toks):
        if toks[pos][0] != "(":
            out.append(_atom(toks[pos]))
            pos += 1
        else:
            out.append(parse_group())
    return out


def _parse_value(first, rest, where):
    """Parse one record's value: ``first`` = text on the record line, ``rest`` = following lines."""
    first = first.strip()
    m = _DIMS.match(first)
    if m:
        dims = tuple(int(d) for d in m.group(1).split(","))
        body = " ".join(rest).strip()
        return _parse_array(dims, body, where)
    body = " ".join([first] + list(rest)).strip()
    if body == "":
        return ""
    if body.startswith("("):
        vals = _parse_structs(_tokenize(body, where), where)
        return vals[0] if len(vals) == 1 else vals
    if body.startswith("<") and body.endswith(">") and body.count("<") == 1:
        return body[1:-1]
    toks = body.split()
    if len(toks) == 1:
        return _number(toks[0]) if _NUM.match(toks[0]) else toks[0]
    return body


def _parse_array(dims, body, where):
    if body == "":
        return np.zeros(dims) if np.prod(dims) == 0 else []
    if body.startswith("<"):
        strs = [v for k, v in _tokenize(body, where) if k == "str"]
        if len(strs) == 1 and len(dims) == 1:
            return strs[0]  # a char array holding one string
        if len(dims) > 1 and int(np.prod(dims[:-1])) == len(strs):
            return np.array(strs, dtype=object).reshape(dims[:-1]).tolist()
        return strs
    if body.startswith("("):
        vals = _parse_structs(_tokenize(body, where), where)
        if len(vals) != int(np.prod(dims)):
            raise JcampError(f"{where}: {len(vals)} structures, expected {int(np.prod(dims))} for dims {dims}")
        return vals
    body = _RUN.sub(lambda m: " ".join([m.group(2).strip()] * int(m.group(1))), body)
    toks = body.split()
    n = int(np.prod(dims))
    if len(toks) != n:
        raise JcampError(f"{where}: {len(toks)} values, expected {n} for dims {dims}")
    if all(_NUM.match(t) for t in toks):
        if all(_INT.match(t) for t in toks):
            arr = np.array([int(t) for t in toks], dtype=np.int64)
        else:
            arr = np.array([float(t) for t in toks], dtype=float)
        return arr.reshape(dims)
    return np.array(toks, dtype=object).reshape(dims).tolist()


def parse_jcamp(text, *, name="<jcamp>"):
    """Parse JCAMP-DX parameter text into a dict.

    Parameters
    ----------
    text : str
    name : str
        File name for messages.

    Returns
    -------
    dict
        ``KEY -> value`` for ``##$KEY`` parameters and ``##KEY`` header records
        (``TITLE``, ``JCAMPDX``, ...).  Values: int, float, str (enumerations and
        strings), numpy arrays (numeric arrays, shaped by their dims), lists (string
        or enumeration arrays, structures as tuples).
    """
    out = {}
    key, first, rest, line0 = None, None, [], 0

    def flush():
        if key is not None:
            out[key] = _parse_value(first, rest, f"{name}: {key} (line {line0})")

    for ln, line in enumerate(text.splitlines(), 1):
        if line.startswith("$$"):
            continue
        if line.startswith("##"):
            flush()
            head, eq, val = line[2:].partition("=")
            if not eq:
                raise JcampError(f"{name}: line {ln}: record without '=': {line[:60]!r}")
            key = head[1:] if head.startswith("$") else head
            key = key.strip()
            if key == "END":
                key = None
                break
            first, rest, line0 = val, [], ln
        elif key is not None:
            rest.append(line)
        elif line.strip():
            raise JcampError(f"{name}: line {ln}: text before the first ## record")
    flush()  # the last record of a file without ##END= (after ##END= there is none)
    return out


def read_jcamp(path):
    """Read a JCAMP-DX parameter file (see :func:`parse_jcamp`)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: missing")
    return parse_jcamp(p.read_text(encoding="latin-1"), name=str(p))


def _fmt_atom(v):
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return "Yes" if v else "No"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return repr(float(v))


def _wrap(tokens, width=72):
    lines, cur = [], ""
    for t in tokens:
        if cur and len(cur) + 1 + len(t) > width:
            lines.append(cur)
            cur = t
        else:
            cur = f"{cur} {t}" if cur else t
    if cur:
        lines.append(cur)
    return lines


def _fmt_struct(v):
    if isinstance(v, tuple):
        return "(" + ", ".join(_fmt_struct(x) for x in v) + ")"
    if isinstance(v, str):
        return f"<{v}>"
    return _fmt_atom(v)


def format_jcamp(params, *, title="Parameter List", strings=()):
    """Format a dict as JCAMP-DX parameter text that :func:`parse_jcamp` reads back.

    Values: numbers and enumeration words (str) as scalars; keys listed in
    ``strings`` as ``( 65 ) <text>``; numpy arrays / lists of numbers with
    their dims; lists of tuples as structures.
    """
    lines = [f"##TITLE={title}", "##JCAMPDX=4.24", "##DATATYPE=Parameter Values", "##ORIGIN=granmri"]
    for k, v in params.items():
        if k in strings:
            lines += [f"##${k}=( {max(65, len(v) + 1)} )", f"<{v}>"]
        elif isinstance(v, np.ndarray) or (isinstance(v, list) and v and not isinstance(v[0], tuple)):
            a = np.asarray(v)
            dims = ", ".join(str(d) for d in a.shape)
            lines.append(f"##${k}=( {dims} )")
            if a.dtype.kind in "OU":
                lines += _wrap([f"<{x}>" if " " in str(x) or not str(x) else str(x) for x in a.ravel()])
            else:
                lines += _wrap([_fmt_atom(x) for x in a.ravel()])
        elif isinstance(v, list):
            lines.append(f"##${k}=( {len(v)} )")
            lines += _wrap([_fmt_struct(x) for x in v])
        else:
            lines.append(f"##${k}={_fmt_atom(v)}")
    lines.append("##END=")
    return "\n".join(lines) + "\n"


def write_jcamp(path, params, *, title="Parameter List", strings=()):
    """Write :func:`format_jcamp` text to ``path`` (plain write; callers handle atomicity)."""
    Path(path).write_text(format_jcamp(params, title=title, strings=strings), encoding="latin-1")
