"""DICOM scans via pydicom: a folder of single-slice files or one (enhanced, multi-frame)
``.dcm`` file; RescaleSlope/Intercept applied; slices sorted by position along the normal.

Read: MR images, enhanced multi-frame images (functional groups per frame or shared),
parametric maps (``FloatPixelData`` / ``DoubleFloatPixelData``) and Siemens mosaics
(tiled from the CSA header, read with :mod:`nibabel.nicom.csareader`).  Refused with
the reason: several series, slices of several orientations (localizers, radial
slices), several images at one position (echoes, phases, repetitions), frames
without pixel size or position, a mosaic whose pixel data cannot hold its images.
A missing or empty SliceThickness gives ``slice_thickness`` None (nothing invented).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from granmri.io._common import guarded, new_scan
from granmri.io.scan import Scan, ScanError
from granmri.report import atomic_write, atomic_write_dir

__all__ = ["read_dicom", "write_dicom"]

_MR_STORAGE = "1.2.840.10008.5.1.4.1.1.4"
_ENH_MR_STORAGE = "1.2.840.10008.5.1.4.1.1.4.1"
_KINDS = {_MR_STORAGE: "MR image", _ENH_MR_STORAGE: "Enhanced MR image",
          "1.2.840.10008.5.1.4.1.1.30": "Parametric map", "1.2.840.10008.5.1.4.1.1.7": "Secondary capture image"}
_PIXEL_KEYS = ("PixelData", "FloatPixelData", "DoubleFloatPixelData")
# header fields that tell apart several images at one slice position
_DISTINGUISH = ("EchoNumbers", "EchoTime", "ImageType", "TemporalPositionIdentifier", "AcquisitionNumber",
                "TriggerTime", "InversionTime", "DiffusionBValue", "SeriesNumber",
                # per frame of an enhanced multi-frame file
                "EffectiveEchoTime", "TemporalPositionIndex", "StackID", "FrameType")


# what frame= may name: aliases -> header fields (the first that varies is used), in the
# order an int frame= picks the field that tells apart images at one position
_SELECT = {"ECHO": ("EchoNumbers", "EffectiveEchoTime", "EchoTime"),
           "PHASE": ("TemporalPositionIdentifier", "TemporalPositionIndex", "TriggerTime"),
           "TEMPORAL": ("TemporalPositionIdentifier", "TemporalPositionIndex", "TriggerTime"),
           "REPETITION": ("AcquisitionNumber", "TemporalPositionIdentifier", "TemporalPositionIndex"),
           "INVERSION": ("InversionTime",), "DIFFUSION": ("DiffusionBValue",)}
_SELECT_ORDER = ("EchoNumbers", "EffectiveEchoTime", "EchoTime", "TemporalPositionIdentifier", "TemporalPositionIndex",
                 "TriggerTime", "AcquisitionNumber", "InversionTime", "DiffusionBValue")


def _value_key(v):
    try:
        return (0, float(v), "")
    except (TypeError, ValueError):
        return (1, 0.0, str(v))


def _unique_positions(frames):
    zs = [fr["z"] for fr in frames]
    return len(set(zs)) == len(zs)


def _select_frames(frames, frame, where):
    """The frames selected by ``frame`` (see :func:`read_dicom`) and the selection {field: value}."""
    if isinstance(frame, bool) or not isinstance(frame, (int, np.integer, dict)):
        raise ScanError(f"{where}: frame must be None, an int or a dict {{field: index}}, got {frame!r}")
    varying = [k for k in _SELECT_ORDER if len({fr["tags"].get(k) for fr in frames}) > 1
               and all(k in fr["tags"] for fr in frames)]
    if not varying and _unique_positions(frames):
        raise ScanError(f"{where}: frame={frame!r} given, but this DICOM scan has no frame groups to select from: "
                        f"one image per slice position ({len(frames)} images, no echoes, phases or repetitions)")
    if isinstance(frame, dict):
        if len(frame) != 1:
            raise ScanError(f"{where}: frame={frame!r}: name one header field (for example {{'echo': 1}})")
        (name, index), = frame.items()
        key = str(name).strip()
        cands = _SELECT.get(key.upper(), next(((k,) for k in _SELECT_ORDER if k.lower() == key.lower()), ()))
        field = next((k for k in cands if k in varying), None)
        if field is None:
            raise ScanError(f"{where}: frame={frame!r}: {name!r} does not tell these DICOM images apart (fields that "
                            f"vary: {varying or 'none'}; names: echo, phase, repetition, inversion, diffusion or a "
                            "field name)")
    else:
        index = frame
        sep = [k for k in varying if all(_unique_positions([fr for fr in frames if fr["tags"][k] == v])
                                         for v in {fr["tags"][k] for fr in frames})]
        if not sep:
            raise ScanError(f"{where}: frame={frame}: no header field tells apart the images at one position "
                            f"(fields that vary: {varying or 'none'})")
        field = sep[0]
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
        raise ScanError(f"{where}: frame={frame!r}: the index must be an integer, got {index!r}")
    values = sorted({fr["tags"][field] for fr in frames}, key=_value_key)
    if not 0 <= int(index) < len(values):
        raise ScanError(f"{where}: frame={frame!r}: {field} index {index} out of range 0 ... {len(values) - 1} "
                        f"(values {values})")
    v = values[int(index)]
    return [fr for fr in frames if fr["tags"][field] == v], {field: v}


def _kind(ds):
    return _KINDS.get(str(getattr(ds, "SOPClassUID", "")), "DICOM image")


def _orientation(obj, where):
    """ImageOrientationPatient (row and column direction cosines, 6 values) or None."""
    iop = getattr(obj, "ImageOrientationPatient", None)
    if iop is None:
        return None
    iop = np.asarray([float(v) for v in iop])
    if iop.size != 6 or not np.all(np.isfinite(iop)):
        raise ScanError(f"{where}: ImageOrientationPatient must have 6 finite values, got {list(iop)}")
    return iop


def _normal(iop):
    n = np.cross(iop[:3], iop[3:])
    return n / np.linalg.norm(n)


def _rescale(obj, default=(1.0, 0.0)):
    s = getattr(obj, "RescaleSlope", None)
    i = getattr(obj, "RescaleIntercept", None)
    return (float(s) if s is not None else default[0], float(i) if i is not None else default[1])


def _thickness(pm):
    """SliceThickness in mm, or None when absent, empty or not positive."""
    t = getattr(pm, "SliceThickness", None)
    if t is None or str(t).strip() == "":
        return None
    t = float(t)
    return t if math.isfinite(t) and t > 0 else None


def _dicom_pixels(ds, where):
    try:
        return ds.pixel_array
    except Exception as exc:
        raise ScanError(f"{where}: cannot decode DICOM pixel data ({type(exc).__name__}: {exc})") from None


def _group(fg, shared, key):
    """The first item of functional group sequence ``key`` of a frame (per-frame first,
    then shared), or None."""
    for grp in (fg, shared):
        if grp is not None and key in grp and len(grp[key].value):
            return grp[key].value[0]
    return None


def _is_mosaic(ds):
    it = getattr(ds, "ImageType", None)
    return it is not None and "MOSAIC" in [str(v).upper() for v in (it if not isinstance(it, str) else [it])]


def _mosaic_tiles(ds, px, f):
    """Tile a Siemens mosaic (one 2-D image holding n slices in a ceil(sqrt(n))-square
    grid, row-major) from its CSA header: (tiles (n, rows, cols), slice normal of
    the CSA header, slice spacing mm)."""
    from nibabel.nicom import csareader

    try:
        csa = csareader.get_csa_header(ds)
        n = csareader.get_n_mosaic(csa) if csa is not None else None
        csa_normal = csareader.get_slice_normal(csa) if csa is not None else None
    except Exception as exc:
        raise ScanError(f"{f}: Siemens mosaic (ImageType MOSAIC) with an unreadable CSA header "
                        f"({type(exc).__name__}: {exc}); cannot tile it") from None
    if not n:
        raise ScanError(f"{f}: Siemens mosaic (ImageType MOSAIC) without NumberOfImagesInMosaic in the CSA "
                        "image header; cannot tell how many slices it holds")
    n = int(n)
    m = int(math.ceil(math.sqrt(n)))
    rows, cols = px.shape
    am = [int(v) for v in getattr(ds, "AcquisitionMatrix", []) or [] if int(v)]
    tile = " x ".join(map(str, am)) if len(am) == 2 else f"{rows // m} x {cols // m}"
    if rows % m or cols % m or (len(am) == 2 and sorted(am) != sorted((rows // m, cols // m))):
        raise ScanError(f"{f}: Siemens mosaic whose {rows} x {cols} pixel data cannot hold {n} images of {tile} "
                        f"(CSA NumberOfImagesInMosaic {n}: a {m} x {m} grid; AcquisitionMatrix "
                        f"{list(getattr(ds, 'AcquisitionMatrix', []))}); expected {m} x {m} tiles of {tile}")
    r, c = rows // m, cols // m
    tiles = px.reshape(m, r, m, c).transpose(0, 2, 1, 3).reshape(m * m, r, c)[:n]
    spacing = getattr(ds, "SpacingBetweenSlices", None)
    if spacing is None or str(spacing).strip() == "":
        spacing = getattr(ds, "SliceThickness", None)
    if spacing is None or str(spacing).strip() == "" or not float(spacing) > 0:
        raise ScanError(f"{f}: Siemens mosaic of {n} images without SpacingBetweenSlices or SliceThickness; "
                        "cannot place its slices")
    return tiles, (None if csa_normal is None else np.asarray(csa_normal, dtype=float)), float(spacing)


def _frames(f, d):
    """The frames of one DICOM dataset: list of dicts (image, z, orientation, spacing,
    thickness, tags) in file order."""
    nf = int(getattr(d, "NumberOfFrames", 1) or 1)
    kind = _kind(d)
    shared = d.SharedFunctionalGroupsSequence[0] if "SharedFunctionalGroupsSequence" in d and \
        len(d.SharedFunctionalGroupsSequence) else None
    perframe = d.PerFrameFunctionalGroupsSequence if "PerFrameFunctionalGroupsSequence" in d else None
    if perframe is not None and len(perframe) != nf:
        raise ScanError(f"{f}: {kind} with {nf} frames but {len(perframe)} per-frame functional groups")
    px = _dicom_pixels(d, f)
    px = px.astype(np.float32 if px.dtype == np.float32 else np.float64)
    if nf == 1:
        px = px.reshape((1,) + px.shape[-2:]) if px.ndim == 2 else px
    if px.ndim != 3 or px.shape[0] != nf:
        raise ScanError(f"{f}: {kind} pixel data of shape {px.shape}; expected {nf} grey 2-D frame(s) "
                        f"(SamplesPerPixel {getattr(d, 'SamplesPerPixel', '?')})")
    # pixel size, orientation, position of every frame (per-frame group, shared group, top level)
    pms, iops, poss, rss = [], [], [], []
    glob_rs = _rescale(d)
    pv_shared = _group(None, shared, "PixelValueTransformationSequence")
    if pv_shared is not None:
        glob_rs = _rescale(pv_shared, glob_rs)
    for i in range(nf):
        fg = perframe[i] if perframe is not None else None
        pm = _group(fg, shared, "PixelMeasuresSequence")
        pms.append(pm if pm is not None else (d if "PixelSpacing" in d else None))
        po = _group(fg, shared, "PlaneOrientationSequence")
        iops.append(_orientation(po if po is not None else d, f))
        pp = _group(fg, shared, "PlanePositionSequence")
        pos = getattr(pp if pp is not None else d, "ImagePositionPatient", None)
        poss.append(None if pos is None else np.asarray([float(v) for v in pos]))
        pv = _group(fg, None, "PixelValueTransformationSequence")
        rss.append(_rescale(pv, glob_rs) if pv is not None else glob_rs)
    no_ps = any(pm is None or "PixelSpacing" not in pm for pm in pms)
    no_pos = any(p is None for p in poss)
    multi = nf > 1 or perframe is not None
    if no_ps and no_pos and multi:
        raise ScanError(f"{f}: no PixelSpacing (pixel size) in the DICOM header: {kind} with {nf} frames without "
                        "PixelMeasures/PlanePosition functional groups; no pixel size or slice positions "
                        "(expected PixelSpacing and ImagePositionPatient per frame or shared)")
    if no_ps:
        where = f"{kind} without a PixelMeasures functional group" if multi else kind
        raise ScanError(f"{f}: no PixelSpacing (pixel size) in the DICOM header ({where})")
    if no_pos:
        i = next(i for i, p in enumerate(poss) if p is None)
        raise ScanError(f"{f}: no ImagePositionPatient for frame {i} ({kind}); cannot place the slice")
    if any(o is None for o in iops):
        raise ScanError(f"{f}: no ImageOrientationPatient ({kind}); cannot tell the slice normal")
    tags = {k: str(getattr(d, k)) for k in _DISTINGUISH if k in d}
    out = []
    if _is_mosaic(d):
        if nf != 1:
            raise ScanError(f"{f}: Siemens mosaic with {nf} frames; expected one mosaic image")
        tiles, csa_normal, spacing = _mosaic_tiles(d, px[0], f)
        n_iop = _normal(iops[0])
        step = spacing * (float(np.dot(csa_normal, n_iop)) if csa_normal is not None else 1.0)
        z0 = float(np.dot(poss[0], n_iop))
        for k, t in enumerate(tiles):
            out.append(dict(image=t * rss[0][0] + rss[0][1], z=z0 + k * step, iop=iops[0],
                            spacing=tuple(float(v) for v in pms[0].PixelSpacing), thickness=_thickness(pms[0]),
                            tags=dict(tags, mosaic_tile=str(k)), file=f))
        return out
    for i in range(nf):
        rs = rss[i]
        img = px[i] if rs == (1.0, 0.0) else px[i] * rs[0] + rs[1]
        ftags = tags
        if nf > 1:
            ftags = dict(tags, frame=str(i))
            fg = perframe[i] if perframe is not None else None
            for key, attrs in (("MREchoSequence", ("EffectiveEchoTime",)),
                               ("FrameContentSequence", ("TemporalPositionIndex", "StackID")),
                               ("MRImageFrameTypeSequence", ("FrameType",))):
                item = _group(fg, shared, key)
                for a in attrs:
                    if item is not None and a in item:
                        ftags[a] = str(getattr(item, a))
        out.append(dict(image=img, z=float(np.dot(poss[i], _normal(iops[i]))), iop=iops[i],
                        spacing=tuple(float(v) for v in pms[i].PixelSpacing), thickness=_thickness(pms[i]),
                        tags=ftags, file=f))
    return out


def _orientation_groups(iops, atol=1e-4):
    """Indices of the distinct orientations (within ``atol``) of each frame, and their representatives."""
    reps, which = [], []
    for o in iops:
        for j, r in enumerate(reps):
            if np.allclose(o, r, atol=atol, rtol=0):
                which.append(j)
                break
        else:
            reps.append(o)
            which.append(len(reps) - 1)
    return np.asarray(which), reps


def _fmt_vec(v):
    return "(" + ", ".join(f"{x:.3g}" for x in (0.0 + np.round(v, 3))) + ")"


@guarded("DICOM")
def read_dicom(path, *, frame=None) -> Scan:
    """Read a DICOM series folder (foreign files skipped; one series only) or one DICOM file.

    Parameters
    ----------
    path : str or Path
        A DICOM file (single-slice, enhanced multi-frame, parametric map or Siemens
        mosaic) or a folder of the single-slice files of one series.
    frame : None, int or dict, optional
        Which images make the scan when several share a slice position (echoes,
        cardiac phases, repetitions): ``{field: i}`` selects the i-th (0-based) of the
        sorted distinct values of a header field, named as in the header
        (``"EchoNumbers"``, ``"EffectiveEchoTime"``, ``"TemporalPositionIdentifier"``,
        ...) or by an alias (``"echo"``, ``"phase"``, ``"repetition"``,
        ``"inversion"``, ``"diffusion"``: the first such field that varies); an int:
        the index into the field that tells apart the images at one position.  None
        (default): images at one position are refused, naming the fields to select by.

    Returns
    -------
    Scan
        ``data`` (slices, rows, cols) float32 with RescaleSlope/Intercept applied (per
        frame where given); ``pixel_size`` (row, col) mm from PixelSpacing;
        ``slice_z`` mm: ImagePositionPatient along the slice normal (row x column
        direction cosines), ascending; ``slice_thickness`` mm from SliceThickness, None
        when absent or empty.

    Raises
    ------
    FileNotFoundError, ScanError
        ScanError naming the file and the reason for anything that is not one slice
        stack (see the module docstring); no other exception leaves this reader.
    """
    import pydicom

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such DICOM file or folder")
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
    images = [(f, d) for f, d in dsets if any(k in d for k in _PIXEL_KEYS)]
    if not images:
        what = f"{len(dsets)} DICOM file(s) without pixel data" if dsets else "no DICOM files"
        raise ScanError(f"{p}: no DICOM images (files with PixelData, FloatPixelData or DoubleFloatPixelData): {what}")
    dsets = images
    uids = sorted({str(getattr(d, "SeriesInstanceUID", "")) for _, d in dsets})
    if len(uids) > 1:
        raise ScanError(f"{p}: DICOM files from {len(uids)} different series (SeriesInstanceUID {', '.join(uids[:3])}"
                        f"{', ...' if len(uids) > 3 else ''}); put one series per folder")
    mosaics = [f for f, d in dsets if _is_mosaic(d)]
    if mosaics and len(dsets) > 1:
        raise ScanError(f"{p}: {len(dsets)} DICOM images of which {len(mosaics)} Siemens mosaics (each one volume: "
                        "a time or diffusion series); expected one mosaic file or one slice stack")
    frames = [fr for f, d in dsets for fr in _frames(f, d)]
    selected = None
    if frame is not None:
        frames, selected = _select_frames(frames, frame, p)
    d0 = dsets[0][1]
    desc = str(getattr(d0, "SeriesDescription", "") or "")
    which, reps = _orientation_groups([fr["iop"] for fr in frames])
    if len(reps) > 1:
        normals = [_normal(r) for r in reps]
        ortho = len(reps) == 3 and all(abs(float(np.dot(normals[a], normals[b]))) < 1e-3
                                       for a in range(3) for b in range(a))
        raise ScanError(f"{p}: {len(reps)} slice orientations in one DICOM series ('{desc}'; slice normals "
                        f"{', '.join(_fmt_vec(n) for n in normals[:8])}{', ...' if len(reps) > 8 else ''})"
                        f"{': a localizer (three orthogonal planes)' if ortho else ''}; not one slice stack: "
                        "expected parallel slices of one orientation")
    shapes = sorted({fr["image"].shape for fr in frames})
    if len(shapes) > 1:
        raise ScanError(f"{p}: DICOM slices differ in size {shapes}; expected one slice stack of one size")
    spacing = sorted({fr["spacing"] for fr in frames})
    if len(spacing) > 1:
        raise ScanError(f"{p}: DICOM slices differ in PixelSpacing {spacing}; expected one pixel size")
    thick = {fr["thickness"] for fr in frames}
    if len(thick) > 1:
        raise ScanError(f"{p}: DICOM slices differ in SliceThickness "
                        f"{sorted(thick, key=lambda t: -1 if t is None else t)} (None: absent or empty); "
                        "expected one slice thickness")
    zs = np.asarray([fr["z"] for fr in frames])
    order = np.argsort(zs, kind="stable")
    dup = np.flatnonzero(np.diff(zs[order]) == 0)
    if dup.size:
        z = zs[order][dup[0]]
        same = [frames[i] for i in order if zs[i] == z]
        differ = [k for k in _DISTINGUISH + ("frame",)
                  if len({fr["tags"].get(k) for fr in same}) > 1]
        why = (f", differing in {', '.join(differ)}: several echoes, phases or repetitions of one slice stack"
               if differ else "")
        names = sorted({fr["file"].name for fr in same})
        sel = [k for k in _SELECT_ORDER if k in differ]
        how = (f"; select one with read_scan(path, frame={{'{sel[0]}': i}}), i = 0 ... "
               f"{len({fr['tags'].get(sel[0]) for fr in frames}) - 1}" if sel and selected is None else "")
        raise ScanError(f"{p}: {len(same)} DICOM images share the same position z = {z:.4f} mm "
                        f"({', '.join(names[:4])}{', ...' if len(names) > 4 else ''}){why}; not one 3-D scan: "
                        "expected one image per slice position (put each echo, phase or repetition in its own "
                        f"folder){how}")
    dtype = np.float32 if all(fr["image"].dtype == np.float32 for fr in frames) else np.float64
    data = np.stack([frames[i]["image"] for i in order]).astype(dtype, copy=False)
    meta = {"format": "dicom", "source": str(p), "SeriesInstanceUID": uids[0],
            "SeriesDescription": desc, "Modality": str(getattr(d0, "Modality", "")),
            "SOPClassUID": str(getattr(d0, "SOPClassUID", "")), "kind": _kind(d0)}
    if mosaics:
        meta["mosaic_images"] = len(frames)
    if selected is not None:
        meta["frame"] = selected
    return new_scan(p, data, spacing[0], zs[order], next(iter(thick)), meta)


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
        if scan.slice_thickness is not None:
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
            if scan.slice_thickness is not None:
                ds.SliceThickness = _fmt_ds(scan.slice_thickness)
            ds.ImagePositionPatient = [0, 0, _fmt_ds(scan.slice_z[i])]
            ds.SliceLocation = _fmt_ds(scan.slice_z[i])
            ds.RescaleSlope = _fmt_ds(slope)
            ds.RescaleIntercept = _fmt_ds(inter)
            ds.PixelData = raw.tobytes()
            ds.save_as(tmp / f"slice_{i:04d}.dcm", enforce_file_format=True)

    atomic_write_dir(p, fill)
    return p
