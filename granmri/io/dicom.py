"""DICOM scans via pydicom: a folder of single-slice files or one (enhanced, multi-frame)
``.dcm`` file; RescaleSlope/Intercept applied; slices sorted by position along the normal."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from granmri.io.scan import Scan, ScanError
from granmri.report import atomic_write, atomic_write_dir

__all__ = ["read_dicom", "write_dicom"]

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


def read_dicom(path) -> Scan:
    """Read a DICOM series folder (foreign files skipped; one series only) or one DICOM file."""
    import pydicom

    p = Path(path)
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


def write_dicom(scan: Scan, path) -> Path:
    """Write ``scan`` as int16 DICOM with a rescale (integer data that fits stored as is),
    atomically: a path ending in ``.dcm`` gets one enhanced multi-frame file, any other
    path a folder of single-slice files.  Returns the path."""
    from pydicom.dataset import Dataset
    from pydicom.sequence import Sequence
    from pydicom.uid import generate_uid

    p = Path(path)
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
