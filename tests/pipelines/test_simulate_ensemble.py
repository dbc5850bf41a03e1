"""pipelines/simulate.py --method ensemble: outputs, resume, bad input."""

import os
import socket
import sys

import numpy as np
import pandas as pd
import pytest

from granmri.fields import load_field
from tests.pipelines.programs import ROOT, run_program


def run(*args):
    return run_program("simulate.py", *args)


def test_ensemble_outputs_and_resume(tmp_path):
    """Outputs of a checkpointed run; asking for more with the same checkpoint resumes and
    gives the field of a fresh run bit for bit; a checkpoint of another seed is refused.
    (Kept fast, issue 18 item 7: 16 then 24 realizations, was 40 then 56; the fresh
    reference is the library call the program makes, in this process, with one worker,
    so the resumed run's default workers against one worker is still compared.)"""
    from model import load_scene
    from model.montecarlo.ensemble import run as run_ensemble

    out = tmp_path / "out"
    ck = tmp_path / "ck.npz"
    r = run("open_y066", "--method", "ensemble", "-n", "16", "--scale", "4", "--seed", "3",
            "--checkpoint", ck, "-o", out)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("\n") == 1 and "16 realizations" in r.stdout
    ds = load_field(out / "field.nc")
    assert int(ds["count"].max()) == 16 and "band_density" in ds
    D = ds["D"].values
    assert D[:, 0].max() == 0 and D[:, -1].min() == 1
    bands = pd.read_csv(out / "bands.csv")
    assert len(bands) == 16 and np.allclose(bands["z_end_mm"], 34.0)
    for png in ("ensemble.png", "bands.png"):
        assert (out / png).stat().st_size > 20_000
    # asking for more with the same checkpoint resumes; the result equals a fresh run
    r2 = run("open_y066", "--method", "ensemble", "-n", "24", "--scale", "4", "--seed", "3",
             "--checkpoint", ck, "-o", tmp_path / "resumed")
    assert r2.returncode == 0, r2.stderr
    a = load_field(tmp_path / "resumed" / "field.nc")
    b = run_ensemble(load_scene("open_y066"), 24, seed=3, scale=4.0, grid=0.25, workers=1, progress=False).field
    assert int(a["count"].max()) == 24
    for v in ("D", "D_sem", "count"):
        np.testing.assert_array_equal(a[v].values, b[v].values)
    # a checkpoint of another seed is refused in one line and left untouched
    before = ck.read_bytes()
    r4 = run("open_y066", "--method", "ensemble", "-n", "28", "--scale", "4", "--seed", "4",
             "--checkpoint", ck, "-o", tmp_path / "x")
    assert r4.returncode == 2
    err = r4.stderr.strip().splitlines()
    assert len(err) == 1 and "seed = 3, not 4" in err[0] and "Traceback" not in r4.stderr
    assert ck.read_bytes() == before


@pytest.mark.parametrize("args, word", [
    (["-n", "0"], "-n"),
    (["--mesh-policy", "pool:x"], "--mesh-policy"),
    (["--scale", "0.0005"], "use scale >="),
    (["--grid", "-1"], "grid"),
])
def test_bad_arguments_one_line(tmp_path, capsys, args, word):
    # in this process (run_cli, what the program's __main__ calls): a program start costs
    # 1-2 s CPU of imports; tests/pipelines/test_shell_behaviour.py runs the programs' bad
    # options as processes
    rc = _in_process("closed_h10", "--method", "ensemble", *args, "-o", tmp_path / "out")
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], err
    assert not (tmp_path / "out").exists()


def _in_process(*args):
    from granmri.cli import run_cli

    sys.path.insert(0, str(ROOT / "pipelines"))
    import simulate

    return run_cli(simulate.main, [str(a) for a in args], prog="simulate.py")


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_separate_scheduler_process(tmp_path):
    """--scheduler ADDRESS: the program connects to a scheduler it did not start, whose
    worker runs in a process of its own (as on a cluster: nothing reaches it but the
    pickled task, so it must build its meshes from the seed), and the field equals that of
    a local run bit for bit.  (The in-process LocalCluster of
    ``tests/model/montecarlo/test_ensemble.py::test_identical_on_a_dask_cluster`` shares
    the memory; this is the test of a separate worker process.)

    Kept fast: the scheduler lives in this process (a LocalCluster with one worker
    *process*, no polling for the worker to join), the ensemble is small (8 realizations
    on a pool of 2 meshes: both meshes used 4 times each), and the local reference is
    computed in this process with the library call the program makes, not by a second
    program run."""
    distributed = pytest.importorskip("distributed")
    from model import load_scene
    from model.montecarlo.ensemble import run as run_ensemble

    env = dict(os.environ, NUMBA_CACHE_DIR=str(ROOT / ".numba_cache"), PYTHONPATH=str(ROOT))
    old = dict(os.environ)
    os.environ.update(env)   # the worker process inherits the environment (numba cache, imports)
    try:
        with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                                      local_directory=str(tmp_path), host="127.0.0.1") as cluster:
            with distributed.Client(cluster) as c:   # the worker is a process of its own
                pids = set(c.run(os.getpid).values())
            assert pids and os.getpid() not in pids
            r = run("open_y066", "--method", "ensemble", "-n", "8", "--scale", "4", "--seed", "5",
                    "--mesh-policy", "pool:2", "--scheduler", cluster.scheduler_address, "-o", tmp_path / "dask")
    finally:
        os.environ.clear()
        os.environ.update(old)
    assert r.returncode == 0, r.stderr
    assert "8 realizations" in r.stdout
    local = run_ensemble(load_scene("open_y066"), 8, seed=5, mesh_policy="pool:2", scale=4.0, grid=0.25,
                         workers=1, progress=False).field
    a = load_field(tmp_path / "dask" / "field.nc")
    for v in ("D", "D_sem", "count", "band_density"):
        np.testing.assert_array_equal(a[v].values, local[v].values)


@pytest.mark.parametrize("addr", ["unreachable", "nonsense://x", "localhost:notaport"])
def test_bad_scheduler_one_line(tmp_path, addr):
    # as a program, not in this process: a failed connection leaves dask's global
    # configuration naming the scheduler, and later tests' dask computations try it
    if addr == "unreachable":   # nobody listens there: refused until the (shortened) timeout
        addr = f"tcp://127.0.0.1:{_free_port()}"
    r = run("open_y066", "--method", "ensemble", "-n", "4", "--scale", "4", "--scheduler", addr,
            "--scheduler-timeout", "1", "-o", tmp_path / "out")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--scheduler" in lines[0] and "cannot connect" in lines[0], r.stderr
    assert not (tmp_path / "out").exists()
