"""Linking tracers between successive scans with a displacement prediction.

:func:`link` links tracers between successive scans with a displacement prediction
(a first estimate from a vote over candidate displacements,
:func:`granmri.tracers.vote_table`, then the measured displacements of the linked
tracers, pooled over all scan pairs), solving ambiguities with a global assignment
(:func:`scipy.optimize.linear_sum_assignment` on each connected group of
candidates) where staying unlinked has a finite cost, so tracers that enter or
leave the field of view are left unlinked.  It returns a :class:`LinkResult`: the
linked table and a :class:`LinkReport`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from granmri.tracers.predict import predict_table, vote_table

__all__ = ["LinkReport", "LinkResult", "link"]


@dataclass(frozen=True)
class LinkReport:
    """What :func:`link` did between each pair of successive frames.

    Attributes
    ----------
    pairs : pandas.DataFrame
        One row per frame pair: ``frame_a``, ``frame_b``, ``n_a``, ``n_b`` (tracers
        in each), ``linked``, ``rejected`` (tracers of ``frame_a`` with a candidate
        within the search range that stayed unlinked), ``ambiguous`` (tracers in
        candidate groups solved by assignment).
    iterations : int
        Prediction/linking rounds run.
    table : pandas.DataFrame
        The final displacement prediction per unit frame: ``y``, ``z`` (bin
        centres, mm), ``dx`` (mm), ``n`` (links behind it).
    """

    pairs: pd.DataFrame
    iterations: int
    table: pd.DataFrame


@dataclass(frozen=True)
class LinkResult:
    """What :func:`link` returns.

    Attributes
    ----------
    tracks : pandas.DataFrame
        A copy of the tracer table with ``particle`` (int, -1 for tracers linked to
        nothing), ``link_cost`` (squared distance to the prediction of the link that
        reached this tracer, mm^2; NaN for the first of a track) and ``dx_pred`` (the
        prediction used from this tracer to the next frame, mm).
    report : LinkReport
        Links per frame pair, rounds and the final prediction table.
    """

    tracks: pd.DataFrame
    report: LinkReport


def _assign(A, B, pred_dx, search_range, z_weight):
    """Globally optimal one-to-one links A -> B near the predicted positions.

    Returns (ia, ib, cost, n_rejected, n_ambiguous); cost is the squared distance
    (mm^2) between the predicted and the linked position.
    """
    from scipy.optimize import linear_sum_assignment
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    na, nb = len(A), len(B)
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), 0, 0)
    if na == 0 or nb == 0:
        return empty
    w = np.array([1.0, 1.0, z_weight])
    PA = np.column_stack([A[:, 0] + pred_dx, A[:, 1], A[:, 2]]) * w
    tree = cKDTree(B * w)
    sp = tree.sparse_distance_matrix(cKDTree(PA), search_range, output_type="coo_matrix")
    # sp rows: B, cols: A
    ib_all, ia_all, d_all = sp.row, sp.col, sp.data
    # exact zero distances are dropped by the sparse matrix: add them back
    d0, j0 = tree.query(PA, distance_upper_bound=1e-12)
    z0 = np.isfinite(d0)
    if z0.any():
        ia_all = np.r_[ia_all, np.nonzero(z0)[0]]
        ib_all = np.r_[ib_all, j0[z0]]
        d_all = np.r_[d_all, np.zeros(int(z0.sum()))]
        key = ia_all * nb + ib_all
        _, first = np.unique(key, return_index=True)
        ia_all, ib_all, d_all = ia_all[first], ib_all[first], d_all[first]
    if ia_all.size == 0:
        return empty
    cost_all = d_all ** 2
    has_cand = np.zeros(na, dtype=bool)
    has_cand[ia_all] = True
    # components of the candidate graph (nodes: A then B)
    g = coo_matrix((np.ones(ia_all.size), (ia_all, na + ib_all)), shape=(na + nb, na + nb))
    ncomp, lab = connected_components(g, directed=False)
    comp = lab[ia_all]
    deg_a = np.bincount(ia_all, minlength=na)
    deg_b = np.bincount(ib_all, minlength=nb)
    simple = (deg_a[ia_all] == 1) & (deg_b[ib_all] == 1)
    out_a = [ia_all[simple]]
    out_b = [ib_all[simple]]
    out_c = [cost_all[simple]]
    miss = 0.5 * search_range ** 2  # cost of leaving one tracer unlinked (two per link)
    rest = ~simple
    n_amb = 0
    if rest.any():
        ia_r, ib_r, c_r, comp_r = ia_all[rest], ib_all[rest], cost_all[rest], comp[rest]
        order = np.argsort(comp_r, kind="stable")
        ia_r, ib_r, c_r, comp_r = ia_r[order], ib_r[order], c_r[order], comp_r[order]
        starts = np.r_[0, np.nonzero(np.diff(comp_r))[0] + 1]
        ends = np.r_[starts[1:], comp_r.size]
        big = 1e6 * search_range ** 2 + 1.0
        for s, e in zip(starts, ends):
            ua, inv_a = np.unique(ia_r[s:e], return_inverse=True)
            ub, inv_b = np.unique(ib_r[s:e], return_inverse=True)
            n, m = ua.size, ub.size
            n_amb += n
            Cm = np.full((n + m, m + n), big)
            Cm[inv_a, inv_b] = c_r[s:e]
            Cm[np.arange(n), m + np.arange(n)] = miss
            Cm[n + np.arange(m), np.arange(m)] = miss
            Cm[n:, m:] = 0.0
            rr, cc = linear_sum_assignment(Cm)
            real = (rr < n) & (cc < m)
            rr, cc = rr[real], cc[real]
            ok = Cm[rr, cc] < big
            out_a.append(ua[rr[ok]])
            out_b.append(ub[cc[ok]])
            out_c.append(Cm[rr[ok], cc[ok]])
    ia = np.concatenate(out_a)
    ib = np.concatenate(out_b)
    cost = np.concatenate(out_c)
    linked = np.zeros(na, dtype=bool)
    linked[ia] = True
    rejected = int((has_cand & ~linked).sum())
    return ia, ib, cost, rejected, n_amb


def _link_samples(res, pos):
    """(y, z) midpoints and x-displacements per unit frame of the links of one
    linking round (the ``run`` results of :func:`link`)."""
    ly, lz, ldx = [], [], []
    for fa, fb, a, b, ia, ib, *_ in res:
        ly.append(0.5 * (pos[a[ia], 1] + pos[b[ib], 1]))
        lz.append(0.5 * (pos[a[ia], 2] + pos[b[ib], 2]))
        ldx.append((pos[b[ib], 0] - pos[a[ia], 0]) / float(fb - fa))
    return tuple(np.concatenate(v) if v else np.zeros(0) for v in (ly, lz, ldx))


def link(
    tracers,
    *,
    predict="auto",
    search_range=0.7,
    step=None,
    iterations=3,
    dx_range=None,
    z_weight=0.5,
    bin_y=0.5,
    bin_z=1.6,
    vote_radius=(0.3, 0.5),
    neighbours=12,
):
    """Link tracers between successive frames (scans) with a displacement prediction.

    A tracer of the moving part jumps about one slider step (2.5 mm, 16 px) between
    scans while its neighbours sit about 2 mm away, so nearest-neighbour linking
    fails.  Each tracer is searched for within ``search_range`` of its *predicted*
    position ``(x + dx(y, z) * dframe, y, z)``; the links of each connected group of
    candidates are chosen together by a minimum-cost assignment in which leaving a
    tracer unlinked costs ``search_range**2 / 2``, so a tracer with no partner
    (entering or leaving the field of view or the slices) stays unlinked rather than
    taking a stranger's place.  The prediction ``dx(y, z)`` (per unit frame) is

    * ``"auto"``: first the mode, in (y, z) cells, of all candidate displacements
      between tracers close in y and z (a vote), then, for ``iterations - 1``
      further rounds, the median displacement of the ``neighbours`` nearest linked
      tracers in (y, z), pooled over all frame pairs (steady shear: the field is
      the same at every step);
    * a callable ``predict(y, z) -> dx`` (mm per unit frame), used as given;
    * ``None`` or ``0``: no displacement (plain nearest-neighbour assignment).

    Parameters
    ----------
    tracers : pandas.DataFrame
        Columns ``x, y, z`` (mm; x along the shear) and ``frame`` (integer slider
        step of the scan; a gap of 2 means a missing scan and doubles the
        prediction).  Without ``z`` the linking is 2-D.
    predict : "auto", callable or None
        The displacement prediction (see above).
    search_range : float
        Largest distance between the predicted and the linked position, mm
        (z differences count ``z_weight`` times).  Default 0.7 mm: above the
        location, jitter and prediction errors, below the tracer spacing (2 mm).
    step : float, optional
        Slider displacement per frame, mm; sets the vote's displacement range
        (``dx_range`` default ``(-0.3 step, 1.3 step)``).  Without it the range is
        ``(-1, 5)`` mm.
    iterations : int
        Prediction and linking rounds for ``predict="auto"`` (>= 1).
    dx_range : (float, float), optional
        Displacements per frame considered by the vote, mm.
    z_weight : float
        Weight of z differences in the distance (heights are less precise).
    bin_y, bin_z : float
        Cell sizes of the vote and of the reported table, mm.
    vote_radius : (float, float)
        Largest |dy|, |dz| of a vote pair, mm.
    neighbours : int
        Linked neighbours behind each refined prediction.

    Returns
    -------
    LinkResult
        ``tracks``: a copy of ``tracers`` with ``particle`` (int, -1 for tracers
        linked to nothing), ``link_cost`` (squared distance to the prediction of the
        link that reached this tracer, mm^2; NaN for the first of a track) and
        ``dx_pred`` (the prediction used from this tracer to the next frame, mm);
        ``report``: a :class:`LinkReport`.
    """
    df = tracers.copy()
    need = ["x", "y", "frame"]
    for c in need:
        if c not in df.columns:
            raise ValueError(f"link: tracers table needs column {c!r} (have {list(df.columns)})")
    if search_range is None or not np.isfinite(search_range) or search_range <= 0:
        raise ValueError(f"link: search_range must be a positive distance in mm, got {search_range!r}")
    if step is not None and (not np.isfinite(step) or step == 0):
        raise ValueError(f"link: step must be a non-zero slider displacement in mm, got {step!r}")
    if "z" not in df.columns:
        df["z"] = 0.0
    df = df.reset_index(drop=True)
    frames = np.unique(df["frame"].to_numpy())
    pos = df[["x", "y", "z"]].to_numpy(float)
    fr = df["frame"].to_numpy()
    idx_of = {f: np.nonzero(fr == f)[0] for f in frames}
    pair_list = list(zip(frames[:-1], frames[1:]))
    if dx_range is None:
        dx_range = (-0.3 * abs(step), 1.3 * abs(step)) if step else (-1.0, 5.0)
        if step is not None and step < 0:
            dx_range = (-1.3 * abs(step), 0.3 * abs(step))
    yz_range = ((pos[:, 1].min(), pos[:, 1].max()), (pos[:, 2].min(), pos[:, 2].max())) if len(df) else ((0, 1), (0, 1))

    def run(pred_fn):
        res = []
        for fa, fb in pair_list:
            a, b = idx_of[fa], idx_of[fb]
            dframe = float(fb - fa)
            pdx = pred_fn(fa, a) * dframe
            ia, ib, cost, rej, amb = _assign(pos[a], pos[b], pdx, search_range, z_weight)
            res.append((fa, fb, a, b, ia, ib, cost, rej, amb, pdx))
        return res

    n_iter = 1
    if callable(predict):
        res = run(lambda f, a: np.asarray(predict(pos[a, 1], pos[a, 2]), float).reshape(-1) * np.ones(a.size))
    elif predict is None or (np.isscalar(predict) and predict == 0):
        res = run(lambda f, a: np.zeros(a.size))
    elif predict == "auto":
        votes = {}
        for fa, fb in pair_list:
            a, b = idx_of[fa], idx_of[fb]
            votes[fa] = vote_table(pos[a], pos[b], float(fb - fa), dx_range=dx_range, r_y=vote_radius[0],
                                   r_z=vote_radius[1], bin_y=bin_y, bin_z=bin_z, yz_range=yz_range).interpolator()
        res = run(lambda f, a: votes[f](pos[a, 1], pos[a, 2]))
        for _ in range(max(0, int(iterations) - 1)):
            ly, lz, ldx = _link_samples(res, pos)
            if ldx.size < 3:
                break
            ztree = cKDTree(np.column_stack([ly, lz]))
            k = int(min(neighbours, ldx.size))

            def knn(f, a, ztree=ztree, ldx=ldx, k=k):
                _, nn = ztree.query(np.column_stack([pos[a, 1], pos[a, 2]]), k=k)
                nn = np.asarray(nn).reshape(a.size, -1)
                return np.median(ldx[nn], axis=1)

            res = run(knn)
            n_iter += 1
    else:
        raise ValueError(f"link: predict must be 'auto', a callable (y, z) -> dx or None, got {predict!r}")

    particle = np.full(len(df), -1, dtype=np.int64)
    cost_in = np.full(len(df), np.nan)
    dx_pred = np.full(len(df), np.nan)
    nxt = np.full(len(df), -1, dtype=np.int64)
    rows = []
    for fa, fb, a, b, ia, ib, cost, rej, amb, pdx in res:
        nxt[a[ia]] = b[ib]
        cost_in[b[ib]] = cost
        dx_pred[a] = pdx
        rows.append(dict(frame_a=int(fa), frame_b=int(fb), n_a=int(a.size), n_b=int(b.size),
                         linked=int(ia.size), rejected=int(rej), ambiguous=int(amb)))
    # tracks: follow next pointers from every tracer that no one links to
    has_prev = np.zeros(len(df), dtype=bool)
    has_prev[nxt[nxt >= 0]] = True
    pid = 0
    for f in frames:
        for i in idx_of[f]:
            if has_prev[i] or nxt[i] < 0:
                continue
            j = i
            while j >= 0:
                particle[j] = pid
                j = nxt[j]
            pid += 1
    df["particle"] = particle
    df["link_cost"] = cost_in
    df["dx_pred"] = dx_pred
    ly, lz, ldx = _link_samples(res, pos)
    pt = predict_table(ldx, ly, lz, bin_y=bin_y, bin_z=bin_z, yz_range=yz_range)
    Y, Z = np.meshgrid(pt.y, pt.z)
    table = pd.DataFrame({"y": Y.ravel(), "z": Z.ravel(), "dx": pt.dx.ravel(), "n": pt.n.ravel()})
    pairs = pd.DataFrame(rows, columns=["frame_a", "frame_b", "n_a", "n_b", "linked", "rejected", "ambiguous"])
    return LinkResult(tracks=df, report=LinkReport(pairs=pairs, iterations=n_iter, table=table))


