"""Tests of Bruker ParaVision scan folders (granmri.io.paravision)."""

import shutil

import numpy as np
import pytest

from granmri.io import ScanError, read_scan, write_scan
from granmri.io.jcamp import read_jcamp, write_jcamp
from granmri.io.paravision import write_paravision
from tests.granmri.io.scans import BANANA, make_scan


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
    s = make_scan(integral=True)
    for wt in ("_16BIT_SGN_INT", "_32BIT_SGN_INT", "_32BIT_FLOAT"):
        write_paravision(s, tmp_path / wt, word_type=wt)
        assert read_scan(tmp_path / wt).same_as(s, rtol=0)
    # 8-bit with a slope: quantised to 255 levels per frame
    write_paravision(s, tmp_path / "u8", word_type="_8BIT_UNSGN_INT")
    r = read_scan(tmp_path / "u8")
    assert np.abs(r.data - s.data).max() <= 1000 / 255 / 2 + 1e-3
    # big-endian file: flip the bytes and the flag
    pd = tmp_path / "_16BIT_SGN_INT/pdata/1"
    raw = np.fromfile(pd / "2dseq", dtype="<i2")
    raw.astype(">i2").tofile(pd / "2dseq")
    vp = pd / "visu_pars"
    vp.write_text(vp.read_text().replace("littleEndian", "bigEndian"))
    assert read_scan(tmp_path / "_16BIT_SGN_INT").same_as(s, rtol=0)


def test_paravision_frame_groups_and_3d_frames(tmp_path):
    s = make_scan(integral=True)
    write_scan(s, tmp_path / "pv", format="paravision")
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


def test_read_paravision_returns_a_scan(tmp_path):
    from granmri.io import Scan, is_paravision_dir, read_paravision, resolve_pdata

    s = read_paravision(BANANA / "good")
    assert isinstance(s, Scan) and s.same_as(read_scan(BANANA / "good"), rtol=0)
    assert is_paravision_dir(BANANA / "good") and resolve_pdata(BANANA / "good") == BANANA / "good/pdata/1"
    out = write_paravision(make_scan(), tmp_path / "pv")
    assert out == tmp_path / "pv" and read_paravision(out).same_as(make_scan(), rtol=0)
