"""Slow references for the fluctuating-narrow-band kernels: scipy shortest paths and
pure-numpy rasterization."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra


def scipy_band(mesh, R):
    """(strength, node list) of the weakest band by ``scipy.sparse.csgraph.dijkstra``
    with predecessors, explicit zero weights kept as edges."""
    fin = np.isfinite(mesh.base_strength)
    e = mesh.edges[fin]
    w = mesh.base_strength[fin] * np.asarray(R)[fin]
    n = mesh.n_nodes
    g = sp.csr_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))
    src = int(mesh.sources[0])
    d, pred = dijkstra(g, indices=src, return_predecessors=True)
    t = int(mesh.targets[np.argmin(d[mesh.targets])])
    if not np.isfinite(d[t]):
        return np.inf, []
    path = [t]
    while path[-1] != src:
        path.append(int(pred[path[-1]]))
    return float(d[t]), path[::-1]


def path_weight(mesh, R, nodes):
    """Sum of base_strength * R along consecutive nodes (each pair must be a bond)."""
    key = {(int(a), int(b)): k for k, (a, b) in enumerate(mesh.edges)}
    tot = 0.0
    for a, b in zip(nodes[:-1], nodes[1:]):
        k = key[(min(a, b), max(a, b))]
        tot += mesh.base_strength[k] * R[k]
    return tot


def inside_polygon(py, pz, y, z):
    """Even-odd rule: which points (y, z) are inside the polygon (py, pz)."""
    from matplotlib.path import Path

    verts = np.stack([py, pz], axis=1)
    P = np.stack(np.broadcast_arrays(y, z), axis=-1).reshape(-1, 2)
    return Path(verts).contains_points(P).reshape(np.broadcast(y, z).shape)


def crossed_cells(path, gy, ny, gz, nz, step=None):
    """Cells (j, k) a polyline passes through, by dense sampling."""
    step = step or 0.02 * min(gy, gz)
    out = set()
    for a, b in zip(path[:-1], path[1:]):
        L = np.hypot(*(b - a))
        t = np.linspace(0, 1, int(L / step) + 2)
        q = a + t[:, None] * (b - a)
        k = np.clip((q[:, 0] / gy).astype(int), 0, ny - 1)
        j = np.clip((q[:, 1] / gz).astype(int), 0, nz - 1)
        out.update(zip(j.tolist(), k.tolist()))
    return out
