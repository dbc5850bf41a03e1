"""make_synthetic.py --mri: a rendered dataset folder that read_series reads, with its truth."""

import numpy as np
import pandas as pd
import pytest

from granmri.fields import load_field, make_field, save_field
from granmri.io import read_series
from granmri.profiles import erf_step
from tests.pipelines.programs import ROOT, run_program


def write_field_file(p):
    """The module's erf field of open_y066 (centre 20 -> 26 mm, width 0.8 -> 3.5 mm up the
    cell) saved at ``p``."""
    from model import load_scene

    scene = load_scene("open_y066")
    y = np.linspace(0, scene.width, 81)
    z = np.linspace(0, scene.height, 69)
    D = erf_step(y[None, :], (20 + 6.0 * z / scene.height)[:, None], (0.8 + 0.08 * z)[:, None])
    save_field(make_field(y, z, D, source="test erf", scene=scene), p)
    return p


@pytest.fixture(scope="module")
def field_file(tmp_path_factory):
    return write_field_file(tmp_path_factory.mktemp("field") / "erf.nc")


def _run(*args):
    # a bare environment: the program must not depend on the caller's variables
    return run_program("make_synthetic.py", *args, timeout=None,
                       env={"MPLBACKEND": "Agg", "NUMBA_CACHE_DIR": str(ROOT / ".numba_cache"), "PATH": "/usr/bin:/bin"})


MAKE_SEED = 7  # make_synthetic.py --seed of the dataset; benchmarks/bench_test_tolerances.py varies it over 0..9
PER_SLICE = 160 * 39.25 / 40  # tracer centres per slice: 40 x (40 - 0.75) x 0.8 mm / 8 mm^3


def slice_count_pull(truth):
    """(slices of scan 0, (mean tracers per inner slice of scan 0 - PER_SLICE) / sqrt(160 / 40),
    the Poisson sd of a mean of 40 slices of 160) of a truth table.  Also used by
    benchmarks/bench_test_tolerances.py."""
    per_slice = truth[truth.scan == 0].groupby("slice").size()
    return per_slice.size, (per_slice.iloc[1:-1].mean() - PER_SLICE) / np.sqrt(160 / 40)


@pytest.mark.parametrize("fmt", ["paravision"])
def test_make_synthetic_mri_dataset(tmp_path, field_file, fmt):
    out = tmp_path / "ds"
    r = _run("open_y066", "--mri", "--field", field_file, "--format", fmt, "--scans", 2, "--seed", MAKE_SEED,
             "-o", out)
    assert r.returncode == 0, r.stderr
    assert "2 " + fmt + " scans of 42 slices" in r.stdout
    for f in ("experiment.toml", "truth.csv", "field.nc", "preview.png"):
        assert (out / f).is_file(), f
    ser = read_series(out)
    assert len(ser) == 2 and ser.step == 2.5 and ser.slice_z.size == 42
    assert ser.meta["seed"] == MAKE_SEED and ser.meta["scene"] == "open_y066"
    scan = ser.load(1)
    assert scan.shape == (42, 263, 256) and scan.pixel_size == pytest.approx((0.156, 0.156))
    truth = pd.read_csv(out / "truth.csv")
    assert {"x", "y", "z", "x_px", "y_px", "slice", "scan", "frame", "particle", "dx_true", "D_true"} <= set(truth)
    # full height: tracers in every slice, 40 x 40 x 0.8 mm / 8 mm^3 = 160 centres per slice;
    # docs/test-tolerances.md row "make_synthetic.py --mri: mean tracers per inner slice ..."
    n_slices, pull = slice_count_pull(truth)
    assert n_slices == 42 and abs(pull) < SLICE_COUNT_BAR, pull
    # the truth sits on bright pixels of the written scans
    t1 = truth[(truth.scan == 1) & (truth.signal > 600)]
    vals = scan.data[t1.slice, np.rint(t1.y_px).astype(int), np.rint(t1.x_px).clip(0, 255).astype(int)]
    assert np.median(vals) > 10 * ser.meta["noise_sigma"]
    # the field is stored with the data
    assert load_field(out / "field.nc")["D"].shape == load_field(field_file)["D"].shape


SLICE_COUNT_BAR = 3.0  # Poisson sigmas of the mean of 40 slices; set from the row


def test_make_synthetic_mri_bad_input(tmp_path):
    r = _run("open_y066", "--mri", "--field", tmp_path / "nope.nc", "-o", tmp_path / "ds")
    assert r.returncode == 2 and "nope.nc" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def format_signal_ratio(field_file, out, fmt, seed=2):
    """make_dataset of the field at ``field_file`` in format ``fmt`` into ``out`` (2 scans
    of 3 slices x 263 x 51 px, render seed ``seed``), read back.  Returns the info line,
    the series, the second scan and the median of the written value at each bright
    tracer's pixel / its true peak signal.  Also used by benchmarks/bench_test_tolerances.py."""
    from model import load_scene

    from data_synthetic.mri import make_dataset

    info = make_dataset(load_field(field_file), load_scene("open_y066"), out, format=fmt, seed=seed,
                        n_scans=2, z_range=(10.0, 11.6), fov_x=8.0, progress=False)
    ser = read_series(out)
    truth = pd.read_csv(out / "truth.csv")
    t = truth[(truth.scan == 1) & (truth.signal > 600) & (truth.x_px > 1) & (truth.x_px < 49)]
    sc = ser.load(1)
    vals = sc.data[t.slice, np.rint(t.y_px).astype(int), np.rint(t.x_px).astype(int)]
    return info, ser, sc, float(np.median(vals / t.signal))


@pytest.mark.parametrize("fmt", ["npz", "nifti", "dicom", "tiff"])
def test_make_dataset_every_format_reads_back(tmp_path, field_file, fmt):
    """Bar of the signal ratio: docs/test-tolerances.md rows "written signal / true peak ..."."""
    info, ser, sc, ratio = format_signal_ratio(field_file, tmp_path / fmt, fmt)
    assert info.startswith(f"2 {fmt} scans of 3 slices x 263 x 51 px")
    assert sc.shape == (3, 263, 51) and np.allclose(sc.slice_z, [10.0, 10.8, 11.6], atol=1e-5)
    # DICOM stores int16 with a rescale: tiny error; the others are exact float32
    assert ratio == pytest.approx(1.0, abs=0.05)
