"""The scan containers: :class:`Scan` (one 3-D acquisition), :class:`ScanSeries` (a scan
per slider step with the experiment metadata) and :class:`ScanError`, plus
:func:`json_default`, the JSON encoding of scan metadata shared by the writers."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["ScanError", "Scan", "ScanSeries", "json_default"]


class ScanError(ValueError):
    """A scan file or folder that cannot be read; the message names the file."""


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
    slice_thickness : float or None
        Slab (slice) thickness, mm; None when the file does not give it (a DICOM
        slice without SliceThickness): nothing is invented, and a computation that
        needs it calls :meth:`require_thickness`, which raises a ScanError naming it.
    meta : dict
        The source's own parameters (for example ``visu_pars`` entries), JSON-able
        where possible.
    """

    data: np.ndarray
    pixel_size: tuple[float, float]
    slice_z: np.ndarray
    slice_thickness: float | None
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
        st = None if self.slice_thickness is None else float(self.slice_thickness)
        if st is not None and not (math.isfinite(st) and st > 0):
            raise ScanError(f"Scan.slice_thickness must be a positive mm value or None, got {self.slice_thickness}")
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

    def require_thickness(self, needed_for="this computation") -> float:
        """The slice thickness in mm, or a ScanError naming the scan and ``needed_for``
        when the file did not give it (``slice_thickness`` None)."""
        if self.slice_thickness is not None:
            return self.slice_thickness
        src = next((str(self.meta[k]) for k in ("source", "file", "pdata") if k in self.meta), "scan")
        raise ScanError(f"{src}: slice thickness unknown (not given by the file: no SliceThickness, "
                        "VisuCoreFrameThickness or slice_thickness_mm); "
                        f"{needed_for} needs it")

    def same_as(self, other, *, rtol=1e-6, atol=0.0, geometry_atol=1e-6) -> bool:
        """True if ``other`` has the same data (within ``rtol``/``atol``) and geometry
        (a thickness None equals only None)."""
        t1, t2 = self.slice_thickness, other.slice_thickness
        return (
            self.shape == other.shape
            and np.allclose(self.data, other.data, rtol=rtol, atol=atol)
            and np.allclose(self.pixel_size, other.pixel_size, atol=geometry_atol, rtol=0)
            and np.allclose(self.slice_z, other.slice_z, atol=geometry_atol, rtol=0)
            and ((t1 is None and t2 is None)
                 or (t1 is not None and t2 is not None and abs(t1 - t2) <= geometry_atol))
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
    frames : tuple of int or None
        Slider step number of each scan (increasing; a gap is a missed step); None:
        from the scan names (:func:`granmri.tracers.frame_numbers`).  A study's scans
        get 0, 1, ...: their scan numbers are not slider steps.
    """

    scans: tuple[Scan | Path, ...]
    step: float
    x_axis: str = "cols"
    walls_px: tuple[float, float] | None = None
    slice_z: np.ndarray | None = None
    path: Path | None = None
    meta: dict = field(default_factory=dict)
    frames: tuple[int, ...] | None = None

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
            from granmri.io.series import read_scan  # series.py imports this module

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
        if self.frames is not None:
            fr = tuple(int(f) for f in self.frames)
            if len(fr) != len(scans) or any(b <= a for a, b in zip(fr, fr[1:])):
                raise ScanError(f"ScanSeries.frames must be one increasing slider step number per scan "
                                f"({len(scans)}), got {list(self.frames)}")
            object.__setattr__(self, "frames", fr)

    def __len__(self):
        return len(self.scans)

    def load(self, i) -> Scan:
        """Scan ``i`` (read from disk if the series holds a path); checks its slice count."""
        from granmri.io.series import read_scan  # series.py imports this module

        s = self.scans[i]
        scan = s if isinstance(s, Scan) else read_scan(s)
        if scan.n_slices != self.slice_z.size:
            where = s if not isinstance(s, Scan) else f"scan {i}"
            first = self.scans[0]
            origin = (f"the first scan, {first}" if not isinstance(first, Scan) else "the first scan")
            raise ScanError(
                f"{where}: has {scan.n_slices} slices but the series has {self.slice_z.size} slice heights "
                f"(experiment.toml slice_z_mm, else {origin}): the scans of a series share one geometry; list "
                "them in experiment.toml 'scans', or analyse the ParaVision study, which skips scans of another "
                "geometry"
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


def json_default(o):
    """The ``default=`` of :func:`json.dumps` for scan metadata: numpy arrays and scalars
    as lists and numbers, paths as str, bytes decoded as latin-1, anything else ``str(o)``."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (Path,)):
        return str(o)
    if isinstance(o, bytes):
        return o.decode("latin-1")
    return str(o)
