"""The random mesh: density 1/a^2 per material, isotropy, strengths, boundary nodes,
memory refusal."""

import time

import numpy as np
import pytest

from model import load_scene
from model.montecarlo.mesh import build_mesh, estimate_mesh


MESH_SEED = 11  # seed of the closed_h10 mesh at scale 3; benchmarks/bench_test_tolerances.py varies it over 0..9


@pytest.fixture(scope="module")
def closed():
    scene = load_scene("closed_h10")
    return scene, build_mesh(scene, MESH_SEED, scale=3.0)


def node_density_pulls(scene, m):
    """(count - expected) / sqrt(expected) of the nodes of mesh ``m`` (scale 3) away from
    the walls in the corundum (z 1-9 mm) and glass (z 12-38 mm) layers, expected =
    area / a^2 of the material.  Also used by benchmarks/bench_test_tolerances.py."""
    y, z = m.points.T
    out = {}
    for name, (z0, z1) in (("corundum", (1.0, 9.0)), ("glass", (12.0, 38.0))):
        a = scene.material(name).a * 3.0
        sel = (y > 2) & (y < scene.width - 2) & (z > z0) & (z < z1)
        expect = (scene.width - 4) * (z1 - z0) / a**2
        out[name] = (sel.sum() - expect) / np.sqrt(expect)
    return out


def test_node_density_follows_each_material(closed):
    """Away from the walls, nodes per mm^2 = 1/a^2 of the local material.  The count of a
    jittered lattice fluctuates far less than Poisson: docs/test-tolerances.md rows "mesh
    node density ..." (mesh seeds 0..9) give the bars, in Poisson sigmas (were 5)."""
    for name, pull in node_density_pulls(*closed).items():
        assert abs(pull) < NODE_DENSITY_BAR[name], (name, pull)


# 4-sigma bounds over mesh seeds 0..9 (pulls 0.037 +- 0.14 and 0.030 +- 0.15: a jittered lattice is
# sub-Poisson by 7x, the 5 Poisson sigmas the bar was were 35 of its sd)
NODE_DENSITY_BAR = dict(corundum=0.577, glass=0.635)


def test_bond_orientations_are_isotropic(closed):
    """Row "mesh bond orientations ..." of docs/test-tolerances.md (mesh seeds 0-9)."""
    dev, n = orientation_anisotropy(closed[1])
    assert dev < ISOTROPY_BAR, (dev, n)


ISOTROPY_BAR = 0.034  # 4-sigma bound over mesh seeds 0-9: 0.019 +- 0.0039 (was 0.08; 87000 bonds: 1.2 % Poisson per bin)


def orientation_anisotropy(m):
    """Largest |count / mean - 1| of the 12-bin histogram of bond directions (0..pi) of the
    bonds of mesh ``m`` in the corundum layer away from the walls (closed_h10), and the
    number of those bonds.  Also used by benchmarks/bench_test_tolerances.py."""
    p = m.points
    mid = 0.5 * (p[m.edges[:, 0]] + p[m.edges[:, 1]])
    sel = (mid[:, 1] > 1) & (mid[:, 1] < 9) & (mid[:, 0] > 1) & (mid[:, 0] < 44)
    d = p[m.edges[sel, 1]] - p[m.edges[sel, 0]]
    ang = np.mod(np.arctan2(d[:, 1], d[:, 0]), np.pi)
    h, _ = np.histogram(ang, bins=12, range=(0, np.pi))
    expect = sel.sum() / 12
    return float(np.max(np.abs(h / expect - 1))), int(sel.sum())


def node_count_ratio(seed, scale=4.0):
    """Nodes of build_mesh(closed_h10, ``seed``, ``scale``) / estimate_mesh's count.  Also
    used by benchmarks/bench_test_tolerances.py."""
    s = load_scene("closed_h10")
    return build_mesh(s, seed, scale=scale).n_nodes / estimate_mesh(s, scale=scale).nodes


def test_strengths_are_exact_integrals_and_walls_excluded(closed):
    scene, m = closed
    fin = np.isfinite(m.base_strength)
    rng = np.random.default_rng(0)
    k = rng.choice(np.nonzero(fin)[0], 500, replace=False)
    ref = scene.segment_strength(m.points[m.edges[k, 0]], m.points[m.edges[k, 1]])
    np.testing.assert_allclose(m.base_strength[k], ref, rtol=1e-12)
    shared = m.walls[m.edges[:, 0]] & m.walls[m.edges[:, 1]]
    np.testing.assert_array_equal(~fin, shared != 0)   # closed cell: all four sides are walls
    assert (~fin).sum() > 50
    # adjacency holds exactly the finite bonds, both ways
    assert len(m.indices) == 2 * fin.sum()


def test_wall_with_friction_carries_bonds():
    scene = load_scene("closed_h10").replace(walls={"bottom": 0.3})
    m = build_mesh(scene, 1, scale=4.0)
    bottom = np.all(m.points[m.edges, 1] == 0.0, axis=1)
    assert bottom.sum() > 20 and np.all(np.isfinite(m.base_strength[bottom]))
    L = np.hypot(*(m.points[m.edges[bottom, 1]] - m.points[m.edges[bottom, 0]]).T)
    p0 = scene.pressure_at(np.array([1.0]), np.array([0.0]))[0]
    np.testing.assert_allclose(m.base_strength[bottom], 0.3 * p0 * L, rtol=1e-9)


def test_sources_targets_and_ends():
    c = load_scene("closed_h10")
    m = build_mesh(c, 2, scale=4.0)
    np.testing.assert_array_equal(m.points[m.sources[0]], [0.0, 0.0])
    np.testing.assert_array_equal(m.points[m.targets], [[c.width, 0.0]])
    # every band end has a bond into the cell
    assert np.diff(m.indptr)[m.sources[0]] >= 1 and np.diff(m.indptr)[m.targets[0]] >= 1
    o = load_scene("open_y066")
    m = build_mesh(o, 2, scale=4.0)
    np.testing.assert_array_equal(m.points[m.sources[0]], [o.split, 0.0])
    top = np.nonzero(m.points[:, 1] == o.height)[0]
    np.testing.assert_array_equal(np.sort(m.targets), top)
    assert len(top) > 30 and m.points[top, 0].min() == 0 and m.points[top, 0].max() == o.width
    r = load_scene("refraction_tilted")
    m = build_mesh(r, 2, scale=4.0)
    np.testing.assert_array_equal(m.points[m.sources[0]], r.band_start)
    np.testing.assert_array_equal(m.points[m.targets[0]], r.band_end)


def test_mesh_is_a_function_of_the_seed():
    s = load_scene("open_y066")
    a, b, c = (build_mesh(s, k, scale=4.0) for k in (5, 5, 6))
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.edges, b.edges)
    assert a.points.shape != c.points.shape or not np.array_equal(a.points, c.points)


def test_scale_sets_the_resolution():
    s = load_scene("closed_h10")
    est = [estimate_mesh(s, scale=k).nodes for k in (1.0, 2.0)]
    assert est[0] == pytest.approx(375_000, rel=0.05)      # the paper's resolution
    assert est[1] == pytest.approx(est[0] / 4, rel=0.05)
    # row "mesh nodes / estimate ..." of docs/test-tolerances.md
    assert abs(node_count_ratio(0) - 1) < NODE_COUNT_BAR


NODE_COUNT_BAR = 0.029  # 4-sigma bound: 0.9742 +- 0.0009 over mesh seeds 0-9 (was 0.05)


def test_too_large_mesh_is_refused_before_allocating():
    s = load_scene("closed_h10")
    t = time.perf_counter()
    with pytest.raises(MemoryError, match=r"would have about .* nodes .* use scale >= "):
        build_mesh(s, 0, scale=0.001)
    assert time.perf_counter() - t < 2.0
    with pytest.raises(MemoryError, match="use scale >="):
        build_mesh(s, 0, scale=1.0, memory_budget=10e6)
    with pytest.raises(ValueError, match="scale"):
        build_mesh(s, 0, scale=-1.0)


def test_triangle_and_qhull_give_the_same_delaunay_triangles(closed):
    """The fast path (Shewchuk's Triangle) against scipy's Qhull on a mesh's points."""
    from scipy.spatial import Delaunay

    from model.montecarlo.mesh import _delaunay

    _, m = closed
    a = {tuple(t) for t in np.sort(_delaunay(m.points, "x"), axis=1)}
    b = {tuple(t) for t in np.sort(Delaunay(m.points).simplices, axis=1)}
    assert a == b


@pytest.mark.parametrize("scale", [50.0, 1e4])
def test_huge_scale_refused_naming_the_scale_that_fits(scale):
    """scale 1e4 used to put a band end's helper node outside the cell and return a band
    reaching z = 77 mm in a 40 mm cell; now a refusal names the largest scale that fits,
    and that scale builds a mesh with every node inside the cell."""
    import re

    s = load_scene("closed_h10")
    with pytest.raises(ValueError, match=r"scale <= ") as exc:
        build_mesh(s, 0, scale=scale)
    with pytest.raises(ValueError, match=r"scale <= "):
        estimate_mesh(s, scale=scale)
    fit = float(re.search(r"scale <= ([0-9.e+]+)", str(exc.value)).group(1))
    m = build_mesh(s, 0, scale=0.999 * fit)
    assert np.all(m.points >= 0) and np.all(m.points[:, 0] <= s.width) and np.all(m.points[:, 1] <= s.height)
