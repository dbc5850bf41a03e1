"""Tests of the scan readers and writers (granmri.io)."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from granmri import io
from granmri.io import Scan, ScanError, ScanSeries, read_scan, read_series, write_scan

BANANA = Path(__file__).resolve().parents[1] / "data" / "bruker_banana"


def _scan(n=4, rows=30, cols=20, seed=0, integral=False):
    rng = np.random.default_rng(seed)
    data = rng.random((n, rows, cols)) * 1000
    if integral:
        data = np.rint(data)
    return Scan(data.astype(np.float32), (0.156, 0.2), 1.0 + 0.8 * np.arange(n), 0.8, {"k": 1})


# ---------------------------------------------------------------- the real ParaVision scan

@pytest.mark.parametrize("where", ["good", "good/pdata/1", "good/pdata/1/2dseq"])
def test_real_paravision_scan(where):
    s = read_scan(BANANA / where)
    assert s.shape == (5, 64, 80) and s.data.dtype == np.float32
    raw = np.fromfile(BANANA / "good/pdata/1/2dseq", dtype="<i2").reshape(5, 64, 80)
    slope = 11.0270188718677
    assert np.allclose(s.data, raw * slope, rtol=1e-6)  # int16 x VisuCoreDataSlope (offset 0)
    assert s.pixel_size == pytest.approx((44 / 64, 44 / 80))  # VisuCoreExtent / VisuCoreSize
    assert s.slice_thickness == 1.5  # VisuCoreFrameThickness
    assert np.allclose(s.slice_z, [-4, -2, 0, 2, 4])  # VisuCorePosition along the slice normal
    assert s.meta["word_type"] == "_16BIT_SGN_INT" and s.meta["format"] == "paravision"


@pytest.mark.parametrize("folder, missing", [("bad_missing_2dseq", "2dseq"), ("bad_missing_visu_pars", "visu_pars")])
def test_bad_paravision_copies_name_the_missing_file(folder, missing):
    with pytest.raises(FileNotFoundError, match=rf"pdata/1/{missing}: missing"):
        read_scan(BANANA / folder)


def _copy_good(tmp_path):
    dst = tmp_path / "scan"
    shutil.copytree(BANANA / "good", dst)
    for f in dst.rglob("*"):
        f.chmod(0o644 if f.is_file() else 0o755)
    dst.chmod(0o755)
    return dst


def test_paravision_size_mismatch_and_unknown_word_type(tmp_path):
    dst = _copy_good(tmp_path)
    seq = dst / "pdata/1/2dseq"
    seq.write_bytes(seq.read_bytes()[:-100])
    with pytest.raises(ScanError, match=r"2dseq: 51100 bytes, but visu_pars says 5 frames x 80 x 64 x 2 bytes"):
        read_scan(dst)
    shutil.copy(BANANA / "good/pdata/1/2dseq", seq)
    vp = dst / "pdata/1/visu_pars"
    vp.write_text(vp.read_text().replace("_16BIT_SGN_INT", "_12BIT_ODD_INT"))
    with pytest.raises(ScanError, match="unknown VisuCoreWordType '_12BIT_ODD_INT'"):
        read_scan(dst)
    vp.write_text(vp.read_text().replace("_12BIT_ODD_INT", "_32BIT_SGN_INT"))
    with pytest.raises(ScanError, match="x 4 bytes"):  # now the size disagrees
        read_scan(dst)


def test_paravision_big_endian_and_word_types(tmp_path):
    s = _scan(integral=True)
    from granmri._bruker import write_paravision

    for wt in ("_16BIT_SGN_INT", "_32BIT_SGN_INT", "_32BIT_FLOAT"):
        write_paravision(tmp_path / wt, s.data, s.pixel_size, s.slice_z, s.slice_thickness, word_type=wt)
        assert read_scan(tmp_path / wt).same_as(s, rtol=0)
    # 8-bit with a slope: quantised to 255 levels per frame
    write_paravision(tmp_path / "u8", s.data, s.pixel_size, s.slice_z, s.slice_thickness, word_type="_8BIT_UNSGN_INT")
    r = read_scan(tmp_path / "u8")
    assert np.abs(r.data - s.data).max() <= 1000 / 255 / 2 + 1e-3
    # big-endian file: flip the bytes and the flag
    pd = tmp_path / "_16BIT_SGN_INT/pdata/1"
    raw = np.fromfile(pd / "2dseq", dtype="<i2")
    raw.astype(">i2").tofile(pd / "2dseq")
    vp = pd / "visu_pars"
    vp.write_text(vp.read_text().replace("littleEndian", "bigEndian"))
    assert read_scan(tmp_path / "_16BIT_SGN_INT").same_as(s, rtol=0)


# ---------------------------------------------------------------- round trips

@pytest.mark.parametrize("name, fmt, rtol", [
    ("x.npz", None, 0), ("x.nii", None, 0), ("x.nii.gz", None, 0), ("x.tif", None, 0),
    ("pv", "paravision", 0), ("dcmdir", "dicom", 2e-5), ("x.dcm", None, 2e-5),
])
def test_round_trip(tmp_path, name, fmt, rtol):
    s = _scan()
    out = write_scan(s, tmp_path / name, format=fmt)
    r = read_scan(out)
    # DICOM stores int16 with a rescale: error <= half a step of range/65534
    atol = 0 if rtol == 0 else 1000 / 65534
    assert r.same_as(s, rtol=0, atol=atol), (r.pixel_size, r.slice_z, r.slice_thickness)
    assert io.scan_format(out) == (fmt or {"x.npz": "npz", "x.nii": "nifti", "x.nii.gz": "nifti",
                                           "x.tif": "tiff", "x.dcm": "dicom"}[name])
    # no temporary files left behind
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]


def test_round_trip_integers_exact_in_dicom(tmp_path):
    s = _scan(integral=True)
    assert read_scan(write_scan(s, tmp_path / "d", format="dicom")).same_as(s, rtol=0)


def test_npz_quantised(tmp_path):
    s = _scan()
    io._write_npz(s, tmp_path / "q.npz", dtype="uint8")
    r = read_scan(tmp_path / "q.npz")
    assert np.abs(r.data - s.data).max() <= 1000 / 255 / 2 * 1.01


def test_tiff_sidecar_and_errors(tmp_path):
    import tifffile

    s = _scan()
    tifffile.imwrite(tmp_path / "plain.tif", s.data, photometric="minisblack")
    with pytest.raises(ScanError, match=r"plain.tif: TIFF has no geometry .* plain.json"):
        read_scan(tmp_path / "plain.tif")
    (tmp_path / "plain.json").write_text(json.dumps(
        {"pixel_size_mm": [0.156, 0.2], "slice_z_mm": s.slice_z.tolist(), "slice_thickness_mm": 0.8}))
    assert read_scan(tmp_path / "plain.tif").same_as(s, rtol=0)
    (tmp_path / "plain.json").write_text(json.dumps({"pixel_size_mm": [0.156, 0.2]}))
    with pytest.raises(ScanError, match="plain.json: geometry needs"):
        read_scan(tmp_path / "plain.tif")
    bad = s.data.copy()
    bad[1, 3, 4] = np.nan
    tifffile.imwrite(tmp_path / "nan.tif", bad, photometric="minisblack", description=json.dumps({"granmri": {
        "pixel_size_mm": [0.156, 0.2], "slice_z_mm": s.slice_z.tolist(), "slice_thickness_mm": 0.8}}))
    with pytest.raises(ScanError, match="nan.tif: TIFF contains NaN"):
        read_scan(tmp_path / "nan.tif")


def test_truncated_nifti(tmp_path):
    s = _scan()
    p = write_scan(s, tmp_path / "t.nii")
    b = p.read_bytes()
    p.write_bytes(b[: len(b) // 2])
    with pytest.raises(ScanError, match="t.nii: cannot read NIfTI"):
        read_scan(p)
    pg = write_scan(s, tmp_path / "t.nii.gz")
    bg = pg.read_bytes()
    pg.write_bytes(bg[: len(bg) // 2])
    with pytest.raises(ScanError, match="t.nii.gz: cannot read NIfTI"):
        read_scan(pg)


def test_nifti_scaling_applied(tmp_path):
    import nibabel as nib

    raw = np.arange(2 * 3 * 4, dtype=np.int16).reshape(4, 3, 2)  # (x, y, slice)
    aff = np.diag([0.5, 0.25, 2.0, 1.0])
    aff[2, 3] = 10.0
    img = nib.Nifti1Image(raw, aff)
    img.header.set_slope_inter(2.5, -1.0)
    nib.save(img, tmp_path / "s.nii")
    r = read_scan(tmp_path / "s.nii")
    assert r.shape == (2, 3, 4) and r.pixel_size == (0.25, 0.5)
    assert np.allclose(r.slice_z, [10.0, 12.0]) and r.slice_thickness == 2.0
    assert np.allclose(r.data, raw.transpose(2, 1, 0) * 2.5 - 1.0)


def test_dicom_mixed_series_and_sorting(tmp_path):
    s = _scan(integral=True)
    d = write_scan(s, tmp_path / "d", format="dicom")
    # files in shuffled name order: read back sorted by ImagePositionPatient
    files = sorted(d.iterdir())
    for i, f in enumerate(files):
        f.rename(d / f"img_{(7 * i) % len(files)}.dcm")
    assert read_scan(d).same_as(s, rtol=0)
    other = write_scan(_scan(seed=1, integral=True), tmp_path / "e", format="dicom")
    shutil.copy(next(other.iterdir()), d / "foreign.dcm")
    with pytest.raises(ScanError, match=r"d: DICOM files from 2 different series"):
        read_scan(d)


def test_scan_validation():
    with pytest.raises(ScanError, match="slice_z"):
        Scan(np.zeros((3, 4, 4)), (1, 1), [0, 1], 1.0)
    with pytest.raises(ScanError, match="pixel_size"):
        Scan(np.zeros((1, 4, 4)), (1, -1), [0], 1.0)
    with pytest.raises(FileNotFoundError, match="no such scan"):
        read_scan("/nonexistent/scan.nii")
    with pytest.raises(ValueError, match="format"):
        write_scan(_scan(), "/tmp/noext")


# ---------------------------------------------------------------- series

def test_series_round_trip_and_lazy_load(tmp_path):
    scans = tuple(_scan(seed=i) for i in range(3))
    ser = ScanSeries(scans, step=2.5, walls_px=(2.5, 258.0), slice_z=[0.4, 1.2, 2.0, 2.8], meta={"seed": 4, "acq": {"snr": 15.0}})
    io.write_series(ser, tmp_path / "exp", format="nifti")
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
        write_scan(_scan(seed=i), d / f"step{i}.npz")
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


def test_paravision_frame_groups_and_3d_frames(tmp_path):
    from granmri._jcamp import read_jcamp, write_jcamp

    s = _scan(integral=True)
    io.write_scan(s, tmp_path / "pv", format="paravision")
    vp_path = tmp_path / "pv/pdata/1/visu_pars"
    vp = read_jcamp(vp_path)
    # a non-slice frame group (echoes) cannot be one Scan
    vp2 = dict(vp, VisuFGOrderDesc=[(4, "FG_ECHO", "", 0, 0)])
    write_jcamp(vp_path, {k: v for k, v in vp2.items() if k not in ("TITLE", "JCAMPDX", "DATATYPE", "ORIGIN")})
    with pytest.raises(ScanError, match="frame group FG_ECHO of length 4"):
        read_scan(tmp_path / "pv")
    # one 3-D frame of 4 slices: slice_z = position + (k + 1/2) * extent_z / size_z
    vp3 = {k: v for k, v in vp.items() if k not in ("TITLE", "JCAMPDX", "DATATYPE", "ORIGIN", "VisuFGOrderDesc",
                                                     "VisuFGOrderDescDim", "VisuGroupDepVals", "VisuCoreFrameThickness")}
    vp3.update(VisuCoreDim=3, VisuCoreFrameCount=1, VisuCoreSize=np.array([20, 30, 4]),
               VisuCoreExtent=np.array([4.0, 4.68, 3.2]), VisuCorePosition=np.array([[0.0, 0.0, 0.6]]),
               VisuCoreOrientation=np.eye(3).reshape(1, 9), VisuCoreDataSlope=np.array([1.0]),
               VisuCoreDataOffs=np.array([0.0]))
    write_jcamp(vp_path, vp3)
    r = read_scan(tmp_path / "pv")
    assert r.shape == (4, 30, 20) and np.allclose(r.slice_z, 1.0 + 0.8 * np.arange(4))
    assert r.slice_thickness == pytest.approx(0.8) and r.pixel_size == pytest.approx((0.156, 0.2))
    assert np.array_equal(r.data, s.data)
    # a required parameter missing
    del vp3["VisuCoreExtent"]
    write_jcamp(vp_path, vp3)
    with pytest.raises(ScanError, match="visu_pars: missing parameter VisuCoreExtent"):
        read_scan(tmp_path / "pv")


def test_imagej_tiff_geometry(tmp_path):
    import tifffile

    s = _scan()
    tifffile.imwrite(tmp_path / "fiji.tif", s.data, imagej=True, resolution=(1 / 0.2, 1 / 0.156),
                     metadata={"spacing": 0.8, "unit": "micron", "axes": "ZYX"})
    r = read_scan(tmp_path / "fiji.tif")  # unit micron: 0.156 microns per pixel = 0.156e-3 mm
    assert r.pixel_size == pytest.approx((0.156e-3, 0.2e-3), rel=1e-6)
    tifffile.imwrite(tmp_path / "fiji_mm.tif", s.data, imagej=True, resolution=(1 / 0.2, 1 / 0.156),
                     metadata={"spacing": 0.8, "unit": "mm", "axes": "ZYX"})
    r = read_scan(tmp_path / "fiji_mm.tif")
    assert r.pixel_size == pytest.approx((0.156, 0.2), rel=1e-6) and r.slice_thickness == pytest.approx(0.8)
    assert np.allclose(r.slice_z, 0.8 * np.arange(4)) and np.array_equal(r.data, s.data)


def test_enhanced_dicom_per_frame_pixel_measures(tmp_path):
    import pydicom
    from pydicom.sequence import Sequence

    s = _scan(integral=True)
    p = write_scan(s, tmp_path / "mf.dcm")
    ds = pydicom.dcmread(p)
    pm = ds.SharedFunctionalGroupsSequence[0].PixelMeasuresSequence
    del ds.SharedFunctionalGroupsSequence[0].PixelMeasuresSequence
    for fg in ds.PerFrameFunctionalGroupsSequence:
        fg.PixelMeasuresSequence = Sequence([pm[0]])
    ds.save_as(p)
    assert read_scan(p).same_as(s, rtol=0)
    for fg in ds.PerFrameFunctionalGroupsSequence:
        del fg.PixelMeasuresSequence
    ds.save_as(p)
    with pytest.raises(ScanError, match="mf.dcm: no PixelSpacing"):
        read_scan(p)


def test_npz_missing_arrays(tmp_path):
    np.savez(tmp_path / "bad.npz", data=np.zeros((1, 2, 2)))
    with pytest.raises(ScanError, match=r"bad.npz: npz scan lacks array\(s\) \['pixel_size', 'slice_thickness', 'slice_z'\]"):
        read_scan(tmp_path / "bad.npz")


@pytest.mark.parametrize("fmt, name", [("paravision", "pv"), ("dicom", "dd"), ("npz", "a.npz")])
def test_overwrite_replaces_atomically(tmp_path, fmt, name):
    a, b = _scan(seed=1, integral=True), _scan(seed=2, n=2, integral=True)
    write_scan(a, tmp_path / name, format=fmt)
    write_scan(b, tmp_path / name, format=fmt)
    assert read_scan(tmp_path / name).same_as(b, rtol=0)
    assert sorted(f.name for f in tmp_path.iterdir()) == [name]  # no temporary or old copies left
