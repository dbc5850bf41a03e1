"""Shared by the benchmarks that write their printout into a section of docs/*.md."""

from __future__ import annotations

import builtins
from datetime import datetime, timezone
from pathlib import Path

from granmri.report import write_text


def recorder(lines):
    """A ``print`` that also appends each printed line to ``lines``."""

    def _print(*a, **k):
        lines.append(" ".join(str(x) for x in a))
        k.setdefault("flush", True)  # a long benchmark's lines appear as they are made
        builtins.print(*a, **k)

    return _print


def write_doc_section(path, title, lines, *, verbatim=False):
    """Replace (or append) the section ``## title`` of the markdown file ``path`` with
    ``lines``, headed by the time they were written (atomic write); the lines are
    indented as a code block unless ``verbatim`` (markdown tables stay tables)."""
    path = Path(path)
    text = path.read_text() if path.exists() else ""
    head = f"## {title}"
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    body = head + f"\n\nWritten {when}.\n\n" + "\n".join(ln if verbatim else f"    {ln}" for ln in lines) + "\n"
    if head in text:
        a = text.index(head)
        b = text.find("\n## ", a + len(head))
        text = text[:a] + body + ("" if b < 0 else "\n" + text[b + 1:])   # keep the blank line before the next section
    else:
        text = text.rstrip("\n") + "\n\n" + body
    write_text(path, text)
