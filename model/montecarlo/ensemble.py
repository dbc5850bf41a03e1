"""Monte Carlo ensembles of the fluctuating narrow band (paper section 3).

Realization i of an ensemble seeded with ``seed`` draws one R per bond from a
counter-based generator keyed by (seed, i) alone
(:func:`model.montecarlo.band.realization_key`), on the mesh the ``mesh_policy``
assigns to it (``fixed``: one mesh; ``pool:K``: mesh i mod K; ``fresh``: mesh i; mesh k
is built from the seed [seed, k, MESH_SEED_TAG] = [seed, k, 7], :func:`mesh_seed`).  Its
weakest band cuts the cross-section into a moving part (D = 1: below the band in a
closed cell, y beyond the band in an open one) and a fixed part (D = 0), rasterized at
the cell centres of the output grid.  The sums are integer counts, so the field is
bit-identical for any number of ``workers``, any batch split, on a dask cluster and
after a resume (checkpoints: :mod:`model.montecarlo.checkpoint`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from granmri.fields import Grid, make_field
from model.montecarlo import _band_kernels as K
from model.montecarlo.band import BandUnreachableError, bucket_parameters, realization_keys
from model.montecarlo.checkpoint import CheckpointError, checkpoint_meta, load_checkpoint, save_checkpoint
from model.montecarlo.mesh import Mesh, build_mesh, check_memory

if TYPE_CHECKING:
    import xarray

    from model.scene import Scene

__all__ = ["MeshPolicy", "run", "simulate", "EnsembleResult", "OutputGrid", "output_grid", "check_grid_memory",
           "parse_mesh_policy",
           "mesh_index", "mesh_seed", "mesh_for", "moving_corners", "MESH_SEED_TAG"]

MESH_SEED_TAG = 7
"""Last entry of every ensemble mesh's seed [seed, mesh index, MESH_SEED_TAG]."""


@dataclass(frozen=True)
class EnsembleResult:
    """An ensemble's field and its bands' summaries (index = realization).

    Attributes
    ----------
    field : xarray.Dataset
        ``D``, ``D_sem``, ``count`` and ``band_density`` (fraction of realizations whose
        band crosses each cell).
    strength : numpy.ndarray
        Band strength sum(base_strength * R) of each realization.
    z_max, y_end, z_end, length : numpy.ndarray
        Highest point of the band, its end, and its length, mm.
    n : int
        Realizations done.
    """

    field: xarray.Dataset
    strength: np.ndarray
    z_max: np.ndarray
    y_end: np.ndarray
    z_end: np.ndarray
    length: np.ndarray
    n: int


@dataclass(frozen=True)
class MeshPolicy:
    """How an ensemble's realizations share meshes (:func:`parse_mesh_policy`).

    Attributes
    ----------
    kind : {"fixed", "pool", "fresh"}
        One mesh for all, a pool of ``k`` meshes used in turn, or a new mesh each.
    k : int
        Meshes in the pool (1 for fixed, 0 for fresh).
    """

    kind: str
    k: int


def parse_mesh_policy(policy) -> MeshPolicy:
    """The :class:`MeshPolicy` of a policy string: ``"fixed"`` (kind "fixed", k 1),
    ``"pool:K"`` (kind "pool", k K >= 1) or ``"fresh"`` (kind "fresh", k 0)."""
    p = str(policy).strip()
    if p == "fixed":
        return MeshPolicy("fixed", 1)
    if p == "fresh":
        return MeshPolicy("fresh", 0)
    if p.startswith("pool:"):
        try:
            k = int(p[5:])
        except ValueError:
            k = 0
        if k >= 1:
            return MeshPolicy("pool", k)
    raise ValueError(f"mesh_policy must be \"fixed\", \"pool:K\" (K >= 1) or \"fresh\", got {policy!r}")


def _mesh_id(kind, k, i):
    return 0 if kind == "fixed" else (i % k if kind == "pool" else i)


def mesh_index(mesh_policy, i):
    """Index of the mesh that realization ``i`` uses under ``mesh_policy`` (0 for
    ``fixed``, i mod K for ``pool:K``, i for ``fresh``)."""
    mp = parse_mesh_policy(mesh_policy)
    kind, k = mp.kind, mp.k
    return _mesh_id(kind, k, i)


def mesh_seed(seed, mesh_id):
    """The seed (seed, mesh_id, :data:`MESH_SEED_TAG`) from which mesh ``mesh_id`` of an
    ensemble seeded with ``seed`` is built."""
    return (int(seed), int(mesh_id), MESH_SEED_TAG)


def mesh_for(scene, seed, mesh_policy, i, *, scale=1.0):
    """The mesh realization ``i`` of an ensemble uses (built from the seed)."""
    mp = parse_mesh_policy(mesh_policy)
    kind, k = mp.kind, mp.k
    return build_mesh(scene, list(mesh_seed(seed, _mesh_id(kind, k, i))), scale=scale)


@dataclass(frozen=True, eq=False)
class OutputGrid:
    """The cells of an ensemble's output grid covering [0, W] x [0, H].

    Attributes
    ----------
    y, z : numpy.ndarray
        Cell centres, mm.
    dy, dz : float
        Exact cell sizes, mm (W / ny and H / nz).
    """

    y: np.ndarray
    z: np.ndarray
    dy: float
    dz: float


GRID_BYTES_PER_CELL = 160
"""Peak bytes per output cell while an ensemble runs: the integer sums of the driver and
of a batch, the field's D, D_sem, count and band_density, and their temporaries."""


def check_grid_memory(cells, what, setting, size, *, per_cell=GRID_BYTES_PER_CELL, memory_budget=None,
                      unit="cells"):
    """Refuse (MemoryError) a grid of ``cells`` cells of ``per_cell`` bytes each that would
    not fit into ``memory_budget`` bytes (default 80 % of the available memory), before
    anything is allocated; the message names ``what``, its size and the value of
    ``setting`` (a cell size ``size``, mm, in 2-D) that would fit."""
    from model.montecarlo.mesh import available_memory

    need = float(cells) * per_cell
    budget = 0.8 * available_memory() if memory_budget is None else float(memory_budget)
    if need > budget:
        fit = size * math.sqrt(need / budget) * 1.05
        raise MemoryError(f"{what} would have {float(cells):.3g} {unit} and need about {need / 1e9:.3g} GB, but "
                          f"only {budget / 1e9:.3g} GB are available; use {setting} >= {fit:.3g} mm")


def output_grid(scene, grid, *, memory_budget=None) -> OutputGrid:
    """Cell centres (y, z) of the output grid covering [0, W] x [0, H] with cells of
    about ``grid`` mm, and the exact cell sizes (dy, dz).

    Parameters
    ----------
    scene : model.Scene
    grid : granmri.fields.Grid or float
        Cell sizes, mm (a float ``g`` is ``Grid(dy=g, dz=g)``; a Grid without ``dz``
        has square cells).  Its ranges, if given, must be the whole cell (0, W) and
        (0, H): the bands are rasterized over the whole cross-section.

    memory_budget : float, optional
        Bytes the ensemble's grids may use (default 80 % of the available memory).

    Returns
    -------
    OutputGrid

    Raises
    ------
    MemoryError
        Before any allocation, if the grid's arrays would not fit (naming the ``grid``
        cell size that would).
    """
    g = Grid.of(grid, name="grid")
    W, H = scene.width, scene.height
    for axis, full in (("y", (0.0, float(W))), ("z", (0.0, float(H)))):
        if g.extent(axis, full) != full:
            raise ValueError(f"grid: the ensemble's output grid covers the whole cell, so its "
                             f"{axis}_range must be None or {full}, got {g.extent(axis, full)}")
    sy, sz = g.step("y"), g.step("z", g.step("y"))
    if sy > W or sz > H:
        size = f"{sy:g}" if sy == sz else f"{sy:g} x {sz:g}"
        raise ValueError(f"grid = {size} mm is larger than the cell ({W} x {H} mm)")
    # the cell counts of Grid.edges; the centres as (i + 1/2) * d, the arithmetic of the
    # kernels' rasterization (Grid.centres differs from it in the last bit for some sizes)
    ny = max(1, int(round(W / sy)))
    nz = max(1, int(round(H / sz)))
    check_grid_memory(ny * nz, f"output grid {sy:g} x {sz:g} mm of scene {scene.name!r}", "grid", min(sy, sz),
                      memory_budget=memory_budget)
    gy, gz = W / ny, H / nz
    return OutputGrid(y=(np.arange(ny) + 0.5) * gy, z=(np.arange(nz) + 0.5) * gz, dy=gy, dz=gz)


def _grid_meta(grid):
    """The ``grid`` entry of a checkpoint: the cell size (a float, as before Grid
    existed) or [dy, dz] where they differ."""
    g = Grid.of(grid, name="grid")
    sy, sz = g.step("y"), g.step("z", g.step("y"))
    return float(sy) if sy == sz else [float(sy), float(sz)]


def moving_corners(scene):
    """Cell corners on the boundary walk from the band's end back to its start around the
    moving part (closed cell: the part that holds the bottom's middle; open cell: the
    part that holds the right wall), as an (N, 2) array of (y, z) rows, mm, in walk order."""
    W, H = scene.width, scene.height
    P = 2 * (W + H)

    def s_of(y, z):
        if abs(z) <= 1e-12 and y < W:
            return y
        if abs(y - W) <= 1e-12 and z < H:
            return W + z
        if abs(z - H) <= 1e-12 and y > 0:
            return W + H + (W - y)
        return 2 * W + H + (H - z)

    start, end = scene.band_ends
    if end is None:          # open cell: any top point left of the right wall
        end = (min(start[0], W / 2), H)
        s_ref = W + H / 2
    else:
        s_ref = W / 2
    ss, se = s_of(*start), s_of(*end)
    corners = [(0.0, (0.0, 0.0)), (W, (W, 0.0)), (W + H, (W, H)), (2 * W + H, (0.0, H))]
    down = (se - s_ref) % P < (se - ss) % P
    out = []
    for c, xy in corners:
        d = (se - c) % P if down else (c - se) % P
        span = (se - ss) % P if down else (ss - se) % P
        if 0 < d < span:
            out.append((d, xy))
    out.sort()
    return np.array([xy for _, xy in out], dtype=float).reshape(-1, 2)


@dataclass(frozen=True, eq=False)
class _Prepared:
    mesh: Mesh
    is_target: np.ndarray
    delta: float
    nbuckets: int


def _prepare(mesh):
    is_target = np.zeros(mesh.n_nodes, dtype=np.bool_)
    is_target[mesh.targets] = True
    bp = bucket_parameters(mesh.entry_strength)   # weights = base * R, R ~ U(0,1)
    delta, nb = bp.delta, bp.nbuckets
    delta *= 0.5
    nb *= 2
    return _Prepared(mesh, is_target, delta, nb)


@lru_cache(maxsize=3)
def _cached_prepared(scene, seed_m, scale):
    """Meshes of fixed ensembles and of dask workers (rebuilt from the seed, never
    shipped), the last three kept per process, keyed by the scene itself."""
    return _prepare(build_mesh(scene, list(seed_m), scale=scale))


@lru_cache(maxsize=3)
def _scene_of_json(scene_json):
    """The scene a dask worker is sent as JSON (kept, so its meshes stay cached)."""
    from model.scene import Scene

    return Scene.from_dict(json.loads(scene_json))


def _prepared_cached(scene, seed_m, scale):
    try:
        hash(scene)
    except TypeError:     # a scene that cannot key the cache: build it each time
        return _prepare(build_mesh(scene, list(seed_m), scale=scale))
    return _cached_prepared(scene, seed_m, scale)


def _run_on(prep, keys, tags, corners, grid_cells, nchunks, serial):
    m = prep.mesh
    gy, ny, gz, nz = grid_cells
    fn = K.run_batch_serial if serial else K.run_batch
    bk = np.empty((nchunks, m.n_nodes), dtype=K.slot_dtype(prep.nbuckets))
    D_acc, B_acc, stats, npath = fn(m.points, m.indptr, m.indices, m.edge_of, m.entry_strength, m.base_strength,
                                    int(m.sources[0]), prep.is_target, prep.delta, prep.nbuckets, bk,
                                    keys, tags, np.ascontiguousarray(corners[:, 0]),
                                    np.ascontiguousarray(corners[:, 1]), gy, ny, gz, nz, nchunks)
    return D_acc.sum(axis=0), B_acc.sum(axis=0), stats, npath


@dataclass(frozen=True, eq=False)
class _BatchSpec:
    """What every batch of one ensemble shares.

    ``scene`` is the Scene in this process, or None on a dask worker, which gets
    ``scene_json`` instead; ``kind, k`` the parsed mesh policy; ``grid_cells`` =
    (dy, ny, dz, nz); ``corners`` the moving corners (y, z); ``nchunks`` the threads
    and ``serial`` whether to use the serial kernel."""

    scene: Scene | None
    seed: int
    kind: str
    k: int
    scale: float
    grid_cells: tuple
    corners: np.ndarray
    nchunks: int = 1
    serial: bool = True
    scene_json: str | None = None


def _batch(spec, i0, i1, meshes=None):
    """Run realizations i0..i1-1; returns (D_sum, B_sum, stats (5, m), npath)."""
    gy, ny, gz, nz = spec.grid_cells
    seed, kind, k, scale = spec.seed, spec.kind, spec.k, spec.scale
    idx = np.arange(i0, i1)
    keys = realization_keys(seed, idx)
    mids = np.array([_mesh_id(kind, k, i) for i in idx])
    D = np.zeros((nz, ny), dtype=np.int64)
    B = np.zeros((nz, ny), dtype=np.int64)
    stats = np.empty((5, len(idx)))
    npath = np.empty(len(idx), dtype=np.int64)
    for mid in np.unique(mids):
        sel = np.nonzero(mids == mid)[0]
        seed_m = mesh_seed(seed, mid)
        if meshes is not None and mid in meshes:
            prep = meshes[mid]
        elif spec.scene_json is not None:
            prep = _cached_prepared(_scene_of_json(spec.scene_json), seed_m, float(scale))
        elif kind == "fixed":
            # the one mesh of a fixed ensemble is kept (a few per process) for the next call
            prep = _prepared_cached(spec.scene, seed_m, float(scale))
        else:
            prep = _prepare(build_mesh(spec.scene, list(seed_m), scale=scale))
            if meshes is not None and kind != "fresh":
                meshes[mid] = prep
        nc = max(1, min(spec.nchunks, len(sel)))
        d, b, s, npth = _run_on(prep, keys[sel], idx[sel].astype(np.int64), spec.corners, spec.grid_cells,
                                nc, spec.serial or nc == 1)
        D += d
        B += b
        stats[:, sel] = s
        npath[sel] = npth
    return D, B, stats, npath


def _dask_batch(spec, i0, i1):
    """A batch on a dask worker: ``spec`` carries the scene as JSON, the worker builds
    (and keeps) its meshes from the seed."""
    return _batch(spec, i0, i1, None)


# ----------------------------------------------------------------------- driver
def _sem(D_sum, N):
    if N < 2:
        return np.full(D_sum.shape, np.nan)
    p = D_sum / N
    return np.sqrt(np.maximum(p * (1 - p), 0.0) / (N - 1))


def run(scene, n, *, seed=0, mesh_policy="fixed", grid=0.25, scale=1.0, target_sem=None,
        workers=None, client=None, checkpoint=None, progress=False, batch_size=None) -> EnsembleResult:
    """Run an ensemble of the fluctuating narrow band: the displacement field D(y, z)
    averaged over ``n`` realizations, and the bands' summaries.

    Parameters
    ----------
    scene : model.Scene
    n : int
        Realizations (at most; fewer if ``target_sem`` is reached first).
    seed : int
        Seed of the ensemble; realization i depends on (seed, i) only.
    mesh_policy : {"fixed", "pool:K", "fresh"}
        One mesh for all realizations, K meshes in turn, or a new mesh for each.
    grid : granmri.fields.Grid or float
        Output cells, mm (a float is the cell size in y and z; adjusted so the cells
        tile [0, W] x [0, H] exactly, :func:`output_grid`).
    scale : float
        Mesh scale (multiplies a everywhere).
    target_sem : float, optional
        Stop after the first batch at which the largest standard error of D is below it.
    workers : int, optional
        Numba threads (default: all).  The result does not depend on it.
    client : dask.distributed.Client, optional
        Run the batches on this cluster; each worker builds its meshes from the seed.
    checkpoint : str or Path, optional
        File of running sums, rewritten atomically after each batch; an existing one
        is resumed (and refused if made for another scene, seed, policy, grid or scale).
    progress : bool
        Show a tqdm bar with the realizations done and the current largest D_sem
        (default False).
    batch_size : int, optional
        Realizations per batch (default: n / 20, between 16 and 256); the result does
        not depend on it.

    Returns
    -------
    EnsembleResult
        ``field`` is a field (``granmri.fields`` schema) with ``D`` (fraction of
        realizations in which the cell moves), ``D_sem`` = sqrt(D (1 - D) / (N - 1)),
        ``count`` = N and ``band_density`` (fraction of realizations whose band crosses
        the cell); the other attributes summarize each realization's band.

    Raises
    ------
    ValueError
        On a bad ``n``, ``seed``, ``mesh_policy``, ``target_sem``, ``grid`` or
        ``workers``.
    MemoryError
        If the mesh would not fit in memory (the message names a ``scale`` that fits).
    CheckpointError
        If ``checkpoint`` is corrupted or was made for another ensemble.
    BandUnreachableError
        If the band of a realization cannot reach its end.
    """
    import numba
    from tqdm.auto import tqdm

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n (realizations) must be an integer >= 1, got {n!r}")
    n = int(n)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    mp = parse_mesh_policy(mesh_policy)
    kind, k = mp.kind, mp.k
    if target_sem is not None and not (math.isfinite(target_sem) and target_sem > 0):
        raise ValueError(f"target_sem must be a positive number, got {target_sem!r}")
    cells = output_grid(scene, grid)
    y, z, gy, gz = cells.y, cells.z, cells.dy, cells.dz
    ny, nz = len(y), len(z)
    grid_cells = (gy, ny, gz, nz)
    corners = moving_corners(scene)
    max_threads = numba.config.NUMBA_NUM_THREADS
    if workers is None:
        workers = max_threads
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    workers = int(min(workers, max_threads))
    if batch_size is None:
        batch_size = int(min(256, max(16, n // 20)))
    check_memory(scene, scale=scale, copies=k if kind == "pool" else 1)

    meta = checkpoint_meta(scene, seed, mesh_policy, _grid_meta(grid), scale, (nz, ny))
    D = np.zeros((nz, ny), dtype=np.int64)
    B = np.zeros((nz, ny), dtype=np.int64)
    stats = np.full((5, n), np.nan)
    npath = np.zeros(n, dtype=np.int64)
    n_done = 0
    if checkpoint is not None and Path(checkpoint).exists():
        data = load_checkpoint(checkpoint, meta)
        n_prev = int(data["n_done"][0])
        if n_prev > n:
            raise CheckpointError(f"{checkpoint}: checkpoint holds {n_prev} realizations, more than "
                                  f"the {n} asked for; ask for n >= {n_prev}")
        D[:] = data["D_sum"]
        B[:] = data["B_sum"]
        stats[:, :n_prev] = data["stats"]
        npath[:n_prev] = data["npath"]
        n_done = n_prev

    bar = tqdm(total=n, initial=n_done, disable=not progress, desc=f"ensemble {scene.name}",
               unit="band")
    meshes = {}
    old_threads = numba.get_num_threads()
    stop = False

    def absorb(i0, i1, res):
        nonlocal n_done, stop
        d, b, s, npth = res
        bad = np.nonzero(npth < 0)[0]
        if bad.size:
            raise BandUnreachableError(
                f"scene {scene.name!r}: the band of realization {i0 + bad[0]} cannot reach its target "
                "(no chain of bonds of finite strength joins the band's start to its end)")
        D[:] += d
        B[:] += b
        stats[:, i0:i1] = s
        npath[i0:i1] = npth
        n_done = i1
        if checkpoint is not None:
            save_checkpoint(checkpoint, meta, D, B, stats, npath, n_done)
        sem = float(np.nanmax(_sem(D, n_done))) if n_done > 1 else float("nan")
        bar.update(i1 - i0)
        bar.set_postfix(max_D_sem=f"{sem:.4f}")
        if target_sem is not None and n_done > 1 and sem < target_sem:
            stop = True

    batches = [(i, min(n, i + batch_size)) for i in range(n_done, n, batch_size)]
    try:
        if client is None:
            numba.set_num_threads(workers)
            spec = _BatchSpec(scene=scene, seed=seed, kind=kind, k=k, scale=scale, grid_cells=grid_cells,
                              corners=corners, nchunks=workers, serial=workers == 1)
            for i0, i1 in batches:
                absorb(i0, i1, _batch(spec, i0, i1, meshes))
                if stop:
                    break
        else:
            # a worker gets the scene as JSON and builds (and keeps) its meshes from the seed
            spec = _BatchSpec(scene=None, seed=int(seed), kind=kind, k=k, scale=float(scale),
                              grid_cells=grid_cells, corners=corners, nchunks=1, serial=True,
                              scene_json=json.dumps(scene.to_dict(), sort_keys=True))
            window = max(2, 2 * len(client.scheduler_info().get("workers", {})) or 2)
            pending = []
            it = iter(batches)

            def submit_next():
                nxt = next(it, None)
                if nxt is not None:
                    pending.append((nxt, client.submit(_dask_batch, spec, nxt[0], nxt[1],
                                                       pure=False)))

            for _ in range(window):
                submit_next()
            while pending:
                (i0, i1), fut = pending.pop(0)
                absorb(i0, i1, fut.result())
                if stop:
                    for _, f in pending:
                        f.cancel()
                    break
                submit_next()
    finally:
        numba.set_num_threads(old_threads)
        bar.close()

    N = n_done
    Dm = D / N
    prov = (f"fluctuating narrow band (model.montecarlo.ensemble): n={N} realizations, seed={seed}, "
            f"mesh_policy={mesh_policy}, scale={scale:g}, grid={gy:.4g} x {gz:.4g} mm")
    ds = make_field(y, z, Dm, _sem(D, N), np.full((nz, ny), N, dtype=np.int64),
                    source="model.montecarlo.simulate", history=prov, scene=scene,
                    band_density=B / N)
    ds.attrs.update(n_realizations=int(N), seed=int(seed), mesh_policy=str(mesh_policy),
                    mesh_scale=float(scale))
    ds["band_density"].attrs["long_name"] = "fraction of realizations whose band crosses the cell"
    return EnsembleResult(field=ds, strength=stats[0, :N].copy(), z_max=stats[1, :N].copy(),
                          y_end=stats[2, :N].copy(), z_end=stats[3, :N].copy(),
                          length=stats[4, :N].copy(), n=N)


def simulate(scene, n, *, seed=0, mesh_policy="fixed", grid=0.25, scale=1.0, target_sem=None,
             workers=None, client=None, checkpoint=None, progress=False, batch_size=None):
    """The field of :func:`run` alone: a thin wrapper, ``run(scene, n, ...).field``.

    Takes the parameters of :func:`run`, passed on unchanged.

    Returns
    -------
    xarray.Dataset
        A field (``granmri.fields`` schema) with ``D`` (fraction of realizations in
        which the cell moves), ``D_sem`` = sqrt(D (1 - D) / (N - 1)), ``count`` = N and
        ``band_density`` (fraction of realizations whose band crosses the cell).
    """
    return run(scene, n, seed=seed, mesh_policy=mesh_policy, grid=grid, scale=scale,
               target_sem=target_sem, workers=workers, client=client, checkpoint=checkpoint,
               progress=progress, batch_size=batch_size).field
