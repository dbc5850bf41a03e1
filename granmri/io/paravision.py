"""Bruker ParaVision scan folders: ``<scan>/pdata/N/2dseq`` decoded with ``visu_pars``.

A scan folder, its ``pdata/N`` folder or the ``2dseq``/``visu_pars`` file names the
scan; the parameter files are JCAMP-DX (:mod:`granmri.io.jcamp`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from granmri.io.jcamp import JcampError, read_jcamp, write_jcamp
from granmri.io.scan import Scan, ScanError
from granmri.report import atomic_write_dir

__all__ = ["read_paravision", "write_paravision", "is_paravision_dir", "resolve_pdata", "WORD_TYPES", "BYTE_ORDERS"]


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
    a pdata/N folder, or a ``2dseq``/``visu_pars`` file (lowest N if several)."""
    p = Path(path)
    if p.is_file() and p.name in ("2dseq", "visu_pars"):
        return p.parent
    if (p / "2dseq").exists() or (p / "visu_pars").exists():
        return p
    dirs = _pdata_dirs(p)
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


def read_paravision(path) -> Scan:
    """Decode ``2dseq`` with ``visu_pars``.

    Returns
    -------
    Scan
        ``data``: float32 (slices, rows, cols) = raw * VisuCoreDataSlope +
        VisuCoreDataOffs per frame, slices sorted by height; ``pixel_size``: (row, col)
        mm = VisuCoreExtent / VisuCoreSize; ``slice_z``: slice positions along the
        slice normal (VisuCorePosition . normal of VisuCoreOrientation), mm;
        ``slice_thickness``: VisuCoreFrameThickness, mm; ``meta``: the visu_pars
        parameters (JSON-able) and the folder.

    Raises
    ------
    FileNotFoundError
        If the folder, ``2dseq`` or ``visu_pars`` is missing.
    ScanError
        If ``visu_pars`` is malformed or does not describe ``2dseq``.
    """
    pd = resolve_pdata(path)
    vp_path, seq_path = pd / "visu_pars", pd / "2dseq"
    if not vp_path.is_file():
        raise FileNotFoundError(f"{vp_path}: missing (visu_pars is needed to decode {seq_path.name})")
    if not seq_path.is_file():
        raise FileNotFoundError(f"{seq_path}: missing (the image data file 2dseq of this reconstruction)")
    try:
        vp = read_jcamp(vp_path)
    except JcampError as exc:
        raise ScanError(str(exc)) from None
    w = str(vp_path)
    wt = _get(vp, "VisuCoreWordType", w)
    if wt not in WORD_TYPES:
        raise ScanError(f"{w}: unknown VisuCoreWordType {wt!r}; expected one of {sorted(WORD_TYPES)}")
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
    # frame groups: only slice groups (or groups of length 1) make a slice stack
    groups = vp.get("VisuFGOrderDesc", [])
    if isinstance(groups, tuple):
        groups = [groups]
    glen = [int(g[0]) for g in groups] if groups else [nframes]
    if groups and int(np.prod(glen)) != nframes:
        raise ScanError(f"{w}: VisuFGOrderDesc lengths {glen} do not multiply to VisuCoreFrameCount {nframes}")
    for g in groups or []:
        if int(g[0]) > 1 and str(g[1]) != "FG_SLICE":
            raise ScanError(
                f"{w}: frame group {g[1]} of length {g[0]}; only slice stacks (FG_SLICE) can be read as one Scan"
            )
    n_pix = int(np.prod(size))
    expected = n_pix * nframes * dtype.itemsize
    actual = seq_path.stat().st_size
    if actual != expected:
        raise ScanError(
            f"{seq_path}: {actual} bytes, but visu_pars says {nframes} frames x {' x '.join(map(str, size))} "
            f"x {dtype.itemsize} bytes ({wt}) = {expected} bytes"
        )
    raw = np.fromfile(seq_path, dtype=dtype).reshape((nframes,) + tuple(size[::-1]))
    slope = _per_frame(vp.get("VisuCoreDataSlope", 1.0), nframes, "VisuCoreDataSlope", w)
    offs = _per_frame(vp.get("VisuCoreDataOffs", 0.0), nframes, "VisuCoreDataOffs", w)
    bcast = (nframes,) + (1,) * dim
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
    normal = orient[:, 6:9]
    z0 = np.einsum("ij,ij->i", pos, normal)
    if dim == 2:
        thick = vp.get("VisuCoreFrameThickness")
        if thick is None:
            raise ScanError(f"{w}: missing parameter VisuCoreFrameThickness (slice thickness)")
        thick = _per_frame(thick, nframes, "VisuCoreFrameThickness", w)
        if not np.allclose(thick, thick[0]):
            raise ScanError(f"{w}: VisuCoreFrameThickness differs between frames ({thick.tolist()})")
        stack = data  # (frames, rows, cols)
        slice_z = z0
        thickness = float(thick[0])
    else:
        dz = extent[2] / size[2]
        stack = data.reshape((-1,) + tuple(size[1::-1]))
        slice_z = (z0[:, None] + (np.arange(size[2]) + 0.5) * dz).ravel()
        thickness = float(np.atleast_1d(vp.get("VisuCoreFrameThickness", dz))[0])
    order = np.argsort(slice_z, kind="stable")
    pixel_size = (float(extent[1] / size[1]), float(extent[0] / size[0]))
    meta = {"format": "paravision", "pdata": str(pd), "word_type": wt, "byte_order": bo,
            "visu_pars": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vp.items()}}
    return Scan(stack[order], pixel_size, slice_z[order], thickness, meta)


def write_paravision(scan: Scan, path, *, word_type="_32BIT_FLOAT") -> Path:
    """Write ``scan`` as a minimal ParaVision scan folder ``path/pdata/1/{2dseq,visu_pars}``
    (atomically: built in a temporary folder, then renamed).  Returns the path.

    ``word_type="_16BIT_SGN_INT"`` stores int16 with a per-frame VisuCoreDataSlope/Offs.
    """
    p = Path(path)
    data = np.asarray(scan.data, dtype=np.float32)
    pixel_size, slice_z, thickness = scan.pixel_size, scan.slice_z, scan.slice_thickness
    n, rows, cols = data.shape
    if word_type not in WORD_TYPES:
        raise ValueError(f"write_paravision: word_type must be one of {sorted(WORD_TYPES)}")
    dt = np.dtype("<" + WORD_TYPES[word_type])
    lo = data.reshape(n, -1).min(1).astype(float)  # per frame
    hi = data.reshape(n, -1).max(1).astype(float)
    if dt.kind == "f":
        raw, slope, offs = data.astype(dt), np.ones(n), np.zeros(n)
    else:
        info = np.iinfo(dt)
        integral = np.all(data == np.rint(data)) and lo.min() >= info.min and hi.max() <= info.max
        if integral:
            slope, offs = np.ones(n), np.zeros(n)
        else:
            slope = np.where(hi > lo, (hi - lo) / (info.max - max(info.min, 0)), 1.0)
            offs = lo - max(info.min, 0) * slope
        raw = np.rint((data - offs[:, None, None]) / slope[:, None, None]).clip(info.min, info.max).astype(dt)
    vp = {
        "VisuVersion": 1,
        "VisuCreator": "granmri",
        "VisuCoreFrameCount": n,
        "VisuCoreDim": 2,
        "VisuCoreSize": np.array([cols, rows]),
        "VisuCoreDimDesc": ["spatial", "spatial"],
        "VisuCoreExtent": np.array([cols * pixel_size[1], rows * pixel_size[0]]),
        "VisuCoreFrameThickness": np.array([float(thickness)]),
        "VisuCoreUnits": ["mm", "mm"],
        "VisuCoreOrientation": np.tile(np.eye(3).ravel(), (n, 1)).astype(int),
        "VisuCorePosition": np.column_stack([np.zeros(n), np.zeros(n), np.asarray(slice_z, dtype=float)]),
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
    }
    def fill(tmp):
        pd = tmp / "pdata" / "1"
        pd.mkdir(parents=True)
        write_jcamp(pd / "visu_pars", vp, strings=("VisuCreator",))
        raw.tofile(pd / "2dseq")

    atomic_write_dir(p, fill)
    return p
