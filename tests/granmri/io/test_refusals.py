"""Refusals of the readers on headers made in tmp_path (issue 11 item 4): each names the
file, what it is and what was expected; and selections with ``frame=``."""

import gzip
import shutil
from pathlib import Path

import numpy as np
import pytest

from granmri.io import ScanError, read_scan, write_scan
from granmri.io.jcamp import read_jcamp, write_jcamp
from tests.granmri.io.scans import make_scan

DATA = Path(__file__).resolve().parents[2] / "data"
_HEADER = ("TITLE", "JCAMPDX", "DATATYPE", "ORIGIN")


def _pv(tmp_path, n=4):
    s = make_scan(n=n, integral=True)
    write_scan(s, tmp_path / "pv", format="paravision")
    vp_path = tmp_path / "pv/pdata/1/visu_pars"
    return s, vp_path, {k: v for k, v in read_jcamp(vp_path).items() if k not in _HEADER}


def test_pv_two_frame_groups_need_a_dict(tmp_path):
    """4 slices x 2 echoes x 3 repetitions (slices fastest): frame must name both groups."""
    s, vp_path, vp = _pv(tmp_path)
    stacks = [[s.data * (1 + e) + 10 * r for e in range(2)] for r in range(3)]  # [rep][echo] (4, 30, 20)
    frames = np.stack([stacks[r][e] for r in range(3) for e in range(2)]).reshape(24, 30, 20)
    frames.astype("<f4").tofile(vp_path.parent / "2dseq")
    n = 24
    vp.update(VisuCoreFrameCount=n, VisuFGOrderDescDim=3,
              VisuFGOrderDesc=[(4, "FG_SLICE", "", 0, 2), (2, "FG_ECHO", "", 0, 0), (3, "FG_CYCLE", "", 0, 0)],
              VisuCoreOrientation=np.tile(vp["VisuCoreOrientation"], (6, 1)),
              VisuCorePosition=np.tile(vp["VisuCorePosition"], (6, 1)),
              VisuCoreDataSlope=np.ones(n), VisuCoreDataOffs=np.zeros(n), VisuCoreDataMin=np.zeros(n),
              VisuCoreDataMax=np.ones(n))
    write_jcamp(vp_path, vp)
    with pytest.raises(ScanError, match=r"frame group FG_ECHO of length 2 .*; also to select: \['FG_CYCLE'\]"):
        read_scan(tmp_path / "pv")
    with pytest.raises(ScanError, match=r"frame=1 is an index into the one non-slice frame group, but this scan has 2"):
        read_scan(tmp_path / "pv", frame=1)
    with pytest.raises(ScanError, match=r"frame group FG_CYCLE of length 3 \(repetitions\)"):
        read_scan(tmp_path / "pv", frame={"echo": 1})
    for e in range(2):
        for r in range(3):
            got = read_scan(tmp_path / "pv", frame={"FG_ECHO": e, "repetition": r})
            assert np.array_equal(got.data, stacks[r][e]) and np.allclose(got.slice_z, s.slice_z)
            assert got.slice_thickness == s.slice_thickness and got.meta["frame"] == {"FG_ECHO": e, "FG_CYCLE": r}
    one = read_scan(tmp_path / "pv", frame={"FG_ECHO": 0, "FG_CYCLE": 0, "FG_SLICE": 2})
    assert one.shape == (1, 30, 20) and one.slice_z == pytest.approx([s.slice_z[2]])


def test_pv_frames_at_one_position_and_rotated_in_plane_refused(tmp_path):
    s, vp_path, vp = _pv(tmp_path)
    pos = np.array(vp["VisuCorePosition"], dtype=float)
    pos[1] = pos[0]
    write_jcamp(vp_path, dict(vp, VisuCorePosition=pos))
    with pytest.raises(ScanError, match=r"visu_pars: 4 frames with 3 distinct slice positions \(z = 1 mm twice\); "
                                        r"not one slice stack"):
        read_scan(tmp_path / "pv")
    orient = np.array(vp["VisuCoreOrientation"], dtype=float)
    orient[2] = [0, 1, 0, -1, 0, 0, 0, 0, 1]  # same normal, rows and columns turned by 90 degrees
    write_jcamp(vp_path, dict(vp, VisuCoreOrientation=orient))
    with pytest.raises(ScanError, match=r"frame group FG_SLICE holds 2 orientations \(one slice normal \(0, 0, 1\) "
                                        r"but different in-plane axes\)"):
        read_scan(tmp_path / "pv")


def test_pv_malformed_frame_groups(tmp_path):
    s, vp_path, vp = _pv(tmp_path)
    write_jcamp(vp_path, dict(vp, VisuFGOrderDesc=[(2, "FG_SLICE", "", 0, 2), (2, "FG_SLICE", "", 0, 2)]))
    with pytest.raises(ScanError, match=r"names a frame group twice"):
        read_scan(tmp_path / "pv")
    write_jcamp(vp_path, dict(vp, VisuFGOrderDesc=[(3, "FG_SLICE", "", 0, 2)]))
    with pytest.raises(ScanError, match=r"VisuFGOrderDesc lengths \[3\] do not multiply to VisuCoreFrameCount 4"):
        read_scan(tmp_path / "pv")
    write_jcamp(vp_path, vp)
    with pytest.raises(ScanError, match=r"frame must be None, an int or a dict"):
        read_scan(tmp_path / "pv", frame="echo")


def test_dicom_without_orientation_refused(tmp_path):
    import pydicom

    ds = pydicom.dcmread(DATA / "pydicom/MR_small.dcm")
    del ds.ImageOrientationPatient
    ds.save_as(tmp_path / "noiop.dcm")
    with pytest.raises(ScanError, match=r"noiop.dcm: no ImageOrientationPatient \(MR image\); cannot tell the slice "
                                        r"normal"):
        read_scan(tmp_path / "noiop.dcm")


def test_dicom_several_mosaics_refused(tmp_path):
    d = tmp_path / "dwi"
    d.mkdir()
    raw = gzip.decompress((DATA / "nibabel/siemens_dwi_1000.dcm.gz").read_bytes())
    for i in range(2):
        (d / f"vol{i}.dcm").write_bytes(raw)
    with pytest.raises(ScanError, match=r"dwi: 2 DICOM images of which 2 Siemens mosaics \(each one volume"):
        read_scan(d)


def test_dicom_no_pixel_data_named(tmp_path):
    import pydicom

    ds = pydicom.dcmread(DATA / "pydicom/MR_small.dcm")
    del ds.PixelData
    ds.save_as(tmp_path / "nopix.dcm")
    with pytest.raises(ScanError, match=r"nopix.dcm: no DICOM images \(files with PixelData, FloatPixelData or "
                                        r"DoubleFloatPixelData\): 1 DICOM file\(s\) without pixel data"):
        read_scan(tmp_path / "nopix.dcm")


def test_container_errors_name_the_file(tmp_path):
    import json

    import tifffile

    tifffile.imwrite(tmp_path / "neg.tif", make_scan().data, photometric="minisblack", description=json.dumps(
        {"granmri": {"pixel_size_mm": [-0.1, 0.2], "slice_z_mm": [0, 1, 2, 3], "slice_thickness_mm": 0.8}}))
    with pytest.raises(ScanError, match=r"neg.tif: Scan.pixel_size must be two positive mm values"):
        read_scan(tmp_path / "neg.tif")
    np.savez(tmp_path / "badt.npz", data=np.zeros((1, 2, 2)), pixel_size=[1.0, 1.0], slice_z=[0.0],
             slice_thickness=-1.0)
    with pytest.raises(ScanError, match=r"badt.npz: Scan.slice_thickness must be a positive mm value or None"):
        read_scan(tmp_path / "badt.npz")


def test_nifti_2d_image_and_5d_refused(tmp_path):
    import nibabel as nib

    img = nib.Nifti1Image(np.arange(12, dtype=np.int16).reshape(4, 3), np.diag([0.5, 0.25, 1.0, 1.0]))
    nib.save(img, tmp_path / "flat.nii")
    r = read_scan(tmp_path / "flat.nii")
    assert r.shape == (1, 3, 4) and r.pixel_size == (0.25, 0.5)
    nib.save(nib.Nifti1Image(np.zeros((2, 2, 2, 1, 3), np.int16), np.eye(4)), tmp_path / "five.nii")
    with pytest.raises(ScanError, match=r"five.nii: 5-D NIfTI image of shape \(2, 2, 2, 1, 3\); expected a 3-D"):
        read_scan(tmp_path / "five.nii")


def test_existing_readers_unchanged_on_own_files(tmp_path):
    """Our writers' files read back as before (the frame argument defaults to None)."""
    s = make_scan()
    for name, fmt in [("a.npz", None), ("a.nii.gz", None), ("a.tif", None), ("pv", "paravision")]:
        assert read_scan(write_scan(s, tmp_path / name, format=fmt), frame=None).same_as(s, rtol=0)
    shutil.rmtree(tmp_path / "pv")
