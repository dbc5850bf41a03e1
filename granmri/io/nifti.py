"""NIfTI scans (``.nii`` / ``.nii.gz``) via nibabel; ``scl_slope``/``scl_inter`` applied.

The volume is (x, y, slice) = (col, row, slice); the slab thickness written by
:func:`write_nifti` travels in the header's ``descrip`` (``granmri:{"t": ...}``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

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


def read_nifti(path) -> Scan:
    """Read a ``.nii`` or ``.nii.gz`` scan; slices sorted by height along the slice normal."""
    import nibabel as nib

    p = Path(path)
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
