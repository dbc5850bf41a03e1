#!/usr/bin/env python3
"""Benchmark (a): the weakest-band kernel against scipy.sparse.csgraph.dijkstra.

Paper-resolution closed_h10 mesh (~375k nodes, 1.1M bonds), identical weights
base_strength * R for both, one thread; scipy with predecessors and the path walk.
Prints the medians over the realizations and their ratio.

    python benchmarks/bench_band.py [--scale 1] [--reps 12] [--scene closed_h10]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from scipy.sparse.csgraph import dijkstra  # noqa: E402

from _doc import recorder, write_doc_section  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--scene", default="closed_h10")
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--reps", type=int, default=12)
    ap.add_argument("--doc", default=None, help="also write the results as a section of this markdown file "
                    "(e.g. docs/speed-accuracy.md)")
    args = ap.parse_args(argv)
    printed = []
    print = recorder(printed)  # noqa: A001 - what is printed is kept for --doc

    import numba

    numba.set_num_threads(1)
    from model import load_scene
    from model.montecarlo import _band_kernels as K
    from model.montecarlo.band import bucket_parameters, realization_key, realization_R, weakest_band
    from model.montecarlo.mesh import build_mesh

    scene = load_scene(args.scene)
    t = time.perf_counter()
    mesh = build_mesh(scene, 0, scale=args.scale)
    t_mesh = time.perf_counter() - t
    n, E = mesh.n_nodes, mesh.n_edges
    load = os.getloadavg()[0]
    print(f"bench_band: {scene.name} scale {args.scale:g}: {n} nodes, {E} bonds, mesh built in {t_mesh:.1f} s")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {load:.2f} at start (shared machine: timings are pessimistic when load > 0)")
    fin = np.isfinite(mesh.base_strength)
    e = mesh.edges[fin]
    rows = np.r_[e[:, 0], e[:, 1]]
    cols = np.r_[e[:, 1], e[:, 0]]
    src = int(mesh.sources[0])
    is_t = np.zeros(n, dtype=np.bool_)
    is_t[mesh.targets] = True
    # work arrays of the kernel, allocated once as the ensemble driver does
    dist = np.empty(n)
    pred = np.empty(n, dtype=np.int32)
    w_work = np.empty(E)
    path = np.empty(n, dtype=np.int32)
    weakest_band(mesh, realization_R(mesh, 0, 0))          # compile / load the cache
    t_ours, t_ours_hash, t_scipy, rel = [], [], [], []
    for i in range(args.reps):
        R = realization_R(mesh, 7, i)
        w = mesh.base_strength[fin] * R[fin]
        g = sp.csr_matrix((np.r_[w, w], (rows, cols)), shape=(n, n))
        t = time.perf_counter()
        d, pr = dijkstra(g, indices=src, return_predecessors=True)
        tt = int(mesh.targets[np.argmin(d[mesh.targets])])
        p = [tt]
        while p[-1] != src:
            p.append(int(pr[p[-1]]))
        t_scipy.append(time.perf_counter() - t)
        # ours, explicit R (what weakest_band does, without its allocations)
        wR = mesh.entry_strength * R[mesh.edge_of]
        bp_ = bucket_parameters(wR)
        delta, nb = bp_.delta, bp_.nbuckets
        stack = np.empty((nb, K.stack_capacity(n)), dtype=np.uint32)
        sizes = np.empty(nb, dtype=np.int64)
        bk = np.empty(n, dtype=K.slot_dtype(nb))
        t = time.perf_counter()
        t1 = K.bucket_dijkstra(mesh.indptr, mesh.indices, mesh.edge_of, mesh.entry_strength, mesh.base_strength,
                               R, np.uint64(0), False, src, is_t, delta, nb, dist, pred, bk, w_work, stack, sizes)
        K.walk_path(pred, t1, path)
        assert t1 >= 0, f"kernel returned {t1} (-4: bucket stacks too small)"
        t_ours.append(time.perf_counter() - t)
        rel.append(abs(dist[t1] - d[tt]) / d[tt])
        # ours as the ensemble runs it: R from the counter-based generator inside the kernel
        bp_ = bucket_parameters(mesh.entry_strength)
        delta2, nb2 = bp_.delta, bp_.nbuckets
        stack2 = np.empty((2 * nb2, K.stack_capacity(n)), dtype=np.uint32)
        sizes2 = np.empty(2 * nb2, dtype=np.int64)
        bk2 = np.empty(n, dtype=K.slot_dtype(2 * nb2))
        t = time.perf_counter()
        t2 = K.bucket_dijkstra(mesh.indptr, mesh.indices, mesh.edge_of, mesh.entry_strength, mesh.base_strength,
                               R, realization_key(7, i), True, src, is_t, 0.5 * delta2, 2 * nb2,
                               dist, pred, bk2, w_work, stack2, sizes2)
        K.walk_path(pred, t2, path)
        assert t2 >= 0, f"kernel returned {t2} (-4: bucket stacks too small)"
        t_ours_hash.append(time.perf_counter() - t)
        assert abs(dist[t2] - d[tt]) <= 1e-9 * d[tt], (i, t2, tt, dist[t2], d[tt], t1)
    ms = lambda v: 1e3 * float(np.median(v))  # noqa: E731
    print(f"scipy dijkstra + predecessors + path walk: median {ms(t_scipy):.1f} ms over {args.reps} realizations")
    print(f"kernel, explicit R                       : median {ms(t_ours):.1f} ms  "
          f"(ratio scipy/kernel {np.median(t_scipy) / np.median(t_ours):.2f}x)")
    print(f"kernel, R generated in the kernel        : median {ms(t_ours_hash):.1f} ms  "
          f"(ratio scipy/kernel {np.median(t_scipy) / np.median(t_ours_hash):.2f}x)")
    print(f"largest relative strength difference to scipy: {max(rel):.2e}")
    print(f"load average at end {os.getloadavg()[0]:.2f}")

    if args.doc:
        write_doc_section(args.doc, f"Kernel against scipy (benchmarks/bench_band.py), {args.scene}", printed)


if __name__ == "__main__":
    main()
