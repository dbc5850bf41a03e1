"""NIfTI scans (``.nii`` / ``.nii.gz``) via nibabel; ``scl_slope``/``scl_inter`` applied.

The volume is (x, y, slice) = (col, row, slice); the slab thickness written by
:func:`write_nifti` travels in the header's ``descrip`` (``granmri:{"t": ...}``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from granmri.io._common import guarded, new_scan
from granmri.io.scan import Scan, ScanError
from granmri.report import atomic_write

__all__ = ["read_nifti", "write_nifti"]

_GEOM_TAG = "granmri:"


def _uniform_spacing(slice_z, where):
    z = np.asarray(slice_z, dtype=float)
    if z.size == 1:
        return 1.0
    dz = np.diff(z)
    if not np.allclose(dz, dz[0], rtol=1e-5, atol=1e-6) or dz[0] <= 0:
        raise ScanError(f"{where}: needs evenly spaced ascending slices, got slice_z {z.tolist()}")
    return float(dz[0])


@guarded("NIfTI")
def read_nifti(path, *, frame=None) -> Scan:
    """Read a ``.nii`` or ``.nii.gz`` scan; slices sorted by height along the slice normal.

    Parameters
    ----------
    path : str or Path
        A NIfTI-1 or NIfTI-2 file holding one 3-D (x, y, slice) volume (or a 2-D image).
    frame : int, optional
        Of a 4-D file (x, y, slice, volume): the volume to read (0-based).  None
        (default): a 4-D file with more than one volume is refused.

    Returns
    -------
    Scan
        ``data`` (slice, row = y, col = x) float32 with ``scl_slope``/``scl_inter``
        applied; ``pixel_size`` (row, col) = (pixdim[2], pixdim[1]) mm; ``slice_z``: the
        affine applied to each slice centre, projected on the slice normal (third
        affine column), mm; ``slice_thickness``: pixdim[3] mm (or the thickness
        written by :func:`write_nifti`), None for a 2-D image without pixdim[3].

    Raises
    ------
    FileNotFoundError, ScanError
        ScanError naming the file for anything that is not one image volume: CIFTI-2
        (a brain-model matrix, no image grid), 4-D files with several volumes and
        no ``frame``, 5-D and higher, NaN values, unreadable files.
    """
    import nibabel as nib

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such NIfTI file")
    try:
        img = nib.load(str(p))
    except Exception as exc:
        raise ScanError(f"{p}: cannot read NIfTI image ({type(exc).__name__}: {exc}); truncated or not NIfTI?") from None
    cifti = getattr(nib, "Cifti2Image", None)
    if cifti is not None and isinstance(img, cifti):
        try:
            intent = img.nifti_header.get_intent()[0]
        except Exception:
            intent = "unknown intent"
        raise ScanError(f"{p}: CIFTI-2 file ({intent}), not an image volume: it holds a {' x '.join(map(str, img.shape))} "
                        "matrix over brain models, no image grid; expected a NIfTI (x, y, slice) volume")
    if not isinstance(img, (nib.Nifti1Image, nib.Nifti2Image)):
        raise ScanError(f"{p}: {type(img).__name__}, not a NIfTI image; expected a NIfTI-1 or NIfTI-2 volume")
    shape = tuple(int(v) for v in img.shape)
    kind = "NIfTI-2" if isinstance(img, nib.Nifti2Image) else "NIfTI"
    if len(shape) == 4 and (shape[3] > 1 or frame is not None):
        if frame is None:
            raise ScanError(f"{p}: 4-D {kind} with {shape[3]} volumes (shape {shape}); expected one 3-D (x, y, slice) "
                            f"volume: select one with read_scan(path, frame=k), k = 0 ... {shape[3] - 1}")
        if isinstance(frame, bool) or not isinstance(frame, (int, np.integer)) or not 0 <= int(frame) < shape[3]:
            raise ScanError(f"{p}: frame={frame!r}: expected a volume index 0 ... {shape[3] - 1} of this 4-D {kind}")
        vol = int(frame)
    elif frame is not None:
        raise ScanError(f"{p}: frame={frame!r} given, but this {kind} image of shape {shape} has no volumes to "
                        "select from (frame= selects a volume of a 4-D NIfTI)")
    else:
        vol = None
    if len(shape) > 4 or len(shape) < 2:
        raise ScanError(f"{p}: {len(shape)}-D {kind} image of shape {shape}; expected a 3-D (x, y, slice) volume")
    try:
        dataobj = img.dataobj if vol is None else img.dataobj[..., vol]
        arr = np.asarray(dataobj, dtype=np.float64)  # applies scl_slope / scl_inter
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
    pixdim = [float(v) for v in hdr["pixdim"][1:4]]
    aff = img.affine
    normal = aff[:3, 2] / np.linalg.norm(aff[:3, 2])
    k = np.arange(arr.shape[2])
    centres = (aff[:3, :3] @ np.vstack([np.zeros_like(k), np.zeros_like(k), k])).T + aff[:3, 3]
    slice_z = np.round(centres @ normal, 6)  # the header holds float32: keep 1e-6 mm
    descrip = hdr["descrip"].tobytes().split(b"\0")[0].decode("latin-1", "replace")
    zooms = hdr.get_zooms()
    thickness = float(zooms[2]) if len(zooms) > 2 else (pixdim[2] if pixdim[2] > 0 else None)
    if descrip.startswith(_GEOM_TAG):
        try:
            t = json.loads(descrip[len(_GEOM_TAG):])["t"]
            thickness = None if t is None else float(t)
        except (ValueError, KeyError, TypeError):
            pass
    data = arr.transpose(2, 1, 0)  # (i=x, j=y, k=slice) -> (slice, row=y, col=x)
    order = np.argsort(slice_z, kind="stable")
    meta = {"format": "nifti", "file": str(p), "descrip": descrip,
            "scl_slope": _float_or_none(hdr["scl_slope"]), "scl_inter": _float_or_none(hdr["scl_inter"])}
    if vol is not None:
        meta["frame"] = vol
    ps = (float(f"{float(zooms[1]):.7g}"), float(f"{float(zooms[0]):.7g}"))  # float32 -> shortest decimal
    return new_scan(p, data[order], ps, slice_z[order], thickness, meta)


def _float_or_none(v):
    v = float(v)
    return v if math.isfinite(v) else None


def write_nifti(scan: Scan, path) -> Path:
    """Write ``scan`` as float32 NIfTI (gzipped if the name ends in ``.gz``), atomically;
    needs evenly spaced ascending slices.  Returns the path."""
    import nibabel as nib

    p = Path(path)
    dz = _uniform_spacing(scan.slice_z, p)
    arr = np.ascontiguousarray(scan.data.transpose(2, 1, 0))
    aff = np.diag([scan.pixel_size[1], scan.pixel_size[0], dz, 1.0])
    aff[2, 3] = scan.slice_z[0]
    img = nib.Nifti1Image(arr, aff)
    img.set_data_dtype(np.float32)
    img.header.set_xyzt_units("mm")
    img.header["descrip"] = (_GEOM_TAG + json.dumps({"t": scan.slice_thickness}))[:79].encode()  # t may be null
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
