"""Shared behaviour of the command-line programs in ``pipelines/``.

A program wraps its ``main`` in :func:`run_cli`: bad input (a missing file, an
invalid scene or field, a bad parameter) prints one line ``prog: error: ...`` to
stderr and exits with status 2; no traceback reaches the user.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

__all__ = ["InputError", "run_cli", "require_positive"]


class InputError(ValueError):
    """Bad input to a pipeline; the message names the file, field or parameter."""


def require_positive(name, value, what="a positive number of mm"):
    """Return ``value`` if it is a finite number > 0, else raise :class:`InputError`
    ``"{name} must be {what}, got {value}"`` (``name`` as the user typed it, ``--res``)."""
    if not (value > 0 and math.isfinite(value)):
        raise InputError(f"{name} must be {what}, got {value}")
    return value


def run_cli(main, argv=None, *, prog=None):
    """Call ``main(argv)`` and turn expected input errors into a one-line message.

    Parameters
    ----------
    main : callable
        ``main(argv) -> int | None``.
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).
    prog : str, optional
        Program name for messages (default: the script's file name).

    Returns
    -------
    int
        The exit status (0 on success, 2 on bad input, 130 on interrupt).
    """
    prog = prog or Path(sys.argv[0]).name
    try:
        rc = main(sys.argv[1:] if argv is None else argv)
        return int(rc or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except (InputError, ValueError, KeyError, OSError, MemoryError, RuntimeError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if isinstance(exc, KeyError):
            msg = f"missing key {msg}"
        print(f"{prog}: error: {msg}", file=sys.stderr)
        return 2
