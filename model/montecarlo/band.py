"""The weakest band of one realization: the chain of bonds from a source to a target
of least total strength sum(base_strength * R) (paper eq. (MCforce)).

The shortest-path kernel (an exact bucket search with a multi-target early stop;
zero-weight bonds allowed) is in :mod:`model.montecarlo._band_kernels`.  The random
numbers of realization i of an ensemble seeded with ``seed`` come from a counter-based
generator keyed by :func:`realization_key` (seed, i), so a realization can be redone
anywhere, in any order: :func:`realization_R` gives its R array.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.montecarlo import _band_kernels as K

__all__ = ["BucketParameters", "Band", "weakest_band", "realization_key", "realization_keys", "realization_R", "bucket_parameters",
           "BandUnreachableError"]


class BandUnreachableError(ValueError):
    """No chain of bonds joins the band's start to any of its targets."""


@dataclass(frozen=True)
class Band:
    """A weakest band.

    Attributes
    ----------
    nodes : numpy.ndarray, int
        Mesh nodes from the source to the target.
    path : numpy.ndarray, (N, 2) float
        Their positions (y, z), mm.
    strength : float
        Total strength sum(base_strength * R) along the band (pressure units * mm).
    """

    nodes: np.ndarray
    path: np.ndarray
    strength: float

    @property
    def target(self) -> int:
        return int(self.nodes[-1])

    @property
    def length(self) -> float:
        """Length of the band, mm."""
        d = np.diff(self.path, axis=0)
        return float(np.hypot(d[:, 0], d[:, 1]).sum())


def realization_key(seed, i) -> np.uint64:
    """The 64-bit key of realization ``i`` of an ensemble seeded with ``seed``
    (from ``numpy.random.SeedSequence([seed, i])``)."""
    return np.uint64(np.random.SeedSequence([int(seed), int(i)]).generate_state(1, np.uint64)[0])


def realization_keys(seed, indices) -> np.ndarray:
    """Keys of several realizations (uint64 array)."""
    return np.array([realization_key(seed, i) for i in indices], dtype=np.uint64)


def realization_R(mesh, seed, i) -> np.ndarray:
    """The R numbers (one per bond, uniform in (0, 1)) that realization ``i`` of an
    ensemble seeded with ``seed`` uses on ``mesh``."""
    return K.hashed_uniforms(realization_key(seed, i), mesh.n_edges)


@dataclass(frozen=True)
class BucketParameters:
    """The kernel's bucket queue (:func:`bucket_parameters`): bucket width ``delta``
    (in bond-strength units) and the number ``nbuckets`` of circular buckets."""

    delta: float
    nbuckets: int


def bucket_parameters(weights, *, max_buckets=1 << 22) -> BucketParameters:
    """Bucket width (``0.4 *`` the mean bond weight) and the number of circular
    buckets (a power of two above max weight / width + 1) for the kernel."""
    w = np.asarray(weights, dtype=float)
    mean = float(w.mean()) if w.size else 0.0
    wmax = float(w.max()) if w.size else 0.0
    delta = 0.4 * mean if mean > 0 else 1.0
    need = wmax / delta + 2.0
    if need > max_buckets - 1:
        delta = wmax / (max_buckets - 2)
        need = wmax / delta + 2.0
    nb = 1 << max(1, int(np.ceil(np.log2(need))))
    return BucketParameters(delta, nb)


def _target_mask(mesh):
    m = np.zeros(mesh.n_nodes, dtype=np.bool_)
    m[mesh.targets] = True
    return m


def weakest_band(mesh, R) -> Band:
    """The band of least strength sum(base_strength * R) from ``mesh.sources`` to any of
    ``mesh.targets``.

    Parameters
    ----------
    mesh : model.montecarlo.mesh.Mesh
    R : array_like, shape (E,)
        One random factor per bond, in [0, 1] (uniform in (0, 1) for the paper's model).

    Returns
    -------
    Band

    Raises
    ------
    ValueError
        If R has the wrong shape or values outside [0, 1].
    BandUnreachableError
        If no target can be reached from the source.
    """
    R = np.ascontiguousarray(R, dtype=float)
    if R.shape != (mesh.n_edges,):
        raise ValueError(f"R must have one number per bond, shape ({mesh.n_edges},), got {R.shape}")
    if not np.all((R >= 0) & (R <= 1)):
        raise ValueError("R must lie in [0, 1] (got values outside, or NaN)")
    n = mesh.n_nodes
    dist = np.empty(n)
    pred = np.empty(n, dtype=np.int32)
    w = np.empty(mesh.n_edges)
    bp = bucket_parameters(mesh.entry_strength * R[mesh.edge_of])
    delta, nb = bp.delta, bp.nbuckets
    bk = np.empty(n, dtype=K.slot_dtype(nb))
    sizes = np.empty(nb, dtype=np.int64)
    src = int(mesh.sources[0])
    cap = K.stack_capacity(n)
    while True:
        stack = np.empty((nb, cap), dtype=np.uint32)
        t = K.bucket_dijkstra(mesh.indptr, mesh.indices, mesh.edge_of, mesh.entry_strength, mesh.base_strength,
                              R, np.uint64(0), False, src, _target_mask(mesh), delta, nb,
                              dist, pred, bk, w, stack, sizes)
        if t != -4:
            break
        cap *= 4
    if t < 0:
        raise BandUnreachableError(
            f"mesh of scene {mesh.scene_name!r}: the band cannot reach its target from node {src} "
            f"at (y, z) = {tuple(np.round(mesh.points[src], 4))} mm (no chain of bonds of finite strength)")
    out = np.empty(n, dtype=np.int32)
    m = K.walk_path(pred, t, out)
    nodes = out[:m].astype(np.int64)
    return Band(nodes=nodes, path=mesh.points[nodes].copy(), strength=float(dist[t]))
