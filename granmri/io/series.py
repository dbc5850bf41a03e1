"""Reading and writing scans in any format, scan series and ``experiment.toml``.

A :class:`Scan` is one 3-D acquisition: a stack of horizontal slices
``data[slice, row, col]`` (float32, the scanner's real units after the format's
scaling is applied), the in-plane pixel size ``(row, col)`` in mm, the height of
each slice ``slice_z`` (mm, the scanner's slice position) and the slab thickness.
A :class:`ScanSeries` is one experiment: a scan per slider step plus the
experiment metadata of an ``experiment.toml`` file.

The containers are in :mod:`granmri.io.scan`, one module per format beside this one.
Formats (detected from the path and its contents by :func:`scan_format`; the one table
of formats and file endings is ``_TABLE`` below):

``paravision``
    A Bruker ParaVision scan folder (``<scan>/pdata/1/2dseq``) or its
    ``pdata/N`` folder: ``2dseq`` decoded with ``visu_pars``.
``nifti``
    ``.nii`` / ``.nii.gz`` via nibabel; ``scl_slope``/``scl_inter`` applied.
``dicom``
    A folder of single-slice DICOM files or one (multi-frame) ``.dcm`` file via
    pydicom; RescaleSlope/Intercept applied; slices sorted by position.
``tiff``
    ``.tif``/``.tiff`` stack via tifffile; geometry from the file's granmri
    description, else a JSON sidecar ``<name>.json`` (keys ``pixel_size_mm``
    [row, col], ``slice_z_mm`` [...], ``slice_thickness_mm``), else ImageJ/Fiji
    metadata (resolution tags, ``spacing``, ``unit``); NaN values are refused.
``npz``
    NumPy ``.npz`` with arrays ``data``, ``pixel_size``, ``slice_z``,
    ``slice_thickness`` (NaN: not known) and ``meta_json``.

What a reader cannot read as one slice stack it refuses with a :class:`ScanError`
saying what the file is and what was expected (localizers and other stacks of several
orientations, several series, CIFTI-2, 4-D volumes, Siemens mosaics that do not tile,
echoes or repetitions at one position); no other exception than ScanError or
FileNotFoundError leaves a reader.  Nothing is invented: a thickness the file does not
give is None (:meth:`Scan.require_thickness` raises where a computation needs it).
Where a file holds several stacks that are told apart by a frame index (ParaVision
echo or repetition frame groups, the volumes of a 4-D NIfTI, DICOM echoes or phases at
one position), ``read_scan(path, frame=...)`` selects one.

``experiment.toml`` (keys; lengths in mm)::

    step_mm = 2.5                 # slider displacement between successive scans
    x_axis = "cols"               # image axis along the shear direction x: "cols" or "rows"
    walls_px = [3.2, 259.6]       # image coordinate (pixels, across = the other axis) of
                                  # the walls y = 0 and y = W; omit to estimate from tracers
    slice_z_mm = [0.4, 1.2, ...]  # height of each slice in the cell frame; default: scan slice_z
    scans = ["scan_000.npz", ...] # optional; default: every scan entry of the folder, sorted
    frames = [0, 1, 2, ...]       # optional: slider step number of each scan (increasing; a gap
                                  # is a missed step); default: the trailing numbers of the names
    [meta]                        # anything else (free-form)
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from granmri.io.dicom import read_dicom, write_dicom
from granmri.io.nifti import read_nifti, write_nifti
from granmri.io.npz import read_npz, write_npz
from granmri.io.paravision import is_paravision_dir, read_paravision, write_paravision
from granmri.io.scan import Scan, ScanError, ScanSeries, json_default
from granmri.io.tiff import read_tiff, write_tiff
from granmri.report import read_document, write_text

__all__ = [
    "FORMATS",
    "format_suffix",
    "scan_format",
    "read_scan",
    "write_scan",
    "Experiment",
    "read_experiment",
    "write_experiment",
    "read_series",
    "write_series",
]


@dataclass(frozen=True)
class _Format:
    suffix: str  # ending of a written scan in a series ("": a folder)
    endings: tuple  # lower-case file name endings that name the format (read, written, listed)
    read: Callable
    write: Callable


# The one table of formats: name -> written suffix, name endings, reader, writer.
_TABLE = {
    "paravision": _Format("", (), read_paravision, write_paravision),
    "nifti": _Format(".nii.gz", (".nii", ".nii.gz"), read_nifti, write_nifti),
    "dicom": _Format("", (".dcm",), read_dicom, write_dicom),
    "tiff": _Format(".tif", (".tif", ".tiff"), read_tiff, write_tiff),
    "npz": _Format(".npz", (".npz",), read_npz, write_npz),
}
FORMATS = tuple(_TABLE)


def format_suffix(format) -> str:
    """The file name ending of a scan written in ``format`` into a series folder
    (``".nii.gz"``, ``".tif"``, ``".npz"``; ``""`` for the folder formats paravision and dicom)."""
    if format not in _TABLE:
        raise ValueError(f"format must be one of {FORMATS}, got {format!r}")
    return _TABLE[format].suffix


def _suffix_format(name):
    """The format named by the ending of a lower-case file name, or None."""
    return next((f for f, t in _TABLE.items() for e in t.endings if name.endswith(e)), None)


def _lower_name(p: Path) -> str:
    return p.name.lower()


def scan_format(path) -> str:
    """The format of a scan file or folder: one of :data:`FORMATS`.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ScanError
        If the format is not recognised.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such scan file or folder")
    name = _lower_name(p)
    if p.is_file():
        found = _suffix_format(name) or ("dicom" if name.endswith(".ima") else None)
        if found is not None:
            return found
        if name in ("2dseq", "visu_pars"):
            return "paravision"
        with open(p, "rb") as fh:
            head = fh.read(132)
        if head[128:132] == b"DICM":
            return "dicom"
        if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
            return "tiff"
        if head[:2] == b"PK":
            return "npz"
        raise ScanError(f"{p}: unrecognised scan file (expected .nii[.gz], .dcm, .tif, .npz or a ParaVision 2dseq)")
    # a folder
    if is_paravision_dir(p):
        return "paravision"
    files = [f for f in p.iterdir() if f.is_file() and not f.name.startswith(".")]
    if any(_lower_name(f).endswith(".dcm") for f in files):
        return "dicom"
    for f in files:
        with open(f, "rb") as fh:
            head = fh.read(132)
        if head[128:132] == b"DICM":
            return "dicom"
    raise ScanError(
        f"{p}: folder is neither a ParaVision scan (pdata/N/2dseq + visu_pars) nor a DICOM series"
    )



def read_scan(path, *, frame=None) -> Scan:
    """Read one scan in any supported format (detected by :func:`scan_format`).

    Parameters
    ----------
    path : str or Path
        A file (``.nii``, ``.nii.gz``, ``.dcm``, ``.tif``, ``.npz``) or folder
        (ParaVision scan or ``pdata/N`` folder, DICOM series folder).
    frame : None, int or dict, optional
        Which frames make the scan where the file holds more than one slice stack.
        ParaVision: ``{frame group: index}`` for the groups other than the slices
        (``{"FG_ECHO": 1}``, ``{"FG_CYCLE": 3}``; ``"echo"``, ``"cycle"`` or
        ``"repetition"`` also name them), or an int when the scan has one such group
        (see :func:`granmri.io.paravision.read_paravision`).  NIfTI: the volume index
        of a 4-D file.  DICOM: ``{field: i}`` (``"echo"``, ``"phase"``,
        ``"repetition"`` or a header field such as ``"EchoNumbers"``) or an int, for
        images that share a slice position (see :func:`granmri.io.dicom.read_dicom`).
        Other formats: must be None.  Default None: a file holding
        several stacks is refused, naming the groups to select from.

    Returns
    -------
    Scan

    Raises
    ------
    FileNotFoundError, ScanError
        With a message naming the file and what was wrong.
    """
    p = Path(path)
    try:
        fmt = scan_format(p)
    except (ScanError, FileNotFoundError):
        raise
    except OSError as exc:  # unreadable (permissions, a device, ...)
        raise ScanError(f"{p}: cannot open the scan ({type(exc).__name__}: {exc})") from None
    return _TABLE[fmt].read(p, frame=frame)


def write_scan(scan, path, format=None) -> Path:
    """Write a :class:`Scan` so that :func:`read_scan` gives it back.

    Parameters
    ----------
    scan : Scan
    path : str or Path
        Output file or folder; written atomically (temporary name, then rename).
    format : str, optional
        One of :data:`FORMATS`; default from the path's suffix (``.nii``/``.nii.gz``,
        ``.tif``/``.tiff``, ``.npz``, ``.dcm`` = one multi-frame DICOM file); a path
        without a suffix needs ``format`` (``"paravision"`` or ``"dicom"`` write a folder).

    Returns
    -------
    Path
        The written path.
    """
    if not isinstance(scan, Scan):
        raise TypeError(f"write_scan: expected a Scan, got {type(scan).__name__}")
    p = Path(path)
    if format is None:
        format = _suffix_format(_lower_name(p))
        if format is None:
            raise ValueError(f"write_scan: cannot tell the format of {p}; pass format= one of {FORMATS}")
    if format not in FORMATS:
        raise ValueError(f"write_scan: format must be one of {FORMATS}, got {format!r}")
    return _TABLE[format].write(scan, p)


# --------------------------------------------------------------------------------------
# Series and experiment.toml
# --------------------------------------------------------------------------------------

_SKIP = {"experiment.toml", "truth.csv", "truth.csv.gz", "field.nc", "readme.md", "preview.png"}


def _natural_key(p: Path):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]


def _scan_entries(folder: Path):
    out = []
    for f in sorted(folder.iterdir(), key=_natural_key):
        n = f.name.lower()
        if n.startswith(".") or n in _SKIP or n.endswith(".json") or n.endswith(".png") or n.endswith(".csv"):
            continue
        if f.is_file() and _suffix_format(n) is not None:
            out.append(f)
        elif f.is_dir():
            try:
                scan_format(f)
            except ScanError:
                continue
            out.append(f)
    return out


@dataclass(frozen=True)
class Experiment:
    """The checked contents of an ``experiment.toml`` (see the module docstring).

    Attributes
    ----------
    step_mm : float
        Slider displacement between successive scans, mm.
    x_axis : str
        Image axis along the shear direction x: ``"cols"`` or ``"rows"``.
    walls_px : tuple of float or None
        Image coordinate (pixels) of the walls y = 0 and y = W; None: not given.
    slice_z_mm : tuple of float or None
        Height of each slice in the cell frame, mm; None: take the scans' slice_z.
    scans : tuple of str or None
        Scan file/folder names in order; None: every scan entry of the folder.
    frames : tuple of int or None
        Slider step number of each scan; None: from the scan names.
    meta : dict
        The ``[meta]`` table (free-form).
    """

    step_mm: float
    x_axis: str = "cols"
    walls_px: tuple[float, float] | None = None
    slice_z_mm: tuple[float, ...] | None = None
    scans: tuple[str, ...] | None = None
    meta: dict = field(default_factory=dict)
    frames: tuple[int, ...] | None = None


def read_experiment(path) -> Experiment:
    """Read and check ``experiment.toml`` (a file, or a folder holding it).

    Returns
    -------
    Experiment
    """
    p = Path(path)
    if p.is_dir():
        p = p / "experiment.toml"
    d = read_document(p, "toml", ScanError, "no experiment.toml (slider step, x axis, slice heights)")
    known = {"step_mm", "x_axis", "walls_px", "slice_z_mm", "scans", "frames", "meta"}
    unknown = set(d) - known
    if unknown:
        raise ScanError(f"{p}: unknown key(s) {sorted(unknown)}; expected {sorted(known)}")
    if "step_mm" not in d:
        raise ScanError(f"{p}: missing 'step_mm' (slider displacement between scans, mm)")
    step = d["step_mm"]
    if not isinstance(step, (int, float)) or isinstance(step, bool) or not math.isfinite(step) or step == 0:
        raise ScanError(f"{p}: 'step_mm' must be a non-zero number of mm, got {step!r}")
    x_axis = d.get("x_axis", "cols")
    if x_axis not in ("cols", "rows"):
        raise ScanError(f"{p}: 'x_axis' must be \"cols\" or \"rows\", got {x_axis!r}")
    walls = d.get("walls_px")
    if walls is not None:
        if not (isinstance(walls, list) and len(walls) == 2 and all(isinstance(w, (int, float)) for w in walls)):
            raise ScanError(f"{p}: 'walls_px' must be two numbers (pixel positions of y=0 and y=W), got {walls!r}")
        walls = tuple(float(w) for w in walls)
    sz = d.get("slice_z_mm")
    if sz is not None and not (isinstance(sz, list) and all(isinstance(v, (int, float)) for v in sz)):
        raise ScanError(f"{p}: 'slice_z_mm' must be a list of heights in mm")
    scans = d.get("scans")
    if scans is not None and not (isinstance(scans, list) and all(isinstance(v, str) for v in scans)):
        raise ScanError(f"{p}: 'scans' must be a list of file/folder names")
    frames = d.get("frames")
    if frames is not None:
        if not (isinstance(frames, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in frames)
                and all(b > a for a, b in zip(frames, frames[1:]))):
            raise ScanError(f"{p}: 'frames' must be increasing integers (the slider step number of each scan), "
                            f"got {frames!r}")
        if scans is not None and len(frames) != len(scans):
            raise ScanError(f"{p}: 'frames' has {len(frames)} entries but 'scans' {len(scans)}; expected one per scan")
    meta = d.get("meta", {})
    if not isinstance(meta, dict):
        raise ScanError(f"{p}: 'meta' must be a table")
    return Experiment(step_mm=float(step), x_axis=x_axis, walls_px=walls,
                      slice_z_mm=None if sz is None else tuple(sz),
                      scans=None if scans is None else tuple(scans), meta=meta,
                      frames=None if frames is None else tuple(frames))


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # TOML basic strings accept JSON escapes
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if v is None:
        return '""'
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def write_experiment(path, *, step_mm, x_axis="cols", walls_px=None, slice_z_mm=None, scans=None, meta=None,
                     frames=None):
    """Write ``experiment.toml`` atomically (see the module docstring for the keys).

    ``meta`` may hold scalars, strings, lists and one level of nested tables.
    """
    lines = [f"step_mm = {_toml_value(float(step_mm))}", f"x_axis = {_toml_value(x_axis)}"]
    if walls_px is not None:
        lines.append(f"walls_px = {_toml_value([float(w) for w in walls_px])}")
    if slice_z_mm is not None:
        lines.append(f"slice_z_mm = {_toml_value([round(float(v), 6) for v in slice_z_mm])}")
    if scans is not None:
        lines.append(f"scans = {_toml_value([str(s) for s in scans])}")
    if frames is not None:
        lines.append(f"frames = {_toml_value([int(f) for f in frames])}")
    meta = dict(meta or {})
    flat = {k: v for k, v in meta.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in meta.items() if isinstance(v, dict)}
    if meta:
        lines.append("")
        lines.append("[meta]")
        for k, v in flat.items():
            lines.append(f"{json.dumps(str(k))} = {_toml_value(v)}")
        for t, sub in tables.items():
            lines.append("")
            lines.append(f"[meta.{json.dumps(str(t))}]")
            for k, v in sub.items():
                if isinstance(v, dict):
                    v = json.dumps(v, default=json_default)
                lines.append(f"{json.dumps(str(k))} = {_toml_value(v)}")
    text = "\n".join(lines) + "\n"
    p = Path(path)
    if p.is_dir():
        p = p / "experiment.toml"
    return write_text(p, text)


def read_series(path) -> ScanSeries:
    """Read a scan series folder: ``experiment.toml`` plus one scan per slider step.

    Scans are not read here (only the first one when ``slice_z_mm`` is absent);
    :meth:`ScanSeries.load` and iteration read them one at a time.

    Parameters
    ----------
    path : str or Path
        The series folder (or its experiment.toml).

    Returns
    -------
    ScanSeries
    """
    p = Path(path)
    folder = p.parent if p.is_file() else p
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such scan series folder")
    exp = read_experiment(folder)
    if exp.scans is not None:
        entries = [folder / s for s in exp.scans]
        for e in entries:
            if not e.exists():
                raise FileNotFoundError(f"{e}: listed in {folder / 'experiment.toml'} 'scans' but missing")
    else:
        entries = _scan_entries(folder)
    if not entries:
        raise ScanError(f"{folder}: experiment.toml found but no scans (.nii/.npz/.tif/.dcm files or scan folders)")
    if exp.frames is not None and len(exp.frames) != len(entries):
        raise ScanError(f"{folder / 'experiment.toml'}: 'frames' has {len(exp.frames)} entries for {len(entries)} scans")
    sz = exp.slice_z_mm
    return ScanSeries(
        scans=tuple(entries),
        step=exp.step_mm,
        x_axis=exp.x_axis,
        walls_px=exp.walls_px,
        slice_z=None if sz is None else np.asarray(sz, dtype=float),
        path=folder,
        meta=exp.meta,
        frames=exp.frames,
    )


def write_series(series: ScanSeries, folder, *, format="npz", names=None, dtype=None, quantum=None,
                 progress=False) -> list[Path]:
    """Write every scan of ``series`` and its ``experiment.toml`` into ``folder``.

    Parameters
    ----------
    series : ScanSeries
    folder : str or Path
    format : str
        Scan format (one of :data:`FORMATS`).
    names : list of str, optional
        Scan file names (default ``scan_000<ext>``...).
    dtype, quantum
        npz only: quantised storage (``dtype="uint8"``), see :func:`granmri.io.npz.write_npz`.
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    list of Path
        The scan paths.
    """
    if format != "npz" and (dtype is not None or quantum is not None):
        raise ValueError(f"write_series: dtype and quantum apply to format='npz' only, not {format!r}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if names is None:
        names = [f"scan_{i:03d}{format_suffix(format)}" for i in range(len(series))]
    it = range(len(series))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"writing {format} scans", unit="scan")
    paths = []
    for i in it:
        scan = series.load(i)
        out = folder / names[i]
        if format == "npz":
            write_npz(scan, out, dtype=dtype, quantum=quantum)
        else:
            write_scan(scan, out, format=format)
        paths.append(out)
    write_experiment(
        folder,
        step_mm=series.step,
        x_axis=series.x_axis,
        walls_px=series.walls_px,
        slice_z_mm=series.slice_z,
        scans=names,
        meta=series.meta,
        frames=series.frames,
    )
    return paths
