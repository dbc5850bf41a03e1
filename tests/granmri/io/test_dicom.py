"""Tests of DICOM scans (granmri.io.dicom)."""

import shutil

import pytest

from granmri.io import ScanError, read_scan, write_scan
from tests.granmri.io.scans import make_scan


def test_round_trip_integers_exact_in_dicom(tmp_path):
    s = make_scan(integral=True)
    assert read_scan(write_scan(s, tmp_path / "d", format="dicom")).same_as(s, rtol=0)


def test_dicom_mixed_series_and_sorting(tmp_path):
    s = make_scan(integral=True)
    d = write_scan(s, tmp_path / "d", format="dicom")
    # files in shuffled name order: read back sorted by ImagePositionPatient
    files = sorted(d.iterdir())
    for i, f in enumerate(files):
        f.rename(d / f"img_{(7 * i) % len(files)}.dcm")
    assert read_scan(d).same_as(s, rtol=0)
    other = write_scan(make_scan(seed=1, integral=True), tmp_path / "e", format="dicom")
    shutil.copy(next(other.iterdir()), d / "foreign.dcm")
    with pytest.raises(ScanError, match=r"d: DICOM files from 2 different series"):
        read_scan(d)


def test_enhanced_dicom_per_frame_pixel_measures(tmp_path):
    import pydicom
    from pydicom.sequence import Sequence

    s = make_scan(integral=True)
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
