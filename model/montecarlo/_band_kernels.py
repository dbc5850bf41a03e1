"""Numba kernels of the weakest band: an exact bucket shortest-path search (Dial's
circular buckets as LIFO stacks with lazy deletion, label-correcting inside a bucket,
multi-target early stop, bond weights of the realization computed in one sequential
pass first, software prefetch of the next nodes, flat unsigned indexing of the stacks
and the adjacency so that no index needs a negative-index check, int32 CSR offsets and
int16 bucket slots to keep the randomly accessed working set small), the counter-based
random numbers R of a realization, and the batch kernel that runs many realizations in
parallel (nogil, one work set per thread) and rasterizes each band.  Plain arrays and
scalars only; tested against ``scipy.sparse.csgraph.dijkstra`` and pure-numpy
rasterization in tests/model; benchmarks/bench_band.py times the search against scipy.

On the paper-resolution meshes this search was measured as fast as or faster than
binary, 4-ary, lazy and radix heaps, doubly linked buckets, bidirectional search,
branch-free relaxation, two-phase (bit-mask) relaxation, batched prefetching, packed,
interleaved or delta-coded adjacency and column or distance node orders (one-off
experiments; their figures are in the closing notes of the simulator's issue).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53


@njit(cache=True, inline="always")
def u01(key, e):
    """Uniform number in (0, 1) for bond ``e`` of the realization with ``key``
    (SplitMix64 stream position e+1 from key)."""
    z = key + (np.uint64(e) + np.uint64(1)) * _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return (np.float64(z >> _S11) + 0.5) * _INV53


@njit(cache=True)
def hashed_uniforms(key, n):
    """The n numbers u01(key, 0..n-1)."""
    out = np.empty(n)
    for e in range(n):
        out[e] = u01(key, e)
    return out


@intrinsic
def _prefetch(typingctx, arr, idx):
    """Hint the processor to fetch ``arr.ravel()[idx]`` into the cache (no effect on
    results)."""
    if not isinstance(arr, types.Array):
        return None
    sig = types.void(arr, idx)

    def codegen(context, builder, signature, args):
        aryty, idxty = signature.args
        ary = context.make_array(aryty)(context, builder, args[0])
        i = context.cast(builder, args[1], idxty, types.intp)
        i8p = ir.IntType(8).as_pointer()
        ptr = builder.bitcast(builder.gep(ary.data, [i]), i8p)
        mod = builder.module
        fnty = ir.FunctionType(ir.VoidType(), [i8p, ir.IntType(32), ir.IntType(32), ir.IntType(32)])
        try:
            fn = mod.get_global("llvm.prefetch.p0")
        except KeyError:
            fn = ir.Function(mod, fnty, name="llvm.prefetch.p0")
        i32 = ir.IntType(32)
        builder.call(fn, [ptr, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True)
def edge_weights(base_e, R, key, use_hash, w):
    """Bond weights of one realization into ``w``: ``base_e[e] * R[e]`` (``use_hash``
    False) or ``base_e[e] * u01(key, e)``."""
    if use_hash:
        for e in range(w.shape[0]):
            w[e] = base_e[e] * u01(key, e)
    else:
        for e in range(w.shape[0]):
            w[e] = base_e[e] * R[e]


@njit(cache=True)
def _stack_search(indptr, indices, edge_of, w, source, is_target, delta, nbuckets, dist, pred, bk,
                  stack, sizes, max_scans):
    """Shortest path from ``source`` to the nearest node with ``is_target``: a
    label-correcting bucket search (Dial's circular buckets of width ``delta``, each a
    LIFO stack with lazy deletion, re-scans inside a bucket; exact: every distance is
    final when its bucket is done).

    ``indptr`` (int32), ``indices`` and ``edge_of`` (uint32) are the CSR adjacency, ``w``
    the weight per bond.  Work arrays: dist (float64, n), pred (int32, n), bk (n, int16
    if nbuckets <= 2**15 else int32, see :func:`slot_dtype`: the slot of the circular
    bucket a node is queued in, -1 none, -3 target; a slot names one bucket, because
    every queued node lies in the nbuckets buckets from the current one on), stack
    (uint32, (nbuckets, cap)), sizes (int64, nbuckets).
    ``nbuckets`` must be a power of two above max(w)/delta + 1.  Returns the target
    reached, -1 if none is reachable, -2 if more than ``max_scans`` node scans were
    needed (weights far below ``delta``), or -4 if a bucket held more than cap entries.
    """
    n = dist.shape[0]
    for v in range(n):
        dist[v] = np.inf
        bk[v] = -3 if is_target[v] else -1
    dist[source] = 0.0
    pred[source] = -1
    if is_target[source]:
        return source
    cap = stack.shape[1]
    flat = stack.reshape(-1)    # flat, unsigned indexing: no negative-index wraparound in the loops
    ucap = np.uint64(cap)
    uptr = indptr.view(np.uint32)
    for b in range(nbuckets):
        sizes[b] = 0
    inv = 1.0 / delta
    mask = nbuckets - 1
    flat[0] = np.uint32(source)
    sizes[0] = 1
    bk[source] = 0
    maxb = 0         # the highest bucket ever filled
    cur = 0
    best = np.inf
    bt = -1
    scans = 0
    while cur <= maxb:
        if cur >= 2147483647:
            return -2
        slot = cur & mask
        row = np.uint64(slot) * ucap
        while sizes[slot] > 0:
            k0 = sizes[slot] - 1
            u = flat[row + np.uint64(k0)]
            sizes[slot] = k0
            if k0 >= 1:      # the next entries are (usually) the next nodes to scan
                n1 = flat[row + np.uint64(k0 - 1)]
                j1 = indptr[n1]
                _prefetch(indices, j1)
                _prefetch(edge_of, j1)
                if k0 >= 2:
                    n2 = flat[row + np.uint64(k0 - 2)]
                    _prefetch(indptr, n2)
                    _prefetch(dist, n2)
                    _prefetch(bk, n2)
            if bk[u] != slot:
                continue     # stale: the node moved to a lower bucket, or was scanned
            bk[u] = -1
            scans += 1
            if scans > max_scans:
                return -2
            du = dist[u]
            for j in range(uptr[u], uptr[u + 1]):
                v = indices[j]
                nd = du + w[edge_of[j]]
                if nd < dist[v]:
                    dist[v] = nd
                    pred[v] = u
                    b = bk[v]
                    if b == -3:
                        if nd < best:
                            best = nd
                            bt = v
                        continue   # a target is never expanded
                    nb_ = int(nd * inv)
                    s = nb_ & mask
                    if s != b:
                        maxb = max(maxb, nb_)
                        bk[v] = s
                        k = sizes[s]
                        if k == cap:
                            return -4
                        flat[np.uint64(s) * ucap + np.uint64(k)] = v
                        sizes[s] = k + 1
        if best < (cur + 1) * delta:
            return bt
        cur += 1
    return bt


@njit(cache=True)
def bucket_dijkstra(indptr, indices, edge_of, wbase, base_e, R, key, use_hash, source, is_target,
                    delta, nbuckets, dist, pred, bk, w, stack, sizes):
    """Shortest path from ``source`` to the nearest node with ``is_target``.

    Computes the bond weights ``base_e * R`` (or ``base_e * u01(key, e)`` if
    ``use_hash``) into ``w`` (float64, one per bond) and runs :func:`_stack_search`
    (fastest on these meshes); if it needs more than 3 n + 1000 node scans (a weight
    distribution with very many weights far below the bucket width) it falls back to
    :func:`_two_level` (every node scanned once; per-entry base strengths ``wbase``).
    ``indptr``, ``indices``, ``edge_of``: the CSR adjacency (int32); ``base_e`` the base
    strength per bond; work arrays dist (float64, n), pred (int32, n), bk (n, of
    :func:`slot_dtype` (nbuckets) or int32), stack (uint32, (nbuckets, cap)), sizes
    (int64, nbuckets).  Returns the target reached, -1 if none is reachable, or -4 if
    ``stack`` is too small (enlarge cap and call again).
    """
    n = dist.shape[0]
    if w.shape[0] != base_e.shape[0] or (not use_hash and R.shape[0] != base_e.shape[0]):
        raise ValueError("bucket_dijkstra: w (and R) must have one entry per bond, like base_e")
    if bk.itemsize == 2 and nbuckets > 32768:
        raise ValueError("bucket_dijkstra: more than 2**15 buckets need an int32 bk array")
    edge_weights(base_e, R, key, use_hash, w)
    t = _stack_search(indptr, indices.view(np.uint32), edge_of.view(np.uint32), w, source, is_target,
                      delta, nbuckets, dist, pred, bk, stack, sizes, 3 * n + 1000)
    if t != -2:
        return t
    m = indices.shape[0]
    return _two_level(indptr, indices, edge_of, wbase, R, key, use_hash, source, is_target,
                      delta, nbuckets, dist, pred, np.empty(n, dtype=np.int32), np.empty(n, dtype=np.int32),
                      bk, np.empty(nbuckets, dtype=np.int32), np.empty(m + 1), np.empty(m + 1, dtype=np.int32))


def slot_dtype(nbuckets):
    """The dtype of the kernel's bucket-slot array ``bk`` for ``nbuckets`` circular
    buckets: int16 up to 2**15 buckets (half the bytes of int32 in the search's working
    set), else int32."""
    return np.dtype(np.int16) if nbuckets <= 32768 else np.dtype(np.int32)


@njit(cache=True)
def stack_capacity(n):
    """First capacity (entries per bucket) of the bucket stacks of a search on ``n``
    nodes: a power of two above 16 sqrt(n) (a bucket holds part of a wavefront; the
    callers double it when a search reports -4)."""
    c = 1024
    while c < 16.0 * np.sqrt(n):
        c *= 2
    return c


@njit(cache=True, inline="always")
def _heap_push(hk, hn, size, key, node):
    """Sift (key, node) up into the binary heap hk/hn holding ``size`` entries; returns
    the new size."""
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= key:
            break
        hk[i] = hk[p]
        hn[i] = hn[p]
        i = p
    hk[i] = key
    hn[i] = node
    return size + 1


@njit(cache=True, inline="always")
def _unlink(v, slot, heads, bnext, bprev):
    """Remove node ``v`` from the doubly linked bucket list ``slot``."""
    pn = bprev[v]
    nn = bnext[v]
    if pn != -1:
        bnext[pn] = nn
    else:
        heads[slot] = nn
    if nn != -1:
        bprev[nn] = pn


@njit(cache=True)
def _two_level(indptr, indices, edge_of, wbase, R, key, use_hash, source, is_target,
               delta, nbuckets, dist, pred, bnext, bprev, bslot, heads, hk, hn):
    """Shortest path from ``source`` to the nearest node with ``is_target``: Dijkstra
    with a two-level queue (Dial's circular buckets of width ``delta`` as doubly linked
    lists; the current bucket is emptied into a lazy binary heap, so every node is
    scanned once, in exact distance order, whatever the spread of the weights).

    Bond weight per CSR entry j: ``wbase[j] * R[edge_of[j]]`` (``use_hash`` False) or
    ``wbase[j] * u01(key, edge_of[j])``.  ``nbuckets`` must be a power of two above
    max weight / delta + 1.  Work arrays of length n: dist (float64), pred, bnext,
    bprev, bslot (int32); heads (int32, nbuckets); heap hk (float64), hn (int32) of
    length at least the number of CSR entries + 1.  Targets are never expanded.
    Returns the target reached, or -1.
    """
    n = dist.shape[0]
    for v in range(n):
        dist[v] = np.inf
        pred[v] = -1
        bslot[v] = -1        # -1: in no bucket, >= 0: bucket slot, -2: in the heap, -3: done
    for b in range(nbuckets):
        heads[b] = -1
    dist[source] = 0.0
    if is_target[source]:
        return source
    inv = 1.0 / delta
    mask = nbuckets - 1
    heads[0] = source
    bnext[source] = -1
    bprev[source] = -1
    bslot[source] = 0
    count = 1
    cur = 0
    best = np.inf
    bt = -1
    while count > 0:
        slot = cur & mask
        # move the bucket into the heap
        size = 0
        u = heads[slot]
        while u != -1:
            nx = bnext[u]
            bslot[u] = -2
            size = _heap_push(hk, hn, size, dist[u], u)
            count -= 1
            u = nx
        heads[slot] = -1
        while size > 0:
            du = hk[0]
            u = hn[0]
            size -= 1
            if size > 0:
                k = hk[size]
                x = hn[size]
                i = 0
                while True:
                    c = 2 * i + 1
                    if c >= size:
                        break
                    if c + 1 < size and hk[c + 1] < hk[c]:
                        c += 1
                    if hk[c] >= k:
                        break
                    hk[i] = hk[c]
                    hn[i] = hn[c]
                    i = c
                hk[i] = k
                hn[i] = x
            if bslot[u] == -3 or du > dist[u]:
                continue
            if best <= du:
                return bt
            bslot[u] = -3
            for j in range(indptr[u], indptr[u + 1]):
                v = indices[j]
                os_ = bslot[v]
                if os_ == -3:
                    continue
                if use_hash:
                    w = wbase[j] * u01(key, edge_of[j])
                else:
                    w = wbase[j] * R[edge_of[j]]
                nd = du + w
                if nd < dist[v]:
                    dist[v] = nd
                    pred[v] = u
                    if is_target[v]:
                        if nd < best:
                            best = nd
                            bt = v
                        continue   # a target is never expanded
                    bk = int(nd * inv)
                    if bk <= cur or os_ == -2:
                        # into the current heap (lazy: an older entry becomes stale)
                        if os_ >= 0:
                            _unlink(v, os_, heads, bnext, bprev)
                            count -= 1
                        bslot[v] = -2
                        size = _heap_push(hk, hn, size, nd, v)
                        continue
                    ns = bk & mask
                    if os_ != ns:
                        if os_ >= 0:
                            _unlink(v, os_, heads, bnext, bprev)
                        else:
                            count += 1
                        h = heads[ns]
                        bnext[v] = h
                        bprev[v] = -1
                        if h != -1:
                            bprev[h] = v
                        heads[ns] = v
                        bslot[v] = ns
        if best < (cur + 1) * delta:
            return bt
        cur += 1
    return bt


@njit(cache=True)
def walk_path(pred, target, out):
    """Nodes from the source to ``target`` (following ``pred``) into ``out``; returns
    their number."""
    m = 0
    v = target
    while v >= 0:
        out[m] = v
        m += 1
        v = pred[v]
    # reverse
    for i in range(m // 2):
        t = out[i]
        out[i] = out[m - 1 - i]
        out[m - 1 - i] = t
    return m


@njit(cache=True)
def fill_polygon(py, pz, m, gy, ny, gz, nz, flip, acc):
    """Add 1 to ``acc[j, k]`` for every cell centre ((k + 1/2) gy, (j + 1/2) gz) inside
    the closed polygon (py[:m], pz[:m]) (even-odd rule; ``flip`` is an (nz, ny + 1)
    uint8 scratch array of zeros, left zeroed)."""
    for i in range(m):
        ya = py[i]
        za = pz[i]
        i2 = i + 1 if i + 1 < m else 0
        yb = py[i2]
        zb = pz[i2]
        if za == zb:
            continue
        zlo = min(za, zb)
        zhi = max(za, zb)
        j0 = int(np.ceil(zlo / gz - 0.5))
        j1 = int(np.ceil(zhi / gz - 0.5))  # rows j0..j1-1 have zlo <= zc < zhi
        if j0 < 0:
            j0 = 0
        if j1 > nz:
            j1 = nz
        for j in range(j0, j1):
            zc = (j + 0.5) * gz
            yc = ya + (zc - za) * (yb - ya) / (zb - za)
            k0 = int(np.floor(yc / gy - 0.5)) + 1
            if k0 < 0:
                k0 = 0
            if k0 > ny:
                k0 = ny
            flip[j, k0] ^= 1
    for j in range(nz):
        p = 0
        for k in range(ny):
            p ^= flip[j, k]
            flip[j, k] = 0
            acc[j, k] += p
        flip[j, ny] = 0


@njit(cache=True)
def mark_band(py, pz, m, gy, ny, gz, nz, stamp, tag, acc):
    """Add 1 to ``acc[j, k]`` once for every cell the polyline (py[:m], pz[:m]) passes
    through (exact grid traversal of each segment; ``stamp`` holds the last ``tag`` that
    marked a cell)."""
    for i in range(m - 1):
        y0 = py[i]
        z0 = pz[i]
        dy = py[i + 1] - y0
        dz = pz[i + 1] - z0
        k = min(max(int(np.floor(y0 / gy)), 0), ny - 1)
        j = min(max(int(np.floor(z0 / gz)), 0), nz - 1)
        k1 = min(max(int(np.floor(py[i + 1] / gy)), 0), ny - 1)
        j1 = min(max(int(np.floor(pz[i + 1] / gz)), 0), nz - 1)
        sk = 1 if dy > 0 else -1
        sj = 1 if dz > 0 else -1
        if dy != 0:
            tmy = ((k + (1 if dy > 0 else 0)) * gy - y0) / dy
            tdy = gy / abs(dy)
        else:
            tmy = np.inf
            tdy = np.inf
        if dz != 0:
            tmz = ((j + (1 if dz > 0 else 0)) * gz - z0) / dz
            tdz = gz / abs(dz)
        else:
            tmz = np.inf
            tdz = np.inf
        steps = abs(k1 - k) + abs(j1 - j)
        for _ in range(steps + 1):
            if stamp[j, k] != tag:
                stamp[j, k] = tag
                acc[j, k] += 1
            if k == k1 and j == j1:
                break
            if tmy < tmz:
                k += sk
                tmy += tdy
            else:
                j += sj
                tmz += tdz
            if k < 0 or k >= ny or j < 0 or j >= nz:
                break


@njit(cache=True)
def _run_chunk(c, points, indptr, indices, edge_of, wbase, base_e, source, is_target, delta, nbuckets, bk,
               keys, tags, corners_y, corners_z, gy, ny, gz, nz, nchunks,
               D_acc, B_acc, strength, zmax, yend, zend, length, npath):
    """Realizations of chunk ``c`` of :func:`run_batch` (``bk``: this chunk's bucket-slot
    work array)."""
    n = points.shape[0]
    nr = keys.shape[0]
    nc = corners_y.shape[0]
    noR = np.empty(0)       # R comes from the counter-based generator
    w = np.empty(base_e.shape[0])
    dist = np.empty(n)
    pred = np.empty(n, dtype=np.int32)
    cap = stack_capacity(n)
    stack = np.empty((nbuckets, cap), dtype=np.uint32)
    sizes = np.empty(nbuckets, dtype=np.int64)
    path = np.empty(n, dtype=np.int32)
    py = np.empty(n + nc)
    pz = np.empty(n + nc)
    flip = np.zeros((nz, ny + 1), dtype=np.uint8)
    stamp = np.full((nz, ny), -1, dtype=np.int64)
    lo = (c * nr) // nchunks
    hi = ((c + 1) * nr) // nchunks
    for r in range(lo, hi):
        while True:
            t = bucket_dijkstra(indptr, indices, edge_of, wbase, base_e, noR, keys[r], True, source,
                                is_target, delta, nbuckets, dist, pred, bk, w, stack, sizes)
            if t != -4:
                break
            cap *= 2
            stack = np.empty((nbuckets, cap), dtype=np.uint32)
        if t < 0:
            npath[r] = -1
            strength[r] = np.inf
            zmax[r] = np.nan
            yend[r] = np.nan
            zend[r] = np.nan
            length[r] = np.nan
            continue
        m = walk_path(pred, t, path)
        zm = -np.inf
        L = 0.0
        for i in range(m):
            py[i] = points[path[i], 0]
            pz[i] = points[path[i], 1]
            if pz[i] > zm:
                zm = pz[i]
            if i > 0:
                L += np.sqrt((py[i] - py[i - 1]) ** 2 + (pz[i] - pz[i - 1]) ** 2)
        strength[r] = dist[t]
        zmax[r] = zm
        yend[r] = py[m - 1]
        zend[r] = pz[m - 1]
        length[r] = L
        npath[r] = m
        mark_band(py, pz, m, gy, ny, gz, nz, stamp, tags[r], B_acc[c])
        for i in range(nc):
            py[m + i] = corners_y[i]
            pz[m + i] = corners_z[i]
        fill_polygon(py, pz, m + nc, gy, ny, gz, nz, flip, D_acc[c])


@njit(cache=True)
def _outputs(nr, nz, ny, nchunks):
    D_acc = np.zeros((nchunks, nz, ny), dtype=np.int64)
    B_acc = np.zeros((nchunks, nz, ny), dtype=np.int64)
    stats = np.empty((5, nr))
    npath = np.empty(nr, dtype=np.int64)
    return D_acc, B_acc, stats, npath


@njit(cache=True, parallel=True)
def run_batch(points, indptr, indices, edge_of, wbase, base_e, source, is_target, delta, nbuckets, bk,
              keys, tags, corners_y, corners_z, gy, ny, gz, nz, nchunks):
    """Weakest bands of the realizations with ``keys`` (one uint64 each; ``tags``: their
    unique int64 indices) in ``nchunks`` parallel chunks (one work set per chunk), each
    band rasterized on the (nz, ny) grid of cells gz x gy mm.

    ``wbase`` and ``base_e`` are the mesh's base strengths per CSR entry and per bond,
    ``bk`` the (nchunks, n) work array of bucket slots (dtype :func:`slot_dtype`
    (nbuckets)).  ``corners_*`` are the boundary corners walked from the band's end back to its start
    around the moving part.  Returns ``D_acc`` and ``B_acc`` ((nchunks, nz, ny) int64
    counts of "inside the moving part" and "crossed by the band"), ``stats`` (5, nr):
    strength, z_max, y_end, z_end and length (mm) of each band, and ``npath`` (number of
    path nodes; -1 where the target cannot be reached).
    """
    nr = keys.shape[0]
    D_acc, B_acc, stats, npath = _outputs(nr, nz, ny, nchunks)
    for c in prange(nchunks):
        _run_chunk(c, points, indptr, indices, edge_of, wbase, base_e, source, is_target, delta, nbuckets, bk[c],
                   keys, tags, corners_y, corners_z, gy, ny, gz, nz, nchunks,
                   D_acc, B_acc, stats[0], stats[1], stats[2], stats[3], stats[4], npath)
    return D_acc, B_acc, stats, npath


@njit(cache=True)
def run_batch_serial(points, indptr, indices, edge_of, wbase, base_e, source, is_target, delta, nbuckets, bk,
                     keys, tags, corners_y, corners_z, gy, ny, gz, nz, nchunks):
    """:func:`run_batch` on the calling thread only (for dask workers and workers=1)."""
    nr = keys.shape[0]
    D_acc, B_acc, stats, npath = _outputs(nr, nz, ny, nchunks)
    for c in range(nchunks):
        _run_chunk(c, points, indptr, indices, edge_of, wbase, base_e, source, is_target, delta, nbuckets, bk[c],
                   keys, tags, corners_y, corners_z, gy, ny, gz, nz, nchunks,
                   D_acc, B_acc, stats[0], stats[1], stats[2], stats[3], stats[4], npath)
    return D_acc, B_acc, stats, npath
