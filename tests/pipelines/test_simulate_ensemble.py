"""pipelines/simulate.py --method ensemble: outputs, resume, bad input."""

import os
import socket
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from granmri.fields import load_field
from tests.pipelines.programs import ROOT, run_program


def run(*args):
    return run_program("simulate.py", *args)


def test_ensemble_outputs_and_resume(tmp_path):
    out = tmp_path / "out"
    ck = tmp_path / "ck.npz"
    r = run("open_y066", "--method", "ensemble", "-n", "40", "--scale", "4", "--seed", "3",
            "--checkpoint", ck, "-o", out)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("\n") == 1 and "40 realizations" in r.stdout
    ds = load_field(out / "field.nc")
    assert int(ds["count"].max()) == 40 and "band_density" in ds
    D = ds["D"].values
    assert D[:, 0].max() == 0 and D[:, -1].min() == 1
    bands = pd.read_csv(out / "bands.csv")
    assert len(bands) == 40 and np.allclose(bands["z_end_mm"], 34.0)
    for png in ("ensemble.png", "bands.png"):
        assert (out / png).stat().st_size > 20_000
    # asking for more with the same checkpoint resumes; the result equals a fresh run
    r2 = run("open_y066", "--method", "ensemble", "-n", "56", "--scale", "4", "--seed", "3",
             "--checkpoint", ck, "-o", tmp_path / "resumed")
    assert r2.returncode == 0, r2.stderr
    r3 = run("open_y066", "--method", "ensemble", "-n", "56", "--scale", "4", "--seed", "3",
             "--workers", "1", "-o", tmp_path / "fresh")
    assert r3.returncode == 0, r3.stderr
    a = load_field(tmp_path / "resumed" / "field.nc")
    b = load_field(tmp_path / "fresh" / "field.nc")
    np.testing.assert_array_equal(a["D"].values, b["D"].values)
    # a checkpoint of another seed is refused in one line and left untouched
    before = ck.read_bytes()
    r4 = run("open_y066", "--method", "ensemble", "-n", "60", "--scale", "4", "--seed", "4",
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
def test_bad_arguments_one_line(tmp_path, args, word):
    r = run("closed_h10", "--method", "ensemble", *args, "-o", tmp_path / "out")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], r.stderr


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_separate_scheduler_process(tmp_path):
    """--scheduler ADDRESS: a dask scheduler and a worker in processes of their own (as on
    a cluster); the worker builds its meshes from the seed, and the field equals the one
    of a local run bit for bit."""
    pytest.importorskip("distributed")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(ROOT / ".numba_cache"), PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", str(port), "--no-dashboard"], env=env, cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", addr, "--nworkers", "1",
                                       "--nthreads", "1", "--no-dashboard", "--local-directory", str(tmp_path)],
                                      env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        deadline = time.time() + 60
        while True:   # wait for the worker to join
            try:
                with Client(addr, timeout="5s") as c:
                    if c.scheduler_info()["workers"]:
                        break
            except OSError:
                pass
            assert time.time() < deadline, "dask worker did not join the scheduler within 60 s"
            time.sleep(0.5)
        r = run("open_y066", "--method", "ensemble", "-n", "24", "--scale", "4", "--seed", "5",
                "--mesh-policy", "pool:2", "--scheduler", addr, "-o", tmp_path / "dask")
        assert r.returncode == 0, r.stderr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    local = run("open_y066", "--method", "ensemble", "-n", "24", "--scale", "4", "--seed", "5",
                "--mesh-policy", "pool:2", "--workers", "1", "-o", tmp_path / "local")
    assert local.returncode == 0, local.stderr
    a = load_field(tmp_path / "dask" / "field.nc")
    b = load_field(tmp_path / "local" / "field.nc")
    for v in ("D", "D_sem", "count", "band_density"):
        np.testing.assert_array_equal(a[v].values, b[v].values)


@pytest.mark.parametrize("addr", ["unreachable", "nonsense://x", "localhost:notaport"])
def test_bad_scheduler_one_line(tmp_path, addr):
    if addr == "unreachable":   # nobody listens there: refused until the (shortened) timeout
        addr = f"tcp://127.0.0.1:{_free_port()}"
    r = run("open_y066", "--method", "ensemble", "-n", "4", "--scale", "4", "--scheduler", addr,
            "--scheduler-timeout", "1", "-o", tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--scheduler" in lines[0] and "cannot connect" in lines[0], r.stderr
