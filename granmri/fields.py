"""The displacement-field container: an :class:`xarray.Dataset` D(y, z).

Schema (DESIGN.md section 2): coordinates ``y`` and ``z`` in mm, strictly
ascending; data variables ``D`` (dimensionless mean displacement, NaN where there
is no data), ``D_sem`` (standard error of the mean) and ``count`` (samples behind
each cell), all with dims ``("z", "y")``; string attributes ``source``,
``history``, ``scene`` (JSON) and ``granmri_version``.  Extra data variables (for
example ``band_density``) are allowed and kept; beside ``("z", "y")`` they may have one of
:data:`EXTRA_DIMS`: a value per profile (``("z",)`` or ``("y",)``, the zone fits of
:func:`granmri.profiles.add_tracer_zones`) or per tracer point (``("point",)``).

A time-resolved field (:func:`granmri.mri.displacement_field_per_step`) carries, beside
the average ``D(z, y)``, variables with dims ``("step", "z", "y")`` (``D_step``,
``D_sem_step``, ``count_step``: the field of each slider step) and an integer
coordinate ``step`` (strictly ascending step numbers; step k is the displacement
between scans k and k + 1).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from granmri import __version__
from granmri.report import atomic_write

__all__ = [
    "FieldError",
    "Grid",
    "make_field",
    "validate_field",
    "save_field",
    "load_field",
    "save_field_csv",
    "field_table",
    "plot_field",
    "FieldDifference",
    "field_rms_difference",
    "on_grid",
    "same_grid",
    "values_at",
    "cell_edges",
    "cell_means",
    "measured_cell_means",
    "REACH_COORDS",
    "add_reach",
    "cell_reach",
    "add_steps",
]

REQUIRED_VARS = ("D", "D_sem", "count")
REQUIRED_ATTRS = ("source", "history", "scene", "granmri_version")
DIMS = ("z", "y")
STEP_DIMS = ("step", "z", "y")
#: Dims an extra variable may have beside DIMS: a step's field, a value per profile (along
#: ``z`` or ``y``) and a value per tracer point (``point``; :func:`granmri.profiles.add_tracer_zones`).
EXTRA_DIMS = (STEP_DIMS, ("z",), ("y",), ("point",))


class FieldError(ValueError):
    """A dataset or file that does not follow the displacement-field schema."""


@dataclass(frozen=True)
class Grid:
    """The cells of a D(y, z) field: cell sizes and extent, mm.

    One grid type for every producer of fields: MRI binning
    (:func:`granmri.mri.displacement_field`), excavation stitching
    (:func:`granmri.excavation.stitch`) and the Monte Carlo ensemble's output
    (:func:`model.montecarlo.ensemble.run`).  Where a producer accepts a float as its
    grid, the float ``g`` is shorthand for ``Grid(dy=g, dz=g)`` (:meth:`of`).

    Attributes
    ----------
    dy : float
        Cell size across the cell, mm.
    dz : float or None
        Cell size in height, mm (None: the producer's default, for example the MRI
        slice spacing, one layer per slice).
    y_range : (float, float) or None
        Edges of the outermost cells in y, mm (None: the producer's default, usually
        0..W).
    z_range : (float, float) or None
        Edges of the outermost cells in z, mm (None: the producer's default).
    """

    dy: float = 1.0
    dz: float | None = None
    y_range: tuple | None = None
    z_range: tuple | None = None

    def __post_init__(self):
        for name in ("dy", "dz"):
            v = getattr(self, name)
            if v is None and name == "dz":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(v) or v <= 0:
                raise ValueError(f"Grid: {name} must be a positive cell size in mm, got {v!r}")
        for name in ("y_range", "z_range"):
            r = getattr(self, name)
            if r is None:
                continue
            if len(r) != 2 or not all(math.isfinite(float(x)) for x in r) or not float(r[0]) < float(r[1]):
                raise ValueError(f"Grid: {name} must be (low, high) in mm with low < high, got {r!r}")

    @classmethod
    def of(cls, grid, *, name="grid"):
        """A :class:`Grid` from a grid or from the shorthand float (cells of ``grid`` mm
        in y and z); ``name`` is the parameter named in the error."""
        if isinstance(grid, cls):
            return grid
        if isinstance(grid, bool) or not isinstance(grid, (int, float, np.integer, np.floating)) \
                or not math.isfinite(grid) or grid <= 0:
            raise ValueError(f"{name} must be a Grid or a positive cell size in mm, got {grid!r}")
        return cls(dy=float(grid), dz=float(grid))

    def step(self, axis, default=None):
        """The cell size along ``axis`` ("y" or "z"), mm, or ``default`` where unset."""
        v = self.dy if axis == "y" else self.dz
        if v is None:
            v = default
        if v is None:
            raise ValueError(f"Grid: no cell size in {axis} (give d{axis}=)")
        return float(v)

    def extent(self, axis, default):
        """The (low, high) edges along ``axis``, mm: this grid's range or ``default``."""
        r = self.y_range if axis == "y" else self.z_range
        lo, hi = (default if r is None else r)
        return float(lo), float(hi)

    def edges(self, axis, default_range, default_step=None):
        """Cell edges along ``axis``, mm: the extent cut into ``round(length / step)``
        equal cells (at least one), so each cell is about the grid's step."""
        lo, hi = self.extent(axis, default_range)
        n = max(1, int(round((hi - lo) / self.step(axis, default_step))))
        return np.linspace(lo, hi, n + 1)

    def centres(self, axis, default_range, default_step=None):
        """Cell centres along ``axis``, mm (the midpoints of :meth:`edges`)."""
        e = self.edges(axis, default_range, default_step)
        return 0.5 * (e[1:] + e[:-1])



def make_field(y, z, D, D_sem=None, count=None, *, source="", history="", scene=None, **extra):
    """Build a displacement field.

    Parameters
    ----------
    y, z : array_like
        Cell-frame coordinates of the cell centres, mm, strictly ascending.
    D : array_like, shape (len(z), len(y))
        Mean displacement divided by the slider displacement (dimensionless);
        NaN where there is no data.
    D_sem : array_like, optional
        Standard error of the mean of ``D``; NaN (unknown) if omitted.
    count : array_like, optional
        Number of samples behind each cell; 1 where ``D`` is finite if omitted.
    source, history : str
        Where the field came from and what was done to it.
    scene : dict, str or object with ``to_dict()``, optional
        The scene description; stored as JSON in the ``scene`` attribute.
    **extra : array_like
        Further ``(z, y)`` data variables, for example ``band_density``.

    Returns
    -------
    xarray.Dataset
        A validated field.
    """
    y = np.asarray(y, dtype=float)
    z = np.asarray(z, dtype=float)
    D = np.asarray(D, dtype=float)
    if D_sem is None:
        D_sem = np.full(D.shape, np.nan)
    if count is None:
        count = np.isfinite(D).astype(np.int64)
    data_vars = {
        "D": (DIMS, D),
        "D_sem": (DIMS, np.asarray(D_sem, dtype=float)),
        "count": (DIMS, np.asarray(count).astype(np.int64)),
    }
    for key, val in extra.items():
        data_vars[key] = (DIMS, np.asarray(val))
    ds = xr.Dataset(data_vars, coords={"y": ("y", y), "z": ("z", z)})
    ds["y"].attrs["units"] = "mm"
    ds["z"].attrs["units"] = "mm"
    ds["D"].attrs["units"] = "1"
    ds.attrs.update(
        source=str(source),
        history=str(history),
        scene=_scene_json(scene),
        granmri_version=__version__,
    )
    validate_field(ds)
    return ds


def add_steps(ds, step, D_step, D_sem_step=None, count_step=None):
    """A field with the field of every slider step beside its average.

    Parameters
    ----------
    ds : xarray.Dataset
        A field (its ``D``, ``D_sem``, ``count`` stay the average, dims ``(z, y)``).
    step : array_like of int
        Step numbers, strictly ascending (step k: the displacement between scans k and
        k + 1).
    D_step : array_like, shape (len(step), len(z), len(y))
        D of each step (dimensionless); NaN where a step has no data.
    D_sem_step, count_step : array_like, optional
        Their standard errors (NaN if omitted) and sample counts (1 where ``D_step`` is
        finite if omitted).

    Returns
    -------
    xarray.Dataset
        A validated copy of ``ds`` with ``D_step``, ``D_sem_step``, ``count_step``
        (dims ``("step", "z", "y")``) and the coordinate ``step``.
    """
    D_step = np.asarray(D_step, dtype=float)
    step = np.asarray(step).astype(np.int64)
    shape = (step.size, ds["z"].size, ds["y"].size)
    if D_step.shape != shape:
        raise FieldError(f"add_steps: D_step has shape {D_step.shape}, expected (step, z, y) = {shape}")
    if D_sem_step is None:
        D_sem_step = np.full(shape, np.nan)
    if count_step is None:
        count_step = np.isfinite(D_step).astype(np.int64)
    out = ds.copy()
    out = out.assign_coords(step=("step", step))
    out["step"].attrs["long_name"] = "slider step (displacement between scans step and step + 1)"
    out["D_step"] = (STEP_DIMS, D_step)
    out["D_sem_step"] = (STEP_DIMS, np.asarray(D_sem_step, dtype=float))
    out["count_step"] = (STEP_DIMS, np.asarray(count_step).astype(np.int64))
    out["D_step"].attrs["units"] = "1"
    validate_field(out, name="add_steps")
    return out


def _scene_json(scene) -> str:
    if scene is None:
        return "{}"
    if isinstance(scene, str):
        json.loads(scene)  # must be JSON
        return scene
    if hasattr(scene, "to_dict"):
        scene = scene.to_dict()
    return json.dumps(scene, sort_keys=True)


def validate_field(ds, *, name="dataset"):
    """Check that ``ds`` follows the field schema; raise :class:`FieldError` naming the problem.

    Parameters
    ----------
    ds : xarray.Dataset
    name : str
        How to call the dataset in messages (for example its file name).
    """
    if not isinstance(ds, xr.Dataset):
        raise FieldError(f"{name}: expected an xarray.Dataset, got {type(ds).__name__}")
    for c in ("y", "z"):
        if c not in ds.coords:
            raise FieldError(f"{name}: missing coordinate {c!r}")
        v = np.asarray(ds[c].values, dtype=float)
        if v.ndim != 1 or v.size == 0:
            raise FieldError(f"{name}: coordinate {c!r} must be a non-empty 1-D array")
        if not np.all(np.isfinite(v)):
            raise FieldError(f"{name}: coordinate {c!r} has non-finite values")
        if v.size > 1 and not np.all(np.diff(v) > 0):
            raise FieldError(f"{name}: coordinate {c!r} is not strictly ascending")
    for var in REQUIRED_VARS:
        if var not in ds.data_vars:
            raise FieldError(f"{name}: missing data variable {var!r}")
    stepped = [var for var in ds.data_vars if tuple(ds[var].dims) == STEP_DIMS]
    for var in ds.data_vars:
        if tuple(ds[var].dims) != DIMS and (var in REQUIRED_VARS or tuple(ds[var].dims) not in EXTRA_DIMS):
            raise FieldError(
                f"{name}: variable {var!r} has dims {tuple(ds[var].dims)}, expected {DIMS}"
                + ("" if var in REQUIRED_VARS else " or one of " + ", ".join(map(str, EXTRA_DIMS)))
            )
    if stepped or "step" in ds.dims:
        if "step" not in ds.coords:
            raise FieldError(f"{name}: variables {stepped} have a step dimension but no coordinate 'step'")
        st = np.asarray(ds["step"].values)
        if st.ndim != 1 or st.size == 0 or not np.issubdtype(st.dtype, np.integer):
            raise FieldError(f"{name}: coordinate 'step' must be a non-empty 1-D array of integer step numbers")
        if st.size > 1 and not np.all(np.diff(st) > 0):
            raise FieldError(f"{name}: coordinate 'step' is not strictly ascending")
    for attr in REQUIRED_ATTRS:
        if attr not in ds.attrs:
            raise FieldError(f"{name}: missing attribute {attr!r}")
        if not isinstance(ds.attrs[attr], str):
            raise FieldError(f"{name}: attribute {attr!r} must be a string")
    try:
        json.loads(ds.attrs["scene"])
    except json.JSONDecodeError as exc:
        raise FieldError(f"{name}: attribute 'scene' is not JSON ({exc})") from None
    return ds


def save_field(ds, path):
    """Validate ``ds`` and save it as NetCDF (scipy engine) atomically.

    Parameters
    ----------
    ds : xarray.Dataset
        A field.
    path : str or Path
        Output ``.nc`` file; written under a temporary name and renamed.  A name ending
        in ``.gz`` (``field.nc.gz``) is the same NetCDF file gzip-compressed (a Monte
        Carlo field of 0/1 plateaus shrinks about 15 times), read back by :func:`load_field`.

    Returns
    -------
    Path
    """
    validate_field(ds, name=str(path))
    out = ds.copy()
    out["count"] = out["count"].astype(np.int32)  # NetCDF3 has no int64
    if "step" in out.coords and out["step"].dtype == np.int64:
        out = out.assign_coords(step=out["step"].astype(np.int32))
    for var in out.data_vars:
        if out[var].dtype == np.int64:
            out[var] = out[var].astype(np.int32)
        elif out[var].dtype == bool:
            out[var] = out[var].astype(np.int8)
    if str(path).endswith(".gz"):
        import gzip

        data = gzip.compress(bytes(out.to_netcdf(engine="scipy")), 9, mtime=0)
        return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))
    return atomic_write(path, lambda tmp: out.to_netcdf(tmp, engine="scipy"))


def field_table(ds):
    """The field as a table, one row per (y, z) cell.

    Parameters
    ----------
    ds : xarray.Dataset
        A field.

    Returns
    -------
    pandas.DataFrame
        Columns ``y``, ``z`` (mm, cell centres), ``D``, ``D_sem`` (dimensionless; NaN
        where there is no data) and ``count`` (samples behind the cell), z-major
        (all y of the lowest z first).
    """
    import pandas as pd

    validate_field(ds)
    Y, Z = np.meshgrid(ds["y"].values, ds["z"].values)
    return pd.DataFrame({"y": Y.ravel(), "z": Z.ravel(),
                         "D": ds["D"].transpose("z", "y").values.ravel(),
                         "D_sem": ds["D_sem"].transpose("z", "y").values.ravel(),
                         "count": ds["count"].transpose("z", "y").values.ravel().astype(np.int64)})


def save_field_csv(ds, path):
    """Write the field as CSV (``y, z, D, D_sem, count``, :func:`field_table`) atomically.

    Empty ``D`` / ``D_sem`` cells mean no data.  ``pandas.read_csv(path)`` reads it
    back; lengths in mm.

    Returns
    -------
    Path
    """
    tab = field_table(ds)
    return atomic_write(path, lambda tmp: tab.to_csv(tmp, index=False, float_format="%.6g"))


def load_field(path):
    """Load and validate a field saved by :func:`save_field` (``.nc``, or ``.nc.gz``
    gzip-compressed).

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    FieldError
        If the file is not NetCDF or does not follow the schema; the message names
        the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such field file")
    try:
        if path.name.endswith(".gz"):   # a gzip-compressed NetCDF file (save_field to NAME.nc.gz)
            import gzip
            import io

            src = io.BytesIO(gzip.decompress(path.read_bytes()))
        else:
            src = path
        with xr.open_dataset(src, engine="scipy") as f:
            ds = f.load()
    except Exception as exc:  # scipy raises TypeError/ValueError on non-NetCDF files, gzip OSError
        raise FieldError(f"{path}: not a NetCDF field file ({exc})") from None
    validate_field(ds, name=str(path))
    ds["count"] = ds["count"].astype(np.int64)
    if "count_step" in ds:
        ds["count_step"] = ds["count_step"].astype(np.int64)
    return ds


def scene_dict(ds) -> dict:
    """The scene stored in a field's ``scene`` attribute, as a dict."""
    return json.loads(ds.attrs.get("scene", "{}") or "{}")


def on_grid(field, like):
    """``field`` (a field, or one of its variables) on the (y, z) grid of ``like``.

    Where the two grids agree (to rounding) the values are kept and only relabelled
    with ``like``'s coordinates; otherwise they are interpolated linearly (NaN outside
    ``field``'s grid).
    """
    if same_grid(field, like):
        return field.assign_coords(y=like["y"], z=like["z"])
    return field.interp(y=like["y"], z=like["z"])


def same_grid(a, b) -> bool:
    """Whether two fields (or variables) have the same (y, z) grid: as many ``y`` and ``z``
    coordinates, equal to rounding (:func:`numpy.allclose`)."""
    return bool(a["y"].size == b["y"].size and a["z"].size == b["z"].size
                and np.allclose(a["y"], b["y"]) and np.allclose(a["z"], b["z"]))


def values_at(field, y, z, *, var="D", min_cover=0.5):
    """A field's variable read at points: bilinear between its (y, z) nodes, clamped at its
    grid's edges.

    The interpolation of :func:`granmri.tracers.table_interpolator` (the one the synthetic
    renderer moves its tracers with).  A field that covers the whole cell (a model field)
    stops its nodes short of the walls; a point between the outer nodes and a wall takes
    the outer nodes' values, within the outer nodes' own half cell (:func:`cell_edges`);
    a point beyond it is NaN (the field does not reach it).  Where nodes are NaN (no data there) a point is read from the
    finite nodes around it, weighted as the interpolant weighs them, and is NaN where those
    carry less than ``min_cover`` of the weight -- as :func:`cell_means` treats a cell that
    the field's data covers too little (holes are not filled from farther nodes).

    Parameters
    ----------
    field : xarray.Dataset
        Values on a (y, z) grid (mm).
    y, z : array_like
        The points, mm (1-D, of one length).
    var : str
        The variable, with dims ``y`` and ``z``.
    min_cover : float
        The least weight of finite nodes a point needs.

    Returns
    -------
    numpy.ndarray
        The values at the points; NaN beyond the field's outer cell edges, and everywhere
        where ``field[var]`` has no finite value.
    """
    from granmri.tracers import table_interpolator

    yc, zc = field["y"].values.astype(float), field["z"].values.astype(float)
    T = field[var].transpose("z", "y").values.astype(float)
    y, z = np.asarray(y, float), np.asarray(z, float)
    # the outer nodes stand for their own half cell only: a point farther out (a field that
    # does not reach it, a model cut short of the walls) has no value, not the edge's
    inside = np.ones(y.shape, bool)
    for c, v in ((yc, y), (zc, z)):
        e = cell_edges(c) if c.size > 1 else np.array([-np.inf, np.inf])
        inside &= (v >= e[0] - 1e-9) & (v <= e[-1] + 1e-9)
    ok = np.isfinite(T)
    if not ok.any():
        return np.full(y.shape, np.nan)
    if ok.all():
        return np.where(inside, table_interpolator(yc, zc, T)(y, z), np.nan)
    num = table_interpolator(yc, zc, np.where(ok, T, 0.0))(y, z)
    cover = np.where(inside, table_interpolator(yc, zc, ok.astype(float))(y, z), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cover >= min_cover, num / cover, np.nan)


def cell_edges(centres):
    """Edges of the cells centred at ``centres`` (mm, ascending): midway between
    neighbouring centres, the outer edges half a spacing beyond the outer centres (a
    single centre: a cell of zero extent)."""
    c = np.asarray(centres, dtype=float)
    if c.size < 2:
        return np.array([c[0], c[0]]) if c.size else np.zeros(0)
    mid = 0.5 * (c[1:] + c[:-1])
    return np.r_[c[0] - (mid[0] - c[0]), mid, c[-1] + (c[-1] - mid[-1])]


def _mean_weights(nodes, lo, hi):
    """``W[k, j]``: the weight of node ``j`` in the mean over ``[lo[k], hi[k]]`` of the
    piecewise-linear interpolant through ``nodes`` (zero outside the nodes), so that
    ``W @ values`` is that mean times the covered fraction ``W.sum(1)`` of the interval.
    An interval of zero length takes the linear interpolation weights at its point."""
    nodes = np.asarray(nodes, dtype=float)
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    W = np.zeros((lo.size, nodes.size))
    if nodes.size == 1:
        W[:, 0] = (lo <= nodes[0] + 1e-9) & (hi >= nodes[0] - 1e-9)
        return W
    h = np.diff(nodes)
    a = np.maximum(lo[:, None], nodes[None, :-1])
    b = np.minimum(hi[:, None], nodes[None, 1:])
    overlap = np.clip(b - a, 0.0, None)
    t = (0.5 * (a + b) - nodes[None, :-1]) / h[None, :]   # the overlap's midpoint in its interval
    width = hi - lo
    point = width <= 1e-12 * max(1.0, float(np.ptp(nodes)))
    with np.errstate(invalid="ignore", divide="ignore"):
        W[:, :-1] += np.where(point[:, None], 0.0, overlap * (1.0 - t) / width[:, None])
        W[:, 1:] += np.where(point[:, None], 0.0, overlap * t / width[:, None])
    for k in np.nonzero(point)[0]:
        x = lo[k]
        if nodes[0] - 1e-9 <= x <= nodes[-1] + 1e-9:
            j = int(np.clip(np.searchsorted(nodes, x, side="right") - 1, 0, nodes.size - 2))
            u = float(np.clip((x - nodes[j]) / h[j], 0.0, 1.0))
            W[k, j] += 1.0 - u
            W[k, j + 1] += u
    return W


#: The non-index coordinates of a field that give, for each column (``y``) and each row
#: (``z``), the part of its cells that the samples' centres can reach, mm
#: (:func:`add_reach`, :func:`cell_reach`).
REACH_COORDS = {"y": ("y_reach_lo", "y_reach_hi"), "z": ("z_reach_lo", "z_reach_hi")}


def add_reach(ds, *, y=None, z=None):
    """A field whose cells record the part of them that the samples' centres can reach.

    A tracer's centre stays at least its radius from a wall: in a cell beside the
    bottom, a side wall or the free surface the samples fill only the part of the cell
    beyond that distance, and the cell's value is the mean over that part
    (:func:`cell_means` then averages a reference over it).  The bounds are stored as
    the non-index coordinates :data:`REACH_COORDS` (``y_reach_lo``, ``y_reach_hi`` along
    ``y``, ``z_reach_lo``, ``z_reach_hi`` along ``z``): each column's and row's cell
    edges (:func:`cell_edges`) clipped to the range, so interior cells keep their whole
    extent (a cell wholly outside it: zero extent at its edge nearest the range).  The data
    variables are unchanged; a field without these coordinates is one whose samples
    fill every cell.

    Parameters
    ----------
    ds : xarray.Dataset or xarray.DataArray
        A field (or one of its variables).
    y, z : (float, float), optional
        The range the samples' centres can reach along that axis, mm (tracers of
        diameter d in a cell 0 .. W wide: ``(d / 2, W - d / 2)``); ``None`` or an
        infinite bound: that side is not limited.

    Returns
    -------
    xarray.Dataset or xarray.DataArray
        ``ds`` with the four coordinates (mm).

    Raises
    ------
    FieldError
        A range that is not ``lo <= hi``.
    """
    out = ds
    for c, rng in (("y", y), ("z", z)):
        e = cell_edges(ds[c].values)
        lo, hi = (-np.inf, np.inf) if rng is None else (float(rng[0]), float(rng[1]))
        if not lo <= hi:
            raise FieldError(f"add_reach: the {c} range the samples reach must be lo <= hi (mm), got {rng!r}")
        a = np.minimum(np.maximum(e[:-1], lo), e[1:])
        b = np.maximum(np.minimum(e[1:], hi), a)
        a = np.minimum(a, b)
        names = REACH_COORDS[c]
        out = out.assign_coords({names[0]: (c, a), names[1]: (c, b)})
        for n, side in zip(names, ("lower", "upper")):
            out[n].attrs.update(units="mm", long_name=f"{side} {c} bound of the part of each cell the samples' "
                                                      "centres reach")
    return out


def cell_reach(like, axis, *, reach=True):
    """The extent of each cell of ``like`` along ``axis`` that its samples fill, mm.

    Parameters
    ----------
    like : xarray.Dataset or xarray.DataArray
        The cells: coordinate ``axis`` (mm, ascending) are their centres.
    axis : {"y", "z"}
    reach : bool
        Use ``like``'s reach coordinates (:func:`add_reach`) where it has them; False:
        the whole cells.

    Returns
    -------
    lo, hi : numpy.ndarray
        The bounds of each cell (its :func:`cell_edges` where ``like`` records no reach).
    centre : numpy.ndarray
        The centre of that extent (the cell centres, ``like[axis]``, where ``like``
        records no reach).
    """
    e = cell_edges(like[axis].values)
    names = REACH_COORDS[axis]
    if reach and all(n in like.coords for n in names):
        lo = np.asarray(like[names[0]].values, dtype=float)
        hi = np.asarray(like[names[1]].values, dtype=float)
        return lo, hi, 0.5 * (lo + hi)
    return e[:-1], e[1:], np.asarray(like[axis].values, dtype=float)


def cell_means(field, like, *, min_cover=0.5, reach=True):
    """``field`` (a field, or one of its variables) averaged over each cell of ``like``.

    The mean over each cell's y and z extent (:func:`cell_edges` of ``like``'s
    coordinates) of ``field``'s bilinear interpolant, computed exactly (the interpolant
    is separable, so the mean is ``W_z F W_y^T`` with the cell means of the hat
    functions).  This is what a measured cell holds: the mean of the samples (tracers,
    colour boundaries) spread over it, and it is what a field finer than the cells
    must be compared with -- at a step narrower than a cell the value at the cell
    centre is not the cell's mean.  Along an axis where ``field`` is not finer than the
    cells (its spacing at least 0.99 of theirs: its values are cell values themselves,
    a measured field for example) it is interpolated linearly at the cell centres
    instead, and where the two grids agree (to rounding) the values are kept, as in
    :func:`on_grid`.

    Beside a wall the samples cannot fill the whole cell: a tracer's centre stays at
    least its radius (0.375 mm for the paper's 0.75 mm poppy seeds) from the bottom, the
    side walls and the free surface.  Where ``like`` records the part of its cells that
    the samples reach (the coordinates :data:`REACH_COORDS`, :func:`add_reach`; written
    by :func:`granmri.mri.analyze`), the mean is over that part -- that is what such a
    cell measures.  Along an axis where ``field`` is not finer the value at that part's
    centre is interpolated, between ``field``'s values placed at the centres of the parts
    of its own cells that it records (a measured field on another grid: the two bottom
    rows' values agree where both are the mean over 0.375 .. 0.8 mm).  Without the
    coordinates (or with ``reach=False``) the whole cells and the cell centres.

    Parameters
    ----------
    field : xarray.Dataset or xarray.DataArray
        Values on a (y, z) grid (mm); every variable with both dims is averaged, the
        others are dropped (a Dataset) or kept unchanged.
    like : xarray.Dataset or xarray.DataArray
        The cells: coordinates ``y`` and ``z`` (mm, ascending) are their centres.
    min_cover : float
        Cells of which less than this fraction is covered by ``field``'s finite values
        (its grid's extent, NaN nodes) are NaN; the others are the mean over the covered
        part.
    reach : bool
        Average over the part of each cell that ``like``'s samples reach where ``like``
        records it (:func:`add_reach`); False: over the whole cell.

    Returns
    -------
    xarray.Dataset or xarray.DataArray
        On ``like``'s (y, z) coordinates; averaged variables are float.
    """
    if same_grid(field, like):
        return field.assign_coords(y=like["y"], z=like["z"])
    W = {}
    for c in ("y", "z"):
        e = cell_edges(like[c].values)
        lo, hi, mid = cell_reach(like, c, reach=reach)
        nodes = field[c].values
        finer = nodes.size > 1 and float(np.median(np.diff(nodes))) < 0.99 * float(np.median(np.diff(e)))
        if finer:
            W[c] = _mean_weights(nodes, lo, hi)
        else:   # cell values: each sits at the centre of the part of its cell its samples reach
            W[c] = _mean_weights(cell_reach(field, c, reach=reach)[2], mid, mid)
    Wy, Wz = W["y"], W["z"]

    def average(da):
        other = [d for d in da.dims if d not in ("z", "y")]
        v = da.transpose(*other, "z", "y").values.astype(float)
        ok = np.isfinite(v)
        num = np.einsum("kz,...zy,ly->...kl", Wz, np.where(ok, v, 0.0), Wy, optimize=True)
        cover = np.einsum("kz,...zy,ly->...kl", Wz, ok.astype(float), Wy, optimize=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(cover >= min_cover, num / cover, np.nan)
        coords = {d: da[d] for d in other if d in da.coords}
        coords.update(y=like["y"].values, z=like["z"].values)
        res = xr.DataArray(out, dims=(*other, "z", "y"), coords=coords, attrs=da.attrs)
        return res.transpose(*[d for d in da.dims])

    if isinstance(field, xr.DataArray):
        return average(field)
    data = {k: average(v) for k, v in field.data_vars.items() if "y" in v.dims and "z" in v.dims}
    data.update({k: v for k, v in field.data_vars.items() if "y" not in v.dims and "z" not in v.dims})
    out = xr.Dataset(data, attrs=field.attrs)
    out["y"].attrs.update(field["y"].attrs)
    out["z"].attrs.update(field["z"].attrs)
    return out


def measured_cell_means(field, measured, *, reach=True):
    """``field`` as a measured field sees it: averaged over each of its cells
    (:func:`cell_means`) and kept only at the cells where ``measured`` has data (NaN
    where it has none), so that both are read at the same cells (the one implementation
    behind :func:`granmri.compare.compare_fields`'s zone fits and
    :func:`model.fit.at_measured_cells`).

    Parameters
    ----------
    field : xarray.Dataset or xarray.DataArray
        Values on a (y, z) grid (mm), for example a model field; a field already on
        ``measured``'s cells is kept as it is and only masked.
    measured : xarray.Dataset
        The measured field: its (y, z) cells and, from its ``D``, which of them hold data.
    reach : bool
        Passed to :func:`cell_means`.

    Returns
    -------
    xarray.Dataset or xarray.DataArray
        On ``measured``'s (y, z) coordinates; every variable with both dims NaN where
        ``measured.D`` is not finite (whatever its other dims, a step for example).
    """
    out = cell_means(field, measured, reach=reach)
    has = xr.DataArray(np.isfinite(measured["D"].transpose("z", "y").values), dims=("z", "y"))

    def mask(da):
        return da.where(has).transpose(*da.dims) if "y" in da.dims and "z" in da.dims else da

    if isinstance(out, xr.DataArray):
        return mask(out)
    for k in list(out.data_vars):
        out[k] = mask(out[k])
    return out


@dataclass(frozen=True)
class FieldDifference:
    """The RMS difference of two fields' D (:func:`field_rms_difference`).

    Attributes
    ----------
    rms : float
        RMS of ``a.D - b.D`` over the cells compared (dimensionless); NaN if none.
    n_cells : int
        Number of cells where both fields have data.
    """

    rms: float
    n_cells: int


def field_rms_difference(a, b) -> FieldDifference:
    """RMS of ``a.D - b.D`` over cells where both are finite, ``b`` averaged over each cell
    of ``a`` (:func:`cell_means`: ``a`` is the measured field, ``b`` the finer reference).

    Returns
    -------
    FieldDifference
        ``rms`` (NaN if the fields share no cells with data) and ``n_cells``.
    """
    diff = (a["D"] - cell_means(b["D"], a)).values
    ok = np.isfinite(diff)
    if not ok.any():
        return FieldDifference(float("nan"), 0)
    return FieldDifference(float(np.sqrt(np.mean(diff[ok] ** 2))), int(ok.sum()))


#: Axis and colour-bar labels of the field variables with their units: D is the
#: displacement divided by the slider's (dimensionless, "slider = 1").
VAR_LABELS = {"D": "D (slider = 1)",
              "D_sem": "D_sem (slider = 1)",
              "band_density": "band density (fraction of bands)",
              "count": "count (samples)"}


def plot_field(ds, ax=None, scene=None, *, var="D", cmap="viridis", vmin=None, vmax=None, title=None,
               label=None, nodata_note=True):
    """Draw a field variable as a (y, z) map with a colour bar and mm axes.

    The colour bar is as tall as the map; it shows an arrow (``extend``) where the data
    go beyond ``vmin`` / ``vmax``.  Cells without data (NaN) are drawn light grey and,
    if there are any and ``nodata_note``, named in the title.

    Parameters
    ----------
    ds : xarray.Dataset
        A field.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; a new figure if omitted.
    scene : object with ``material_index(y, z)``, optional
        A :class:`model.Scene` (or anything with that method); its material
        interfaces are drawn as white lines.
    var : str
        Variable to draw (``"D"`` by default).
    cmap, vmin, vmax, title
        Passed to matplotlib; ``D`` defaults to the range 0..1.
    label : str, optional
        Colour-bar label (default: :data:`VAR_LABELS`, with units).
    nodata_note : bool
        Name the grey no-data cells in the title.

    Returns
    -------
    matplotlib.axes.Axes
    """
    import matplotlib.pyplot as plt
    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 4.5))
    if var == "D":
        vmin = 0.0 if vmin is None else vmin
        vmax = 1.0 if vmax is None else vmax
    y = ds["y"].values
    z = ds["z"].values
    vals = ds[var].transpose("z", "y").values
    cm = plt.get_cmap(cmap).with_extremes(bad="0.85")
    im = ax.pcolormesh(y, z, vals, shading="nearest", cmap=cm, vmin=vmin, vmax=vmax)
    fin = vals[np.isfinite(vals)]
    lo, hi = im.norm.vmin, im.norm.vmax
    over = fin.size and fin.max() > hi * (1 + 1e-9) + 1e-12
    under = fin.size and fin.min() < lo - 1e-9 * abs(lo) - 1e-12
    extend = "both" if over and under else "max" if over else "min" if under else "neither"
    ax.set_aspect("equal")
    cax = ax.inset_axes([1.03, 0.0, 0.04, 1.0])  # as tall as the map; part of the axes for tight layouts
    label = label or VAR_LABELS.get(var, var)
    if ax.get_data_ratio() < 0.75 and " (" in label:  # a flat map has a short bar: the unit on a second line
        label = label.replace(" (", "\n(", 1)
    ax.figure.colorbar(im, cax=cax, label=label, extend=extend)
    if scene is not None:
        draw_interfaces(ax, scene, (y.min(), y.max()), (z.min(), z.max()))
    ax.set_xlabel("y (mm)")
    ax.set_ylabel("z (mm)")
    if nodata_note and np.isnan(vals).any():  # the grey cells are named in the title
        title = f"{title} (grey: no data)" if title else "grey: no data"
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def draw_interfaces(ax, scene, yrange=None, zrange=None, *, color="w", n=600, **kw):
    """Draw the material interfaces of ``scene`` (anything with ``material_index(y, z)``,
    ``width`` and ``height``) on ``ax`` as contour lines."""
    y0, y1 = yrange if yrange is not None else (0.0, scene.width)
    z0, z1 = zrange if zrange is not None else (0.0, scene.height)
    yy = np.linspace(y0, y1, n)
    zz = np.linspace(z0, z1, n)
    Y, Z = np.meshgrid(yy, zz)
    idx = np.asarray(scene.material_index(Y.ravel(), Z.ravel())).reshape(Y.shape)
    if np.unique(idx).size > 1:
        levels = np.arange(idx.min(), idx.max()) + 0.5
        ax.contour(Y, Z, idx, levels=levels, colors=color, linewidths=1.0, **kw)
    return ax
