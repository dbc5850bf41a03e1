"""NumPy ``.npz`` scans: arrays ``data``, ``pixel_size``, ``slice_z``, ``slice_thickness``
and ``meta_json`` (plus ``data_slope``/``data_offset`` for quantised data)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from granmri.io._common import no_frame
from granmri.io.scan import Scan, ScanError, json_default
from granmri.report import atomic_write

__all__ = ["read_npz", "write_npz"]


def _meta_json(meta) -> str:
    return json.dumps(meta, default=json_default, sort_keys=True)


def read_npz(path, *, frame=None) -> Scan:
    """Read an npz scan written by :func:`write_npz` (or by hand with the same arrays).

    Parameters
    ----------
    path : str or Path
    frame : None
        An npz scan has no frame groups: anything but None is refused.

    Returns
    -------
    Scan
        ``slice_thickness`` None where the file stores NaN (thickness not known).

    Raises
    ------
    FileNotFoundError, ScanError
        ScanError naming the file for missing arrays, invalid geometry or unreadable files.
    """
    p = Path(path)
    no_frame(frame, p, "an npz scan")
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such npz scan")
    try:
        with np.load(p, allow_pickle=False) as f:
            keys = set(f.files)
            missing = {"data", "pixel_size", "slice_z", "slice_thickness"} - keys
            if missing:
                raise ScanError(f"{p}: npz scan lacks array(s) {sorted(missing)}")
            data = f["data"]
            if "data_slope" in keys:  # quantised storage: data * slope + offset
                data = data.astype(np.float32) * np.float32(f["data_slope"]) + np.float32(f["data_offset"])
            meta = json.loads(str(f["meta_json"])) if "meta_json" in keys else {}
            t = float(f["slice_thickness"])
            try:
                return Scan(data, f["pixel_size"], f["slice_z"], None if np.isnan(t) else t, meta)
            except ScanError as exc:
                raise ScanError(f"{p}: {exc}") from None
    except (ScanError, FileNotFoundError):
        raise
    except Exception as exc:
        raise ScanError(f"{p}: not a readable npz scan ({type(exc).__name__}: {exc})") from None


def write_npz(scan: Scan, path, *, dtype=None, quantum=None) -> Path:
    """Write ``scan`` as an npz (zlib-compressed when quantised).

    ``dtype`` = "uint8"/"uint16" quantises the data, stored as ``data_slope`` and
    ``data_offset`` (value = stored * slope + offset): with ``quantum=None`` the
    data range is spread over the integer range; with ``quantum`` (image units)
    the slope is ``quantum``, the offset 0 and larger values are clipped (small
    files when the noise is a few quanta).  Written atomically; returns the path."""
    p = Path(path)
    arrays = dict(
        pixel_size=np.asarray(scan.pixel_size, dtype=float),
        slice_z=np.asarray(scan.slice_z, dtype=float),
        slice_thickness=np.asarray(np.nan if scan.slice_thickness is None else scan.slice_thickness, dtype=float),
        meta_json=np.asarray(_meta_json(scan.meta)),
    )
    if dtype is None:
        arrays["data"] = scan.data
    else:
        info = np.iinfo(dtype)
        if quantum is None:
            lo, hi = float(scan.data.min()), float(scan.data.max())
            slope = (hi - lo) / (info.max - 0) if hi > lo else 1.0
        else:
            lo, slope = 0.0, float(quantum)
        q = np.rint((scan.data - lo) / slope).clip(0, info.max).astype(dtype)
        arrays.update(data=q, data_slope=np.asarray(slope, dtype=np.float32), data_offset=np.asarray(lo, dtype=np.float32))

    def w(tmp):
        # float32 images with noise hardly compress (10 %) but zlib costs ~1 s per scan:
        # compress only quantised data
        with open(tmp, "wb") as fh:
            (np.savez if dtype is None else np.savez_compressed)(fh, **arrays)

    return atomic_write(p, w)
