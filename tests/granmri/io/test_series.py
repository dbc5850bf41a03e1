"""Tests of Any-format reading and writing, series folders and experiment.toml (granmri.io.series)."""

from pathlib import Path

import numpy as np
import pytest

from granmri.io import ScanError, ScanSeries, read_scan, read_series, scan_format, write_scan, write_series
from tests.granmri.io.scans import make_scan


@pytest.mark.parametrize("name, fmt, rtol", [
    ("x.npz", None, 0), ("x.nii", None, 0), ("x.nii.gz", None, 0), ("x.tif", None, 0),
    ("pv", "paravision", 0), ("dcmdir", "dicom", 2e-5), ("x.dcm", None, 2e-5),
])
def test_round_trip(tmp_path, name, fmt, rtol):
    s = make_scan()
    out = write_scan(s, tmp_path / name, format=fmt)
    r = read_scan(out)
    # DICOM stores int16 with a rescale: error <= half a step of range/65534
    atol = 0 if rtol == 0 else 1000 / 65534
    assert r.same_as(s, rtol=0, atol=atol), (r.pixel_size, r.slice_z, r.slice_thickness)
    assert scan_format(out) == (fmt or {"x.npz": "npz", "x.nii": "nifti", "x.nii.gz": "nifti",
                                           "x.tif": "tiff", "x.dcm": "dicom"}[name])
    # no temporary files left behind
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]


def test_series_round_trip_and_lazy_load(tmp_path):
    scans = tuple(make_scan(seed=i) for i in range(3))
    ser = ScanSeries(scans, step=2.5, walls_px=(2.5, 258.0), slice_z=[0.4, 1.2, 2.0, 2.8], meta={"seed": 4, "acq": {"snr": 15.0}})
    write_series(ser, tmp_path / "exp", format="nifti")
    back = read_series(tmp_path / "exp")
    assert len(back) == 3 and back.step == 2.5 and back.x_axis == "cols" and back.walls_px == (2.5, 258.0)
    assert np.allclose(back.slice_z, [0.4, 1.2, 2.0, 2.8]) and back.meta == {"seed": 4, "acq": {"snr": 15.0}}
    assert all(isinstance(p, Path) for p in back.scans)  # nothing read yet
    for i, sc in enumerate(back):
        assert sc.same_as(scans[i], rtol=0)
    assert back.load(2).same_as(scans[2], rtol=0)


def test_series_without_scan_list_and_errors(tmp_path):
    d = tmp_path / "exp"
    d.mkdir()
    for i in (10, 2, 1):  # natural sort: 1, 2, 10
        write_scan(make_scan(seed=i), d / f"step{i}.npz")
    (d / "experiment.toml").write_text('step_mm = 2.5\nx_axis = "rows"\n')
    ser = read_series(d)
    assert [p.name for p in ser.scans] == ["step1.npz", "step2.npz", "step10.npz"]
    assert ser.walls_px is None and ser.x_axis == "rows" and np.allclose(ser.slice_z, 1.0 + 0.8 * np.arange(4))
    (d / "experiment.toml").write_text('x_axis = "cols"\n')
    with pytest.raises(ScanError, match="missing 'step_mm'"):
        read_series(d)
    (d / "experiment.toml").write_text('step_mm = 2.5\nx_axis = "z"\n')
    with pytest.raises(ScanError, match="'x_axis' must be"):
        read_series(d)
    (d / "experiment.toml").write_text('step_mm = 2.5\nslice_z_mm = [1.0, 2.0]\n')
    with pytest.raises(ScanError, match="has 4 slices but the series has 2"):
        read_series(d).load(0)
    (d / "experiment.toml").unlink()
    with pytest.raises(FileNotFoundError, match="no experiment.toml"):
        read_series(d)


@pytest.mark.parametrize("fmt, name", [("paravision", "pv"), ("dicom", "dd"), ("npz", "a.npz")])
def test_overwrite_replaces_atomically(tmp_path, fmt, name):
    a, b = make_scan(seed=1, integral=True), make_scan(seed=2, n=2, integral=True)
    write_scan(a, tmp_path / name, format=fmt)
    write_scan(b, tmp_path / name, format=fmt)
    assert read_scan(tmp_path / name).same_as(b, rtol=0)
    assert sorted(f.name for f in tmp_path.iterdir()) == [name]  # no temporary or old copies left


def test_format_table(tmp_path):
    from granmri.io import FORMATS, format_suffix

    assert FORMATS == ("paravision", "nifti", "dicom", "tiff", "npz")
    assert [format_suffix(f) for f in FORMATS] == ["", ".nii.gz", "", ".tif", ".npz"]
    with pytest.raises(ValueError, match="format must be one of"):
        format_suffix("png")
    # every written suffix names its own format again
    for f in ("nifti", "tiff", "npz"):
        assert scan_format(write_scan(make_scan(), tmp_path / f"s{format_suffix(f)}")) == f


def test_experiment_and_quantised_series(tmp_path):
    from granmri.io import Experiment, read_experiment

    ser = ScanSeries(tuple(make_scan(seed=i) for i in range(2)), step=-2.5, x_axis="rows")
    paths = write_series(ser, tmp_path / "q", dtype="uint8")
    assert [p.name for p in paths] == ["scan_000.npz", "scan_001.npz"]
    exp = read_experiment(tmp_path / "q")
    assert isinstance(exp, Experiment)
    assert exp.step_mm == -2.5 and exp.x_axis == "rows" and exp.walls_px is None and exp.meta == {}
    assert exp.scans == ("scan_000.npz", "scan_001.npz") and exp.slice_z_mm == pytest.approx(1.0 + 0.8 * np.arange(4))
    back = read_series(tmp_path / "q")
    assert np.abs(back.load(1).data - ser.load(1).data).max() <= 1000 / 255 / 2 * 1.01
    with pytest.raises(ValueError, match="dtype and quantum apply to format='npz' only"):
        write_series(ser, tmp_path / "n", format="nifti", dtype="uint8")
