"""The friction ratio mu_h/mu_l from a measured field through a Monte Carlo surrogate.

The fluctuating narrow band (:mod:`model.montecarlo`) of a scene is run over a grid of
friction ratios r = mu_h / mu_l, keeping the lower friction mu_l and setting the higher
one to mu_h = r * mu_l (only the ratio matters to the band; the scene's other
parameters, its mesh and the random numbers are the same at every r: the ensembles are
seeded alike, so the fields differ by the ratio alone, not by independent noise).  The
surrogate D(y, z; r) interpolates these fields monotonically (PCHIP) in r between grid
points.  The measured field is compared with it cell by cell, the surrogate averaged over
each measured cell (:func:`granmri.fields.cell_means`: what a cell holds is the mean of
the samples spread over it, not the value at its centre),

    chi2(r) = sum_cells (D_meas - D(r))^2 / (D_sem_meas^2 + sem_floor^2 + D_sem_model(r)^2),

over the cells where the zone lies at some grid ratio (D of the surrogate between 0.01
and 0.99) or in the measurement; D_sem_model is the binomial standard error of an
ensemble of n realizations at the measured D (with (n D + 1) / (n + 2) for the fraction,
so a cell that never moved still has an error of about 1 / n; taken at the measured D,
not at D(r), so that the weights do not change with r and pull the minimum).  The fitted ratio is the minimum of chi2 on a fine grid
of r.  Its error bar adds in quadrature

* the measurement's part: the half-width of the interval where chi2 <= chi2_min + 1,
  scaled by sqrt(chi2_min / dof) when that exceeds 1 (the residuals are then larger than
  the errors say: rendering systematics, the model's mesh), or, if larger, the jackknife
  error over slabs of the compared cells by height (residuals correlated within a slab);
* the Monte Carlo's part: the surrogate is the sum of ``splits`` independent
  sub-ensembles (each its own seed and mesh), the fit is repeated with each left out,
  and the jackknife error of these fits is that of the full fit due to the surrogate's
  noise.  It counts what chi2 cannot: one realization's band moves many cells together,
  and a mesh's disorder biases D beyond its D_sem.  The cells' binomial errors say
  nothing of it (propagated as independent cells, the chi2 half-width, they are 40-200x
  smaller on the coarse test of tests/model/test_surrogate.py), so the jackknife is the
  only measure, with ``splits - 1`` degrees of freedom: :data:`DEFAULT_SPLITS` = 16
  (with 4 the error came out 4-6x too small in 2 of 10 seeds of that test).  Each fit's
  minimum is refined by a parabola (:func:`_vertex`) so that the leave-one-out fits,
  which differ by about error / sqrt(splits), are not rounded to the fine grid's step.

The ensembles of a scene, ratio grid, realizations, seed, mesh scale, output grid and
model version are cached as one small NetCDF file (:func:`cache_key`), so a second fit
of the same scene (another measurement, another method) runs no Monte Carlo.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import xarray

    from model.scene import Scene

__all__ = ["SURROGATE_VERSION", "DEFAULT_RATIOS", "DEFAULT_SPLITS", "FINE_POINTS", "LOO_WINDOW", "JACKKNIFE_BLOCKS", "FrictionRatioFit", "Surrogate", "cache_key", "friction_pair",
           "with_ratio", "surrogate", "fit_friction_ratio_mc", "fit_to_surrogate", "series_settings"]

SURROGATE_VERSION = 1
"""Version of the surrogate's cache format and of the Monte Carlo model behind it; part of
every cache key (bump it when :mod:`model.montecarlo` changes its fields)."""

JACKKNIFE_BLOCKS = 8
"""Slabs of the compared cells (by height) of the block jackknife of the measurement's error."""

FINE_POINTS = 801
"""Points of the fine grid of r (over the grid ratios) on which chi2 is scanned; the
minimum is refined by a parabola through its neighbours."""

LOO_WINDOW = 100
"""Fine-grid steps either side of the full fit's minimum that a leave-one-out fit is
scanned over (the whole grid where its minimum reaches the window's end)."""

DEFAULT_SPLITS = 16
"""Default sub-ensembles of a surrogate: the jackknife of the Monte Carlo part of the
error has splits - 1 degrees of freedom.  With 4 (3 degrees of freedom) an honest
variance is quoted below 1/4 of itself with probability 2 % and below 1/2 with 14 %
(chi-square, 3 dof): a confident wrong answer in one fit of ten or so
(docs/test-tolerances.md, "coarse surrogate fit"); with 16 these are 2e-7 and 0.16 %."""

DEFAULT_RATIOS = tuple(round(1.3 + 0.1 * i, 2) for i in range(8))
"""The default ratio grid mu_h / mu_l: 1.3, 1.4, ..., 2.0 (the paper's 1.63 inside)."""


@dataclass(frozen=True, eq=False)
class FrictionRatioFit:
    """The friction ratio fitted by :func:`fit_friction_ratio_mc`.

    Attributes
    ----------
    value : float
        The fitted mu_h / mu_l (dimensionless); NaN if no cell could be compared.
    error : float
        Its standard error, sqrt(error_chi2^2 + error_mc^2).
    error_chi2 : float
        The measurement's part: the half-width of the chi2 <= chi2_min + 1 interval,
        times ``birge`` if that exceeds 1 (inf if the interval reaches an end of the
        grid on both sides), or ``error_blocks`` if that is larger.
    error_blocks : float
        The jackknife error over :data:`JACKKNIFE_BLOCKS` slabs of the compared cells
        (equal numbers of cells, by height), each left out in turn: counts residuals
        correlated within a slab (the zone's fluctuation, interpolated excavation layers).
    error_mc : float
        The Monte Carlo's part: the jackknife error of ``split_values``.
    split_values : numpy.ndarray
        The fitted ratio with each sub-ensemble of the surrogate left out in turn.
    interval : tuple of float
        (low, high) ends of the chi2 <= chi2_min + 1 interval before the Birge scaling;
        NaN on a side where it reaches the end of the ratio grid.
    bounded : bool
        The minimum lies inside the grid and the interval closes on both sides within it.
    ratios : numpy.ndarray
        The grid of ratios at which the Monte Carlo was run.
    chi2 : numpy.ndarray
        chi2 at each grid ratio.
    chi2_min : float
        chi2 at the fitted value.
    dof : int
        Cells compared minus one.
    birge : float
        sqrt(chi2_min / dof).
    n_cells : int
        Cells compared.
    high, low : str
        Names of the materials of the higher and the lower friction.
    mu_low : float
        The lower friction, kept at every ratio.
    n, seed : int
        Realizations per ratio (all sub-ensembles) and the surrogate's seed.
    splits : int
        Sub-ensembles of the surrogate.
    scale : float
        Mesh scale of the ensembles.
    cost_s : float
        Wall time of the fit, s (Monte Carlo included unless ``cache_hit``).
    cache_hit : bool
        The ensembles were read from the cache.
    cache_file : str
        The cache file read or written ("" without a cache).
    """

    value: float
    error: float
    error_chi2: float
    error_blocks: float
    error_mc: float
    split_values: np.ndarray
    interval: tuple
    bounded: bool
    ratios: np.ndarray
    chi2: np.ndarray
    chi2_min: float
    dof: int
    birge: float
    n_cells: int
    high: str
    low: str
    mu_low: float
    n: int
    seed: int
    splits: int
    scale: float
    cost_s: float
    cache_hit: bool
    cache_file: str


@dataclass(frozen=True, eq=False)
class Surrogate:
    """Monte Carlo fields of a scene over a grid of friction ratios (:func:`surrogate`).

    Attributes
    ----------
    ratios : numpy.ndarray, (k,)
        mu_h / mu_l of each field, ascending.
    moved : numpy.ndarray, (splits, k, nz, ny) int
        Realizations of each sub-ensemble in which each cell moved (D = sum of moved
        over the sub-ensembles / n).
    y, z : numpy.ndarray
        Cell centres of the output grid, mm.
    n, seed : int
        Realizations per ratio (n / splits per sub-ensemble; sub-ensemble j has the seed
        splits * seed + j and its own fixed mesh) and the surrogate's seed.
    splits : int
    scale, grid : float
        Mesh scale and output cell size, mm.
    key : str
        The cache key (:func:`cache_key`).
    cache_hit : bool
        Read from the cache.
    cache_file : str
        The cache file ("" without a cache).
    cost_s : float
        Time to run or read it, s.
    """

    ratios: np.ndarray
    moved: np.ndarray
    y: np.ndarray
    z: np.ndarray
    n: int
    seed: int
    splits: int
    scale: float
    grid: float
    key: str
    cache_hit: bool
    cache_file: str
    cost_s: float

    def fields(self) -> "xarray.DataArray":
        """D of every grid ratio as a DataArray with dims (ratio, z, y)."""
        import xarray as xr

        return xr.DataArray(self.moved.sum(axis=0) / float(self.n), dims=("ratio", "z", "y"),
                            coords={"ratio": self.ratios, "z": self.z, "y": self.y})


def friction_pair(scene):
    """The names and frictions of the scene's higher- and lower-friction materials.

    Returns
    -------
    (str, float, str, float)
        (high name, mu_h, low name, mu_l).

    Raises
    ------
    ValueError
        If the scene has fewer than two materials or two materials of equal friction
        that are the only ones (no ratio to fit).
    """
    mats = sorted(scene.materials, key=lambda m: m.mu)
    if len(mats) < 2:
        raise ValueError(f"scene {scene.name!r}: the friction ratio needs two materials, the scene has "
                         f"{len(mats)}")
    if len(mats) > 2:
        raise ValueError(f"scene {scene.name!r}: the friction ratio is defined for two materials, the scene "
                         f"has {len(mats)} ({', '.join(m.name for m in mats)})")
    lo, hi = mats
    return hi.name, hi.mu, lo.name, lo.mu


def with_ratio(scene, ratio) -> "Scene":
    """The scene with mu_h set to ``ratio`` * mu_l (mu_l and everything else kept)."""
    ratio = float(ratio)
    if not (np.isfinite(ratio) and ratio > 0):
        raise ValueError(f"ratio must be a positive number (mu_h / mu_l), got {ratio!r}")
    high, _, _, mu_l = friction_pair(scene)
    d = scene.to_dict()
    mats = {k: dict(v) for k, v in d["materials"].items()}
    mats[high]["mu"] = ratio * mu_l
    return scene.replace(materials=mats)


def _versions():
    import granmri

    return {"surrogate": SURROGATE_VERSION, "granmri": granmri.__version__}


def _ratio_grid(ratios):
    r = np.asarray(DEFAULT_RATIOS if ratios is None else ratios, dtype=float).ravel()
    if r.size < 3:
        raise ValueError(f"ratios: the surrogate needs at least 3 grid ratios, got {r.size}")
    if not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise ValueError(f"ratios must be positive numbers (mu_h / mu_l), got {r.tolist()}")
    if np.any(np.diff(r) <= 0):
        raise ValueError(f"ratios must be strictly ascending, got {r.tolist()}")
    return r


def cache_key(scene, ratios=None, *, n, seed, scale, grid=0.5, splits=DEFAULT_SPLITS) -> str:
    """The cache key of a surrogate: SHA-256 (hex) of the scene's dict, the ratio grid,
    the realizations, seed, mesh scale, output grid, sub-ensembles and the versions
    (:data:`SURROGATE_VERSION`, granmri's); any change of them changes the key."""
    desc = {"scene": scene.to_dict(), "ratios": [round(float(x), 9) for x in _ratio_grid(ratios)],
            "n": int(n), "seed": int(seed), "scale": round(float(scale), 9), "grid": round(float(grid), 9),
            "splits": int(splits), "mesh_policy": "fixed", "versions": _versions()}
    return hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()


def _cache_path(cache_dir, scene, key):
    return Path(cache_dir) / f"{scene.name}-{key[:16]}.nc"


def _read_cache(path, key):
    import xarray as xr

    try:
        with xr.open_dataset(path, engine="scipy") as f:
            ds = f.load()
    except Exception:       # a damaged file is recomputed, never trusted
        return None
    if ds.attrs.get("key") != key or "moved_zlib" not in ds:
        return None
    return ds


def _write_cache(path, sur, scene):
    """The surrogate as a small NetCDF file: the counts of every sub-ensemble, ratio and
    cell as uint8 (uint16 beyond 255 realizations per sub-ensemble), zlib-compressed into
    one byte variable (NetCDF3 has no compression of its own; most cells never or always
    move, so the counts compress about 8x)."""
    import zlib

    import xarray as xr

    from granmri.report import atomic_write

    dtype = np.uint8 if sur.n // sur.splits < 256 else np.uint16
    packed = np.frombuffer(zlib.compress(np.ascontiguousarray(sur.moved.astype(dtype)).tobytes(), 9), dtype=np.int8)
    ds = xr.Dataset({"moved_zlib": (("byte",), packed)},
                    coords={"ratio": sur.ratios, "z": sur.z, "y": sur.y})
    ds["moved_zlib"].attrs["long_name"] = ("realizations of each sub-ensemble in which each cell moved, "
                                           "zlib-compressed C-order array (split, ratio, z, y)")
    ds.attrs.update(key=sur.key, n=int(sur.n), seed=int(sur.seed), splits=int(sur.splits), scale=float(sur.scale),
                    grid=float(sur.grid), moved_dtype=np.dtype(dtype).name,
                    moved_shape=json.dumps(list(sur.moved.shape)),
                    scene=json.dumps(scene.to_dict(), sort_keys=True), versions=json.dumps(_versions()),
                    cost_s=float(sur.cost_s))
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: ds.to_netcdf(tmp, engine="scipy"))


def _cached_moved(ds):
    import zlib

    shape = tuple(json.loads(ds.attrs["moved_shape"]))
    raw = zlib.decompress(np.asarray(ds["moved_zlib"].values, dtype=np.int8).tobytes())
    return np.frombuffer(raw, dtype=ds.attrs["moved_dtype"]).reshape(shape).astype(np.int64)


def surrogate(scene, ratios=None, *, n=400, seed=0, scale=1.0, grid=0.5, splits=DEFAULT_SPLITS, cache_dir=None,
              progress=False) -> Surrogate:
    """Monte Carlo fields of ``scene`` at each friction ratio of ``ratios``, from the cache
    if there.

    Parameters
    ----------
    scene : model.Scene
        A scene of two materials (:func:`friction_pair`).
    ratios : sequence of float, optional
        mu_h / mu_l grid, strictly ascending, at least 3 (default :data:`DEFAULT_RATIOS`).
    n : int
        Realizations per ratio, a multiple of ``splits``.
    seed : int
        Seed of the surrogate: sub-ensemble j is seeded splits * seed + j (its
        realizations and its fixed mesh), the same at every ratio.
    scale : float
        Mesh scale (1: the paper's resolution; the zone widens with it).
    grid : float
        Output cell size, mm.
    splits : int
        Independent sub-ensembles (>= 2), for the Monte Carlo part of the error
        (default :data:`DEFAULT_SPLITS`; its jackknife has splits - 1 degrees of freedom).
    cache_dir : str or Path, optional
        Folder of cache files (``SCENE-KEY.nc``); read if the key matches, written after
        a run.
    progress : bool
        A tqdm bar over the ratios (default False).

    Returns
    -------
    Surrogate
    """
    from tqdm.auto import tqdm

    from model.montecarlo import simulate

    t0 = time.perf_counter()
    r = _ratio_grid(ratios)
    friction_pair(scene)
    if isinstance(splits, bool) or not isinstance(splits, (int, np.integer)) or splits < 2:
        raise ValueError(f"splits must be an integer >= 2, got {splits!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < splits or n % splits:
        raise ValueError(f"n must be a positive multiple of splits = {splits} (realizations per ratio), got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    n, splits = int(n), int(splits)
    key = cache_key(scene, r, n=n, seed=seed, scale=scale, grid=grid, splits=splits)
    path = None if cache_dir is None else _cache_path(cache_dir, scene, key)
    if path is not None and path.is_file():
        ds = _read_cache(path, key)
        if ds is not None:
            return Surrogate(r, _cached_moved(ds), ds["y"].values.astype(float),
                             ds["z"].values.astype(float), n, int(seed), splits, float(scale), float(grid), key,
                             True, str(path), time.perf_counter() - t0)
    m = n // splits
    moved = np.zeros((splits, r.size), dtype=object)
    f = None
    bar = tqdm(total=splits * r.size, disable=not progress, desc=f"surrogate {scene.name}", unit="ensemble")
    for i, ratio in enumerate(r):
        sc = with_ratio(scene, ratio)
        for j in range(splits):
            f = simulate(sc, m, seed=splits * int(seed) + j, scale=scale, grid=grid)
            moved[j, i] = np.rint(f["D"].transpose("z", "y").values * m).astype(np.int64)
            bar.update()
    bar.close()
    moved = np.array([[moved[j, i] for i in range(r.size)] for j in range(splits)])
    sur = Surrogate(r, moved, f["y"].values.astype(float), f["z"].values.astype(float), n, int(seed), splits,
                    float(scale), float(grid), key, False, "" if path is None else str(path),
                    time.perf_counter() - t0)
    if path is not None:
        _write_cache(path, sur, scene)
    return sur


def _interval(rf, c2, level):
    """Ends of {r : chi2(r) <= level} around the minimum (NaN where it reaches the grid's end)."""
    i = int(np.argmin(c2))
    lo = hi = float("nan")
    for j in range(i, 0, -1):
        if c2[j - 1] > level:
            lo = float(np.interp(level, [c2[j], c2[j - 1]], [rf[j], rf[j - 1]]))
            break
    for j in range(i, len(rf) - 1):
        if c2[j + 1] > level:
            hi = float(np.interp(level, [c2[j], c2[j + 1]], [rf[j], rf[j + 1]]))
            break
    return lo, hi


def _scan(d, var_m, Mk, r, n, blocks=None, nblocks=1, window=None):
    """chi2 on a fine grid of r between the grid ratios (PCHIP in r), per block of cells
    (``blocks``: a label 0..nblocks-1 per cell), or on the points ``window`` of it; and
    chi2 at the grid ratios."""
    from scipy.interpolate import PchipInterpolator

    interp = PchipInterpolator(r, Mk, axis=0)
    onehot = np.zeros((d.size, nblocks))
    onehot[np.arange(d.size), np.zeros(d.size, int) if blocks is None else blocks] = 1.0

    # the model's binomial variance taken at the measured D, not at the model's own D(r):
    # weights that change with r would pull the minimum towards a wider zone
    p = (np.clip(d, 0.0, 1.0) * n + 1.0) / (n + 2.0)
    var = var_m + p * (1.0 - p) / max(n - 1.0, 1.0)

    def chi2_at(rr):
        D = np.clip(interp(rr), 0.0, 1.0)                  # (len(rr), cells)
        return ((d - D) ** 2 / var) @ onehot              # (len(rr), nblocks)

    rf = _fine_grid(r) if window is None else window
    c2 = np.concatenate([chi2_at(rf[i:i + 100]) for i in range(0, rf.size, 100)])
    return chi2_at(r).sum(axis=1), rf, c2


def _fine_grid(r):
    """The fine grid of r on which chi2 is scanned (801 points over the grid ratios)."""
    return np.linspace(r[0], r[-1], FINE_POINTS)


def _vertex(rf, c2):
    """The minimum of ``c2`` on ``rf``, refined by the parabola through it and its two
    neighbours (so that fits differing by less than a step of ``rf`` -- the leave-one-out
    fits of many sub-ensembles -- still differ; the step is kept where the minimum is at
    an end or the three points are not convex)."""
    i = int(np.argmin(c2))
    if 0 < i < rf.size - 1:
        a, b, c = c2[i - 1], c2[i], c2[i + 1]
        den = a - 2.0 * b + c
        if den > 0:
            return float(rf[i] + 0.5 * (a - c) / den * (rf[i + 1] - rf[i]))
    return float(rf[i])


def _jackknife(values):
    v = np.asarray(values, float)
    k = v.size
    return float(np.sqrt((k - 1) / k * np.sum((v - v.mean()) ** 2)))


def fit_friction_ratio_mc(field, scene, *, ratios=None, n=400, seed=0, scale=1.0, grid=0.5, splits=DEFAULT_SPLITS,
                          sem_floor=0.0, cache_dir=None, progress=False) -> FrictionRatioFit:
    """Fit mu_h / mu_l of ``scene`` to a measured field through the Monte Carlo surrogate.

    Parameters
    ----------
    field : xarray.Dataset
        The measured field (``granmri.fields`` schema: D, D_sem, count) of the scene's
        cell (checked: ``granmri.compare.check_field_scene``).  Cells without D or
        D_sem are left out.
    scene : model.Scene
        Its scene; its own frictions are not used, only mu_l (kept) and which material
        is the higher.
    ratios : sequence of float, optional
        The grid of mu_h / mu_l at which the Monte Carlo runs (default
        :data:`DEFAULT_RATIOS`, 1.3 ... 2.0); the fit is confined to it.
    n : int
        Realizations per grid ratio, a multiple of ``splits`` (default 400: D_sem of the
        model <= 0.025).
    seed : int
        Seed of the surrogate (:func:`surrogate`); a field made by the model with the
        same seeds, scale and ratio is not an independent test.
    scale : float
        Mesh scale of the ensembles (default 1, the paper's resolution; use the scale
        the measurement's zone width matches, e.g. that of a synthetic truth).
    grid : float
        Output cell size of the ensembles, mm (averaged over each of the field's cells,
        :func:`granmri.fields.cell_means`).
    splits : int
        Sub-ensembles of the surrogate (the Monte Carlo part of the error bar; default
        :data:`DEFAULT_SPLITS`, n a multiple of it).
    sem_floor : float
        Added in quadrature to the measured D_sem: a systematic error of D the
        measurement's D_sem does not hold (dimensionless; default 0).  On the committed
        synthetic series the residuals at the fitted ratio are within the stated errors
        without one (per-cell pulls RMS 0.86 over 27 000 cells; 0.61-0.95 in 16 of 18
        fields, 1.3 in the two closed_h05 fields alike, i.e. the truth's, not the
        measurement's), so a floor would only count D_sem twice
        (docs/fit-estimators.md, "sem_floor").
    cache_dir : str or Path, optional
        Folder of the surrogate's cache files (:func:`surrogate`).
    progress : bool
        A tqdm bar over the ensembles of a cold run (default False).

    Returns
    -------
    FrictionRatioFit

    Raises
    ------
    ValueError
        If the field is not of the scene's cell, the scene has not two materials, or an
        argument is invalid (naming it).
    """
    from granmri.compare import check_field_scene
    from granmri.fields import validate_field

    validate_field(field, name="field")
    check_field_scene(field, scene, name="field")
    if not (np.isfinite(sem_floor) and sem_floor >= 0):   # checked before the ensembles are run
        raise ValueError(f"sem_floor must be a number >= 0, got {sem_floor!r}")
    sur = surrogate(scene, ratios, n=n, seed=seed, scale=scale, grid=grid, splits=splits, cache_dir=cache_dir,
                    progress=progress)
    return fit_to_surrogate(field, scene, sur, sem_floor=sem_floor)


def _check_surrogate(sur):
    """Refuse a hand-built :class:`Surrogate` whose counts do not match its own n, splits
    and ratios (the jackknife would read them silently wrong)."""
    moved = np.asarray(sur.moved)
    k = np.asarray(sur.ratios).size
    if sur.splits < 2 or sur.n % sur.splits:
        raise ValueError(f"surrogate: n = {sur.n} must be a multiple of splits = {sur.splits} >= 2")
    if moved.ndim != 4 or moved.shape[:2] != (sur.splits, k):
        raise ValueError(f"surrogate: moved must have shape (splits = {sur.splits}, ratios = {k}, z, y), "
                         f"got {moved.shape}")


def fit_to_surrogate(field, scene, sur, *, sem_floor=0.0) -> FrictionRatioFit:
    """The fit of :func:`fit_friction_ratio_mc` against a given :class:`Surrogate` (of
    ``scene``, from :func:`surrogate` or built by other means: a synthetic ensemble of
    known noise).

    Parameters
    ----------
    field : xarray.Dataset
        The measured field (D, D_sem; cells without them are left out), of the scene's
        cell (checked, as in :func:`fit_friction_ratio_mc`).
    scene : model.Scene
        Its scene: the names of the two materials and mu_l.
    sur : Surrogate
        The ensembles; the fit's ``cost_s`` adds theirs.
    sem_floor : float
        As in :func:`fit_friction_ratio_mc`.

    Returns
    -------
    FrictionRatioFit
    """
    import xarray as xr

    from granmri.fields import cell_means

    from granmri.compare import check_field_scene
    from granmri.fields import validate_field

    t0 = time.perf_counter() - sur.cost_s     # cost_s: the ensembles' (run or read) and the fit's
    validate_field(field, name="field")
    check_field_scene(field, scene, name="field")
    if not (np.isfinite(sem_floor) and sem_floor >= 0):
        raise ValueError(f"sem_floor must be a number >= 0, got {sem_floor!r}")
    _check_surrogate(sur)
    high, _, low, mu_l = friction_pair(scene)
    r = sur.ratios
    Dm = field["D"].transpose("z", "y").values.astype(float)
    Sm = field["D_sem"].transpose("z", "y").values.astype(float)
    tmpl = sur.fields()
    # each sub-ensemble's counts averaged over every measured cell (granmri.fields.cell_means: a
    # cell holds the mean of the samples spread over it, not the value at its centre; the
    # counts are linear in the realizations, so their cell means still add up to the whole)
    counts = xr.DataArray(sur.moved.astype(float), dims=("split", *tmpl.dims), coords=tmpl.coords)
    parts = cell_means(counts, field).transpose("split", "ratio", "z", "y").values   # (splits, k, nz, ny), NaN outside
    m_sub = sur.n // sur.splits
    model = parts.sum(axis=0) / sur.n
    zone = np.any((model > 0.01) & (model < 0.99), axis=0) | ((Dm > 0.01) & (Dm < 0.99))
    use = np.isfinite(Dm) & np.isfinite(Sm) & np.all(np.isfinite(model), axis=0) & zone
    cells = int(use.sum())
    nan = float("nan")
    if cells < 2:
        return FrictionRatioFit(nan, float("inf"), float("inf"), nan, nan, np.full(sur.splits, nan), (nan, nan), False,
                                r, np.full(r.size, nan), nan, 0, nan, cells, high, low, mu_l, sur.n, sur.seed,
                                sur.splits, sur.scale, time.perf_counter() - t0, sur.cache_hit, sur.cache_file)
    d = Dm[use]
    var_m = Sm[use] ** 2 + float(sem_floor) ** 2
    zc = np.broadcast_to(field["z"].values.astype(float)[:, None], Dm.shape)[use]
    nb = int(min(JACKKNIFE_BLOCKS, cells))
    blocks = np.minimum((np.argsort(np.argsort(zc, kind="stable")) * nb) // cells, nb - 1)   # equal-count z-slabs
    c2_grid, rf, c2b = _scan(d, var_m, model[:, use], r, sur.n, blocks, nb)
    c2 = c2b.sum(axis=1)
    i = int(np.argmin(c2))
    value, c2min = _vertex(rf, c2), float(c2[i])
    lo, hi = _interval(rf, c2, c2min + 1.0)
    dof = cells - 1
    birge = float(np.sqrt(c2min / dof))
    bounded = bool(0 < i < rf.size - 1 and np.isfinite(lo) and np.isfinite(hi))
    if np.isfinite(lo) and np.isfinite(hi):
        half = 0.5 * (hi - lo)
    elif np.isfinite(lo) or np.isfinite(hi):
        half = abs(value - (lo if np.isfinite(lo) else hi))      # the side that closes
    else:
        half = float("inf")
    err_blocks = _jackknife([_vertex(rf, c2 - c2b[:, b]) for b in range(nb)]) if nb > 1 else 0.0
    err_chi2 = max(half * max(1.0, birge), err_blocks)
    total = parts.sum(axis=0)
    n_loo = sur.n - m_sub
    # each sub-ensemble left out in turn, scanned near the full fit's minimum (the whole
    # grid where its minimum reaches the window's end)
    win = rf[max(i - LOO_WINDOW, 0):i + LOO_WINDOW + 1]
    split_values = np.empty(sur.splits)
    for j in range(sur.splits):
        Mj = (total[:, use] - parts[j][:, use]) / n_loo
        c2j = _scan(d, var_m, Mj, r, n_loo, window=win)[2].sum(axis=1)
        k = int(np.argmin(c2j))
        if (k == 0 and win[0] > rf[0]) or (k == win.size - 1 and win[-1] < rf[-1]):
            split_values[j] = _vertex(rf, _scan(d, var_m, Mj, r, n_loo)[2].sum(axis=1))
        else:
            split_values[j] = _vertex(win, c2j)
    err_mc = _jackknife(split_values)
    error = float(np.hypot(err_chi2, err_mc))
    return FrictionRatioFit(value, error, float(err_chi2), float(err_blocks), err_mc, split_values, (lo, hi), bounded,
                            r, c2_grid,
                            c2min, dof, birge, cells, high, low, mu_l, sur.n, sur.seed, sur.splits, sur.scale,
                            time.perf_counter() - t0, sur.cache_hit, sur.cache_file)


def series_settings(path) -> dict:
    """The keyword arguments of :func:`fit_friction_ratio_mc` that a SERIES.toml's
    ``[surrogate]`` table gives (``ratios``, ``n``, ``seed``, ``scale``, ``grid``,
    ``splits``; ``cache_dir`` = its ``cache`` relative to the TOML), so that a fit of the
    series reads the committed cache: ``fit_friction_ratio_mc(field, scene,
    **series_settings(toml))``.  An empty dict if the file has no such table.

    Raises
    ------
    ValueError
        If the table has a key other than those, naming the file.
    """
    import tomllib

    path = Path(path)
    with open(path, "rb") as f:
        table = tomllib.load(f).get("surrogate", {})
    allowed = {"cache", "ratios", "n", "seed", "scale", "grid", "splits"}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ValueError(f"{path}: unknown key 'surrogate.{unknown[0]}' (allowed: {', '.join(sorted(allowed))})")
    out = {k: table[k] for k in ("n", "seed", "scale", "grid", "splits") if k in table}
    if "ratios" in table:
        out["ratios"] = tuple(float(x) for x in table["ratios"])
    if "cache" in table:
        out["cache_dir"] = path.parent / str(table["cache"])
    return out
