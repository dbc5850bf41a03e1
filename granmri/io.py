"""Reading and writing MRI scans and scan series.

A :class:`Scan` is one 3-D acquisition: a stack of horizontal slices
``data[slice, row, col]`` (float32, the scanner's real units after the format's
scaling is applied), the in-plane pixel size ``(row, col)`` in mm, the height of
each slice ``slice_z`` (mm, the scanner's slice position) and the slab thickness.
A :class:`ScanSeries` is one experiment: a scan per slider step plus the
experiment metadata of an ``experiment.toml`` file.

Formats (detected from the path and its contents by :func:`scan_format`):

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
    ``slice_thickness`` and ``meta_json``.

``experiment.toml`` (keys; lengths in mm)::

    step_mm = 2.5                 # slider displacement between successive scans
    x_axis = "cols"               # image axis along the shear direction x: "cols" or "rows"
    walls_px = [3.2, 259.6]       # image coordinate (pixels, across = the other axis) of
                                  # the walls y = 0 and y = W; omit to estimate from tracers
    slice_z_mm = [0.4, 1.2, ...]  # height of each slice in the cell frame; default: scan slice_z
    scans = ["scan_000.npz", ...] # optional; default: every scan entry of the folder, sorted
    [meta]                        # anything else (free-form)
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from granmri.report import atomic_write, atomic_write_dir, read_document, write_text

__all__ = [
    "ScanError",
    "Scan",
    "ScanSeries",
    "read_scan",
    "write_scan",
    "scan_format",
    "read_series",
    "write_series",
    "read_experiment",
    "write_experiment",
    "FORMATS",
]

FORMATS = ("paravision", "nifti", "dicom", "tiff", "npz")
_EXT = {"nifti": ".nii.gz", "dicom": "", "paravision": "", "tiff": ".tif", "npz": ".npz"}
# file name endings (lower case) that name a format: read, written and listed in a series folder
_SUFFIX_FORMAT = {".nii": "nifti", ".nii.gz": "nifti", ".npz": "npz", ".tif": "tiff", ".tiff": "tiff", ".dcm": "dicom"}


def _suffix_format(name):
    """The format named by the ending of a lower-case file name, or None."""
    return next((f for e, f in _SUFFIX_FORMAT.items() if name.endswith(e)), None)


class ScanError(ValueError):
    """A scan file or folder that cannot be read; the message names the file."""


# --------------------------------------------------------------------------------------
# Containers
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Scan:
    """One 3-D MRI acquisition: a stack of horizontal slices.

    Attributes
    ----------
    data : numpy.ndarray
        float32, shape (slices, rows, cols), scanner units (scaling applied).
    pixel_size : tuple of float
        (row, col) pixel size, mm.
    slice_z : numpy.ndarray
        Height of each slice centre, mm (scanner coordinate), shape (slices,).
    slice_thickness : float
        Slab thickness, mm.
    meta : dict
        The source's own parameters (for example ``visu_pars`` entries), JSON-able
        where possible.
    """

    data: np.ndarray
    pixel_size: tuple
    slice_z: np.ndarray
    slice_thickness: float
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        data = np.asarray(self.data)
        if data.ndim == 2:
            data = data[None]
        if data.ndim != 3 or min(data.shape) < 1:
            raise ScanError(f"Scan.data must have shape (slices, rows, cols), got {data.shape}")
        data = np.ascontiguousarray(data, dtype=np.float32)
        ps = tuple(float(v) for v in np.ravel(self.pixel_size))
        if len(ps) != 2 or not all(math.isfinite(v) and v > 0 for v in ps):
            raise ScanError(f"Scan.pixel_size must be two positive mm values (row, col), got {self.pixel_size}")
        sz = np.atleast_1d(np.asarray(self.slice_z, dtype=float)).copy()
        if sz.shape != (data.shape[0],):
            raise ScanError(
                f"Scan.slice_z must have one height per slice ({data.shape[0]}), got shape {sz.shape}"
            )
        if not np.all(np.isfinite(sz)):
            raise ScanError("Scan.slice_z has non-finite values")
        st = float(self.slice_thickness)
        if not (math.isfinite(st) and st > 0):
            raise ScanError(f"Scan.slice_thickness must be a positive mm value, got {self.slice_thickness}")
        data.setflags(write=False)
        sz.setflags(write=False)
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "pixel_size", ps)
        object.__setattr__(self, "slice_z", sz)
        object.__setattr__(self, "slice_thickness", st)
        object.__setattr__(self, "meta", dict(self.meta or {}))

    @property
    def shape(self):
        """(slices, rows, cols)."""
        return self.data.shape

    @property
    def n_slices(self) -> int:
        return self.data.shape[0]

    def same_as(self, other, *, rtol=1e-6, atol=0.0, geometry_atol=1e-6) -> bool:
        """True if ``other`` has the same data (within ``rtol``/``atol``) and geometry."""
        return (
            self.shape == other.shape
            and np.allclose(self.data, other.data, rtol=rtol, atol=atol)
            and np.allclose(self.pixel_size, other.pixel_size, atol=geometry_atol, rtol=0)
            and np.allclose(self.slice_z, other.slice_z, atol=geometry_atol, rtol=0)
            and abs(self.slice_thickness - other.slice_thickness) <= geometry_atol
        )


@dataclass(frozen=True, eq=False)
class ScanSeries:
    """A scan per slider step, with the experiment metadata.

    Attributes
    ----------
    scans : tuple
        One entry per step, in order: a :class:`Scan` (in memory) or a path that
        :meth:`load` reads on demand (so iterating a long series keeps one scan
        in memory at a time).
    step : float
        Slider displacement between successive scans, mm.
    x_axis : str
        Image axis along the shear direction x: ``"cols"`` (default; rows are y)
        or ``"rows"``.
    walls_px : tuple of float or None
        Image coordinate (pixels, along the across-cell axis, pixel centres at
        integers) of the walls y = 0 and y = W; None: estimate from the tracers.
    slice_z : numpy.ndarray
        Height of each slice in the cell frame, mm.
    path : Path or None
        The series folder (None for an in-memory series).
    meta : dict
        Further experiment metadata (the ``[meta]`` table of experiment.toml and
        for synthetic data the renderer's parameters).
    """

    scans: tuple
    step: float
    x_axis: str = "cols"
    walls_px: tuple | None = None
    slice_z: np.ndarray | None = None
    path: Path | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        scans = tuple(s if isinstance(s, Scan) else Path(s) for s in self.scans)
        if not scans:
            raise ScanError("ScanSeries: no scans")
        step = float(self.step)
        if not (math.isfinite(step) and step != 0):
            raise ScanError(f"ScanSeries.step must be a non-zero mm value, got {self.step}")
        if self.x_axis not in ("cols", "rows"):
            raise ScanError(f"ScanSeries.x_axis must be 'cols' or 'rows', got {self.x_axis!r}")
        walls = self.walls_px
        if walls is not None:
            walls = tuple(float(w) for w in walls)
            if len(walls) != 2 or not all(math.isfinite(w) for w in walls) or walls[0] == walls[1]:
                raise ScanError(f"ScanSeries.walls_px must be two different pixel positions, got {self.walls_px}")
        sz = self.slice_z
        if sz is None:
            first = scans[0] if isinstance(scans[0], Scan) else read_scan(scans[0])
            sz = first.slice_z
        sz = np.atleast_1d(np.asarray(sz, dtype=float)).copy()
        sz.setflags(write=False)
        object.__setattr__(self, "scans", scans)
        object.__setattr__(self, "step", step)
        object.__setattr__(self, "walls_px", walls)
        object.__setattr__(self, "slice_z", sz)
        object.__setattr__(self, "path", None if self.path is None else Path(self.path))
        object.__setattr__(self, "meta", dict(self.meta or {}))

    def __len__(self):
        return len(self.scans)

    def load(self, i) -> Scan:
        """Scan ``i`` (read from disk if the series holds a path); checks its slice count."""
        s = self.scans[i]
        scan = s if isinstance(s, Scan) else read_scan(s)
        if scan.n_slices != self.slice_z.size:
            where = s if not isinstance(s, Scan) else f"scan {i}"
            raise ScanError(
                f"{where}: has {scan.n_slices} slices but the series has {self.slice_z.size} slice heights"
            )
        return scan

    __getitem__ = load

    def __iter__(self):
        for i in range(len(self.scans)):
            yield self.load(i)

    def image_xy(self, image):
        """Re-orient a slice image (or a stack of them: the last two axes) so that rows
        are y and columns are x."""
        return image if self.x_axis == "cols" else np.swapaxes(image, -1, -2)


# --------------------------------------------------------------------------------------
# Format detection and dispatch
# --------------------------------------------------------------------------------------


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
        fmt = _suffix_format(name) or ("dicom" if name.endswith(".ima") else None)
        if fmt is not None:
            return fmt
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
    from granmri._bruker import is_paravision_dir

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


def read_scan(path) -> Scan:
    """Read one scan in any supported format (detected by :func:`scan_format`).

    Parameters
    ----------
    path : str or Path
        A file (``.nii``, ``.nii.gz``, ``.dcm``, ``.tif``, ``.npz``) or folder
        (ParaVision scan or ``pdata/N`` folder, DICOM series folder).

    Returns
    -------
    Scan

    Raises
    ------
    FileNotFoundError, ScanError
        With a message naming the file and what was wrong.
    """
    p = Path(path)
    fmt = scan_format(p)
    reader = {
        "paravision": _read_paravision,
        "nifti": _read_nifti,
        "dicom": _read_dicom,
        "tiff": _read_tiff,
        "npz": _read_npz,
    }[fmt]
    return reader(p)


def write_scan(scan, path, format=None):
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
    writer = {
        "paravision": _write_paravision,
        "nifti": _write_nifti,
        "dicom": _write_dicom,
        "tiff": _write_tiff,
        "npz": _write_npz,
    }[format]
    return writer(scan, p)


# --------------------------------------------------------------------------------------
# NPZ
# --------------------------------------------------------------------------------------


def _meta_json(meta) -> str:
    return json.dumps(meta, default=_json_default, sort_keys=True)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (Path,)):
        return str(o)
    if isinstance(o, bytes):
        return o.decode("latin-1")
    return str(o)


def _read_npz(p: Path) -> Scan:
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
            return Scan(data, f["pixel_size"], f["slice_z"], float(f["slice_thickness"]), meta)
    except ScanError:
        raise
    except Exception as exc:
        raise ScanError(f"{p}: not a readable npz scan ({type(exc).__name__}: {exc})") from None


def _write_npz(scan: Scan, p: Path, *, dtype=None, quantum=None):
    """Write ``scan`` as a compressed npz.

    ``dtype`` = "uint8"/"uint16" quantises the data, stored as ``data_slope`` and
    ``data_offset`` (value = stored * slope + offset): with ``quantum=None`` the
    data range is spread over the integer range; with ``quantum`` (image units)
    the slope is ``quantum``, the offset 0 and larger values are clipped (small
    files when the noise is a few quanta)."""
    arrays = dict(
        pixel_size=np.asarray(scan.pixel_size, dtype=float),
        slice_z=np.asarray(scan.slice_z, dtype=float),
        slice_thickness=np.asarray(scan.slice_thickness, dtype=float),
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


# --------------------------------------------------------------------------------------
# Format readers/writers implemented in the sections below
# --------------------------------------------------------------------------------------


def _read_paravision(p: Path) -> Scan:
    from granmri._bruker import ParaVisionError, read_paravision

    try:
        data, pixel_size, slice_z, thickness, meta = read_paravision(p)
    except ParaVisionError as exc:
        raise ScanError(str(exc)) from None
    return Scan(data, pixel_size, slice_z, thickness, meta)


def _write_paravision(scan: Scan, p: Path):
    from granmri._bruker import write_paravision

    return write_paravision(p, scan.data, scan.pixel_size, scan.slice_z, scan.slice_thickness)


# ---- NIfTI ---------------------------------------------------------------------------

_GEOM_TAG = "granmri:"


def _uniform_spacing(slice_z, where):
    z = np.asarray(slice_z, dtype=float)
    if z.size == 1:
        return 1.0
    dz = np.diff(z)
    if not np.allclose(dz, dz[0], rtol=1e-5, atol=1e-6) or dz[0] <= 0:
        raise ScanError(f"{where}: needs evenly spaced ascending slices, got slice_z {z.tolist()}")
    return float(dz[0])


def _read_nifti(p: Path) -> Scan:
    import nibabel as nib

    try:
        img = nib.load(str(p))
        arr = np.asarray(img.dataobj, dtype=np.float64)  # applies scl_slope / scl_inter
    except Exception as exc:
        raise ScanError(f"{p}: cannot read NIfTI image ({type(exc).__name__}: {exc}); truncated or not NIfTI?") from None
    if arr.ndim == 4 and arr.shape[3] == 1:
        arr = arr[..., 0]
    if arr.ndim == 2:
        arr = arr[..., None]
    if arr.ndim != 3:
        raise ScanError(f"{p}: NIfTI image has shape {arr.shape}; expected a 3-D (x, y, slice) volume")
    if not np.all(np.isfinite(arr)):
        raise ScanError(f"{p}: NIfTI image contains NaN or infinite values")
    hdr = img.header
    zooms = hdr.get_zooms()[:3]
    aff = img.affine
    normal = aff[:3, 2] / np.linalg.norm(aff[:3, 2])
    k = np.arange(arr.shape[2])
    centres = (aff[:3, :3] @ np.vstack([np.zeros_like(k), np.zeros_like(k), k])).T + aff[:3, 3]
    slice_z = np.round(centres @ normal, 6)  # the header holds float32: keep 1e-6 mm
    descrip = hdr["descrip"].tobytes().split(b"\0")[0].decode("latin-1", "replace")
    thickness = float(zooms[2])
    if descrip.startswith(_GEOM_TAG):
        try:
            thickness = float(json.loads(descrip[len(_GEOM_TAG):])["t"])
        except (ValueError, KeyError):
            pass
    data = arr.transpose(2, 1, 0)  # (i=x, j=y, k=slice) -> (slice, row=y, col=x)
    order = np.argsort(slice_z, kind="stable")
    meta = {"format": "nifti", "file": str(p), "descrip": descrip,
            "scl_slope": _float_or_none(hdr["scl_slope"]), "scl_inter": _float_or_none(hdr["scl_inter"])}
    ps = (float(f"{float(zooms[1]):.7g}"), float(f"{float(zooms[0]):.7g}"))  # float32 -> shortest decimal
    return Scan(data[order], ps, slice_z[order], thickness, meta)


def _float_or_none(v):
    v = float(v)
    return v if math.isfinite(v) else None


def _write_nifti(scan: Scan, p: Path):
    import nibabel as nib

    dz = _uniform_spacing(scan.slice_z, p)
    arr = np.ascontiguousarray(scan.data.transpose(2, 1, 0))
    aff = np.diag([scan.pixel_size[1], scan.pixel_size[0], dz, 1.0])
    aff[2, 3] = scan.slice_z[0]
    img = nib.Nifti1Image(arr, aff)
    img.set_data_dtype(np.float32)
    img.header.set_xyzt_units("mm")
    img.header["descrip"] = (_GEOM_TAG + json.dumps({"t": scan.slice_thickness}))[:79].encode()
    img.header.set_qform(aff, code=1)
    img.header.set_sform(aff, code=1)
    suffix = ".nii.gz" if p.name.lower().endswith(".gz") else ".nii"
    return atomic_write(p, lambda tmp: _nib_save(img, tmp, suffix))


def _nib_save(img, tmp, suffix):
    import os

    import nibabel as nib

    # nibabel chooses compression by the file name: save under the right suffix, then move
    t2 = str(tmp) + suffix
    try:
        nib.save(img, t2)
        os.replace(t2, tmp)
    finally:
        if os.path.exists(t2):
            os.unlink(t2)


# ---- DICOM ---------------------------------------------------------------------------

_MR_STORAGE = "1.2.840.10008.5.1.4.1.1.4"
_ENH_MR_STORAGE = "1.2.840.10008.5.1.4.1.1.4.1"


def _dicom_normal(ds, where):
    iop = getattr(ds, "ImageOrientationPatient", None)
    if iop is None:
        return np.array([0.0, 0.0, 1.0])
    iop = np.asarray([float(v) for v in iop])
    if iop.size != 6:
        raise ScanError(f"{where}: ImageOrientationPatient must have 6 values")
    n = np.cross(iop[:3], iop[3:])
    return n / np.linalg.norm(n)


def _rescale(obj, default=(1.0, 0.0)):
    s = getattr(obj, "RescaleSlope", None)
    i = getattr(obj, "RescaleIntercept", None)
    return (float(s) if s is not None else default[0], float(i) if i is not None else default[1])


def _dicom_pixels(ds, where):
    try:
        return ds.pixel_array
    except Exception as exc:
        raise ScanError(f"{where}: cannot decode DICOM pixel data ({type(exc).__name__}: {exc})") from None


def _read_dicom(p: Path) -> Scan:
    import pydicom

    files = [p] if p.is_file() else sorted(
        f for f in p.iterdir() if f.is_file() and not f.name.startswith(".") and not f.name.lower().endswith(".json")
    )
    dsets = []
    for f in files:
        try:
            dsets.append((f, pydicom.dcmread(f)))
        except Exception as exc:
            if p.is_file():
                raise ScanError(f"{f}: not a readable DICOM file ({type(exc).__name__}: {exc})") from None
            continue  # foreign files in a DICOM folder are skipped
    dsets = [(f, d) for f, d in dsets if "PixelData" in d]
    if not dsets:
        raise ScanError(f"{p}: no DICOM images (files with pixel data)")
    uids = sorted({str(getattr(d, "SeriesInstanceUID", "")) for _, d in dsets})
    if len(uids) > 1:
        raise ScanError(f"{p}: DICOM files from {len(uids)} different series (SeriesInstanceUID {', '.join(uids[:3])}"
                        f"{', ...' if len(uids) > 3 else ''}); put one series per folder")
    slices, zs, thick, spacing = [], [], [], []
    for f, d in dsets:
        nf = int(getattr(d, "NumberOfFrames", 1) or 1)
        px = _dicom_pixels(d, f).astype(np.float64)
        if nf == 1:
            px = px[None]
        shared = d.SharedFunctionalGroupsSequence[0] if "SharedFunctionalGroupsSequence" in d else None
        perframe = d.PerFrameFunctionalGroupsSequence if "PerFrameFunctionalGroupsSequence" in d else None
        normal = _dicom_normal(d, f)
        fg0 = perframe[0] if perframe is not None and len(perframe) else None
        for grp in (shared, fg0):  # enhanced multi-frame: shared or (first) per-frame groups
            if grp is not None and "PlaneOrientationSequence" in grp:
                normal = _dicom_normal(grp.PlaneOrientationSequence[0], f)
                break
        pm = d
        for grp in (shared, fg0):
            if grp is not None and "PixelMeasuresSequence" in grp:
                pm = grp.PixelMeasuresSequence[0]
                break
        if "PixelSpacing" not in pm:
            raise ScanError(f"{f}: no PixelSpacing (pixel size) in the DICOM header")
        spacing.append(tuple(float(v) for v in pm.PixelSpacing))
        thick.append(float(getattr(pm, "SliceThickness", 0) or 0))
        glob_rs = _rescale(d)
        if shared is not None and "PixelValueTransformationSequence" in shared:
            glob_rs = _rescale(shared.PixelValueTransformationSequence[0], glob_rs)
        for i in range(nf):
            rs = glob_rs
            pos = getattr(d, "ImagePositionPatient", None)
            if perframe is not None:
                fg = perframe[i]
                if "PlanePositionSequence" in fg:
                    pos = fg.PlanePositionSequence[0].ImagePositionPatient
                if "PixelValueTransformationSequence" in fg:
                    rs = _rescale(fg.PixelValueTransformationSequence[0], rs)
            if pos is None:
                raise ScanError(f"{f}: no ImagePositionPatient for frame {i}; cannot place the slice")
            zs.append(float(np.dot([float(v) for v in pos], normal)))
            slices.append(px[i] * rs[0] + rs[1])
    if len({s.shape for s in slices}) > 1:
        raise ScanError(f"{p}: DICOM slices differ in size {sorted({s.shape for s in slices})}")
    if len(set(spacing)) > 1:
        raise ScanError(f"{p}: DICOM slices differ in PixelSpacing {sorted(set(spacing))}")
    zs = np.asarray(zs)
    order = np.argsort(zs, kind="stable")
    if np.any(np.diff(zs[order]) == 0):
        raise ScanError(f"{p}: two DICOM slices share the same position; not one 3-D scan")
    data = np.stack(slices)[order]
    t = thick[0] if thick[0] > 0 else (float(np.median(np.diff(zs[order]))) if zs.size > 1 else 1.0)
    d0 = dsets[0][1]
    meta = {"format": "dicom", "source": str(p), "SeriesInstanceUID": uids[0],
            "SeriesDescription": str(getattr(d0, "SeriesDescription", "")),
            "Modality": str(getattr(d0, "Modality", ""))}
    return Scan(data, spacing[0], zs[order], t, meta)


def _int16_pixels(a):
    """``a`` stored as int16 with a rescale: (little-endian int16 array, slope, intercept);
    integer data that fits is stored as is."""
    a = np.asarray(a, dtype=np.float64)
    lo, hi = float(a.min()), float(a.max())
    if np.all(a == np.rint(a)) and lo >= -32768 and hi <= 32767:
        slope, inter = 1.0, 0.0
    else:
        inter = 0.5 * (hi + lo)
        slope = (hi - lo) / 65534.0 if hi > lo else 1.0
    return np.rint((a - inter) / slope).clip(-32768, 32767).astype("<i2"), slope, inter


def _dicom_base(scan: Scan, series_uid, study_uid, sop_class):
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    ds = Dataset()
    ds.file_meta = FileMetaDataset()
    ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds.file_meta.MediaStorageSOPClassUID = sop_class
    sop = generate_uid()
    ds.file_meta.MediaStorageSOPInstanceUID = sop
    ds.SOPClassUID = sop_class
    ds.SOPInstanceUID = sop
    ds.Modality = "MR"
    ds.SeriesInstanceUID = series_uid
    ds.StudyInstanceUID = study_uid
    ds.FrameOfReferenceUID = series_uid
    ds.SeriesDescription = str(scan.meta.get("SeriesDescription", "granmri scan"))[:64]
    ds.PatientName = "granmri"
    ds.PatientID = "granmri"
    ds.Rows, ds.Columns = scan.data.shape[1], scan.data.shape[2]
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated = 16
    ds.BitsStored = 16
    ds.HighBit = 15
    ds.PixelRepresentation = 1
    ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    return ds


def _fmt_ds(v):
    """A DICOM decimal string (at most 16 characters) as close to ``v`` as possible."""
    for prec in range(15, 0, -1):
        s = f"{v:.{prec}g}"
        if len(s) <= 16:
            return s
    return "0"


def _write_dicom(scan: Scan, p: Path):
    from pydicom.dataset import Dataset
    from pydicom.sequence import Sequence
    from pydicom.uid import generate_uid

    series_uid, study_uid = generate_uid(), generate_uid()
    n = scan.n_slices
    if p.name.lower().endswith(".dcm"):  # one multi-frame file
        ds = _dicom_base(scan, series_uid, study_uid, _ENH_MR_STORAGE)
        ds.NumberOfFrames = n
        raw, slope, inter = _int16_pixels(scan.data)
        shared = Dataset()
        pm = Dataset()
        pm.PixelSpacing = [_fmt_ds(v) for v in scan.pixel_size]
        pm.SliceThickness = _fmt_ds(scan.slice_thickness)
        shared.PixelMeasuresSequence = Sequence([pm])
        po = Dataset()
        po.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        shared.PlaneOrientationSequence = Sequence([po])
        pv = Dataset()
        pv.RescaleSlope = _fmt_ds(slope)
        pv.RescaleIntercept = _fmt_ds(inter)
        pv.RescaleType = "US"
        shared.PixelValueTransformationSequence = Sequence([pv])
        ds.SharedFunctionalGroupsSequence = Sequence([shared])
        frames = []
        for z in scan.slice_z:
            fg = Dataset()
            pp = Dataset()
            pp.ImagePositionPatient = [0, 0, _fmt_ds(z)]
            fg.PlanePositionSequence = Sequence([pp])
            frames.append(fg)
        ds.PerFrameFunctionalGroupsSequence = Sequence(frames)
        ds.PixelData = raw.tobytes()
        return atomic_write(p, lambda tmp: ds.save_as(tmp, enforce_file_format=True))
    # a folder of single-slice files, written in a temporary folder and renamed
    def fill(tmp):
        for i in range(n):
            ds = _dicom_base(scan, series_uid, study_uid, _MR_STORAGE)
            raw, slope, inter = _int16_pixels(scan.data[i])
            ds.InstanceNumber = i + 1
            ds.PixelSpacing = [_fmt_ds(v) for v in scan.pixel_size]
            ds.SliceThickness = _fmt_ds(scan.slice_thickness)
            ds.ImagePositionPatient = [0, 0, _fmt_ds(scan.slice_z[i])]
            ds.SliceLocation = _fmt_ds(scan.slice_z[i])
            ds.RescaleSlope = _fmt_ds(slope)
            ds.RescaleIntercept = _fmt_ds(inter)
            ds.PixelData = raw.tobytes()
            ds.save_as(tmp / f"slice_{i:04d}.dcm", enforce_file_format=True)

    atomic_write_dir(p, fill)
    return p


# ---- TIFF ----------------------------------------------------------------------------


def _sidecar(p: Path):
    for c in (p.with_suffix(".json"), p.with_name(p.name + ".json")):
        if c.is_file():
            return c
    return None


def _geometry_from(d, where):
    try:
        ps = [float(v) for v in d["pixel_size_mm"]]
        sz = [float(v) for v in d["slice_z_mm"]]
        t = float(d["slice_thickness_mm"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ScanError(f"{where}: geometry needs pixel_size_mm [row, col], slice_z_mm [...] and "
                        f"slice_thickness_mm ({type(exc).__name__}: {exc})") from None
    return ps, sz, t, d.get("meta", {})


def _read_tiff(p: Path) -> Scan:
    import tifffile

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
        raise ScanError(f"{p}: TIFF holds shape {arr.shape}; expected a stack of 2-D grey slices")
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
            raise ScanError(f"{p}: TIFF has no geometry (no granmri ImageDescription) and no JSON sidecar "
                            f"{p.with_suffix('.json').name} with pixel_size_mm, slice_z_mm, slice_thickness_mm")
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
    return Scan(arr.astype(np.float32), ps, sz, t, meta)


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


def _write_tiff(scan: Scan, p: Path, *, sidecar=False):
    import tifffile

    geom = {"pixel_size_mm": list(scan.pixel_size), "slice_z_mm": scan.slice_z.tolist(),
            "slice_thickness_mm": scan.slice_thickness}
    desc = json.dumps({"granmri": geom})

    def w(tmp):
        tifffile.imwrite(tmp, scan.data, description=desc, metadata=None, photometric="minisblack")

    out = atomic_write(p, w)
    if sidecar:
        write_text(p.with_suffix(".json"), json.dumps(geom, indent=1))
    return out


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


def read_experiment(path) -> dict:
    """Read and check ``experiment.toml`` (a file, or a folder holding it).

    Returns
    -------
    dict
        With keys ``step_mm`` (float), ``x_axis`` (str), ``walls_px`` (tuple or None),
        ``slice_z_mm`` (list or None), ``scans`` (list or None), ``meta`` (dict).
    """
    p = Path(path)
    if p.is_dir():
        p = p / "experiment.toml"
    d = read_document(p, "toml", ScanError, "no experiment.toml (slider step, x axis, slice heights)")
    known = {"step_mm", "x_axis", "walls_px", "slice_z_mm", "scans", "meta"}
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
    meta = d.get("meta", {})
    if not isinstance(meta, dict):
        raise ScanError(f"{p}: 'meta' must be a table")
    return dict(step_mm=float(step), x_axis=x_axis, walls_px=walls, slice_z_mm=sz, scans=scans, meta=meta)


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


def write_experiment(path, *, step_mm, x_axis="cols", walls_px=None, slice_z_mm=None, scans=None, meta=None):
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
                    v = json.dumps(v, default=_json_default)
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
    if exp["scans"] is not None:
        entries = [folder / s for s in exp["scans"]]
        for e in entries:
            if not e.exists():
                raise FileNotFoundError(f"{e}: listed in {folder / 'experiment.toml'} 'scans' but missing")
    else:
        entries = _scan_entries(folder)
    if not entries:
        raise ScanError(f"{folder}: experiment.toml found but no scans (.nii/.npz/.tif/.dcm files or scan folders)")
    sz = exp["slice_z_mm"]
    return ScanSeries(
        scans=tuple(entries),
        step=exp["step_mm"],
        x_axis=exp["x_axis"],
        walls_px=exp["walls_px"],
        slice_z=None if sz is None else np.asarray(sz, dtype=float),
        path=folder,
        meta=exp["meta"],
    )


def write_series(series: ScanSeries, folder, *, format="npz", names=None, progress=False, **kw):
    """Write every scan of ``series`` and its ``experiment.toml`` into ``folder``.

    Parameters
    ----------
    series : ScanSeries
    folder : str or Path
    format : str
        Scan format (one of :data:`FORMATS`).
    names : list of str, optional
        Scan file names (default ``scan_000<ext>``...).
    progress : bool
        Show a tqdm bar.
    **kw
        Passed to the npz writer (``dtype="uint8"`` quantises).

    Returns
    -------
    list of Path
        The scan paths.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if names is None:
        names = [f"scan_{i:03d}{_EXT[format]}" for i in range(len(series))]
    it = range(len(series))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"writing {format} scans", unit="scan")
    paths = []
    for i in it:
        scan = series.load(i)
        out = folder / names[i]
        if format == "npz":
            _write_npz(scan, out, **kw)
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
    )
    return paths
