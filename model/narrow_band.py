"""The numerical narrow-band model: the band of least strength of any scene.

A shear band is a curve in the (y, z) cross-section; its strength is the integral of
tau = mu * p along it, and the band that forms is the curve of least strength.
:func:`narrow_band` finds the global minimum of the functional for any scene
numerically:

1. a shortest path on a rectilinear grid of spacing ``resolution`` (grid lines put
   through every interface, split point and band end) with a wide stencil of
   ``stencil`` (all coprime offsets up to that many cells, so directions are
   resolved to a few degrees), the strength of each edge integrated exactly along
   it (``Scene.segment_strength``);
2. a polish of that path as a free polyline: its vertices are moved by a pattern
   search on the exact strength of the polyline (:func:`_polish`), which removes the
   grid's direction and position quantisation (needed for angles such as Snell's law).

All angles are in radians, lengths in mm.  The critical geometries found by bisection
(:func:`critical_thickness`, :func:`critical_distance`) are reported beside the closed
forms of :mod:`model.analytic` (:class:`CriticalResult`); neither replaces the other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from model.analytic import critical_distance_open, critical_thickness_closed
from model.measure import resample_path
from model.scene import Scene, SceneError

__all__ = [
    "NarrowBand",
    "narrow_band",
    "default_resolution",
    "CriticalResult",
    "critical_thickness",
    "critical_distance",
]


# ------------------------------------------------------------- numerical model
@dataclass(frozen=True)
class NarrowBand:
    """The least-strength band of a scene.

    Attributes
    ----------
    path : numpy.ndarray, shape (N, 2)
        Vertices (y, z) in mm from start to end.
    strength : float
        Integral of mu * p along ``path`` (units of p times mm).
    grid_strength : float
        Strength of the grid shortest path before the polish.
    resolution : float
        Grid spacing used, mm.
    stencil : int
    scene : Scene
    """

    path: np.ndarray
    strength: float
    grid_strength: float
    resolution: float
    stencil: int
    scene: Scene = field(repr=False)

    def length_in(self, material):
        """Length of the band (mm) inside ``material`` (name)."""
        idx = self.scene.material_names.index(material)
        a, b = self.path[:-1], self.path[1:]
        seg = np.hypot(*(b - a).T)
        total = 0.0
        n = 16
        for k in range(n):
            t = (k + 0.5) / n
            m = a + t * (b - a)
            inside = self.scene.material_index(m[:, 0], m[:, 1]) == idx
            total += np.sum(seg[inside]) / n
        return float(total)

    @property
    def length(self):
        """Total band length, mm."""
        return float(np.sum(np.hypot(*np.diff(self.path, axis=0).T)))


def _axis_nodes(lo, hi, h, specials):
    n = max(2, int(math.ceil((hi - lo) / h)))
    base = np.linspace(lo, hi, n + 1)
    sp = np.array(sorted({float(s) for s in specials if lo < s < hi}))
    if sp.size:
        keep = np.min(np.abs(base[:, None] - sp[None, :]), axis=1) > 0.3 * (hi - lo) / n
        keep[0] = keep[-1] = True
        base = np.concatenate([base[keep], sp])
    return np.unique(base)


def _stencil(K):
    offs = []
    for di in range(0, K + 1):
        for dj in range(-K, K + 1):
            if di == 0 and dj <= 0:
                continue
            if math.gcd(di, abs(dj)) == 1:
                offs.append((di, dj))
    return offs


def _specials(scene: Scene):
    ys, zs = [], []
    for kind, v in scene.boundary_lines():
        if kind == "h":
            zs.append(v)
        elif kind == "v":
            ys.append(v)
        else:
            ys += [v[0], v[2]]
            zs += [v[1], v[3]]
    start, end = scene.band_ends
    for p in (start, end):
        if p is not None:
            ys.append(p[0])
            zs.append(p[1])
    return ys, zs


def _wall_of(y, z, scene, tol):
    return {
        "left": np.abs(y) <= tol,
        "right": np.abs(y - scene.width) <= tol,
        "bottom": np.abs(z) <= tol,
        "top": np.abs(z - scene.height) <= tol,
    }


def _grid_graph(scene: Scene, h, K):
    ys_sp, zs_sp = _specials(scene)
    ys = _axis_nodes(0.0, scene.width, h, ys_sp)
    zs = _axis_nodes(0.0, scene.height, h, zs_sp)
    ny, nz = ys.size, zs.size
    Y, Z = np.meshgrid(ys, zs)  # [iz, iy]
    pts = np.column_stack([Y.ravel(), Z.ravel()])
    ids = np.arange(ny * nz).reshape(nz, ny)
    ia, ib = [], []
    for di, dj in _stencil(K):
        # di along y, dj along z
        y0, y1 = 0, ny - di
        z0, z1 = max(0, -dj), nz - max(0, dj)
        if y1 <= y0 or z1 <= z0:
            continue
        a = ids[z0:z1, y0:y1]
        b = ids[z0 + dj:z1 + dj, y0 + di:y1 + di]
        ia.append(a.ravel())
        ib.append(b.ravel())
    ia = np.concatenate(ia)
    ib = np.concatenate(ib)
    pa, pb = pts[ia], pts[ib]
    tol = 1e-9 * max(scene.width, scene.height)
    wa, wb = _wall_of(pa[:, 0], pa[:, 1], scene, tol), _wall_of(pb[:, 0], pb[:, 1], scene, tol)
    keep = np.ones(ia.size, dtype=bool)
    interior = np.ones(ia.size, dtype=bool)   # bonds on no wall
    w = np.empty(ia.size)
    free_top = scene.cell == "open"
    for wall in ("left", "right", "bottom", "top"):
        on = wa[wall] & wb[wall]
        interior &= ~on
        mu_w = None if (wall == "top" and free_top) else scene.wall_friction(wall)
        # a band ends where it first reaches a free surface: bonds along it (zero strength
        # at zero pressure) would only let it slide there for free
        if mu_w is None:
            keep &= ~on
        else:
            mid = 0.5 * (pa[on] + pb[on])
            w[on] = mu_w * scene.pressure_at(mid[:, 0], mid[:, 1]) * np.hypot(*(pb[on] - pa[on]).T)
    w[interior] = scene.segment_strength(pa[interior], pb[interior])
    return pts, ia[keep], ib[keep], w[keep], ids, ys, zs


def _endpoints(scene: Scene, pts, ids, ys, zs):
    start, end = scene.band_ends

    def node(p):
        iy = int(np.argmin(np.abs(ys - p[0])))
        iz = int(np.argmin(np.abs(zs - p[1])))
        return int(ids[iz, iy])

    src = node(start)
    if end is None:
        targets = ids[-1, :].ravel()
    else:
        targets = np.array([node(end)])
    return src, targets


def _build_csr(scene, h, K):
    pts, ia, ib, w, ids, ys, zs = _grid_graph(scene, h, K)
    n = len(pts)
    scale = float(np.mean(w)) if w.size and np.mean(w) > 0 else 1.0
    # explicit zero weights (free surface, p = 0) must stay edges: lift them by a tiny amount
    wt = w + 1e-12 * scale
    G = coo_matrix((np.concatenate([wt, wt]), (np.concatenate([ia, ib]), np.concatenate([ib, ia]))),
                   shape=(n, n)).tocsr()
    src, targets = _endpoints(scene, pts, ids, ys, zs)
    return G, pts, src, targets


def _chain(pred, src, t):
    chain = [int(t)]
    while chain[-1] != src:
        chain.append(int(pred[chain[-1]]))
        if chain[-1] < 0:
            raise RuntimeError("broken predecessor chain")
    return chain[::-1]


def _no_band(scene):
    return SceneError(f"scene {scene.name!r}: no band can reach its end from the start "
                      "(every connecting bond lies on a wall without friction)")


def _grid_path(scene: Scene, h, K):
    G, pts, src, targets = _build_csr(scene, h, K)
    dist, pred = dijkstra(G, directed=True, indices=src, return_predecessors=True)
    dt = dist[targets]
    if not np.any(np.isfinite(dt)):
        raise _no_band(scene)
    path = pts[_chain(pred, src, targets[int(np.argmin(dt))])]
    return path, _strength(scene, path)


def _grid_branches(scene: Scene, h, K, node_in_branch):
    """Best grid paths of two branches: paths that visit a node where ``node_in_branch``
    (a function of (y, z) arrays) is true, and paths that visit none.

    The first is min over marked nodes v of d(start, v) + d(v, end set); the second a
    shortest path on the graph without the marked nodes.  A branch without any path
    is left out of the returned list."""
    G, pts, src, targets = _build_csr(scene, h, K)
    mark = np.asarray(node_in_branch(pts[:, 0], pts[:, 1]), dtype=bool)
    mark[src] = False
    d_s, p_s = dijkstra(G, directed=True, indices=src, return_predecessors=True)
    d_t, p_t, near = dijkstra(G, directed=True, indices=targets, return_predecessors=True,
                              min_only=True)
    out = []
    tot = np.where(mark, d_s + d_t, np.inf)
    if np.isfinite(tot).any():
        v = int(np.argmin(tot))
        out.append(pts[_chain(p_s, src, v)[:-1] + _chain(p_t, int(near[v]), v)[::-1]])
    keep = ~mark
    idx = np.nonzero(keep)[0]
    sub = G[keep][:, keep]
    rs = int(np.searchsorted(idx, src))
    rt = np.searchsorted(idx, targets[keep[targets]])
    if rt.size:
        d2, p2 = dijkstra(sub, directed=True, indices=rs, return_predecessors=True)
        if np.isfinite(d2[rt]).any():
            out.append(pts[idx[_chain(p2, rs, rt[int(np.argmin(d2[rt]))])]])
    return out


def _simplify(path, tol):
    """Ramer-Douglas-Peucker: drop vertices closer than ``tol`` (mm) to the chord."""
    keep = np.zeros(len(path), dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(path) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = path[i], path[j]
        ab = b - a
        L = np.hypot(*ab)
        q = path[i + 1:j] - a
        d = np.abs(ab[0] * q[:, 1] - ab[1] * q[:, 0]) / L if L > 0 else np.hypot(q[:, 0], q[:, 1])
        k = int(np.argmax(d))
        if d[k] > tol:
            keep[i + 1 + k] = True
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return path[keep]


_DIRS = np.array([(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)], float)
_DIRS[4:] /= math.sqrt(2.0)


def _polish(scene: Scene, path, *, spacing, free_end, step, simplify=None, min_step=None, max_sweeps=2000):
    """Move the polyline's vertices to lower its exact strength.

    A vectorised pattern search: every other vertex at once tries eight moves of size
    ``step`` and keeps the best improving one (its neighbours fixed); when no vertex
    improves, the step halves, down to ``min_step``.  The strength is only piecewise
    smooth (kinks where the band crosses an interface), which defeats gradient
    methods; the pattern search does not need a gradient.
    """
    P = resample_path(_simplify(path, simplify) if simplify else path, spacing)
    m = len(P)
    W, H = scene.width, scene.height
    # interior vertices stay off every wall that carries no band (and off an open cell's
    # free surface), as the grid keeps off them by leaving out the bonds along them; a
    # wall with a friction may carry the band.  The continuum band may come arbitrarily
    # close to a wall at the same strength, so the margin is tiny (1e-6 of the cell)
    off = 1e-6 * max(W, H)

    def lim(wall):
        mu_w = None if (wall == "top" and scene.cell == "open") else scene.wall_friction(wall)
        return 0.0 if mu_w is not None else off

    y_lo, y_hi = lim("left"), W - lim("right")
    z_lo, z_hi = lim("bottom"), H - lim("top")
    # (a simplified path's chord may run along a wall: move its vertices off first)
    P[1:-1, 0] = np.clip(P[1:-1, 0], y_lo, y_hi)
    P[1:-1, 1] = np.clip(P[1:-1, 1], z_lo, z_hi)
    seg = scene.segment_strength
    min_step = step * 1e-4 if min_step is None else min_step
    sweeps = 0
    while step > min_step and sweeps < max_sweeps:
        sweeps += 1
        moved = False
        for parity in (1, 2):
            k = np.arange(parity, m - 1, 2)
            if k.size:
                prev, cur, nxt = P[k - 1], P[k], P[k + 1]
                base = seg(prev, cur) + seg(cur, nxt)
                cand = cur[:, None, :] + step * _DIRS[None, :, :]
                cand[..., 0] = np.clip(cand[..., 0], y_lo, y_hi)
                cand[..., 1] = np.clip(cand[..., 1], z_lo, z_hi)
                nd = len(_DIRS)
                c2 = cand.reshape(-1, 2)
                vals = (seg(np.repeat(prev, nd, 0), c2) + seg(c2, np.repeat(nxt, nd, 0))).reshape(-1, nd)
                j = np.argmin(vals, axis=1)
                gain = base - vals[np.arange(k.size), j]
                ok = gain > 1e-13 * np.maximum(base, 1e-300)
                if ok.any():
                    P[k[ok]] = cand[np.nonzero(ok)[0], j[ok]]
                    moved = True
        if free_end and m >= 2:
            cur = P[-1]
            cands = np.array([[min(W, cur[0] + step), H], [max(0.0, cur[0] - step), H]])
            vals = seg(np.repeat(P[-2:-1], 2, 0), cands)
            base = seg(P[-2:-1], P[-1:])[0]
            j = int(np.argmin(vals))
            if vals[j] < base - 1e-13 * max(base, 1e-300):
                P[-1] = cands[j]
                moved = True
        if not moved:
            step *= 0.5
    return P


def _strength(scene, path):
    return float(np.sum(scene.segment_strength(path[:-1], path[1:])))


def default_resolution(scene: Scene):
    """Default grid spacing of :func:`narrow_band`: 1/160 of the cell's larger side, mm."""
    return max(scene.width, scene.height) / 160.0


def narrow_band(scene: Scene, resolution=None, *, stencil=8, refine=True) -> NarrowBand:
    """The band of least strength (integral of mu * p) for a scene.

    Parameters
    ----------
    scene : Scene
    resolution : float, optional
        Grid spacing, mm (default :func:`default_resolution`: 0.281 mm for the paper's
        45 mm closed cell, 0.25 mm for its 40 mm open cell).  Halving it costs about 3-4x
        the time (``benchmarks/bench_narrow_band.py``).
    stencil : int
        Largest grid offset of an edge, cells (default 8: directions resolved to
        about 7 degrees before the polish).
    refine : bool
        Polish the grid path as a free polyline (default True).

    Returns
    -------
    NarrowBand

    Raises
    ------
    SceneError
        If no band can connect the start to the end.
    ValueError
        If ``resolution`` or ``stencil`` is not positive.
    MemoryError
        Before building the grid, if it would not fit into memory (naming the
        ``resolution`` that would).
    """
    h = _check_resolution(scene, resolution, stencil)
    path, s_grid = _grid_path(scene, h, int(stencil))
    best, s_best = _refined(scene, path, s_grid, h) if refine else (path, s_grid)
    return NarrowBand(path=best, strength=s_best, grid_strength=s_grid, resolution=h,
                      stencil=int(stencil), scene=scene)


def _refined(scene, path, strength, h):
    """Polish a grid path of strength ``strength`` in three stages (simplified, coarse
    and fine vertices); the best of the path and its polished versions."""
    best, s_best = path, strength
    free_end = scene.cell == "open"
    big = 2 * max(scene.width, scene.height)
    for spacing, simplify in ((big, h), (8 * h, None), (2 * h, None)):
        cand = _polish(scene, best, spacing=spacing, free_end=free_end, simplify=simplify,
                       step=h, min_step=1e-2 * h)
        s = _strength(scene, cand)
        if s < s_best:
            best, s_best = cand, s
    return best, s_best


GRID_BYTES_PER_EDGE = 400
"""Peak bytes per edge of the narrow band's grid graph while it is built (end indices and
points of every edge, the crossings of each edge with the interfaces, the weights and
the sparse matrix)."""


def _check_resolution(scene, resolution, stencil, memory_budget=None):
    h = default_resolution(scene) if resolution is None else float(resolution)
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"resolution must be a positive number of mm, got {resolution!r}")
    if h > min(scene.width, scene.height) / 2:
        raise ValueError(f"resolution {h} mm is coarser than half the cell ({scene.width} x {scene.height} mm)")
    if int(stencil) < 1:
        raise ValueError(f"stencil must be >= 1, got {stencil!r}")
    from model.montecarlo.ensemble import check_grid_memory

    nodes = (math.ceil(scene.width / h) + 1) * (math.ceil(scene.height / h) + 1)
    per_node = GRID_BYTES_PER_EDGE * len(_stencil(int(stencil)))
    check_grid_memory(nodes, f"narrow-band grid {h:g} mm (stencil {int(stencil)}) of scene {scene.name!r}",
                      "resolution", h, per_cell=per_node, memory_budget=memory_budget, unit="nodes")
    return h


def _branch_band(scene, resolution, stencil, node_in_branch):
    """The least-strength band found by solving and polishing both branches separately
    (see :func:`_grid_branches`), so that which branch wins is decided by the polished,
    not the grid, strengths."""
    h = _check_resolution(scene, resolution, stencil)
    cands = [(p, _strength(scene, p)) for p in _grid_branches(scene, h, int(stencil), node_in_branch)]
    if not cands:
        raise _no_band(scene)
    polished = [_refined(scene, p, s, h) for p, s in cands]
    path, s = min(polished, key=lambda ps: ps[1])
    return NarrowBand(path=path, strength=s, grid_strength=min(s for _, s in cands),
                      resolution=h, stencil=int(stencil), scene=scene)


# ------------------------------------------------------- critical geometries
@dataclass(frozen=True)
class CriticalResult:
    """A critical interface position found by bisection, beside the closed form.

    Attributes
    ----------
    value : float or None
        Numerical critical position, mm (midpoint of the final bracket); None when there
        is no switch (``switch`` False).
    bracket : tuple of float
        Final bracket (lo, hi), mm: at ``lo`` and ``hi`` the band takes different branches
        (without a switch: the last bracket of the bisection, for the record).
    closed_form : float or None
        The paper's formula for this geometry (uniform pressure closed cell, or the
        open-cell straight-segment estimate), mm; None where no formula applies.
    closed_form_name : str
    evaluations : int
        Narrow-band solutions computed.
    switch : bool
        Whether the band jumps between two branches inside the range: the bands at the
        two ends of the final bracket lie more than max(0.5 mm, 10 tol) apart (Hausdorff
        distance).  A band that changes continuously (equal frictions, where the "escape"
        is only the band's own arch crossing the interface) or a bracket stuck at an end
        of the range is no switch.
    jump : float
        Hausdorff distance between the bands at the two ends of the final bracket, mm
        (NaN when the bracket touches an end of the range).
    reason : str
        Why there is no switch ("" when there is one).
    """

    value: float | None
    bracket: tuple
    closed_form: float | None
    closed_form_name: str
    evaluations: int
    switch: bool = True
    jump: float = float("nan")
    reason: str = ""


def _two_materials(scene):
    if len(scene.materials) != 2:
        raise SceneError(f"scene {scene.name!r}: need exactly two materials, found {len(scene.materials)}")
    lo, hi = sorted(scene.materials, key=lambda m: m.mu)
    return lo, hi


def _one_interface(scene, tol, cell, key, fn, what):
    """Check that ``scene`` is a ``cell`` cell whose first layer is {material, key}; return
    its dict and layer list (to vary the interface in)."""
    if scene.cell != cell:
        raise SceneError(f"scene {scene.name!r}: {fn} needs {'an' if cell == 'open' else 'a'} {cell} cell")
    _check_tol(tol)
    d = scene.to_dict()
    layers = d["layers"]
    if not layers or key not in layers[0] or len(layers[0]) != 2:
        raise SceneError(f"scene {scene.name!r}: {fn} needs 'layers[0]' = {{material, {key}}} ({what})")
    return d, layers


def _check_tol(tol):
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a positive number of mm, got {tol!r}")


def _hausdorff(p, q, spacing):
    a, b = resample_path(p, spacing), resample_path(q, spacing)
    d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def _critical(predicate, bands, lo, hi, tol, cf, cf_name, what):
    """Bisect ``predicate`` on [lo, hi] (``bands`` collects the band of each evaluated
    position) and decide whether the final bracket holds a switch: both its ends evaluated
    and their bands more than max(0.5 mm, 10 tol) apart."""
    value, br, n = _bisect(predicate, lo, hi, tol)
    if br[0] == lo or br[1] == hi:
        end = "lowest" if br[0] == lo else "highest"
        return CriticalResult(value=None, bracket=br, closed_form=cf, closed_form_name=cf_name, evaluations=n,
                              switch=False, reason=f"the band takes one branch for every {what} from the "
                              f"{end} end of the range on (no switch farther than {tol} mm from it)")
    jump = _hausdorff(bands[br[0]].path, bands[br[1]].path, 0.25 * tol + 0.05)
    thr = max(0.5, 10 * tol)
    if jump <= thr:
        return CriticalResult(value=None, bracket=br, closed_form=cf, closed_form_name=cf_name, evaluations=n,
                              switch=False, jump=jump,
                              reason=f"the band changes continuously across {br[0]:.3g}-{br[1]:.3g} mm (bands "
                              f"{jump:.3g} mm apart, a switch needs more than {thr:.3g} mm)")
    return CriticalResult(value=value, bracket=br, closed_form=cf, closed_form_name=cf_name, evaluations=n,
                          switch=True, jump=jump)


def _bisect(predicate, lo, hi, tol, max_iter=60):
    """Bisection on a boolean switch; ``predicate`` is taken as true at ``lo`` and false
    at ``hi`` (they are the geometry's limiting cases, not evaluated)."""
    n = 0
    while hi - lo > tol and n < max_iter:
        mid = 0.5 * (lo + hi)
        n += 1
        if predicate(mid):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi), (lo, hi), n


def critical_thickness(scene: Scene, *, tol=0.05, resolution=None, stencil=8):
    """Closed cell with one horizontal interface: the interface height at which the band
    switches between escaping the lower layer and staying in it, by bisection.

    The band counts as escaped when more than a tenth of the cell width of it runs in
    the upper material.  Both branches (through the upper material, and avoiding it)
    are solved and polished separately at every step, so the polished strengths, not
    the grid's, decide the switch.

    Parameters
    ----------
    scene : Scene
        A closed cell whose first layer is ``below = h``.
    tol : float
        Bracket width at which to stop, mm.
    resolution, stencil
        Passed to :func:`narrow_band`.

    Returns
    -------
    CriticalResult
        ``switch`` False and ``value`` None (with the ``reason``) when the band does not
        jump between branches: it escapes for every thickness, never escapes, or changes
        continuously (equal frictions).  ``closed_form`` is the uniform-pressure formula
        for uniform-pressure scenes, None otherwise.
    """
    d, layers = _one_interface(scene, tol, "closed", "below", "critical_thickness", "one horizontal interface")
    low_name = layers[0]["material"]
    upper = [L["material"] for L in layers[1:]]
    lo_m, hi_m = _two_materials(scene)
    up_name = upper[0] if upper else hi_m.name

    bands = {}

    def escaped(h):
        layers[0]["below"] = float(h)
        s = Scene.from_dict({**d, "layers": layers})
        band = bands[h] = _branch_band(s, resolution, stencil, lambda y, z: z >= h)
        return band.length_in(up_name) > 0.1 * s.width

    # h = 0 (no lower layer) counts as escaped, h = H (no upper layer) as staying
    uniform = scene.pressure == "uniform"
    cf = critical_thickness_closed(scene.width, lo_m.mu, hi_m.mu) if (low_name == hi_m.name and uniform) else None
    return _critical(escaped, bands, 0.0, scene.height, tol, cf,
                     "W/2 sqrt((mu_h-mu_l)/(mu_h+mu_l)) (uniform p)", "thickness")


def critical_distance(scene: Scene, *, tol=0.05, resolution=None, stencil=8):
    """Open cell with one vertical interface beyond the split: the distance from the split
    line at which the band switches between staying vertical (in the split-side
    material) and bending into the other, by bisection.

    The band counts as bent when more than a tenth of the filling height of it runs in
    the material beyond the interface (a bent band runs up the interface's
    low-friction side to the surface).  Both branches are solved and polished
    separately at every step, so the polished strengths decide the switch.

    Returns
    -------
    CriticalResult
        Beside the paper's straight-segment estimate ``critical_distance_open`` where its
        assumption holds (free surface, pressure linear in depth the same at every y:
        ``equilibrated``, or ``hydrostatic`` with equal densities; otherwise
        ``closed_form`` is None);
        ``switch`` False and ``value`` None (with the ``reason``) when there is no jump
        between the branches.
    """
    d, layers = _one_interface(scene, tol, "open", "left_of", "critical_distance",
                               "one vertical interface right of the split")
    lo_m, hi_m = _two_materials(scene)
    split = scene.split
    other = lo_m.name if layers[0]["material"] == hi_m.name else hi_m.name

    bands = {}

    def bent(dist):
        layers[0]["left_of"] = float(split + dist)
        s = Scene.from_dict({**d, "layers": layers})
        band = bands[dist] = _branch_band(s, resolution, stencil, lambda y, z: y >= split + dist)
        return band.length_in(other) > 0.1 * s.height

    # distance 0 (interface at the split) counts as bent, the far wall as vertical
    # the estimate assumes one pressure, zero at the top and linear with depth
    depth_linear = (scene.pressure == "equilibrated" or (scene.pressure == "hydrostatic"
                    and len(set(scene.density_values)) == 1)) and not scene.janssen and scene.load == 0
    cf = (critical_distance_open(scene.height, lo_m.mu, hi_m.mu)
          if layers[0]["material"] == hi_m.name and depth_linear else None)
    return _critical(bent, bands, 0.0, scene.width - split, tol, cf,
                     "H (sqrt(r^2-1) - sqrt(r^2-r)) (straight segments)", "distance")
