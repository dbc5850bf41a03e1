"""Shared behaviour of the command-line programs in ``pipelines/``.

A program wraps its ``main`` in :func:`run_cli`:

- bad input (a missing file, an invalid scene or field, a bad parameter) prints one line
  ``prog: error: ...`` to stderr and exits with status 2; no traceback reaches the user;
- Ctrl-C (SIGINT) prints one line ``prog: interrupted`` and exits with status 130, also
  when the interrupt arrives inside a numba kernel (numba then raises a ``SystemError``
  whose cause is the ``KeyboardInterrupt``) or while worker threads run;
- the output folder (``-o``) is checked before any work by :func:`check_output` and
  written through :func:`output_folder`: everything goes into a temporary folder beside
  the target, renamed into place at the end, so a failed or interrupted run leaves the
  previous output or none.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import shlex
import shutil
import signal
import sys
import threading
from pathlib import Path

__all__ = ["InputError", "run_cli", "require_positive", "require_int", "check_output", "output_folder",
           "is_interrupt", "command_line", "help_text", "MARKER"]

#: The file every program writes into its output folder (program and arguments); an
#: existing folder is replaced only if it holds this file or is empty.
MARKER = ".granmri-output"


class InputError(ValueError):
    """Bad input to a pipeline; the message names the file, field or parameter."""


def require_positive(name, value, what="a positive number of mm"):
    """Return ``value`` if it is a finite number > 0, else raise :class:`InputError`
    ``"{name} must be {what}, got {value}"`` (``name`` as the user typed it, ``--res``)."""
    if not (value > 0 and math.isfinite(value)):
        raise InputError(f"{name} must be {what}, got {value}")
    return value


def require_int(name, value, minimum=1, what=None):
    """Return ``value`` if it is an integer >= ``minimum``, else raise :class:`InputError`
    ``"{name} must be {what}, got {value}"`` (default ``what``: ``an integer >= minimum``)."""
    if value is not None and (int(value) != value or value < minimum):
        raise InputError(f"{name} must be {what or f'an integer >= {minimum}'}, got {value}")
    return value


def is_interrupt(exc) -> bool:
    """True if ``exc`` is a ``KeyboardInterrupt`` or has one in its ``__cause__`` /
    ``__context__`` chain (numba reports an interrupt inside a kernel as
    ``SystemError: CPUDispatcher(...) returned a result with an exception set``)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def check_output(path, *, inputs=(), option="-o"):
    """Check the output folder before any work and return it as a :class:`Path`.

    Parameters
    ----------
    path : str or Path
        The output folder the user named. It may not exist yet (it is created), or be a
        folder written by a granmri program before (it holds :data:`MARKER`, or, from
        an older version, one of the programs' summary files) or an empty folder;
        those are replaced at the end of a successful run.
    inputs : sequence of str or Path
        Input files and folders of the run; none may lie inside the output folder (it
        is replaced, and inputs are never modified).
    option : str
        The option's name for messages.

    Raises
    ------
    InputError
        ``path`` is a file, its parent is a file, it is a folder with other content, or
        it holds an input.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{option} {p}: is a file; expected an output folder (new, or one written before)")
    for parent in p.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{option} {p}: {parent} is a file, not a folder")
            break
    if p.is_dir() and any(p.iterdir()) and not _written_by_granmri(p):
        raise InputError(f"{option} {p}: the folder exists and was not written by a granmri program; "
                         "name a new folder (it is replaced as a whole)")
    out = p.resolve()
    for q in inputs:
        if q is None:
            continue
        qr = Path(q).resolve()
        if qr == out or out in qr.parents:
            raise InputError(f"{option} {p}: holds the input {q}; the output folder is replaced as a whole, "
                             "name another one")
    return p


#: Files by which an output folder of an older version (before :data:`MARKER`) is known.
_OUTPUT_FILES = ("summary.json", "band.json", "report.json", "field.nc", "experiment.toml", "layers.csv",
                 "critical.md", "mri", "narrow_band")


def _written_by_granmri(p):
    return (p / MARKER).is_file() or any((p / n).exists() for n in _OUTPUT_FILES)


@contextlib.contextmanager
def output_folder(path, *, inputs=(), option="-o", note=""):
    """Stage a program's output folder: yield a temporary folder beside ``path``, rename
    it to ``path`` when the block ends without an exception, remove it otherwise.

    ``path`` is checked with :func:`check_output` first.  An existing output folder is
    swapped out only after the new one is complete.  ``note`` (the command line) is
    written into the folder's :data:`MARKER` file.

    Yields
    ------
    pathlib.Path
        The temporary folder to write into.
    """
    from granmri.report import staged_dir

    p = check_output(path, inputs=inputs, option=option)
    with staged_dir(p) as tmp:
        _STAGED.add(str(tmp))
        try:
            (tmp / MARKER).write_text((note or "granmri output") + "\n")
            yield tmp
        finally:
            _STAGED.discard(str(tmp))


# The temporary output folders this process is writing (output_folder), removed by the
# SIGINT handler of run_cli before the process ends; the one piece of process state here,
# as a signal handler has no other way to find them.
_STAGED: set = set()


def _sigint_handler(prog):
    """A SIGINT handler for a program's process: remove the temporary output folders,
    print one line and end the process with status 130 at once.

    Raising ``KeyboardInterrupt`` instead is not safe here: inside a numba kernel it
    comes back as a ``SystemError`` (or worse), and worker threads (numba's, a thread
    pool's) would keep the process alive until they finish.
    """
    def handler(signum, frame):
        for d in list(_STAGED):
            shutil.rmtree(d, ignore_errors=True)
        with contextlib.suppress(OSError):
            os.write(2, f"\n{prog}: interrupted\n".encode())
        os._exit(130)

    return handler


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

    Notes
    -----
    Run as the program itself (``sys.argv[0]`` is ``prog``), a SIGINT handler is
    installed that removes the temporary output folders of :func:`output_folder`,
    prints ``prog: interrupted`` and ends the process with status 130 at once (worker
    threads and numba kernels are not waited for).  Called in-process (tests), a
    ``KeyboardInterrupt`` -- also one wrapped by numba in a ``SystemError`` -- gives
    the same line and the return value 130.
    """
    prog = prog or Path(sys.argv[0]).name
    as_program = bool(sys.argv) and Path(sys.argv[0]).name == prog
    if as_program and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _sigint_handler(prog))
    try:
        rc = main(sys.argv[1:] if argv is None else argv)
        return int(rc or 0)
    except BaseException as exc:  # noqa: BLE001 - sorted below
        if is_interrupt(exc):
            return _interrupted(prog)
        if isinstance(exc, SystemExit):
            raise
        if not isinstance(exc, (InputError, ValueError, KeyError, OSError, MemoryError, RuntimeError)):
            raise
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if isinstance(exc, KeyError):
            msg = f"missing key {msg}"
        print(f"{prog}: error: {msg}", file=sys.stderr)
        return 2


def _interrupted(prog):
    sys.stderr.write(f"\n{prog}: interrupted\n")  # a progress bar may have left the cursor mid-line
    sys.stderr.flush()
    return 130


def command_line(prog, argv):
    """``prog`` and its arguments as one shell-quoted line (written into :data:`MARKER`)."""
    return shlex.join([prog, *map(str, argv)])



def help_text(doc):
    """A program's ``--help`` description from its module docstring: the paragraphs
    without the indented usage block, reST literals (````x````) as plain text.  Use it
    with ``formatter_class=argparse.RawDescriptionHelpFormatter``."""
    paras = [p for p in doc.strip().split("\n\n")
             if not all(line.startswith("    ") for line in p.splitlines() if line.strip())]
    return re.sub(r":\w+:`([^`]*)`", r"\1", "\n\n".join(paras)).replace("``", "")
