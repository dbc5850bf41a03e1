"""TIFF stacks via tifffile.

Geometry from the file's granmri description (``{"granmri": {...}}``), else a JSON
sidecar ``<name>.json`` (keys ``pixel_size_mm`` [row, col], ``slice_z_mm`` [...],
``slice_thickness_mm``), else ImageJ/Fiji metadata (resolution tags, ``spacing``,
``unit``); NaN values are refused."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from granmri.io._common import guarded, new_scan, no_frame
from granmri.io.scan import Scan, ScanError
from granmri.report import atomic_write, write_text

__all__ = ["read_tiff", "write_tiff"]

def _sidecar(p: Path):
    for c in (p.with_suffix(".json"), p.with_name(p.name + ".json")):
        if c.is_file():
            return c
    return None


def _geometry_from(d, where):
    try:
        ps = [float(v) for v in d["pixel_size_mm"]]
        sz = [float(v) for v in d["slice_z_mm"]]
        t = d["slice_thickness_mm"]
        t = None if t is None else float(t)  # null: the thickness is not known
    except (KeyError, TypeError, ValueError) as exc:
        raise ScanError(f"{where}: geometry needs pixel_size_mm [row, col], slice_z_mm [...] and "
                        f"slice_thickness_mm (a number or null) ({type(exc).__name__}: {exc})") from None
    return ps, sz, t, d.get("meta", {})


@guarded("TIFF")
def read_tiff(path, *, frame=None) -> Scan:
    """Read a TIFF stack (one page per slice) with its geometry (see the module docstring).

    Parameters
    ----------
    path : str or Path
    frame : None
        A TIFF stack has no frame groups: anything but None is refused.

    Returns
    -------
    Scan
        ``pixel_size`` (row, col) mm, ``slice_z`` mm and ``slice_thickness`` mm (None
        where the geometry gives null) from the granmri description, the JSON
        sidecar or the ImageJ metadata.  Resolution tags alone (dots per inch) give
        no geometry: such a file is refused.

    Raises
    ------
    FileNotFoundError, ScanError
        ScanError naming the file: no geometry, shapes other than a stack of grey
        slices, NaN values, unreadable files.
    """
    import tifffile

    p = Path(path)
    no_frame(frame, p, "a TIFF stack")
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such TIFF file")
    try:
        with tifffile.TiffFile(p) as tf:
            arr = tf.asarray()
            desc = tf.pages[0].description if len(tf.pages) else ""
            imagej = tf.imagej_metadata
            res = None
            if len(tf.pages):
                tags = tf.pages[0].tags
                if "XResolution" in tags and "YResolution" in tags:
                    res = (tags["YResolution"].value, tags["XResolution"].value)
    except Exception as exc:
        raise ScanError(f"{p}: cannot read TIFF ({type(exc).__name__}: {exc})") from None
    arr = np.asarray(arr)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3:
        raise ScanError(f"{p}: TIFF holds shape {arr.shape} (colour samples, channels or time points?); "
                        "expected a stack of 2-D grey slices")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ScanError(f"{p}: TIFF contains NaN or infinite values; expected finite image values")
    geom = None
    if desc:
        try:
            d = json.loads(desc)
            if isinstance(d, dict) and "granmri" in d:
                geom = _geometry_from(d["granmri"], f"{p} (ImageDescription)")
        except json.JSONDecodeError:
            pass
    sc = _sidecar(p) if geom is None else None
    if geom is None and sc is None and imagej is not None:
        geom = _imagej_geometry(imagej, res, arr.shape[0], p)
    if geom is None:
        if sc is None:
            if imagej is not None:
                why = (f"; its ImageJ metadata give no length unit and slice spacing (unit "
                       f"{str(imagej.get('unit', ''))!r}, spacing {imagej.get('spacing', 'absent')})")
            elif res is not None:
                why = "; resolution tags (dots per inch or cm, ResolutionUnit) are not a scan geometry"
            else:
                why = ""
            raise ScanError(f"{p}: TIFF has no geometry (no granmri ImageDescription) and no JSON sidecar "
                            f"{p.with_suffix('.json').name} with pixel_size_mm, slice_z_mm, slice_thickness_mm"
                            f"{why}")
        try:
            d = json.loads(sc.read_text())
        except json.JSONDecodeError as exc:
            raise ScanError(f"{sc}: not valid JSON ({exc})") from None
        geom = _geometry_from(d, str(sc))
    ps, sz, t, meta = geom
    if len(sz) != arr.shape[0]:
        raise ScanError(f"{p}: {arr.shape[0]} slices but geometry gives {len(sz)} slice heights")
    meta = dict(meta)
    meta.update(format="tiff", file=str(p))
    return new_scan(p, arr.astype(np.float32), ps, sz, t, meta)


_UNIT_MM = {"mm": 1.0, "millimeter": 1.0, "micron": 1e-3, "um": 1e-3, "\u00b5m": 1e-3, "\\u00B5m": 1e-3,
            "cm": 10.0, "nm": 1e-6}


def _imagej_geometry(ij, res, n, p):
    """Geometry of an ImageJ (Fiji) TIFF: XResolution/YResolution in pixels per unit,
    'spacing' between slices and 'unit'; None if incomplete."""
    unit = str(ij.get("unit", "")).strip()
    scale = _UNIT_MM.get(unit) or _UNIT_MM.get(unit.lower())
    if res is None or scale is None or (n > 1 and "spacing" not in ij):
        return None
    try:
        ps = [float(r[1]) / float(r[0]) * scale for r in res]  # (num, den) pixels per unit
    except (TypeError, ZeroDivisionError, IndexError):
        return None
    if not all(math.isfinite(v) and v > 0 for v in ps):
        return None
    dz = float(ij.get("spacing", 1.0)) * scale
    z0 = float(ij.get("granmri_z0", 0.0))
    return ps, (z0 + dz * np.arange(n)).tolist(), dz, {"imagej": {k: str(v) for k, v in ij.items()}}


def write_tiff(scan: Scan, path, *, sidecar=False) -> Path:
    """Write ``scan`` as a float32 TIFF stack with its geometry in the description,
    atomically (``sidecar=True`` also writes ``<name>.json``).  Returns the path."""
    import tifffile

    p = Path(path)
    geom = {"pixel_size_mm": list(scan.pixel_size), "slice_z_mm": scan.slice_z.tolist(),
            "slice_thickness_mm": scan.slice_thickness}
    desc = json.dumps({"granmri": geom})

    def w(tmp):
        tifffile.imwrite(tmp, scan.data, description=desc, metadata=None, photometric="minisblack")

    out = atomic_write(p, w)
    if sidecar:
        write_text(p.with_suffix(".json"), json.dumps(geom, indent=1))
    return out
