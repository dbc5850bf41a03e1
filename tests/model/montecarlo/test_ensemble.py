"""Ensembles: rasterization against pure numpy, statistics, reproducibility across
workers / batches / dask / resume, checkpoint faults."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from granmri.fields import validate_field
from model.montecarlo import _band_kernels as K
from model import load_scene
from model.montecarlo.band import realization_R, weakest_band
from model.montecarlo.checkpoint import CheckpointError
from model.montecarlo.ensemble import mesh_for, moving_corners, output_grid, run, simulate
from tests.model.montecarlo.naive import crossed_cells, inside_polygon, scipy_band

ROOT = Path(__file__).resolve().parents[3]
OPEN = "open_y066"
SCALE = 4.0


@pytest.fixture(scope="module")
def open_scene():
    return load_scene(OPEN)


def test_fill_polygon_matches_even_odd_rule():
    rng = np.random.default_rng(0)
    gy, ny, gz, nz = 0.5, 40, 0.4, 30
    for _ in range(10):
        m = rng.integers(3, 25)
        ang = np.sort(rng.uniform(0, 2 * np.pi, m))
        r = rng.uniform(2, 6, m)
        py = 10 + r * np.cos(ang) + rng.uniform(-3, 3)
        pz = 6 + r * np.sin(ang)
        acc = np.zeros((nz, ny), dtype=np.int64)
        flip = np.zeros((nz, ny + 1), dtype=np.uint8)
        K.fill_polygon(py, pz, m, gy, ny, gz, nz, flip, acc)
        Y, Z = np.meshgrid((np.arange(ny) + 0.5) * gy, (np.arange(nz) + 0.5) * gz)
        ref = inside_polygon(py, pz, Y, Z)
        assert np.count_nonzero(acc != ref) <= 2   # ties exactly on an edge may differ
        assert not flip.any()


def test_single_realization_field_is_the_band_polygon(open_scene):
    """n = 1: D is 1 exactly right of the band (strength = scipy's) and the band density
    marks exactly the cells the band passes through."""
    s = open_scene
    res = run(s, 1, seed=4, scale=SCALE, grid=0.5, progress=False, workers=1)
    mesh = mesh_for(s, 4, "fixed", 0, scale=SCALE)
    R = realization_R(mesh, 4, 0)
    band = weakest_band(mesh, R)
    assert res.strength[0] == pytest.approx(scipy_band(mesh, R)[0], rel=1e-9)
    assert res.strength[0] == pytest.approx(band.strength, rel=1e-12)
    g = output_grid(s, 0.5)
    y, z, gy, gz = g.y, g.z, g.dy, g.dz
    c = moving_corners(s)
    cy, cz = c[:, 0], c[:, 1]
    poly = np.concatenate([band.path, np.stack([cy, cz], 1)])
    Y, Z = np.meshgrid(y, z)
    inside = inside_polygon(poly[:, 0], poly[:, 1], Y, Z)
    D = res.field["D"].values
    assert set(np.unique(D)) <= {0.0, 1.0}
    assert np.count_nonzero(D != inside) <= 2
    cells = crossed_cells(band.path, gy, len(y), gz, len(z))
    marked = set(zip(*(a.tolist() for a in np.nonzero(res.field["band_density"].values))))
    assert cells <= marked and len(marked - cells) <= 2   # the exact traversal may catch a grazed corner


def test_moving_part_and_statistics(open_scene):
    res = run(open_scene, 64, seed=1, scale=SCALE, progress=False)
    ds = validate_field(res.field)
    N = 64
    D = ds["D"].values
    assert np.all(ds["count"].values == N)
    # far left of the split never moves, the right wall always does
    assert np.all(D[:, 0] == 0) and np.all(D[:, -1] == 1)
    p = D
    np.testing.assert_allclose(ds["D_sem"].values, np.sqrt(p * (1 - p) / (N - 1)), rtol=1e-12)
    # D * N is an integer count
    np.testing.assert_allclose(D * N, np.round(D * N), atol=1e-9)
    bd = ds["band_density"].values
    assert bd.min() >= 0 and bd.max() <= 1
    # every band reaches the free top: in every row some cell is crossed
    assert np.all(bd.sum(axis=1) > 0)
    assert np.allclose(res.z_end, open_scene.height)


def closed_bottom_and_top(seed):
    """closed_h10, 24 realizations at scale 4: (mean D of the bottom row away from the
    corners, largest D of the top row)."""
    D = simulate(load_scene("closed_h10"), 24, seed=seed, scale=SCALE, progress=False)["D"].values
    return float(D[0, 8:-8].mean()), float(D[-1].max())


def test_closed_cell_moving_part_is_below_the_band():
    """docs/test-tolerances.md rows "closed_h10 (n = 24) ..." (seeds 0..9)."""
    bottom, top = closed_bottom_and_top(2)
    assert bottom > 0.997, bottom  # the bottom row (away from the corners) moves: 0.9994 +- 0.0008, mean - 4 sd 0.9964 (rounded toward the mean; was 0.996)
    assert top == 0                         # top row is fixed


@pytest.fixture(scope="module")
def reference(open_scene):
    return run(open_scene, 48, seed=9, scale=SCALE, progress=False, workers=1, batch_size=16)


def _same(a, b):
    for v in ("D", "D_sem", "count", "band_density"):
        np.testing.assert_array_equal(a.field[v].values, b.field[v].values)
    np.testing.assert_array_equal(a.strength, b.strength)


def test_identical_for_workers_and_batches(open_scene, reference):
    _same(reference, run(open_scene, 48, seed=9, scale=SCALE, progress=False, workers=2))
    _same(reference, run(open_scene, 48, seed=9, scale=SCALE, progress=False, workers=2, batch_size=7))


def test_identical_on_a_dask_cluster(open_scene, reference):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        res = run(open_scene, 48, seed=9, scale=SCALE, progress=False, client=client, batch_size=8)
    _same(reference, res)


def test_resume_from_checkpoint(open_scene, reference, tmp_path):
    ck = tmp_path / "ens.ckpt"
    first = run(open_scene, 20, seed=9, scale=SCALE, progress=False, checkpoint=ck, batch_size=8)
    assert first.n == 20 and ck.exists()
    _same(reference, run(open_scene, 48, seed=9, scale=SCALE, progress=False, checkpoint=ck))


def test_killed_run_resumes_identically(open_scene, tmp_path):
    """A run killed (SIGKILL) after a few batches resumes from its checkpoint to the field
    of an uninterrupted run."""
    ck = tmp_path / "kill.ckpt"
    code = (f"import sys; sys.path.insert(0, {str(ROOT)!r});"
            "from model import load_scene; from model.montecarlo.ensemble import run;"
            f"run(load_scene({OPEN!r}), 100000, seed=3, scale={SCALE}, progress=False, "
            f"checkpoint={str(ck)!r}, batch_size=4, workers=1)")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(ROOT / ".numba_cache"))
    proc = subprocess.Popen([sys.executable, "-c", code], env=env)
    try:
        t0 = time.time()
        while time.time() - t0 < 60:
            time.sleep(0.2)
            if ck.exists() and ck.stat().st_size > 0:
                time.sleep(0.5)
                break
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert ck.exists(), "the run wrote no checkpoint"
    with np.load(ck) as z:
        done = int(z["n_done"][0])
    assert done >= 4 and done % 4 == 0
    n = done + 6
    _same(run(open_scene, n, seed=3, scale=SCALE, progress=False),
          run(open_scene, n, seed=3, scale=SCALE, progress=False, checkpoint=ck))


def test_foreign_or_corrupted_checkpoint_is_refused_untouched(open_scene, tmp_path):
    ck = tmp_path / "a.ckpt"
    run(open_scene, 8, seed=1, scale=SCALE, progress=False, checkpoint=ck)
    before = ck.read_bytes()
    with pytest.raises(CheckpointError, match="seed = 1, not 2"):
        run(open_scene, 16, seed=2, scale=SCALE, progress=False, checkpoint=ck)
    with pytest.raises(CheckpointError, match="scene"):
        run(load_scene("split_glass"), 16, seed=1, scale=SCALE, progress=False, checkpoint=ck)
    assert ck.read_bytes() == before
    bad = bytearray(before)
    bad[len(bad) // 2] ^= 0xFF
    ck.write_bytes(bytes(bad))
    with pytest.raises(CheckpointError, match="corrupted"):
        run(open_scene, 16, seed=1, scale=SCALE, progress=False, checkpoint=ck)
    assert ck.read_bytes() == bytes(bad)
    junk = tmp_path / "junk.ckpt"
    junk.write_text("not a checkpoint")
    with pytest.raises(CheckpointError, match="not an ensemble checkpoint"):
        run(open_scene, 16, seed=1, scale=SCALE, progress=False, checkpoint=junk)
    assert junk.read_text() == "not a checkpoint"


def test_target_sem_stops_early(open_scene):
    res = run(open_scene, 2000, seed=5, scale=SCALE, progress=False, target_sem=0.1, batch_size=16)
    assert res.n < 2000
    assert float(res.field["D_sem"].max()) < 0.1
    assert res.field.attrs["n_realizations"] == res.n


def test_mesh_policies(open_scene):
    a = run(open_scene, 6, seed=1, scale=SCALE, progress=False, mesh_policy="fixed")
    b = run(open_scene, 6, seed=1, scale=SCALE, progress=False, mesh_policy="pool:3")
    c = run(open_scene, 6, seed=1, scale=SCALE, progress=False, mesh_policy="fresh")
    # pool:3 realization 0 uses mesh 0, as does fixed: same band
    assert a.strength[0] == b.strength[0]
    assert a.strength[1] != b.strength[1]
    assert not np.array_equal(b.strength, c.strength)
    with pytest.raises(ValueError, match="mesh_policy"):
        run(open_scene, 4, mesh_policy="pool:0", progress=False)


def test_bad_arguments(open_scene):
    with pytest.raises(ValueError, match="n .realizations"):
        run(open_scene, 0, progress=False)
    with pytest.raises(ValueError, match="grid"):
        run(open_scene, 4, grid=-1, progress=False)
    with pytest.raises(ValueError, match="target_sem"):
        run(open_scene, 4, target_sem=0, progress=False)
    with pytest.raises(MemoryError, match="use scale >="):
        run(open_scene, 4, scale=0.001, progress=False)


def test_output_grid_takes_a_grid_or_the_float_shorthand(open_scene):
    """granmri.fields.Grid and the float shorthand give the same cells (bit for bit) and
    the same field; a grid that does not cover the whole cell is refused."""
    from granmri.fields import Grid

    s = open_scene
    for g in (0.25, 0.5, 1.0):
        a, b = output_grid(s, g), output_grid(s, Grid(dy=g, dz=g))
        n = int(round(s.width / g))
        assert np.array_equal(a.y, (np.arange(n) + 0.5) * s.width / n)
        assert np.array_equal(a.y, b.y) and np.array_equal(a.z, b.z) and (a.dy, a.dz) == (b.dy, b.dz)
    c = output_grid(s, Grid(dy=0.5, dz=1.0, y_range=(0, s.width)))
    assert c.dy == s.width / len(c.y) and c.dz == s.height / len(c.z) and len(c.z) == int(round(s.height))
    f1 = run(s, 6, seed=2, scale=SCALE, grid=1.0, progress=False).field
    f2 = run(s, 6, seed=2, scale=SCALE, grid=Grid(dy=1.0), progress=False).field
    for v in ("D", "D_sem", "count", "band_density", "y", "z"):
        assert np.array_equal(f1[v].values, f2[v].values, equal_nan=True)
    with pytest.raises(ValueError, match="y_range"):
        output_grid(s, Grid(dy=0.5, y_range=(1.0, 10.0)))
    with pytest.raises(ValueError, match="larger than the cell"):
        output_grid(s, Grid(dy=0.5, dz=2 * s.height))


def test_output_grid_too_fine_refused_naming_the_grid_that_fits():
    """--grid 1e-4 used to ask numpy for 1.31 TiB; now the grid is estimated first and the
    refusal names a cell size, which then fits the same budget."""
    import re

    from model.montecarlo.ensemble import output_grid

    s = load_scene("open_y066")
    with pytest.raises(MemoryError, match=r"output grid .* use grid >= "):
        output_grid(s, 1e-4)
    with pytest.raises(MemoryError, match=r"use grid >= ") as exc:
        output_grid(s, 0.1, memory_budget=1e6)
    fit = float(re.search(r"grid >= ([0-9.e+-]+) mm", str(exc.value)).group(1))
    g = output_grid(s, fit, memory_budget=1e6)
    assert g.y.size * g.z.size * 160 <= 1e6
