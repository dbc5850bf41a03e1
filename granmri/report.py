"""Writing results: JSON summaries and figures, each written atomically; reading the
TOML and JSON documents the toolkit is configured with.

Every pipeline writes its ``summary.json`` through :func:`write_json` (NaN and
infinities become ``null``, numpy scalars plain numbers), its text files through
:func:`write_text` and its figures through :func:`save_figure`, so an interrupted run
leaves no half-written file.  Scenes, rigs and ``experiment.toml`` are read through
:func:`read_document`, so a missing or broken file gives the same kind of message.
"""

from __future__ import annotations

import json
import os
import tempfile
import tomllib
from pathlib import Path

import numpy as np

__all__ = ["atomic_write", "atomic_write_dir", "json_ready", "write_text", "write_json", "save_figure", "read_document"]


def atomic_write(path, write):
    """Write a file through a temporary name in the same folder, then rename it.

    Parameters
    ----------
    path : str or Path
        Final file name.
    write : callable
        ``write(tmp_path)`` writes the content to the temporary path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a result file gets the usual mode
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_dir(path, write):
    """Write a folder under a temporary name in the same parent, then swap it in.

    Parameters
    ----------
    path : str or Path
        Final folder; an existing one is replaced only once the new one is complete.
    write : callable
        ``write(tmp_dir)`` fills the temporary folder (a :class:`pathlib.Path`).
    """
    import shutil

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        write(tmp)
        if path.exists():
            old = path.with_name(f".{path.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def json_ready(o):
    """``o`` with numpy scalars and arrays turned into plain Python, non-finite floats into None."""
    if isinstance(o, dict):
        return {str(k): json_ready(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_ready(v) for v in o]
    if isinstance(o, np.ndarray):
        return json_ready(o.tolist())
    if isinstance(o, (np.bool_, bool)):
        return bool(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, (np.floating, float)):
        v = float(o)
        return v if np.isfinite(v) else None
    return o


def write_text(path, text):
    """Write ``text`` to ``path`` atomically. Returns the path."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def write_json(path, obj):
    """Write ``obj`` as indented JSON atomically (NaN written as null). Returns the path."""
    return write_text(path, json.dumps(json_ready(obj), indent=2, sort_keys=False, default=str) + "\n")


def save_figure(fig, path, dpi=110):
    """Save a matplotlib figure as PNG atomically and close it. Returns the path."""
    import matplotlib.pyplot as plt

    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight"))
    plt.close(fig)
    return path


def read_document(path, fmt, error, missing):
    """The content of the TOML or JSON file ``path``.

    Parameters
    ----------
    path : str or Path
    fmt : {"toml", "json"}
    error : type
        Exception class (a ``ValueError``) raised if the file does not parse; the message
        names the file.
    missing : str
        What the file should have held, for the message if it does not exist.

    Raises
    ------
    FileNotFoundError
        ``"<path>: <missing>"`` if there is no such file.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: {missing}")
    parse, bad = {"toml": (tomllib.loads, tomllib.TOMLDecodeError), "json": (json.loads, json.JSONDecodeError)}[fmt]
    try:
        return parse(p.read_text())
    except bad as exc:
        raise error(f"{p}: not valid {fmt.upper()} ({exc})") from None


# ---------------------------------------------------------------- MRI analysis
# (what analyze_mri.py writes: granmri.mri results to files and figures)


# ---------------------------------------------------------------- excavation analysis
# (what analyze_excavation.py writes: granmri.excavation results to files and figures)
