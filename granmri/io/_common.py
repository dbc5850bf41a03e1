"""Helpers shared by the readers of :mod:`granmri.io` (private to the package).

:func:`guarded` makes a reader let out only :class:`~granmri.io.scan.ScanError` and
:class:`FileNotFoundError`: any other exception (from nibabel, pydicom, tifffile,
numpy or the file system) becomes a ScanError naming the file.  :func:`new_scan`
builds a :class:`~granmri.io.scan.Scan` and prefixes its validation errors with the
file.  :func:`no_frame` refuses ``frame=`` for formats that have no frame groups.
"""

from __future__ import annotations

import functools
from pathlib import Path

from granmri.io.scan import Scan, ScanError

__all__ = ["guarded", "new_scan", "no_frame"]


def guarded(kind):
    """Decorator of a reader ``read(path, ...)``: exceptions other than ScanError and
    FileNotFoundError become ``ScanError("<path>: cannot read <kind> (<type>: <message>)")``."""

    def deco(read):
        @functools.wraps(read)
        def wrapper(path, *args, **kwargs):
            try:
                return read(path, *args, **kwargs)
            except (ScanError, FileNotFoundError):
                raise
            except Exception as exc:
                raise ScanError(f"{Path(path)}: cannot read {kind} ({type(exc).__name__}: {exc})") from exc

        return wrapper

    return deco


def new_scan(where, data, pixel_size, slice_z, slice_thickness, meta) -> Scan:
    """A :class:`Scan`; a geometry the container refuses is reported with ``where``."""
    try:
        return Scan(data, pixel_size, slice_z, slice_thickness, meta)
    except ScanError as exc:
        raise ScanError(f"{where}: {exc}") from None


def no_frame(frame, where, what):
    """Refuse ``frame=`` for a scan that has no frame groups or volumes (``what`` names it)."""
    if frame is not None:
        raise ScanError(f"{where}: frame={frame!r} given, but {what} has no frame groups to select from; "
                        "frame= selects a ParaVision frame group index or a volume of a 4-D NIfTI")
