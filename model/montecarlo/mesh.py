"""The random mesh of the fluctuating narrow band (paper section 3, Fig. 4).

Each material gets a square lattice of constant ``a = a_over_d * grain * scale`` (mm),
every site is re-placed uniformly in the 2a x 2a square around it, and the points
that land in that material's region are kept (so the point density is 1/a^2 in each
region, up to the interfaces).  Boundary nodes are laid along the four sides of the
cell at the local spacing a, plus the corners, the band's fixed ends and the split
point; everything is Delaunay triangulated.  A bond's base strength is the integral of
mu * p along it (``Scene.segment_strength``, split at interfaces).  Bonds with both
ends on the same wall take part in no band (infinite strength, left out of the
adjacency) unless the scene gives that wall a friction.  The top of an open cell is a
free surface, not a wall: its bonds keep their (zero, without load) strength.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

__all__ = ["Mesh", "MeshEstimate", "build_mesh", "estimate_mesh", "check_memory", "available_memory"]

# wall bits of a node
LEFT, RIGHT, BOTTOM, TOP = 1, 2, 4, 8
_WALL_BITS = {"left": LEFT, "right": RIGHT, "bottom": BOTTOM, "top": TOP}

# Peak bytes per mesh node while building (Delaunay, edge de-duplication,
# segment_strength temporaries), measured on closed_h10 and rounded up.
BUILD_BYTES_PER_NODE = 1400
# Bytes per node of a finished Mesh (points, edges, strengths, CSR).
MESH_BYTES_PER_NODE = 170


@dataclass(frozen=True, eq=False)
class Mesh:
    """A random Delaunay mesh of a scene's cross-section with bond strengths.

    Attributes
    ----------
    points : numpy.ndarray, (n, 2) float
        Node positions (y, z), mm.
    edges : numpy.ndarray, (E, 2) int32
        Bonds as node pairs, ``edges[:, 0] < edges[:, 1]``.
    base_strength : numpy.ndarray, (E,) float
        Integral of mu * p along each bond (units of the scene's pressure times mm);
        ``inf`` for wall bonds that take part in no band.
    indptr, indices, edge_of, entry_strength : numpy.ndarray
        CSR adjacency over the bonds of finite strength, in both directions:
        the neighbours of node v are ``indices[indptr[v]:indptr[v+1]]``,
        ``edge_of`` gives the bond index of each entry and ``entry_strength`` its base
        strength (a copy laid out for the kernel).
    sources : numpy.ndarray, int64
        Node(s) where a band starts (the band start or the split point).
    targets : numpy.ndarray, int64
        Node(s) where a band may end (the band end, or every node of a free top).
    walls : numpy.ndarray, (n,) uint8
        Bit mask of the walls each node lies on (1 left, 2 right, 4 bottom, 8 top).
    scene_name : str
    seed : int or tuple of int
        The seed the mesh was built from.
    scale : float
    """

    points: np.ndarray
    edges: np.ndarray
    base_strength: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    edge_of: np.ndarray
    entry_strength: np.ndarray
    sources: np.ndarray
    targets: np.ndarray
    walls: np.ndarray
    scene_name: str = ""
    seed: int | tuple | list = 0
    scale: float = 1.0

    @property
    def n_nodes(self) -> int:
        return int(len(self.points))

    @property
    def n_edges(self) -> int:
        return int(len(self.edges))

    @property
    def nbytes(self) -> int:
        """Memory held by the mesh's arrays, bytes."""
        return int(sum(getattr(self, k).nbytes for k in
                       ("points", "edges", "base_strength", "indptr", "indices", "edge_of", "entry_strength",
                        "sources", "targets", "walls")))

    def with_strength(self, base_strength) -> "Mesh":
        """A copy with other base strengths (``inf`` removes a bond from the adjacency)."""
        base = np.asarray(base_strength, dtype=float)
        if base.shape != (self.n_edges,):
            raise ValueError(f"base_strength must have shape ({self.n_edges},), got {base.shape}")
        indptr, indices, edge_of = _csr(self.n_nodes, self.edges, np.isfinite(base))
        return Mesh(self.points, self.edges, base, indptr, indices, edge_of, base[edge_of], self.sources,
                    self.targets, self.walls, self.scene_name, self.seed, self.scale)


def available_memory() -> int:
    """Memory available to a new allocation, bytes (``MemAvailable`` of /proc/meminfo,
    else physical pages from ``os.sysconf``)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 4 * 1024**3


def _material_areas(scene, n=400):
    """Area (mm^2) of each material's region, from an n x n grid of cell centres."""
    W, H = scene.width, scene.height
    ys = (np.arange(n) + 0.5) * W / n
    zs = (np.arange(n) + 0.5) * H / n
    Y, Z = np.meshgrid(ys, zs)
    idx = scene.material_index(Y.ravel(), Z.ravel()).reshape(Y.shape)
    areas = np.bincount(idx.ravel(), minlength=len(scene.materials)) * (W * H / n**2)
    return areas, idx, ys, zs


@dataclass(frozen=True)
class MeshEstimate:
    """Expected size of a mesh (:func:`estimate_mesh`): node and bond counts, and the
    memory (bytes) while building and of the finished mesh."""

    nodes: int
    edges: int
    build_bytes: int
    mesh_bytes: int


def estimate_mesh(scene, *, scale=1.0) -> MeshEstimate:
    """Estimated size of the mesh :func:`build_mesh` would make.

    Returns
    -------
    MeshEstimate
        ``nodes``, ``edges`` (expected counts), ``build_bytes`` (peak memory while
        building) and ``mesh_bytes`` (memory of the finished mesh), bytes.
    """
    _check_scale(scale, scene)
    areas, _, _, _ = _material_areas(scene, n=200)
    a = scene.a_values * scale
    nodes = float(np.sum(areas / a**2)) + 2 * (scene.width + scene.height) / float(a.min()) + 8
    return MeshEstimate(nodes=int(nodes), edges=int(3 * nodes), build_bytes=int(nodes * BUILD_BYTES_PER_NODE),
                        mesh_bytes=int(nodes * MESH_BYTES_PER_NODE))


def _check_scale(scale, scene=None):
    if not (isinstance(scale, (int, float, np.floating)) and math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive finite number (a multiplier of a), got {scale!r}")
    if scene is not None:
        # a lattice coarser than a quarter of the cell's smaller side cannot place its
        # points (and the band ends' helper nodes) inside the cell
        a_max = float(np.max(scene.a_values)) * scale
        limit = 0.25 * min(scene.width, scene.height)
        if a_max > limit:
            raise ValueError(f"scale={scale:g} makes the mesh constant a = {a_max:.3g} mm, more than a quarter of "
                             f"the cell's smaller side ({limit:.3g} mm) of scene {scene.name!r}; use scale <= "
                             f"{scale * limit / a_max:.3g}")


def check_memory(scene, *, scale=1.0, copies=1, memory_budget=None):
    """Refuse (MemoryError) a mesh that would not fit into ``memory_budget`` bytes
    (default: 80 % of the available memory); the message says how large it would be and
    which ``scale`` would fit."""
    est = estimate_mesh(scene, scale=scale)
    need = est.build_bytes + (copies - 1) * est.mesh_bytes
    if memory_budget is None:
        memory_budget = 0.8 * available_memory()
    if need > memory_budget:
        fit = scale * math.sqrt(need / memory_budget) * 1.05
        raise MemoryError(
            f"mesh of scene {scene.name!r} at scale={scale:g} would have about {est.nodes:.3g} nodes "
            f"and need about {need / 1e9:.3g} GB, but only {memory_budget / 1e9:.3g} GB are available; "
            f"use scale >= {fit:.3g}")
    return est


def _wall_positions(scene, a_vals, side, rng):
    """Positions along one side (parameter t from its start), spaced by the local a."""
    W, H = scene.width, scene.height
    if side in ("bottom", "top"):
        L = W
        z = 0.0 if side == "bottom" else H
        where = lambda t: (t, np.full_like(t, z))  # noqa: E731
    else:
        L = H
        y = 0.0 if side == "left" else W
        where = lambda t: (np.full_like(t, y), t)  # noqa: E731
    amin = float(a_vals.min())
    nf = int(math.ceil(L / (amin / 4))) + 1
    tf = np.linspace(0.0, L, nf)
    yy, zz = where(tf)
    # inset by a hair so the material on the side is the one inside the cell
    yy = np.clip(yy, 1e-9 * W, W * (1 - 1e-9))
    zz = np.clip(zz, 1e-9 * H, H * (1 - 1e-9))
    af = a_vals[scene.material_index(yy, zz)]
    ts = [0.0]
    t = 0.0
    dt = L / (nf - 1)
    while True:
        step = af[min(int(t / dt), nf - 1)]
        t = t + step
        if t > L - 0.5 * step:
            break
        ts.append(t)
    ts.append(L)
    ts = np.asarray(ts)
    # a small jitter along the wall (not at the ends) avoids a regular comb
    if len(ts) > 2:
        gaps = np.diff(ts)
        jit = rng.uniform(-0.25, 0.25, len(ts) - 2) * np.minimum(gaps[:-1], gaps[1:])
        ts[1:-1] += jit
    return np.stack(where(ts), axis=1)


def build_mesh(scene, seed, *, scale=1.0, memory_budget=None) -> Mesh:
    """Build the random mesh of a scene.

    Parameters
    ----------
    scene : model.Scene
    seed : int or sequence of int
        Seed of ``numpy.random.default_rng``; the mesh is a function of (scene, seed,
        scale) alone.
    scale : float
        Multiplies the lattice constant a of every material (2 gives a quarter of the
        nodes).
    memory_budget : float, optional
        Bytes the build may use (default 80 % of the available memory).

    Returns
    -------
    Mesh

    Raises
    ------
    MemoryError
        Before allocating anything large, if the mesh would not fit; the message gives
        its size and the ``scale`` that would fit.
    ValueError
        If ``scale`` is not positive, or so large that a exceeds a quarter of the cell's
        smaller side (the message gives the largest scale that fits).
    SceneError
        If a material has no ``grain`` or ``a_over_d`` (naming the missing keys).
    """
    _check_scale(scale, scene)
    check_memory(scene, scale=scale, memory_budget=memory_budget)
    rng = np.random.default_rng(seed)
    W, H = scene.width, scene.height
    a_vals = scene.a_values * scale
    _, idx_grid, gys, gzs = _material_areas(scene, n=200)
    gy, gz = W / 200, H / 200
    pts = []
    for m, a in enumerate(a_vals):
        rows, cols = np.nonzero(idx_grid == m)
        if rows.size == 0:
            continue
        y0 = max(0.0, gys[cols.min()] - gy - a)
        y1 = min(W, gys[cols.max()] + gy + a)
        z0 = max(0.0, gzs[rows.min()] - gz - a)
        z1 = min(H, gzs[rows.max()] + gz + a)
        iy = np.arange(math.floor(y0 / a) - 1, math.ceil(y1 / a) + 1)
        iz = np.arange(math.floor(z0 / a) - 1, math.ceil(z1 / a) + 1)
        SY, SZ = np.meshgrid((iy + 0.5) * a, (iz + 0.5) * a)
        p = np.stack([SY.ravel(), SZ.ravel()], axis=1)
        p += rng.uniform(-a, a, p.shape)
        margin = 0.05 * a
        keep = ((p[:, 0] > margin) & (p[:, 0] < W - margin)
                & (p[:, 1] > margin) & (p[:, 1] < H - margin))
        p = p[keep]
        p = p[scene.material_index(p[:, 0], p[:, 1]) == m]
        pts.append(p)
    # boundary nodes
    bnd = [_wall_positions(scene, a_vals, s, rng) for s in ("bottom", "top", "left", "right")]
    bnd = np.concatenate(bnd)
    start, end = scene.band_ends
    special = [np.array(start, float)] + ([np.array(end, float)] if end is not None else [])
    special = np.array(special)
    # drop wall nodes too close to a special point
    amin_local = _a_inside(scene, a_vals, bnd[:, 0], bnd[:, 1])
    dmin = _distance_to(bnd, special)
    corner = ((np.isclose(bnd[:, 0], 0) | np.isclose(bnd[:, 0], W))
              & (np.isclose(bnd[:, 1], 0) | np.isclose(bnd[:, 1], H)))
    bnd = bnd[(dmin > 0.3 * amin_local) | (corner & (dmin > 1e-12 * W))]
    bnd = np.concatenate([special, bnd])
    # an interior helper node 0.3 a inside each band end, its nearest neighbour, so the
    # end always has a bond into the cell (Delaunay holds the nearest-neighbour graph)
    helpers = []
    for p in special:
        inward = np.array([float(p[0] <= 0) - float(p[0] >= W), float(p[1] <= 0) - float(p[1] >= H)])
        if not inward.any():
            continue
        inward /= np.hypot(*inward)
        a_here = _a_inside(scene, a_vals, p[0], p[1])
        helpers.append(p + 0.3 * float(a_here) * inward)
    if helpers:
        helpers = np.array(helpers)
        for m_ in range(len(pts)):   # clear lattice points closer than the helper
            q = pts[m_]
            if len(q):
                pts[m_] = q[_distance_to(q, special) > 0.45 * float(a_vals.min())]
        bnd = np.concatenate([bnd, helpers])
    # unique boundary nodes (corners appear on two sides)
    key = np.round(bnd / (1e-9 * max(W, H))).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    bnd = bnd[np.sort(first)]
    points = np.concatenate([bnd] + pts)
    tol = 1e-9 * max(W, H)
    if np.any((points < -tol) | (points > np.array([W, H]) + tol)):
        raise RuntimeError(f"mesh of scene {scene.name!r} at scale={scale:g}: a node lies outside the cell "
                           "(a bug: please report it with the scene and the scale)")
    points = points[_morton_order(points, float(a_vals.min()))]
    n = len(points)
    if n < 3:
        raise ValueError(f"mesh of scene {scene.name!r} at scale={scale:g} has only {n} nodes")
    s = _delaunay(points, scene.name)
    e = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [2, 0]]])
    del s
    e.sort(axis=1)
    ekey = e[:, 0] * n + e[:, 1]
    del e
    ekey.sort()
    ekey = ekey[np.r_[True, ekey[1:] != ekey[:-1]]]
    edges = np.stack([ekey // n, ekey % n], axis=1).astype(np.int32)
    del ekey
    # walls
    tol = 1e-9 * max(W, H)
    walls = np.zeros(n, dtype=np.uint8)
    walls[np.abs(points[:, 0]) <= tol] |= LEFT
    walls[np.abs(points[:, 0] - W) <= tol] |= RIGHT
    walls[np.abs(points[:, 1]) <= tol] |= BOTTOM
    walls[np.abs(points[:, 1] - H) <= tol] |= TOP
    is_wall = {"left": True, "right": True, "bottom": True, "top": scene.cell == "closed"}
    shared = walls[edges[:, 0]] & walls[edges[:, 1]]
    base = np.full(len(edges), np.inf)
    interior = np.ones(len(edges), dtype=bool)
    for name, bit in _WALL_BITS.items():
        on = (shared & bit) != 0
        if not is_wall[name]:
            continue
        interior &= ~on
        mu_w = scene.wall_friction(name)
        if mu_w is not None and on.any():
            base[on] = mu_w * _pressure_integral(scene, points[edges[on, 0]], points[edges[on, 1]])
    pa, pb = points[edges[interior, 0]], points[edges[interior, 1]]
    base[interior] = scene.segment_strength(pa, pb)
    del pa, pb
    indptr, indices, edge_of = _csr(n, edges, np.isfinite(base))
    sources = np.array([_nearest(points, start)], dtype=np.int64)
    if end is not None:
        targets = np.array([_nearest(points, end)], dtype=np.int64)
    else:
        targets = np.nonzero(walls & TOP)[0].astype(np.int64)
    seed_val = int(seed) if np.ndim(seed) == 0 else tuple(int(v) for v in seed)
    return Mesh(points, edges, base, indptr, indices, edge_of, base[edge_of], sources, targets, walls,
                scene.name, seed_val, float(scale))


def _a_inside(scene, a_vals, y, z):
    """Lattice constant of the material at (y, z), the point moved a hair inside the cell
    (so that a point on a wall gets the material next to it)."""
    W, H = scene.width, scene.height
    return a_vals[scene.material_index(np.clip(y, 1e-9, W - 1e-9), np.clip(z, 1e-9, H - 1e-9))]


def _distance_to(points, special):
    """Distance (mm) of each point (n x 2) to the nearest of the ``special`` points."""
    return np.min(np.hypot(points[:, None, 0] - special[None, :, 0], points[:, None, 1] - special[None, :, 1]),
                  axis=1)


def _delaunay(points, name):
    """Triangles (T x 3, int64) of the Delaunay triangulation of the points: Shewchuk's
    Triangle (about 10x faster; the same triangles for points in general position), else
    scipy's Qhull."""
    try:
        import triangle

        r = triangle.triangulate({"vertices": points}, "Qz")
        if len(r["vertices"]) == len(points) and "triangles" in r:
            return np.asarray(r["triangles"], dtype=np.int64)
    except ImportError:
        pass
    tri = Delaunay(points)
    if len(getattr(tri, "coplanar", ())) > 0:
        raise RuntimeError(f"Delaunay triangulation of scene {name!r} dropped "
                           f"{len(tri.coplanar)} coincident nodes; try another seed")
    return tri.simplices.astype(np.int64)


def _morton_order(points, h):
    """Order of the points along a Z-order (Morton) curve of cells of size ~h, so that
    nodes close in space are close in memory."""
    q = np.floor((points - points.min(axis=0)) / h).astype(np.uint64)
    q = np.minimum(q, np.uint64(2**21 - 1))

    def spread(x):
        x = x & np.uint64(0x1FFFFF)
        x = (x | (x << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
        x = (x | (x << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
        x = (x | (x << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
        x = (x | (x << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
        x = (x | (x << np.uint64(2))) & np.uint64(0x1249249249249249)
        return x

    code = spread(q[:, 0]) | (spread(q[:, 1]) << np.uint64(1))
    return np.argsort(code, kind="stable")


def _nearest(points, p):
    d = np.hypot(points[:, 0] - p[0], points[:, 1] - p[1])
    return int(np.argmin(d))


def _pressure_integral(scene, a, b, gauss=5):
    """Integral of p along segments a -> b (Gauss-Legendre), pressure units * mm."""
    xg, wg = np.polynomial.legendre.leggauss(gauss)
    xg = 0.5 * (xg + 1)
    wg = 0.5 * wg
    d = b - a
    L = np.hypot(d[:, 0], d[:, 1])
    tot = np.zeros(len(a))
    for x, w in zip(xg, wg):
        q = a + x * d
        tot += w * scene.pressure_at(q[:, 0], q[:, 1])
    return tot * L


def _csr(n, edges, use):
    """Symmetric CSR adjacency of the bonds ``edges[use]``; returns indptr, indices and
    edge_of (the bond of each entry), all int32 (4 bytes a node less than int64 in the
    kernel's working set)."""
    eid = np.nonzero(use)[0].astype(np.int32)
    u = edges[eid, 0]
    v = edges[eid, 1]
    src = np.concatenate([u, v])
    dst = np.concatenate([v, u])
    ed = np.concatenate([eid, eid])
    order = np.argsort(src, kind="stable")
    counts = np.bincount(src, minlength=n)
    if 2 * len(eid) >= 2**31:
        raise ValueError(f"mesh too large for int32 adjacency ({2 * len(eid)} entries)")
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(counts, out=indptr[1:])
    return indptr, dst[order].astype(np.int32), ed[order].astype(np.int32)
