"""A self-contained HTML page: tables, numbers with their uncertainties and figures
embedded as base64 PNG, so the page opens from disk with no server and no other file.

Every number is written by :func:`number` as
``<span class="num" data-key="KEY" data-value="V" data-error="E">V ± E</span>``, where
KEY is the number's dotted path in the report's JSON document (list items by index), so
a reader (or a test) can check the page against ``report.json``.
"""

from __future__ import annotations

import base64
import html
import math

__all__ = ["format_value", "number", "text", "table", "image", "page"]

_STYLE = """
body { font-family: sans-serif; max-width: 1200px; margin: 1.5em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
h3 { font-size: 1.05em; margin-top: 1.2em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: left; vertical-align: top; }
th { background: #f0f0f0; }
.num { font-family: monospace; white-space: nowrap; }
.ok { color: #060; } .bad { color: #a00; font-weight: bold; }
.note { color: #555; font-size: 0.9em; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
pre { background: #f6f6f6; padding: 0.6em; overflow-x: auto; font-size: 0.85em; }
"""


def format_value(value, error=None, *, digits=None):
    """``value ± error`` with the value rounded to the error's second significant digit
    (``1.668 ± 0.012``); an exact value (error 0 or None) with ``digits`` decimals
    (default 4 significant digits); a missing value as ``n/a``."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, bool) or isinstance(value, int):
        return str(value)
    v = float(value)
    e = None if error is None else float(error)
    if e is not None and math.isfinite(e) and e > 0:
        d = max(0, 1 - int(math.floor(math.log10(e)))) if digits is None else digits
        return f"{v:.{d}f} ± {e:.{d}f}"
    if digits is None:
        d = max(0, 3 - int(math.floor(math.log10(abs(v))))) if v != 0 else 2
        d = min(d, 6)
    else:
        d = digits
    return f"{v:.{d}f}"


def _attr(v):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return repr(float(v))


def number(key, value, error=None, *, unit="", digits=None):
    """A number of the page tied to ``key`` in the JSON document (see the module docstring)."""
    shown = format_value(value, error, digits=digits)
    u = f" {html.escape(unit)}" if unit and shown != "n/a" else ""
    err = "" if error is None else f' data-error="{_attr(error)}"'
    return f'<span class="num" data-key="{html.escape(key)}" data-value="{_attr(value)}"{err}>{shown}</span>{u}'


def text(s):
    """Plain text, escaped."""
    return html.escape(str(s))


def table(headers, rows, *, caption=None):
    """A table; cells are HTML already (use :func:`text` and :func:`number`)."""
    out = ["<table>"]
    if caption:
        out.append(f"<caption>{caption}</caption>")
    out.append("<tr>" + "".join(f"<th>{h}</th>" for h in headers) + "</tr>")
    for r in rows:
        out.append("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def image(png, alt):
    """A PNG (bytes) embedded as a data: URI."""
    b64 = base64.b64encode(png).decode("ascii")
    return f'<img src="data:image/png;base64,{b64}" alt="{html.escape(alt)}">'


def page(title, body):
    """The whole page: ``body`` (HTML) under ``title``, with its style inline."""
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n"
            f"<h1>{html.escape(title)}</h1>\n{body}\n</body>\n</html>\n")
