"""Scenes: the one description of a shear cell that the model, the renderers and the
reports share.

A scene is a TOML file (schema in ``model/scenes/README.md``) loaded into a frozen,
validated :class:`Scene`.  Lengths are mm, angles in scene files are degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

__all__ = ["SceneError", "Material", "Layer", "Scene", "load_scene", "scene_path", "list_scenes"]

SCENE_DIR = Path(__file__).with_name("scenes")

_TOP_KEYS = {"name", "cell", "width", "height", "split", "pressure", "load", "janssen",
             "materials", "layers", "band", "walls", "description"}
_PRESSURES = ("hydrostatic", "equilibrated", "uniform")
_JANSSEN_KEYS = {"k", "wall_friction"}
_CALIBRATION_KEYS = ("grain", "a_over_d")
_MATERIAL_KEYS = {"mu", "density", "grain", "a_over_d", "colors"}
_LAYER_KEYS = {"material", "below", "above", "left_of", "right_of", "polygon"}
_BAND_KEYS = {"start", "end"}
_WALL_KEYS = {"left", "right", "bottom", "top"}


class SceneError(ValueError):
    """An invalid scene; the message names the file (if any) and the key."""


@dataclass(frozen=True)
class Material:
    """A granular material.

    Attributes
    ----------
    name : str
    mu : float
        Effective friction coefficient (> 0).
    density : float
        Bulk density, g/cm^3 (only ratios matter).
    grain : float or None
        Grain diameter d, mm; None if the scene does not give it (no default: the
        Monte Carlo mesh refuses an uncalibrated material, :meth:`Scene.require_calibration`).
    a_over_d : float or None
        Monte Carlo mesh constant a divided by d (calibrated per material); None if not given.
    colors : tuple of str
        Two colour names for excavation stripes (renderers only).
    """

    name: str
    mu: float
    density: float = 1.0
    grain: float | None = None
    a_over_d: float | None = None
    colors: tuple = ()

    @property
    def a(self) -> float:
        """Monte Carlo lattice constant a = a_over_d * grain, mm.

        Raises
        ------
        SceneError
            If ``grain`` or ``a_over_d`` is not given (naming the missing keys)."""
        missing = [f"materials.{self.name}.{k}" for k in _CALIBRATION_KEYS if getattr(self, k) is None]
        if missing:
            raise SceneError(f"material {self.name!r} is not calibrated for the Monte Carlo mesh: missing "
                             f"{', '.join(repr(m) for m in missing)} (no default; glass beads: grain 0.48, "
                             "a_over_d 0.42; corundum: grain 0.33, a_over_d 0.11)")
        return self.a_over_d * self.grain


@dataclass(frozen=True)
class Layer:
    """A region of one material: every given condition must hold (logical and).

    Attributes are in mm: ``below`` (z < below), ``above`` (z >= above),
    ``left_of`` (y < left_of), ``right_of`` (y >= right_of), ``polygon``
    (a simple polygon of (y, z) vertices; points inside).  No condition: everywhere.
    """

    material: str
    below: float | None = None
    above: float | None = None
    left_of: float | None = None
    right_of: float | None = None
    polygon: tuple | None = None

    def contains(self, y, z):
        """Boolean array: which points (y, z) (mm) satisfy the layer's conditions."""
        y = np.asarray(y, dtype=float)
        z = np.asarray(z, dtype=float)
        m = np.ones(np.broadcast(y, z).shape, dtype=bool)
        if self.below is not None:
            m &= z < self.below
        if self.above is not None:
            m &= z >= self.above
        if self.left_of is not None:
            m &= y < self.left_of
        if self.right_of is not None:
            m &= y >= self.right_of
        if self.polygon is not None:
            m &= _point_in_polygon(y, z, np.asarray(self.polygon, dtype=float))
        return m

    def lines(self):
        """The straight boundary pieces of the layer's region: a list of ``("h", z)``
        (horizontal line), ``("v", y)`` (vertical line) and ``("s", (y0, z0, y1, z1))``
        (polygon edge) entries, as in :meth:`Scene.boundary_lines`."""
        out = []
        if self.below is not None:
            out.append(("h", self.below))
        if self.above is not None:
            out.append(("h", self.above))
        if self.left_of is not None:
            out.append(("v", self.left_of))
        if self.right_of is not None:
            out.append(("v", self.right_of))
        if self.polygon is not None:
            p = np.asarray(self.polygon, dtype=float)
            for i in range(len(p)):
                a, b = p[i], p[(i + 1) % len(p)]
                out.append(("s", (a[0], a[1], b[0], b[1])))
        return out


def _point_in_polygon(y, z, poly):
    """Even-odd rule, vectorised over points."""
    inside = np.zeros(np.broadcast(y, z).shape, dtype=bool)
    n = len(poly)
    for i in range(n):
        y0, z0 = poly[i]
        y1, z1 = poly[(i + 1) % n]
        cond = (z0 > z) != (z1 > z)
        with np.errstate(divide="ignore", invalid="ignore"):
            yc = y0 + (z - z0) * (y1 - y0) / (z1 - z0)
        inside ^= cond & (y < yc)
    return inside


def _segments_intersect(p1, p2, p3, p4):
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(p3, p4, p1), orient(p3, p4, p2)
    d3, d4 = orient(p1, p2, p3), orient(p1, p2, p4)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def _polygon_self_intersects(poly):
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        for j in range(i + 1, n):
            if j == i or (j + 1) % n == i or j == (i + 1) % n:
                continue
            c, d = poly[j], poly[(j + 1) % n]
            if _segments_intersect(a, b, c, d):
                return True
    return False


@dataclass(frozen=True)
class Scene:
    """A straight shear cell's cross-section, its materials, pressure model and band ends.

    Use :func:`load_scene` or :meth:`Scene.from_dict`; direct construction is
    validated too.

    Attributes
    ----------
    name : str
    cell : {"closed", "open"}
        ``"closed"``: the band runs from bottom corner (0, 0) to (width, 0) (or the
        ``band`` ends) and the region below it moves with the bottom.  ``"open"``:
        split-bottom cell, band from (split, 0) to any point of the free top surface;
        the region y > band moves.
    width, height : float
        Cell width (y runs 0..width) and filling height (z runs 0..height), mm.
    split : float or None
        Split line position (open cells), mm.
    pressure : {"hydrostatic", "equilibrated", "uniform"}
        ``"hydrostatic"``: per column, p(y, z) = top load + weight of the column above
        (y, z) with each material's density; ``"equilibrated"``: laterally equilibrated,
        p(z) = top load + integral from z to the top of the mean density across the cell
        at each height (a function of depth only); ``"uniform"``: p = 1.  The two
        hydrostatic forms agree for horizontal layers; across a vertical interface the
        per-column form jumps by the density ratio.
    load : float
        Top load in units of the total weight of the grains.
    janssen : tuple
        ``(("k", K), ("wall_friction", mu_w))`` for Janssen screening of the hydrostatic
        forms by the side walls (y = 0, width), or empty (no screening); see
        :attr:`screening_length`.
    materials : tuple of Material
    layers : tuple of Layer
        First match wins; a point matched by no layer is an error at validation.
    band_start, band_end : tuple or None
        Fixed band ends (y, z), mm, on the cell boundary (closed cells).
    walls : dict
        Friction of walls that may carry the band (``left``, ``right``, ``bottom``,
        ``top``); a wall not named takes part in no band.
    description : str
    """

    name: str
    cell: str
    width: float
    height: float
    materials: tuple
    layers: tuple
    split: float | None = None
    pressure: str = "hydrostatic"
    load: float = 0.0
    janssen: tuple = ()
    band_start: tuple | None = None
    band_end: tuple | None = None
    walls: tuple = ()
    description: str = ""
    source: str = field(default="", compare=False)

    def __post_init__(self):
        self._validate()

    # ------------------------------------------------------------------ I/O
    @classmethod
    def from_dict(cls, d, *, source=""):
        """Build a validated scene from a dict with the TOML schema's keys.

        Raises
        ------
        SceneError
            Naming ``source`` (if given) and the offending key.
        """
        where = f"{source}: " if source else ""
        if not isinstance(d, dict):
            raise SceneError(f"{where}scene must be a table, got {type(d).__name__}")
        unknown = set(d) - _TOP_KEYS
        if unknown:
            raise SceneError(f"{where}unknown key {sorted(unknown)[0]!r} "
                             f"(allowed: {', '.join(sorted(_TOP_KEYS))})")
        for key in ("name", "cell", "width", "height", "materials", "layers"):
            if key not in d:
                raise SceneError(f"{where}missing key {key!r}")
        mats = d["materials"]
        if not isinstance(mats, dict) or not mats:
            raise SceneError(f"{where}'materials' must be a non-empty table of materials")
        materials = []
        for mname, m in mats.items():
            if not isinstance(m, dict):
                raise SceneError(f"{where}'materials.{mname}' must be a table")
            unk = set(m) - _MATERIAL_KEYS
            if unk:
                raise SceneError(f"{where}unknown key 'materials.{mname}.{sorted(unk)[0]}'")
            if "mu" not in m:
                raise SceneError(f"{where}missing key 'materials.{mname}.mu'")
            kw = {k: v for k, v in m.items() if k != "colors"}
            for k, v in kw.items():
                _check_number(v, f"materials.{mname}.{k}", where)
            colors = tuple(m.get("colors", ()))
            materials.append(Material(name=str(mname), colors=colors, **{k: float(v) for k, v in kw.items()}))
        layers_in = d["layers"]
        if not isinstance(layers_in, list) or not layers_in:
            raise SceneError(f"{where}'layers' must be a non-empty array of tables")
        layers = []
        for i, L in enumerate(layers_in):
            if not isinstance(L, dict):
                raise SceneError(f"{where}'layers[{i}]' must be a table")
            unk = set(L) - _LAYER_KEYS
            if unk:
                raise SceneError(f"{where}unknown key 'layers[{i}].{sorted(unk)[0]}'")
            if "material" not in L:
                raise SceneError(f"{where}missing key 'layers[{i}].material'")
            kw = {}
            for k in ("below", "above", "left_of", "right_of"):
                if k in L:
                    _check_number(L[k], f"layers[{i}].{k}", where)
                    kw[k] = float(L[k])
            if "polygon" in L:
                poly = L["polygon"]
                try:
                    arr = np.asarray(poly, dtype=float)
                except (TypeError, ValueError):
                    raise SceneError(f"{where}'layers[{i}].polygon' must be a list of [y, z] pairs") from None
                if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
                    raise SceneError(f"{where}'layers[{i}].polygon' must be at least 3 [y, z] pairs")
                if not np.all(np.isfinite(arr)):
                    raise SceneError(f"{where}'layers[{i}].polygon' has a non-finite number")
                kw["polygon"] = tuple(tuple(map(float, p)) for p in arr)
            layers.append(Layer(material=str(L["material"]), **kw))
        band = d.get("band", {}) or {}
        if not isinstance(band, dict):
            raise SceneError(f"{where}'band' must be a table")
        unk = set(band) - _BAND_KEYS
        if unk:
            raise SceneError(f"{where}unknown key 'band.{sorted(unk)[0]}'")
        ends = {}
        for k in ("start", "end"):
            if k in band:
                v = band[k]
                if not (isinstance(v, (list, tuple)) and len(v) == 2):
                    raise SceneError(f"{where}'band.{k}' must be [y, z]")
                for c in v:
                    _check_number(c, f"band.{k}", where)
                ends[k] = (float(v[0]), float(v[1]))
        walls = d.get("walls", {}) or {}
        if not isinstance(walls, dict):
            raise SceneError(f"{where}'walls' must be a table")
        unk = set(walls) - _WALL_KEYS
        if unk:
            raise SceneError(f"{where}unknown key 'walls.{sorted(unk)[0]}'")
        for k, v in walls.items():
            _check_number(v, f"walls.{k}", where)
        janssen = d.get("janssen", {}) or {}
        if not isinstance(janssen, dict):
            raise SceneError(f"{where}'janssen' must be a table with keys k, wall_friction")
        unk = set(janssen) - _JANSSEN_KEYS
        if unk:
            raise SceneError(f"{where}unknown key 'janssen.{sorted(unk)[0]}' (allowed: k, wall_friction)")
        for k in sorted(_JANSSEN_KEYS):
            if janssen and k not in janssen:
                raise SceneError(f"{where}missing key 'janssen.{k}'")
            if k in janssen:
                _check_number(janssen[k], f"janssen.{k}", where)
        for key in ("width", "height", "split", "load"):
            if key in d:
                _check_number(d[key], key, where)
        try:
            return cls(
                name=str(d["name"]),
                cell=str(d["cell"]),
                width=float(d["width"]),
                height=float(d["height"]),
                split=None if d.get("split") is None else float(d["split"]),
                pressure=str(d.get("pressure", "hydrostatic")),
                load=float(d.get("load", 0.0)),
                janssen=tuple(sorted((k, float(v)) for k, v in janssen.items())),
                materials=tuple(materials),
                layers=tuple(layers),
                band_start=ends.get("start"),
                band_end=ends.get("end"),
                walls=tuple(sorted((k, float(v)) for k, v in walls.items())),
                description=str(d.get("description", "")),
                source=str(source),
            )
        except SceneError as exc:
            if source and not str(exc).startswith(str(source)):
                raise SceneError(f"{source}: {exc}") from None
            raise

    def to_dict(self) -> dict:
        """The scene as a plain dict with the TOML schema's keys (round-trips through
        :meth:`from_dict`)."""
        d = {
            "name": self.name,
            "cell": self.cell,
            "width": self.width,
            "height": self.height,
            "pressure": self.pressure,
            "load": self.load,
            "materials": {},
            "layers": [],
        }
        if self.split is not None:
            d["split"] = self.split
        if self.janssen:
            d["janssen"] = dict(self.janssen)
        if self.description:
            d["description"] = self.description
        for m in self.materials:
            md = {"mu": m.mu, "density": m.density}
            md.update({k: getattr(m, k) for k in _CALIBRATION_KEYS if getattr(m, k) is not None})
            if m.colors:
                md["colors"] = list(m.colors)
            d["materials"][m.name] = md
        for L in self.layers:
            ld = {"material": L.material}
            for k in ("below", "above", "left_of", "right_of"):
                v = getattr(L, k)
                if v is not None:
                    ld[k] = v
            if L.polygon is not None:
                ld["polygon"] = [list(p) for p in L.polygon]
            d["layers"].append(ld)
        band = {}
        if self.band_start is not None:
            band["start"] = list(self.band_start)
        if self.band_end is not None:
            band["end"] = list(self.band_end)
        if band:
            d["band"] = band
        if self.walls:
            d["walls"] = dict(self.walls)
        return d

    def replace(self, **changes) -> "Scene":
        """A validated copy with some top-level fields or dict keys changed.

        Keys are those of :meth:`to_dict` (``materials`` and ``layers`` replace the
        whole table)."""
        d = self.to_dict()
        d.update(changes)
        return Scene.from_dict(d)

    # ------------------------------------------------------------ validation
    def _validate(self):
        if self.cell not in ("closed", "open"):
            raise SceneError(f"'cell' must be \"closed\" or \"open\", got {self.cell!r}")
        if self.pressure not in _PRESSURES:
            raise SceneError(f"'pressure' must be one of {', '.join(repr(p) for p in _PRESSURES)}, "
                             f"got {self.pressure!r}")
        jd = dict(self.janssen)
        if jd:
            if set(jd) != _JANSSEN_KEYS:
                raise SceneError("'janssen' needs exactly the keys k, wall_friction")
            if self.pressure == "uniform":
                raise SceneError("'janssen' screening applies to a hydrostatic pressure, not to "
                                 "pressure = \"uniform\"")
            for k, v in jd.items():
                if not math.isfinite(v) or v <= 0:
                    raise SceneError(f"'janssen.{k}' must be > 0, got {v}")
        for key in ("width", "height"):
            v = getattr(self, key)
            if not math.isfinite(v) or v <= 0:
                raise SceneError(f"'{key}' must be a positive finite number of mm, got {v}")
        if not math.isfinite(self.load) or self.load < 0:
            raise SceneError(f"'load' must be a finite number >= 0, got {self.load}")
        names = [m.name for m in self.materials]
        if len(set(names)) != len(names):
            raise SceneError("'materials' has a repeated name")
        for m in self.materials:
            if not math.isfinite(m.mu) or m.mu <= 0:
                raise SceneError(f"'materials.{m.name}.mu' must be > 0, got {m.mu}")
            for k in ("density",) + _CALIBRATION_KEYS:
                v = getattr(m, k)
                if v is None and k in _CALIBRATION_KEYS:
                    continue
                if not math.isfinite(v) or v <= 0:
                    raise SceneError(f"'materials.{m.name}.{k}' must be > 0, got {v}")
        for i, L in enumerate(self.layers):
            if L.material not in names:
                raise SceneError(f"'layers[{i}].material' references undefined material {L.material!r} "
                                 f"(defined: {', '.join(names)})")
            if L.polygon is not None and _polygon_self_intersects(L.polygon):
                raise SceneError(f"'layers[{i}].polygon' self-intersects")
        if self.cell == "open":
            split = self.width / 2 if self.split is None else self.split
            if not (0 < split < self.width):
                raise SceneError(f"'split' must lie inside the cell (0 < split < {self.width}), got {split}")
            object.__setattr__(self, "split", float(split))
            if self.band_start is not None or self.band_end is not None:
                raise SceneError("'band' ends are for closed cells; an open cell's band starts at 'split'")
        else:
            if self.split is not None:
                raise SceneError("'split' is for open cells only")
            for k, v in (("start", self.band_start), ("end", self.band_end)):
                if v is not None and not self.on_boundary(*v):
                    raise SceneError(f"'band.{k}' = {list(v)} is not on the cell boundary "
                                     f"(0..{self.width} x 0..{self.height})")
        for k, v in self.walls:
            if k not in _WALL_KEYS:
                raise SceneError(f"unknown key 'walls.{k}'")
            if not math.isfinite(v) or v <= 0:
                raise SceneError(f"'walls.{k}' must be a friction > 0, got {v}")
        # every point of the cell must belong to some layer
        yy, zz = np.meshgrid(np.linspace(0, self.width, 61), np.linspace(0, self.height, 61))
        idx = self.material_index(yy.ravel(), zz.ravel(), strict=False)
        if np.any(idx < 0):
            j = int(np.argmax(idx < 0))
            raise SceneError(f"'layers': point (y={yy.ravel()[j]:.3g}, z={zz.ravel()[j]:.3g}) mm belongs "
                             "to no layer; add a last layer without conditions")
        self._check_layer_coverage()

    def _check_layer_coverage(self):
        """Refuse a layer that covers no part of the cell: a condition outside the cell
        (``below = 50`` in a 40 mm cell), a polygon outside it, or a region all taken by
        the layers before it.  Such a layer would be accepted and silently unused.  An
        interface put exactly on the cell's boundary (``below = 0``, ``left_of = width``:
        one material everywhere, a numerical extreme) is allowed."""
        lim = {"below": ("z", self.height), "above": ("z", self.height),
               "left_of": ("y", self.width), "right_of": ("y", self.width)}
        edge = False  # some interface lies exactly on the cell's boundary (a numerical extreme)
        for i, L in enumerate(self.layers):
            for k, (c, top) in lim.items():
                v = getattr(L, k)
                if v is not None and not (0 <= v <= top):
                    raise SceneError(f"'layers[{i}].{k}' = {v:g} lies outside the cell ({c} 0..{top:g} mm)")
                edge |= v is not None and v in (0.0, top)
        # sample points: the midpoints between all breakpoints of the layers' conditions
        # (and of a uniform 400-cell grid), so every rectangle they cut out gets a point
        by, bz = [np.linspace(0, self.width, 401)], [np.linspace(0, self.height, 401)]
        for L in self.layers:
            by.append([v for v in (L.left_of, L.right_of) if v is not None])
            bz.append([v for v in (L.below, L.above) if v is not None])
            if L.polygon is not None:
                by.append([q[0] for q in L.polygon])
                bz.append([q[1] for q in L.polygon])
        ys = np.unique(np.clip(np.concatenate(by), 0, self.width))
        zs = np.unique(np.clip(np.concatenate(bz), 0, self.height))
        yy, zz = np.meshgrid(0.5 * (ys[1:] + ys[:-1]), 0.5 * (zs[1:] + zs[:-1]))
        y, z = yy.ravel(), zz.ravel()
        free = np.ones(y.size, dtype=bool)
        for i, L in enumerate(self.layers):
            m = free & L.contains(y, z)
            if not m.any():
                if L.contains(y, z).any():
                    if edge:  # an interface put on the wall, split or surface on purpose: allowed
                        continue
                    why = "its region is taken by the layers before it"
                else:
                    why = "its conditions select no point of the cell"
                    if edge and L.polygon is None:
                        continue
                raise SceneError(f"'layers[{i}]' (material {L.material!r}) covers no part of the cell "
                                 f"0..{self.width:g} x 0..{self.height:g} mm: {why}")
            free &= ~m

    def on_boundary(self, y, z, tol=1e-9) -> bool:
        """Whether (y, z) (mm) lies on the cell's rectangular boundary."""
        inside = -tol <= y <= self.width + tol and -tol <= z <= self.height + tol
        edge = (abs(y) <= tol or abs(y - self.width) <= tol or abs(z) <= tol or abs(z - self.height) <= tol)
        return inside and edge

    # ------------------------------------------------------------- physics
    @property
    def material_names(self) -> tuple:
        return tuple(m.name for m in self.materials)

    def material(self, name) -> Material:
        """The material called ``name``."""
        for m in self.materials:
            if m.name == name:
                return m
        raise KeyError(f"scene {self.name!r} has no material {name!r}")

    @property
    def mu_values(self) -> np.ndarray:
        """Friction per material index."""
        return np.array([m.mu for m in self.materials])

    @property
    def density_values(self) -> np.ndarray:
        return np.array([m.density for m in self.materials])

    @property
    def a_values(self) -> np.ndarray:
        """Monte Carlo lattice constant a (mm) per material index."""
        return np.array([m.a for m in self.materials])

    def material_index(self, y, z, *, strict=True):
        """Index into :attr:`materials` of the material at (y, z) mm (first matching layer).

        With ``strict=False`` points matched by no layer get -1."""
        y = np.asarray(y, dtype=float)
        z = np.asarray(z, dtype=float)
        shape = np.broadcast(y, z).shape
        out = np.full(shape, -1, dtype=np.int64)
        free = np.ones(shape, dtype=bool)
        names = [m.name for m in self.materials]
        for L in self.layers:
            m = free & L.contains(y, z)
            out[m] = names.index(L.material)
            free &= ~m
            if not free.any():
                break
        if strict and np.any(out < 0):
            raise SceneError(f"scene {self.name!r}: a point belongs to no layer")
        return out

    def mu_at(self, y, z):
        """Effective friction at (y, z)."""
        return self.mu_values[self.material_index(y, z)]

    def density_at(self, y, z):
        return self.density_values[self.material_index(y, z)]

    @cached_property
    def _boundary_lines(self):
        out = []
        for L in self.layers:
            for ln in L.lines():
                if ln not in out:
                    out.append(ln)
        return tuple(out)

    def boundary_lines(self):
        """All straight lines and segments on which the material may change, as a tuple of
        ``("h", z)``, ``("v", y)`` and ``("s", (y0, z0, y1, z1))`` entries."""
        return self._boundary_lines

    def _column_crossings(self, y):
        """z of the crossings of the vertical line at y with every boundary line (N x K,
        NaN where none)."""
        y = np.asarray(y, dtype=float)
        cols = []
        for kind, v in self.boundary_lines():
            if kind == "h":
                cols.append(np.full(y.shape, v))
            elif kind == "s":
                y0, z0, y1, z1 = v
                if y0 == y1:
                    continue
                t = (y - y0) / (y1 - y0)
                zc = z0 + t * (z1 - z0)
                cols.append(np.where((t >= 0) & (t <= 1), zc, np.nan))
        if not cols:
            return np.empty(y.shape + (0,))
        return np.stack(cols, axis=-1)

    def column_weight(self, y, z, *, screening=None):
        """Integral of density from z up to the top of the filling, g/cm^3 * mm (exact for
        piecewise straight layer boundaries).

        With ``screening`` = lambda (mm) each height z' is weighted by
        exp(-(z' - z) / lambda): the weight carried at z under Janssen screening."""
        y = np.asarray(y, dtype=float).ravel()
        z = np.clip(np.asarray(z, dtype=float).ravel(), 0.0, self.height)
        y, z = np.broadcast_arrays(y, z)
        cr = self._column_crossings(y)
        H = self.height
        pts = np.concatenate([z[:, None], np.clip(np.nan_to_num(cr, nan=H), z[:, None], H), np.full((len(z), 1), H)], axis=1)
        pts.sort(axis=1)
        mid = 0.5 * (pts[:, 1:] + pts[:, :-1])
        rho = self.density_values[self.material_index(np.repeat(y[:, None], mid.shape[1], 1), mid)]
        if screening is None:
            return (rho * np.diff(pts, axis=1)).sum(axis=1)
        e = np.exp(-(pts - z[:, None]) / screening)
        return (rho * screening * (e[:, :-1] - e[:, 1:])).sum(axis=1)

    def row_density(self, z):
        """Mean density across the cell (y = 0..width) at each height z (mm), g/cm^3
        (exact for piecewise straight layer boundaries)."""
        z = np.clip(np.asarray(z, dtype=float).ravel(), 0.0, self.height)
        W = self.width
        cols = []
        for kind, v in self.boundary_lines():
            if kind == "v":
                cols.append(np.full(z.shape, v))
            elif kind == "s":
                y0, z0, y1, z1 = v
                if z0 == z1:
                    continue
                t = (z - z0) / (z1 - z0)
                cols.append(np.where((t >= 0) & (t <= 1), y0 + t * (y1 - y0), np.nan))
        cr = np.stack(cols, axis=-1) if cols else np.empty(z.shape + (0,))
        pts = np.concatenate([np.zeros((len(z), 1)), np.clip(np.nan_to_num(cr, nan=W), 0.0, W),
                              np.full((len(z), 1), W)], axis=1)
        pts.sort(axis=1)
        mid = 0.5 * (pts[:, 1:] + pts[:, :-1])
        rho = self.density_values[self.material_index(mid, np.repeat(z[:, None], mid.shape[1], 1))]
        return (rho * np.diff(pts, axis=1)).sum(axis=1) / W

    @property
    def screening_length(self) -> float | None:
        """Janssen screening length lambda = width / (2 K mu_w), mm (None without
        ``janssen``): the pressure at depth s below the top obeys dp/ds = rho - p / lambda,
        so it saturates at rho * lambda deep in the cell instead of growing linearly."""
        jd = dict(self.janssen)
        if not jd:
            return None
        return self.width / (2.0 * jd["k"] * jd["wall_friction"])

    @cached_property
    def top_pressure(self) -> float:
        """The top load as a pressure: ``load`` times the mean column weight (unscreened)."""
        if self.load == 0:
            return 0.0
        n = 4000
        ys = (np.arange(n) + 0.5) * self.width / n
        return float(self.load * self.column_weight(ys, np.zeros(n)).mean())

    def pressure_at(self, y, z):
        """Local pressure p at (y, z), by the scene's ``pressure`` model.

        ``uniform``: 1.  ``hydrostatic`` (per column): top load + weight of the column
        above (y, z).  ``equilibrated``: top load + integral from z to the top of the mean
        density across the cell at each height (:meth:`row_density`), the same at every y.
        With ``janssen`` both hydrostatic forms are screened (:attr:`screening_length`):
        the load decays as exp(-depth / lambda) and each layer's weight as
        exp(-(its height - z) / lambda).  Units of g/cm^3 * mm; only ratios matter."""
        y = np.asarray(y, dtype=float)
        z = np.asarray(z, dtype=float)
        shape = np.broadcast(y, z).shape
        if self.pressure == "uniform":
            return np.ones(shape)
        kinds = {k for k, _ in self.boundary_lines()}
        lam = self.screening_length
        if self.pressure == "equilibrated" or kinds <= {"h"}:
            # a function of depth only (for horizontal layers the two forms agree)
            zb, pb = self._pressure_profile_z
            return np.interp(np.clip(z, 0.0, self.height), zb, pb) * np.ones(shape)
        zc = np.clip(z, 0.0, self.height)
        top = self.top_pressure * (1.0 if lam is None else np.exp(-(self.height - zc) / lam))
        if kinds <= {"v"} and lam is None:  # material depends on y only: p linear in z in each column
            rho = self.density_values[self.material_index(y, np.zeros_like(y))]
            return top + rho * (self.height - zc) * np.ones(shape)
        yb, zb = np.broadcast_arrays(y, z)
        w = self.column_weight(yb.ravel(), zb.ravel(), screening=lam).reshape(shape)
        return top + w

    @cached_property
    def _pressure_profile_z(self):
        """(z nodes, p at the nodes) of a pressure that depends on depth only: exact at the
        nodes; between them linear (exact for piecewise constant mean density without
        screening; else nodes every height/4000 keep the error below 1e-7 relative)."""
        H = self.height
        lam = self.screening_length
        brk = [0.0, H]
        for k, v in self.boundary_lines():
            if k == "h":
                brk.append(v)
            elif k == "s":
                brk += [v[1], v[3]]
        brk = np.unique(np.clip(brk, 0.0, H))
        horizontal_only = {k for k, _ in self.boundary_lines()} <= {"h"}
        if horizontal_only and lam is None:
            zb = brk
        else:
            n = 4000
            parts = [np.linspace(a, b, max(2, int(math.ceil(n * (b - a) / H)) + 1))
                     for a, b in zip(brk[:-1], brk[1:])]
            zb = np.unique(np.concatenate(parts))
        if horizontal_only:      # density depends on z only: per column is exact at any y
            pb = self.column_weight(np.full(zb.size, 0.5 * self.width), zb, screening=lam)
        else:
            mid = 0.5 * (zb[1:] + zb[:-1])
            rho = self.row_density(mid)
            dz = np.diff(zb)
            if lam is None:
                inc = rho * dz
                pb = np.concatenate([np.cumsum(inc[::-1])[::-1], [0.0]])
            else:
                pb = np.zeros(zb.size)
                e = np.exp(-dz / lam)
                for i in range(zb.size - 2, -1, -1):
                    pb[i] = pb[i + 1] * e[i] + rho[i] * lam * (1.0 - e[i])
        top = self.top_pressure * (1.0 if lam is None else np.exp(-(H - zb) / lam))
        return zb, top + pb

    def tau_at(self, y, z):
        """Local shear strength mu * p at (y, z)."""
        return self.mu_at(y, z) * self.pressure_at(y, z)

    def segment_strength(self, a, b, *, gauss=3):
        """Integral of mu * p along straight segments from ``a`` to ``b``.

        Each segment is split where it crosses a layer boundary, so mu is constant on
        every piece; p is integrated by Gauss-Legendre quadrature on each piece
        (exact for hydrostatic pressure under horizontal layers).

        Parameters
        ----------
        a, b : array_like, shape (N, 2)
            Segment ends (y, z), mm.
        gauss : int
            Quadrature points per piece.

        Returns
        -------
        numpy.ndarray, shape (N,)
        """
        a = np.atleast_2d(np.asarray(a, dtype=float))
        b = np.atleast_2d(np.asarray(b, dtype=float))
        d = b - a
        ts = [np.zeros(len(a)), np.ones(len(a))]
        for kind, v in self.boundary_lines():
            with np.errstate(divide="ignore", invalid="ignore"):
                if kind == "h":
                    t = (v - a[:, 1]) / d[:, 1]
                elif kind == "v":
                    t = (v - a[:, 0]) / d[:, 0]
                else:
                    y0, z0, y1, z1 = v
                    e = np.array([y1 - y0, z1 - z0])
                    den = d[:, 0] * e[1] - d[:, 1] * e[0]
                    w0 = np.array([y0, z0]) - a
                    t = (w0[:, 0] * e[1] - w0[:, 1] * e[0]) / den
                    s = (w0[:, 0] * d[:, 1] - w0[:, 1] * d[:, 0]) / den
                    t = np.where((s >= 0) & (s <= 1), t, np.nan)
            ts.append(np.where((t > 0) & (t < 1), t, np.nan))
        T = np.stack(ts, axis=1)
        T = np.sort(np.nan_to_num(T, nan=1.0), axis=1)
        length = np.hypot(d[:, 0], d[:, 1])
        xg, wg = np.polynomial.legendre.leggauss(gauss)
        xg = 0.5 * (xg + 1.0)
        wg = 0.5 * wg
        total = np.zeros(len(a))
        for k in range(T.shape[1] - 1):
            t0, t1 = T[:, k], T[:, k + 1]
            dt = t1 - t0
            use = dt > 0
            if not use.any():
                continue
            tm = 0.5 * (t0 + t1)
            pm = a + tm[:, None] * d
            mu = self.mu_values[self.material_index(pm[use, 0], pm[use, 1])]
            if self.pressure == "uniform":
                pint = dt[use]
            else:
                pint = np.zeros(use.sum())
                for xq, wq in zip(xg, wg):
                    tq = t0[use] + xq * dt[use]
                    q = a[use] + tq[:, None] * d[use]
                    pint += wq * dt[use] * self.pressure_at(q[:, 0], q[:, 1])
            total[use] += mu * pint * length[use]
        return total

    @property
    def band_ends(self):
        """The band's fixed start and end (closed cell), or start (split, 0) and ``None``
        (open cell: the end is free on the top surface)."""
        if self.cell == "open":
            return (self.split, 0.0), None
        start = self.band_start if self.band_start is not None else (0.0, 0.0)
        end = self.band_end if self.band_end is not None else (self.width, 0.0)
        return start, end

    def wall_friction(self, wall):
        """Friction of a wall (``left``, ``right``, ``bottom``, ``top``) or None if it
        carries no band."""
        return dict(self.walls).get(wall)


def _check_number(v, key, where):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SceneError(f"{where}'{key}' must be a number, got {v!r}")
    if not math.isfinite(float(v)):
        raise SceneError(f"{where}'{key}' must be finite, got {v!r}")


def scene_path(name_or_path) -> Path:
    """Resolve a scene name shipped in ``model/scenes`` (``"closed_h10"``) or a path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.exists():
        return p
    q = SCENE_DIR / f"{name_or_path}.toml"
    if q.exists():
        return q
    return p


def load_scene(path) -> Scene:
    """Load and validate a scene TOML file (or the name of a shipped scene).

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    SceneError
        If the file is not TOML or breaks a rule; the message names the file and key.
    """
    from granmri.report import read_document   # (xarray behind it: not at import of model)

    p = scene_path(path)
    return Scene.from_dict(read_document(p, "toml", SceneError, "no such scene file"), source=str(p))


def list_scenes():
    """Names of the scenes shipped in ``model/scenes``."""
    return sorted(p.stem for p in SCENE_DIR.glob("*.toml"))
