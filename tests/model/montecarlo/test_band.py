"""The weakest-band kernel against scipy.sparse.csgraph.dijkstra, and its extremes."""

import numpy as np
import pytest

from model import load_scene
from model.montecarlo.band import BandUnreachableError, realization_R, weakest_band
from model.montecarlo.mesh import build_mesh
from tests.model.montecarlo.naive import path_weight, scipy_band

SCENES = ["closed_h10", "open_y066", "refraction_tilted", "gedanken_reflection", "split_glass"]


@pytest.fixture(scope="module")
def meshes():
    return {name: build_mesh(load_scene(name), 3, scale=4.0) for name in SCENES}


@pytest.mark.parametrize("k", range(20))
def test_kernel_equals_scipy(k):
    """Same strength to 1e-9 relative on 20 random meshes and weight sets; the path is
    a chain of bonds whose weights add up to the strength."""
    scene = load_scene(SCENES[k % len(SCENES)])
    mesh = build_mesh(scene, 100 + k, scale=4.0 + 0.5 * (k % 3))
    R = np.random.default_rng(k).uniform(size=mesh.n_edges)
    band = weakest_band(mesh, R)
    ref, _ = scipy_band(mesh, R)
    assert band.strength == pytest.approx(ref, rel=1e-9)
    assert band.nodes[0] == mesh.sources[0] and band.nodes[-1] in set(mesh.targets)
    assert path_weight(mesh, R, band.nodes) == pytest.approx(band.strength, rel=1e-12)
    np.testing.assert_array_equal(band.path, mesh.points[band.nodes])


R_SEED = 5  # ensemble seed of hashed_R_pulls; benchmarks/bench_test_tolerances.py varies it over 0..9


def hashed_R_pulls(mesh, seed=R_SEED, i=17):
    """The R numbers of realizations ``i`` and ``i + 1`` of ensemble ``seed`` on ``mesh``
    against independent uniforms, each in units of its standard error for n = bonds: (mean
    - 1/2) / sqrt(1/12 n), (variance - 1/12) / sqrt(1/180 n) and the correlation of the two
    realizations times sqrt(n).  Returns (R, dict of the three pulls).  Also used by
    benchmarks/bench_test_tolerances.py."""
    R = realization_R(mesh, seed, i)
    n = R.size
    return R, dict(mean=(R.mean() - 0.5) / np.sqrt(1 / 12 / n), var=(R.var() - 1 / 12) / np.sqrt(1 / 180 / n),
                   corr=np.corrcoef(R, realization_R(mesh, seed, i + 1))[0, 1] * np.sqrt(n))


def test_hashed_R_is_uniform_and_reproducible(meshes):
    """Analytic bars, 5 standard errors of n independent uniforms; docs/test-tolerances.md
    rows "hashed R ..." (ensemble seeds 0..9: pull sds near 1, the uniforms behave as
    independent)."""
    m = meshes["closed_h10"]
    R, pulls = hashed_R_pulls(m)
    assert np.all((R > 0) & (R < 1))
    for k, v in pulls.items():
        assert abs(v) < 5, (k, v)
    np.testing.assert_array_equal(R, realization_R(m, R_SEED, 17))


def test_zero_strength_bonds_on_free_surface(meshes):
    """Open cell without load: pressure 0 at the top, so bonds along it have zero
    strength; the kernel still agrees with scipy."""
    m = meshes["open_y066"]
    top = np.all(np.isclose(m.points[m.edges, 1], load_scene("open_y066").height), axis=1)
    assert top.sum() > 10 and np.all(m.base_strength[top] == 0)
    R = np.random.default_rng(1).uniform(size=m.n_edges)
    # also make a band of interior bonds free
    R[np.random.default_rng(2).random(m.n_edges) < 0.05] = 0.0
    assert weakest_band(m, R).strength == pytest.approx(scipy_band(m, R)[0], rel=1e-9)


def test_R_arbitrarily_close_to_zero(meshes):
    m = meshes["closed_h10"]
    R = 1e-300 * np.random.default_rng(4).uniform(size=m.n_edges)
    band = weakest_band(m, R)
    ref, _ = scipy_band(m, R)
    assert ref > 0 and band.strength == pytest.approx(ref, rel=1e-9)
    # mixed scales: most bonds tiny, a few of order one
    R2 = np.where(np.random.default_rng(5).random(m.n_edges) < 0.9, 1e-12, 1.0) * np.random.default_rng(6).uniform(size=m.n_edges)
    assert weakest_band(m, R2).strength == pytest.approx(scipy_band(m, R2)[0], rel=1e-9)


def test_unreachable_target_is_a_clear_error(meshes):
    m = meshes["closed_h10"]
    t = int(m.targets[0])
    base = m.base_strength.copy()
    base[(m.edges[:, 0] == t) | (m.edges[:, 1] == t)] = np.inf
    cut = m.with_strength(base)
    with pytest.raises(BandUnreachableError, match="cannot reach its target"):
        weakest_band(cut, np.full(m.n_edges, 0.5))


def test_bad_R_is_refused(meshes):
    m = meshes["split_glass"]
    with pytest.raises(ValueError, match="one number per bond"):
        weakest_band(m, np.ones(3))
    R = np.full(m.n_edges, 0.5)
    R[7] = 1.5
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        weakest_band(m, R)


def test_tiny_mesh_of_a_few_dozen_nodes():
    scene = load_scene("split_glass")
    m = build_mesh(scene, 0, scale=20.0)
    assert 20 <= m.n_nodes <= 150
    for k in range(5):
        R = np.random.default_rng(k).uniform(size=m.n_edges)
        assert weakest_band(m, R).strength == pytest.approx(scipy_band(m, R)[0], rel=1e-9)


def friction_scene(ratio):
    """open_y066 with the corundum's friction ``ratio`` times the glass's."""
    scene = load_scene("open_y066")
    mats = scene.to_dict()["materials"]
    mats["corundum"]["mu"] = mats["glass"]["mu"] * ratio
    return scene.replace(materials=mats)


def friction_run(ratio, seed):
    """The ensemble (n = 40, scale 4, grid 0.5 mm) of friction_scene(``ratio``), ensemble
    seed ``seed``.  Also used by benchmarks/bench_test_tolerances.py."""
    from model.montecarlo.ensemble import run

    return run(friction_scene(ratio), 40, seed=seed, scale=4.0, grid=0.5, progress=False)


@pytest.mark.parametrize("ratio", [1.0, 20.0])
def test_friction_ratio_extremes(ratio):
    """Row "friction ratio 1 ..." of docs/test-tolerances.md (ensemble seeds 0-9)."""
    sc = friction_scene(ratio)
    m = build_mesh(sc, 2, scale=4.0)
    R = np.random.default_rng(3).uniform(size=m.n_edges)
    b = weakest_band(m, R)
    assert b.strength == pytest.approx(scipy_band(m, R)[0], rel=1e-9)
    res = friction_run(ratio, 1)
    D = res.field["D"].values
    assert np.all(np.isfinite(D)) and D.min() == 0 and D.max() == 1
    if ratio == 20.0:
        # sin(beta_c) = 1/20: the band runs to the glass almost horizontally and ends there
        from model.measure import centre_line

        # (to a mesh spacing: seed 3 of 0-9 ends at 26.574 mm, on a corundum node beside the
        # interface; the corundum's a is 0.145 mm at scale 4; row "friction ratio 20 ...")
        assert np.all(res.y_end > 26.6 - 4.0 * sc.material("corundum").a)
        yc = centre_line(res.field, along="y")
        z = res.field["z"].values
        assert np.all(yc[(z > 3) & (z < 30)] > 26.6)   # in the glass from 3 mm up
    else:
        # one material in effect: the zone rises from the split, centred near it: over
        # ensemble seeds 0-9 the median band end is 20.07 +- 0.58 mm (19.29-21.00; the bar
        # 20-30 failed seeds), the 4-sigma window 17.7-22.4 (row "friction ratio 1 ...")
        assert 17.7 < np.median(res.y_end) < 22.4


def _work(mesh, R):
    from model.montecarlo.band import bucket_parameters

    n = mesh.n_nodes
    bp_ = bucket_parameters(mesh.entry_strength * R[mesh.edge_of])
    delta, nb = bp_.delta, bp_.nbuckets
    arrs = dict(dist=np.empty(n), pred=np.empty(n, dtype=np.int32),
                bn=np.empty(n, dtype=np.int32), bp=np.empty(n, dtype=np.int32),
                bs=np.empty(n, dtype=np.int32), heads=np.empty(nb, dtype=np.int32))
    tm = np.zeros(n, dtype=np.bool_)
    tm[mesh.targets] = True
    args = (mesh.indptr, mesh.indices, mesh.edge_of, mesh.entry_strength, R, np.uint64(0), False,
            int(mesh.sources[0]), tm, delta, nb, arrs["dist"], arrs["pred"], arrs["bn"], arrs["bp"],
            arrs["bs"], arrs["heads"])
    return args, arrs


@pytest.mark.parametrize("k", range(6))
def test_both_bucket_kernels_equal_scipy(k, meshes):
    """The label-correcting kernel and the two-level (bucket + heap) fallback each give
    scipy's strength."""
    from model.montecarlo import _band_kernels as K

    mesh = meshes[SCENES[k % len(SCENES)]]
    R = np.random.default_rng(50 + k).uniform(size=mesh.n_edges)
    if k >= 3:   # very spread weights: the case the fallback exists for
        R = R * np.where(np.random.default_rng(k).random(mesh.n_edges) < 0.9, 1e-9, 1.0)
    ref, _ = scipy_band(mesh, R)
    args, arrs = _work(mesh, R)
    delta, nb = args[9], args[10]
    cap = 1024
    while True:   # the stack search on the weights base * R, as bucket_dijkstra runs it
        t = K._stack_search(mesh.indptr, mesh.indices.view(np.uint32), mesh.edge_of.view(np.uint32),
                            mesh.base_strength * R, int(mesh.sources[0]), args[8], delta, nb, arrs["dist"],
                            arrs["pred"], arrs["bs"], np.empty((nb, cap), dtype=np.uint32),
                            np.empty(nb, dtype=np.int64), 3 * mesh.n_nodes + 1000)
        if t != -4:
            break
        cap *= 4
    if k < 3:
        assert arrs["dist"][t] == pytest.approx(ref, rel=1e-9)
    else:   # re-scans explode: the kernel gives up (-2) and the caller falls back
        assert t == -2 or arrs["dist"][t] == pytest.approx(ref, rel=1e-9)
    hk = np.empty(len(mesh.indices) + 1)
    hn = np.empty(len(mesh.indices) + 1, dtype=np.int32)
    t = K._two_level(*args, hk, hn)
    assert arrs["dist"][t] == pytest.approx(ref, rel=1e-9)
    assert weakest_band(mesh, R).strength == pytest.approx(ref, rel=1e-9)


@pytest.mark.parametrize("name", ["closed_h10", "open_y066"])
def test_int16_and_int32_bucket_slots_agree(name, meshes):
    """The search stores bucket slots, int16 when the buckets allow it: the same
    target, strength and predecessors as with int32 slots, and both equal scipy."""
    from model.montecarlo import _band_kernels as K
    from model.montecarlo.band import bucket_parameters

    m = meshes[name]
    assert m.indptr.dtype == np.int32
    R = np.random.default_rng(9).uniform(size=m.n_edges)
    bp_ = bucket_parameters(m.entry_strength * R[m.edge_of])
    delta, nb = bp_.delta, bp_.nbuckets
    assert K.slot_dtype(nb) == np.int16 and K.slot_dtype(32769) == np.int32
    out = []
    for dt in (np.int16, np.int32):
        n = m.n_nodes
        dist, pred = np.empty(n), np.empty(n, dtype=np.int32)
        is_t = np.zeros(n, dtype=np.bool_)
        is_t[m.targets] = True
        t = K.bucket_dijkstra(m.indptr, m.indices, m.edge_of, m.entry_strength, m.base_strength, R, np.uint64(0),
                              False, int(m.sources[0]), is_t, delta, nb, dist, pred, np.empty(n, dtype=dt),
                              np.empty(m.n_edges), np.empty((nb, K.stack_capacity(n)), dtype=np.uint32),
                              np.empty(nb, dtype=np.int64))
        out.append((t, dist[t], pred.copy()))
    assert out[0][0] == out[1][0] and out[0][1] == out[1][1]
    np.testing.assert_array_equal(out[0][2][np.isfinite(dist)], out[1][2][np.isfinite(dist)])
    assert out[0][1] == pytest.approx(scipy_band(m, R)[0], rel=1e-9)


def test_int16_slots_refused_beyond_2_15_buckets(meshes):
    from model.montecarlo import _band_kernels as K

    m = meshes["closed_h10"]
    n, nb = m.n_nodes, 1 << 16
    with pytest.raises(ValueError, match="int32 bk"):
        K.bucket_dijkstra(m.indptr, m.indices, m.edge_of, m.entry_strength, m.base_strength, np.empty(0),
                          np.uint64(1), True, int(m.sources[0]), np.zeros(n, dtype=np.bool_), 1.0, nb,
                          np.empty(n), np.empty(n, dtype=np.int32), np.empty(n, dtype=np.int16),
                          np.empty(m.n_edges), np.empty((nb, 8), dtype=np.uint32), np.empty(nb, dtype=np.int64))


def _early_stop_graph():
    """Five nodes, bucket width 1: the source s reaches target t1 first, through a in
    bucket 0 (d = 0.5 + 1.2 = 1.7), but the nearest target is t2 through b in bucket 1
    (d = 1.1 + 0.1 = 1.2).  A search may stop only once its best target lies below the
    start of the next unscanned bucket; one that stops a bucket too soon
    (best < (cur + 2) delta) returns t1 at 1.7."""
    edges = np.array([(0, 1), (1, 3), (0, 2), (2, 4)])  # s-a, a-t1, s-b, b-t2
    w = np.array([0.5, 1.2, 1.1, 0.1])
    n = 5
    nbr = [[] for _ in range(n)]
    for e, (u, v) in enumerate(edges):
        nbr[u].append((v, e))
        nbr[v].append((u, e))
    indptr = np.cumsum([0] + [len(x) for x in nbr]).astype(np.int32)
    indices = np.array([v for x in nbr for v, _ in x], dtype=np.int32)
    edge_of = np.array([e for x in nbr for _, e in x], dtype=np.int32)
    is_target = np.zeros(n, dtype=np.bool_)
    is_target[[3, 4]] = True
    return indptr, indices, edge_of, w, is_target


def test_early_stop_waits_for_the_next_bucket():
    """Both bucket kernels on a graph built so that stopping one bucket early gives a
    longer path (the stop condition, not only agreement with scipy on random meshes,
    where such a pair of targets is rare)."""
    from model.montecarlo import _band_kernels as K

    indptr, indices, edge_of, w, is_target = _early_stop_graph()
    n, nb, delta = 5, 4, 1.0
    dist, pred = np.empty(n), np.empty(n, dtype=np.int32)
    t = K._stack_search(indptr, indices.view(np.uint32), edge_of.view(np.uint32), w, 0, is_target, delta, nb,
                        dist, pred, np.empty(n, dtype=K.slot_dtype(nb)), np.empty((nb, 16), dtype=np.uint32),
                        np.empty(nb, dtype=np.int64), 1000)
    assert t == 4 and dist[4] == pytest.approx(1.2, abs=1e-12) and pred[4] == 2
    wbase = w[edge_of]  # per CSR entry; R = 1
    t2 = K._two_level(indptr, indices, edge_of, wbase, np.ones(4), np.uint64(0), False, 0, is_target, delta, nb,
                      dist, pred, np.empty(n, dtype=np.int32), np.empty(n, dtype=np.int32),
                      np.empty(n, dtype=np.int32), np.empty(nb, dtype=np.int32), np.empty(len(indices) + 1),
                      np.empty(len(indices) + 1, dtype=np.int32))
    assert t2 == 4 and dist[4] == pytest.approx(1.2, abs=1e-12)
