"""Monte Carlo ensembles of the fluctuating narrow band (paper section 3).

Realization i of an ensemble seeded with ``seed`` draws one R per bond from a
counter-based generator keyed by (seed, i) alone (:func:`model.band.realization_key`),
on the mesh the ``mesh_policy`` assigns to it (``fixed``: one mesh; ``pool:K``: mesh
i mod K; ``fresh``: mesh i; mesh k is built from the seed [seed, k, 7]).  Its weakest
band cuts the cross-section into a moving part (D = 1: below the band in a closed cell,
y beyond the band in an open one) and a fixed part (D = 0), rasterized at the cell
centres of the output grid.  The sums are integer counts, so the field is bit-identical
for any number of ``workers``, any batch split, on a dask cluster and after a resume.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from granmri.fields import make_field
from granmri.report import atomic_write
from model import _band_kernels as K
from model.band import BandUnreachableError, realization_keys
from model.mesh import build_mesh, check_memory

__all__ = ["simulate", "run", "EnsembleResult", "output_grid", "parse_mesh_policy",
           "mesh_for", "CheckpointError", "centre_line", "half_crossing", "crossing_on_segment",
           "snell_ratio", "escaping_fraction", "exit_sine"]

CHECKPOINT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint file that is corrupted or belongs to another ensemble."""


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

    field: object
    strength: np.ndarray
    z_max: np.ndarray
    y_end: np.ndarray
    z_end: np.ndarray
    length: np.ndarray
    n: int


def parse_mesh_policy(policy):
    """``("fixed", 1)``, ``("pool", K)`` or ``("fresh", 0)`` from a policy string."""
    p = str(policy).strip()
    if p == "fixed":
        return "fixed", 1
    if p == "fresh":
        return "fresh", 0
    if p.startswith("pool:"):
        try:
            k = int(p[5:])
        except ValueError:
            k = 0
        if k >= 1:
            return "pool", k
    raise ValueError(f"mesh_policy must be \"fixed\", \"pool:K\" (K >= 1) or \"fresh\", got {policy!r}")


def _mesh_id(kind, k, i):
    return 0 if kind == "fixed" else (i % k if kind == "pool" else i)


def mesh_for(scene, seed, mesh_policy, i, *, scale=1.0):
    """The mesh realization ``i`` of an ensemble uses (built from the seed)."""
    kind, k = parse_mesh_policy(mesh_policy)
    return build_mesh(scene, [int(seed), _mesh_id(kind, k, i), 7], scale=scale)


def output_grid(scene, grid):
    """Cell centres (y, z) of the output grid covering [0, W] x [0, H] with cells of
    about ``grid`` mm, and the exact cell sizes (gy, gz)."""
    if not (isinstance(grid, (int, float, np.floating)) and math.isfinite(grid) and grid > 0):
        raise ValueError(f"grid must be a positive cell size in mm, got {grid!r}")
    if grid > min(scene.width, scene.height):
        raise ValueError(f"grid = {grid} mm is larger than the cell ({scene.width} x {scene.height} mm)")
    ny = max(1, int(round(scene.width / grid)))
    nz = max(1, int(round(scene.height / grid)))
    gy, gz = scene.width / ny, scene.height / nz
    return (np.arange(ny) + 0.5) * gy, (np.arange(nz) + 0.5) * gz, gy, gz


def moving_corners(scene):
    """Cell corners on the boundary walk from the band's end back to its start around the
    moving part (closed cell: the part that holds the bottom's middle; open cell: the
    part that holds the right wall), as arrays (y, z)."""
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
    cy = np.array([xy[0] for _, xy in out], dtype=float)
    cz = np.array([xy[1] for _, xy in out], dtype=float)
    return cy, cz


@dataclass(frozen=True, eq=False)
class _Prepared:
    mesh: object
    is_target: np.ndarray
    delta: float
    nbuckets: int


def _prepare(mesh):
    from model.band import bucket_parameters

    is_target = np.zeros(mesh.n_nodes, dtype=np.bool_)
    is_target[mesh.targets] = True
    delta, nb = bucket_parameters(mesh.entry_strength)   # weights = base * R, R ~ U(0,1)
    delta *= 0.5
    nb *= 2
    return _Prepared(mesh, is_target, delta, nb)


@lru_cache(maxsize=3)
def _cached_prepared(scene_json, mesh_seed, scale):
    """Meshes of fixed ensembles and of dask workers (rebuilt from the seed, never
    shipped), the last three kept per process."""
    from model.scene import Scene

    scene = Scene.from_dict(json.loads(scene_json))
    return _prepare(build_mesh(scene, list(mesh_seed), scale=scale))


def _run_on(prep, keys, tags, corners, grid_cells, nchunks, serial):
    m = prep.mesh
    gy, ny, gz, nz = grid_cells
    fn = K.run_batch_serial if serial else K.run_batch
    bk = np.empty((nchunks, m.n_nodes), dtype=K.slot_dtype(prep.nbuckets))
    D_acc, B_acc, stats, npath = fn(m.points, m.indptr, m.indices, m.edge_of, m.entry_strength, m.base_strength,
                                    int(m.sources[0]), prep.is_target, prep.delta, prep.nbuckets, bk,
                                    keys, tags, corners[0], corners[1], gy, ny, gz, nz, nchunks)
    return D_acc.sum(axis=0), B_acc.sum(axis=0), stats, npath


def _batch(scene, seed, kind, k, scale, grid_cells, corners, i0, i1, nchunks, serial, meshes,
           scene_json=None):
    """Run realizations i0..i1-1; returns (D_sum, B_sum, stats (5, m), npath)."""
    gy, ny, gz, nz = grid_cells
    idx = np.arange(i0, i1)
    keys = realization_keys(seed, idx)
    mids = np.array([_mesh_id(kind, k, i) for i in idx])
    D = np.zeros((nz, ny), dtype=np.int64)
    B = np.zeros((nz, ny), dtype=np.int64)
    stats = np.empty((5, len(idx)))
    npath = np.empty(len(idx), dtype=np.int64)
    for mid in np.unique(mids):
        sel = np.nonzero(mids == mid)[0]
        mesh_seed = (int(seed), int(mid), 7)
        if meshes is not None and mid in meshes:
            prep = meshes[mid]
        elif scene_json is not None:
            prep = _cached_prepared(scene_json, mesh_seed, float(scale))
        elif kind == "fixed":
            # the one mesh of a fixed ensemble is kept (a few per process) for the next call
            prep = _cached_prepared(json.dumps(scene.to_dict(), sort_keys=True), mesh_seed, float(scale))
        else:
            prep = _prepare(build_mesh(scene, list(mesh_seed), scale=scale))
            if meshes is not None and kind != "fresh":
                meshes[mid] = prep
        nc = max(1, min(nchunks, len(sel)))
        d, b, s, npth = _run_on(prep, keys[sel], idx[sel].astype(np.int64), corners, grid_cells,
                                nc, serial or nc == 1)
        D += d
        B += b
        stats[:, sel] = s
        npath[sel] = npth
    return D, B, stats, npath


def _dask_batch(scene_json, seed, kind, k, scale, grid_cells, corners, i0, i1):
    return _batch(None, seed, kind, k, scale, grid_cells, corners, i0, i1, 1, True, None,
                  scene_json=scene_json)


# ------------------------------------------------------------------ checkpoints
def _ck_meta(scene, seed, mesh_policy, grid, scale, shape):
    meta = {"version": CHECKPOINT_VERSION, "scene": scene.to_dict(), "seed": int(seed),
            "mesh_policy": str(mesh_policy), "grid": float(grid), "scale": float(scale),
            "shape": list(shape)}
    return json.loads(json.dumps(meta, sort_keys=True))   # as it reads back from the file


def _digest(meta_json, arrays):
    h = hashlib.sha256(meta_json.encode())
    for name in sorted(arrays):
        h.update(name.encode())
        h.update(np.ascontiguousarray(arrays[name]).tobytes())
    return h.hexdigest()


def _save_checkpoint(path, meta, D, B, stats, npath, n_done):
    arrays = {"D_sum": D, "B_sum": B, "stats": stats[:, :n_done], "npath": npath[:n_done],
              "n_done": np.array([n_done], dtype=np.int64)}
    meta_json = json.dumps(meta, sort_keys=True)
    digest = _digest(meta_json, arrays)

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, meta=np.array(meta_json), digest=np.array(digest), **arrays)

    atomic_write(path, write)


def _load_checkpoint(path, meta):
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta_json = str(data.pop("meta"))
        digest = str(data.pop("digest"))
        theirs = json.loads(meta_json)
    except Exception as exc:
        raise CheckpointError(f"{path}: not an ensemble checkpoint, or corrupted ({type(exc).__name__}: "
                              f"{exc}); left untouched") from None
    if _digest(meta_json, data) != digest:
        raise CheckpointError(f"{path}: checkpoint is corrupted (checksum mismatch); left untouched")
    for key in ("version", "scene", "seed", "mesh_policy", "grid", "scale", "shape"):
        if theirs.get(key) != meta[key]:
            what = theirs.get(key)
            if key == "scene":
                what = (what or {}).get("name", "?") + " (or a variant of it)"
                mine = meta["scene"]["name"]
            else:
                mine = meta[key]
            raise CheckpointError(f"{path}: checkpoint was made for {key} = {what}, not {mine}; "
                                  "left untouched (give another --checkpoint file)")
    return data


# ----------------------------------------------------------------------- driver
def _sem(D_sum, N):
    if N < 2:
        return np.full(D_sum.shape, np.nan)
    p = D_sum / N
    return np.sqrt(np.maximum(p * (1 - p), 0.0) / (N - 1))


def run(scene, n, *, seed=0, mesh_policy="fixed", grid=0.25, scale=1.0, target_sem=None,
        workers=None, client=None, checkpoint=None, progress=True, batch_size=None):
    """Run an ensemble and keep the bands' summaries; see :func:`simulate`.

    Returns
    -------
    EnsembleResult
    """
    import numba
    from tqdm.auto import tqdm

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n (realizations) must be an integer >= 1, got {n!r}")
    n = int(n)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    kind, k = parse_mesh_policy(mesh_policy)
    if target_sem is not None and not (math.isfinite(target_sem) and target_sem > 0):
        raise ValueError(f"target_sem must be a positive number, got {target_sem!r}")
    y, z, gy, gz = output_grid(scene, grid)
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

    meta = _ck_meta(scene, seed, mesh_policy, grid, scale, (nz, ny))
    D = np.zeros((nz, ny), dtype=np.int64)
    B = np.zeros((nz, ny), dtype=np.int64)
    stats = np.full((5, n), np.nan)
    npath = np.zeros(n, dtype=np.int64)
    n_done = 0
    if checkpoint is not None and Path(checkpoint).exists():
        data = _load_checkpoint(checkpoint, meta)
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
            _save_checkpoint(checkpoint, meta, D, B, stats, npath, n_done)
        sem = float(np.nanmax(_sem(D, n_done))) if n_done > 1 else float("nan")
        bar.update(i1 - i0)
        bar.set_postfix(max_D_sem=f"{sem:.4f}")
        if target_sem is not None and n_done > 1 and sem < target_sem:
            stop = True

    batches = [(i, min(n, i + batch_size)) for i in range(n_done, n, batch_size)]
    try:
        if client is None:
            numba.set_num_threads(workers)
            for i0, i1 in batches:
                absorb(i0, i1, _batch(scene, seed, kind, k, scale, grid_cells, corners, i0, i1,
                                      workers, workers == 1, meshes))
                if stop:
                    break
        else:
            sj = json.dumps(scene.to_dict(), sort_keys=True)
            window = max(2, 2 * len(client.scheduler_info().get("workers", {})) or 2)
            pending = []
            it = iter(batches)

            def submit_next():
                nxt = next(it, None)
                if nxt is not None:
                    pending.append((nxt, client.submit(_dask_batch, sj, int(seed), kind, k,
                                                       float(scale), grid_cells, corners, nxt[0],
                                                       nxt[1], pure=False)))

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
    prov = (f"fluctuating narrow band (model.ensemble): n={N} realizations, seed={seed}, "
            f"mesh_policy={mesh_policy}, scale={scale:g}, grid={gy:.4g} x {gz:.4g} mm")
    ds = make_field(y, z, Dm, _sem(D, N), np.full((nz, ny), N, dtype=np.int64),
                    source="model.ensemble.simulate", history=prov, scene=scene,
                    band_density=B / N)
    ds.attrs.update(n_realizations=int(N), seed=int(seed), mesh_policy=str(mesh_policy),
                    mesh_scale=float(scale))
    ds["band_density"].attrs["long_name"] = "fraction of realizations whose band crosses the cell"
    return EnsembleResult(field=ds, strength=stats[0, :N].copy(), z_max=stats[1, :N].copy(),
                          y_end=stats[2, :N].copy(), z_end=stats[3, :N].copy(),
                          length=stats[4, :N].copy(), n=N)


def simulate(scene, n, *, seed=0, mesh_policy="fixed", grid=0.25, target_sem=None, workers=None,
             client=None, checkpoint=None, progress=True, scale=1.0):
    """Displacement field D(y, z) of the fluctuating narrow band, averaged over ``n``
    realizations.

    Parameters
    ----------
    scene : model.Scene
    n : int
        Realizations (at most; fewer if ``target_sem`` is reached first).
    seed : int
        Seed of the ensemble; realization i depends on (seed, i) only.
    mesh_policy : {"fixed", "pool:K", "fresh"}
        One mesh for all realizations, K meshes in turn, or a new mesh for each.
    grid : float
        Output cell size, mm (adjusted so the cells tile [0, W] x [0, H] exactly).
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
        Show a tqdm bar with the realizations done and the current largest D_sem.
    scale : float
        Mesh scale (multiplies a everywhere).

    Returns
    -------
    xarray.Dataset
        A field (``granmri.fields`` schema) with ``D`` (fraction of realizations in
        which the cell moves), ``D_sem`` = sqrt(D (1 - D) / (N - 1)), ``count`` = N and
        ``band_density`` (fraction of realizations whose band crosses the cell).
    """
    return run(scene, n, seed=seed, mesh_policy=mesh_policy, grid=grid, scale=scale,
               target_sem=target_sem, workers=workers, client=client, checkpoint=checkpoint,
               progress=progress).field


# ----------------------------------------------------------------------- report
def plot_bands(scene, out_png, *, seed=0, mesh_policy="fixed", scale=1.0, n_bands=4, window=None):
    """Figure in the style of the paper's Fig. 4: a few single-realization bands over the
    scene (left) and over the mesh in a window around the band's start (right).

    Parameters
    ----------
    window : (y0, y1, z0, z1), optional
        Zoom window, mm (default: 8 mm wide around the band start).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from granmri.fields import draw_interfaces
    from model.band import realization_R, weakest_band

    W, H = scene.width, scene.height
    start, _ = scene.band_ends
    if window is None:
        w = min(3.0 * scale, W, H)
        y0 = float(np.clip(start[0] - w / 2, 0, W - w))
        z0 = float(np.clip(start[1] - w / 2, 0, H - w))
        window = (y0, y0 + w, z0, z0 + w)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.2))
    colors = plt.cm.tab10(np.arange(n_bands) % 10)
    mesh0 = None
    kind, k = parse_mesh_policy(mesh_policy)
    built = {}
    for i in range(n_bands):
        mid = _mesh_id(kind, k, i)
        if mid not in built:
            built[mid] = mesh_for(scene, seed, mesh_policy, i, scale=scale)
        mesh = built[mid]
        mesh0 = mesh0 or mesh
        band = weakest_band(mesh, realization_R(mesh, seed, i))
        for ax in axes:
            ax.plot(band.path[:, 0], band.path[:, 1], color=colors[i], lw=1.4,
                    label=f"realization {i}")
    ax = axes[0]
    draw_interfaces(ax, scene, color="k", linestyles="dashed")
    ax.set_xlim(0, W)
    ax.set_ylim(0, H)
    ax.set_title(f"{scene.name}: {n_bands} weakest bands ({mesh0.n_nodes} nodes, scale {scale:g})")
    ax.legend(loc="upper left", fontsize=8)
    ax = axes[1]
    p = mesh0.points
    y0, y1, z0, z1 = window
    inwin = lambda q: (q[:, 0] >= y0) & (q[:, 0] <= y1) & (q[:, 1] >= z0) & (q[:, 1] <= z1)  # noqa: E731
    sel = inwin(p[mesh0.edges[:, 0]]) | inwin(p[mesh0.edges[:, 1]])
    fin = np.isfinite(mesh0.base_strength)
    segs = p[mesh0.edges[sel & fin]]
    ax.add_collection(LineCollection(segs, colors="0.6", linewidths=0.4))
    wall = p[mesh0.edges[sel & ~fin]]
    if len(wall):
        ax.add_collection(LineCollection(wall, colors="r", linewidths=0.8, label="wall bonds (no band)"))
    draw_interfaces(ax, scene, (y0, y1), (z0, z1), color="k", linestyles="dashed")
    ax.set_xlim(y0, y1)
    ax.set_ylim(z0, z1)
    ax.set_title(f"mesh of realization 0 (mesh policy {mesh_policy}) near the band start")
    for a in axes:
        a.set_aspect("equal")
        a.set_xlabel("y (mm)")
        a.set_ylabel("z (mm)")
    fig.tight_layout()
    atomic_write(out_png, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)
    return out_png


def plot_ensemble(scene, ds, out_png):
    """D(y, z) with the interfaces and the band density side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from granmri.fields import plot_field

    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    N = int(ds.attrs.get("n_realizations", ds["count"].max()))
    plot_field(ds, axes[0], scene, title=f"{scene.name}: D, {N} realizations "
               f"(max D_sem {float(ds['D_sem'].max()):.3f})")
    bd = ds["band_density"].values
    vmax = float(np.quantile(bd[bd > 0], 0.99)) if np.any(bd > 0) else 1.0
    plot_field(ds, axes[1], scene, var="band_density", cmap="magma", vmin=0, vmax=vmax,
               title="band density (fraction of bands crossing a cell)")
    fig.tight_layout()
    atomic_write(out_png, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)
    return out_png


def ensemble_report(scene, out, n, *, seed=0, mesh_policy="fixed", grid=0.25, scale=1.0,
                    target_sem=None, workers=None, client=None, checkpoint=None, progress=True):
    """Run an ensemble and write ``field.nc``, ``bands.csv`` (one row per realization),
    ``ensemble.png`` (D and band density) and ``bands.png`` (single bands over the mesh)
    into the folder ``out``; returns a one-line summary."""
    import time

    import pandas as pd

    from granmri.fields import save_field

    out = Path(out)
    t0 = time.perf_counter()
    res = run(scene, n, seed=seed, mesh_policy=mesh_policy, grid=grid, scale=scale,
              target_sem=target_sem, workers=workers, client=client, checkpoint=checkpoint,
              progress=progress)
    dt = time.perf_counter() - t0
    save_field(res.field, out / "field.nc")
    df = pd.DataFrame({"realization": np.arange(res.n), "strength": res.strength,
                       "z_max_mm": res.z_max, "y_end_mm": res.y_end, "z_end_mm": res.z_end,
                       "length_mm": res.length})
    atomic_write(out / "bands.csv", lambda tmp: df.to_csv(tmp, index=False))
    plot_ensemble(scene, res.field, out / "ensemble.png")
    plot_bands(scene, out / "bands.png", seed=seed, mesh_policy=mesh_policy, scale=scale)
    return (f"{scene.name}: {res.n} realizations in {dt:.1f} s, max D_sem "
            f"{float(res.field['D_sem'].max()):.4f}; wrote field.nc, bands.csv, ensemble.png, "
            f"bands.png to {out}")


# ----------------------------------------------------------------- measurements
def centre_line(ds, along="y"):
    """Where D crosses 1/2 along every row (``along="y"``: y at each z) or column
    (``along="z"``: z at each y), by linear interpolation at the first crossing; NaN where
    D does not cross.  Returns an array over the other coordinate, mm."""
    if along not in ("y", "z"):
        raise ValueError(f"along must be 'y' or 'z', got {along!r}")
    other = "z" if along == "y" else "y"
    D = ds["D"].transpose(other, along).values
    x = ds[along].values
    return np.array([half_crossing(x, row) for row in D])


def half_crossing(x, d):
    """x where the samples d(x) first cross 1/2 (linear interpolation), NaN if they do
    not (e.g. the thickness at which an escaping fraction falls through 1/2)."""
    d = np.asarray(d, dtype=float)
    x = np.asarray(x, dtype=float)
    above = d >= 0.5
    if above.all() or not above.any():
        return np.nan
    k = int(np.argmax(above != above[0]))
    return x[k - 1] + (0.5 - d[k - 1]) / (d[k] - d[k - 1]) * (x[k] - x[k - 1])


def crossing_on_segment(ds, p0, p1, n=2000):
    """The point (y, z) on the segment p0 -> p1 (mm) where D (bilinearly interpolated)
    first crosses 1/2, or None if it does not."""
    t = np.linspace(0.0, 1.0, n)
    ys = p0[0] + t * (p1[0] - p0[0])
    zs = p0[1] + t * (p1[1] - p0[1])
    import xarray as xr

    d = ds["D"].interp(y=xr.DataArray(ys, dims="s"), z=xr.DataArray(zs, dims="s"),
                       kwargs={"fill_value": None}).values
    above = d >= 0.5
    ok = np.isfinite(d)
    if not ok.any() or above[ok].all() or not above[ok].any():
        return None
    tt = half_crossing(t, d)
    return (float(p0[0] + tt * (p1[0] - p0[0])), float(p0[1] + tt * (p1[1] - p0[1])))


def snell_ratio(scene, ds, line):
    """Snell's law for an ensemble field whose band crosses one straight interface.

    The zone's crossing P is where D = 1/2 meets the interface (:func:`crossing_on_segment`);
    the angles are those of the chords from the band's fixed start and end to P,
    measured from the interface normal.

    Parameters
    ----------
    scene : model.Scene
        A closed cell with fixed band ends on either side of the interface.
    ds : xarray.Dataset
        Its ensemble field.
    line : ((y0, z0), (y1, z1))
        The interface as a segment, mm.

    Returns
    -------
    (ratio, theta_start, theta_end) : float, float, float
        ``mu_start sin(theta_start) / (mu_end sin(theta_end))`` (1 obeys Snell's law) and
        the two angles, rad; mu is that of the material each chord runs in.
    """
    (y0, z0), (y1, z1) = line
    A, B = (np.array(p, dtype=float) for p in scene.band_ends)
    P = crossing_on_segment(ds, (y0, z0), (y1, z1))
    if P is None:
        raise ValueError("the ensemble's D = 1/2 line does not cross the interface segment")
    P = np.array(P)
    t = np.array([y1 - y0, z1 - z0], dtype=float)
    t /= np.linalg.norm(t)
    nrm = np.array([-t[1], t[0]])
    ta = np.arccos(abs((P - A) @ nrm) / np.linalg.norm(P - A))
    tb = np.arccos(abs((B - P) @ nrm) / np.linalg.norm(B - P))
    # the material of each chord, read at its midpoint (a band end may lie on an interface)
    mu_a, mu_b = scene.mu_at(*(0.5 * (A + P))), scene.mu_at(*(0.5 * (P + B)))
    return float(mu_a * np.sin(ta) / (mu_b * np.sin(tb))), float(ta), float(tb)


def escaping_fraction(res, h, margin=1.0):
    """Fraction of the bands of an ensemble (:class:`EnsembleResult`) of a closed cell
    whose highest point lies more than ``margin`` mm above the layer top ``h`` (mm): the
    bands that escape the bottom layer."""
    return float(np.mean(res.z_max > h + margin))


def exit_sine(scene, ds, interface_y, *, inset=(0.5, 0.7)):
    """Sine of the angle (from the vertical) at which the zone of an open split cell
    leaves the split towards a vertical interface at ``interface_y`` (mm): a straight
    line fitted to the zone centre line (:func:`centre_line`) over the rows whose centre
    lies between ``split + inset[0]`` and ``interface_y - inset[1]``."""
    yc = centre_line(ds, along="y")
    z = ds["z"].values
    sel = (yc > scene.split + inset[0]) & (yc < interface_y - inset[1])
    if sel.sum() < 2:
        raise ValueError(f"fewer than 2 rows of the zone centre lie between the split and y = {interface_y} mm")
    return float(np.sin(np.arctan(np.polyfit(yc[sel], z[sel], 1)[0])))
