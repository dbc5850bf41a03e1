"""Bruker ParaVision studies: a ``subject`` file and numbered scan folders.

:func:`read_study` tabulates the scans of a study from their parameter files (one row
per scan: number, protocol, method, acquisition time, frames, matrix, pixel size,
slice positions along the normal, orientation and a kind: ``"image stack"``,
``"localizer"`` or ``"other"``); :func:`study_series` turns the image stacks of one
geometry into a :class:`~granmri.io.ScanSeries` in the cell frame (slice heights from
the scanner coordinate of the cell bottom and the up direction);
:func:`write_study` writes a study as a scanner does (``subject``, then per scan
``acqp``, ``method``, ``pdata/1/{reco, visu_pars, 2dseq}``) with
:func:`granmri.io.paravision.write_paravision_frames`.

Scanner coordinates: a frame's ``VisuCorePosition`` is the outer corner of its first
pixel, its ``VisuCoreOrientation`` rows are the image column axis, the row axis and
the slice normal; a slice's position is its corner . normal (mm).
"""

from __future__ import annotations

import datetime as _dt
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from granmri.io.jcamp import JcampError, read_jcamp, write_jcamp
from granmri.io.paravision import ParaVisionHeader, read_frame_geometry, write_paravision_frames
from granmri.io.scan import Scan, ScanError, ScanSeries

__all__ = ["STUDY_COLUMNS", "is_study", "read_study", "parse_scan_list", "cell_heights", "image_stacks",
           "StudySeries", "study_series", "StudyScan", "write_study"]

STUDY_COLUMNS = ("scan", "path", "protocol", "method", "acq_time", "frames", "matrix", "pixel_size_mm",
                 "thickness_mm", "slice_pos_mm", "normal", "orientation", "corner_mm", "kind", "geometry", "note")

_MONTHS = {m: i + 1 for i, m in enumerate(("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct",
                                           "Nov", "Dec"))}


def _scan_dirs(p: Path):
    return sorted((d for d in p.iterdir() if d.is_dir() and d.name.isdigit()
                   and ((d / "acqp").is_file() or (d / "pdata").is_dir() or (d / "visu_pars").is_file())),
                  key=lambda d: int(d.name))


def is_study(path) -> bool:
    """True if ``path`` is a folder holding a ParaVision ``subject`` file or numbered scan
    folders (with ``acqp`` or ``pdata``), and no ``experiment.toml``."""
    p = Path(path)
    if not p.is_dir() or (p / "experiment.toml").exists():
        return False
    return (p / "subject").is_file() or bool(_scan_dirs(p))


def _acq_time(acqp):
    """Acquisition start: ACQ_abs_time (s since 1970, UTC), else ACQ_time text
    (PV 5: ``12:20:46 30 Nov 2011``; PV 6+: ``2019-05-21T10:11:12,123+0200``)."""
    a = acqp.get("ACQ_abs_time")
    if isinstance(a, (int, float, np.integer, np.floating)) and np.isfinite(a) and a > 0:
        return pd.Timestamp(float(a), unit="s")
    a = np.atleast_1d(np.asarray(a, dtype=float)) if isinstance(a, np.ndarray) else None
    if a is not None and a.size and a[0] > 0:
        return pd.Timestamp(float(a[0]), unit="s")
    t = str(acqp.get("ACQ_time", "") or "").strip()
    m = re.match(r"(\d+):(\d+):(\d+)\s+(\d+)\s+(\w{3})\s+(\d{4})", t)
    if m and m.group(5) in _MONTHS:
        h, mi, s, d, mon, y = m.groups()
        return pd.Timestamp(int(y), _MONTHS[mon], int(d), int(h), int(mi), int(s))
    m = re.match(r"(\d{4})-(\d\d)-(\d\d)T(\d\d):(\d\d):(\d\d)", t)
    if m:
        return pd.Timestamp(*map(int, m.groups()))
    return pd.NaT


def _read_params(path):
    try:
        return read_jcamp(path) if path.is_file() else {}
    except JcampError:
        return {}


def _r(v, nd=4):
    return tuple(float(np.round(x, nd)) + 0.0 for x in np.ravel(v))


def read_study(path) -> pd.DataFrame:
    """The scans of a ParaVision study, one row per numbered scan folder.

    Only parameter files are read (``acqp``, ``method``, ``pdata/1/visu_pars``), no
    image data.

    Parameters
    ----------
    path : str or Path
        The study folder (a ``subject`` file and numbered scan folders).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`STUDY_COLUMNS`: ``scan`` (int, the folder name), ``path``
        (str), ``protocol`` (ACQ_protocol_name or VisuAcquisitionProtocol),
        ``method``, ``acq_time`` (Timestamp, NaT if unknown), ``frames`` (int),
        ``matrix`` (rows, cols), ``pixel_size_mm`` (row, col), ``thickness_mm``
        (None if not given), ``slice_pos_mm`` (the frames' positions along their
        normal, scanner coordinates, ascending; rounded to 1e-4 mm), ``normal``
        (the slice normal of an image stack; None for a localizer), ``orientation``
        (the 3 x 3 VisuCoreOrientation of an image stack, row-major tuple),
        ``corner_mm`` (the in-plane scanner coordinates of the first pixel's corner,
        along the column and row axes), ``kind`` (``"image stack"``: parallel
        slices of one orientation, one frame per position; ``"localizer"``: frames
        of several slice normals; ``"other"``), ``geometry`` (the same number for
        image stacks of one geometry: orientation, matrix, pixel size, field-of-view
        offset and slice positions; -1 for the other kinds) and ``note`` (why a scan
        is ``"other"``, or "").

    Raises
    ------
    FileNotFoundError
        If the folder does not exist.
    ScanError
        If it holds no numbered scan folder.
    """
    p = Path(path)
    if not p.is_dir():
        raise FileNotFoundError(f"{p}: no such ParaVision study folder")
    dirs = _scan_dirs(p)
    if not dirs:
        raise ScanError(f"{p}: not a ParaVision study: no numbered scan folders (1/, 2/, ... with acqp or pdata)")
    rows = []
    for d in dirs:
        acqp = _read_params(d / "acqp")
        meth = _read_params(d / "method")
        row = dict(scan=int(d.name), path=str(d), protocol=str(acqp.get("ACQ_protocol_name", "") or ""),
                   method=str(acqp.get("ACQ_method", "") or meth.get("Method", "") or ""),
                   acq_time=_acq_time(acqp), frames=0, matrix=None, pixel_size_mm=None, thickness_mm=None,
                   slice_pos_mm=None, normal=None, orientation=None, corner_mm=None, kind="other", geometry=-1,
                   note="")
        try:
            g = read_frame_geometry(d)
        except (ScanError, FileNotFoundError) as exc:
            row["note"] = str(exc)
            rows.append(row)
            continue
        if not row["protocol"]:
            row["protocol"] = g.protocol
        if not (g.pdata / "2dseq").is_file():
            row["note"] = f"{g.pdata / '2dseq'}: missing (no image data)"
        row["frames"] = g.n_frames
        row["matrix"] = (int(g.size[1]), int(g.size[0]))
        row["pixel_size_mm"] = (g.extent[1] / g.size[1], g.extent[0] / g.size[0])
        row["thickness_mm"] = g.thickness
        o, pos = g.orientation, g.position
        normals = o[:, 2, :]
        spos = np.einsum("ij,ij->i", pos, normals)
        row["slice_pos_mm"] = tuple(sorted(_r(spos)))
        distinct_n = []
        for nv in normals:
            if not any(np.allclose(nv, q, atol=1e-4) for q in distinct_n):
                distinct_n.append(nv)
        distinct_o = []
        for m in o:
            if not any(np.allclose(m, q, atol=1e-4) for q in distinct_o):
                distinct_o.append(m)
        others = [gr for gr in g.groups if gr[0] > 1 and gr[1] != "FG_SLICE"]
        if row["note"]:
            pass
        elif len(distinct_n) > 1:
            row["kind"] = "localizer"
        elif len(distinct_o) > 1:
            row["note"] = "frames of one slice normal but different in-plane axes"
        elif others:
            row["note"] = "frame groups " + ", ".join(f"{gr[1]} ({gr[0]})" for gr in others) + \
                          " besides the slices: select one with read_scan(path, frame=...)"
        elif len(set(row["slice_pos_mm"])) != len(row["slice_pos_mm"]):
            row["note"] = "several frames at one slice position"
        else:
            row["kind"] = "image stack"
            row["normal"] = _r(normals[0])
            row["orientation"] = _r(o[0])
            row["corner_mm"] = _r([pos[0] @ o[0, 0], pos[0] @ o[0, 1]], 3)
        rows.append(row)
    df = pd.DataFrame(rows, columns=list(STUDY_COLUMNS))
    keys = {}
    for i, r in df.iterrows():
        if r["kind"] != "image stack":
            continue
        key = (r["orientation"], r["matrix"], _r(r["pixel_size_mm"], 5), r["corner_mm"], _r(r["slice_pos_mm"], 3),
               None if r["thickness_mm"] is None else round(float(r["thickness_mm"]), 4))
        df.at[i, "geometry"] = keys.setdefault(key, len(keys))
    return df


def parse_scan_list(text) -> tuple[int, ...]:
    """Scan numbers from ``"5-24"``, ``"5,7,9-12"`` (ranges inclusive), in the given order.

    Raises
    ------
    ValueError
        Naming ``--scans`` and the expected form.
    """
    out = []
    for part in str(text).split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:\s*-\s*(\d+))?", part)
        if not m:
            raise ValueError(f"--scans {text!r}: expected scan numbers and ranges such as 5-24 or 5,7,9-12")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) else a
        if b < a:
            raise ValueError(f"--scans {text!r}: range {part} runs backwards")
        out.extend(range(a, b + 1))
    if len(set(out)) != len(out):
        raise ValueError(f"--scans {text!r}: a scan is listed twice")
    return tuple(out)


@dataclass(frozen=True)
class StudySeries:
    """What :func:`study_series` returns.

    Attributes
    ----------
    series : granmri.io.ScanSeries
        The image stacks of the chosen geometry in acquisition order, slice heights in
        the cell frame, one slider step per scan (``frames`` 0, 1, ...).
    scans : tuple of int
        Their scan numbers.
    skipped : tuple of dict
        The study's other scans (or the listed ones not used): ``scan``,
        ``protocol``, ``kind``, ``reason``.
    table : pandas.DataFrame
        :func:`read_study` of the study.
    bottom_mm : float
        Scanner coordinate of the cell bottom along the slice normal, mm.
    up : str
        ``"+z"`` (cell z grows along the normal) or ``"-z"``.
    normal : tuple of float
        The slice normal (scanner coordinates).
    """

    series: ScanSeries
    scans: tuple
    skipped: tuple
    table: pd.DataFrame
    bottom_mm: float
    up: str
    normal: tuple


def cell_heights(slice_pos, bottom, up="+z"):
    """Cell-frame heights (mm, up from the bottom) of scanner slice positions along the
    normal: ``pos - bottom`` for ``up="+z"``, ``bottom - pos`` for ``"-z"``; rounded to
    1e-6 mm so that float noise of the header (0.3999999999999986) does not reach
    the binning."""
    if up not in ("+z", "-z"):
        raise ValueError(f"--up must be +z or -z (the direction of the cell's up along the slice normal), got {up!r}")
    s = 1.0 if up == "+z" else -1.0
    return np.round(s * (np.asarray(slice_pos, dtype=float) - float(bottom)), 6) + 0.0


def image_stacks(table, scans=None):
    """The image-stack rows to analyse and the skipped scans (see :func:`study_series`)."""
    t = table
    skipped = []
    if scans is not None:
        known = set(t["scan"])
        missing = [s for s in scans if s not in known]
        if missing:
            raise ScanError(f"--scans lists scan(s) {missing} that the study does not hold (it has "
                            f"{sorted(known)})")
        t = t[t["scan"].isin(scans)]
    stacks = t[t["kind"] == "image stack"]
    for r in t[t["kind"] != "image stack"].itertuples():
        skipped.append(dict(scan=int(r.scan), protocol=r.protocol, kind=r.kind,
                            reason=r.kind if r.kind == "localizer" else (r.note or "not an image stack")))
    if stacks.empty:
        raise ScanError(f"{table['path'].iloc[0].rsplit('/', 1)[0]}: no image stack among the scans "
                        f"{list(t['scan'])} (kinds: {sorted(set(t['kind']))})")
    counts = stacks.groupby("geometry").size()
    main = int(counts.index[counts.to_numpy() == counts.max()][0])  # most scans; ties: the first geometry
    ref = stacks[stacks["geometry"] == main].iloc[0]
    for r in stacks[stacks["geometry"] != main].itertuples():
        diffs = [k for k, a, b in (("slices", len(r.slice_pos_mm), len(ref["slice_pos_mm"])),
                                   ("slice positions", r.slice_pos_mm, ref["slice_pos_mm"]),
                                   ("matrix", r.matrix, ref["matrix"]), ("orientation", r.orientation, ref["orientation"]),
                                   ("pixel size", r.pixel_size_mm, ref["pixel_size_mm"]),
                                   ("field-of-view offset", r.corner_mm, ref["corner_mm"])) if a != b]
        skipped.append(dict(scan=int(r.scan), protocol=r.protocol, kind="image stack",
                            reason=f"another geometry than scan {int(ref['scan'])} ({', '.join(diffs) or 'thickness'})"))
    use = stacks[stacks["geometry"] == main]
    order = np.lexsort((use["scan"].to_numpy(), use["acq_time"].fillna(pd.Timestamp.max).to_numpy()))
    return use.iloc[order], sorted(skipped, key=lambda d: d["scan"])


def study_series(path, *, step, bottom, up="+z", scans=None, x_axis="cols", walls_px=None, table=None,
                 meta=None) -> StudySeries:
    """The image stacks of one geometry of a ParaVision study as a scan series.

    Parameters
    ----------
    path : str or Path
        The study folder.
    step : float
        Slider displacement between successive scans, mm (signed).
    bottom : float
        Scanner coordinate of the cell bottom along the slice normal, mm.
    up : {"+z", "-z"}
        Whether the cell's z grows along the slice normal (``"+z"``) or against it.
    scans : sequence of int, optional
        The scan numbers to consider (default all); localizers, scans that are no
        image stack and stacks of another geometry than the most frequent one are
        skipped and named in ``skipped``.
    x_axis : {"cols", "rows"}
        Image axis along the shear direction.
    walls_px : (float, float), optional
        Pixel coordinates of the walls (default: estimated from the tracers).
    table : pandas.DataFrame, optional
        :func:`read_study` of ``path`` if already read.
    meta : dict, optional
        Extra series metadata.

    Returns
    -------
    StudySeries
    """
    p = Path(path)
    t = read_study(p) if table is None else table
    use, skipped = image_stacks(t, scans)
    first = use.iloc[0]
    z = cell_heights(first["slice_pos_mm"], bottom, up)
    m = dict(meta or {})
    m.setdefault("study", str(p))
    m.setdefault("bottom_mm", float(bottom))
    m.setdefault("up", up)
    series = ScanSeries(scans=tuple(Path(s) for s in use["path"]), step=step, x_axis=x_axis, walls_px=walls_px,
                        slice_z=z, path=p, meta=m, frames=tuple(range(len(use))))
    return StudySeries(series=series, scans=tuple(int(s) for s in use["scan"]), skipped=tuple(skipped), table=t,
                       bottom_mm=float(bottom), up=up, normal=tuple(first["normal"]))


@dataclass(frozen=True)
class StudyScan:
    """One scan to write into a study (:func:`write_study`).

    Attributes
    ----------
    data : numpy.ndarray, shape (frames, rows, cols)
        The frames, scanner units.
    pixel_size : (float, float)
        (row, col), mm.
    orientation : numpy.ndarray, shape (3, 3) or (frames, 3, 3)
        Rows: image column axis, row axis, slice normal (scanner coordinates).
    position : numpy.ndarray, shape (frames, 3)
        Scanner coordinates of the outer corner of each frame's first pixel, mm.
    thickness : float or None
        Slice thickness, mm.
    header : ParaVisionHeader
        Protocol, method, acquisition time (``scan_number`` is set by
        :func:`write_study`).
    word_type : str
        ``"_16BIT_SGN_INT"`` (default, with per-frame slope) or another word type.
    """

    data: np.ndarray
    pixel_size: tuple
    orientation: np.ndarray
    position: np.ndarray
    thickness: float | None
    header: ParaVisionHeader = field(default_factory=ParaVisionHeader)
    word_type: str = "_16BIT_SGN_INT"

    @classmethod
    def from_scan(cls, scan: Scan, *, orientation=None, corner=(0.0, 0.0), header=ParaVisionHeader(),
                  word_type="_16BIT_SGN_INT"):
        """A slice stack at the scanner positions ``slice_z`` along the normal, its first
        pixel's corner at the in-plane coordinates ``corner`` (mm)."""
        o = np.eye(3) if orientation is None else np.asarray(orientation, dtype=float).reshape(3, 3)
        z = np.asarray(scan.slice_z, dtype=float)
        pos = corner[0] * o[0] + corner[1] * o[1] + z[:, None] * o[2]
        return cls(data=scan.data, pixel_size=scan.pixel_size, orientation=o, position=pos,
                   thickness=scan.slice_thickness, header=header, word_type=word_type)


def write_study(path, scans, *, subject_id="granmri", study_id="granmri", study_number=1, numbers=None,
                progress=False) -> Path:
    """Write a ParaVision study as a scanner writes it: ``subject``, and per scan the
    folder ``N/`` with ``acqp``, ``method``, ``pdata/1/{reco, visu_pars, 2dseq}``.

    Parameters
    ----------
    path : str or Path
        The study folder (created; scan folders are written atomically).
    scans : sequence of StudyScan
        In acquisition order.
    subject_id, study_id : str
        SUBJECT_id / VisuSubjectId and SUBJECT_study_name / VisuStudyId.
    study_number : int
    numbers : sequence of int, optional
        Scan numbers (default 1, 2, ...).
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    Path
        The study folder.
    """
    p = Path(path)
    p.mkdir(parents=True, exist_ok=True)
    scans = list(scans)
    if not scans:
        raise ValueError("write_study: no scans")
    numbers = list(range(1, len(scans) + 1)) if numbers is None else [int(n) for n in numbers]
    if len(numbers) != len(scans) or len(set(numbers)) != len(numbers) or min(numbers) < 1:
        raise ValueError(f"write_study: numbers {numbers} must be distinct positive integers, one per scan")
    t0 = min(s.header.acq_time for s in scans)
    t0u = t0 if t0.tzinfo else t0.replace(tzinfo=_dt.timezone.utc)
    subject = {
        "SUBJECT_name_string": subject_id,
        "SUBJECT_id": subject_id,
        "SUBJECT_study_name": study_id,
        "SUBJECT_study_nr": int(study_number),
        "SUBJECT_date": f"{t0:%H:%M:%S} {t0.day:2d} {t0:%b %Y}",
        "SUBJECT_abs_date": int(t0u.timestamp()),
        "SUBJECT_type": "Phantom",
        "SUBJECT_entry": "SUBJ_ENTRY_HeadFirst",
        "SUBJECT_position": "SUBJ_POS_Supine",
        "SUBJECT_comment": "granmri.io.write_study",
    }
    write_jcamp(p / "subject", subject, strings=("SUBJECT_name_string", "SUBJECT_id", "SUBJECT_study_name",
                                                 "SUBJECT_date", "SUBJECT_comment"))
    it = zip(numbers, scans)
    if progress:
        from tqdm import tqdm

        it = tqdm(list(it), desc="writing ParaVision scans", unit="scan")
    for n, s in it:
        h = replace(s.header, scan_number=n, subject_id=subject_id, study_id=study_id, study_number=study_number)
        write_paravision_frames(p / str(n), s.data, pixel_size=s.pixel_size, orientation=s.orientation,
                                position=s.position, thickness=s.thickness, word_type=s.word_type, header=h)
    return p
