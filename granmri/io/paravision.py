"""Bruker ParaVision scan folders: ``<scan>/pdata/N/2dseq`` decoded with ``visu_pars``.

A scan folder, its ``pdata/N`` folder or the ``2dseq``/``visu_pars`` file names the
scan; the parameter files are JCAMP-DX (:mod:`granmri.io.jcamp`).
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from granmri.io.jcamp import JcampError, read_jcamp, write_jcamp
from granmri.io._common import guarded, new_scan
from granmri.io.scan import Scan, ScanError
from granmri.report import atomic_write_dir

__all__ = ["read_paravision", "write_paravision", "write_paravision_frames", "ParaVisionHeader", "FrameGeometry",
           "read_frame_geometry", "is_paravision_dir", "resolve_pdata", "WORD_TYPES", "BYTE_ORDERS"]


def _pdata_dirs(p: Path):
    pd = p / "pdata"
    if not pd.is_dir():
        return []
    return sorted((d for d in pd.iterdir() if d.is_dir() and d.name.isdigit()), key=lambda d: int(d.name))


def is_paravision_dir(p) -> bool:
    """True if ``p`` looks like a ParaVision scan folder or a pdata/N folder."""
    p = Path(p)
    if (p / "2dseq").exists() or (p / "visu_pars").exists():
        return True
    return bool(_pdata_dirs(p)) or (p / "acqp").exists() or (p / "method").exists()


# VisuCoreWordType -> numpy dtype code; VisuCoreByteOrder -> numpy byte-order character
WORD_TYPES = {
    "_16BIT_SGN_INT": "i2",
    "_32BIT_SGN_INT": "i4",
    "_8BIT_UNSGN_INT": "u1",
    "_32BIT_FLOAT": "f4",
}
BYTE_ORDERS = {"littleEndian": "<", "bigEndian": ">"}


def resolve_pdata(path) -> Path:
    """The ``pdata/N`` folder holding ``2dseq`` and ``visu_pars`` for a scan folder,
    a pdata/N folder, or a ``2dseq``/``visu_pars`` file (lowest N if several).  A scan
    folder that holds its own ``visu_pars`` (ParaVision 6 and later) but no ``2dseq``
    resolves to its ``pdata/N``."""
    p = Path(path)
    if p.is_file() and p.name in ("2dseq", "visu_pars"):
        return p.parent
    dirs = _pdata_dirs(p)
    # a scan folder may hold its own visu_pars (PV 6 and later): the data are in pdata/N
    if (p / "2dseq").exists() or ((p / "visu_pars").exists() and not dirs):
        return p
    if dirs:
        return dirs[0]
    if (p / "pdata").is_dir():
        raise FileNotFoundError(f"{p / 'pdata'}: no reconstruction folder pdata/N (with 2dseq and visu_pars)")
    raise FileNotFoundError(f"{p}: not a ParaVision scan folder (no pdata/N/2dseq, no 2dseq here)")


def _get(vp, key, where, default=None, required=True):
    if key in vp:
        return vp[key]
    if required and default is None:
        raise ScanError(f"{where}: missing parameter {key}")
    return default


def _per_frame(v, n, key, where):
    a = np.atleast_1d(np.asarray(v, dtype=float)).ravel()
    if a.size == 1:
        return np.repeat(a, n)
    if a.size != n:
        raise ScanError(f"{where}: {key} has {a.size} values, expected 1 or one per frame ({n})")
    return a


# names of the frame groups in refusals; "repetition" is accepted for FG_CYCLE in frame=
_GROUP_WHAT = {"FG_ECHO": "echo images", "FG_CYCLE": "repetitions", "FG_MOVIE": "movie frames",
               "FG_DIFFUSION": "diffusion images", "FG_COMPLEX": "complex parts", "FG_IRMODE": "inversion times",
               "FG_ISA": "ISA results", "FG_DTI": "diffusion tensor images", "FG_CARDIAC_MOVIE": "cardiac phases"}
_ALIASES = {"REPETITION": "FG_CYCLE", "REPETITIONS": "FG_CYCLE", "CYCLE": "FG_CYCLE", "ECHOES": "FG_ECHO"}


def _frame_groups(vp, nframes, w):
    """VisuFGOrderDesc as a list of (length, group id, comment), innermost (fastest) first."""
    groups = vp.get("VisuFGOrderDesc", [])
    if isinstance(groups, tuple):
        groups = [groups]
    if not isinstance(groups, list):
        raise ScanError(f"{w}: malformed VisuFGOrderDesc {groups!r}; expected (length, <FG_...>, <comment>, start, count)")
    out = []
    for g in groups:
        if not (isinstance(g, tuple) and len(g) >= 2):
            raise ScanError(f"{w}: malformed VisuFGOrderDesc entry {g!r}; expected (length, <FG_...>, <comment>, start, count)")
        out.append((int(g[0]), str(g[1]), str(g[2]) if len(g) > 2 else ""))
    if out and int(np.prod([g[0] for g in out])) != nframes:
        raise ScanError(f"{w}: VisuFGOrderDesc lengths {[g[0] for g in out]} do not multiply to "
                        f"VisuCoreFrameCount {nframes}")
    ids = [g[1] for g in out if g[0] > 1]
    if len(set(ids)) != len(ids):
        raise ScanError(f"{w}: VisuFGOrderDesc names a frame group twice ({ids}); cannot tell the frames apart")
    return out


def _group_key(k, ids, frame, w):
    key = str(k).strip().upper()
    key = _ALIASES.get(key, key if key.startswith("FG_") else "FG_" + key)
    if key not in ids:
        raise ScanError(f"{w}: frame={frame!r} names {k!r}, but this scan's frame groups are {ids} (VisuFGOrderDesc)")
    return key


def _select_frames(groups, nframes, frame, w):
    """Indices of the frames selected by ``frame`` (see :func:`read_paravision`) and the
    selection as {group id: index}."""
    selectable = [g for g in groups if g[0] > 1 and g[1] != "FG_SLICE"]
    ids = [g[1] for g in groups]
    if frame is None:
        sel = {}
    elif isinstance(frame, (int, np.integer)) and not isinstance(frame, bool):
        if len(selectable) != 1:
            raise ScanError(f"{w}: frame={frame} is an index into the one non-slice frame group, but this scan has "
                            f"{len(selectable)} ({[g[1] for g in selectable]}); pass frame={{'FG_...': i, ...}}")
        sel = {selectable[0][1]: int(frame)}
    elif isinstance(frame, dict):
        sel = {}
        for k, v in frame.items():
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ScanError(f"{w}: frame={frame!r}: the index of {k!r} must be an integer, got {v!r}")
            sel[_group_key(k, ids, frame, w)] = int(v)
    else:
        raise ScanError(f"{w}: frame must be None, an int or a dict {{frame group: index}}, got {frame!r}")
    for n, gid, _ in groups:
        if gid in sel and not 0 <= sel[gid] < n:
            raise ScanError(f"{w}: frame={frame!r}: {gid} index {sel[gid]} out of range 0 ... {n - 1}")
    missing = [g for g in selectable if g[1] not in sel]
    if missing:
        n, gid, comment = missing[0]
        what = comment or _GROUP_WHAT.get(gid, "frames")
        more = f"; also to select: {[g[1] for g in missing[1:]]}" if len(missing) > 1 else ""
        raise ScanError(f"{w}: frame group {gid} of length {n} ({what}); a Scan is one slice stack: select one with "
                        f"read_scan(path, frame={{'{gid}': i}}), i = 0 ... {n - 1}{more}")
    idx = np.arange(nframes)
    keep = np.ones(nframes, dtype=bool)
    stride = 1
    for n, gid, _ in groups:
        if gid in sel:
            keep &= (idx // stride) % n == sel[gid]
        stride *= n
    return idx[keep], sel


def _exchanged(t, dim):
    """The dimensions (0-based, VisuCoreSize order) that VisuCoreTransposition ``t``
    exchanges: t < dim exchanges t - 1 and t, t = dim exchanges 0 and dim - 1."""
    return (0, dim - 1) if t >= dim else (t - 1, t)


def _untranspose(frame, size, t):
    """One frame of 2dseq (flat) as a C array of shape ``size[::-1]``: a frame with
    VisuCoreTransposition ``t`` is stored with two dimensions exchanged, so it is read in
    its stored shape and swapped back."""
    dim = len(size)
    if t == 0:
        return frame.reshape(tuple(size[::-1]))
    a, b = _exchanged(t, dim)
    stored = list(size)
    stored[a], stored[b] = stored[b], stored[a]
    return np.swapaxes(frame.reshape(tuple(stored[::-1])), dim - 1 - a, dim - 1 - b)


def _distinct(rows, atol):
    """Representatives of the distinct rows (within ``atol``) of a 2-D array."""
    reps = []
    for r in rows:
        if not any(np.allclose(r, q, atol=atol, rtol=0) for q in reps):
            reps.append(r)
    return reps


@guarded("ParaVision scan")
def _visu_pars(vp_path, needed_for):
    """The parsed ``visu_pars`` at ``vp_path`` and its name for messages; a missing file is
    a FileNotFoundError saying what it is ``needed_for``, a malformed one a ScanError."""
    if not vp_path.is_file():
        raise FileNotFoundError(f"{vp_path}: missing ({needed_for})")
    try:
        return read_jcamp(vp_path), str(vp_path)
    except JcampError as exc:
        raise ScanError(str(exc)) from None


def read_paravision(path, *, frame=None) -> Scan:
    """Decode ``2dseq`` with ``visu_pars``.

    Parameters
    ----------
    path : str or Path
        A scan folder (its lowest ``pdata/N``), a ``pdata/N`` folder, or its ``2dseq``
        or ``visu_pars`` file.
    frame : None, int or dict, optional
        Which frames of the frame groups other than the slices (``VisuFGOrderDesc``:
        ``FG_ECHO`` echoes, ``FG_CYCLE`` repetitions, ``FG_MOVIE``, ``FG_DIFFUSION``,
        ...) make the scan.  A dict ``{group: index}`` (0-based) with the group id as in
        ``visu_pars`` (``"FG_ECHO"``) or without the prefix, any case (``"echo"``,
        ``"cycle"``; ``"repetition"`` = FG_CYCLE); an int: the index into the one such
        group of the scan.  Every such group of length > 1 must be selected; the slice
        group (``FG_SLICE``) may be selected too (one slice).  None (default): the scan
        must have no such group.

    Returns
    -------
    Scan
        ``data``: float32 (slices, rows, cols) = raw * VisuCoreDataSlope +
        VisuCoreDataOffs per frame, slices sorted by height; ``pixel_size``: (row, col)
        mm = VisuCoreExtent / VisuCoreSize; ``slice_z``: slice positions along the
        slice normal (VisuCorePosition . normal of VisuCoreOrientation), mm; for 3-D
        frames one per partition, position + (k + 1/2) VisuCoreExtent[2] /
        VisuCoreSize[2]; ``slice_thickness``: VisuCoreFrameThickness for 2-D frames
        (None if absent), the partition thickness VisuCoreExtent[2] / VisuCoreSize[2]
        for 3-D frames (not the slab), mm; ``meta``: the visu_pars parameters
        (JSON-able), the folder and the selected ``frame``.

    Raises
    ------
    FileNotFoundError
        If the folder, ``2dseq`` or ``visu_pars`` is missing.
    ScanError
        If ``visu_pars`` is malformed or does not describe ``2dseq``, if the frames are
        not one slice stack (several orientations: a localizer; several echoes or
        repetitions not selected with ``frame``; two frames at one position), if
        ``VisuCoreDiskSliceOrder`` is reversed (not supported) or if
        ``VisuCoreTransposition`` exchanges two dimensions of equal length (whether
        the stored layout is exchanged then cannot be told).

    Notes
    -----
    A frame with ``VisuCoreTransposition`` t != 0 is stored with two dimensions
    exchanged (t < VisuCoreDim: dimensions t - 1 and t; t = VisuCoreDim: the first and
    the last); it is read in its stored shape and swapped back, so ``data`` follows
    VisuCoreSize and VisuCoreOrientation as for t = 0.
    """
    pd = resolve_pdata(path)
    vp_path, seq_path = pd / "visu_pars", pd / "2dseq"
    vp, w = _visu_pars(vp_path, f"visu_pars is needed to decode {seq_path.name}")
    if not seq_path.is_file():
        raise FileNotFoundError(f"{seq_path}: missing (the image data file 2dseq of this reconstruction)")
    wt = _get(vp, "VisuCoreWordType", w)
    if wt not in WORD_TYPES:
        raise ScanError(f"{w}: unknown VisuCoreWordType {wt!r}; supported: {sorted(WORD_TYPES)}")
    bo = _get(vp, "VisuCoreByteOrder", w, "littleEndian", required=False)
    if bo not in BYTE_ORDERS:
        raise ScanError(f"{w}: unknown VisuCoreByteOrder {bo!r}; expected littleEndian or bigEndian")
    dtype = np.dtype(BYTE_ORDERS[bo] + WORD_TYPES[wt])
    size = np.atleast_1d(np.asarray(_get(vp, "VisuCoreSize", w), dtype=int))
    dim = int(vp.get("VisuCoreDim", size.size))
    if dim not in (2, 3) or size.size != dim:
        raise ScanError(f"{w}: VisuCoreDim {dim} with VisuCoreSize {size.tolist()}; only 2-D or 3-D frames supported")
    nframes = int(vp.get("VisuCoreFrameCount", 1))
    extent = np.atleast_1d(np.asarray(_get(vp, "VisuCoreExtent", w), dtype=float))
    if extent.size != dim:
        raise ScanError(f"{w}: VisuCoreExtent has {extent.size} values, expected {dim}")
    groups = _frame_groups(vp, nframes, w)
    picked, sel = _select_frames(groups, nframes, frame, w)
    n_pix = int(np.prod(size))
    expected = n_pix * nframes * dtype.itemsize
    actual = seq_path.stat().st_size
    if actual != expected:
        raise ScanError(
            f"{seq_path}: {actual} bytes, but visu_pars says {nframes} frames x {' x '.join(map(str, size))} "
            f"x {dtype.itemsize} bytes ({wt}) = {expected} bytes"
        )
    trans = vp.get("VisuCoreTransposition")
    tr = np.zeros(nframes, dtype=int)
    if trans is not None:
        tr = _per_frame(trans, nframes, "VisuCoreTransposition", w).astype(int)
        bad = sorted({int(t) for t in tr[picked] if not 0 <= t <= dim})
        if bad:
            raise ScanError(f"{w}: VisuCoreTransposition {bad}; expected 0 ... {dim} (VisuCoreDim {dim})")
        for t in sorted({int(t) for t in tr[picked] if t}):
            a, b = _exchanged(t, dim)
            if size[a] == size[b]:
                raise ScanError(f"{w}: VisuCoreTransposition {t} on frames whose exchanged dimensions have equal "
                                f"length ({size[a]} x {size[b]}): whether the stored layout is exchanged cannot be "
                                "told (ParaVision 360 localizers store square frames unexchanged); not supported, "
                                "expected 0 or frames of unequal exchanged dimensions")
    disk = str(vp.get("VisuCoreDiskSliceOrder", "disk_normal_slice_order") or "disk_normal_slice_order")
    if disk != "disk_normal_slice_order":
        raise ScanError(f"{w}: VisuCoreDiskSliceOrder {disk} (frames stored in reverse slice order) is not "
                        "supported; expected disk_normal_slice_order")
    flat = np.fromfile(seq_path, dtype=dtype).reshape(nframes, n_pix)[picked]
    raw = np.empty((picked.size,) + tuple(size[::-1]), dtype=dtype)
    for j, f in enumerate(picked):
        raw[j] = _untranspose(flat[j], size, int(tr[f]))
    slope = _per_frame(vp.get("VisuCoreDataSlope", 1.0), nframes, "VisuCoreDataSlope", w)[picked]
    offs = _per_frame(vp.get("VisuCoreDataOffs", 0.0), nframes, "VisuCoreDataOffs", w)[picked]
    nsel = picked.size
    bcast = (nsel,) + (1,) * dim
    data = (raw.astype(np.float64) * slope.reshape(bcast) + offs.reshape(bcast)).astype(np.float32)
    orient = vp.get("VisuCoreOrientation")
    orient = (np.tile(np.eye(3).ravel(), (nframes, 1)) if orient is None
              else np.asarray(orient, dtype=float).reshape(-1, 9))
    if orient.shape[0] == 1:
        orient = np.repeat(orient, nframes, axis=0)
    pos = vp.get("VisuCorePosition")
    pos = np.zeros((nframes, 3)) if pos is None else np.asarray(pos, dtype=float).reshape(-1, 3)
    if pos.shape[0] == 1:
        pos = np.repeat(pos, nframes, axis=0)
    if orient.shape[0] != nframes or pos.shape[0] != nframes:
        raise ScanError(f"{w}: VisuCoreOrientation/VisuCorePosition do not give one entry per frame ({nframes})")
    orient, pos = orient[picked], pos[picked]
    protocol = str(vp.get("VisuAcquisitionProtocol", "") or "")
    kinds = _distinct(orient, 1e-5)
    if len(kinds) > 1:
        normals = ", ".join("(" + ", ".join(f"{v:.3g}" for v in 0.0 + np.round(o[6:9], 3)) + ")" for o in kinds[:6])
        slice_group = next((g[1] for g in groups if g[0] > 1 and g[1] not in sel), None) or "the frames"
        where = f"frame group {slice_group}" if slice_group != "the frames" else f"the {nsel} frames"
        proto = f", protocol '{protocol}'" if protocol else ""
        if len(_distinct([o[6:9] for o in kinds], 1e-5)) > 1:
            what = f"slice normals {normals}; a localizer{proto}"
        else:
            what = f"one slice normal {normals.split('), ')[0].rstrip(')')}) but different in-plane axes{proto}"
        raise ScanError(f"{w}: {where} holds {len(kinds)} orientations ({what}), "
                        "not one slice stack: expected parallel slices of one orientation")
    normal = orient[:, 6:9]
    z0 = np.einsum("ij,ij->i", pos, normal)
    if dim == 2:
        thick = vp.get("VisuCoreFrameThickness")
        thickness = None
        if thick is not None:
            thick = _per_frame(thick, nframes, "VisuCoreFrameThickness", w)[picked]
            if not np.allclose(thick, thick[0]):
                raise ScanError(f"{w}: VisuCoreFrameThickness differs between frames ({thick.tolist()})")
            thickness = float(thick[0])
        stack = data  # (frames, rows, cols)
        slice_z = z0
    else:
        dz = extent[2] / size[2]  # the partition; VisuCoreFrameThickness is the whole slab
        stack = data.reshape((-1,) + tuple(size[1::-1]))
        slice_z = (z0[:, None] + (np.arange(size[2]) + 0.5) * dz).ravel()
        thickness = float(dz)
    order = np.argsort(slice_z, kind="stable")
    zs = slice_z[order]
    same = np.flatnonzero(np.abs(np.diff(zs)) <= 1e-9 * max(1.0, float(np.abs(zs).max())))
    if same.size:
        raise ScanError(f"{w}: {nsel} frames with {np.unique(zs).size} distinct slice positions (z = {zs[same[0]]:g} mm "
                        "twice); not one slice stack: expected one frame per slice position")
    pixel_size = (float(extent[1] / size[1]), float(extent[0] / size[0]))
    meta = {"format": "paravision", "pdata": str(pd), "word_type": wt, "byte_order": bo,
            "visu_pars": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vp.items()}}
    if sel:
        meta["frame"] = dict(sel)
    return new_scan(w, stack[order], pixel_size, zs, thickness, meta)


@dataclass(frozen=True)
class FrameGeometry:
    """The frame geometry of a ParaVision reconstruction, from ``visu_pars`` alone
    (``2dseq`` is not read): what :func:`granmri.io.read_study` tabulates.

    Attributes
    ----------
    pdata : Path
        The ``pdata/N`` folder.
    size : tuple of int
        VisuCoreSize: (cols, rows) or (cols, rows, partitions).
    extent : tuple of float
        VisuCoreExtent, mm.
    orientation : numpy.ndarray, shape (frames, 3, 3)
        VisuCoreOrientation per frame; rows: the image column axis, the image row
        axis and the slice normal, in scanner coordinates.
    position : numpy.ndarray, shape (frames, 3)
        VisuCorePosition per frame: the scanner coordinates of the outer corner of
        the frame's first pixel, mm.
    thickness : float or None
        The slice thickness (2-D frames: VisuCoreFrameThickness; 3-D: the partition
        VisuCoreExtent[2] / VisuCoreSize[2]), mm; None when not given.
    groups : tuple
        VisuFGOrderDesc as (length, group id, comment), innermost first.
    protocol : str
        VisuAcquisitionProtocol ("" if absent).
    """

    pdata: Path
    size: tuple
    extent: tuple
    orientation: np.ndarray
    position: np.ndarray
    thickness: float | None
    groups: tuple
    protocol: str

    @property
    def n_frames(self) -> int:
        return int(self.orientation.shape[0])


@guarded("ParaVision visu_pars")
def read_frame_geometry(path) -> FrameGeometry:
    """The :class:`FrameGeometry` of a scan folder, ``pdata/N`` folder or ``visu_pars``
    file, from ``visu_pars`` only.

    Raises
    ------
    FileNotFoundError
        If there is no ``visu_pars``.
    ScanError
        If it is malformed (the message names the file and the parameter).
    """
    pd = resolve_pdata(path)
    vp, w = _visu_pars(pd / "visu_pars", "visu_pars describes the reconstruction's frames")
    size = tuple(int(v) for v in np.atleast_1d(np.asarray(_get(vp, "VisuCoreSize", w), dtype=int)))
    extent = tuple(float(v) for v in np.atleast_1d(np.asarray(_get(vp, "VisuCoreExtent", w), dtype=float)))
    if len(extent) != len(size) or len(size) not in (2, 3):
        raise ScanError(f"{w}: VisuCoreSize {list(size)} and VisuCoreExtent {list(extent)}; expected 2 or 3 values each")
    nframes = int(vp.get("VisuCoreFrameCount", 1))
    groups = tuple(_frame_groups(vp, nframes, w))
    orient = vp.get("VisuCoreOrientation")
    orient = (np.tile(np.eye(3).ravel(), (nframes, 1)) if orient is None
              else np.asarray(orient, dtype=float).reshape(-1, 9))
    pos = vp.get("VisuCorePosition")
    pos = np.zeros((nframes, 3)) if pos is None else np.asarray(pos, dtype=float).reshape(-1, 3)
    if orient.shape[0] == 1:
        orient = np.repeat(orient, nframes, axis=0)
    if pos.shape[0] == 1:
        pos = np.repeat(pos, nframes, axis=0)
    if orient.shape[0] != nframes or pos.shape[0] != nframes:
        raise ScanError(f"{w}: VisuCoreOrientation/VisuCorePosition do not give one entry per frame ({nframes})")
    if len(size) == 3:
        thickness = extent[2] / size[2]
    else:
        t = vp.get("VisuCoreFrameThickness")
        thickness = None if t is None else float(np.atleast_1d(np.asarray(t, dtype=float))[0])
    return FrameGeometry(pdata=pd, size=size, extent=extent, orientation=orient.reshape(-1, 3, 3), position=pos,
                         thickness=thickness, groups=groups, protocol=str(vp.get("VisuAcquisitionProtocol", "") or ""))


@dataclass(frozen=True)
class ParaVisionHeader:
    """What a scanner records about an acquisition besides the frames: written into
    ``acqp``, ``method``, ``visu_pars`` and the study's ``subject`` file.

    Attributes
    ----------
    scan_number : int
        The scan (experiment) number, the scan folder's name.
    protocol : str
        The protocol name (ACQ_protocol_name, VisuAcquisitionProtocol), for example
        ``"1_Localizer"`` or ``"FLASH_tracers"``; "" (default): VisuAcquisitionProtocol
        is not written.
    method : str
        The method (ACQ_method, Method), for example ``"FLASH"``.
    acq_time : datetime.datetime
        Start of the acquisition (ACQ_time, ACQ_abs_time, VisuAcqDate); naive = UTC.
    scan_time_s : float
        Duration of the acquisition, s (VisuAcqScanTime in ms).
    echo_time_ms, repetition_time_ms : float
        TE and TR, ms.
    subject_id, study_id : str
        The subject and study names (VisuSubjectId, VisuStudyId).
    study_number : int
        VisuStudyNumber.
    sw_version : str
        ACQ_sw_version.
    """

    scan_number: int = 1
    protocol: str = ""
    method: str = "FLASH"
    acq_time: _dt.datetime = _dt.datetime(2000, 1, 1)
    scan_time_s: float = 60.0
    echo_time_ms: float = 3.0
    repetition_time_ms: float = 100.0
    subject_id: str = "granmri"
    study_id: str = "granmri"
    study_number: int = 1
    sw_version: str = "PV 5.1"


def _pv_time(t: _dt.datetime) -> str:
    """ParaVision 5 date text, ``<12:20:46 30 Nov 2011>`` (day padded with a space)."""
    return f"{t:%H:%M:%S} {t.day:2d} {t:%b %Y}"


def _abs_time(t: _dt.datetime) -> int:
    if t.tzinfo is None:
        t = t.replace(tzinfo=_dt.timezone.utc)
    return int(t.timestamp())


def _quantise(data, word_type):
    """Raw frames, per-frame VisuCoreDataSlope and VisuCoreDataOffs for ``word_type``."""
    n = data.shape[0]
    dt = np.dtype("<" + WORD_TYPES[word_type])
    lo = data.reshape(n, -1).min(1).astype(float)  # per frame
    hi = data.reshape(n, -1).max(1).astype(float)
    if dt.kind == "f":
        return data.astype(dt), np.ones(n), np.zeros(n), lo, hi
    info = np.iinfo(dt)
    integral = np.all(data == np.rint(data)) and lo.min() >= info.min and hi.max() <= info.max
    if integral:
        slope, offs = np.ones(n), np.zeros(n)
    else:
        slope = np.where(hi > lo, (hi - lo) / (info.max - max(info.min, 0)), 1.0)
        offs = lo - max(info.min, 0) * slope
    raw = np.rint((data - offs[:, None, None]) / slope[:, None, None]).clip(info.min, info.max).astype(dt)
    return raw, slope, offs, lo, hi


def _orient_names(normal):
    """The ParaVision slice orientation word of a normal (axial = along the bore, z)."""
    k = int(np.argmax(np.abs(normal)))
    return ("sagittal", "coronal", "axial")[k]


def write_paravision_frames(path, data, *, pixel_size, orientation=None, position=None, thickness=None,
                            word_type="_16BIT_SGN_INT", header=ParaVisionHeader()) -> Path:
    """Write frames as a ParaVision scan folder, as a scanner writes it: ``acqp``,
    ``method``, ``pdata/1/{2dseq, visu_pars, reco}`` (atomically: built in a temporary
    folder, then renamed).

    Parameters
    ----------
    path : str or Path
        The scan folder (named by the scan number inside a study).
    data : array_like, shape (frames, rows, cols)
        The frames, scanner units.
    pixel_size : (float, float)
        (row, col) pixel size, mm (the same for every frame).
    orientation : array_like, shape (3, 3) or (frames, 3, 3), optional
        VisuCoreOrientation: rows are the image column axis, the image row axis and
        the slice normal in scanner coordinates (orthonormal, right-handed); default
        the identity.
    position : array_like, shape (frames, 3), optional
        VisuCorePosition: scanner coordinates of the outer corner of each frame's
        first pixel, mm; default zeros.
    thickness : float, optional
        Slice thickness, mm (VisuCoreFrameThickness); None: not written.
    word_type : str
        One of :data:`WORD_TYPES`; integer types store a per-frame
        VisuCoreDataSlope/VisuCoreDataOffs (RECO_map_slope = 1 / slope, as ParaVision).
    header : ParaVisionHeader
        Protocol, method, times and names.

    Returns
    -------
    Path
    """
    p = Path(path)
    data = np.asarray(data, dtype=np.float32)
    if data.ndim == 2:
        data = data[None]
    if data.ndim != 3:
        raise ValueError(f"write_paravision_frames: data must be (frames, rows, cols), got shape {data.shape}")
    n, rows, cols = data.shape
    if word_type not in WORD_TYPES:
        raise ValueError(f"write_paravision_frames: word_type must be one of {sorted(WORD_TYPES)}")
    o = np.eye(3) if orientation is None else np.asarray(orientation, dtype=float)
    o = np.broadcast_to(o.reshape(-1, 3, 3), (n, 3, 3)) if o.size in (9, 9 * n) else None
    if o is None:
        raise ValueError("write_paravision_frames: orientation must be (3, 3) or (frames, 3, 3)")
    for m in o:
        if not (np.allclose(m @ m.T, np.eye(3), atol=1e-6) and np.linalg.det(m) > 0):
            raise ValueError(f"write_paravision_frames: orientation {m.tolist()} is not a rotation (orthonormal, "
                             "right-handed rows: column axis, row axis, normal)")
    pos = np.zeros((n, 3)) if position is None else np.asarray(position, dtype=float).reshape(n, 3)
    raw, slope, offs, lo, hi = _quantise(data, word_type)
    ps_row, ps_col = (float(v) for v in pixel_size)
    extent = np.array([cols * ps_col, rows * ps_row])
    t = header.acq_time
    normals = o[:, 2, :]
    slice_off = np.einsum("ij,ij->i", pos, normals) + 0.0  # along the normal
    centre = pos + 0.5 * extent[0] * o[:, 0, :] + 0.5 * extent[1] * o[:, 1, :]
    read_off = np.einsum("ij,ij->i", centre, o[:, 0, :]) + 0.0
    phase_off = np.einsum("ij,ij->i", centre, o[:, 1, :]) + 0.0
    orients = [_orient_names(nv) for nv in normals]
    proto = header.protocol
    sw = header.sw_version
    acqp = {
        "PULPROG": f"{header.method}.ppg",
        "ACQ_dim": 2,
        "ACQ_dim_desc": ["Spatial", "Spatial"],
        "ACQ_size": np.array([2 * cols, rows]),
        "ACQ_protocol_name": proto,
        "ACQ_scan_name": proto,
        "ACQ_method": header.method,
        "ACQ_fov": extent / 10.0,  # cm
        "ACQ_slice_thick": float(thickness) if thickness is not None else 0.0,
        "ACQ_slice_offset": slice_off,
        "ACQ_read_offset": read_off,
        "ACQ_phase1_offset": phase_off,
        "NSLICES": n,
        "ACQ_echo_time": np.array([float(header.echo_time_ms)]),
        "ACQ_repetition_time": np.array([float(header.repetition_time_ms)]),
        "ACQ_scan_time": int(round(header.scan_time_s * 1000)),
        "ACQ_time": _pv_time(t),
        "ACQ_abs_time": _abs_time(t),
        "ACQ_sw_version": sw,
        "NR": 1,
        "NI": n,
        "BYTORDA": "little",
    }
    method = {
        "Method": header.method,
        "PVM_EchoTime": float(header.echo_time_ms),
        "PVM_RepetitionTime": float(header.repetition_time_ms),
        "PVM_NAverages": 1,
        "PVM_NRepetitions": 1,
        "PVM_ScanTimeStr": _scan_time_str(header.scan_time_s),
        "PVM_Fov": extent,
        "PVM_SpatResol": np.array([ps_col, ps_row]),
        "PVM_Matrix": np.array([cols, rows]),
        "PVM_SliceThick": float(thickness) if thickness is not None else 0.0,
        "PVM_NSPacks": 1 if len(set(orients)) == 1 else n,
        "PVM_SPackArrNSlices": np.array([n]) if len(set(orients)) == 1 else np.ones(n, dtype=int),
        "PVM_SPackArrSliceOrient": [orients[0]] if len(set(orients)) == 1 else orients,
    }
    reco = {
        "RECO_size": np.array([cols, rows]),
        "RECO_fov": extent / 10.0,  # cm
        "RECO_wordtype": word_type,
        "RECO_map_mode": "PERCENTILE_MAPPING" if word_type != "_32BIT_FLOAT" else "NO_MAPPING",
        "RECO_map_offset": offs / np.where(slope != 0, slope, 1.0),
        "RECO_map_slope": 1.0 / slope,
        "RECO_byte_order": "littleEndian",
        "RECO_transposition": np.zeros(n, dtype=int),
        "RECO_image_type": "MAGNITUDE_IMAGE",
    }
    vp = {
        "VisuVersion": 1,
        "VisuCreator": "granmri",
        "VisuCreationDate": _pv_time(t),
        "VisuCoreFrameCount": n,
        "VisuCoreDim": 2,
        "VisuCoreSize": np.array([cols, rows]),
        "VisuCoreDimDesc": ["spatial", "spatial"],
        "VisuCoreExtent": extent,
        "VisuCoreFrameThickness": None if thickness is None else np.array([float(thickness)]),
        "VisuCoreUnits": ["mm", "mm"],
        "VisuCoreOrientation": (np.round(o.reshape(n, 9), 12) + 0.0),
        "VisuCorePosition": pos,
        "VisuCoreDataMin": lo,
        "VisuCoreDataMax": hi,
        "VisuCoreDataOffs": offs,
        "VisuCoreDataSlope": slope,
        "VisuCoreFrameType": "MAGNITUDE_IMAGE",
        "VisuCoreWordType": word_type,
        "VisuCoreByteOrder": "littleEndian",
        "VisuFGOrderDescDim": 1,
        "VisuFGOrderDesc": [(n, "FG_SLICE", "", 0, 2)],
        "VisuGroupDepVals": [("VisuCoreOrientation", 0), ("VisuCorePosition", 0)],
        "VisuSubjectName": header.subject_id,
        "VisuSubjectId": header.subject_id,
        "VisuStudyDate": _pv_time(t),
        "VisuStudyId": header.study_id,
        "VisuStudyNumber": int(header.study_number),
        "VisuAcqSoftwareVersion": sw.replace("PV ", ""),
        "VisuAcqDate": _pv_time(t),
        "VisuAcqSequenceName": f"{header.method} (pvm)",
        "VisuAcqRepetitionTime": np.array([float(header.repetition_time_ms)]),
        "VisuAcqEchoTime": np.array([float(header.echo_time_ms)]),
        "VisuAcquisitionProtocol": proto or None,
        "VisuAcqScanTime": int(round(header.scan_time_s * 1000)),
    }
    strings = ("VisuCreator", "VisuCreationDate", "VisuSubjectName", "VisuSubjectId", "VisuStudyDate", "VisuStudyId",
               "VisuAcqSoftwareVersion", "VisuAcqDate", "VisuAcqSequenceName", "VisuAcquisitionProtocol",
               "ACQ_protocol_name", "ACQ_scan_name", "ACQ_method", "ACQ_time", "ACQ_sw_version", "PULPROG",
               "PVM_ScanTimeStr")

    def fill(tmp):
        pd = tmp / "pdata" / "1"
        pd.mkdir(parents=True)
        write_jcamp(tmp / "acqp", acqp, strings=strings)
        write_jcamp(tmp / "method", method, strings=strings)
        write_jcamp(pd / "reco", reco, strings=strings)
        write_jcamp(pd / "visu_pars", {k: v for k, v in vp.items() if v is not None}, strings=strings)
        raw.tofile(pd / "2dseq")

    atomic_write_dir(p, fill)
    return p


def _scan_time_str(seconds):
    ms = int(round(seconds * 1000))
    h, rest = divmod(ms, 3600_000)
    m, rest = divmod(rest, 60_000)
    s, ms = divmod(rest, 1000)
    return f"{h}h{m}m{s}s{ms}ms"


def write_paravision(scan: Scan, path, *, word_type="_32BIT_FLOAT", orientation=None, corner=(0.0, 0.0),
                     header=ParaVisionHeader()) -> Path:
    """Write ``scan`` as a ParaVision scan folder (``acqp``, ``method``,
    ``pdata/1/{2dseq, visu_pars, reco}``; see :func:`write_paravision_frames`) that
    :func:`read_paravision` reads back.  Returns the path.

    Parameters
    ----------
    scan : Scan
    path : str or Path
    word_type : str
        ``"_16BIT_SGN_INT"`` stores int16 with a per-frame VisuCoreDataSlope/Offs.
    orientation : array_like, shape (3, 3), optional
        Rows: the image column axis, row axis and slice normal in scanner
        coordinates (default the identity).
    corner : (float, float)
        In-plane scanner coordinates (along the column and the row axis) of the outer
        corner of the first pixel, mm: the field of view's offset.
    header : ParaVisionHeader
    """
    o = np.eye(3) if orientation is None else np.asarray(orientation, dtype=float).reshape(3, 3)
    z = np.asarray(scan.slice_z, dtype=float)
    pos = corner[0] * o[0] + corner[1] * o[1] + z[:, None] * o[2]
    return write_paravision_frames(path, scan.data, pixel_size=scan.pixel_size, orientation=o, position=pos,
                                   thickness=scan.slice_thickness, word_type=word_type, header=header)
